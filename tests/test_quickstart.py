"""The quickstart pipeline end to end at the ``tiny`` preset: every artifact exists and reads back."""

from __future__ import annotations

import csv
import json
import re

import imageio.v3 as iio
import pytest

from rrlfd.commands.quickstart import Args, run
from rrlfd.data import open_dataset
from rrlfd.errors import ConfigError
from rrlfd.experiments.quickstart import QUICKSTART_PRESETS, residual_inputs
from rrlfd.experiments.results import RESULTS_MD, curve_file, video_file
from rrlfd.experiments.table import RESULTS_FILE, read_rows


def test_tiny_quickstart_writes_every_artifact_and_reuses_them(tmp_path, capsys):
    out = tmp_path / "qs"
    summary = run(Args(task="pick", out=out, preset="tiny", workers=1, progress=False))

    # The summary line: both success rates, the frame budget, the time and the report.
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["frames"] == summary["frames"] == 200
    for key in ("bc_success", "residual_success"):
        assert 0.0 <= printed[key] <= 1.0
    assert set(printed["stages"]) == {
        "collect demos",
        "train BC",
        "evaluate BC",
        "train + evaluate residual",
        "report",
    }
    assert printed["seconds"] > 0
    assert json.loads((out / "summary.json").read_text()) == printed

    # 1. demos, 2. BC checkpoint, 3. BC evaluation.
    with open_dataset(out / "demos.h5", task="pick", image_size=32) as reader:
        assert len(reader) == 2
    assert (out / "bc" / "summary.json").is_file()
    bc_eval = next((out / "bc" / "eval").glob("*/summary.json"))
    assert json.loads(bc_eval.read_text())["episodes"] == 2
    with (bc_eval.parent / "episodes.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 2
    # 4-5. residual training with its evaluations at frames 100 and 200 (the BC evaluation is frame 0).
    evaluations = json.loads((out / "residual" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in evaluations] == [100, 200]
    # Base and residual compared state by state: at most the 2 evaluated states can differ.
    assert printed["paired"]["gained"] + printed["paired"]["lost"] <= 2
    assert 0.0 < printed["paired"]["p_value"] <= 1.0
    # 6. the report: its results table (BC, then the residual's evaluations), written as `rrlfd results`
    # writes one: page, tables, curve and a readable side-by-side video.
    rows = read_rows(out / "report" / RESULTS_FILE)
    assert [(r.method, r.frames, r.run) for r in rows] == [
        ("bc", 0, "../bc"),
        ("residual", 100, "../residual"),
        ("residual", 200, "../residual"),
    ]
    assert rows[-1].success == printed["residual_success"] and rows[0].success == printed["bc_success"]
    index = (out / "report" / "index.html").read_text()
    assert curve_file("pick") in index and video_file("pick") in index and "sign test" in index
    for src in re.findall(r'src="([^"]+)"', index):  # the figures and the video
        assert (out / "report" / src).stat().st_size > 0
    assert "| residual | 1 (Wilson CI) | 200 |" in (out / "report" / RESULTS_MD).read_text()
    assert (out / "report" / curve_file("pick")).stat().st_size > 0
    frames = iio.imread(out / "report" / video_file("pick"))
    assert frames.ndim == 4 and len(frames) > 1

    # Running again reuses every training stage instead of repeating it.
    again = run(Args(task="pick", out=out, preset="tiny", workers=1, progress=False))
    assert again["bc_success"] == summary["bc_success"]
    assert again["residual_success"] == summary["residual_success"]
    stages = json.loads((out / "stages.json").read_text())
    assert all(stages[name]["reused"] for name in ("collect demos", "train BC", "evaluate BC"))
    assert stages["train + evaluate residual"]["reused"]


def test_adroit_quickstart_needs_an_expert(tmp_path):
    with pytest.raises(ConfigError, match="--expert"):
        run(Args(task="door", out=tmp_path / "qs", preset="tiny", progress=False))


def test_eval_every_the_residual_inputs_and_the_learner_reach_the_residual_run(tmp_path):
    args = Args(
        task="pick", out=tmp_path / "qs", preset="tiny", eval_every=200, visible_state="full",
        base_features=False, workers=1, progress=False, learner="td3",
    )  # fmt: skip
    run(args)
    evaluations = json.loads((tmp_path / "qs" / "residual" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in evaluations] == [200]  # the tiny preset alone evaluates at 100 and 200
    meta = json.loads((tmp_path / "qs" / "residual" / "checkpoints" / "final.json").read_text())
    assert meta["visible_state"] == "full"  # the tiny preset alone sees the robot only
    assert meta["base_features"] is False  # and the features
    summary = json.loads((tmp_path / "qs" / "summary.json").read_text())
    assert summary["residual_inputs"] == "base action + robot state + object positions (privileged)"
    assert summary["learner"] == "td3" and summary["residual_preset"] == "tiny"  # the flag reached the run
    assert meta["learner"] == "td3"
    index = (tmp_path / "qs" / "report" / "index.html").read_text()
    assert "object positions (privileged)" in index and "TD3, preset tiny" in index
    rows = read_rows(tmp_path / "qs" / "report" / RESULTS_FILE)
    assert [(r.method, r.frames) for r in rows] == [("bc", 0), ("residual-td3", 200)]


@pytest.mark.parametrize(
    ("visible_state", "base_features", "suite", "expected"),
    [
        (None, None, "ur5", ("robot", True)),  # the paper's inputs
        (None, None, "adroit", ("robot", True)),
        ("full", False, "ur5", ("full", False)),  # the original's full-state residual
        ("full", None, "ur5", ("full", True)),
        (None, False, "adroit", ("robot", False)),
    ],
)
def test_the_cpu_preset_shows_the_residual_the_papers_inputs_unless_told(
    visible_state, base_features, suite, expected
):
    assert residual_inputs(visible_state, base_features, QUICKSTART_PRESETS["cpu"], suite) == expected
