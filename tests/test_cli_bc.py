"""Smoke test of `rrlfd train-bc` (tiny preset, 32 px Pick demos) and `rrlfd eval` on the resulting run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from rrlfd.bc import BCConfig
from rrlfd.cli import main
from rrlfd.commands.train_bc import Args
from rrlfd.machine import machine_name
from rrlfd.runs import read_yaml
from tests.bc.test_trainer import collect_pick


def last_json_line(capsys: pytest.CaptureFixture[str]) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.filterwarnings("ignore:bf16 autocast on this CPU")
def test_train_bc_then_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = collect_pick(tmp_path / "pick.h5", episodes=2)
    run = tmp_path / "runs" / "bc"
    argv = ["train-bc", "--data", str(data), "--out", str(run), "--preset", "tiny", "--no-progress"]
    assert main([*argv, "--epochs", "1", "--bf16"]) == 0
    line = last_json_line(capsys)
    assert line["finished"] and line["epochs"] == 1 and line["bf16"] and line["run_dir"] == str(run)
    assert line["machine"] == machine_name()  # where it trained: its precision and speed are this CPU's
    assert json.loads((run / "summary.json").read_text()) == line
    config = read_yaml(run / "config.yaml")
    assert config["preset"] == "tiny" and config["config"]["epochs"] == 1  # the flag overrides the preset
    assert config["config"]["batch_size"] == 8 and config["config"]["bf16"] is True  # the rest is tiny's
    programmatic = Args.from_preset("tiny", data, run, epochs=1, bf16=True)  # what the CLI built
    assert dataclasses.replace(programmatic.bc, image_size=32) == BCConfig.from_dict(config["config"])

    assert main([*argv, "--epochs", "1", "--bf16"]) == 0  # the same run again: reported, not retrained
    assert last_json_line(capsys)["existing"] is True
    assert main(argv) == 2  # tiny's 2 epochs without bf16: another run in the same --out
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "holds a different run" in err and "\n" not in err

    assert main(["eval", "--policy", str(run), "--episodes", "2", "--workers", "1"]) == 0
    result = last_json_line(capsys)
    assert result["task"] == "pick" and result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0
    assert (run / "eval" / "seed5000_n2" / "episodes.csv").is_file()


def test_train_bc_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = ["train-bc", "--data", str(tmp_path / "none.h5"), "--out", str(tmp_path / "r")]
    assert main(missing) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no dataset at") and "\n" not in err
    data = collect_pick(tmp_path / "pick.h5", episodes=1)
    assert main(["train-bc", "--data", str(data), "--out", str(tmp_path / "r"), "--image-size", "84"]) == 2
    err = capsys.readouterr().err.strip()
    assert "recorded at 32 px" in err and "`rrlfd collect --task pick --image-size 84" in err


def test_a_bc_runs_config_reproduces_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = collect_pick(tmp_path / "pick.h5", episodes=2)
    first, second = tmp_path / "a", tmp_path / "b"
    flags = ["--preset", "tiny", "--epochs", "1", "--seed", "3", "--bc.batch-size", "4", "--no-progress"]
    assert main(["train-bc", "--data", str(data), "--out", str(first), *flags]) == 0
    line = last_json_line(capsys)
    rerun = ["train-bc", "--config", str(first / "config.yaml"), "--out", str(second), "--no-progress"]
    assert main(rerun) == 0
    again = last_json_line(capsys)
    stored, reproduced = read_yaml(first / "config.yaml"), read_yaml(second / "config.yaml")
    assert reproduced == stored and stored["config"]["batch_size"] == 4 and stored["config"]["seed"] == 3
    keys = ("epochs", "best_val_loss")
    assert {k: again.get(k) for k in keys} == {k: line.get(k) for k in keys}
