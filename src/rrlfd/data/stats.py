"""Normalization statistics of actions and proprioception, and the ``Normalizer`` module that applies them.

The statistics are the per-dimension mean and population standard deviation (divided by N, computed in
float64) over the training timesteps only, from the raw recorded actions (before the gripper preprocessing),
as the original's ``compute_dataset_stats``. The scheme is zeromean_unitvar: x ↦ (x − μ)/(σ + ε), ε = 1e-8.
The gripper command (action dim ``gripper_index``) and the ``grip_velocity`` input are never normalized: they
stay ±2 everywhere (docs/original.md, pitfall 9). Denormalization follows the original: n ↦ n·σ + μ, and the
``centered`` scheme of residual actions r ↦ r·σ (no mean shift).

Optional std floor (``proprio_std_floor``, off by default = the original): a proprioception dimension whose
σ is below the floor is stored with σ = 1, so it is only centred. Without it, a dimension that never varies
in the demos (σ = 0, e.g. an Adroit tactile sensor never touched) maps any change at evaluation to about
Δx·1e8. Actions are not floored: σ = 0 correctly means the demos never moved that dimension.

Shapes: B batch (any leading dims), D action dims, n size of one proprioception key, P concatenated
proprioception size.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from rrlfd import keys as rk

EPS = 1e-8
"""ε of the zeromean_unitvar scheme."""
UNNORMALIZED_KEYS = (rk.GRIP_VELOCITY,)
"""Proprioception keys that are never normalized."""
_ACTION = "action"
_FORMAT = "zeromean_unitvar"


@dataclass(frozen=True)
class ArrayStats:
    """Statistics of one array key.

    Args:
        mean: [n] per-dimension mean.
        std: [n] per-dimension population standard deviation.
        normalized: [n] whether each dimension is normalized (False: passed through unchanged).
    """

    mean: tuple[float, ...]
    std: tuple[float, ...]
    normalized: tuple[bool, ...]

    def __post_init__(self) -> None:
        if not len(self.mean) == len(self.std) == len(self.normalized):
            raise ValueError(
                f"mean, std and normalized must have one entry per dimension; got {len(self.mean)}, "
                f"{len(self.std)}, {len(self.normalized)}."
            )
        if any(s < 0 for s in self.std):
            raise ValueError(f"std must be non-negative; got {self.std}.")

    @classmethod
    def from_array(cls, values: np.ndarray, normalized: Sequence[bool] | None = None) -> ArrayStats:
        """Compute the statistics of ``values`` [N, n] in float64 (``normalized`` defaults to all True)."""
        data = np.asarray(values, dtype=np.float64)
        if data.ndim != 2 or data.shape[0] == 0:
            raise ValueError(f"statistics need a non-empty [N, n] array; got shape {list(data.shape)}.")
        mean = data.mean(axis=0)
        std = np.sqrt(((data - mean) ** 2).mean(axis=0))  # two-pass population std
        mask = (True,) * data.shape[1] if normalized is None else tuple(bool(v) for v in normalized)
        return cls(tuple(mean.tolist()), tuple(std.tolist()), mask)

    def to_dict(self) -> dict[str, list[Any]]:
        """Return a JSON-able dict (floats round-trip exactly through JSON)."""
        return {"mean": list(self.mean), "std": list(self.std), "normalized": list(self.normalized)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Sequence[Any]]) -> ArrayStats:
        """Rebuild from ``to_dict``'s output."""
        return cls(
            tuple(float(v) for v in data["mean"]),
            tuple(float(v) for v in data["std"]),
            tuple(bool(v) for v in data["normalized"]),
        )

    def with_std_floor(self, floor: float) -> ArrayStats:
        """Return a copy in which every normalized dimension with σ < ``floor`` has σ = 1 (only centred)."""
        std = tuple(1.0 if n and s < floor else s for s, n in zip(self.std, self.normalized, strict=True))
        return ArrayStats(self.mean, std, self.normalized)


