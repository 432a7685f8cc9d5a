"""``rrlfd results``: aggregate a results table over seeds (rliable) into ``results.md`` and an HTML page."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import tyro
from tyro.conf import Positional

from rrlfd.experiments.aggregates import DEFAULT_REPS
from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Aggregate DIR/results.csv (from `rrlfd sweep`) over seeds, per task and method variant, with rliable.

    Mean success, IQM and P(improvement over BC), each with a bootstrap 95 % interval, into DIR/results.md
    and DIR/index.html, with DIR/figures/ (learning curves, final bars, grid heat maps, a BC-vs-best video).
    """

    dir: Annotated[Positional[Path], tyro.conf.arg(metavar="DIR")]
    """The directory holding `results.csv` (the rows' run directories are relative to it)."""
    reps: int = DEFAULT_REPS
    """Bootstrap resamples of each 95 % interval."""
    videos: bool = True
    """Film BC and each task's best variant side by side (`--no-videos`: skip; needs the run directories)."""
    title: str = "RRLfD results"
    """The title of the page and of `results.md`."""
    against: tuple[str, ...] = ()
    """Methods of the table (`dmpo-fast`) to meet every other RL method on the same base and frames, state by
    state (two learners head to head)."""
    spec: tuple[Path, ...] = ()
    """Keep only these specs' rows (their BC bases and methods), where several specs share DIR."""
    claims_on: str = "residual"
    """The method whose rows the paper's claims are checked on, task by task (a spec's name: `td3-fast`)."""
    seeds: tuple[int, ...] = ()
    """Keep only these seeds' rows (a sweep under way: the seeds every task has finished)."""
    machine: str | None = None
    """Keep only the rows measured on this machine (their `machine`, `AMD EPYC, 2 cores, AVX-512 BF16`), where
    sessions on other CPUs wrote rows into one table."""
    out: Path | None = None
    """Write `results.md`, `index.html` and `figures/` here instead of into DIR (another report from the same
    table, e.g. a comparison, leaving DIR's own as it is)."""
    claims_into: tuple[Path, ...] = ()
    """Also write the claims table into these files, between their lines `<!-- rrlfd results --claims-into:
    begin -->` (the short table of `claims.md`, a README's) or `<!-- rrlfd results --claims-into: begin full
    -->` (the full one) and `<!-- rrlfd results --claims-into: end -->`."""
    methods_into: tuple[Path, ...] = ()
    """Also write every RL method against its BC at its final budget (one row each) into these files,
    between their lines `<!-- rrlfd results --methods-into: begin -->` and `<!-- rrlfd results
    --methods-into: end -->`."""


def run(args: Args) -> dict[str, Any]:
    """Write the tables, figures and page, and print the summary line."""
    from rrlfd.errors import DataError
    from rrlfd.experiments.cells import spec_rows
    from rrlfd.experiments.claims import claims_target
    from rrlfd.experiments.methods_table import methods_target
    from rrlfd.experiments.results import write_results
    from rrlfd.experiments.spec import SweepSpec
    from rrlfd.experiments.table import RESULTS_FILE, read_rows

    for path in args.claims_into:  # a file without its markers is refused before the work
        claims_target(path)
    for path in args.methods_into:
        methods_target(path)
    rows = read_rows(args.dir / RESULTS_FILE)
    if args.spec:
        rows = spec_rows([SweepSpec.from_file(path) for path in args.spec], args.dir, rows)
    if args.seeds:
        rows = [row for row in rows if row.seed in args.seeds]
        if not rows:
            raise DataError(
                f"{args.dir / RESULTS_FILE} has no row of seeds {list(args.seeds)}; leave out `--seeds`."
            )
    if args.machine is not None:
        machines = sorted({row.machine for row in rows})
        rows = [row for row in rows if row.machine == args.machine]
        if not rows:
            raise DataError(
                f"{args.dir / RESULTS_FILE} has no row measured on {args.machine!r}; its machines: "
                f"{'; '.join(machines)}."
            )
    out_dir = args.dir
    if args.out is not None:  # the rows' runs stay where they are: their paths become absolute
        out_dir = args.out
        rows = [dataclasses.replace(row, run=str((args.dir / row.run).resolve())) for row in rows]
    summary = write_results(
        out_dir, rows, title=args.title, videos=args.videos, reps=args.reps, against=args.against,
        claims_on=args.claims_on, claims_into=args.claims_into, methods_into=args.methods_into,
    )  # fmt: skip
    print_json_line(summary)
    return summary
