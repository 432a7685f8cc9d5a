"""What the residual sees beside the base action: the BC features or not, the robot alone or the objects too.

The original's ``residual_visible_state`` (docs/original.md §1.5, §7): ``robot`` (the default, the paper's
RRLfD) gives the residual the base's normalized proprioception; ``full`` adds the task's object positions
(Pick: the cube; Bowl: the bowl and the cube; Push: the cube and the goal), which are privileged: the policy
then needs them at test time too. The original's ``include_base_feats`` (our ``base_features``) says whether
the residual also sees the frozen BC features (the paper: yes); its full-state residual (docs/original.md §7)
is ``full`` without them.

Object positions are normalized with the base's statistics of the tool position (the same frame and units),
so that ``object − tool`` in the residual's inputs is a distance in the same σ units for every object; a
base without statistics (a scripted controller, whose proprioception is raw) leaves them raw.

Shapes: B batch, F features (0 without them), P proprioception dims, Q = 3 · objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rrlfd import keys as rk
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


class ResidualInputsBase:
    """A base whose outputs are what the residual sees: object positions added, features dropped.

    Its ``proprio`` is the base's followed by the normalized object positions; its ``features`` are the
    base's, or none ([B, 0]).

    Args:
        base: the frozen base.
        keys: the object-position observation keys, in order (none: the robot state only).
        mean: [3] subtracted from each position.
        std: [3] each position is divided by it.
        base_features: pass the base's features on (False: the residual sees none).
    """

    def __init__(
        self,
        base: BasePolicy,
        keys: tuple[str, ...],
        mean: np.ndarray,
        std: np.ndarray,
        base_features: bool = True,
    ) -> None:
        self.base = base
        self.keys = keys
        self.base_features = base_features
        self._mean = torch.as_tensor(np.asarray(mean, np.float32))  # [3]
        self._std = torch.as_tensor(np.asarray(std, np.float32))  # [3]

    @property
    def action_std(self) -> Any:
        """The base's action σ (the residual's ``centered`` scale)."""
        return self.base.action_std

    @property
    def stateless(self) -> bool:
        """Whether the wrapped base serves a batch of envs with one instance."""
        return bool(getattr(self.base, "stateless", False))

    @property
    def feature_dim(self) -> int:
        """F, the base's feature size, or 0 when the residual does not see them."""
        return self.base.feature_dim if self.base_features else 0

    def reset(self, env: gym.Env) -> None:
        """Start an episode (the base's checks)."""
        self.base.reset(env)

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """The base's outputs with [B, P + Q] proprioception and [B, F] features."""
        out = self.base.base_outputs(obs)
        positions = []
        for key in self.keys:
            if key not in obs:
                raise DataError(f"observation has no object position `{key}`; it has {sorted(obs)}.")
            values = torch.as_tensor(np.asarray(obs[key]), dtype=torch.float32)  # [B, 3]
            if values.ndim != 2 or values.shape[-1] != 3:
                raise DataError(f"observation `{key}` has shape {list(values.shape)}; expected [B, 3].")
            positions.append((values - self._mean) / self._std)
        features = out.features if self.base_features else out.features[:, :0]
        return out._replace(proprio=torch.cat([out.proprio.float(), *positions], dim=-1), features=features)


def _tool_position_stats(base: BasePolicy) -> tuple[np.ndarray, np.ndarray]:
    """The base's (mean [3], std [3]) of the tool position, or (0, 1) for a base with raw proprioception."""
    stats = getattr(base, "stats", None)
    tool = None if stats is None else stats.proprio.get(rk.TOOL_POSITION)
    if tool is None or not all(tool.normalized):
        return np.zeros(3, np.float32), np.ones(3, np.float32)
    std = np.asarray(tool.std, np.float32)
    return np.asarray(tool.mean, np.float32), np.where(std > 1e-6, std, 1.0).astype(np.float32)


def with_residual_inputs(
    base: BasePolicy, task: str, visible_state: str, base_features: bool = True
) -> BasePolicy:
    """The base as the residual sees it: as it is for ``robot`` with the features, else wrapped.

    The ``ResidualInputsBase`` wrapper adds the object positions (``full``) or drops the features.

    Raises:
        ConfigError: an unknown ``visible_state``, or ``full`` on a task that is not a UR5 one.
    """
    check_visible_state(visible_state)
    keys: tuple[str, ...] = ()
    mean, std = np.zeros(3, np.float32), np.ones(3, np.float32)
    if visible_state == "full":
        spec = get_task(task)
        if spec.suite != "ur5":
            raise ConfigError(
                f"visible_state 'full' (object positions) exists for the UR5 tasks only; {task!r} is "
                f"{spec.suite}. Use 'robot'."
            )
        keys = tuple(spec.full_state_keys)
        mean, std = _tool_position_stats(base)
    if not keys and base_features:
        return base
    return ResidualInputsBase(base, keys, mean, std, base_features)
