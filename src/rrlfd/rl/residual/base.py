"""A scripted controller behind the base-policy interface (`rrlfd.base_policy`): any controller can be one."""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError


class ScriptedBase:
    """A UR5 scripted expert seen through the base-policy interface (a black box without features).

    Its actions are normalized with the "unit" scheme: zero mean and the action-space half range as σ, the
    gripper raw. The proprioception is passed through unnormalized.

    Args:
        task: a UR5 task name.
        action_noise: σ of Gaussian noise added to the linear velocity (in units of the speed limit), to make
            the controller imperfect; drawn from a generator seeded at each ``reset``.
        noise_seed: seed of that generator.
    """

    feature_dim = 0

    def __init__(self, task: str, action_noise: float = 0.0, noise_seed: int = 0) -> None:
        from rrlfd.experts.scripted import make_scripted_expert

        spec = get_task(task)
        if spec.suite != "ur5":
            raise ConfigError(f"a scripted base exists only for the UR5 tasks; got {task!r}.")
        self._spec = spec
        self._expert = make_scripted_expert(spec.name)
        self._noise = action_noise
        self._noise_seed = noise_seed
        self._episode = 0
        self._rng = np.random.default_rng(noise_seed)
        self.gripper_index = spec.gripper_index
        self.env_kwargs = {"image_size": None}
        self.action_mean = np.zeros(spec.action_dim, np.float32)
        self.action_std = np.ones(spec.action_dim, np.float32)
        self.proprio_dim = 0
        self._action_high: np.ndarray | None = None

    def reset(self, env: gym.Env) -> None:
        """Start the script for the new episode and size the normalization from the env's action space."""
        self._expert.reset(env)
        high = np.asarray(env.action_space.high, np.float32)
        self._action_high = high
        self.action_std = high.copy()
        if self.gripper_index is not None:
            self.action_std[self.gripper_index] = 1.0
        self._rng = np.random.default_rng([self._noise_seed, self._episode])
        self._episode += 1

    def base_outputs(self, obs: Mapping[str, np.ndarray]) -> BaseOutput:
        """Return the script's action for a batch of one observation."""
        if self._action_high is None:
            raise RuntimeError("call `reset(env)` before `base_outputs`.")
        single = {k: np.asarray(v)[0] for k, v in obs.items()}
        action = np.asarray(self._expert.act(single), np.float32)
        if self._noise > 0:
            lin = [i for i in range(action.shape[0]) if i != self.gripper_index]
            action[lin] += self._noise * self._action_high[lin] * self._rng.standard_normal(len(lin))
        action = np.clip(action, -self._action_high, self._action_high)
        proprio = np.concatenate([np.asarray(single[k], np.float32).ravel() for k in self._spec.proprio_keys])
        self.proprio_dim = proprio.shape[0]
        env_action = torch.as_tensor(action)[None]
        normalized = env_action / torch.as_tensor(self.action_std)
        return BaseOutput(normalized, env_action, torch.zeros(1, 0), torch.as_tensor(proprio)[None])
