"""The HTML report: its sections, escaping, totals and relative links."""

from __future__ import annotations

from pathlib import Path

from rrlfd.eval.report import CURVE_FILE, Comparison, write_report
from rrlfd.eval.stats import PairedComparison

BASE = {"success_rate": 0.4, "ci95": (0.3, 0.5), "episodes": 100, "mean_success_length": 55.2}
RESIDUAL = {"success_rate": 0.8, "ci95": (0.7, 0.88), "episodes": 100, "mean_success_length": None}
EVALUATIONS = [
    {"frames": 1000, "success_rate": 0.5, "ci95": (0.4, 0.6)},
    {"frames": 2000, "success_rate": 0.8, "ci95": (0.7, 0.88)},
]


def report(out: Path, **kwargs: object) -> str:
    index = write_report(
        out,
        title="Pick <demo>",
        task="pick",
        base=BASE,
        residual=RESIDUAL,
        evaluations=EVALUATIONS,
        stages={"bc": 12.3, "rl & eval": 40.6},
        **kwargs,  # type: ignore[arg-type]
    )
    assert index == out / "index.html" and (out / CURVE_FILE).is_file()
    return index.read_text()


def test_full_report_has_every_section(tmp_path: Path) -> None:
    out = tmp_path / "report"
    page = report(
        out,
        comparison=Comparison(seed=7, base_success=False, residual_success=True, path=out / "v.mp4"),
        paired=PairedComparison(gained=12, lost=3, p_value=0.0123),
        settings={"demos": 3, "size<": "a&b"},
        links={"bc run": tmp_path / "bc", "evals": out / "evals.csv"},
    )
    assert "<title>Pick &lt;demo&gt;</title>" in page and "<h1>Pick &lt;demo&gt;</h1>" in page
    assert "<td>BC base</td><td>40 % <span class=ci>[30, 50]</span></td><td>100</td><td>55 steps</td>" in page
    assert (
        "<td>BC + residual (DMPO)</td><td>80 % <span class=ci>[70, 88]</span></td><td>100</td><td>–</td>"
        in page
    )
    assert "solved <b>12</b> that the base failed and failed <b>3</b>" in page and "p = 0.012)" in page
    assert "(seed 7)</h2><p>base: failure, residual: success</p>" in page
    assert '<video controls loop src="v.mp4" width="520"></video>' in page
    stages = "<tr><td>bc</td><td>12 s</td></tr><tr><td>rl &amp; eval</td><td>41 s</td></tr>"
    assert stages + "<tr><td><b>total</b></td><td><b>53 s</b></td></tr>" in page
    assert "<tr><td>demos</td><td>3</td></tr><tr><td>size&lt;</td><td>a&amp;b</td></tr>" in page
    assert '<li><a href="../bc">bc run</a></li><li><a href="evals.csv">evals</a></li>' in page


def test_optional_sections_are_left_out(tmp_path: Path) -> None:
    page = report(tmp_path)
    assert "<video" not in page and "sign test" not in page
    assert "<h2>Settings</h2><table></table>" in page and "<h2>Files</h2><ul></ul>" in page
