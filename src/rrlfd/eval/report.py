"""The one HTML page builder of every report (``rrlfd results`` and the quickstart), and its video.

A page is a head with its style, a title, an intro paragraph and sections. Each function here returns one
part as HTML, escaping whatever text it is given, and ``write_page`` joins them into ``index.html``.
``film_comparison`` films two policies side by side on one held-out state for a page's video section.
Images and videos are linked relative to the page and nothing is loaded from the network: it works offline.
"""

from __future__ import annotations

import html
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rrlfd.envs import Policy, make_env, run_episode
from rrlfd.eval.stats import PairedComparison
from rrlfd.eval.video import side_by_side, write_video

INDEX_FILE = "index.html"
_IMAGE_WIDTH = 640
_VIDEO_WIDTH = 520
_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 960px; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
td, th { border-bottom: 1px solid #ddd; padding: 0.3em 1em 0.3em 0; text-align: left; }
.ci { color: #777; font-size: 90%; }
"""


@dataclass
class Comparison:
    """A filmed episode of two policies (the base and another) from the same initial state."""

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
    """Film the base and the other policy side by side on one held-out state.

    The seed is the first of ``seeds`` on which the base failed and the other policy succeeded (by the
    per-episode results given), else the first seed.

    Args:
        task: the task.
        env_kwargs: ``make_env`` keyword arguments of the policies.
        base_factory: builds the base policy (filmed on the left).
        residual_factory: builds the other policy (filmed on the right).
        seeds: candidate seeds (the evaluation's).
        path: the MP4 to write.
        base_success: per-seed success of the base's evaluation.
        residual_success: per-seed success of the other policy's evaluation.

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


def fmt_interval(
    value: float, low: float | None, high: float | None, *, percent: bool = True, markup: bool = True
) -> str:
    """A value with its 95 % interval: ``40 % [30, 50]`` (a rate), ``0.81 [0.62, 0.94]`` (``percent=False``).

    Args:
        value: the estimate.
        low: the interval's lower end (``None``: no interval shown).
        high: its upper end.
        percent: show a rate in percent, else a number with two decimals.
        markup: the interval in a grey ``<span>`` (HTML), else plain text (markdown).
    """
    scale, digits, unit = (100, 0, " %") if percent else (1, 2, "")
    text = f"{scale * value:.{digits}f}{unit}"
    if low is None or high is None:
        return text
    ci = f"[{scale * low:.{digits}f}, {scale * high:.{digits}f}]"
    return f"{text} <span class=ci>{ci}</span>" if markup else f"{text} {ci}"


_MINUTE_LIMIT_S = 120  # wall times below this are shown in seconds, below _HOUR_LIMIT_S in minutes
_HOUR_LIMIT_S = 7200


def fmt_seconds(seconds: float) -> str:
    """A wall time in seconds, minutes or hours, whichever reads best."""
    if seconds < _MINUTE_LIMIT_S:
        return f"{seconds:.0f} s"
    if seconds < _HOUR_LIMIT_S:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A table with a header row; the header is text (escaped), the cells are already HTML."""
    head = "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"
    return f"<table>{head}{''.join(_row(*cells) for cells in rows)}</table>"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """The markdown lines of a table (the cells are text)."""
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def section(heading: str, body: str) -> str:
    """A titled section (the heading is text, the body HTML)."""
    return f"<h2>{html.escape(heading)}</h2>{body}"


def image(path: Path, out_dir: Path, alt: str) -> str:
    """An image linked relative to the page in ``out_dir``."""
    src = html.escape(relative(path, out_dir))
    return f'<p><img src="{src}" alt="{html.escape(alt)}" width="{_IMAGE_WIDTH}"></p>'


def video_section(comparison: Comparison | None, out_dir: Path, base: str, other: str) -> str:
    """The side-by-side video with which seed it shows and how each side did ("" without a video).

    Args:
        comparison: the filmed episode.
        out_dir: the page's directory (the video is linked relative to it).
        base: the left policy's name.
        other: the right policy's name.
    """
    if comparison is None:
        return ""
    esc, outcome = html.escape, ("failure", "success")
    return (
        f"<h3>{esc(base)} (left) and {esc(other)} (right) from the same held-out state "
        f"(seed {comparison.seed})</h3>"
        f"<p>{esc(base)}: {outcome[comparison.base_success]}, {esc(other)}: "
        f"{outcome[comparison.residual_success]}</p>"
        f'<video controls loop src="{esc(relative(comparison.path, out_dir))}" '
        f'width="{_VIDEO_WIDTH}"></video>'
    )


def paired_paragraph(paired: PairedComparison | None) -> str:
    """The episode-by-episode comparison of base and residual in words ("" if not known)."""
    if paired is None:
        return ""
    return (
        f"<p>On the same states the residual solved <b>{paired.gained}</b> that the base failed and "
        f"failed <b>{paired.lost}</b> that the base solved (exact sign test, two-sided p = "
        f"{paired.p_value:.3f}).</p>"
    )


def stages_section(stages: Mapping[str, float]) -> str:
    """The seconds of each pipeline stage, then the total."""
    rows = "".join(_row(html.escape(k), f"{v:.0f} s") for k, v in stages.items())
    total = _row("<b>total</b>", f"<b>{sum(stages.values()):.0f} s</b>")
    return section("Time per stage", f"<table>{rows}{total}</table>")


def settings_section(settings: Mapping[str, Any]) -> str:
    """A two-column table of settings (name, value)."""
    rows = "".join(_row(html.escape(str(k)), html.escape(str(v))) for k, v in settings.items())
    return section("Settings", f"<table>{rows}</table>")


def links_section(links: Mapping[str, Path], out_dir: Path) -> str:
    """A list of files (name -> path), linked relative to the page in ``out_dir``."""
    esc = html.escape
    items = "".join(
        f'<li><a href="{esc(relative(p, out_dir))}">{esc(name)}</a></li>' for name, p in links.items()
    )
    return section("Files", f"<ul>{items}</ul>")


def page(title: str, intro: str, sections: Sequence[str]) -> str:
    """The whole HTML page: head and style, the title, the intro (HTML) and the sections (HTML), in order."""
    esc = html.escape
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join(part for part in sections if part)
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>{_STYLE}</style></head><body>
<h1>{esc(title)}</h1>
<p>{intro} Generated {when}.</p>
{body}
</body></html>
"""


def write_page(out_dir: Path, title: str, intro: str, sections: Sequence[str]) -> Path:
    """Write ``page(...)`` to ``out_dir/index.html``; returns its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    index = out_dir / INDEX_FILE
    index.write_text(page(title, intro, sections))
    return index


def relative(path: Path, start: Path) -> str:
    """``path`` relative to the directory ``start``, for links that survive moving the whole folder."""
    return os.path.relpath(Path(path).resolve(), Path(start).resolve())


def _row(*cells: str) -> str:
    """One table row of already escaped cells."""
    return "<tr>" + "".join(f"<td>{cell}</td>" for cell in cells) + "</tr>"
