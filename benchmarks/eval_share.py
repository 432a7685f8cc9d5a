"""How much of each RL cell of a sweep (or of ``results/``) its held-out evaluations took.

Reads each finished RL cell's ``cell.json`` (its seconds and machine) and its run's ``evaluations.json``
(each evaluation's seconds) and prints one markdown row per cell, then the share per task (median over its
cells). Planning figures: which cells the evaluations make long, and what fewer or shorter ones would save.

    python benchmarks/eval_share.py results/ --method td3-fast
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from rrlfd.experiments.archive import CELL_FILE
from rrlfd.rl.residual.trainer import EVAL_HISTORY_FILE


def cell_shares(root: Path, method: str) -> list[dict]:
    """Each done RL cell of ``method`` under ``root/cells``: its task, machine, minutes and evaluations'."""
    shares = []
    for record_path in sorted((root / "cells").glob(f"*/{method}/*/seed*/{CELL_FILE}")):
        record = json.loads(record_path.read_text())
        histories = sorted(record_path.parent.glob(f"**/{EVAL_HISTORY_FILE}"))
        if record.get("status") != "done" or not histories:
            continue
        evaluations = json.loads(histories[0].read_text())["evaluations"]
        shares.append({
            "task": record_path.relative_to(root / "cells").parts[0],
            "cell": str(record_path.parent.relative_to(root / "cells")),
            "machine": record.get("machine", "?"),
            "minutes": record["seconds"] / 60,
            "eval_minutes": sum(e["seconds"] for e in evaluations) / 60,
            "evaluations": len(evaluations),
        })  # fmt: skip
    return shares


def markdown(shares: list[dict]) -> str:
    lines = ["| cell | machine | cell min | evaluations | their min | share |", "|---|---|---|---|---|---|"]
    for s in shares:
        lines.append(
            f"| {s['cell']} | {s['machine']} | {s['minutes']:.1f} | {s['evaluations']} | "
            f"{s['eval_minutes']:.1f} | {100 * s['eval_minutes'] / s['minutes']:.0f} % |"
        )
    lines += ["", "| task | cells | evaluations' share (median) |", "|---|---|---|"]
    for task in dict.fromkeys(s["task"] for s in shares):
        mine = [s["eval_minutes"] / s["minutes"] for s in shares if s["task"] == task]
        lines.append(f"| {task} | {len(mine)} | {100 * statistics.median(mine):.0f} % |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="a sweep's OUT or an archive (results/)")
    parser.add_argument("--method", default="td3-fast", help="the sweep's method name (default td3-fast)")
    args = parser.parse_args()
    shares = cell_shares(args.root, args.method)
    if not shares:
        raise SystemExit(f"no done `{args.method}` cell with evaluations in {args.root}/cells: check ROOT.")
    print(markdown(shares))


if __name__ == "__main__":
    main()
