"""Smoke tests of the data commands through ``rrlfd.cli.main``: a JSON last line on success, a one-line error
with exit code 2 on bad input."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest

from rrlfd.cli import main
from tests.data.test_ingest import v1_door_rollout, write_hand_dapg_pickle, write_minari_door_dataset

S = 16


def run_ok(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    return json.loads(lines[-1])


def run_error(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and match in err, err


def test_collect_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pick.h5"
    argv = ["collect", "--task", "pick", "--episodes", "1", "--out", str(out), "--image-size", str(S)]
    argv += ["--viewpoints", "1", "--no-progress"]
    line = run_ok(capsys, argv)
    assert (line["episodes"], line["skipped"], line["file"], line["success_rate"]) == (1, 0, str(out), 1.0)
    assert line["steps"] > 0 and line["seconds"] > 0
    run_error(capsys, argv, "already exists; pass `--append`")
    run_error(
        capsys, ["collect", "--task", "door", "--episodes", "1", "--out", str(tmp_path / "d.h5")], "--expert"
    )


def test_ingest_hand_dapg_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = write_hand_dapg_pickle(tmp_path / "door-v0_demos.pickle", [v1_door_rollout(steps=12, seed=1)])
    out = tmp_path / "door.h5"
    argv = ["ingest", "hand-dapg", str(source), "--task", "door", "--out", str(out), "--image-size", str(S)]
    line = run_ok(capsys, [*argv, "--no-progress"])
    assert (line["episodes"], line["replay_success"], line["recorded_success"], line["file"]) == (
        1,
        0,
        0,
        str(out),
    )
    assert "seconds" in line

    evil = tmp_path / "evil.pickle"
    evil.write_bytes(pickle.dumps([{"observations": print}]))
    bad = ["ingest", "hand-dapg", str(evil), "--task", "door", "--out", str(tmp_path / "e.h5")]
    run_error(capsys, bad, "refusing to unpickle the global builtins.print")


def test_ingest_minari_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "minari"
    write_minari_door_dataset(
        root, "test/door/cli-v0", [v1_door_rollout(steps=10, seed=2)], with_states=[True]
    )
    argv = ["ingest", "minari", "test/door/cli-v0", "--task", "door", "--out", str(tmp_path / "m.h5")]
    argv += ["--datasets-path", str(root), "--image-size", str(S), "--no-progress"]
    line = run_ok(capsys, argv)
    assert (line["episodes"], line["steps"], line["recorded_success"]) == (1, 10, 0)
    missing = ["ingest", "minari", "test/door/none-v0", "--task", "door", "--out", str(tmp_path / "n.h5")]
    run_error(capsys, [*missing, "--datasets-path", str(root)], "no Minari dataset")


def test_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = write_hand_dapg_pickle(tmp_path / "door-v0_demos.pickle", [v1_door_rollout(steps=8, seed=5)])
    data = tmp_path / "door.h5"
    main(["ingest", "hand-dapg", str(source), "--task", "door", "--out", str(data), "--image-size", str(S)])
    capsys.readouterr()
    root = tmp_path / "minari"
    argv = [
        "export",
        str(data),
        "--format",
        "minari",
        "--out",
        "rrlfd/door/cli-v0",
        "--datasets-path",
        str(root),
    ]
    line = run_ok(capsys, [*argv, "--no-progress"])
    assert (line["episodes"], line["steps"], line["dataset_id"]) == (1, 8, "rrlfd/door/cli-v0")
    assert Path(line["path"]).is_dir()
    run_error(capsys, argv, "already exists")
    run_error(capsys, ["export", str(tmp_path / "absent.h5"), "--out", "ab/cd-v0"], "no dataset at")
