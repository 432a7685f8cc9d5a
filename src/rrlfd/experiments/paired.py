"""Each method against its BC base (or another method) on the same held-out states, seed by seed and pooled.

For a variant at one frame count, per seed: the states it solves and the same seed's BC does not (gained),
the reverse (lost), and the exact sign test (``rrlfd.eval.stats.paired_sign_test``). Over seeds the
(seed, state) pairs are pooled into one sign test. Beside it, the mean length of the successful episodes
against BC's (Alakuijala et al. 2021: the residual's successes are 21 % shorter on average). Against another
method (``pair_with_method``: two learners head to head), each variant meets that method on the same base
at the same frame count.

The paper's claims, task by task, are checked on these comparisons in ``rrlfd.experiments.claims``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rrlfd import runs
from rrlfd.errors import ConfigError
from rrlfd.eval.protocol import DEFAULT_EVAL_SEED, default_eval_dir, read_per_seed_success
from rrlfd.eval.report import markdown_table
from rrlfd.eval.stats import PairedComparison, paired_sign_test
from rrlfd.experiments.aggregates import BC_METHOD, task_rank
from rrlfd.experiments.table import ResultRow, base_options, group_rows, reference_base

ALPHA = 0.05
"""The sign test's significance level."""


@dataclass(frozen=True)
class Paired:
    """One variant at one frame count against its reference (BC, or a method), on the seeds both have."""

    task: str
    method: str
    options: str
    label: str
    frames: int
    reference_success: float
    """Mean over the paired seeds of the reference's success rate (BC's, or the method's it meets)."""
    success: float
    """Mean over the paired seeds of this variant's success rate."""
    per_seed: tuple[tuple[int, PairedComparison], ...]
    pooled: PairedComparison
    length_ratio: float | None
    """Mean over seeds of (mean success length) / (BC's); ``None`` where no seed has successes in both
    whose lengths tell when the task was solved (``ResultRow.whole_horizon``)."""
    reference: str = "BC"
    """What it is compared with: ``BC`` or the reference method's label."""

    @property
    def significant(self) -> bool:
        """Whether the pooled sign test rejects equal success at ``ALPHA``."""
        return self.pooled.p_value < ALPHA


def _in_task_order(item: tuple[tuple[str, str, str], Any]) -> tuple[Any, ...]:
    """Sort key of a (task, method, options) group: tasks in the paper's order, then method and options."""
    (task, method, options), _ = item
    return (task_rank(task), method, options)


def _length_ratio(pairs: Sequence[tuple[ResultRow, ResultRow]]) -> float | None:
    ratios = [
        row.success_length / bc.success_length
        for bc, row in pairs
        if row.success_length is not None
        and bc.success_length  # neither None nor 0
        and not (row.whole_horizon or bc.whole_horizon)
    ]
    return float(np.mean(ratios)) if ratios else None


def same_machine(first: ResultRow, second: ResultRow) -> bool:
    """Whether two rows of one seed ran on the same machine (so the method ran on that seed's base)."""
    return first.machine == second.machine


Successes = Callable[[Path, ResultRow], dict[int, bool]]
"""``(out_dir, row) -> {held-out seed: success}`` of a row's evaluation."""


def _pair(
    out_dir: Path,
    bc_rows: dict[int, ResultRow],
    rows: dict[int, ResultRow],
    successes: Successes,
    reference: str = "BC",
) -> Paired | None:
    """One variant's rows at one frame count against the reference's (BC's), on the seeds both have.

    A seed whose two runs name different machines is left out: another CPU trains another base from the
    same seed (an archive merged from two machines), so its residual did not start from that BC.
    """
    pairs = [(bc_rows[s], rows[s]) for s in sorted(rows) if s in bc_rows]
    pairs = [(bc, row) for bc, row in pairs if same_machine(bc, row)]
    per_seed, bc_all, all_ = [], {}, {}
    for bc, row in pairs:
        first, second = successes(out_dir, bc), successes(out_dir, row)
        if not first or not set(first) & set(second):
            continue  # a table copied without its run directories: nothing to pair
        per_seed.append((row.seed, paired_sign_test(first, second)))
        bc_all.update({(row.seed, state): ok for state, ok in first.items()})
        all_.update({(row.seed, state): ok for state, ok in second.items()})
    if not per_seed:
        return None
    seeds = {seed for seed, _ in per_seed}
    kept = [(bc, row) for bc, row in pairs if row.seed in seeds]
    first = kept[0][1]
    return Paired(
        task=first.task, method=first.method, options=first.options, label=first.label, frames=first.frames,
        reference_success=float(np.mean([bc.success for bc, _ in kept])),
        success=float(np.mean([row.success for _, row in kept])),
        per_seed=tuple(per_seed), pooled=paired_sign_test(bc_all, all_), length_ratio=_length_ratio(kept),
        reference=reference,
    )  # fmt: skip


def evaluation_dir(run_dir: Path, frames: int, episodes: int) -> Path:
    """Where a run's evaluation at ``frames`` lies: its ``evaluations.json`` record (RL runs), else BC's.

    Args:
        run_dir: the run directory.
        frames: the evaluation's frame count.
        episodes: its number of episodes (a BC run's evaluation directory is named by it).
    """
    from rrlfd.rl.residual import EVAL_HISTORY_FILE  # torch: only when a run is read

    history = run_dir / EVAL_HISTORY_FILE
    if history.is_file():
        # A sweep's row names the budget; N envs step past it, so its evaluation is the first at or after it.
        later = [r for r in runs.read_json(history)["evaluations"] if r["frames"] >= frames]
        if later:
            record = min(later, key=lambda r: r["frames"])
            # Runs before the one-directory layout wrote eval/residual_<frames>.csv.
            return run_dir / record.get("eval_dir", f"eval/residual_{record['frames']:09d}")
    return default_eval_dir(run_dir, DEFAULT_EVAL_SEED, episodes)


