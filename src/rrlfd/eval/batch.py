"""Evaluation episodes run as a batch of envs in one process, with one batched policy call per step.

Shapes: N envs in the batch, M of them active in a step, D action dims.

Env ``i`` takes the next unstarted seed whenever its episode ends (the envs in index order) and falls idle
once the seeds run out; each step acts for the active envs only. A stateless policy (class attribute
``stateless = True``: the BC policy, a residual on a BC base) serves the whole batch with one instance and one
``act_batch`` call; any other policy (a scripted expert reading the live scene in ``reset``) gets one instance
per env and acts row by row. Each episode is the one ``rrlfd.envs.run_episode`` runs for its seed: the envs
are stepped here, in this process, with the policy's action as it is and the rewards summed as Python floats.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.envs import EpisodeResult, Policy
from rrlfd.envs.vector import PerEnv, is_stateless, stack_observations

AUTO_NUM_ENVS = 8
"""The envs per evaluating process that ``num_envs = 0`` picks for a stateless policy."""

SeedSource = Callable[[], int | None]
"""Gives the next unstarted seed, or ``None`` once they have run out."""


def resolve_num_envs(requested: int, policy: Policy, max_envs: int) -> int:
    """Return the envs an evaluating process runs, at most ``max_envs``.

    ``requested``, or for 0: ``AUTO_NUM_ENVS`` when ``policy`` is stateless, else 1 (one episode at a time).
    """
    num_envs = requested if requested > 0 else (AUTO_NUM_ENVS if is_stateless(policy) else 1)
    return max(1, min(num_envs, max_envs))


class PolicyBatch:
    """The policy for N envs: one instance for the batch when it is stateless, else one per env.

    A stateless policy's ``act_batch`` always gets ``batch_size`` rows, the M observations padded with copies
    of the first: a network's rounding depends on the size of the batch it runs (batch-1 and larger batches
    take different conv and matrix-multiply kernels), not on the other rows, so each action is a function of
    its observation and ``batch_size`` alone, whichever envs are active.

    Args:
        first: an instance already built (it decides which case this is).
        make_policy: builds the other instances.
        num_envs: N.
        batch_size: the rows of every ``act_batch`` call (default N).
    """

    def __init__(
        self, first: Policy, make_policy: Callable[[], Policy], num_envs: int, batch_size: int | None = None
    ) -> None:
        self.batch_size = num_envs if batch_size is None else batch_size
        if self.batch_size < num_envs:
            raise ValueError(f"`batch_size` must be at least num_envs={num_envs}; got {self.batch_size}.")
        self.policies = PerEnv(first, make_policy, num_envs)
        self.stateless = self.policies.stateless
        self._act_batch: Callable[[dict[str, np.ndarray]], np.ndarray] | None = (
            getattr(first, "act_batch", None) if self.stateless else None
        )

    def reset(self, index: int, env: gym.Env) -> None:
        """Start an episode of env ``index``."""
        self.policies[index].reset(env)

    def act(self, observations: Sequence[dict[str, Any]], indices: Sequence[int]) -> list[np.ndarray]:
        """Return the env actions ([D] each) for the M observations of envs ``indices``."""
        if self._act_batch is not None:
            batch = stack_observations(observations)  # [M, ...] per key
            pad = self.batch_size - len(observations)
            if pad > 0:
                batch = {k: np.concatenate([v, np.repeat(v[:1], pad, axis=0)]) for k, v in batch.items()}
            return list(self._act_batch(batch)[: len(observations)])  # M rows of [batch_size, D]
        chosen = [self.policies[i] for i in indices]
        return [policy.act(obs) for policy, obs in zip(chosen, observations, strict=True)]


@dataclass
class _Running:
    """An env's episode in progress."""

    seed: int
    obs: dict[str, Any]
    start: float
    length: int = 0
    total_reward: float = 0.0
    frames: list[np.ndarray] | None = None


@dataclass
class _Batch:
    """The envs, their policy and the episodes running in them."""

    envs: Sequence[gym.Env]
    policies: PolicyBatch
    next_seed: SeedSource
    film: Callable[[int], bool]
    running: dict[int, _Running] = field(default_factory=dict)
    seeds_left: bool = True

    def start(self, indices: Sequence[int]) -> None:
        """Reset envs ``indices`` with the next seeds (those left without one fall idle)."""
        for i in indices:
            seed = self.next_seed() if self.seeds_left else None
            if seed is None:
                self.seeds_left = False
                return
            start = time.perf_counter()
            env = self.envs[i]
            obs, _ = env.reset(seed=seed)
            self.policies.reset(i, env)
            frames = [env.render()] if self.film(seed) else None
            self.running[i] = _Running(seed, obs, start, frames=frames)

    def step(self) -> dict[int, EpisodeResult]:
        """Step every active env once; returns the episodes that ended, by env."""
        active = sorted(self.running)
        actions = self.policies.act([self.running[i].obs for i in active], active)
        ended = {}
        for i, action in zip(active, actions, strict=True):
            ep, env = self.running[i], self.envs[i]
            ep.obs, reward, terminated, truncated, info = env.step(action)
            ep.total_reward += float(reward)
            ep.length += 1
            if ep.frames is not None:
                ep.frames.append(env.render())
            if terminated or truncated:
                ended[i] = _result(self.running.pop(i), bool(terminated), info)
        return ended


def _result(ep: _Running, terminated: bool, info: dict[str, Any]) -> EpisodeResult:
    return EpisodeResult(
        seed=ep.seed,
        success=bool(info.get(rk.INFO_SUCCESS, False)),
        length=ep.length,
        total_reward=ep.total_reward,
        seconds=time.perf_counter() - ep.start,
        terminated=terminated,
        info=dict(info),
        frames=ep.frames or [],
    )


def run_batched_episodes(
    envs: Sequence[gym.Env],
    policies: PolicyBatch,
    next_seed: SeedSource,
    film: Callable[[int], bool] = lambda seed: False,
) -> Iterator[EpisodeResult]:
    """Run episodes in ``envs`` until the seeds run out, and yield each as it ends.

    Args:
        envs: the N envs (built with ``render_mode="rgb_array"`` if any episode is filmed).
        policies: the policy for the N envs.
        next_seed: gives each episode's seed, in the order the episodes start.
        film: whether to keep the frames of the episode of a seed (``EpisodeResult.frames``).

    Yields:
        Each episode's result as ``run_episode`` gives it (``seconds`` is its wall-clock time, shared with the
        envs stepped beside it).
    """
    batch = _Batch(envs, policies, next_seed, film)
    batch.start(range(len(envs)))
    while batch.running:
        ended = batch.step()
        yield from ended.values()
        batch.start(sorted(ended))