@dataclass(frozen=True)
class NormStats:
    """Normalization statistics of a dataset's training split.

    Args:
        action: statistics of the [D] action (the gripper dimension not normalized).
        proprio: statistics of each proprioception key, in concatenation order.
        num_samples: N, the number of timesteps they were computed from.
    """

    action: ArrayStats
    proprio: dict[str, ArrayStats]
    num_samples: int

    @property
    def proprio_keys(self) -> tuple[str, ...]:
        """The proprioception keys in concatenation order."""
        return tuple(self.proprio)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict (``from_dict`` rebuilds the identical statistics)."""
        return {
            "scheme": _FORMAT,
            "eps": EPS,
            "num_samples": self.num_samples,
            _ACTION: self.action.to_dict(),
            "proprio_keys": list(self.proprio),
            "proprio": {key: stats.to_dict() for key, stats in self.proprio.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> NormStats:
        """Rebuild from ``to_dict``'s output."""
        if data.get("scheme") != _FORMAT:
            raise ValueError(f"unknown normalization scheme {data.get('scheme')!r}; expected {_FORMAT!r}.")
        proprio = {key: ArrayStats.from_dict(data["proprio"][key]) for key in data["proprio_keys"]}
        return cls(ArrayStats.from_dict(data[_ACTION]), proprio, int(data["num_samples"]))


def compute_norm_stats(
    actions: np.ndarray,
    proprio: Mapping[str, np.ndarray],
    gripper_index: int | None,
    unnormalized_keys: Sequence[str] = UNNORMALIZED_KEYS,
    proprio_std_floor: float | None = None,
) -> NormStats:
    """Compute the statistics of the training timesteps.

    Args:
        actions: [N, D] raw recorded actions of the training timesteps.
        proprio: key -> [N, n] proprioception of the same timesteps, in concatenation order.
        gripper_index: the action dimension of the gripper command (not normalized), or ``None``.
        unnormalized_keys: proprioception keys that are passed through unchanged.
        proprio_std_floor: if given, proprioception dimensions with σ below it get σ = 1 (see the module
            docstring); ``None`` keeps every σ (the original).

    Returns:
        The statistics.
    """
    num_samples, action_dim = np.shape(actions)
    action_mask = [d != gripper_index for d in range(action_dim)]
    stats = {}
    for key, values in proprio.items():
        if np.shape(values)[0] != num_samples:
            raise ValueError(f"proprio {key!r} has {np.shape(values)[0]} rows, the actions {num_samples}.")
        width = np.shape(values)[1]
        stats[key] = ArrayStats.from_array(values, [key not in unnormalized_keys] * width)
        if proprio_std_floor is not None:
            stats[key] = stats[key].with_std_floor(proprio_std_floor)
    return NormStats(ArrayStats.from_array(actions, action_mask), stats, int(num_samples))


class _Affine(nn.Module):
    """The statistics of one key as buffers (NaN until set)."""

    mean: Tensor
    std: Tensor
    normalized: Tensor

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.full((dim,), float("nan")))
        self.register_buffer("std", torch.full((dim,), float("nan")))
        self.register_buffer("normalized", torch.ones(dim, dtype=torch.bool))

    def set(self, stats: ArrayStats) -> None:
        self.mean.copy_(torch.tensor(stats.mean, dtype=torch.float32))
        self.std.copy_(torch.tensor(stats.std, dtype=torch.float32))
        self.normalized.copy_(torch.tensor(stats.normalized, dtype=torch.bool))


def _forget_checks(module: nn.Module, incompatible_keys: Any) -> None:
    """After ``load_state_dict``, check the new statistics again on first use."""
    assert isinstance(module, Normalizer)
    module._checked.clear()