def state_success(out_dir: Path, row: ResultRow) -> dict[int, bool]:
    """Held-out seed -> success of a row's evaluation ({} where its episodes are not there)."""
    return read_per_seed_success(evaluation_dir(out_dir / row.run, row.frames, row.episodes))


def pair_with_bc(
    out_dir: Path, rows: Sequence[ResultRow], successes: Successes = state_success
) -> list[Paired]:
    """Every non-BC variant at every frame count against its task's BC, state by state.

    Args:
        out_dir: the results directory (the rows' runs are relative to it).
        rows: the table's rows.
        successes: ``(out_dir, row) -> {held-out seed: success}`` (default: the row's ``episodes.csv``).

    Returns:
        One entry per (task, variant, frame count) that shares seeds and episodes with a BC row, in the
        table's task, method and frame order. BC is the variant's own base (its ``bc.*`` options), else the
        task's BC without options (else the first).
    """
    groups = group_rows(rows)
    out = []
    for (task, method, options), by_frames in sorted(groups.items(), key=_in_task_order):
        if method == "bc":
            continue
        chosen = reference_base([k[2] for k in sorted(groups) if k[:2] == (task, "bc")], options)
        if chosen is None:
            continue
        bc_key = (task, "bc", chosen)
        bc_rows = groups[bc_key][max(groups[bc_key])]
        for frames in sorted(by_frames):
            paired = _pair(out_dir, bc_rows, by_frames[frames], successes)
            out += [paired] if paired is not None else []
    return out


def check_rl_method(rows: Sequence[ResultRow], method: str, flag: str) -> None:
    """Raise a ConfigError naming ``flag`` unless ``method`` is an RL method of the table."""
    methods = sorted({row.method for row in rows} - {BC_METHOD})
    if method not in methods:
        raise ConfigError(
            f"{flag} {method!r}: the table has no such RL method; its methods are: "
            f"{', '.join(methods) or '(none)'}."
        )


def pair_with_method(
    out_dir: Path, rows: Sequence[ResultRow], reference: str, successes: Successes = state_success
) -> list[Paired]:
    """Every other RL variant against ``reference``'s, on the same base, at the same frame counts.

    Args:
        out_dir: the results directory (the rows' runs are relative to it).
        rows: the table's rows.
        reference: a method of the table (``dmpo-fast``): its variant on each base (its options are only
            the base's ``bc.*`` ones) meets every other non-BC variant on that base.
        successes: ``(out_dir, row) -> {held-out seed: success}`` (default: the row's ``episodes.csv``).

    Raises:
        ConfigError: ``reference`` is not a method of the table, or is BC.
    """
    check_rl_method(rows, reference, "--against")
    groups = group_rows(rows)
    out = []
    for (task, method, options), by_frames in sorted(groups.items(), key=_in_task_order):
        ref = groups.get((task, reference, base_options(options)))
        if method in (BC_METHOD, reference) or ref is None:
            continue
        (label,) = {row.label for by_seed in ref.values() for row in by_seed.values()}  # one variant
        for frames in sorted(set(by_frames) & set(ref)):
            paired = _pair(out_dir, ref[frames], by_frames[frames], successes, reference=label)
            out += [paired] if paired is not None else []
    return out


def counts(p: Paired) -> str:
    """``gained / lost, p = …`` of the pooled comparison."""
    return f"{p.pooled.gained} / {p.pooled.lost}, p = {p.pooled.p_value:.2g}"


def paired_header(reference: str = "BC") -> tuple[str, ...]:
    """The columns of a state-by-state table against ``reference``."""
    return (
        "task", "method", "frames", "seeds", reference, "method's", "gained / lost (pooled)", "per seed",
        f"success length vs {reference}",
    )  # fmt: skip


def paired_cells(p: Paired) -> list[str]:
    """A table row of one comparison (plain text; escape for HTML)."""
    per_seed = "; ".join(f"s{seed}: {c.gained} / {c.lost}" for seed, c in p.per_seed)
    ratio = "–" if p.length_ratio is None else f"{p.length_ratio:.2f} ×"
    return [
        p.task, p.label, f"{p.frames:,}", str(len(p.per_seed)), f"{100 * p.reference_success:.1f} %",
        f"{100 * p.success:.1f} %", counts(p), per_seed, ratio,
    ]  # fmt: skip


def paired_title(reference: str = "BC") -> str:
    """The heading of a state-by-state table against ``reference``."""
    return f"Against {reference}, state by state"


def paired_markdown(paired: Sequence[Paired], reference: str = "BC") -> list[str]:
    """The markdown lines of the state-by-state comparison with ``reference`` ([] without pairs)."""
    if not paired:
        return []
    note = _PAIRED_NOTE if reference == "BC" else _METHOD_NOTE.format(reference=reference)
    header = paired_header(reference)
    lines = ["", f"### {paired_title(reference)}", "", note, ""]
    return lines + markdown_table(header, [[c.replace("|", "\\|") for c in paired_cells(p)] for p in paired])


_PAIRED_NOTE = (
    "Each method against the same seed's BC base (run on the same machine) on the same held-out states: "
    "states gained / lost "
    "(solved by one and not the other), with the exact sign test over the pooled (seed, state) pairs, and "
    "the mean length of successful episodes against BC's."
)
_METHOD_NOTE = (
    "Each method against {reference} on the same BC base, at the same frame count, on the same held-out "
    "states: states gained / lost, with the exact sign test over the pooled (seed, state) pairs."
)
