"""Speed of the UR5 envs: steps/s with depth images at 64, 84 and 240 px, state-only, and IK per substep.

Usage: python benchmarks/ur5_env_speed.py [--tasks pick bowl push] [--sizes 0 64 84 240] [--steps 200]
       [--repeats 3] [--tracking-seeds 5] [--resets 300]

Prints markdown tables (the numbers in ur5_env_speed.md come from this script):
1. env steps per second of the process's CPU time (``time.process_time``: what one dedicated core gives,
   little disturbed by other jobs on a shared machine) and per wall-clock second, while the scripted expert
   acts (step only, resets timed apart; the best of ``--repeats`` runs), episodes back to back from seed 0,
   for each task and image size (0 = ``image_size=None``, no camera), with ``ik_substeps=24`` (IK once per
   control step, the default) and ``ik_substeps=1`` (IK at every physics substep, as Mime);
2. tool tracking: |tool position - tool target| at the end of each step, and the largest distance between
   the tool paths of the two IK settings for the same seeds and expert;
3. reset time and the process's memory growth over many resets (Mime reconnected every 300 resets to work
   around a PyBullet rendering leak; we rebuild the scene with ``resetSimulation``).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from rrlfd.envs import make_env
from rrlfd.experts.scripted import make_scripted_expert

_KIB_PER_MIB = 1024


def steps_per_second(
    task: str, image_size: int | None, steps: int, ik_substeps: int, repeats: int
) -> tuple[float, float]:
    """Steps per CPU second and per wall-clock second, each the best of ``repeats`` runs."""
    runs = [_steps_per_second(task, image_size, steps, ik_substeps) for _ in range(repeats)]
    return max(cpu for cpu, _ in runs), max(wall for _, wall in runs)


def _steps_per_second(task: str, image_size: int | None, steps: int, ik_substeps: int) -> tuple[float, float]:
    env = make_env(task, image_size=image_size, ik_substeps=ik_substeps)
    expert = make_scripted_expert(task)
    seed, done, cpu, wall = 0, 0, 0.0, 0.0
    obs, _ = env.reset(seed=seed)
    expert.reset(env)
    while done < steps:
        action = expert.act(obs)
        start_cpu, start_wall = time.process_time(), time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        cpu += time.process_time() - start_cpu
        wall += time.perf_counter() - start_wall
        done += 1
        if terminated or truncated or expert.finished:
            seed += 1
            obs, _ = env.reset(seed=seed)
            expert.reset(env)
    env.close()
    return done / cpu, done / wall


def tool_paths(task: str, seed: int, ik_substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """Tool positions [T, 3] and tool targets [T, 3] at the end of each step of one expert episode."""
    env = make_env(task, image_size=None, ik_substeps=ik_substeps, end_on_success=False)
    expert = make_scripted_expert(task)
    obs, _ = env.reset(seed=seed)
    expert.reset(env)
    positions, targets = [], []
    while True:
        action = expert.act(obs)
        if expert.finished:
            break
        obs, _, terminated, truncated, _ = env.step(action)
        positions.append(env.unwrapped.tool_position)
        targets.append(env.unwrapped.tool_target)
        if terminated or truncated:
            break
    env.close()
    return np.array(positions), np.array(targets)


def tracking(task: str, seeds: range) -> dict:
    errors, gaps = {24: [], 1: []}, []
    for seed in seeds:
        paths = {}
        for ik in (24, 1):
            positions, targets = tool_paths(task, seed, ik)
            errors[ik].append(np.linalg.norm(positions - targets, axis=1))
            paths[ik] = positions
        n = min(len(paths[24]), len(paths[1]))
        gaps.append(np.linalg.norm(paths[24][:n] - paths[1][:n], axis=1).max())
    out = {}
    for ik, errs in errors.items():
        flat = np.concatenate(errs)
        out[f"ik{ik}_mean_mm"] = 1e3 * float(flat.mean())
        out[f"ik{ik}_max_mm"] = 1e3 * float(flat.max())
    out["path_gap_max_mm"] = 1e3 * float(max(gaps))
    return out


def reset_cost(task: str, image_size: int | None, resets: int) -> dict:
    env = make_env(task, image_size=image_size)
    env.reset(seed=0)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    for seed in range(resets):
        env.reset(seed=seed)
    seconds = (time.perf_counter() - start) / resets
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    env.close()
    return {"reset_ms": 1e3 * seconds, "peak_rss_growth_mib": (after - before) / _KIB_PER_MIB}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["pick", "bowl", "push"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[0, 64, 84, 240])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tracking-seeds", type=int, default=5)
    parser.add_argument("--resets", type=int, default=300)
    args = parser.parse_args()
    summary: dict = {}

    print("| task | image | steps/CPU-s, IK per step (default) | IK per substep | wall steps/s (default) |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        for size in args.sizes:
            image_size = size or None
            fast_cpu, fast_wall = steps_per_second(task, image_size, args.steps, 24, args.repeats)
            slow_cpu, _ = steps_per_second(task, image_size, args.steps, 1, args.repeats)
            summary[f"{task}/{size}"] = {"ik24_cpu": fast_cpu, "ik24_wall": fast_wall, "ik1_cpu": slow_cpu}
            label = f"{size} px depth" if size else "none (state only)"
            print(f"| {task} | {label} | {fast_cpu:.0f} | {slow_cpu:.0f} | {fast_wall:.0f} |", flush=True)

    print("\n| task | tracking error mean / max (mm), IK per step | IK per substep | max path gap (mm) |")
    print("|---|---|---|---|")
    for task in args.tasks:
        out = tracking(task, range(args.tracking_seeds))
        summary[f"{task}/tracking"] = out
        print(
            f"| {task} | {out['ik24_mean_mm']:.2f} / {out['ik24_max_mm']:.2f} | "
            f"{out['ik1_mean_mm']:.2f} / {out['ik1_max_mm']:.2f} | {out['path_gap_max_mm']:.2f} |",
            flush=True,
        )

    print(f"\n| task | reset ms (84 px) | peak RSS growth over {args.resets} resets (MiB) |")
    print("|---|---|---|")
    for task in args.tasks:
        out = reset_cost(task, 84, args.resets)
        summary[f"{task}/reset"] = out
        print(f"| {task} | {out['reset_ms']:.1f} | {out['peak_rss_growth_mib']:.1f} |", flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
