import csv
import functools
import json

import pytest

from rrlfd.cli import main
from rrlfd.envs.registry import TASKS
from rrlfd.eval.protocol import EvalConfig, evaluate_policy, read_per_seed_success
from rrlfd.experts import make_expert

STATE_ONLY = {"image_size": None}  # no camera: the protocol, not rendering, is under test


def test_same_seeds_same_results_any_number_of_workers():
    factory = functools.partial(make_expert, "pick")
    one = evaluate_policy("pick", STATE_ONLY, factory, EvalConfig(episodes=4, seed=5000, workers=1))
    two = evaluate_policy("pick", STATE_ONLY, factory, EvalConfig(episodes=4, seed=5000, workers=2))
    assert [e.seed for e in one.episodes] == [5000, 5001, 5002, 5003]
    assert [(e.seed, e.success, e.length) for e in one.episodes] == [
        (e.seed, e.success, e.length) for e in two.episodes
    ]
    other = evaluate_policy("pick", STATE_ONLY, factory, EvalConfig(episodes=4, seed=6000, workers=1))
    assert [e.length for e in other.episodes] != [e.length for e in one.episodes]


def test_summary_and_csv(tmp_path):
    result = evaluate_policy(
        "pick", STATE_ONLY, functools.partial(make_expert, "pick"), EvalConfig(episodes=3, workers=1)
    )
    summary = result.summary()
    assert summary["episodes"] == 3 and summary["success_rate"] == 1.0
    assert summary["ci95"][0] < 1.0 == summary["ci95"][1]
    assert summary["mean_success_length"] == pytest.approx(sum(e.length for e in result.episodes) / 3)
    rows = list(csv.DictReader(result.write_csv(tmp_path / "e.csv").open()))
    assert [int(r["seed"]) for r in rows] == [5000, 5001, 5002] and all(r["success"] == "1" for r in rows)
    # The reader the paired comparisons use gives back what was written; a missing file reads as no seeds.
    assert read_per_seed_success(tmp_path / "e.csv") == {5000: True, 5001: True, 5002: True}
    assert read_per_seed_success(tmp_path / "missing.csv") == {}


def test_eval_config_rejects_bad_values():
    with pytest.raises(ValueError, match="episodes"):
        EvalConfig(episodes=0)
    with pytest.raises(ValueError, match="workers"):
        EvalConfig(workers=-1)
    with pytest.raises(ValueError, match="num_envs"):
        EvalConfig(num_envs=-1)


def test_eval_command_on_expert(tmp_path, capsys):
    code = main(["eval", "--policy", "expert", "--task", "push", "--episodes", "2", "--workers", "1",
                 "--out", str(tmp_path), "--no-progress"])  # fmt: skip
    assert code == 0
    captured = capsys.readouterr()
    assert "eval push" not in captured.err  # --no-progress: no bar, as in the other commands
    line = json.loads(captured.out.strip().splitlines()[-1])
    assert line["episodes"] == 2 and set(line) >= {"success_rate", "ci95", "mean_success_length"}
    assert (tmp_path / "episodes.csv").is_file() and json.loads((tmp_path / "summary.json").read_text())


def test_eval_command_errors_are_one_line(tmp_path, capsys):
    assert main(["eval", "--policy", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no training run at") and "\n" not in err
    assert main(["eval", "--policy", "expert", "--task", "lift"]) == 2
    assert "unknown task 'lift'" in capsys.readouterr().err


def test_adroit_episodes_end_where_their_success_is_decided(shared_adroit):
    factory = functools.partial(make_expert, "door", shared_adroit / "door-v0.pickle")
    cfg = EvalConfig(episodes=2, seed=5000, workers=1)
    ended = evaluate_policy("door", STATE_ONLY, factory, cfg).episodes
    whole = evaluate_policy("door", {**STATE_ONLY, "end_on_success": False}, factory, cfg).episodes
    horizon = TASKS["door"].max_episode_steps
    assert [e.success for e in ended] == [e.success for e in whole] == [True, True]
    assert all(e.terminated and 25 < e.length < horizon for e in ended)
    assert all(not e.terminated and e.length == horizon for e in whole)
