"""The per-seed table of benchmarks/baselines.md from a sweep: each method's success beside its BC base.

    python benchmarks/baselines_table.py runs/pick [--task pick]

For every method and seed of ``DIR/results.csv``: the success at each evaluated frame count with its Wilson
95 % interval, and, at the final one, the paired comparison with the same seed's BC base on the same
held-out states (states gained / lost, exact sign test; ``rrlfd.eval.stats.paired_sign_test``).
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

from rrlfd.eval.stats import paired_sign_test

ORDER = ("bc", "residual", "finetune-frozen", "finetune-full", "scratch-state", "scratch-image")


def episode_successes(eval_dir: Path) -> dict[int, bool]:
    """seed -> success of one evaluation's ``episodes.csv``."""
    with open(eval_dir / "episodes.csv") as f:
        return {int(row["seed"]): row["success"] == "1" for row in csv.DictReader(f)}


def eval_dir_of(out: Path, row: dict[str, str]) -> Path:
    """Where the episodes of a results row are."""
    run = out / row["run"]
    if row["method"] == "bc":
        return run / "eval" / f"seed5000_n{row['episodes']}"
    return next(
        p for p in sorted((run / "eval").glob("residual_*")) if abs(int(p.name[9:]) - int(row["frames"])) <= 8
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("--task", default="pick")
    args = parser.parse_args()
    with open(args.out / "results.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["task"] == args.task]
    by_method: dict[str, dict[int, list[dict[str, str]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by_method[row["method"]][int(row["seed"])].append(row)
    bc = {seed: episode_successes(eval_dir_of(args.out, runs[0])) for seed, runs in by_method["bc"].items()}
    print("| method | seed | success at each budget (Wilson 95 %) | last vs its BC: gained / lost, p |")
    print("|---|---|---|---|")
    methods = [m for m in ORDER if m in by_method] + sorted(set(by_method) - set(ORDER))
    for method in methods:
        for seed, runs in sorted(by_method[method].items()):
            runs = sorted(runs, key=lambda r: int(r["frames"]))
            cells = [
                f"{int(r['frames']):,}: {100 * float(r['success']):.1f} % "
                f"({100 * float(r['ci_low']):.0f}–{100 * float(r['ci_high']):.0f})"
                for r in runs
            ]
            paired = "–"
            if method != "bc" and seed in bc:
                cmp = paired_sign_test(bc[seed], episode_successes(eval_dir_of(args.out, runs[-1])))
                paired = f"{cmp.gained} / {cmp.lost}, p = {cmp.p_value:.2g}"
            print(f"| {method} | {seed} | {'; '.join(cells)} | {paired} |")


if __name__ == "__main__":
    main()
