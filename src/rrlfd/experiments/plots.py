"""The figures of ``rrlfd results``: learning curves, final bars, grid maps, BC by flag, runs against bases.

Every figure shows success on the held-out states aggregated over seeds (``rrlfd.experiments.results``): the
mean with its 95 % interval (a stratified bootstrap over seeds, or one run's Wilson interval), as PNGs
written with matplotlib's Agg backend.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rrlfd.experiments.aggregates import reference_variant
from rrlfd.experiments.table import READABLE_OPTIONS, options_in_words

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from rrlfd.experiments.aggregates import Aggregate, Variant

_FIGSIZE = (6.4, 4.0)
_DPI = 100
_BAND_ALPHA = 0.2
_BC_COLOR = "tab:gray"
_X_MARGIN = 0.02  # of the largest frame count, left of frame 0
_PANEL_COLUMNS = 4  # the tasks figure: up to four panels a row (seven tasks: 4 + 3)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bounds(agg: Aggregate) -> tuple[float, float]:
    """The mean's interval (the mean itself when there is none)."""
    mean = agg.mean
    return (mean.value if mean.low is None else mean.low), (mean.value if mean.high is None else mean.high)


def _save(fig: Any, ax: Axes, path: Path, title: str, rate_axis: bool = True) -> Path:
    """Title the figure, write it and close it; ``rate_axis``: the y axis is a success rate."""
    if rate_axis:
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")  # keeps a legend placed outside the axes
    _pyplot().close(fig)
    return path


def plot_curves(variants: Sequence[Variant], bases: Sequence[Variant], path: Path, title: str = "") -> Path:
    """Plot mean success against frames per variant with its 95 % band, and each BC base as a horizontal band.

    A variant on a ``bc_grid`` base shares its base's colour (the default base is grey); a base no variant
    stands on is left out, unless none is used (BC alone: the default base).

    Args:
        variants: the task's non-BC variants.
        bases: the task's BC variants (``aggregates.reference_variant`` picks each variant's own).
        path: the PNG to write.
        title: the figure title.

    Returns:
        The path written.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_FIGSIZE, dpi=_DPI)
    _draw_curves(ax, variants, bases, _colors(variants))
    ax.set_xlabel("training frames (env steps)")
    ax.set_ylabel("success rate on held-out states")
    # Below the axes: a sweep's many variants would hide the curves.
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize="small")
    return _save(fig, ax, path, title)


def plot_task_curves(
    tasks: Sequence[tuple[str, Sequence[Variant], Sequence[Variant]]], path: Path, title: str = ""
) -> Path:
    """Each task's curves (``plot_curves``) in a panel of one figure, as the paper shows its tasks together.

    Args:
        tasks: per task its name, its non-BC variants and its BC variants, in the panels' order.
        path: the PNG to write.
        title: the figure title.

    Returns:
        The path written. A method has one colour in every panel; each panel's title gives its seeds (a range
        where its lines have different numbers of them).
    """
    plt = _pyplot()
    fig, axes, cols = _panels(len(tasks))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = dict.fromkeys(v.final.label for _, variants, _ in tasks for v in variants)
    color_of = {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}
    legend: dict[str, Any] = {}
    for i, (ax, (task, variants, bases)) in enumerate(zip(axes.flat, tasks, strict=False)):
        _draw_curves(ax, variants, bases, [color_of[v.final.label] for v in variants])
        ax.set_title(f"{task} ({_seeds_label([*variants, *bases])})", fontsize="medium")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k" if x else "0")
        if i % cols == 0:
            ax.set_ylabel("success (held-out states)")
        if i + cols >= len(tasks):  # the lowest panel of its column
            ax.set_xlabel("training frames")
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label.rsplit(" (n=", 1)[0], handle)
    return _save_panels(fig, axes, len(tasks), path, title, legend)


def _panels(count: int) -> tuple[Any, Any, int]:
    """A figure of ``count`` panels, up to ``_PANEL_COLUMNS`` a row: the figure, its axes and the columns."""
    cols = min(_PANEL_COLUMNS, count)
    rows = -(-count // cols)
    fig, axes = _pyplot().subplots(rows, cols, figsize=(3.4 * cols, 2.8 * rows), dpi=_DPI, squeeze=False)
    return fig, axes, cols


def _save_panels(
    fig: Any, axes: Any, count: int, path: Path, title: str, legend: Mapping[str, Any] | None = None
) -> Path:
    """Blank the unused panels, title the figure, put ``legend`` (label -> handle) below it, write it."""
    for ax in axes.flat[count:]:
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if legend:
        fig.legend(legend.values(), legend.keys(), loc="upper center", bbox_to_anchor=(0.5, 0.0),
                   ncol=min(4, len(legend)), fontsize="small")  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def _draw_curves(
    ax: Axes, variants: Sequence[Variant], bases: Sequence[Variant], colors: Sequence[str]
) -> None:
    """The bases the variants stand on, then each variant's mean and band against frames, in ``colors``."""
    for base, color in _bases_drawn(variants, colors, bases):
        _draw_base(ax, base, color)
    for variant, color in zip(variants, colors, strict=True):
        frames = [a.frames for a in variant.curve]
        bounds = [_bounds(a) for a in variant.curve]
        means = [a.mean.value for a in variant.curve]
        ax.plot(frames, means, "o-", color=color, label=_legend(variant.final))
        ax.fill_between(frames, *zip(*bounds, strict=True), color=color, alpha=_BAND_ALPHA, linewidth=0)
    last = max((a.frames for v in variants for a in v.curve), default=1)
    ax.set_xlim(left=-_X_MARGIN * last)


