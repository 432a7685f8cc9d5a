"""What the RL policy sees of its base and the env (``PolicyInputs``), and the base wrapped to give it.

The original's ``residual_visible_state`` (docs/original.md §1.5, §7): ``robot`` (the default, the paper's
RRLfD) gives the residual the base's normalized proprioception; ``full`` adds the task's object positions
(Pick: the cube; Bowl: the bowl and the cube; Push: the cube and the goal), which are privileged: the policy
then needs them at test time too. The original's ``include_base_feats`` (our ``base_features``) says whether
the residual also sees the frozen BC features (the paper: yes); its full-state residual (docs/original.md §7)
is ``full`` without them.

Object positions are normalized with the base's statistics of the tool position (the same frame and units),
so that ``object − tool`` in the residual's inputs is a distance in the same σ units for every object; a
base without statistics (a scripted controller, whose proprioception is raw) leaves them raw, and Adroit's
``full_state`` vector stays raw. For the paper's baselines (``rrlfd.rl.methods``) the policy may also see no
robot state (``none``), the camera frames for a trainable encoder instead of the features (``pixels``), and
act alone instead of correcting the base (``predict_residual`` off: no base action in its inputs).

Shapes: B batch, F features (0 without them), P proprioception dims, Q = 3 · objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rrlfd import keys as rk
from rrlfd.base_policy import BaseOutput, BasePolicy
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError, DataError

VISIBLE_STATES = ("robot", "full", "none")
"""The values of ``ResidualConfig.visible_state`` (``none``: no robot state, the paper's input ablation)."""


def check_visible_state(visible_state: str) -> None:
    """Raise ``ConfigError`` unless ``visible_state`` is one of ``VISIBLE_STATES``."""
    if visible_state not in VISIBLE_STATES:
        raise ConfigError(
            f"`visible_state` must be one of {', '.join(VISIBLE_STATES)}; got {visible_state!r}."
        )


@dataclass(frozen=True)
class PolicyInputs:
    """What the RL policy sees of the base and the env, and whether it corrects the base or acts alone.

    Args:
        visible_state: ``robot`` (the base's proprioception), ``full`` (and the object positions, or Adroit's
            full state) or ``none``.
        base_features: the base's frozen features.
        pixels: the camera frames, flattened, for a trainable encoder (the base's features are then left out).
        predict_residual: the policy's output corrects the base action, which it sees (the paper); False:
            the output is the action itself, denormalized around the base's action mean (the fine-tuning and
            from-scratch baselines), the base's gripper command kept under it.
    """

    visible_state: str = "robot"
    base_features: bool = True
    pixels: bool = False
    predict_residual: bool = True

    def __post_init__(self) -> None:
        check_visible_state(self.visible_state)

    @property
    def plain(self) -> bool:
        """Whether the base's outputs are the policy's inputs as they are (the paper's residual)."""
        return self == PolicyInputs()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (checkpoint metadata)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PolicyInputs:
        """Read ``to_dict``'s fields; checkpoints written before a field existed get its default."""
        names = {f.name for f in fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in names})


