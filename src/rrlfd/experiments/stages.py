"""Where BC's and the residual's episodes stop, for each row of the claims table on a task with stages.

Each UR5 evaluation records every episode's furthest stage (``rrlfd.eval.stages``); here the BC base's and
the residual's final evaluations are pooled over their common seeds: the episodes per stage, and which
stage each held-out state moved from and to (the base's failure modes the residual removes or adds).
Evaluations written before the stage column existed are left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rrlfd.envs import TASKS, stage_names
from rrlfd.errors import DataError
from rrlfd.eval.report import markdown_table
from rrlfd.eval.stages import (
    StageMap,
    Table,
    count_table,
    move_caption,
    move_table,
    read_stages,
)
from rrlfd.experiments.aggregates import Results, Variant
from rrlfd.experiments.claims import RESIDUAL, claim_pairs
from rrlfd.experiments.paired import Paired, evaluation_dir


def _seed_stages(out_dir: Path, variant: Variant) -> dict[int, StageMap] | None:
    """Training seed -> its final evaluation's stages (``None`` if one was written without them)."""
    try:
        return {
            row.seed: read_stages(evaluation_dir(out_dir / row.run, row.frames, row.episodes))
            for row in variant.final_rows
        }
    except DataError:
        return None


@dataclass(frozen=True)
class StageBlock:
    """One claims row's stages: BC's and the residual's episodes per furthest stage, and the moves."""

    title: str
    counts: Table
    moves: Table
    caption: str


NOTE = (
    "Each held-out episode's furthest stage (the UR5 tasks' `stages`), BC's and the residual's final "
    "evaluation pooled over the seeds both have, then state by state."
)
TITLE = "Where the episodes stop"


def stage_blocks(
    out_dir: Path, results: Results, paired: Sequence[Paired], method: str = RESIDUAL
) -> list[StageBlock]:
    """A block per claims row (``claim_pairs``) on a task with stages whose evaluations recorded them."""
    blocks = []
    for pair in claim_pairs(results, paired, method):
        order = stage_names(pair.task) if pair.task in TASKS else ()
        bc, residual = _seed_stages(out_dir, pair.bc), _seed_stages(out_dir, pair.residual)
        if not order or bc is None or residual is None:
            continue
        seeds = sorted(bc.keys() & residual.keys())
        labels = ("BC", f"{method} at {pair.residual.final.frames:,}")
        columns = [(label, [s for seed in seeds for s in by_seed[seed].values()])
                   for label, by_seed in zip(labels, (bc, residual), strict=True)]  # fmt: skip
        moves, states = move_table(order, labels, [(bc[s], residual[s]) for s in seeds])
        title = f"{pair.name} (seeds {', '.join(map(str, seeds))})"
        blocks.append(StageBlock(title, count_table(order, columns), moves, move_caption(labels, states)))
    return blocks


def stages_markdown(blocks: Sequence[StageBlock]) -> list[str]:
    """The markdown lines of the section ([] without a block)."""
    if not blocks:
        return []
    lines = ["", f"### {TITLE}", "", NOTE]
    for b in blocks:
        lines += ["", f"#### {b.title}", "", *markdown_table(*b.counts), "", b.caption, ""]
        lines += markdown_table(*b.moves)
    return lines
