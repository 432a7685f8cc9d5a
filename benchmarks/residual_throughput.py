"""Frames per second of residual acting at N envs, against the envs' own step + render rate on the same cores.

The actor steps N envs with a frozen BC base and an untrained residual (what training does, without the
learner); "envs alone" steps the same envs in the same way (inline, or one worker process each) with random
actions and no policy. Prints a markdown table: the rows of benchmarks/residual_throughput.md.

    python benchmarks/residual_throughput.py --base RUN_DIR [--envs 1 2 4 8] [--seconds 20]
"""

from __future__ import annotations

import argparse
import functools
import platform
import time

import numpy as np
import torch

from rrlfd.envs import get_task
from rrlfd.envs.vector import EnvPool
from rrlfd.policies import base_source
from rrlfd.rl.adders import NStepTransitionAdder, TransitionBuffer
from rrlfd.rl.dmpo import DMPO_PRESETS, make_dmpo_networks
from rrlfd.rl.residual.actor import BaseBatch, ResidualActor, make_pool, residual_base
from rrlfd.rl.residual.agent import ResidualActionMap, residual_observation


def envs_alone(pool: EnvPool, seconds: float) -> float:
    """Frames/s of the pool's envs stepped with random actions, each reset when its episode ends."""
    indices, rng = list(range(pool.num_envs)), np.random.default_rng(0)
    pool.reset(indices, indices)
    low, high = pool.action_space.low, pool.action_space.high
    frames, seed, start = 0, pool.num_envs, time.perf_counter()
    while time.perf_counter() - start < seconds:
        batch = pool.step(indices, rng.uniform(low, high, (pool.num_envs, len(low))))
        frames += pool.num_envs
        ended = [i for i in indices if batch.terminated[i] or batch.truncated[i]]
        if ended:
            pool.reset(ended, range(seed, seed + len(ended)))
            seed += len(ended)
    return frames / (time.perf_counter() - start)


def _actor(source, num_envs: int, processes: bool) -> ResidualActor:
    make_base = functools.partial(residual_base, source.factory, source.task, "robot", True)
    bases = BaseBatch(make_base, num_envs)
    runner = "process" if processes else "inline"
    pool = make_pool(source.task, source.env_kwargs, num_envs, runner, bases.stateless)
    obs = pool.reset([0], [0])
    bases.reset(0, pool.env_view(0))
    obs_dim = residual_observation(bases.outputs(obs, [0])).shape[-1]
    space = pool.action_space
    std = np.asarray(torch.as_tensor(bases.first.action_std), np.float32)
    action_map = ResidualActionMap(std, get_task(source.task).gripper_index, 1.0, space.low, space.high)
    policy = make_dmpo_networks(obs_dim, space.shape[0], DMPO_PRESETS["paper"]).policy
    adders = [NStepTransitionAdder(TransitionBuffer(), 5, 0.99) for _ in range(num_envs)]
    return ResidualActor(pool, bases, policy, action_map, adders, 0, 1_000_000)


def acting(actor: ResidualActor, seconds: float) -> float:
    """Frames/s of the actor (its transitions are made and dropped)."""
    actor.step()  # first resets
    frames, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actor.step()
        frames += actor.num_envs
        for adder in actor.adders or []:
            adder.sink.drain()
    return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="a BC run directory (its task and image size are used)")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--seconds", type=float, default=20.0, help="timed seconds per measurement")
    args = parser.parse_args()
    source = base_source(args.base, None)
    print(
        f"task {source.task}, {source.env_kwargs}, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), {platform.processor() or platform.machine()}"
    )
    print("| N | envs | envs alone (frames/s) | actor (frames/s) | actor / envs alone |")
    print("|---|---|---|---|---|")
    for num_envs in args.envs:
        for processes in sorted({False, num_envs > 1}):
            actor = _actor(source, num_envs, processes)
            alone = envs_alone(actor.pool, args.seconds)
            fps = acting(actor, args.seconds)
            actor.close()
            where = "worker processes" if processes else "inline"
            print(f"| {num_envs} | {where} | {alone:.1f} | {fps:.1f} | {fps / alone:.2f} |", flush=True)


if __name__ == "__main__":
    main()