def _bases_drawn(
    variants: Sequence[Variant], colors: Sequence[str], bases: Sequence[Variant]
) -> list[tuple[Variant, str]]:
    """The bases the variants stand on, each with its colour: grey for the default, else its first user's."""
    drawn: dict[str, tuple[Variant, str]] = {}
    for variant, color in zip(variants, colors, strict=True):
        base = reference_variant(bases, variant.final.task, variant.final.options)
        if base is not None and base.final.options not in drawn:
            drawn[base.final.options] = (base, _BC_COLOR if base.final.options == "{}" else color)
    default = next((b for b in bases if b.final.options == "{}"), bases[0] if bases else None)
    if not drawn and default is not None:
        drawn[default.final.options] = (default, _BC_COLOR)
    return sorted(drawn.values(), key=lambda pair: pair[0].final.options != "{}")  # the default first


def _draw_base(ax: Axes, base: Variant, color: str) -> None:
    """A BC base as its mean (dashed) over its interval, with a marker at frame 0 where a residual starts."""
    low, high = _bounds(base.final)
    rate = base.final.mean.value
    ax.axhspan(low, high, color=color, alpha=_BAND_ALPHA / 1.5, linewidth=0)
    label = _name(base.final, "BC")
    linestyle = "--" if base.final.options == "{}" else ":"
    ax.axhline(rate, color=color, linestyle=linestyle, label=f"{label} (n={base.final.n})")
    # Before any learning a residual agent is its base: its curve starts from the base at frame 0.
    ax.errorbar([0], [rate], yerr=[[rate - low], [high - rate]], fmt="s", color=color, capsize=3)


def plot_final(variants: Sequence[Variant], path: Path, title: str = "") -> Path:
    """Plot each variant's final mean success as a bar with its 95 % interval.

    Args:
        variants: the task's variants (BC included).
        path: the PNG to write.
        title: the figure title.

    Returns:
        The path written.
    """
    plt = _pyplot()
    finals = [v.final for v in variants]
    fig, ax = plt.subplots(figsize=(max(_FIGSIZE[0], 1.2 * len(finals)), _FIGSIZE[1]), dpi=_DPI)
    means = np.array([f.mean.value for f in finals])
    bounds = np.array([_bounds(f) for f in finals])  # [variants, 2]
    colors = _colors(variants)
    ax.bar(
        range(len(finals)), means, color=colors, yerr=[means - bounds[:, 0], bounds[:, 1] - means], capsize=4
    )
    ax.set_xticks(range(len(finals)), [_legend(f) for f in finals], rotation=20, ha="right", fontsize="small")
    ax.set_ylabel("final success rate on held-out states")
    return _save(fig, ax, path, title)


def grid_axes(variants: Sequence[Variant]) -> tuple[tuple[str, list[Any]], tuple[str, list[Any]]] | None:
    """The two parameters and their values if one method's variants form a 2-parameter grid, else None."""
    points = [json.loads(v.final.options) for v in variants]
    if len(points) < 2 or any(len(p) != 2 or p.keys() != points[0].keys() for p in points):
        return None
    first, second = sorted(points[0])
    return (first, _sorted_values(p[first] for p in points)), (
        second,
        _sorted_values(p[second] for p in points),
    )


