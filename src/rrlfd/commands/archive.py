"""``rrlfd archive``: copy a sweep's records (not its weights) into an archive ``rrlfd results`` reads."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import tyro
from tyro.conf import Positional

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Copy DIR's results table and its runs' records into `--to`, merged with what the archive holds.

    The records: configs, summaries, evaluations, episodes, metrics; not checkpoints, replay, datasets, logs.

    A run archived again replaces its earlier copy; the archive's other runs and rows stay. `rrlfd results
    ARCHIVE --no-videos` then regenerates the tables and figures on any machine.
    """

    dir: Annotated[Positional[Path], tyro.conf.arg(metavar="DIR")]
    """The sweep directory (holds `results.csv`)."""
    to: Path
    """The archive (created if absent), e.g. `results/` in the repository."""
    spec: tuple[Path, ...] = ()
    """Archive only these specs' rows and runs, where several specs share DIR."""


def run(args: Args) -> dict[str, Any]:
    """Archive and print the summary line."""
    from dataclasses import asdict

    from rrlfd.experiments.archive import archive_sweep
    from rrlfd.experiments.cells import spec_rows
    from rrlfd.experiments.spec import SweepSpec
    from rrlfd.experiments.table import RESULTS_FILE, read_rows

    rows = None
    if args.spec:
        specs = [SweepSpec.from_file(path) for path in args.spec]
        rows = spec_rows(specs, args.dir, read_rows(args.dir / RESULTS_FILE))
    summary = {"dir": str(args.dir), "to": str(args.to), **asdict(archive_sweep(args.dir, args.to, rows))}
    print_json_line(summary)
    return summary
