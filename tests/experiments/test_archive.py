"""Archiving a sweep's records: the same page from the archive, no weights, merges that keep old runs."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from rrlfd.cli import main
from rrlfd.errors import DataError
from rrlfd.experiments.archive import archive_sweep, bases_replaced, record_files
from rrlfd.experiments.results import RESULTS_MD, write_results
from rrlfd.experiments.table import RESULTS_FILE, read_rows, write_rows
from tests.experiments.test_paired import _budget_runs, _episodes


def _sweep(tmp_path, grasped=None):
    """A sweep directory: a BC and a residual run with episodes, weights, replay, events and a cell record."""
    rows = _budget_runs(tmp_path, grasped=grasped)
    write_rows(tmp_path / RESULTS_FILE, rows)
    for run in ("bc", "rl"):
        (tmp_path / run / "checkpoints").mkdir()
        (tmp_path / run / "checkpoints" / "final.safetensors").write_bytes(b"\0" * 64)
        (tmp_path / run / "checkpoints" / "final.json").write_text("{}")
        (tmp_path / run / "tb").mkdir()
        (tmp_path / run / "tb" / "events.out.tfevents.1").write_bytes(b"\0")
        (tmp_path / run / "config.yaml").write_text("config: {}\n")
    (tmp_path / "rl" / "replay.npz").write_bytes(b"\0" * 64)
    (tmp_path / "cell.json").write_text(json.dumps({"status": "done"}))
    return rows


def test_the_archive_holds_the_records_alone_and_gives_the_same_page(tmp_path):
    src, dest = tmp_path / "sweep", tmp_path / "archive"
    _sweep(src, grasped={1, 2})
    summary = archive_sweep(src, dest)
    assert (summary.runs, summary.rows) == (2, 3)
    assert sorted(map(str, record_files(dest / "rl"))) == [
        "config.yaml", "eval/residual_000000104/episodes.csv", "eval/residual_000000200/episodes.csv",
        "evaluations.json",
    ]  # fmt: skip
    assert summary.files == 2 + 4 and summary.bytes > 0
    assert not list(dest.rglob("*.safetensors")) and not list(dest.rglob("replay.npz"))
    assert not (dest / "bc" / "checkpoints").exists() and not (dest / "rl" / "tb").exists()
    assert (dest / "cell.json").is_file()  # the cell's record beside its run
    for where in (src, dest):
        write_results(where, read_rows(where / RESULTS_FILE), videos=False, reps=20)
    assert (dest / RESULTS_MD).read_text() == (src / RESULTS_MD).read_text()
    assert "Where the episodes stop" in (dest / RESULTS_MD).read_text()


def test_archiving_again_replaces_the_runs_it_brings_and_keeps_the_others(tmp_path):
    first, second, dest = tmp_path / "first", tmp_path / "second", tmp_path / "archive"
    _sweep(first)
    archive_sweep(first, dest)
    (dest / "rl" / "stale.json").write_text("{}")
    # The next machine: the residual run again (another result), and a new seed's BC.
    rows = _sweep(second)
    _episodes(second / "rl", "eval/residual_000000200", {0})
    rerun = [replace(r, success=0.1) if r.run == "rl" else r for r in rows if r.run != "bc"]
    new_bc = replace(rows[0], seed=1, run="bc1")
    _episodes(second / "bc1", "eval/seed5000_n10", {0, 1})
    write_rows(second / RESULTS_FILE, [*rerun, new_bc])
    summary = archive_sweep(second, dest)
    table = read_rows(dest / RESULTS_FILE)
    assert summary.rows == len(table) == 4
    assert [r.run for r in table] == ["bc", "rl", "rl", "bc1"]
    assert {r.success for r in table if r.run == "rl"} == {0.1}
    assert not (dest / "rl" / "stale.json").exists()  # the run's earlier copy is replaced whole
    assert "5001,0" in (dest / "rl" / "eval/residual_000000200/episodes.csv").read_text()  # the rerun's


def test_a_base_from_another_machine_is_refused_while_archived_runs_stand_on_the_old_one(tmp_path):
    first, second, dest = tmp_path / "first", tmp_path / "second", tmp_path / "archive"
    _sweep(first)
    archive_sweep(first, dest)
    before = (dest / RESULTS_FILE).read_text()
    rows = [replace(r, machine="another cpu") for r in _sweep(second)]
    write_rows(second / RESULTS_FILE, rows[:1])  # the other machine's BC alone: the residual's base goes
    with pytest.raises(DataError, match=r"bc ran on another machine than another cpu, and 1 archived run"):
        archive_sweep(second, dest)
    assert (dest / RESULTS_FILE).read_text() == before
    assert bases_replaced(read_rows(dest / RESULTS_FILE), {"bc": "cpu"}) == {}  # the same machine's copy
    write_rows(second / RESULTS_FILE, rows)  # the base and the run on it, together
    assert archive_sweep(second, dest).rows == 3
    assert {r.machine for r in read_rows(dest / RESULTS_FILE)} == {"another cpu"}


def test_bad_input_is_refused_before_anything_is_written(tmp_path, capsys):
    src, dest = tmp_path / "sweep", tmp_path / "archive"
    rows = _sweep(src)
    dest.mkdir()
    (dest / RESULTS_FILE).write_text("not,a,table\n")
    with pytest.raises(DataError, match="not an rrlfd results table"):
        archive_sweep(src, dest)
    assert sorted(p.name for p in dest.iterdir()) == [RESULTS_FILE]
    write_rows(src / RESULTS_FILE, [*rows, replace(rows[0], run="gone")])
    with pytest.raises(DataError, match="whose directory is gone"):
        archive_sweep(src, tmp_path / "other")
    assert not (tmp_path / "other").exists()
    with pytest.raises(DataError, match="is the archive itself"):
        archive_sweep(src, src)
    assert main(["archive", str(tmp_path / "nothing"), "--to", str(dest)]) != 0
    assert "does not exist" in capsys.readouterr().err


def test_rrlfd_archive_prints_a_json_line_and_results_read_the_archive(tmp_path, capsys):
    src, dest = tmp_path / "sweep", tmp_path / "archive"
    _sweep(src)
    assert main(["archive", str(src), "--to", str(dest)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (summary["runs"], summary["rows"]) == (2, 3)
    assert main(["results", str(dest), "--reps", "20"]) == 0  # no weights: aggregated, not filmed
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["videos"] == {}