class ResidualInputsBase:
    """A base whose outputs are what the RL policy sees (``PolicyInputs``).

    Its ``proprio`` is the base's (or none) followed by the object positions; its ``features`` are the base's,
    the flattened camera frames (``pixels``) or none; without ``predict_residual`` its ``base_action`` is
    empty ([B, 0]) and its ``env_action`` the point the policy's output is added to: the base's action mean,
    with the base's gripper command.

    Args:
        base: the frozen base.
        inputs: what the policy sees.
        keys: the object-position observation keys, in order (none: the robot state only).
        mean: [3] subtracted from each UR5 object position (``None``: the values stay raw, Adroit's state).
        std: [3] each position is divided by it.
        image_key: the camera frames' observation key (with ``pixels``).
    """

    def __init__(
        self,
        base: BasePolicy,
        inputs: PolicyInputs,
        keys: tuple[str, ...],
        mean: np.ndarray | None,
        std: np.ndarray | None,
        image_key: str,
    ) -> None:
        self.base, self.inputs, self.keys, self.image_key = base, inputs, keys, image_key
        self._shift = None if mean is None else torch.as_tensor(np.asarray(mean, np.float32))  # [3]
        self._scale = None if std is None else torch.as_tensor(np.asarray(std, np.float32))  # [3]
        self._zero_point: torch.Tensor | None = None
        if not inputs.predict_residual:
            mean_action = getattr(base, "action_mean", None)
            if mean_action is None:
                raise ConfigError(
                    "a policy that acts without the base (`predict_residual` off) needs the base's "
                    "`action_mean`; this base has none."
                )
            self._zero_point = torch.as_tensor(np.asarray(torch.as_tensor(mean_action).cpu(), np.float32))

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
        """F, the base's feature size, or 0 when the policy does not see them."""
        return self.base.feature_dim if self.inputs.base_features and not self.inputs.pixels else 0

    def reset(self, env: gym.Env) -> None:
        """Start an episode (the base's checks)."""
        self.base.reset(env)

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """The base's outputs as the policy sees them (see the class docstring)."""
        out = self.base.base_outputs(obs)
        proprio = out.proprio.float() if self.inputs.visible_state != "none" else out.proprio[:, :0].float()
        features = out.features if self.feature_dim else out.features[:, :0]
        if self.inputs.pixels:
            features = self._frames(obs)
        out = out._replace(proprio=torch.cat([proprio, *self._positions(obs)], dim=-1), features=features)
        if self._zero_point is None:
            return out
        return out._replace(base_action=out.base_action[:, :0], env_action=self._direct_point(out.env_action))

    def _positions(self, obs: Mapping[str, Any]) -> list[torch.Tensor]:
        positions = []
        for key in self.keys:
            if key not in obs:
                raise DataError(f"observation has no object position `{key}`; it has {sorted(obs)}.")
            values = torch.as_tensor(np.asarray(obs[key]), dtype=torch.float32)  # [B, 3] (Adroit: [B, n])
            if values.ndim != 2 or (self._shift is not None and values.shape[-1] != 3):
                raise DataError(f"observation `{key}` has shape {list(values.shape)}; expected [B, 3].")
            positions.append(values if self._shift is None else (values - self._shift) / self._scale)
        return positions

    def _frames(self, obs: Mapping[str, Any]) -> torch.Tensor:
        """[B, K] the stacked frames as float32 pixel values."""
        if self.image_key not in obs:
            raise DataError(f"observation has no camera frames `{self.image_key}`; it has {sorted(obs)}.")
        frames = torch.as_tensor(np.asarray(obs[self.image_key]))
        return frames.reshape(frames.shape[0], -1).to(torch.float32)

    def _direct_point(self, env_action: torch.Tensor) -> torch.Tensor:
        """[B, D]: the action mean, with the base's gripper command in its column."""
        assert self._zero_point is not None
        point = self._zero_point.expand_as(env_action).clone()
        gripper = getattr(self.base, "gripper_index", None)
        if gripper is None:
            gripper = getattr(getattr(self.base, "action", None), "gripper_index", None)
        if gripper is not None:
            point[:, gripper] = env_action[:, gripper]
        return point


def _tool_position_stats(base: BasePolicy) -> tuple[np.ndarray, np.ndarray]:
    """The base's (mean [3], std [3]) of the tool position, or (0, 1) for a base with raw proprioception."""
    stats = getattr(base, "stats", None)
    tool = None if stats is None else stats.proprio.get(rk.TOOL_POSITION)
    if tool is None or not all(tool.normalized):
        return np.zeros(3, np.float32), np.ones(3, np.float32)
    std = np.asarray(tool.std, np.float32)
    return np.asarray(tool.mean, np.float32), np.where(std > 1e-6, std, 1.0).astype(np.float32)


def with_residual_inputs(base: BasePolicy, task: str, inputs: PolicyInputs) -> BasePolicy:
    """The base as the RL policy sees it: as it is for the paper's residual inputs, else wrapped.

    With ``full`` the UR5 object positions are normalized with the base's tool-position statistics; Adroit's
    ``full_state`` vector is passed raw.
    """
    spec = get_task(task)
    if inputs.plain:
        return base
    keys: tuple[str, ...] = tuple(spec.full_state_keys) if inputs.visible_state == "full" else ()
    mean: np.ndarray | None = None
    std: np.ndarray | None = None
    if keys and spec.suite == "ur5":
        mean, std = _tool_position_stats(base)
    return ResidualInputsBase(base, inputs, keys, mean, std, spec.image_key)