def _sorted_values(values: Any) -> list[Any]:
    unique = list(dict.fromkeys(values))
    try:
        return sorted(unique)
    except TypeError:  # mixed numbers and strings
        return sorted(unique, key=str)


def plot_grid(variants: Sequence[Variant], path: Path, title: str = "") -> Path | None:
    """Plot the final mean success of a method's 2-parameter grid as an annotated heat map.

    Args:
        variants: one method's variants on one task.
        path: the PNG to write.
        title: the figure title.

    Returns:
        The path written, or ``None`` if the variants are not a 2-parameter grid.
    """
    axes = grid_axes(variants)
    if axes is None:
        return None
    (row_key, row_values), (col_key, col_values) = axes
    cells = np.full((len(row_values), len(col_values)), np.nan)  # [rows, cols]; NaN: not run
    seeds = np.zeros_like(cells, dtype=int)
    for v in variants:
        point = json.loads(v.final.options)
        i, j = row_values.index(point[row_key]), col_values.index(point[col_key])
        cells[i, j], seeds[i, j] = v.final.mean.value, v.final.n
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_FIGSIZE, dpi=_DPI)
    image = ax.imshow(cells, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    for (i, j), value in np.ndenumerate(cells):
        if not np.isnan(value):
            color = "black" if value > 0.5 else "white"
            ax.text(j, i, f"{100 * value:.0f} %\nn={seeds[i, j]}", ha="center", va="center", color=color)
    ax.set_xticks(range(len(col_values)), [str(v) for v in col_values])
    ax.set_yticks(range(len(row_values)), [str(v) for v in row_values])
    ax.set_xlabel(col_key)
    ax.set_ylabel(row_key)
    fig.colorbar(image, ax=ax, label="final mean success")
    return _save(fig, ax, path, title, rate_axis=False)


def _flag_points(
    variants: Sequence[Variant], default: Mapping[str, Any] | None
) -> tuple[str, list[tuple[Any, Variant]]] | None:
    """The one numeric flag that tells ``variants`` apart and each one's (value, variant), by value.

    ``default``: the flags of the variant without options (the default base), where known; without them that
    variant is left out. ``None`` unless two or more variants differ in one numeric flag.
    """
    points = [
        (json.loads(v.final.options) if v.final.options != "{}" else dict(default or {}), v)
        for v in variants
        if v.final.options != "{}" or default
    ]
    keys = {tuple(p) for p, _ in points}
    if len(points) < 2 or len(keys) != 1 or len(next(iter(keys))) != 1:
        return None
    (key,) = next(iter(keys))
    if not all(isinstance(p[key], (int, float)) and not isinstance(p[key], bool) for p, _ in points):
        return None
    return key, sorted(((p[key], variant) for p, variant in points), key=lambda point: point[0])


def _flag_label(key: str) -> str:
    """A flag as an axis names it: ``demos (bc.data.max-episodes)``, else the flag."""
    words = READABLE_OPTIONS.get(key)
    return f"{words.format('').strip()} ({key})" if words else key


def _draw_against_flag(ax: Axes, points: Sequence[tuple[Any, Variant]]) -> None:
    """Mean success with its 95 % interval at each value, marked with its seeds, and each seed's as a dot."""
    x = [value for value, _ in points]
    means = np.array([v.final.mean.value for _, v in points])
    bounds = np.array([_bounds(v.final) for _, v in points])  # [points, 2]
    yerr = [means - bounds[:, 0], bounds[:, 1] - means]
    ax.errorbar(x, means, yerr=yerr, fmt="o-", color=_BC_COLOR, capsize=4)
    for value, v in points:
        seeds = [row.success for row in v.final_rows]
        ax.scatter([value] * len(seeds), seeds, s=10, color="black", alpha=0.5, zorder=3)
        ax.annotate(f"n={v.final.n}", (value, v.final.mean.value), textcoords="offset points", xytext=(4, 4),
                    fontsize="small")  # fmt: skip


def plot_against_flag(
    variants: Sequence[Variant], path: Path, title: str = "", default: Mapping[str, Any] | None = None
) -> Path | None:
    """Plot final mean success (95 % interval) against the one flag that tells variants apart.

    For BC's ``bc_grid`` of one flag, e.g. success against the number of demos (the paper's BC figure).

    Args:
        variants: variants of one method on one task.
        path: the PNG to write.
        title: the figure title.
        default: the flags the variant without options (the default base) ran with, where known; without
            them that variant is left out.

    Returns:
        The path written, or ``None`` unless two or more variants differ in one numeric flag.
    """
    found = _flag_points(variants, default)
    if found is None:
        return None
    key, points = found
    fig, ax = _pyplot().subplots(figsize=_FIGSIZE, dpi=_DPI)
    _draw_against_flag(ax, points)
    ax.set_xlabel(_flag_label(key))
    ax.set_ylabel("mean success on held-out states (dots: seeds)")
    return _save(fig, ax, path, title)


def plot_tasks_against_flag(
    tasks: Sequence[tuple[str, Sequence[Variant], Mapping[str, Any] | None]], path: Path, title: str = ""
) -> Path | None:
    """Each task's ``plot_against_flag`` in a panel of one figure (the paper's BC against the demos).

    Args:
        tasks: per task its name, its BC variants and its default base's flags (``plot_against_flag``).
        path: the PNG to write.
        title: the figure title.

    Returns:
        The path written, or ``None`` unless two or more tasks have such a flag; a flag spanning ten times
        or more (5 to 100 demos) is drawn on a log axis.
    """
    panels = [(task, variants, found) for task, variants, default in tasks
              if (found := _flag_points(variants, default)) is not None]  # fmt: skip
    if len(panels) < 2:
        return None
    fig, axes, cols = _panels(len(panels))
    for i, (ax, (task, variants, (key, points))) in enumerate(zip(axes.flat, panels, strict=False)):
        _draw_against_flag(ax, points)
        values = [value for value, _ in points]
        if min(values) > 0 and max(values) >= 10 * min(values):
            ax.set_xscale("log")
            ax.set_xticks(values, [f"{value:g}" for value in values])
            ax.minorticks_off()
        ax.set_title(f"{task} ({_seeds_label(variants)})", fontsize="medium")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel("BC success (held-out states)")
        if i + cols >= len(panels):
            ax.set_xlabel(_flag_label(key))
    return _save_panels(fig, axes, len(panels), path, title)


def plot_against_base(
    points: Sequence[tuple[str, float, float]], path: Path, method: str, title: str = ""
) -> Path | None:
    """Plot each run's final success against its BC base's, one point per seed and base, with y = x.

    The paper's residual-against-base figure: how the gain depends on the base's strength. Points above the
    diagonal beat their base.

    Args:
        points: (row name, e.g. ``door (5 demos)``; the base's success; the run's final success).
        path: the PNG to write.
        method: the runs' method, for the y axis.
        title: the figure title.

    Returns:
        The path written, or ``None`` without points.
    """
    if not points:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_FIGSIZE, dpi=_DPI)
    ax.plot([0, 1], [0, 1], "--", color=_BC_COLOR, label="= its base")
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(dict.fromkeys(name for name, _, _ in points)):
        mine = [(base, run) for row, base, run in points if row == name]
        ax.scatter(*zip(*mine, strict=True), color=cycle[i % len(cycle)], label=f"{name} (n={len(mine)})")
    ax.set_xlim(-0.02, 1.02)
    ax.set_aspect("equal")
    ax.set_xlabel("BC base's success on held-out states")
    ax.set_ylabel(f"{method}'s final success")
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize="small")
    return _save(fig, ax, path, title)


def _colors(variants: Sequence[Variant]) -> list[str]:
    """Grey for BC, then matplotlib's cycle in order: a variant has the same colour in every figure."""
    cycle = _pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    colors, index = [], 0
    for v in variants:
        colors.append(_BC_COLOR if v.is_bc else cycle[index % len(cycle)])
        index += not v.is_bc
    return colors


def _seeds_label(variants: Sequence[Variant]) -> str:
    """``3 seeds``, or ``2-3 seeds`` where the lines stand on different numbers (a sweep under way)."""
    counts = sorted({v.final.n for v in variants})
    text = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    return f"{text} seed{'s' if counts[-1] > 1 else ''}"


def _name(agg: Aggregate, method: str = "") -> str:
    """A line's name in a legend: its method with its grid point in words (``td3-fast (5 demos)``)."""
    words = options_in_words(agg.options)
    return f"{method or agg.method} ({words})" if words else method or agg.method


def _legend(agg: Aggregate) -> str:
    return f"{_name(agg)} (n={agg.n})"
