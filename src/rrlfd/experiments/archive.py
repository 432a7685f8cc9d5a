"""A sweep's records without its weights: what ``rrlfd results`` reads, small enough to commit.

A sweep directory holds gigabytes that only resuming needs (checkpoints, replay, datasets, TensorBoard
events) beside kilobytes that every table and figure comes from (``results.csv``, each run's config,
summaries, evaluations and metrics). ``archive_sweep`` copies the second kind into another directory and
merges its results table there, so the measurements outlive the machine that ran them, and
``rrlfd results ARCHIVE`` regenerates the page anywhere. Sweeps on other machines or after a lost disk merge
into the same archive: a run archived again replaces its earlier copy, every other run stays.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from rrlfd import runs
from rrlfd.errors import DataError
from rrlfd.experiments.aggregates import BC_METHOD
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, base_options, read_rows, write_rows

KEPT_SUFFIXES = (".json", ".csv", ".yaml")
"""What a run's records are written as (configs, summaries, evaluations, episodes, metrics)."""
SKIPPED_DIRS = (runs.CHECKPOINT_DIR, runs.TENSORBOARD_DIR)
"""Weights and TensorBoard events: resuming and filming need them, the tables do not."""
CELL_FILE = "cell.json"
"""A sweep cell's record (its commands, attempts, time, rows), beside the cell's run: archived with it."""


@dataclass(frozen=True)
class ArchiveSummary:
    """What one archiving copied."""

    runs: int
    rows: int
    """Rows of the archive's table after the merge."""
    files: int
    bytes: int


def record_files(run_dir: Path) -> list[Path]:
    """A run's record files (relative to it): every ``KEPT_SUFFIXES`` file outside ``SKIPPED_DIRS``."""
    kept = []
    for path in sorted(run_dir.rglob("*")):
        relative = path.relative_to(run_dir)
        if path.is_file() and path.suffix in KEPT_SUFFIXES and not set(relative.parts) & set(SKIPPED_DIRS):
            kept.append(relative)
    return kept


def copy_run(src: Path, dest: Path) -> tuple[int, int]:
    """Replace ``dest`` with ``src``'s records (staged beside it: a crash mid-copy leaves the old copy)."""
    staging = dest.with_name(dest.name + ".archiving")
    shutil.rmtree(staging, ignore_errors=True)
    files = record_files(src)
    for relative in files:
        (staging / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / relative, staging / relative)
    staging.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(dest, ignore_errors=True)
    staging.rename(dest)
    cell_record = src.parent / CELL_FILE
    if cell_record.is_file():
        shutil.copy2(cell_record, dest.parent / CELL_FILE)
    return len(files), sum((src / relative).stat().st_size for relative in files)


def _source_runs(src: Path, rows: Sequence[ResultRow]) -> list[str]:
    runs = list(dict.fromkeys(row.run for row in rows))
    missing = [run for run in runs if not (src / run).is_dir()]
    if missing:
        raise DataError(
            f"{src / RESULTS_FILE} names {len(missing)} run(s) whose directory is gone ({missing[0]}, ...); "
            "run `rrlfd sweep SPEC --out DIR` once more to tidy its table, then archive it."
        )
    return runs


def bases_replaced(held: Sequence[ResultRow], replacing: Mapping[str, str]) -> dict[str, list[str]]:
    """The archived BC bases that ``replacing`` would overwrite from another machine, and who stands on them.

    Args:
        held: the archive's rows.
        replacing: run -> the machine whose copy of it is to replace the archived one.

    Returns:
        BC run -> the archived runs of other methods on that base (its task, seed and ``bc.*`` options, from
        the machine of its archived copy) that ``replacing`` leaves as they are: another CPU trains another
        base from the same seed, so they would be left without theirs.
    """
    out = {}
    for bc in {row.run: row for row in held if row.method == BC_METHOD}.values():
        if bc.run not in replacing or replacing[bc.run] == bc.machine:
            continue
        on_it = {
            row.run
            for row in held
            if row.method != BC_METHOD
            and (row.task, row.seed, row.machine) == (bc.task, bc.seed, bc.machine)
            and base_options(row.options) == bc.options
            and row.run not in replacing
        }
        if on_it:
            out[bc.run] = sorted(on_it)
    return out


def replaced_bases_message(dest: Path, replaced: Mapping[str, list[str]], machine: str) -> str:
    """The one-line refusal for ``bases_replaced``'s findings."""
    base, on_it = next(iter(replaced.items()))
    return (
        f"{dest}: {base} ran on another machine than {machine}, and {len(on_it)} archived run(s) stand on it "
        f"({on_it[0]}, ...); a copy from {machine} would leave them without their base: run those too "
        "(their specs), or archive into another directory."
    )


def archive_sweep(src: Path, dest: Path, rows: Sequence[ResultRow] | None = None) -> ArchiveSummary:
    """Copy the records of ``src``'s runs into ``dest`` and merge its table into ``dest/results.csv``.

    Args:
        src: a sweep directory (holds ``results.csv``).
        dest: the archive (created if absent; an existing one keeps its other runs and rows).
        rows: the rows to archive (default: every row of ``src``'s table), e.g. one spec's.

    Raises:
        DataError: ``src`` has no table, a row's run directory is gone, ``dest``'s table is damaged, or a BC
            base from another machine would replace one that other archived runs stand on
            (``bases_replaced``); checked before anything is written.
    """
    src, dest = src.resolve(), dest.resolve()
    if src == dest:
        raise DataError(f"{src} is the archive itself; archive a sweep directory into another one.")
    rows = read_rows(src / RESULTS_FILE) if rows is None else list(rows)
    run_ids = _source_runs(src, rows)
    dest.mkdir(parents=True, exist_ok=True)
    lock = os.open(dest, os.O_RDONLY)  # on the directory: sweeps of other directories may archive here too
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _merge(src, dest, rows, run_ids)
    finally:
        os.close(lock)


def _merge(src: Path, dest: Path, rows: list[ResultRow], run_ids: list[str]) -> ArchiveSummary:
    held = read_rows(dest / RESULTS_FILE) if (dest / RESULTS_FILE).is_file() else []
    if replaced := bases_replaced(held, {row.run: row.machine for row in rows}):
        raise DataError(replaced_bases_message(dest, replaced, rows[0].machine))
    files = size = 0
    for run in run_ids:
        copied, copied_bytes = copy_run(src / run, dest / run)
        files, size = files + copied, size + copied_bytes
    archived = set(run_ids)
    merged = [row for row in held if row.run not in archived] + list(rows)
    write_rows(dest / RESULTS_FILE, merged)
    return ArchiveSummary(runs=len(run_ids), rows=len(merged), files=files, bytes=size)
