"""The residual agent: its observation, how a residual is added to the base action, acting and evaluation.

Shapes: B batch, D action dims, F base features, P proprioception dims, O = D + F + P residual observation.

docs/original.md §5.2–5.3 and pitfalls 16–18, 23:

- The residual observation is [base_action (normalized), features, proprioception (normalized)]: the
  original's dm-tree sorted-key concatenation of ``{base_action, feats, visible_state}``. With
  ``visible_state="full"`` the base's ``proprio`` also holds the object positions, and with
  ``base_features=False`` its features are empty (F = 0; ``visible_state.py``).
- The residual lives in "centered" units: its continuous components are multiplied by the demos' action σ (no
  mean shift), its gripper component is raw and continuous, added to the base's ±2 command. The env action is
  ``a = b_env + [r_grip, c·σ·r_cont]`` (c = ``residual_scale``, 1 in the paper), clipped by the env.
- The replay stores the raw sampled residual (unclipped), not the env action; the critic clips it to the
  residual's bounds ``±(high − low)`` in residual units.
- Evaluation is deterministic: base action plus the residual policy's mean.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from rrlfd.base_policy import BaseOutput, BasePolicy, checked
from rrlfd.utils import check_shape


def residual_observation(base: BaseOutput) -> Tensor:
    """[B, O] = concat([base action [B, D], features [B, F], proprio [B, P]]), the sorted-key order."""
    return torch.cat([base.base_action, base.features, base.proprio], dim=-1)


@dataclass(frozen=True)
class ResidualActionMap:
    """Turns residuals (in the agent's units) into env-unit corrections, and gives the critic's bounds.

    Args:
        action_std: [D] σ of the demo actions (1 in the gripper column).
        gripper_index: the gripper's column, or ``None``.
        residual_scale: c, the factor on the continuous part of the residual.
        low: [D] lower bounds of the env action space.
        high: [D] upper bounds.
    """

    action_std: np.ndarray
    gripper_index: int | None
    residual_scale: float
    low: np.ndarray
    high: np.ndarray

    @property
    def scale(self) -> np.ndarray:
        """[D] env units per residual unit: c·σ for continuous components, 1 for the raw gripper."""
        scale = self.residual_scale * np.asarray(self.action_std, np.float64)
        if self.gripper_index is not None:
            scale[self.gripper_index] = 1.0
        return scale.astype(np.float32)

    def to_env(self, residual: np.ndarray) -> np.ndarray:
        """[D] residual → [D] correction in env units (added to the base's env action)."""
        return (np.asarray(residual, np.float32) * self.scale).astype(np.float32)

    def compose(self, base_env_action: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """[D] base env action + residual → [D] env action, clipped to the action space."""
        action = np.asarray(base_env_action, np.float32) + self.to_env(residual)
        return np.clip(action, self.low, self.high).astype(np.float32)

    def critic_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """([D], [D]) residual bounds that cancel any base action: ±(high − low) in residual units."""
        span = (np.asarray(self.high, np.float64) - np.asarray(self.low, np.float64)) / self.scale
        return (-span).astype(np.float32), span.astype(np.float32)


def _batch_of_one(obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v)[None] for k, v in obs.items()}


class ResidualPolicy:
    """The deterministic residual agent (base + mean residual) as an ``rrlfd.envs.Policy`` for evaluation.

    Args:
        base: the frozen base.
        policy: the residual policy network (its ``forward`` gives (mean, std); the mean is taken).
        action_map: residual → env action.
    """

    def __init__(self, base: BasePolicy, policy: torch.nn.Module, action_map: ResidualActionMap) -> None:
        self.base, self.action_map = base, action_map
        self.policy = policy.cpu().requires_grad_(False).eval()

    @property
    def stateless(self) -> bool:
        """Whether one instance serves a batch of envs: its base's ``stateless`` (False if it has none)."""
        return bool(getattr(self.base, "stateless", False))

    def reset(self, env: gym.Env) -> None:
        """Start an episode."""
        self.base.reset(env)

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Return the env action [D]: base action plus the residual policy's mean."""
        return self.act_batch(_batch_of_one(obs))[0]

    @torch.no_grad()
    def act_batch(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Return the env actions [B, D] for a batch of observations: one base call, one residual call."""
        base_out = checked(self.base.base_outputs(obs), len(next(iter(obs.values()))))
        residual_obs = residual_observation(base_out)  # [B, O]
        check_shape(residual_obs, (base_out.env_action.shape[0], self.policy.obs_dim), "residual observation")
        mean, _ = self.policy(residual_obs)  # [B, D]
        return self.action_map.compose(base_out.env_action.numpy(), mean.numpy())
