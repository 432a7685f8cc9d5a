"""The results table: one row per run and evaluation, the file every sweep cell appends to.

``results.csv`` has the columns of ``ResultRow``. A row is keyed by its run directory and frame count, so
appending a run's rows twice (a cell finished, the sweep was killed before it noted so) adds nothing.
``rrlfd results`` and the report read it back.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from rrlfd.envs import TASKS
from rrlfd.errors import DataError
from rrlfd.utils import atomic_write

RESULTS_FILE = "results.csv"


@dataclass(frozen=True)
class ResultRow:
    """One evaluation of one run on the held-out states."""

    task: str
    method: str
    """The method's name in the sweep (``bc``, ``residual``, ``residual-td3``, ...)."""
    options: str
    """The grid point that makes this variant of the method, as sorted compact JSON (``{}``: none)."""
    seed: int
    frames: int
    """RL frames when evaluated (0 for BC and for a residual's frame-0 evaluation)."""
    success: float
    ci_low: float
    """The 95 % Wilson interval of this evaluation's success rate."""
    ci_high: float
    episodes: int
    success_length: float | None
    """Mean episode length of the successes (``None``: no success)."""
    wall_s: float
    """Wall time of the run (all of its attempts) up to the end of the cell."""
    machine: str
    run: str
    """The run directory, relative to the table's directory."""

    @property
    def key(self) -> tuple[str, int]:
        """What identifies the row: its run and frame count."""
        return self.run, self.frames

    @property
    def whole_horizon(self) -> bool:
        """Every success ran the task's whole horizon: ``success_length`` does not say when it was solved.

        Adroit's evaluations ran every episode to the horizon before they ended where success is decided.
        """
        spec = TASKS.get(self.task)
        return spec is not None and self.success_length == spec.max_episode_steps

    @property
    def option_values(self) -> dict[str, Any]:
        """The grid point as a dict."""
        return json.loads(self.options)

    @property
    def base_options(self) -> str:
        """The grid point of the BC base this row's run stands on (its ``bc.*`` options; ``{}``: default)."""
        return base_options(self.options)

    @property
    def label(self) -> str:
        """The method and its grid point, for tables and legends (``residual c=0.1 sigma=0.01``)."""
        values = self.option_values
        return " ".join([self.method, *(f"{k}={v}" for k, v in values.items())])


COLUMNS = tuple(f.name for f in fields(ResultRow))


def group_rows(rows: Iterable[ResultRow]) -> dict[tuple[str, str, str], dict[int, dict[int, ResultRow]]]:
    """(task, method, options) -> frames -> seed -> row (a later row for the same cell wins)."""
    groups: dict[tuple[str, str, str], dict[int, dict[int, ResultRow]]] = {}
    for row in rows:
        groups.setdefault((row.task, row.method, row.options), {}).setdefault(row.frames, {})[row.seed] = row
    return groups


def row_from_evaluation(evaluation: Mapping[str, Any], **row: Any) -> ResultRow:
    """A row from an evaluation summary (``success_rate``, ``ci95``, ``episodes``, ``mean_success_length``).

    Args:
        evaluation: what the protocol wrote (``rrlfd eval``'s summary, a residual run's evaluations).
        **row: the other columns (task, method, options, seed, frames, wall_s, machine, run).
    """
    low, high = evaluation["ci95"]
    return ResultRow(
        success=evaluation["success_rate"], ci_low=low, ci_high=high, episodes=evaluation["episodes"],
        success_length=evaluation.get("mean_success_length"), **row,
    )  # fmt: skip


def base_options(options: str) -> str:
    """The ``bc.*`` part of a row's options (``rrlfd.experiments.spec.BASE_FLAG_PREFIX``), as options JSON."""
    return options_json({k: v for k, v in json.loads(options).items() if k.startswith("bc.")})


def reference_base(bc_options: Sequence[str], options: str) -> str | None:
    """Which of a task's BC variants (their options) a variant with ``options`` is compared with.

    Its own base (a method run on a ``bc_grid`` point carries that base's ``bc.*`` options), else the
    default base (BC without options), else the first; ``None`` without BC.
    """
    own = base_options(options)
    for wanted in (own, "{}"):
        if wanted in bc_options:
            return wanted
    return bc_options[0] if bc_options else None


def options_json(values: Mapping[str, Any]) -> str:
    """The canonical ``options`` string of a grid point."""
    return json.dumps(dict(sorted(values.items())), separators=(",", ":"))


READABLE_OPTIONS = {"bc.data.max-episodes": "{} demos"}
"""Grid options named in words for a reader (the others as ``key=value``)."""


def options_in_words(options: str) -> str:
    """A grid point as a reader names it: ``{"bc.data.max-episodes":5}`` -> ``5 demos`` ("" for none)."""
    return ", ".join(READABLE_OPTIONS.get(k, f"{k}={{}}").format(v) for k, v in json.loads(options).items())


def _parse(record: Mapping[str, str], path: Path, line: int) -> ResultRow:
    try:
        length = record["success_length"]
        return ResultRow(
            task=record["task"],
            method=record["method"],
            options=record["options"],
            seed=int(record["seed"]),
            frames=int(record["frames"]),
            success=float(record["success"]),
            ci_low=float(record["ci_low"]),
            ci_high=float(record["ci_high"]),
            episodes=int(record["episodes"]),
            success_length=float(length) if length not in ("", "None") else None,
            wall_s=float(record["wall_s"]),
            machine=record["machine"],
            run=record["run"],
        )
    except (KeyError, ValueError, TypeError) as err:
        raise DataError(
            f"{path}:{line}: not a results row ({err}); the table was edited or damaged."
        ) from err


def read_rows(path: Path) -> list[ResultRow]:
    """Every row of a results table, in file order.

    Raises:
        DataError: the file is missing, lacks a column or holds a row that does not parse.
    """
    if not path.is_file():
        raise DataError(f"{path} does not exist; run `rrlfd sweep SPEC --out DIR` first.")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = set(COLUMNS) - set(reader.fieldnames or ())
        if missing:
            raise DataError(f"{path} lacks the columns {sorted(missing)}; it is not an rrlfd results table.")
        return [_parse(record, path, line) for line, record in enumerate(reader, start=2)]


def _csv_record(row: ResultRow) -> dict[str, Any]:
    record = asdict(row)
    record["success_length"] = "" if row.success_length is None else row.success_length
    return record


def append_rows(path: Path, rows: Iterable[ResultRow]) -> int:
    """Append the rows not in the table yet (by ``ResultRow.key``), under a lock; returns how many.

    Cells in parallel slots (or on other machines with a shared disk) append to the same file: the lock
    keeps lines whole and the key check keeps a re-appended run from doubling.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a+", newline="") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            f.seek(0)
            empty = f.seek(0, os.SEEK_END) == 0
            f.seek(0)
            present = None if empty else {(r["run"], int(r["frames"])) for r in csv.DictReader(f)}
            new = [row for row in rows if present is None or row.key not in present]
            f.seek(0, os.SEEK_END)
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            if present is None:
                writer.writeheader()
            writer.writerows(_csv_record(row) for row in new)
            f.flush()
            os.fsync(f.fileno())
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
    return len(new)


def write_rows(path: Path, rows: Iterable[ResultRow]) -> Path:
    """Write a whole table atomically (``utils.atomic_write``)."""

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(_csv_record(row) for row in rows)

    return atomic_write(path, write)
