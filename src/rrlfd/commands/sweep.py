"""``rrlfd sweep``: run a grid of tasks × methods × seeds from a spec file into one results table."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Run every cell of a sweep spec (demos, BC bases, RL methods on them) as ordinary runs under `--out`.

    Finished cells are skipped, interrupted ones resume first, the rest start seed by seed (every task's
    first seed before any task's second), a failed cell is recorded with its error and the rest go on;
    every evaluation becomes a row of OUT/results.csv, which `rrlfd results OUT` aggregates.
    The spec format: sweeps/tiny.yaml.
    """

    spec: tyro.conf.Positional[tuple[Path, ...]]
    """The sweep spec (YAML); several that share `--out` run their cells once each, in one set of slots."""
    out: Path
    """The sweep's directory (its cells, datasets and results.csv); rerun with the same one to continue."""
    tasks: tuple[str, ...] = ()
    """Run only these of the spec's tasks (their cells alone; the table keeps every other row). With several
    specs, `--tasks`, `--seeds` and `--methods` keep what each spec has of them."""
    seeds: tuple[int, ...] = ()
    """Run only these of the spec's seeds (e.g. one seed of every task first)."""
    methods: tuple[str, ...] = ()
    """Run only these of the spec's methods (by their names in the spec), beside the bases they need;
    `bc`: the bases alone."""
    max_frames: int = 0
    """Cap every method's budgets at this many frames (0: the spec's); the whole spec later resumes them."""
    slots: int = 1
    """Cells run at once."""
    backend: Literal["local", "ray"] = "local"
    """`local`: child processes on this machine; `ray`: Ray tasks on the cluster `RAY_ADDRESS` names (every
    node must see `--out`)."""
    threads: int = 0
    """Cores per cell: torch threads and evaluation workers (0: this machine's cores / slots)."""
    archive: Path | None = None
    """Archive each finished cell's records (no weights; `rrlfd archive`) into this directory as it ends, e.g.
    `results/` in the repository, so they outlive the sweep's disk; a cell it holds done on this machine's
    kind with the same commands is taken from it, not run, unless a cell to run needs its weights."""
    skip_other_machines: bool = False
    """With `--archive`: leave to its machine every BC base the archive holds from another one, the cells on
    it, and every cell of a task's seed whose archived bases all ran elsewhere, instead of refusing to
    replace them; run the rest (another CPU trains another base from the same seed)."""
    dry_run: bool = False
    """Print the cells and their commands instead of running them."""
    status: bool = False
    """Print each cell's state (done, running, interrupted, failed, pending; archived: to be taken from
    `--archive`), its results and its expected time to go (the median of the done cells like it, here and in
    `--archive` from this machine's kind, else another kind's scaled: marked *), and the total at `--slots`;
    run nothing."""


def run(args: Args) -> dict[str, Any]:
    """Run (or continue) the sweep and print the summary line."""
    from rrlfd.errors import ConfigError
    from rrlfd.experiments.cells import THREADS, plan_union, specs_name
    from rrlfd.experiments.spec import SweepSpec, select
    from rrlfd.experiments.sweep import SKIP_NEEDS_ARCHIVE, cell_threads, run_sweep

    if not args.spec:
        raise ConfigError("name a sweep spec: `rrlfd sweep SPEC.yaml --out DIR` (format: sweeps/tiny.yaml).")
    wanted = (args.tasks, args.seeds, args.methods, args.max_frames)
    specs = select([SweepSpec.from_file(path) for path in args.spec], *wanted)
    if args.skip_other_machines and args.archive is None:
        raise ConfigError(SKIP_NEEDS_ARCHIVE)
    if args.dry_run:
        cells, threads = plan_union(specs, args.out), str(cell_threads(args.threads, args.slots))
        left = _not_run(specs, args.out, args.archive, args.skip_other_machines)
        for cell in (cell for cell in cells if cell.id not in left):
            print(cell.id)
            for command in cell.commands:
                print("    rrlfd " + " ".join(command).replace(THREADS, threads))
        to_run = len(cells) - len(left)
        summary: dict[str, Any] = {"spec": specs_name(specs), "cells": to_run, "dry_run": True}
        summary.update(Counter(left.values()))
    elif args.status:
        summary = _print_status(specs, args.out, args.slots, args.archive, args.skip_other_machines)
    else:
        summary = run_sweep(
            specs, args.out, slots=args.slots, backend=args.backend, threads=args.threads,
            archive=args.archive, skip_other_machines=args.skip_other_machines,
        )  # fmt: skip
    print_json_line(summary)
    return summary


def _not_run(specs: Any, out: Path, archive: Path | None, skip: bool) -> dict[str, str]:
    """The cells a sweep would not run, by why: left to another machine, or taken from the archive."""
    from rrlfd.experiments.sweep_status import sweep_status

    if archive is None:
        return {}
    states = sweep_status(specs, out, archive, skip)
    return {s["cell"]: s["state"] for s in states if s["state"] in ("elsewhere", "archived")}


_NOTHING_TO_GO = ("done", "elsewhere", "archived")
"""States of a cell that this machine has no time to spend on."""


def _print_status(specs: Any, out: Path, slots: int, archive: Path | None, skip: bool) -> dict[str, Any]:
    from rrlfd.eval.report import fmt_seconds
    from rrlfd.experiments.cells import specs_name
    from rrlfd.experiments.sweep_status import sweep_status

    states = sweep_status(specs, out, archive, skip)
    width = max((len(s["cell"]) for s in states), default=4)
    for s in states:
        time = fmt_seconds(s["seconds"]) if s["seconds"] else ""
        left = f"~{fmt_seconds(s['left_s'])} to go{'*' if s['estimated_from'] else ''}" if s["left_s"] else ""
        if (
            s["left_s"] == 0 and s["state"] not in _NOTHING_TO_GO
        ):  # it has taken longer than the cells like it
            left = "past estimate"
        line = f"{s['cell']:<{width}}  {s['state']:<11}  {time:>8}  {left:>16}  {s['progress']}  {s['error']}"
        print(line.rstrip())
    left = [s["left_s"] for s in states if s["state"] not in _NOTHING_TO_GO]
    known = sum(x for x in left if x is not None)
    scaled = sorted({s["estimated_from"] for s in states if s["left_s"] and s["estimated_from"]})
    if scaled:
        print(
            f"* from the cells like it on {', '.join(scaled)}, scaled by how long the cells both kinds ran "
            "took here against there (rough: the ratio varies by task)"
        )
    return {
        "spec": specs_name(specs), "cells": len(states), **Counter(s["state"] for s in states),
        "left_s": round(known, 1), "left_wall_s": round(known / slots, 1),
        "cells_without_estimate": sum(x is None for x in left),
        "cells_estimated_elsewhere": sum(bool(s["estimated_from"] and s["left_s"]) for s in states),
    }  # fmt: skip
