"""State-based expert policies: a deterministic MLP on ``full_state`` (from a DAPG pickle or our checkpoint).

An rrlfd state-policy checkpoint is two files written by :func:`save_state_policy` (through
:mod:`rrlfd.checkpoint`, so both are written atomically):

* ``NAME.safetensors``: the network's weights, ``linears.{i}.weight`` [out, in] and ``linears.{i}.bias``
  [out] for each Linear layer i, plus ``layer_norm.weight`` and ``layer_norm.bias`` [h1] when
  ``layer_norm_first``;
* ``NAME.json``: ``{"format": "rrlfd-state-policy", "version": 1, "task": "door", "obs_key": "full_state",
  "layer_sizes": [39, 32, 32, 28], "activations": ["tanh", "tanh", "none"], "layer_norm_first": false,
  "layer_norm_eps": 1e-05, "obs_mean": [...] | null, "obs_std": [...] | null, "action_scale": [...] | null,
  "action_shift": [...] | null, "source": "...", "format_version": 1}``.

The mean action is ``action_scale * MLP((obs - obs_mean) / obs_std) + action_shift``, clipped to the action
space [-1, 1]. ``activations[i]`` follows Linear layer i (``tanh``, ``relu``, ``elu`` or ``none``; the last
is usually ``none``); with ``layer_norm_first`` a LayerNorm sits between the first Linear and its activation,
so that an Acme-style DMPO policy (Linear -> LayerNorm -> tanh -> Linear -> ELU -> ... -> mean head) can be
exported into this format.

Shapes: B batch, F observation size, D action dims.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from rrlfd import keys as rk
from rrlfd.checkpoint import load_weights, save_weights
from rrlfd.envs import get_task
from rrlfd.errors import DataError

Activation = Literal["tanh", "relu", "elu", "none"]

STATE_POLICY_FORMAT = "rrlfd-state-policy"
"""The ``format`` field of a state-policy checkpoint's JSON."""
STATE_POLICY_VERSION = 1
"""The ``version`` field this rrlfd writes and reads."""
DAPG_SUFFIXES = (".pickle", ".pkl")
"""File suffixes loaded as DAPG/mjrl policy pickles."""
CHECKPOINT_SUFFIXES = (".safetensors", ".json")
"""File suffixes loaded as rrlfd state-policy checkpoints."""

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "none": nn.Identity,
}
_DEFAULT_LAYER_NORM_EPS = 1e-5
_ACTION_BOUND = 1.0  # every Adroit action space is [-1, 1]
_REQUIRED_KEYS = ("format", "version", "task", "obs_key", "layer_sizes", "activations", "layer_norm_first")


