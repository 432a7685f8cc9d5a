import json

import pytest
import torch

from rrlfd.checkpoint import load_state, load_weights, save_state, save_weights
from rrlfd.errors import DataError, MissingFileError


def test_weights_round_trip(tmp_path):
    tensors = {"a": torch.randn(3, 4), "b.c": torch.arange(5)}
    save_weights(tmp_path / "ckpt", tensors, {"config": {"x": 1}, "stats": [1.5, 2.5]})
    loaded, meta = load_weights(tmp_path / "ckpt.safetensors")
    assert meta["config"] == {"x": 1} and meta["format_version"] == 1
    assert torch.equal(loaded["a"], tensors["a"]) and torch.equal(loaded["b.c"], tensors["b.c"])
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"


def test_weights_errors(tmp_path):
    with pytest.raises(MissingFileError, match="does not exist"):
        load_weights(tmp_path / "nothing")
    save_weights(tmp_path / "ckpt", {"a": torch.zeros(1)}, {})
    (tmp_path / "ckpt.safetensors").write_bytes(b"garbage")
    with pytest.raises(DataError, match="unreadable"):
        load_weights(tmp_path / "ckpt")
    save_weights(tmp_path / "new", {"a": torch.zeros(1)}, {})
    meta = json.loads((tmp_path / "new.json").read_text())
    meta["format_version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="upgrade rrlfd"):
        load_weights(tmp_path / "new")


def test_state_round_trip_and_damage(tmp_path):
    save_state(tmp_path / "state.pt", {"step": 7, "opt": {"lr": 0.1}})
    assert load_state(tmp_path / "state.pt")["step"] == 7
    (tmp_path / "state.pt").write_bytes(b"\x80\x04truncated")
    with pytest.raises(DataError, match="unreadable"):
        load_state(tmp_path / "state.pt")
    with pytest.raises(MissingFileError):
        load_state(tmp_path / "missing.pt")


def test_a_damaged_state_falls_back_to_the_previous_one(tmp_path):
    path = tmp_path / "state.pt"
    save_state(path, {"step": 7})
    save_state(path, {"step": 8})
    assert load_state(path)["step"] == 8
    path.write_bytes(b"\x80\x04truncated")  # what a disk error would leave
    with pytest.warns(UserWarning, match="resuming from the previous state"):
        assert load_state(path)["step"] == 7
    (tmp_path / "state.prev.pt").write_bytes(b"")
    with pytest.raises(DataError, match="unreadable"):
        load_state(path)


def test_a_write_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path):
    from rrlfd.utils import atomic_write

    path = atomic_write(tmp_path / "a.json", lambda tmp: tmp.write_text("old"))

    def fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.json"]
