"""The quickstart: its report of hand-written results, and the whole pipeline at the ``tiny`` preset."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from pathlib import Path

import imageio.v3 as iio
import pytest
import yaml

from rrlfd import runs
from rrlfd.cli import main
from rrlfd.commands.quickstart import Args, run
from rrlfd.data import open_dataset
from rrlfd.envs import EpisodeResult, get_task
from rrlfd.errors import ConfigError
from rrlfd.eval.protocol import EvalResult
from rrlfd.eval.stats import PairedComparison
from rrlfd.experiments.quickstart import (
    QUICKSTART_PRESETS,
    QuickstartPlan,
    _Stages,
    paired_comparison,
    report_stage,
    residual_inputs,
)
from rrlfd.experiments.results import RESULTS_MD, curve_file, video_file
from rrlfd.experiments.table import RESULTS_FILE, read_rows

# Ten held-out states (seeds 5000-5009), written by hand: BC solves the first four; the residual loses the
# first of them and gains five (5004-5008); both solve 5001-5003, neither 5009. At 100 frames it solved six.
BC_SUCCESS = [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]
RESIDUAL_100 = [1, 1, 1, 0, 1, 1, 1, 0, 0, 0]
RESIDUAL_200 = [0, 1, 1, 1, 1, 1, 1, 1, 1, 0]
# The exact two-sided sign test of 5 gained against 1 lost: 2 * P(X <= 1), X ~ Binomial(6, 1/2).
P_5_1 = 2 * (math.comb(6, 0) + math.comb(6, 1)) / 2**6  # 0.21875
# Their Wilson 95 % intervals: 4/10 [0.168, 0.687], 6/10 [0.313, 0.832], 8/10 [0.490, 0.943].


def _save_evaluation(successes: list[int], out_dir: Path) -> dict:
    """Write an evaluation of the held-out states with these successes as the protocol does; its summary."""
    episodes = [
        EpisodeResult(seed=5000 + i, success=bool(s), length=60 if s else 100, total_reward=float(s),
                      seconds=1.0, terminated=bool(s))
        for i, s in enumerate(successes)
    ]  # fmt: skip
    return EvalResult("pick", episodes, seconds=10.0).save(out_dir)


def _residual_run(res_dir: Path) -> None:
    """Write a residual run's evaluations (``evaluations.json`` and their files) as the trainer does."""
    records = []
    for frames, successes in ((100, RESIDUAL_100), (200, RESIDUAL_200)):
        eval_dir = res_dir / "eval" / f"residual_{frames:09d}"
        summary = _save_evaluation(successes, eval_dir)
        keys = ("success_rate", "ci95", "mean_success_length", "episodes")
        eval_record = {key: summary[key] for key in keys}
        records.append({"frames": frames, **eval_record, "eval_dir": str(eval_dir.relative_to(res_dir))})
    runs.write_json(res_dir / "evaluations.json", {"evaluations": records})


def test_the_report_shows_the_hand_written_results_and_their_sign_test(tmp_path):
    out = tmp_path / "qs"
    plan = QuickstartPlan(
        spec=get_task("pick"), out=out, sizes=QUICKSTART_PRESETS["tiny"], expert=None, seed=0, workers=1,
        progress=False,
    )  # fmt: skip
    # Without a BC run directory the report films nothing: only the numbers are under test here.
    bc_eval = _save_evaluation(BC_SUCCESS, tmp_path / "bc_eval")
    _residual_run(out / "residual")
    stages = _Stages(out)
    seconds = {"collect demos": 5, "train BC": 30, "evaluate BC": 12, "train + evaluate residual": 75}
    stages.times = {name: {"seconds": s, "reused": False} for name, s in seconds.items()}

    summary = report_stage(plan, out / "bc", bc_eval, stages)

    assert summary["paired"] == {"gained": 5, "lost": 1, "p_value": P_5_1}
    assert (summary["bc_success"], summary["residual_success"], summary["frames"]) == (0.4, 0.8, 200)
    report = out / "report"
    rows = read_rows(report / RESULTS_FILE)
    assert [(r.method, r.frames, r.success, r.episodes, r.wall_s) for r in rows] == [
        ("bc", 0, 0.4, 10, 30 + 12),  # BC's time: training and evaluation
        ("residual", 100, 0.6, 10, 75),
        ("residual", 200, 0.8, 10, 75),
    ]
    assert [r.success_length for r in rows] == [60.0] * 3
    # One seed each: the intervals are the runs' Wilson intervals, in whole percent.
    md = (report / RESULTS_MD).read_text()
    assert "| bc | 1 (Wilson CI) | 0 | 40 % [17, 69] | 40 % [17, 69] | – | 42 s |" in md
    assert "| residual | 1 (Wilson CI) | 200 | 80 % [49, 94] | 80 % [49, 94] | 1.00 | 75 s |" in md
    index = Path(summary["report"]).read_text()
    assert index == (report / "index.html").read_text()
    cells = re.findall(r"<tr>(.*?)</tr>", index)
    ci = "<span class=ci>"
    assert (
        f"<td>bc</td><td>1 (Wilson CI)</td><td>0</td><td>40 % {ci}[17, 69]</span></td>"
        f"<td>40 % {ci}[17, 69]</span></td><td>–</td><td>42 s</td>"
    ) in cells
    assert (
        f"<td>residual</td><td>1 (Wilson CI)</td><td>200</td><td>80 % {ci}[49, 94]</span></td>"
        f"<td>80 % {ci}[49, 94]</span></td><td>1.00</td><td>75 s</td>"
    ) in cells
    assert (
        "the residual solved <b>5</b> that the base failed and failed <b>1</b> that the base solved "
        "(exact sign test, two-sided p = 0.219)"
    ) in index
    assert "<td>train + evaluate residual</td><td>75 s</td>" in cells
    assert "<video" not in index


