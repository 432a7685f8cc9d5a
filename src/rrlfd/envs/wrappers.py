"""Wrappers shared by all task suites."""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FrameStack(gym.ObservationWrapper):
    """Stack the last ``num_frames`` frames of the image keys on a new leading axis, oldest first.

    At the start of an episode the first frame is repeated (as the original's ``CustomStackingWrapper``), not
    zero-padded (as Acme's). Depth [H, W] becomes [T, H, W]; RGB [H, W, 3] becomes [T, H, W, 3].
    """

    def __init__(self, env: gym.Env, num_frames: int = 3, keys: tuple[str, ...] = ("depth",)) -> None:
        super().__init__(env)
        if num_frames < 1:
            raise ValueError(f"`num_frames` must be at least 1; got {num_frames}.")
        self.num_frames = num_frames
        self.keys = keys
        self._frames: dict[str, deque[np.ndarray]] = {k: deque(maxlen=num_frames) for k in keys}
        obs_space = env.observation_space
        if not isinstance(obs_space, spaces.Dict):
            raise TypeError("FrameStack needs a Dict observation space.")
        new_spaces = dict(obs_space.spaces)
        for key in keys:
            box = obs_space.spaces[key]
            assert isinstance(box, spaces.Box)
            new_spaces[key] = spaces.Box(
                low=np.repeat(box.low[None], num_frames, axis=0),
                high=np.repeat(box.high[None], num_frames, axis=0),
                dtype=box.dtype,  # type: ignore[arg-type]
            )
        self.observation_space = spaces.Dict(new_spaces)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Reset the env and fill the stacks with copies of the first frame."""
        obs, info = self.env.reset(seed=seed, options=options)
        for key in self.keys:
            self._frames[key].clear()
            for _ in range(self.num_frames):
                self._frames[key].append(obs[key])
        return self._stacked(obs), info

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Push the new frames and return the stacked observation."""
        for key in self.keys:
            self._frames[key].append(observation[key])
        return self._stacked(observation)

    def _stacked(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(observation)
        for key in self.keys:
            out[key] = np.stack(self._frames[key], axis=0)
        return out
