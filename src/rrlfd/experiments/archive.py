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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rrlfd import runs
from rrlfd.errors import DataError
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, read_rows, write_rows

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


def _copy_run(src: Path, dest: Path) -> tuple[int, int]:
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


def archive_sweep(src: Path, dest: Path, rows: Sequence[ResultRow] | None = None) -> ArchiveSummary:
    """Copy the records of ``src``'s runs into ``dest`` and merge its table into ``dest/results.csv``.

    Args:
        src: a sweep directory (holds ``results.csv``).
        dest: the archive (created if absent; an existing one keeps its other runs and rows).
        rows: the rows to archive (default: every row of ``src``'s table), e.g. one spec's.

    Raises:
        DataError: ``src`` has no table, a row's run directory is gone, or ``dest``'s table is damaged
            (checked before anything is written).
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
    files = size = 0
    for run in run_ids:
        copied, copied_bytes = _copy_run(src / run, dest / run)
        files, size = files + copied, size + copied_bytes
    archived = set(run_ids)
    merged = [row for row in held if row.run not in archived] + list(rows)
    write_rows(dest / RESULTS_FILE, merged)
    return ArchiveSummary(runs=len(run_ids), rows=len(merged), files=files, bytes=size)