def test_the_paired_comparison_reads_the_base_summarys_seeds_and_needs_per_state_results():
    residual = {5000 + i: bool(s) for i, s in enumerate(RESIDUAL_200)}
    base = {"per_seed_success": {str(5000 + i): bool(s) for i, s in enumerate(BC_SUCCESS)}}  # JSON keys
    assert paired_comparison(base, residual) == PairedComparison(5, 1, P_5_1)
    # Only the states both were evaluated on count: without 5000 (the lost one), 5 gained and 0 lost.
    del residual[5000]
    assert paired_comparison(base, residual) == PairedComparison(5, 0, 2 * math.comb(5, 0) / 2**5)
    assert paired_comparison({"success_rate": 0.4}, residual) is None  # a summary without per-state results
    assert paired_comparison(base, {}) is None


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


# At 2 states the exact two-sided sign test is 2 * 1/4 = 0.5 when both flip the same way, else 1 (capped).
_P_VALUE_OF_TWO_STATES = {(2, 0): 0.5, (0, 2): 0.5, (1, 1): 1.0, (1, 0): 1.0, (0, 1): 1.0, (0, 0): 1.0}
# The Wilson 95 % intervals of 0, 1 and 2 successes in 2 episodes, in whole percent: [0, 0.658],
# [0.095, 0.905], [0.342, 1].
_WILSON_OF_TWO = {0.0: "[0, 66]", 0.5: "[9, 91]", 1.0: "[34, 100]"}


