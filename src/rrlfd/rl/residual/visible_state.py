"""What the residual sees besides the base's features and action: the robot alone, or the objects too.

The original's ``residual_visible_state`` (spec 1.5, 7): ``robot`` (the default, the paper's RRLfD) gives the
residual the base's normalized proprioception; ``full`` adds the task's object positions (Pick: the cube;
Bowl: the bowl and the cube; Push: the cube and the goal). The original's full-state residual also drops
the base features; ours keeps them, so the residual still works on the frozen BC network and the object
positions are an extra input (privileged: the policy then needs them at test time too).

Object positions are normalized with the base's statistics of the tool position (the same frame and units),
so that ``object − tool`` in the residual's inputs is a distance in the same σ units for every object; a
base without statistics (a scripted controller, whose proprioception is raw) leaves them raw.

Shapes: B batch, P proprioception dims, Q = 3 · objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rrlfd import keys as K
from rrlfd.base_policy import BaseOutput, BasePolicy
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError, DataError

VISIBLE_STATES = ("robot", "full")
"""The values of ``ResidualConfig.visible_state``."""


def check_visible_state(visible_state: str) -> None:
    """Raise ``ConfigError`` unless ``visible_state`` is one of ``VISIBLE_STATES``."""
    if visible_state not in VISIBLE_STATES:
        raise ConfigError(
            f"`visible_state` must be one of {', '.join(VISIBLE_STATES)}; got {visible_state!r}."
        )


class ObjectStateBase:
    """A base whose ``proprio`` output is followed by the normalized object positions.

    Args:
        base: the frozen base.
        keys: the object-position observation keys, in order.
        mean: [3] subtracted from each position.
        std: [3] each position is divided by it.
    """

    def __init__(self, base: BasePolicy, keys: tuple[str, ...], mean: np.ndarray, std: np.ndarray) -> None:
        self.base = base
        self.keys = keys
        self._mean = torch.as_tensor(np.asarray(mean, np.float32))  # [3]
        self._std = torch.as_tensor(np.asarray(std, np.float32))  # [3]

    @property
    def action_std(self) -> Any:
        """The base's action σ (the residual's ``centered`` scale)."""
        return self.base.action_std

    @property
    def feature_dim(self) -> int:
        """F, the base's feature size."""
        return self.base.feature_dim

    def reset(self, env: gym.Env) -> None:
        """Start an episode (the base's checks)."""
        self.base.reset(env)

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """The base's outputs with [B, P + Q] proprioception."""
        out = self.base.base_outputs(obs)
        positions = []
        for key in self.keys:
            if key not in obs:
                raise DataError(f"observation has no object position `{key}`; it has {sorted(obs)}.")
            values = torch.as_tensor(np.asarray(obs[key]), dtype=torch.float32)  # [B, 3]
            if values.ndim != 2 or values.shape[-1] != 3:
                raise DataError(f"observation `{key}` has shape {list(values.shape)}; expected [B, 3].")
            positions.append((values - self._mean) / self._std)
        return out._replace(proprio=torch.cat([out.proprio.float(), *positions], dim=-1))


def _tool_position_stats(base: BasePolicy) -> tuple[np.ndarray, np.ndarray]:
    """The base's (mean [3], std [3]) of the tool position, or (0, 1) for a base with raw proprioception."""
    stats = getattr(base, "stats", None)
    tool = None if stats is None else stats.proprio.get(K.TOOL_POSITION)
    if tool is None or not all(tool.normalized):
        return np.zeros(3, np.float32), np.ones(3, np.float32)
    std = np.asarray(tool.std, np.float32)
    return np.asarray(tool.mean, np.float32), np.where(std > 1e-6, std, 1.0).astype(np.float32)


def with_visible_state(base: BasePolicy, task: str, visible_state: str) -> BasePolicy:
    """The base as the residual sees it: unchanged for ``robot``, with the object positions for ``full``.

    Raises:
        ConfigError: an unknown ``visible_state``, or ``full`` on a task that is not a UR5 one.
    """
    check_visible_state(visible_state)
    if visible_state == "robot":
        return base
    spec = get_task(task)
    if spec.suite != "ur5":
        raise ConfigError(
            f"visible_state 'full' (object positions) exists for the UR5 tasks only; {task!r} is "
            f"{spec.suite}. Use 'robot'."
        )
    mean, std = _tool_position_stats(base)
    return ObjectStateBase(base, tuple(spec.full_state_keys), mean, std)
