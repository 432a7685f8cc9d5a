"""Where episodes stop: the stage column an evaluation writes, and the tables that compare two of them."""

from __future__ import annotations

import csv
import functools
import json

import numpy as np
import pytest

from rrlfd.envs import stage_names
from rrlfd.errors import DataError
from rrlfd.eval.protocol import EvalConfig, evaluate_to_dir
from rrlfd.eval.stages import read_stages, stages_markdown
from rrlfd.experts import make_expert

STATE_ONLY = {"image_size": None}


class Still:
    """Holds the tool where it starts: an episode that never grasps."""

    def reset(self, env) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return np.zeros(4, np.float32)


def test_an_evaluation_records_each_episodes_furthest_stage_and_two_compare_state_by_state(tmp_path):
    cfg = EvalConfig(episodes=2, seed=5000, workers=1)
    expert = evaluate_to_dir("pick", STATE_ONLY, cfg, functools.partial(make_expert, "pick"), tmp_path / "e")
    still = evaluate_to_dir("pick", STATE_ONLY, cfg, Still, tmp_path / "s")
    assert expert["stages"] == {"not grasped": 0, "grasped": 0, "success": 2}
    assert still["stages"] == {"not grasped": 2, "grasped": 0, "success": 0}
    assert json.loads((tmp_path / "s/summary.json").read_text())["stages"] == still["stages"]
    assert read_stages(tmp_path / "e") == {5000: "success", 5001: "success"}
    lines = stages_markdown("pick", [("still", tmp_path / "s"), ("expert", tmp_path / "e")])
    assert lines[:6] == [
        "| furthest stage | still | expert |",
        "|---|---|---|",
        "| not grasped | 2 | 0 |",
        "| grasped | 0 | 0 |",
        "| success | 0 | 2 |",
        "| episodes | 2 | 2 |",
    ]
    assert "| not grasped | 0 | 0 | 2 |" in lines  # both states moved from not grasped to success
    (header,) = [line for line in lines if line.startswith("2 states")]
    assert "rows still's furthest stage" in header


def test_stages_refuse_what_they_cannot_read(tmp_path):
    with pytest.raises(DataError, match="no episodes.csv"):
        read_stages(tmp_path)
    old = tmp_path / "old"
    old.mkdir()
    with (old / "episodes.csv").open("w", newline="") as f:  # as written before the stage column
        csv.writer(f).writerows([["seed", "success", "failure"], [5000, 1, ""]])
    with pytest.raises(DataError, match="no `stage` column .* evaluate the run again"):
        read_stages(old)
    with pytest.raises(DataError, match="records no stages"):
        stages_markdown("door", [("bc", old)])
    assert stage_names("door") == () and stage_names("bowl")[-1] == "success"
