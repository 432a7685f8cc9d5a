"""A tiny point-mass env with a sparse goal reward, for tests and as a smoke-test env for RL code.

The point starts uniformly in [-start_range, start_range]^dim and moves by ``max_step · clip(a, -1, 1)`` per
step, staying inside [-1, 1]^dim. Reaching the goal ball gives reward 1 and ends the episode
(``terminated``); otherwise the reward is 0 and the episode is cut after ``max_episode_steps``
(``truncated``). The observation is the position. ``info["success"]`` says whether the goal was reached.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.errors import ConfigError

_DEFAULT_GOAL = (0.6, 0.6)
_BOUND = 1.0


class PointMassEnv(gym.Env[np.ndarray, np.ndarray]):
    """Move a point to a fixed goal; reward 1 on arrival, else 0.

    Args:
        goal: [dim] goal position inside [-1, 1]^dim; its length sets the dimension.
        goal_radius: the goal is reached within this Euclidean distance.
        max_step: displacement per step for an action of magnitude 1 in a dimension.
        start_range: start positions are uniform in [-start_range, start_range]^dim.
        max_episode_steps: the horizon.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        goal: tuple[float, ...] = _DEFAULT_GOAL,
        goal_radius: float = 0.15,
        max_step: float = 0.1,
        start_range: float = 0.5,
        max_episode_steps: int = 30,
    ) -> None:
        self.goal = np.asarray(goal, np.float32)
        if self.goal.ndim != 1 or self.goal.size == 0 or np.abs(self.goal).max() > _BOUND:
            raise ConfigError(f"`goal` must be a non-empty point inside [-1, 1]^dim, got {list(goal)}.")
        for name, value in (("goal_radius", goal_radius), ("max_step", max_step)):
            if not value > 0:
                raise ConfigError(f"`{name}` must be > 0, got {value}.")
        if not 0 <= start_range <= _BOUND:
            raise ConfigError(f"`start_range` must be in [0, 1], got {start_range}.")
        if max_episode_steps < 1:
            raise ConfigError(f"`max_episode_steps` must be at least 1, got {max_episode_steps}.")
        self.goal_radius, self.max_step, self.start_range = goal_radius, max_step, start_range
        self.max_episode_steps = max_episode_steps
        dim = self.goal.size
        self.observation_space = gym.spaces.Box(-_BOUND, _BOUND, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self._position = np.zeros(dim, np.float32)
        self._steps = 0

    def _at_goal(self) -> bool:
        return bool(np.linalg.norm(self._position - self.goal) <= self.goal_radius)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start at a uniform random position outside the goal ball."""
        super().reset(seed=seed)
        self._steps = 0
        while True:
            self._position = self.np_random.uniform(
                -self.start_range, self.start_range, self.goal.size
            ).astype(np.float32)
            if not self._at_goal():
                break
        return self._position.copy(), {rk.INFO_SUCCESS: False}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move by ``max_step · clip(action, -1, 1)``; reward 1 and terminate at the goal."""
        move = self.max_step * np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        self._position = np.clip(self._position + move, -_BOUND, _BOUND).astype(np.float32)
        self._steps += 1
        success = self._at_goal()
        truncated = not success and self._steps >= self.max_episode_steps
        return self._position.copy(), float(success), success, truncated, {rk.INFO_SUCCESS: success}


def random_success_rate(env: PointMassEnv, seeds: list[int] | tuple[int, ...], rng_seed: int = 0) -> float:
    """The success rate of uniform random actions from the starts of ``seeds`` (the bar to beat)."""
    rng = np.random.default_rng(rng_seed)
    successes = []
    for seed in seeds:
        env.reset(seed=seed)
        done = False
        while not done:
            *_, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, env.goal.size))
            done = terminated or truncated
        successes.append(bool(info[rk.INFO_SUCCESS]))
    return float(np.mean(successes))
