"""The one page builder: its sections, escaping, totals, relative links and optional parts."""

from __future__ import annotations

from pathlib import Path

from rrlfd.eval.report import (
    Comparison,
    fmt_interval,
    image,
    links_section,
    paired_paragraph,
    section,
    settings_section,
    stages_section,
    table,
    video_section,
    write_page,
)
from rrlfd.eval.stats import PairedComparison


def test_a_page_has_its_escaped_title_and_its_sections_in_order(tmp_path: Path) -> None:
    out = tmp_path / "report"
    index = write_page(
        out, "Pick <demo>", "Intro &amp; more.", [section("First", "<p>a</p>"), "", "<p>b</p>"]
    )
    page = index.read_text()
    assert index == out / "index.html"
    assert "<title>Pick &lt;demo&gt;</title>" in page and "<h1>Pick &lt;demo&gt;</h1>" in page
    assert "<p>Intro &amp; more. Generated " in page
    assert page.index("<h2>First</h2><p>a</p>") < page.index("<p>b</p>")
    assert "http" not in page  # nothing from the network: it works offline


def test_tables_escape_the_header_and_take_html_cells() -> None:
    cells = [["BC base", fmt_interval(0.4, 0.3, 0.5), "100"], ["x", fmt_interval(0.8, None, None), "–"]]
    html = table(["policy", "success <95 %>", "episodes"], cells)
    assert "<tr><th>policy</th><th>success &lt;95 %&gt;</th><th>episodes</th></tr>" in html
    assert "<tr><td>BC base</td><td>40 % <span class=ci>[30, 50]</span></td><td>100</td></tr>" in html
    assert "<tr><td>x</td><td>80 %</td><td>–</td></tr>" in html


def test_intervals_in_percent_or_as_probabilities_with_or_without_markup() -> None:
    assert fmt_interval(0.81, 0.62, 0.94, percent=False) == "0.81 <span class=ci>[0.62, 0.94]</span>"
    assert fmt_interval(0.4, 0.3, 0.5, markup=False) == "40 % [30, 50]"


def test_the_quickstarts_sections(tmp_path: Path) -> None:
    out = tmp_path / "report"
    stages = stages_section({"bc": 12.3, "rl & eval": 40.6})
    rows = "<tr><td>bc</td><td>12 s</td></tr><tr><td>rl &amp; eval</td><td>41 s</td></tr>"
    assert (
        stages
        == f"<h2>Time per stage</h2><table>{rows}<tr><td><b>total</b></td><td><b>53 s</b></td></tr></table>"
    )
    settings = settings_section({"demos": 3, "size<": "a&b"})
    assert "<tr><td>demos</td><td>3</td></tr><tr><td>size&lt;</td><td>a&amp;b</td></tr>" in settings
    links = links_section({"bc run": tmp_path / "bc", "evals": out / "evals.csv"}, out)
    assert '<li><a href="../bc">bc run</a></li><li><a href="evals.csv">evals</a></li>' in links
    paired = paired_paragraph(PairedComparison(gained=12, lost=3, p_value=0.0123))
    assert "solved <b>12</b> that the base failed and failed <b>3</b>" in paired and "p = 0.012)" in paired
    assert settings_section({}) == "<h2>Settings</h2><table></table>"
    assert links_section({}, out) == "<h2>Files</h2><ul></ul>"


def test_images_and_videos_are_linked_relative_to_the_page(tmp_path: Path) -> None:
    out = tmp_path / "report"
    assert image(out / "figures" / "a.png", out, "a <b>") == (
        '<p><img src="figures/a.png" alt="a &lt;b&gt;" width="640"></p>'
    )
    film = Comparison(seed=7, base_success=False, residual_success=True, path=out / "v.mp4")
    video = video_section(film, out, "BC", "residual c=0.1")
    assert "(seed 7)</h3><p>BC: failure, residual c=0.1: success</p>" in video
    assert '<video controls loop src="v.mp4" width="520"></video>' in video


def test_optional_parts_are_left_out() -> None:
    assert paired_paragraph(None) == "" and video_section(None, Path("."), "BC", "x") == ""
