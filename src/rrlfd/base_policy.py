"""The interface between a frozen base policy and the residual agent that corrects it.

Shapes: B batch, D action dims, F base features, P proprioception dims.

The residual learner knows its base only through :class:`BasePolicy`: for a batch of observations it gets the
base's normalized action, the env action it denormalizes to, its features (the frozen BC network's 256-d
bottleneck; zero-sized for a black box) and the normalized proprioception. The frozen BC policy implements it
(``rrlfd.bc.BCPolicy``), and so does a scripted controller (``rrlfd.rl.residual.ScriptedBase``). The module is
a leaf (torch and NumPy only) so that both the BC layer and the RL layer can import it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol

import gymnasium as gym
import torch
from torch import Tensor

from rrlfd.errors import DataError


class BaseOutput(NamedTuple):
    """What a base policy says about a batch of observations (all float32 tensors on the CPU).

    Attributes:
        base_action: [B, D] the base action in normalized units (gripper column raw, ±2).
        env_action: [B, D] the same action in env units.
        features: [B, F] the base's features (F = 0 for a black box).
        proprio: [B, P] the normalized proprioception.
    """

    base_action: Tensor
    env_action: Tensor
    features: Tensor
    proprio: Tensor


class BasePolicy(Protocol):
    """A frozen base policy the residual corrects.

    Attributes:
        action_std: [D] σ of the action normalization (1 in the gripper column): the residual's ``centered``
            scale (an array or a tensor).
        feature_dim: F.

    A base may also set ``stateless = True``: its ``reset`` only checks the env's spaces and its outputs
    depend on the observations alone, so one instance serves a whole batch of envs (the BC policy). A base
    without it (a scripted controller reading the live scene) gets one instance per env.
    """

    action_std: Any
    feature_dim: int

    def reset(self, env: gym.Env) -> None:
        """Start an episode in ``env``."""
        ...

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """Run the base on a batch of observations (every array has a leading batch axis)."""
        ...


def checked(out: BaseOutput, batch: int) -> BaseOutput:
    """``out`` if its actions are [batch, D] and finite; a user's base that breaks this stops the run.

    Raises:
        DataError: the base returned another batch size, a non-matrix action or NaN / inf actions (a NaN
            action would reach the simulator and the replay, and every later update would learn from it).
    """
    for name in ("base_action", "env_action"):
        action = getattr(out, name)
        if action.ndim != 2 or action.shape[0] != batch:
            raise DataError(
                f"the base policy returned `{name}` of shape {list(action.shape)} for {batch} observations; "
                "`base_outputs` must return [B, action dims]."
            )
        if not bool(torch.isfinite(action).all()):
            raise DataError(
                f"the base policy returned non-finite `{name}` (NaN or inf); fix the base or its inputs."
            )
    return out
