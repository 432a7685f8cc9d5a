"""A small metrics logger: one row per logged step into ``metrics.csv``, the same scalars into TensorBoard.

Keys are namespaced (``train/loss``, ``val/l2``, ``charts/samples_per_s``, STYLE rule 16) and are the same in
the CSV header and TensorBoard. A step may log any subset of keys; a key seen for the first time adds a column
(the file is rewritten with the wider header), and missing values are empty cells. Resuming a run
(``resume_after=STEP``) keeps the rows up to that step, drops any later ones (logged by an interrupted
process after its last saved state), and purges the later TensorBoard events, so the log reads as one
uninterrupted run.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from rrlfd.errors import DataError
from rrlfd.utils import atomic_write


class MetricsLogger:
    """Log scalar metrics per step to a CSV file and (optionally) TensorBoard.

    Args:
        csv_path: the CSV file (``runs/NAME/metrics.csv``).
        tensorboard_dir: the TensorBoard event directory, or ``None`` for CSV only.
        step_key: the name of the step column (``epoch`` for BC, ``env_steps`` for RL).
        resume_after: keep the existing rows with step <= this and continue after it; ``None`` starts a new
            log (an existing file is replaced).
    """

    def __init__(
        self,
        csv_path: Path,
        tensorboard_dir: Path | None = None,
        step_key: str = "step",
        resume_after: int | None = None,
    ) -> None:
        self.csv_path = Path(csv_path)
        self.step_key = step_key
        self._columns: list[str] = [step_key]
        self._rows: list[dict[str, str]] = []
        if resume_after is not None and self.csv_path.is_file():
            self._read_existing(resume_after)
        self._rewrite()
        self._writer: Any = None
        if tensorboard_dir is not None:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_after is None else resume_after + 1
            self._writer = SummaryWriter(str(tensorboard_dir), purge_step=purge)

    def _read_existing(self, resume_after: int) -> None:
        with self.csv_path.open(newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or self.step_key not in reader.fieldnames:
                raise DataError(
                    f"{self.csv_path} has no `{self.step_key}` column; it is not this run's metrics log."
                )
            self._columns = list(reader.fieldnames)
            self._rows = [row for row in reader if int(row[self.step_key]) <= resume_after]

    def _rewrite(self) -> None:
        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=self._columns)
                writer.writeheader()
                writer.writerows(self._rows)

        atomic_write(self.csv_path, write)

    @property
    def rows(self) -> list[dict[str, str]]:
        """The logged rows as strings (what ``csv.DictReader`` would return)."""
        return [dict(row) for row in self._rows]

    def write(self, step: int, metrics: Mapping[str, float | None]) -> None:
        """Log ``metrics`` at ``step`` (``None`` values are left empty and not sent to TensorBoard)."""
        row = {self.step_key: str(int(step))}
        for key, value in metrics.items():
            row[key] = "" if value is None else repr(float(value))
        new_columns = [key for key in row if key not in self._columns]
        self._columns += new_columns
        self._rows.append(row)
        if new_columns:
            self._rewrite()
        else:
            with self.csv_path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=self._columns).writerow(row)
        if self._writer is not None:
            for key, value in metrics.items():
                if value is not None and math.isfinite(float(value)):
                    self._writer.add_scalar(key, float(value), int(step))
            self._writer.flush()

    def close(self) -> None:
        """Close the TensorBoard writer (the CSV is complete after every ``write``)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
