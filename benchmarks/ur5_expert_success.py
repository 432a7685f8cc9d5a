"""Success rate of the scripted UR5 experts over seeds 0-49 (state-only envs, no camera).

Usage: python benchmarks/ur5_expert_success.py [--tasks pick bowl push] [--seeds 50] [--first-seed 0]

Two protocols per task:
1. evaluation: the default env (``end_on_success=True``, the registry's horizon); success is
   ``info["success"]`` at the last step, i.e. the episode ended on success;
2. demo recording: ``end_on_success=False``, and the episode runs until the script ends (the original's
   ``stop_early=False``); success is ``info["success"]`` at the script's last step, the rule by which demo
   collection keeps an episode.

Prints a markdown table (the numbers in ur5_expert_success.md come from this script) and one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rrlfd import keys as rk
from rrlfd.envs import get_task, make_env, run_episode
from rrlfd.experts.scripted import make_scripted_expert


def evaluate(task: str, seeds: range) -> dict:
    env = make_env(task, image_size=None)
    expert = make_scripted_expert(task)
    results = [run_episode(env, expert, seed) for seed in seeds]
    env.close()
    lengths = [r.length for r in results if r.success]
    return {
        "success_rate": float(np.mean([r.success for r in results])),
        "failed_seeds": [r.seed for r in results if not r.success],
        "mean_length": float(np.mean(lengths)) if lengths else float("nan"),
        "max_length": int(max(lengths)) if lengths else 0,
        "failures": sorted({r.info[rk.INFO_FAILURE] for r in results if r.info[rk.INFO_FAILURE]}),
    }


def demo_protocol(task: str, seeds: range) -> dict:
    env = make_env(task, image_size=None, end_on_success=False)
    expert = make_scripted_expert(task)
    horizon = get_task(task).max_episode_steps
    successes, lengths, truncated = [], [], 0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        expert.reset(env)
        steps = 0
        while True:
            action = expert.act(obs)
            if expert.finished:
                break
            obs, _, terminated, trunc, info = env.step(action)
            steps += 1
            if terminated or trunc:
                truncated += int(trunc)
                break
        successes.append(bool(info[rk.INFO_SUCCESS]))
        lengths.append(steps)
    env.close()
    return {
        "success_rate": float(np.mean(successes)),
        "failed_seeds": [s for s, ok in zip(seeds, successes, strict=True) if not ok],
        "mean_length": float(np.mean(lengths)),
        "max_length": int(max(lengths)),
        "truncated": truncated,
        "horizon": horizon,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["pick", "bowl", "push"])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    summary = {}
    print("| task | protocol | success | failed seeds | mean / max steps | horizon | wall s |")
    print("|---|---|---|---|---|---|---|")
    for task in args.tasks:
        for name, fn in (("evaluation", evaluate), ("demo (to script end)", demo_protocol)):
            start = time.perf_counter()
            out = fn(task, seeds)
            out["seconds"] = time.perf_counter() - start
            summary[f"{task}/{name.split()[0]}"] = out
            count = round(out["success_rate"] * len(seeds))
            print(
                f"| {task} | {name} | {out['success_rate']:.0%} ({count}/{len(seeds)}) | "
                f"{out['failed_seeds'] or '-'} | {out['mean_length']:.0f} / {out['max_length']} | "
                f"{get_task(task).max_episode_steps} | {out['seconds']:.0f} |",
                flush=True,
            )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
