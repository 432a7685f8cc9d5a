"""Adroit env speed (steps/s with and without rendering) and the DAPG experts' success on our envs.

Usage: python benchmarks/adroit_env_speed.py [--steps 300] [--repeats 3] [--episodes 100] [--data DIR]

Prints markdown tables (the numbers in adroit_env_speed.md come from this script):
1. env construction time (first env of a process, then a later one) and env.step/s with random actions,
   state-only and rendering ``rgb`` at 84 and 128 px (median of ``--repeats`` runs of ``--steps`` steps,
   one process);
2. the hand_dapg DAPG experts (``--data``/{task}-v0.pickle) on our state-only envs: DAPG success (goal on
   more than 25 steps, Pen 20, in 200 / 100 steps) over seeds 0..episodes-1, also on seeds 0-9, and the
   same experts on the raw Gymnasium-Robotics v1 envs (their own ``info["success"]`` per step) as a check.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from rrlfd import keys as rk
from rrlfd.envs import EpisodeResult, get_task, make_env, run_episode
from rrlfd.experts import make_expert

TASKS = ("door", "hammer", "pen", "relocate")
IMAGE_SIZES = (None, 84, 128)
DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "adroit"


def steps_per_second(task: str, image_size: int | None, num_steps: int, repeats: int) -> float:
    env = make_env(task, image_size=image_size)
    rng = np.random.default_rng(0)
    rates = []
    for repeat in range(repeats):
        env.reset(seed=repeat)
        actions = rng.uniform(-1, 1, (num_steps, *env.action_space.shape)).astype(np.float32)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(num_steps / (time.perf_counter() - start))
    env.close()
    return statistics.median(rates)


def construction_seconds(task: str, image_size: int) -> float:
    start = time.perf_counter()
    make_env(task, image_size=image_size).close()
    return time.perf_counter() - start


def expert_episode(env, policy, seed: int) -> tuple[EpisodeResult, int]:
    """Run one episode; also count the steps on which the goal held."""
    infos: list[dict] = []
    result = run_episode(env, policy, seed, on_step=lambda *step: infos.append(step[-1]))
    return result, sum(info[rk.INFO_GOAL_ACHIEVED] for info in infos)


def raw_v1_successes(task: str, policy, seeds: range) -> list[bool]:
    """The expert on Gymnasium-Robotics' own env (its lagged observation and its per-step success flag)."""
    from rrlfd.envs.adroit import _v1

    classes = {
        "door": _v1.AdroitHandDoorEnv,
        "hammer": _v1.AdroitHandHammerEnv,
        "pen": _v1.AdroitHandPenEnv,
        "relocate": _v1.AdroitHandRelocateEnv,
    }
    env = classes[task](reward_type="sparse")
    threshold = make_env(task, image_size=None).unwrapped.success_threshold
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        goal_steps = 0
        for _ in range(get_task(task).max_episode_steps):
            obs, _, _, _, info = env.step(policy.act({rk.FULL_STATE: obs.astype(np.float32)}))
            goal_steps += bool(info["success"])
        out.append(goal_steps > threshold)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=100, help="expert episodes per task; 0 skips them")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = parser.parse_args()

    print("| task | construct, first (s) | construct, later (s) | state-only steps/s | 84 px | 128 px |")
    print("|---|---|---|---|---|---|")
    for i, task in enumerate(TASKS):
        first = construction_seconds(task, 84)
        later = construction_seconds(task, 84)
        rates = [steps_per_second(task, size, args.steps, args.repeats) for size in IMAGE_SIZES]
        first_text = f"{first:.2f}" if i == 0 else "-"
        print(f"| {task} | {first_text} | {later:.2f} | " + " | ".join(f"{r:.0f}" for r in rates) + " |")

    if args.episodes < 1:
        return
    print()
    print(
        "| task | DAPG success, seeds 0-9 | DAPG success, all seeds | success_any | mean goal steps | "
        "raw v1 env, same seeds | seconds |"
    )
    print("|---|---|---|---|---|---|---|")
    seeds = range(args.episodes)
    for task in TASKS:
        policy = make_expert(task, args.data / f"{task}-v0.pickle")
        env = make_env(task, image_size=None)
        start = time.perf_counter()
        episodes = [expert_episode(env, policy, seed) for seed in seeds]
        seconds = time.perf_counter() - start
        raw = raw_v1_successes(task, policy, seeds)
        success = [result.success for result, _ in episodes]
        success_any = [result.info[rk.INFO_SUCCESS_ANY] for result, _ in episodes]
        n, first = len(seeds), min(10, len(seeds))
        print(
            f"| {task} | {sum(success[:first])}/{first} | {sum(success)}/{n} | {sum(success_any)}/{n} | "
            f"{np.mean([steps for _, steps in episodes]):.0f} | {sum(raw)}/{n} | {seconds:.0f} |"
        )


if __name__ == "__main__":
    main()
