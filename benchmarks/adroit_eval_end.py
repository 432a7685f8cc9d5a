"""Adroit evaluations ended where success is decided, against the same evaluations run to the horizon.

For each BC or residual run: the same held-out states (seeds 5000 on), the same batched protocol, once with
the envs ending each episode at DAPG success (the protocol's default) and once with ``end_on_success=False``
(every episode runs the whole horizon, as evaluations did before). Prints one JSON line per run: whether
every state's outcome is the same, the success rates, the mean lengths and the seconds of each.

    MUJOCO_GL=egl python benchmarks/adroit_eval_end.py --episodes 40 runs/bc_door runs/bc_pen
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from rrlfd.errors import report_errors
from rrlfd.eval.protocol import EvalConfig, evaluate_policy
from rrlfd.policies import resolve_policy


def measure(run: str, episodes: int) -> dict[str, Any]:
    """Evaluate ``run`` both ways on ``episodes`` held-out states; the figures of each and their agreement."""
    task, factory, env_kwargs = resolve_policy(run, None)
    cfg = EvalConfig(episodes=episodes, workers=1)
    figures, outcomes = {}, {}
    for name, kwargs in (("ended", env_kwargs), ("whole", {**env_kwargs, "end_on_success": False})):
        result = evaluate_policy(task, kwargs, factory, cfg)
        summary = result.summary()
        outcomes[name] = [(e.seed, e.success) for e in result.episodes]
        figures[name] = {
            key: summary[key] for key in ("success_rate", "mean_length", "mean_success_length", "seconds")
        }
    speedup = round(figures["whole"]["seconds"] / figures["ended"]["seconds"], 2)
    same = outcomes["ended"] == outcomes["whole"]
    head = {"task": task, "run": run, "episodes": episodes, "same_outcomes": same, "speedup": speedup}
    return head | figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="Adroit BC or residual run directories")
    parser.add_argument("--episodes", type=int, default=40, help="held-out states, seeds 5000 on")
    args = parser.parse_args(argv)

    def report() -> None:
        for run in args.runs:
            print(json.dumps(measure(run, args.episodes)), flush=True)

    return report_errors(report)


if __name__ == "__main__":
    sys.exit(main())
