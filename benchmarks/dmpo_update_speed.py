"""Milliseconds per DMPO learner update at batch 256, fp32 vs bf16 autocast.

Shapes measured: the RRLfD UR5 residual (268-d observation = base action 4 + BC feature 256 + robot state 8,
4-d residual action) and the feasibility study's 300-d / 30-d case. Networks are the defaults (policy 3×256,
critic 3×512, 51 atoms), N = 20 sampled actions. Prints a markdown table (wall and process CPU time).

    python benchmarks/dmpo_update_speed.py [--updates 10] [--repeats 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time

import torch

from rrlfd.rl.dmpo import DMPO_PRESETS, DMPOLearner, make_dmpo_networks
from rrlfd.rl.replay import Transition

SHAPES = [(268, 4), (300, 30)]


def make_batch(obs_dim: int, action_dim: int, batch_size: int) -> Transition:
    gen = torch.Generator().manual_seed(0)
    return Transition(
        o_tm1=torch.randn((batch_size, obs_dim), generator=gen),
        a_tm1=torch.randn((batch_size, action_dim), generator=gen),
        r_t=torch.rand((batch_size,), generator=gen),
        discount_t=torch.full((batch_size,), 0.99**5),
        o_t=torch.randn((batch_size, obs_dim), generator=gen),
    )


def time_updates(
    obs_dim: int, action_dim: int, use_bf16: bool, updates: int, repeats: int
) -> tuple[list[float], list[float]]:
    """Return the wall-clock and the process CPU milliseconds per update of each repeat."""
    cfg = dataclasses.replace(DMPO_PRESETS["paper"], use_bf16=use_bf16)
    torch.manual_seed(0)
    learner = DMPOLearner(cfg, make_dmpo_networks(obs_dim, action_dim, cfg))
    batch = make_batch(obs_dim, action_dim, cfg.batch_size)
    for _ in range(3):  # warm-up (allocator, oneDNN kernel selection)
        learner.update(batch)
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        for _ in range(updates):
            metrics = learner.update(batch)
        metrics["loss/critic"].item()  # make sure all work is done
        wall.append((time.perf_counter() - start) / updates * 1e3)
        cpu.append((time.process_time() - start_cpu) / updates * 1e3)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=10, help="updates per timed repeat")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats (the median is reported)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} threads, CPU capability "
        f"{torch.backends.cpu.get_cpu_capability()}, {platform.processor() or platform.machine()}"
    )
    print("| obs / act | precision | wall ms per update (median) | repeats (wall ms) | CPU ms (threads) |")
    print("|---|---|---|---|---|")
    for obs_dim, action_dim in SHAPES:
        for use_bf16 in (False, True):
            wall, cpu = time_updates(obs_dim, action_dim, use_bf16, args.updates, args.repeats)
            reps = ", ".join(f"{t:.1f}" for t in wall)
            precision = "bf16 autocast" if use_bf16 else "fp32"
            row = f"{statistics.median(wall):.1f} | {reps} | {statistics.median(cpu):.1f}"
            print(f"| {obs_dim} / {action_dim} | {precision} | {row} |")


if __name__ == "__main__":
    main()