class StateMLP(nn.Module):
    """The mean network of a state-based policy: normalize, MLP, then an affine map to the action.

    Args:
        layer_sizes: [F, h1, ..., D]: the input size, the hidden widths and the action size.
        activations: one per Linear layer (``len(layer_sizes) - 1``), applied after it.
        layer_norm_first: put a LayerNorm after the first Linear layer (before its activation).
        layer_norm_eps: the LayerNorm's epsilon.
        obs_mean: [F] subtracted from the observation (``None``: no normalization).
        obs_std: [F] the observation is divided by it (``None``: no normalization).
        action_scale: [D] multiplies the network output (``None``: 1).
        action_shift: [D] added after scaling (``None``: 0).

    Raises:
        ValueError: the sizes, activations or statistics do not fit together.
    """

    def __init__(
        self,
        layer_sizes: Sequence[int],
        activations: Sequence[Activation],
        *,
        layer_norm_first: bool = False,
        layer_norm_eps: float = _DEFAULT_LAYER_NORM_EPS,
        obs_mean: np.ndarray | Tensor | None = None,
        obs_std: np.ndarray | Tensor | None = None,
        action_scale: np.ndarray | Tensor | None = None,
        action_shift: np.ndarray | Tensor | None = None,
    ) -> None:
        super().__init__()
        sizes = [int(s) for s in layer_sizes]
        if len(sizes) < 2 or min(sizes) < 1:
            raise ValueError(
                f"`layer_sizes` needs at least an input and an output size, all positive; got {sizes}."
            )
        if len(activations) != len(sizes) - 1:
            raise ValueError(
                f"`activations` needs one entry per Linear layer ({len(sizes) - 1}); got {list(activations)}."
            )
        unknown = [a for a in activations if a not in _ACTIVATIONS]
        if unknown:
            raise ValueError(f"unknown activations {unknown}; choose from {', '.join(_ACTIVATIONS)}.")
        if (obs_mean is None) != (obs_std is None):
            raise ValueError("`obs_mean` and `obs_std` must be given together.")
        self.layer_sizes = tuple(sizes)
        self.activations: tuple[Activation, ...] = tuple(activations)
        self.layer_norm_first = layer_norm_first
        self.layer_norm_eps = float(layer_norm_eps)
        self.linears = nn.ModuleList(
            nn.Linear(n_in, n_out) for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.layer_norm = nn.LayerNorm(sizes[1], eps=self.layer_norm_eps) if layer_norm_first else None
        self.act_fns = nn.ModuleList(_ACTIVATIONS[a]() for a in activations)
        self.has_obs_norm = obs_mean is not None
        self.register_buffer("obs_mean", _vector(obs_mean, sizes[0], 0.0, "obs_mean"))
        self.register_buffer("obs_std", _vector(obs_std, sizes[0], 1.0, "obs_std"))
        self.register_buffer("action_scale", _vector(action_scale, sizes[-1], 1.0, "action_scale"))
        self.register_buffer("action_shift", _vector(action_shift, sizes[-1], 0.0, "action_shift"))
        self.has_action_affine = action_scale is not None or action_shift is not None

    @property
    def obs_dim(self) -> int:
        """F, the observation size."""
        return self.layer_sizes[0]

    @property
    def action_dim(self) -> int:
        """D, the action size."""
        return self.layer_sizes[-1]

    def forward(self, obs: Tensor) -> Tensor:
        """Compute the (unclipped) mean action.

        Args:
            obs: [B, F] observations.

        Returns:
            [B, D] mean actions.
        """
        x = (obs - self.obs_mean) / self.obs_std
        for i, (linear, act_fn) in enumerate(zip(self.linears, self.act_fns, strict=True)):
            x = linear(x)
            if i == 0 and self.layer_norm is not None:
                x = self.layer_norm(x)
            x = act_fn(x)
        return x * self.action_scale + self.action_shift

    def weights(self) -> dict[str, Tensor]:
        """The learned tensors (what goes into ``NAME.safetensors``; the statistics go into the JSON)."""
        return {name: p.detach() for name, p in self.named_parameters()}


class StatePolicy:
    """A deterministic policy acting on one observation key: the clipped mean of a :class:`StateMLP`.

    Implements :class:`rrlfd.envs.Policy`.

    Args:
        network: the mean network.
        obs_key: the observation key it reads (``full_state``).
    """

    def __init__(self, network: StateMLP, obs_key: str = rk.FULL_STATE) -> None:
        self.network = network.eval()
        self.obs_key = obs_key

    def reset(self, env: gym.Env) -> None:
        """Start an episode (the policy has no memory)."""

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Return the mean action float32 [D] for ``obs[obs_key]`` [F], clipped to [-1, 1]."""
        state = torch.as_tensor(np.asarray(obs[self.obs_key], dtype=np.float32))
        if state.shape != (self.network.obs_dim,):
            want = self.network.obs_dim
            raise ValueError(
                f"observation {self.obs_key!r}: expected shape [{want}], got {list(state.shape)}."
            )
        action = self.network(state[None])[0]  # [D]
        return action.clamp(-_ACTION_BOUND, _ACTION_BOUND).numpy()


def save_state_policy(
    path: Path, network: StateMLP, *, task: str, obs_key: str = rk.FULL_STATE, source: str = ""
) -> Path:
    """Write ``network`` as an rrlfd state-policy checkpoint (``NAME.safetensors`` + ``NAME.json``).

    Args:
        path: ``NAME``, ``NAME.safetensors`` or ``NAME.json``.
        network: the mean network.
        task: the task it acts in (checked when loading).
        obs_key: the observation key it reads.
        source: free text saying where the policy came from.

    Returns:
        The path of the ``.safetensors`` file.
    """
    spec = get_task(task)
    check_sizes(network.layer_sizes, spec.name, obs_key, Path(path))

    def stats(name: str, present: bool) -> list[float] | None:
        return getattr(network, name).tolist() if present else None

    metadata = {
        "format": STATE_POLICY_FORMAT,
        "version": STATE_POLICY_VERSION,
        "task": spec.name,
        "obs_key": obs_key,
        "layer_sizes": list(network.layer_sizes),
        "activations": list(network.activations),
        "layer_norm_first": network.layer_norm_first,
        "layer_norm_eps": network.layer_norm_eps,
        "obs_mean": stats("obs_mean", network.has_obs_norm),
        "obs_std": stats("obs_std", network.has_obs_norm),
        "action_scale": stats("action_scale", network.has_action_affine),
        "action_shift": stats("action_shift", network.has_action_affine),
        "source": source,
    }
    return save_weights(_stem(Path(path)), network.weights(), metadata)


def load_state_policy(path: Path, task: str) -> StatePolicy:
    """Load an rrlfd state-policy checkpoint for ``task``.

    Args:
        path: ``NAME``, ``NAME.safetensors`` or ``NAME.json``.
        task: the task the policy will act in.

    Returns:
        The policy.

    Raises:
        MissingFileError: either file is missing.
        DataError: the files are not a state policy, are for another task, or do not fit the task's sizes.
    """
    path = Path(path)
    weights, meta = load_weights(_stem(path))
    missing = [key for key in _REQUIRED_KEYS if key not in meta]
    if missing or meta["format"] != STATE_POLICY_FORMAT:
        raise DataError(
            f"{path} is not an rrlfd state policy (format {meta.get('format')!r}, missing {missing}); "
            f"write one with `rrlfd.experts.state_policy.save_state_policy`."
        )
    if meta["version"] != STATE_POLICY_VERSION:
        raise DataError(
            f"{path} is state-policy version {meta['version']!r}; this rrlfd reads version "
            f"{STATE_POLICY_VERSION}; upgrade rrlfd."
        )
    spec = get_task(task)
    if meta["task"] != spec.name:
        raise DataError(
            f"{path} is a policy for task {meta['task']!r}, not {spec.name!r}; pass the right file."
        )
    check_sizes(meta["layer_sizes"], spec.name, meta["obs_key"], path)
    try:
        network = StateMLP(
            meta["layer_sizes"],
            meta["activations"],
            layer_norm_first=bool(meta["layer_norm_first"]),
            layer_norm_eps=meta.get("layer_norm_eps", _DEFAULT_LAYER_NORM_EPS),
            obs_mean=_optional_array(meta.get("obs_mean")),
            obs_std=_optional_array(meta.get("obs_std")),
            action_scale=_optional_array(meta.get("action_scale")),
            action_shift=_optional_array(meta.get("action_shift")),
        )
        network.load_state_dict({**weights, **_buffers(network)}, strict=True)
    except (ValueError, RuntimeError) as err:
        raise DataError(f"{path}: the weights do not match the described network ({err}).") from err
    return StatePolicy(network, obs_key=meta["obs_key"])


def check_sizes(layer_sizes: Sequence[int], task: str, obs_key: str, path: Path) -> None:
    """Refuse a network that does not map ``task``'s ``full_state`` to its actions (DataError)."""
    from rrlfd.envs.adroit.tasks import FULL_STATE_DIMS

    spec = get_task(task)
    if obs_key != rk.FULL_STATE or task not in FULL_STATE_DIMS:
        raise DataError(
            f"{path}: state policies read `{rk.FULL_STATE}` of an Adroit task; got obs_key {obs_key!r} for "
            f"task {task!r}."
        )
    want_in, want_out = FULL_STATE_DIMS[task], spec.action_dim
    if layer_sizes[0] != want_in or layer_sizes[-1] != want_out:
        raise DataError(
            f"{path}: the policy maps {layer_sizes[0]} inputs to {layer_sizes[-1]} actions, but {task} has a "
            f"{want_in}-d {rk.FULL_STATE} and {want_out}-d actions; is it a policy for another task?"
        )


def _stem(path: Path) -> Path:
    return path.with_suffix("") if path.suffix in CHECKPOINT_SUFFIXES else path


def _vector(values: np.ndarray | Tensor | None, size: int, default: float, name: str) -> Tensor:
    if values is None:
        return torch.full((size,), default, dtype=torch.float32)
    tensor = torch.as_tensor(np.asarray(values, dtype=np.float32))
    if tensor.shape != (size,):
        raise ValueError(f"`{name}` must have shape [{size}]; got {list(tensor.shape)}.")
    if not all(math.isfinite(v) for v in tensor.tolist()):
        raise ValueError(f"`{name}` must be finite.")
    return tensor


def _optional_array(values: Any) -> np.ndarray | None:
    return None if values is None else np.asarray(values, dtype=np.float32)


def _buffers(network: StateMLP) -> dict[str, Tensor]:
    return dict(network.named_buffers())


__all__ = [
    "CHECKPOINT_SUFFIXES",
    "DAPG_SUFFIXES",
    "STATE_POLICY_FORMAT",
    "STATE_POLICY_VERSION",
    "Activation",
    "StateMLP",
    "StatePolicy",
    "check_sizes",
    "load_state_policy",
    "save_state_policy",
]
