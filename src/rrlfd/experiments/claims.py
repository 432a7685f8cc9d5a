"""The paper's claim task by task: one row per task and base for BC and the residual, with ✓ or ✗ per claim.

The row holds BC's and the residual's final mean success over seeds with their 95 % intervals
(``rrlfd.experiments.results``), the states gained and lost against BC pooled over seeds with the sign test
and the successes' length against BC's (``rrlfd.experiments.paired``), the frames and the mean wall time of
the residual's runs. The claims of Alakuijala et al. 2021 it marks, on one method's variants without options
of their own (``residual`` unless the caller names another, as a spec's ``td3-fast``; one row for each BC
base it ran on, a spec's ``bc_grid`` bases beside the default, against that base): the residual beats its
BC base (pooled p < 0.05 with more states gained than lost), with little or no initial drop (its first
evaluation is not significantly below BC), and its successes are shorter than BC's (21 % on average in
the paper). The table comes in full (``results.md``) and in short (a README's); ``splice_into`` writes them
between marker lines of other files, so a README's table is the archive's.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rrlfd.errors import DataError
from rrlfd.eval.report import fmt_interval, fmt_seconds, markdown_table
from rrlfd.experiments.aggregates import Aggregate, Results, Variant, reference_variant
from rrlfd.experiments.paired import Paired, counts, same_machine
from rrlfd.experiments.splice import marked_file, splice_or_refuse, write_blocks
from rrlfd.experiments.table import base_options, options_in_words

RESIDUAL = "residual"
"""The method whose rows the claims are checked on by default."""
CLAIMS = ("beats BC", "little or no initial drop", "shorter successes")
HEADER = (
    "task",
    "seeds",
    "BC",
    "residual",
    "gained / lost (pooled)",
    "frames",
    "mean wall time",
    *CLAIMS,
)


WHOLE_HORIZON = "successes evaluated to the whole horizon"
"""Why a length claim is unmarked where an evaluation ran every success to the horizon."""


def beats_bc(pair: Paired) -> bool:
    """The paper's first claim on one comparison: significantly more states gained than lost."""
    return pair.significant and pair.pooled.gained > pair.pooled.lost


def _mark(holds: bool, why: str) -> str:
    return ("✓ " if holds else "✗ ") + why


def paper_claims(curve: Sequence[Paired], full_horizon: bool = False) -> dict[str, str]:
    """Claim -> ✓ or ✗ with the numbers behind it, from one variant's comparisons in increasing frames.

    ``full_horizon``: an evaluation ran every success to the task's horizon (Adroit's, before episodes
    ended where their success is decided), so where no seed's lengths tell, the length claim gets no mark.
    """
    first, last = curve[0], curve[-1]
    beats = beats_bc(last)
    drop = first.significant and first.pooled.lost > first.pooled.gained
    ratio = last.length_ratio
    if ratio is not None:
        shorter = _mark(ratio < 1, f"{ratio:.2f} × BC's length")
    else:
        shorter = f"– ({WHOLE_HORIZON})" if full_horizon else "–"
    return {
        "beats BC": _mark(beats, f"p = {last.pooled.p_value:.2g}"),
        "little or no initial drop": _mark(not drop, f"{counts(first)} at {first.frames:,} frames"),
        "shorter successes": shorter,
    }


def _runs_full_horizon(variants: Sequence[Variant]) -> bool:
    """Whether a final evaluation of ``variants`` ran every success to the task's horizon."""
    return any(r.whole_horizon for v in variants for r in v.final_rows)


def _interval(agg: Aggregate, markup: bool) -> str:
    return fmt_interval(agg.mean.value, agg.mean.low, agg.mean.high, markup=markup)


def _base_label(task: str, options: str) -> str:
    """The row's name: the task, with its base's grid point other than the default (``door (5 demos)``)."""
    words = options_in_words(options)
    return f"{task} ({words})" if words else task


