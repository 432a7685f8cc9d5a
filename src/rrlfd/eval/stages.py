"""Where evaluation episodes stop: the furthest task stage each reached, side by side and state by state.

Every UR5 evaluation episode records how far it got (``episodes.csv``'s ``stage``, one of ``UR5Env.stages``),
so two evaluations on the same held-out states (a BC base and its residual) show which failures the residual
removes and which it adds: the base's failure modes, measured.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rrlfd.envs import stage_names
from rrlfd.errors import DataError
from rrlfd.eval.protocol import STAGE_COLUMN, read_episode_rows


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


def _row(cells: Sequence[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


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
    lines = [_row(["furthest stage", *(label for label, _ in stages)]), "|---" * (1 + len(stages)) + "|"]
    for stage in order:
        lines.append(_row([stage, *(list(s.values()).count(stage) for _, s in stages)]))
    lines.append(_row(["episodes", *(len(s) for _, s in stages)]))
    if len(stages) != 2:
        return lines
    (first, a), (second, b) = stages
    seeds = sorted(a.keys() & b.keys())
    if not seeds:
        raise DataError(f"{first!r} and {second!r} share no held-out state; evaluate both on the same seeds.")
    lines += ["", f"{len(seeds)} states: rows {first}'s furthest stage, columns {second}'s.", ""]
    lines += [_row([f"{first} \\ {second}", *order]), "|---" * (1 + len(order)) + "|"]
    for row_stage in order:
        counts = [sum(a[s] == row_stage and b[s] == col for s in seeds) for col in order]
        lines.append(_row([row_stage, *counts]))
    return lines
