"""Summarize benchmarks/residual_loop_compare.sh: frames/s of training and final success, paired on states.

python benchmarks/residual_loop_compare.py BC_RUN OLD_RUN NEW_RUN
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rrlfd.eval.protocol import read_per_seed_success
from rrlfd.eval.stats import paired_sign_test


def _run(run_dir: Path) -> tuple[float, dict[int, bool], dict]:
    """(training frames/s with the evaluations' time taken out, per-state success of the last evaluation)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    evaluations = json.loads((run_dir / "evaluations.json").read_text())["evaluations"]
    train_seconds = summary["seconds_this_call"] - sum(e["seconds"] for e in evaluations)
    final = evaluations[-1]
    eval_dir = run_dir / final.get("eval_dir", f"eval/residual_{final['frames']:09d}")
    return summary["frames_this_call"] / train_seconds, read_per_seed_success(eval_dir), summary


def main() -> None:
    bc_dir, old_dir, new_dir = (Path(a) for a in sys.argv[1:4])
    old_fps, old_success, _ = _run(old_dir)
    new_fps, new_success, new_summary = _run(new_dir)
    print("| loop | training frames/s | final success (200 states) |")
    print("|---|---|---|")
    for name, fps, success in (("today's", old_fps, old_success), ("fast", new_fps, new_success)):
        print(f"| {name} | {fps:.1f} | {sum(success.values()) / len(success):.3f} |")
    settings = {k: new_summary.get(k) for k in ("num_envs", "learner_thread", "train_frames_per_s")}
    print(f"\nspeed-up {new_fps / old_fps:.2f}x; fast run: {json.dumps(settings)}")
    paired = paired_sign_test(old_success, new_success)
    print(f"fast vs today's, paired on the states: {paired}")
    bc_eval = bc_dir / "eval" / "seed5000_n200"  # `rrlfd eval --episodes 200` of the base
    if bc_eval.is_dir():
        bc_success = read_per_seed_success(bc_eval)
        for name, success in (("today's", old_success), ("fast", new_success)):
            print(f"BC vs {name}: {paired_sign_test(bc_success, success)}")


if __name__ == "__main__":
    main()
