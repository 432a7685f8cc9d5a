"""A self-contained HTML report of a BC + residual experiment: the curve, the success table, a video.

``write_report`` writes ``index.html`` next to ``curve.png`` (evaluation success against frames, with the 95 %
Wilson band and the BC base as a reference line) and an optional side-by-side MP4 of the base and the residual
agent on the same held-out state. Nothing is loaded from the network: the page works offline.
"""

from __future__ import annotations

import html
import platform
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rrlfd.envs import Policy, make_env, run_episode
from rrlfd.eval.stats import PairedComparison
from rrlfd.eval.video import side_by_side, write_video

CURVE_FILE = "curve.png"
VIDEO_FILE = "base_vs_residual.mp4"


def plot_curve(
    evaluations: Sequence[Mapping[str, Any]],
    path: Path,
    base: Mapping[str, Any] | None = None,
    title: str = "",
) -> Path:
    """Plot evaluation success against training frames with 95 % bands.

    Args:
        evaluations: dicts with ``frames``, ``success_rate`` and ``ci95`` (the residual run's history).
        path: the PNG to write.
        base: the base policy's evaluation (``success_rate``, ``ci95``), drawn as a horizontal reference.
        title: the figure title.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = [e["frames"] for e in evaluations]
    rates = [e["success_rate"] for e in evaluations]
    lows = [e["ci95"][0] for e in evaluations]
    highs = [e["ci95"][1] for e in evaluations]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.fill_between(frames, lows, highs, color="tab:blue", alpha=0.2, linewidth=0)
    ax.plot(frames, rates, "o-", color="tab:blue", label="residual (base + mean residual)")
    if base is not None:
        ax.axhspan(base["ci95"][0], base["ci95"][1], color="tab:gray", alpha=0.15, linewidth=0)
        ax.axhline(base["success_rate"], color="tab:gray", linestyle="--", label="BC base")
        # Before any learning the agent is its base: the curve starts from the base's evaluation.
        rate, (low, high) = base["success_rate"], base["ci95"]
        ax.errorbar([0], [rate], yerr=[[rate - low], [high - rate]], fmt="s", color="tab:gray", capsize=3)
    ax.set_xlim(left=-0.02 * max(frames, default=1))
    ax.set_xlabel("training frames (env steps)")
    ax.set_ylabel("success rate on held-out states")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


@dataclass
class Comparison:
    """A filmed episode of the base and of the residual agent from the same initial state."""

    seed: int
    base_success: bool
    residual_success: bool
    path: Path


def film_comparison(
    task: str,
    env_kwargs: Mapping[str, Any],
    base_factory: Callable[[], Policy],
    residual_factory: Callable[[], Policy],
    seeds: Sequence[int],
    path: Path,
    base_success: Mapping[int, bool] | None = None,
    residual_success: Mapping[int, bool] | None = None,
) -> Comparison:
    """Film the base and the residual agent side by side on one held-out state.

    The seed is the first of ``seeds`` on which the base failed and the residual succeeded (by the per-episode
    results given), else the first seed.

    Args:
        task: the task.
        env_kwargs: ``make_env`` keyword arguments of the policies.
        base_factory: builds the base policy.
        residual_factory: builds the residual agent.
        seeds: candidate seeds (the evaluation's).
        path: the MP4 to write.
        base_success: per-seed success of the base's evaluation.
        residual_success: per-seed success of the residual's evaluation.

    Returns:
        Which seed was filmed and how each policy did.
    """
    seed = seeds[0]
    if base_success is not None and residual_success is not None:
        for s in seeds:
            if not base_success.get(s, True) and residual_success.get(s, False):
                seed = s
                break
    env = make_env(task, render_mode="rgb_array", **env_kwargs)
    try:
        base = run_episode(env, base_factory(), seed, record_frames=True)
        residual = run_episode(env, residual_factory(), seed, record_frames=True)
    finally:
        env.close()
    write_video(path, side_by_side(base.frames, residual.frames))
    return Comparison(seed, base.success, residual.success, path)


def _fmt_rate(result: Mapping[str, Any] | None) -> str:
    if result is None:
        return "–"
    low, high = result["ci95"]
    return f"{100 * result['success_rate']:.0f} % <span class=ci>[{100 * low:.0f}, {100 * high:.0f}]</span>"


def write_report(
    out_dir: Path,
    *,
    title: str,
    task: str,
    base: Mapping[str, Any],
    residual: Mapping[str, Any],
    evaluations: Sequence[Mapping[str, Any]],
    stages: Mapping[str, float],
    comparison: Comparison | None = None,
    paired: PairedComparison | None = None,
    settings: Mapping[str, Any] | None = None,
    links: Mapping[str, Path] | None = None,
) -> Path:
    """Write ``out_dir/index.html`` (and ``curve.png``).

    Args:
        out_dir: the report directory.
        title: the page title.
        task: the task name.
        base: the BC base's evaluation (``success_rate``, ``ci95``, ``episodes``, ``mean_success_length``).
        residual: the residual agent's final evaluation (same keys).
        evaluations: the residual run's evaluation history (for the curve).
        stages: seconds per pipeline stage, in order.
        comparison: the filmed side-by-side episode, if any.
        paired: the episode-by-episode comparison of base and residual on the same states, if known.
        settings: key settings to list (demos, image size, frames, ...).
        links: files to link (run directories, CSVs), shown relative to the report.

    Returns:
        The path of ``index.html``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    plot_curve(evaluations, out_dir / CURVE_FILE, base=base, title=f"{task}: residual RL on a frozen BC base")
    page = _page(
        title,
        task,
        results=_result_rows({"BC base": base, "BC + residual (DMPO)": residual}),
        paired=_paired_paragraph(paired),
        video=_video_section(comparison, out_dir),
        stages=_stage_rows(stages),
        settings=_setting_rows(settings or {}),
        links=_link_items(links or {}, out_dir),
    )
    index = out_dir / "index.html"
    index.write_text(page)
    return index


def _row(*cells: str) -> str:
    """One table row of already escaped cells."""
    return "<tr>" + "".join(f"<td>{cell}</td>" for cell in cells) + "</tr>"


def _result_rows(results: Mapping[str, Mapping[str, Any]]) -> str:
    """The success table's rows, one per policy (name → evaluation); the rows leave out ``</tr>``."""
    return "".join(
        f"<tr><td>{name}</td><td>{_fmt_rate(r)}</td><td>{r.get('episodes', '')}</td><td>{_fmt_len(r)}</td>"
        for name, r in results.items()
    )


def _stage_rows(stages: Mapping[str, float]) -> str:
    """A row of seconds per stage, then the total."""
    rows = "".join(_row(html.escape(k), f"{v:.0f} s") for k, v in stages.items())
    return rows + _row("<b>total</b>", f"<b>{sum(stages.values()):.0f} s</b>")


def _setting_rows(settings: Mapping[str, Any]) -> str:
    return "".join(_row(html.escape(str(k)), html.escape(str(v))) for k, v in settings.items())


def _link_items(links: Mapping[str, Path], out_dir: Path) -> str:
    """A list item per file, linked relative to the report."""
    esc = html.escape
    return "".join(
        f'<li><a href="{esc(_relative(p, out_dir))}">{esc(name)}</a></li>' for name, p in links.items()
    )


def _paired_paragraph(paired: PairedComparison | None) -> str:
    if paired is None:
        return ""
    return (
        f"<p>On the same states the residual solved <b>{paired.gained}</b> that the base failed and "
        f"failed <b>{paired.lost}</b> that the base solved (exact sign test, two-sided p = "
        f"{paired.p_value:.3f}).</p>"
    )


def _video_section(comparison: Comparison | None, out_dir: Path) -> str:
    if comparison is None:
        return ""
    return (
        f"<h2>Base (left) and residual (right) from the same held-out state (seed {comparison.seed})</h2>"
        f"<p>base: {'success' if comparison.base_success else 'failure'}, residual: "
        f"{'success' if comparison.residual_success else 'failure'}</p>"
        f'<video controls loop src="{html.escape(_relative(comparison.path, out_dir))}" width="520"></video>'
    )


def _page(
    title: str, task: str, *, results: str, paired: str, video: str, stages: str, settings: str, links: str
) -> str:
    """The whole HTML page around its parts (each already HTML)."""
    esc = html.escape
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 900px; margin: 2em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}
td, th {{ border-bottom: 1px solid #ddd; padding: 0.3em 1em 0.3em 0; text-align: left; }}
.ci {{ color: #777; font-size: 90%; }}
</style></head><body>
<h1>{esc(title)}</h1>
<p>Task <b>{esc(task)}</b>. Success rates on the fixed held-out initial states with 95 % Wilson intervals.
Generated {when} on {esc(platform.node())} ({esc(platform.processor() or platform.machine())}).</p>
<table><tr><th>policy</th><th>success</th><th>episodes</th><th>mean length of successes</th></tr>
{results}</table>
{paired}
<img src="{CURVE_FILE}" alt="evaluation success against training frames" width="640">
{video}
<h2>Time per stage</h2><table>{stages}</table>
<h2>Settings</h2><table>{settings}</table>
<h2>Files</h2><ul>{links}</ul>
</body></html>
"""


def _fmt_len(result: Mapping[str, Any]) -> str:
    value = result.get("mean_success_length")
    return "–" if value is None else f"{value:.0f} steps"


def _relative(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(Path(path).resolve(), Path(start).resolve())
