"""Run directories: `check_same_run` tells this run from another, and from the same run written by an older
version."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rrlfd.errors import ConfigError
from rrlfd.runs import RunDir, check_same_run, write_yaml

STORED = {"kind": "residual", "config": {"frames": 100, "dmpo": {"lr": 0.001}}}


@pytest.fixture
def run(tmp_path: Path) -> RunDir:
    write_yaml(tmp_path / "r" / "config.yaml", STORED)
    return RunDir(tmp_path / "r")


def test_new_and_same_runs(tmp_path: Path, run: RunDir) -> None:
    assert check_same_run(RunDir(tmp_path / "absent"), STORED) is False
    assert check_same_run(run, STORED) is True


@pytest.mark.parametrize("off", [False, 0, None])
def test_an_option_added_later_and_off_is_the_same_run(run: RunDir, off: object) -> None:
    current = {"kind": "residual", "config": {"frames": 100, "dmpo": {"lr": 0.001, "warmup": off}}}
    assert check_same_run(run, current) is True


@pytest.mark.parametrize(
    ("changed", "message"),
    [
        ({"frames": 200, "dmpo": {"lr": 0.001}}, r"config.frames: 100 -> 200"),
        ({"frames": 100, "dmpo": {"lr": 0.001, "warmup": 1500}}, r"config.dmpo.warmup: '\(absent\)' -> 1500"),
        ({"frames": 100, "dmpo": {"lr": 0.001, "simulate": True}}, r"'\(absent\)' -> True"),
    ],
)
def test_other_runs_are_refused_with_the_difference(run: RunDir, changed: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        check_same_run(run, {"kind": "residual", "config": changed})


def test_a_directory_that_is_not_a_run_is_refused(tmp_path: Path) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(ConfigError, match="is not an rrlfd run"):
        check_same_run(RunDir(tmp_path / "mine"), STORED)


def test_a_killed_first_config_write_leaves_a_new_run(tmp_path: Path) -> None:
    writer = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    folder = tmp_path / "killed"
    folder.mkdir()
    (folder / f".config.yaml.tmp-{writer.stdout.strip()}").write_text("kind: resid")
    assert check_same_run(RunDir(folder), STORED) is False
    assert not any(folder.iterdir())


def test_ignored_keys_may_differ(run: RunDir) -> None:
    current = {"kind": "residual", "config": {"frames": 100, "dmpo": {"lr": 0.001, "workers": 4}}}
    assert check_same_run(run, current, ignore=("config.dmpo.workers",)) is True
    assert check_same_run(
        run, {"kind": "residual", "config": {"dmpo": {"lr": 0.001}}}, ignore=("config.frames",)
    )
    with pytest.raises(ConfigError, match="config.dmpo.lr"):
        check_same_run(
            run, {"kind": "residual", "config": {"frames": 100, "dmpo": {"lr": 0.1}}}, ignore=("x",)
        )


def test_a_full_disk_is_refused_before_any_work(tmp_path, monkeypatch):
    import shutil

    from rrlfd.errors import ConfigError
    from rrlfd.runs import MIN_FREE_BYTES, check_writable

    check_writable(tmp_path / "new" / "run")  # a writable folder with room
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage._replace(free=MIN_FREE_BYTES // 2))
    with pytest.raises(ConfigError, match="only 128 MiB free on the disk of"):
        check_writable(tmp_path / "new" / "run")
    assert not (tmp_path / "new").exists()
