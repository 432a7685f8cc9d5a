"""The sweep runner's cost: the tiny grid's wall time with 1 and 2 slots, and what the runner adds per cell.

    python benchmarks/sweep_runner.py [--out /tmp/sweep_bench] [--spec sweeps/tiny.yaml]

Per cell the runner adds (a) its bookkeeping (cell.json, the table, the schedule): the sweep's wall time less
the sum of its cells' with one slot, and (b) a fresh Python process per command, which imports the command
and torch: the time of `rrlfd COMMAND --help` as a child process. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from rrlfd.experiments.archive import CELL_FILE
from rrlfd.experiments.spec import SweepSpec
from rrlfd.experiments.sweep import run_sweep
from rrlfd.machine import machine_name


def process_start(command: str, repeats: int = 3) -> float:
    """Median wall time of ``rrlfd COMMAND --help`` in a new process."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        argv = [sys.executable, "-m", "rrlfd.cli", command, "--help"]
        subprocess.run(argv, check=True, capture_output=True)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def sweep_times(spec: SweepSpec, out: Path, slots: int, threads: int) -> dict[str, float]:
    """Run the spec from nothing in ``slots`` slots; its wall time and the sum of its cells' times."""
    shutil.rmtree(out, ignore_errors=True)
    summary = run_sweep(spec, out, slots=slots, threads=threads, say=lambda line: None)
    if summary["failed"]:
        raise SystemExit(f"cells failed: {summary['failures']}")
    cells = [json.loads(p.read_text()) for p in out.glob(f"**/{CELL_FILE}")]
    commands = sum(len(c["commands"]) for c in cells)
    return {"wall": summary["seconds"], "cells": len(cells), "commands": commands,
            "cell_sum": sum(c["seconds"] for c in cells)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/sweep_bench"))
    parser.add_argument("--spec", type=Path, default=Path("sweeps/tiny.yaml"))
    args = parser.parse_args()
    spec = SweepSpec.from_file(args.spec)
    starts = {name: process_start(name) for name in ("collect", "train-bc", "eval", "train-residual")}
    one = sweep_times(spec, args.out / "slots1", 1, threads=2)
    single = sweep_times(spec, args.out / "slots1-threads1", 1, threads=1)
    two = sweep_times(spec, args.out / "slots2", 2, threads=1)
    bookkeeping = (one["wall"] - one["cell_sum"]) / one["cells"]
    grid = f"{one['cells']} cells, {one['commands']} commands"
    print(f"machine: {machine_name()}; spec: {args.spec} ({grid})\n")
    print("| measure | seconds |\n|---|---|")
    print(f"| tiny grid, 1 slot (2 threads per cell) | {one['wall']:.1f} |")
    print(f"| tiny grid, 1 slot (1 thread per cell) | {single['wall']:.1f} |")
    print(f"| tiny grid, 2 slots (1 thread per cell) | {two['wall']:.1f} |")
    sums = " / ".join(f"{t['cell_sum']:.1f}" for t in (one, single, two))
    print(f"| sum of the cells' times, in the same three | {sums} |")
    print(f"| runner bookkeeping per cell (1 slot: wall − sum of cells) / cells | {bookkeeping:.2f} |")
    for name, seconds in starts.items():
        print(f"| a new process: `rrlfd {name} --help` | {seconds:.2f} |")


if __name__ == "__main__":
    main()