@dataclass(frozen=True)
class ClaimPair:
    """One row of the claims table: ``method`` on one BC base of a task, against that base."""

    task: str
    name: str
    """The row's name: the task, with its base's grid point when it is not the default (``_base_label``)."""
    bc: Variant
    residual: Variant
    curve: tuple[Paired, ...]
    """The residual against the base state by state, in increasing frames."""


def claim_pairs(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> list[ClaimPair]:
    """Each task and BC base that has BC and ``method`` compared state by state, the default base first.

    ``method``'s variants without options of their own count: the one on the default base, and one per
    ``bc_grid`` base it ran on (its options are that base's ``bc.*`` alone), each against its own base.
    """
    pairs = []
    for task in results.tasks:
        for residual in sorted(results.of_task(task), key=lambda v: v.final.options != "{}"):
            options = residual.final.options
            if residual.final.method != method or base_options(options) != options:
                continue
            bc = reference_variant(results.variants, task, options)
            curve = sorted(
                (p for p in paired if (p.task, p.method, p.options) == (task, method, options)),
                key=lambda p: p.frames,
            )
            if bc is not None and curve:
                pairs.append(ClaimPair(task, _base_label(task, options), bc, residual, tuple(curve)))
    return pairs


def base_points(pairs: Sequence[ClaimPair]) -> list[tuple[str, float, float]]:
    """(row name, BC's success, the method's final success) per seed of each ``claim_pairs`` row.

    Only the seeds whose base and run ran on one machine (elsewhere the run did not start from that base).
    """
    points = []
    for pair in pairs:
        bases = {row.seed: row for row in pair.bc.final_rows}
        for row in pair.residual.final_rows:
            base = bases.get(row.seed)
            if base is not None and same_machine(base, row):
                points.append((pair.name, base.success, row.success))
    return points


def claim_rows(
    results: Results, paired: Sequence[Paired], markup: bool, method: str = RESIDUAL
) -> list[list[str]]:
    """One row (``HEADER``) per ``claim_pairs`` entry.

    Args:
        results: the aggregated table (the means and intervals).
        paired: the state-by-state comparisons (``pair_with_bc``).
        markup: HTML cells (escaped text, intervals in grey), else markdown's plain text.
        method: the residual's method name in the table.
    """
    rows = []
    for pair in claim_pairs(results, paired, method):
        claims = paper_claims(pair.curve, _runs_full_horizon((pair.bc, pair.residual)))
        rows.append(_claim_row(pair.name, pair.bc, pair.residual, pair.curve, claims, markup))
    return rows


def _claim_row(
    name: str, bc: Variant, residual: Variant, curve: Sequence[Paired], claims: dict[str, str], markup: bool
) -> list[str]:
    final = residual.final
    text = [counts(curve[-1]), f"{final.frames:,}", fmt_seconds(final.wall_s), *(claims[c] for c in CLAIMS)]
    text = [html.escape(cell) for cell in text] if markup else text
    name = html.escape(name) if markup else name
    return [name, str(final.n), bc_interval(bc, residual, markup), _interval(final, markup), *text]


def bc_interval(bc: Variant, residual: Variant, markup: bool) -> str:
    """BC's final success on the residual's seeds and machines (a sweep under way: BC may have more).

    Its aggregate where the runs are the same seeds; on one seed that run's Wilson interval; else the mean.
    """
    ran = {(row.seed, row.machine) for row in residual.final_rows}
    rows = [row for row in bc.final_rows if (row.seed, row.machine) in ran]
    if len(rows) == len(bc.final_rows) or not rows:
        return _interval(bc.final, markup)
    if len(rows) == 1:
        return fmt_interval(rows[0].success, rows[0].ci_low, rows[0].ci_high, markup=markup)
    return fmt_interval(sum(row.success for row in rows) / len(rows), None, None, markup=markup)


def note(method: str = RESIDUAL) -> str:
    """What the claims table shows, naming the method whose rows it checks."""
    return (
        f"The paper's claims checked task by task on the `{method}` rows: BC and the residual's final mean "
        "success over seeds [95 % interval]; the states gained / lost against the same seed's BC, pooled "
        "over seeds, with the exact sign test (beats BC: p < 0.05 with more gained); the initial drop: the "
        "first evaluation significantly below BC; the successes' mean length against BC's (the paper: 21 % "
        "shorter)."
    )


def claims_summary(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> str:
    """The claims over all rows in a sentence: on how many the residual beats BC, the mean length ratio.

    '' without a row. The mean is over the rows whose final comparison has a length ratio (the paper's 21 %
    is such a mean over its tasks).
    """
    finals = [pair.curve[-1] for pair in claim_pairs(results, paired, method)]
    if not finals:
        return ""
    beats = sum(beats_bc(p) for p in finals)
    text = f"Over the {len(finals)} rows: the residual beats BC on {beats} (the paper: on every task)"
    ratios = [p.length_ratio for p in finals if p.length_ratio is not None]
    if ratios:
        mean = sum(ratios) / len(ratios)
        rows = f"{len(ratios)} row" + ("s" if len(ratios) > 1 else "")
        text += (
            f"; its successes take {mean:.2f} × BC's length on average over {rows} with lengths (the paper: "
            "0.79, 21 % shorter)"
        )
    return text + "."


def seeds_by_machine(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> str:
    """Which machine ran which row's seeds, in a sentence; '' where every run of the rows ran on one."""
    ran: dict[str, dict[str, list[int]]] = {}
    for pair in claim_pairs(results, paired, method):
        for row in pair.residual.final_rows:
            ran.setdefault(row.machine, {}).setdefault(pair.name, []).append(row.seed)
    if len(ran) < 2:
        return ""
    parts = [
        f"{machine}: "
        + ", ".join(f"{name} {'/'.join(map(str, sorted(seeds)))}" for name, seeds in rows.items())
        for machine, rows in sorted(ran.items())
    ]
    return "Seeds by machine (each seed's BC and residual on one): " + "; ".join(parts) + "."


def full_table(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> list[str]:
    """The markdown lines of the claims table on ``method`` with its note and summary ([] without a row)."""
    rows = claim_rows(results, paired, markup=False, method=method)
    if not rows:
        return []
    lines = [note(method), "", *markdown_table(HEADER, rows)]
    machines = seeds_by_machine(results, paired, method)
    return [*lines, "", claims_summary(results, paired, method), *(["", machines] if machines else [])]


def claims_markdown(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> list[str]:
    """``full_table`` under its heading, for ``results.md`` ([] without a row)."""
    table = full_table(results, paired, method)
    return ["", "### The paper's claim, task by task", "", *table] if table else []


SHORT_HEADER = ("task", "seeds", "BC", "residual", "gained / lost (pooled), sign test", "successes' length")
"""The claims table in short, as a README shows it."""
CLAIMS_BEGIN = "<!-- rrlfd results --claims-into: begin -->"
"""Where ``splice_claims`` writes the short table (a README's)."""
CLAIMS_BEGIN_FULL = "<!-- rrlfd results --claims-into: begin full -->"
"""Where it writes the full table, with its note and summary (a results document's)."""
CLAIMS_END = "<!-- rrlfd results --claims-into: end -->"


def _length_cell(pair: ClaimPair) -> str:
    ratio = pair.curve[-1].length_ratio
    if ratio is not None:
        return f"{ratio:.2f} × BC's"
    return "(evaluated to the horizon)" if _runs_full_horizon((pair.bc, pair.residual)) else "–"


def short_table(results: Results, paired: Sequence[Paired], method: str = RESIDUAL) -> list[str]:
    """The claims table's markdown lines in ``SHORT_HEADER``'s six columns ([] without a row).

    The residual's interval is in bold where it beats BC (the first claim).
    """
    pairs = claim_pairs(results, paired, method)
    if not pairs:
        return []
    rows = []
    for pair in pairs:
        residual = _interval(pair.residual.final, markup=False)
        cells = [
            pair.name,
            str(pair.residual.final.n),
            bc_interval(pair.bc, pair.residual, markup=False),
            f"**{residual}**" if beats_bc(pair.curve[-1]) else residual,
            counts(pair.curve[-1]),
            _length_cell(pair),
        ]
        rows.append(cells)
    return markdown_table(SHORT_HEADER, rows)


STRENGTH_BANDS = (0.0, 0.3, 0.6, 0.9, 1.0)
"""The bands of base success ``strength_summary`` groups the points in (the last includes 100 %)."""


def strength_summary(points: Sequence[tuple[str, float, float]]) -> str:
    """In words: how many points end above, level with and below their base, and the mean gain per band."""
    gains = [(base, run - base) for _, base, run in points]
    above, below = sum(g > 0 for _, g in gains), sum(g < 0 for _, g in gains)
    parts = []
    for low, high in zip(STRENGTH_BANDS, STRENGTH_BANDS[1:], strict=False):
        last = high == STRENGTH_BANDS[-1]
        band = [100 * g for b, g in gains if low <= b and (b < high or last)]
        if band:
            parts.append(f"{100 * low:.0f}-{100 * high:.0f} % ({len(band)}): {sum(band) / len(band):+.1f} "
                         f"points ({min(band):+.1f} to {max(band):+.1f})")  # fmt: skip
    return (
        f"Of {len(gains)} seed × base pairs, {above} end above their base, {len(gains) - above - below} "
        f"level, {below} below. Mean gain by the base's success: {'; '.join(parts)}."
    )


def write_short_table(path: Path, short: list[str]) -> list[str]:
    """Write the short table (``short_table``) to ``path``, or remove an earlier report's; return it."""
    if short:
        path.write_text("\n".join(short) + "\n")
    else:  # an earlier report's table would no longer be this table's
        path.unlink(missing_ok=True)
    return short


CLAIMS_TABLE = "the claims table"
"""What ``--claims-into`` writes, as its errors name it."""


def splice_claims(text: str, short: Sequence[str], full: Sequence[str], source: str) -> str:
    """``text`` with each block between a begin marker and the next ``CLAIMS_END`` replaced by a table.

    ``short`` (``short_table``'s lines) goes after ``CLAIMS_BEGIN``, ``full`` (``full_table``'s) after
    ``CLAIMS_BEGIN_FULL``; everything outside the blocks stays as it was.

    Raises:
        DataError: no block, or a marker without its pair (``source`` names the file).
    """
    tables = {CLAIMS_BEGIN: short, CLAIMS_BEGIN_FULL: full}
    return splice_or_refuse(text, tables, CLAIMS_END, source, CLAIMS_TABLE)


def claims_target(path: Path) -> str:
    """The text of a file to write the claims into, checked for its markers (before any work is done).

    Raises:
        DataError: no such file, or no block of markers in it.
    """
    return marked_file(path, "--claims-into", (CLAIMS_BEGIN, CLAIMS_BEGIN_FULL), CLAIMS_END, CLAIMS_TABLE)


def splice_into(paths: Sequence[Path], short: Sequence[str], full: Sequence[str], method: str) -> None:
    """Write the claims tables between the markers of each of ``paths``, each file atomically."""
    if paths and not short:
        raise DataError(
            f"--claims-into: the table has no claims to write (no `{method}` rows compared with their BC); "
            f"{', '.join(map(str, paths))} left as they were. Name the method with `--claims-on`."
        )
    tables = {CLAIMS_BEGIN: short, CLAIMS_BEGIN_FULL: full}
    write_blocks(paths, "--claims-into", tables, CLAIMS_END, CLAIMS_TABLE)