def test_tiny_quickstart_writes_every_artifact_and_reuses_them(tmp_path, capsys):
    out = tmp_path / "qs"
    argv = ["quickstart", "--task", "pick", "--preset", "tiny", "--out", str(out), "--workers", "1"]
    assert main([*argv, "--no-progress"]) == 0

    # The summary line: both success rates, the frame budget, the time and the report.
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["frames"] == 200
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
    bc_episodes = _csv_rows(bc_eval.parent / "episodes.csv")
    bc_success = {row["seed"]: row["success"] == "1" for row in bc_episodes}
    assert list(bc_success) == ["5000", "5001"]  # the held-out states
    assert printed["bc_success"] == sum(bc_success.values()) / 2
    # 4-5. residual training with its evaluations at frames 100 and 200 (the BC evaluation is frame 0).
    evaluations = json.loads((out / "residual" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in evaluations] == [100, 200]
    residual_episodes = _csv_rows(out / "residual" / evaluations[-1]["eval_dir"] / "episodes.csv")
    residual_success = {row["seed"]: row["success"] == "1" for row in residual_episodes}
    assert list(residual_success) == list(bc_success)
    assert (
        printed["residual_success"] == evaluations[-1]["success_rate"] == sum(residual_success.values()) / 2
    )
    # Base and residual compared state by state, from the two evaluations' files.
    gained = sum(residual_success[s] and not bc_success[s] for s in bc_success)
    lost = sum(bc_success[s] and not residual_success[s] for s in bc_success)
    p_value = _P_VALUE_OF_TWO_STATES[gained, lost]
    assert printed["paired"] == {"gained": gained, "lost": lost, "p_value": p_value}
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
    assert curve_file("pick") in index and video_file("pick") in index
    assert f"<b>{gained}</b> that the base failed and failed <b>{lost}</b>" in index
    assert f"two-sided p = {p_value:.3f}" in index
    rates = (printed["bc_success"], printed["residual_success"])
    bc, residual = (f"{100 * rate:.0f} % {_WILSON_OF_TWO[rate]}" for rate in rates)
    cells = re.findall(r"<tr>(.*?)</tr>", index.replace("<span class=ci>", "").replace("</span>", ""))
    assert f"<td>bc</td><td>1 (Wilson CI)</td><td>0</td><td>{bc}</td><td>{bc}</td>" in cells[1]
    assert f"<td>residual</td><td>1 (Wilson CI)</td><td>200</td><td>{residual}</td>" in cells[2]
    for src in re.findall(r'src="([^"]+)"', index):  # the figures and the video
        assert (out / "report" / src).stat().st_size > 0
    md = (out / "report" / RESULTS_MD).read_text()
    assert f"| bc | 1 (Wilson CI) | 0 | {bc} | {bc} | – |" in md
    assert f"| residual | 1 (Wilson CI) | 200 | {residual} | {residual} |" in md
    # The video: BC (left) and the residual (right) replayed from the filmed held-out state, one frame per
    # step of the longer episode plus the first; 32 px frames side by side with a 4 px gap (32 x 68) are
    # enlarged 8 times to reach 240 px.
    seed = re.search(r"from the same held-out state \(seed (\d+)\)", index).group(1)
    lengths = [int(e["length"]) for e in (*bc_episodes, *residual_episodes) if e["seed"] == seed]
    frames = iio.imread(out / "report" / video_file("pick"))
    assert frames.shape == (max(lengths) + 1, 8 * 32, 8 * 68, 3)

    # Running again reuses every training stage instead of repeating it.
    again = run(Args(task="pick", out=out, preset="tiny", workers=1, progress=False))
    assert again["bc_success"] == printed["bc_success"]
    assert again["residual_success"] == printed["residual_success"]
    stages = json.loads((out / "stages.json").read_text())
    assert all(stages[name]["reused"] for name in ("collect demos", "train BC", "evaluate BC"))
    assert stages["train + evaluate residual"]["reused"]


def test_adroit_quickstart_needs_an_expert(tmp_path):
    with pytest.raises(ConfigError, match="--expert"):
        run(Args(task="door", out=tmp_path / "qs", preset="tiny", progress=False))


def test_eval_every_the_residual_inputs_and_the_learner_reach_the_residual_run(tmp_path):
    args = Args(
        task="pick", out=tmp_path / "qs", preset="tiny", eval_every=200, visible_state="full",
        base_features=False, workers=1, progress=False, learner="td3", c=0.5, exploration_std=0.05,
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
    config = yaml.safe_load((tmp_path / "qs" / "residual" / "config.yaml").read_text())
    assert config["residual"]["residual_scale"] == 0.5 and config["td3"]["exploration_std"] == 0.05
    index = (tmp_path / "qs" / "report" / "index.html").read_text()
    assert "object positions (privileged)" in index and "TD3, preset tiny" in index
    with pytest.raises(ConfigError, match="pass `--learner td3` with it."):
        run(dataclasses.replace(args, learner="dmpo", out=tmp_path / "other"))
    rows = read_rows(tmp_path / "qs" / "report" / RESULTS_FILE)
    assert [(r.method, r.frames) for r in rows] == [("bc", 0), ("residual-td3", 200)]


@pytest.mark.parametrize(
    ("visible_state", "base_features", "suite", "expected"),
    [
        (None, None, "ur5", ("full", False)),  # the original's full-state residual
        (None, None, "adroit", ("robot", True)),  # no object positions there: the paper's inputs
        ("robot", True, "ur5", ("robot", True)),  # the paper's inputs
        ("robot", None, "ur5", ("robot", True)),  # a named state brings its usual features
        ("full", None, "ur5", ("full", False)),
        ("robot", False, "ur5", ("robot", False)),  # the ablation without features
        (None, True, "ur5", ("full", True)),
        (None, False, "adroit", ("robot", False)),
    ],
)
def test_the_cpu_preset_shows_ur5_residuals_the_full_state_and_adroit_ones_the_papers_inputs(
    visible_state, base_features, suite, expected
):
    assert residual_inputs(visible_state, base_features, QUICKSTART_PRESETS["cpu"], suite) == expected
