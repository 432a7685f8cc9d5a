"""What ``rrlfd results`` computes: estimates with intervals, per-variant curves, and the whole table.

``rrlfd.experiments.results`` fills these in from a results table (rliable's aggregates); the figures, the
claims table and the pages read them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rrlfd.envs.registry import TASKS
from rrlfd.experiments.table import ResultRow, reference_base

BC_METHOD = "bc"
ALL_TASKS = "all tasks"
"""The task name of the aggregates over every task."""


def task_rank(task: str) -> tuple[int, str]:
    """Sort key of tasks: the registry's order (the paper's: the UR5 tasks, then Adroit's), others after."""
    known = list(TASKS)
    return (known.index(task) if task in known else len(known), task)


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % interval.

    ``None`` ends: no interval (one seed over all tasks, or an IQM or P(improvement) before the final frame
    count unless asked for).
    """

    value: float
    low: float | None
    high: float | None


@dataclass(frozen=True)
class Aggregate:
    """One variant's scores over seeds at one frame count, on one task (or on all tasks)."""

    task: str
    method: str
    options: str
    label: str
    frames: int
    seeds: tuple[int, ...]
    mean: Estimate
    iqm: Estimate
    improvement: Estimate | None
    """P(a seed of this variant beats a seed of BC); ``None`` for BC itself or a task without BC rows."""
    wall_s: float
    """Mean wall time of the runs."""

    @property
    def n(self) -> int:
        """The number of seeds."""
        return len(self.seeds)


@dataclass(frozen=True)
class Variant:
    """A method with one grid point on one task: its learning curve and the rows of its final evaluation."""

    curve: tuple[Aggregate, ...]
    """One aggregate per frame count, in increasing frames."""
    final_rows: tuple[ResultRow, ...]
    """The rows at the final frame count, by seed."""

    @property
    def final(self) -> Aggregate:
        """The aggregate at the largest frame count."""
        return self.curve[-1]

    @property
    def is_bc(self) -> bool:
        """Whether this is the BC base."""
        return self.final.method == BC_METHOD


@dataclass(frozen=True)
class Results:
    """Every variant of every task, the all-tasks aggregates and the machines the runs ran on."""

    variants: tuple[Variant, ...]
    overall: tuple[Aggregate, ...]
    machines: tuple[str, ...]

    @property
    def tasks(self) -> list[str]:
        """The tasks, in the paper's order (``task_rank``)."""
        return sorted({v.final.task for v in self.variants}, key=task_rank)

    def of_task(self, task: str) -> list[Variant]:
        """The variants of a task: BC first, then by method and grid point."""
        return [v for v in self.variants if v.final.task == task]

    def bc(self, task: str) -> Variant | None:
        """The task's BC variant (the one without options if the table holds several)."""
        return reference_variant(self.variants, task)

    def best(self, task: str) -> Variant | None:
        """The non-BC variant of a task with the highest final mean success."""
        others = [v for v in self.of_task(task) if not v.is_bc]
        return max(others, key=lambda v: v.final.mean.value, default=None)


def reference_variant(variants: Sequence[Variant], task: str, options: str = "{}") -> Variant | None:
    """The BC variant a task's variant with ``options`` is compared with (``table.reference_base``)."""
    candidates = [v for v in variants if v.is_bc and v.final.task == task]
    chosen = reference_base([v.final.options for v in candidates], options)
    return next((v for v in candidates if v.final.options == chosen), None)
