"""RL from scratch: no base at all, behind the base-policy interface, so it trains in the one RL loop.

The paper's from-scratch baselines (Alakuijala et al. 2021, Table I; the original's ``RLAgent`` with no
``bc_ckpt_to_load``, docs/original.md §7) learn the action itself from the robot state and either the object
positions (``full`` state) or the camera frames through a trainable encoder. ``NullBase`` gives the loop
what it needs of a base: a zero action (the point the policy's output is added to), no features, the raw
robot state, and the "unit" action normalization (σ = the action space's half range, as the original's
``action_norm=unit``), so that the policy's ±1 spans each continuous action's range; the gripper command
stays raw (±2), as everywhere in rrlfd.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.envs import get_task, make_env

NONE_BASE = "none"
"""The ``--base`` spec of no base (``none:SIZE``: with a camera of SIZE px and 3 stacked frames)."""
FRAME_STACK = 3
"""Frames stacked for RL from images, as for BC (the original's ``num_input_frames``)."""


def null_env_kwargs(image_size: int | None) -> dict[str, Any]:
    """``make_env`` keyword arguments of a from-scratch run: no camera, or one with stacked frames."""
    if image_size is None:
        return {"image_size": None}
    return {"image_size": int(image_size), "frame_stack": FRAME_STACK}


class NullBase:
    """No base: a zero action, no features and the raw robot state (see the module docstring).

    Args:
        task: the task.
        image_size: the camera's side when the policy learns from frames (``None``: no camera).
    """

    feature_dim = 0
    stateless = True
    """One instance serves a batch of envs."""

    def __init__(self, task: str, image_size: int | None = None) -> None:
        self._spec = get_task(task)
        self.env_kwargs = null_env_kwargs(image_size)
        self.gripper_index = self._spec.gripper_index
        env = make_env(self._spec.name, image_size=None)  # the action space only
        try:
            high = np.asarray(env.action_space.high, np.float32)
        finally:
            env.close()
        self.action_mean = np.zeros_like(high)
        self.action_std = high.copy()
        if self.gripper_index is not None:
            self.action_std[self.gripper_index] = 1.0

    def reset(self, env: gym.Env) -> None:
        """Nothing to start."""

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """Zero actions [B, D], no features [B, 0] and the raw robot state [B, P]."""
        proprio = torch.cat(
            [torch.as_tensor(np.asarray(obs[key]), dtype=torch.float32) for key in self._spec.proprio_keys],
            dim=-1,
        )
        zeros = torch.zeros(proprio.shape[0], self.action_mean.shape[0])
        return BaseOutput(zeros, zeros.clone(), zeros[:, :0], proprio)
