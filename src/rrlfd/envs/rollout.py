"""The one episode loop every command uses (rollouts, demo collection, evaluation)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk

Observation = dict[str, np.ndarray]

HELD_OUT_SEED = 5000
"""The first of the held-out initial states every evaluation uses (the original's test seeds 5000+)."""
HELD_OUT_EPISODES = 100
"""How many held-out states an evaluation runs by default (seeds 5000-5099)."""


class Policy(Protocol):
    """Anything that acts in an env: a scripted expert, a BC policy, a residual agent.

    ``reset`` is called once per episode, after ``env.reset`` (a scripted expert reads the new scene from it).
    """

    def reset(self, env: gym.Env) -> None:
        """Start a new episode in ``env``."""
        ...

    def act(self, obs: Observation) -> np.ndarray:
        """Return the env action [D] for ``obs``."""
        ...


@dataclass
class EpisodeResult:
    """What one episode produced.

    Args:
        seed: the seed the env was reset with.
        success: whether ``info["success"]`` was true at the last step.
        length: number of env steps.
        total_reward: undiscounted return.
        seconds: wall-clock time of the episode.
        terminated: the episode ended by termination (success or failure), not truncation.
        info: the last step's info dict.
        frames: RGB frames for a video, if asked for.
    """

    seed: int
    success: bool
    length: int
    total_reward: float
    seconds: float
    terminated: bool
    info: dict[str, Any] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)


def run_episode(
    env: gym.Env,
    policy: Policy,
    seed: int,
    *,
    record_frames: bool = False,
    on_step: Callable[[Observation, np.ndarray, float, bool, bool, dict[str, Any]], None] | None = None,
) -> EpisodeResult:
    """Run one episode of ``policy`` in ``env`` from ``env.reset(seed=seed)``.

    Args:
        env: the env (with its time limit).
        policy: the policy.
        seed: reset seed; the episode is a pure function of it for deterministic policies.
        record_frames: call ``env.render()`` after the reset and every step and keep the frames.
        on_step: called as ``on_step(obs, action, reward, terminated, truncated, info)`` per step, where
            ``obs`` is the observation the action was chosen from (demo recording uses it).

    Returns:
        The episode's result.
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    frames = [env.render()] if record_frames else []
    total_reward, length = 0.0, 0
    terminated = truncated = False
    while not (terminated or truncated):
        action = policy.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(obs, action, float(reward), terminated, truncated, info)
        obs = next_obs
        total_reward += float(reward)
        length += 1
        if record_frames:
            frames.append(env.render())
    return EpisodeResult(
        seed=seed,
        success=bool(info.get(rk.INFO_SUCCESS, False)),
        length=length,
        total_reward=total_reward,
        seconds=time.perf_counter() - start,
        terminated=bool(terminated),
        info=dict(info),
        frames=frames,
    )
