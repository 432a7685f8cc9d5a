"""Where evaluation episodes stop: the furthest task stage each reached, side by side and state by state.

Every UR5 evaluation episode records how far it got (``episodes.csv``'s ``stage``, one of ``UR5Env.stages``),
so two evaluations on the same held-out states (a BC base and its residual) show which failures the residual
removes and which it adds: the base's failure modes, measured.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from rrlfd.envs import stage_names
from rrlfd.errors import DataError
from rrlfd.eval.protocol import STAGE_COLUMN, read_episode_rows
from rrlfd.eval.report import markdown_table


def read_stages(eval_dir: Path) -> dict[int, str]:
    """Seed -> the furthest stage its episode reached, from an evaluation directory.

    Raises:
        DataError: no episodes there, or an ``episodes.csv`` written before stages were recorded.
    """
    rows = read_episode_rows(eval_dir)
    if not rows:
        raise DataError(
            f"{eval_dir}: no episodes.csv; give an evaluation directory (`rrlfd eval` writes one)."
        )
    if STAGE_COLUMN not in rows[0]:
        raise DataError(
            f"{eval_dir}: its episodes.csv has no `{STAGE_COLUMN}` column (written before stages were "
            "recorded); evaluate the run again with `rrlfd eval`."
        )
    return {int(row["seed"]): row[STAGE_COLUMN] for row in rows}


Table = tuple[list[str], list[list[str]]]
"""A table's header and rows, as text (``rrlfd.eval.report``'s ``markdown_table`` or ``table`` renders it)."""
StageMap = Mapping[int, str]
"""Held-out seed -> the furthest stage its episode reached (``read_stages``)."""


def count_table(order: Sequence[str], columns: Sequence[tuple[str, Sequence[str]]]) -> Table:
    """Per stage (rows, in ``order``), the episodes of each column whose furthest stage it is.

    Args:
        order: the task's stages.
        columns: (label, the furthest stage of each of its episodes).
    """
    rows = [[stage, *(str(list(reached).count(stage)) for _, reached in columns)] for stage in order]
    rows.append(["episodes", *(str(len(reached)) for _, reached in columns)])
    return ["furthest stage", *(label for label, _ in columns)], rows


def move_table(
    order: Sequence[str], labels: tuple[str, str], pairs: Sequence[tuple[StageMap, StageMap]]
) -> tuple[Table, int]:
    """How many states went from each furthest stage of the first to each of the second, and the states.

    Args:
        order: the task's stages.
        labels: the two evaluations' names.
        pairs: (first's, second's) seed -> stage maps, e.g. one pair per training seed; their common
            states are pooled.
    """
    moves = [(a[s], b[s]) for a, b in pairs for s in sorted(a.keys() & b.keys())]
    header = [f"{labels[0]} \\ {labels[1]}", *order]
    return (header, [[row, *(str(moves.count((row, col))) for col in order)] for row in order]), len(moves)


def move_caption(labels: tuple[str, str], states: int) -> str:
    """What a ``move_table`` shows."""
    return f"{states} states: rows {labels[0]}'s furthest stage, columns {labels[1]}'s."


def stages_markdown(task: str, evals: Sequence[tuple[str, Path]]) -> list[str]:
    """Markdown tables: episodes per furthest stage for each evaluation; for two, the state-by-state moves.

    Args:
        task: the task (its ``stage_names`` give the rows' order).
        evals: (label, evaluation directory) pairs, e.g. BC's and its residual's on the same states.

    Raises:
        DataError: a task without stages, an evaluation without them, or two with no state in common.
    """
    order = stage_names(task)
    if not order:
        raise DataError(f"task {task!r} records no stages (only the UR5 tasks do).")
    stages = [(label, read_stages(path)) for label, path in evals]
    lines = markdown_table(*count_table(order, [(label, list(s.values())) for label, s in stages]))
    if len(stages) != 2:
        return lines
    (first, a), (second, b) = stages
    if not a.keys() & b.keys():
        raise DataError(f"{first!r} and {second!r} share no held-out state; evaluate both on the same seeds.")
    moves, states = move_table(order, (first, second), [(a, b)])
    return [*lines, "", move_caption((first, second), states), "", *markdown_table(*moves)]