class Normalizer(nn.Module):
    """Normalize and denormalize actions and proprioception with dataset statistics (zeromean_unitvar).

    The statistics are registered buffers, so they are saved and loaded with the module's ``state_dict``
    (a checkpoint of a policy that owns a ``Normalizer`` carries them). Build it with ``from_stats``; a
    ``Normalizer(action_dim, proprio_dims)`` holds no statistics until a state dict is loaded into it.

    Args:
        action_dim: D.
        proprio_dims: key -> n, in concatenation order.
    """

    def __init__(self, action_dim: int, proprio_dims: Mapping[str, int]) -> None:
        super().__init__()
        self.action = _Affine(action_dim)
        self.proprio = nn.ModuleDict({key: _Affine(dim) for key, dim in proprio_dims.items()})
        self.proprio_keys: tuple[str, ...] = tuple(proprio_dims)
        self._checked: set[str] = set()
        self.register_load_state_dict_post_hook(_forget_checks)

    @classmethod
    def from_stats(cls, stats: NormStats) -> Normalizer:
        """Build a normalizer holding ``stats``."""
        normalizer = cls(len(stats.action.mean), {key: len(s.mean) for key, s in stats.proprio.items()})
        normalizer.action.set(stats.action)
        for key, key_stats in stats.proprio.items():
            normalizer.proprio[key].set(key_stats)  # type: ignore[operator]
        return normalizer

    @property
    def proprio_dim(self) -> int:
        """P, the size of the concatenated proprioception."""
        return sum(int(self.proprio[key].mean.numel()) for key in self.proprio_keys)

    def _stats(self, key: str) -> _Affine:
        if key == _ACTION:
            affine = self.action
        elif key in self.proprio:
            affine = self.proprio[key]
        else:
            known = ", ".join(self.proprio_keys) or "none"
            raise RuntimeError(
                f"Normalizer has no statistics for key `{key}` (proprioception keys: {known}); build it with "
                "`Normalizer.from_stats(stats)` from a dataset that has this key."
            )
        assert isinstance(affine, _Affine)
        if key not in self._checked:  # one device sync per key, not one per call
            if bool(torch.isnan(affine.mean).any()) or bool(torch.isnan(affine.std).any()):
                raise RuntimeError(
                    f"Normalizer for `{key}` has no statistics; build it with "
                    "`Normalizer.from_stats(dataset_stats)` or load a checkpoint."
                )
            self._checked.add(key)
        return affine

    @staticmethod
    def _check_dim(values: Tensor, affine: _Affine, key: str) -> None:
        if values.shape[-1:] != affine.mean.shape:
            raise ValueError(
                f"{key}: expected last dim {affine.mean.shape[0]}, got shape {list(values.shape)}."
            )

    def normalize(self, key: str, values: Tensor) -> Tensor:
        """Normalize ``values`` [..., n] of proprioception ``key`` (or ``"action"``): (x − μ)/(σ + ε)."""
        affine = self._stats(key)
        self._check_dim(values, affine, key)
        return torch.where(affine.normalized, (values - affine.mean) / (affine.std + EPS), values)

    def denormalize(self, key: str, values: Tensor) -> Tensor:
        """Invert ``normalize`` as the original does: n·σ + μ."""
        affine = self._stats(key)
        self._check_dim(values, affine, key)
        return torch.where(affine.normalized, values * affine.std + affine.mean, values)

    def normalize_action(self, action: Tensor) -> Tensor:
        """Normalize [..., D] actions (the gripper dimension unchanged)."""
        return self.normalize(_ACTION, action)

    def denormalize_action(self, action: Tensor) -> Tensor:
        """Denormalize [..., D] actions: n·σ + μ (the gripper dimension unchanged)."""
        return self.denormalize(_ACTION, action)

    def denormalize_action_centered(self, residual: Tensor) -> Tensor:
        """Scale a [..., D] residual action by σ without a mean shift (the ``centered`` scheme)."""
        affine = self._stats(_ACTION)
        self._check_dim(residual, affine, _ACTION)
        return torch.where(affine.normalized, residual * affine.std, residual)

    def normalize_proprio(self, obs: Mapping[str, Tensor]) -> Tensor:
        """Normalize and concatenate the proprioception keys of ``obs`` (each [..., n]) into [..., P].

        Raises:
            RuntimeError: if ``obs`` lacks one of the normalizer's keys.
        """
        if not self.proprio_keys:
            raise RuntimeError("Normalizer has no proprioception keys; the policy uses images only.")
        parts = []
        for key in self.proprio_keys:
            if key not in obs:
                raise RuntimeError(f"observation has no proprioception key `{key}`; it has {sorted(obs)}.")
            parts.append(self.normalize(key, obs[key]))
        return torch.cat(parts, dim=-1)
