"""The trained BC policy: frozen network, normalizer and specs; its checkpoint format; the run loader.

``BCPolicy`` is what ``rrlfd eval --policy RUN`` runs (the ``Policy`` protocol: ``reset(env)``, ``act(obs)``)
and the base policy the residual learner builds on (``rrlfd.base_policy.BasePolicy``: ``base_outputs``,
``action_std``, ``feature_dim``; STYLE rule 20). It applies exactly the
training-time preprocessing without augmentation (docs/original.md §4.1, §4.4): the ``FrameStack`` frames [T,
S, S(, 3)] are fused early, centre-cropped with the training crop margin and scaled to [-1, 1]
(``preprocess_frames``, the same code as the validation samples); the proprioception keys of the checkpoint
(the run's ``inputs``: robot, none or robot + full state, ``bc_input_keys``) are normalized and concatenated
in that order with the training statistics. The network runs in eval mode (BatchNorm moving
statistics), in fp32 with channels_last (the fastest batch-1 mode here, benchmarks/bc_network_speed.md),
without gradients. The env action is the offset-0 prediction denormalized: the gripper command ±2
unnormalized, the continuous components n·σ + μ, then clipped to the env's action bounds.

Checkpoint format (``save_bc_checkpoint``; ``rrlfd.checkpoint.save_weights``): ``NAME.safetensors`` holds
``network.*`` (the ``BCNetwork`` state dict) and ``normalizer.*`` (the ``Normalizer`` buffers); ``NAME.json``
holds ``kind`` = ``"bc"``, ``bc_format`` (``BC_FORMAT_VERSION``), ``task``, ``network`` (the ``BCNetwork``
keyword arguments), ``observation`` (``ObservationSpec``), ``action`` (``ActionSpec``), ``norm_stats``
(``NormStats.to_dict``, exact), ``env`` (the ``make_env`` keyword arguments), and the training facts
(``config``, ``epoch``, ``val_loss``, ``data``). It loads without any training state.

Shapes: B batch, T stacked frames, S image size, D action dims, F feature dims, P proprioception dims.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from rrlfd.base_policy import BaseOutput
from rrlfd.bc.config import BC_INPUTS, bc_input_keys
from rrlfd.bc.network import BCNetwork
from rrlfd.checkpoint import load_weights, save_weights
from rrlfd.data import Normalizer, NormStats, channels_per_frame, preprocess_frames
from rrlfd.envs import get_task
from rrlfd.errors import DataError, MissingFileError
from rrlfd.runs import RunDir, read_json

BC_FORMAT_VERSION = 1
"""Version of the BC checkpoint metadata layout; a loader refuses newer ones."""
CHECKPOINT_KIND = "bc"
NETWORK_PREFIX = "network."
NORMALIZER_PREFIX = "normalizer."


@dataclass(frozen=True)
class ObservationSpec:
    """What the policy observes, exactly as in training.

    Args:
        image_key: ``depth`` or ``rgb``.
        image_size: S, the side of the env's frames.
        crop_margin: M; the network sees the centre (S − M)-pixel crop.
        num_frames: T, the stacked frames (``make_env(..., frame_stack=T)``).
        proprio_keys: the proprioception keys, in concatenation order.
        proprio_dims: the size of each key.
    """

    image_key: str
    image_size: int
    crop_margin: int
    num_frames: int
    proprio_keys: tuple[str, ...]
    proprio_dims: tuple[int, ...]

    @property
    def frame_shape(self) -> tuple[int, ...]:
        """The stacked frames of one observation: [T, S, S] (depth) or [T, S, S, 3] (RGB)."""
        rgb = (channels_per_frame(self.image_key),) if channels_per_frame(self.image_key) > 1 else ()
        return (self.num_frames, self.image_size, self.image_size, *rgb)

    @property
    def in_channels(self) -> int:
        """C of the network input: T · channels per frame."""
        return self.num_frames * channels_per_frame(self.image_key)

    @property
    def crop_size(self) -> int:
        """S − M, the side of the network input."""
        return self.image_size - self.crop_margin

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict."""
        return {
            "image_key": self.image_key,
            "image_size": self.image_size,
            "crop_margin": self.crop_margin,
            "num_frames": self.num_frames,
            "proprio_keys": list(self.proprio_keys),
            "proprio_dims": list(self.proprio_dims),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObservationSpec:
        """Rebuild from ``to_dict``'s output."""
        return cls(
            image_key=str(data["image_key"]),
            image_size=int(data["image_size"]),
            crop_margin=int(data["crop_margin"]),
            num_frames=int(data["num_frames"]),
            proprio_keys=tuple(str(k) for k in data["proprio_keys"]),
            proprio_dims=tuple(int(n) for n in data["proprio_dims"]),
        )


@dataclass(frozen=True)
class ActionSpec:
    """The env's action vector.

    Args:
        dim: D.
        gripper_index: the binary gripper command's index (±2, never normalized), or ``None``.
        low: [D] lower bounds of the env's action space.
        high: [D] upper bounds.
    """

    dim: int
    gripper_index: int | None
    low: tuple[float, ...]
    high: tuple[float, ...]

    @classmethod
    def from_space(cls, space: gym.spaces.Box, gripper_index: int | None) -> ActionSpec:
        """Describe a flat Box action space."""
        low = np.asarray(space.low, dtype=np.float64).reshape(-1)
        high = np.asarray(space.high, dtype=np.float64).reshape(-1)
        return cls(int(low.size), gripper_index, tuple(low.tolist()), tuple(high.tolist()))

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict."""
        return {
            "dim": self.dim,
            "gripper_index": self.gripper_index,
            "low": list(self.low),
            "high": list(self.high),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ActionSpec:
        """Rebuild from ``to_dict``'s output."""
        index = data["gripper_index"]
        return cls(
            dim=int(data["dim"]),
            gripper_index=None if index is None else int(index),
            low=tuple(float(v) for v in data["low"]),
            high=tuple(float(v) for v in data["high"]),
        )


class BCPolicy:
    """A trained BC policy of RRLfD (Alakuijala et al. 2021), frozen, in eval mode, fp32 channels_last.

    Args:
        network: the trained network (it is moved to ``device``, frozen and put in eval mode).
        stats: the training statistics (``normalizer`` applies them).
        observation: what the policy observes.
        action: the env's action vector.
        task: the task it was trained on.
        device: where to run.
        metadata: the checkpoint's JSON description (kept for reference).
    """

    stateless = True
    """One instance serves a batch of envs (``reset`` only checks the env's spaces)."""

    def __init__(
        self,
        network: BCNetwork,
        stats: NormStats,
        observation: ObservationSpec,
        action: ActionSpec,
        task: str,
        device: str | torch.device = "cpu",
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        self.device = torch.device(device)
        self.network = network.to(self.device, memory_format=torch.channels_last).eval().requires_grad_(False)
        self.stats = stats
        self.normalizer = Normalizer.from_stats(stats).to(self.device)
        self.observation = observation
        self.action = action
        self.task = task
        self.metadata = dict(metadata or {})
        self._low = torch.tensor(action.low, dtype=torch.float32, device=self.device)  # [D]
        self._high = torch.tensor(action.high, dtype=torch.float32, device=self.device)  # [D]
        self._has_proprio = bool(observation.proprio_keys)

    @property
    def feature_dim(self) -> int:
        """F, the size of ``BaseOutput.features``."""
        return self.network.feature_dim

    @property
    def action_std(self) -> Tensor:
        """[D] σ of each action dim (1 for the unnormalized gripper): residual·σ is the ``centered`` rule."""
        affine = self.normalizer.action
        return torch.where(affine.normalized, affine.std, torch.ones_like(affine.std))

    @property
    def action_mean(self) -> Tensor:
        """[D] μ of each action dim (0 for the raw gripper): a normalized action of 0 in env units."""
        affine = self.normalizer.action
        return torch.where(affine.normalized, affine.mean, torch.zeros_like(affine.mean)).cpu()

    def reset(self, env: gym.Env) -> None:
        """Check, at the start of an episode, that ``env`` gives the observations the policy was trained on.

        Raises:
            DataError: if the env's image or proprioception spaces differ from the checkpoint's.
        """
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict):
            raise DataError("the BC policy needs a Dict observation space; build the env with `make_env`.")
        obs = self.observation
        image = space.spaces.get(obs.image_key)
        if image is None or tuple(image.shape) != obs.frame_shape:
            got = None if image is None else list(image.shape)
            raise DataError(
                f"the env's `{obs.image_key}` observation is {got}, but the BC policy was trained on "
                f"{list(obs.frame_shape)} ({obs.image_size} px, {obs.num_frames} stacked frames); build the "
                f"env with image_size={obs.image_size} and frame_stack={obs.num_frames} (the run's run.json)."
            )
        for key, dim in zip(obs.proprio_keys, obs.proprio_dims, strict=True):
            box = space.spaces.get(key)
            if box is None or tuple(box.shape) != (dim,):
                got = None if box is None else list(box.shape)
                raise DataError(
                    f"the env's proprioception `{key}` is {got}, but the BC policy was trained on [{dim}]; "
                    f"evaluate it on task {self.task!r} with the run's env settings."
                )

    def _check_obs(self, obs: Mapping[str, Any]) -> tuple[dict[str, Tensor], bool]:
        """Return the observation as tensors with a batch axis, and whether it was unbatched."""
        spec = self.observation
        if spec.image_key not in obs:
            raise DataError(f"observation has no `{spec.image_key}` key; it has {sorted(obs)}.")
        frames = torch.as_tensor(np.asarray(obs[spec.image_key]))
        unbatched = frames.ndim == len(spec.frame_shape)
        if unbatched:
            frames = frames[None]
        if tuple(frames.shape[1:]) != spec.frame_shape:
            raise DataError(
                f"observation `{spec.image_key}` has shape {list(frames.shape)}, but the BC policy takes "
                f"[B, {', '.join(map(str, spec.frame_shape))}] ({spec.image_size} px, {spec.num_frames} "
                f"frames); evaluate it with image_size={spec.image_size} and frame_stack={spec.num_frames}."
            )
        out = {spec.image_key: frames.to(self.device)}
        for key, dim in zip(spec.proprio_keys, spec.proprio_dims, strict=True):
            if key not in obs:
                raise DataError(f"observation has no proprioception key `{key}`; it has {sorted(obs)}.")
            values = torch.as_tensor(np.asarray(obs[key]), dtype=torch.float32)
            values = values[None] if unbatched else values
            if tuple(values.shape) != (frames.shape[0], dim):
                raise DataError(
                    f"observation `{key}` has shape {list(values.shape)}; the BC policy takes "
                    f"[{frames.shape[0]}, {dim}]."
                )
            out[key] = values.to(self.device)
        return out, unbatched

    def preprocess(self, obs: Mapping[str, Any]) -> tuple[Tensor, Tensor | None]:
        """Turn an observation (or a batch) into the network's inputs, as the validation samples are made.

        Args:
            obs: ``FrameStack`` observation(s): frames uint8 [T, S, S(, 3)] or [B, T, S, S(, 3)], and each
                proprioception key [n] or [B, n].

        Returns:
            The image [B, T·C, S − M, S − M] in [-1, 1] and the normalized proprioception [B, P] (``None``
            for an image-only policy).

        Raises:
            DataError: if a key is missing or has the wrong shape.
        """
        tensors, _ = self._check_obs(obs)
        spec = self.observation
        image = preprocess_frames(tensors[spec.image_key], spec.image_key, spec.crop_margin)
        proprio = self.normalizer.normalize_proprio(tensors) if self._has_proprio else None
        return image, proprio

    def base_outputs(self, obs: Mapping[str, Any]) -> BaseOutput:
        """Run the frozen network on an observation or a batch of them (see ``preprocess``).

        Runs without gradients (``torch.no_grad``, not ``inference_mode``: its tensors could not be saved for
        the backward pass of a residual network that takes them as input).

        Returns:
            The normalized base action [B, D], the env action [B, D], the features [B, F] and the normalized
            proprioception [B, P] (``rrlfd.base_policy.BaseOutput``), float32 on the CPU whatever the policy's
            device, with a leading batch axis (B = 1 for a single observation).
        """
        with torch.no_grad():
            image, proprio = self.preprocess(obs)
            image = image.contiguous(memory_format=torch.channels_last)
            output = self.network(image, proprio)
            base_action = self.network.normalized_action(output)  # [B, D]
            env_action = self.normalizer.denormalize_action(base_action)  # [B, D], grip stays ±2
            env_action = torch.minimum(torch.maximum(env_action, self._low), self._high)
            if proprio is None:
                proprio = image.new_zeros((image.shape[0], 0))
            outputs = (base_action, env_action, output.features, proprio)
            return BaseOutput(*(t.detach().to("cpu", torch.float32) for t in outputs))

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Return the env action [D] (float32) for one ``FrameStack`` observation."""
        return self.base_outputs(obs).env_action[0].numpy().copy()

    def act_batch(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Return the env actions [B, D] (float32) for a batch of observations, in one network call."""
        return self.base_outputs(obs).env_action.numpy().copy()


def save_bc_checkpoint(
    stem: Path,
    network: BCNetwork,
    *,
    task: str,
    network_kwargs: Mapping[str, Any],
    observation: ObservationSpec,
    action: ActionSpec,
    stats: NormStats,
    env: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write a BC checkpoint (see the module docstring for the format).

    Args:
        stem: the path without suffix (``runs/NAME/checkpoints/best``).
        network: the network (its state is copied; its mode does not matter).
        task: the task.
        network_kwargs: the ``BCNetwork`` keyword arguments that rebuild ``network``.
        observation: the observation spec.
        action: the action spec.
        stats: the training statistics (stored exactly in the JSON, as float32 ``Normalizer`` buffers in the
            weights).
        env: the ``make_env`` keyword arguments the policy must be evaluated with.
        extra: training facts (config, epoch, validation loss, data).

    Returns:
        The ``.safetensors`` path.
    """
    tensors = {NETWORK_PREFIX + k: v for k, v in network.state_dict().items()}
    normalizer = Normalizer.from_stats(stats)
    tensors |= {NORMALIZER_PREFIX + k: v for k, v in normalizer.state_dict().items()}
    metadata = {
        "kind": CHECKPOINT_KIND,
        "bc_format": BC_FORMAT_VERSION,
        "task": task,
        "network": dict(network_kwargs),
        "observation": observation.to_dict(),
        "action": action.to_dict(),
        "norm_stats": stats.to_dict(),
        "env": dict(env),
        **dict(extra or {}),
    }
    return save_weights(stem, tensors, metadata)


def _split_state(state: Mapping[str, Tensor], prefix: str) -> dict[str, Tensor]:
    return {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}


def load_bc_checkpoint(
    stem: Path,
    device: str | torch.device = "cpu",
    *,
    task: str | None = None,
    image_size: int | None = None,
) -> BCPolicy:
    """Load a BC checkpoint written by ``save_bc_checkpoint``.

    Args:
        stem: the checkpoint path, with or without suffix.
        device: where to run the policy.
        task: if given, the task the policy must have been trained on.
        image_size: if given, the frame size of the env it will act in.

    Returns:
        The policy.

    Raises:
        MissingFileError: if a checkpoint file is missing.
        DataError: if the files are damaged or of a newer format, or the checkpoint does not match ``task``,
            ``image_size`` or the task registry's observation and action layout.
    """
    state, meta = load_weights(Path(stem), device="cpu")
    if meta.get("kind") != CHECKPOINT_KIND:
        raise DataError(f"checkpoint {stem} is of kind {meta.get('kind')!r}, not a BC policy ('bc').")
    version = meta.get("bc_format")
    if not isinstance(version, int) or version > BC_FORMAT_VERSION:
        raise DataError(
            f"checkpoint {stem} has bc_format {version!r}; this rrlfd reads up to {BC_FORMAT_VERSION}; "
            "upgrade rrlfd."
        )
    trained_task = str(meta["task"])
    observation = ObservationSpec.from_dict(meta["observation"])
    action = ActionSpec.from_dict(meta["action"])
    _check_matches(stem, trained_task, observation, action, task, image_size)
    network = BCNetwork(**meta["network"])
    stats = NormStats.from_dict(meta["norm_stats"])
    try:
        network.load_state_dict(_split_state(state, NETWORK_PREFIX))
        policy = BCPolicy(network, stats, observation, action, trained_task, device, meta)
        policy.normalizer.load_state_dict(_split_state(state, NORMALIZER_PREFIX))
    except RuntimeError as err:
        reason = str(err).splitlines()[0]
        raise DataError(
            f"checkpoint {stem}: the weights do not fit its network description ({reason})."
        ) from err
    return policy


def _check_matches(
    stem: Path,
    trained_task: str,
    observation: ObservationSpec,
    action: ActionSpec,
    task: str | None,
    image_size: int | None,
) -> None:
    if task is not None and get_task(task).name != trained_task:
        raise DataError(
            f"checkpoint {stem} was trained on task {trained_task!r}, not {task!r}; use a BC run of "
            f"{task!r} or switch to task {trained_task!r}."
        )
    spec = get_task(trained_task)
    known = [bc_input_keys(spec, inputs) for inputs in BC_INPUTS]
    if observation.image_key != spec.image_key or observation.proprio_keys not in known:
        choices = " or ".join(str(list(keys)) for keys in known)
        raise DataError(
            f"checkpoint {stem} observes {observation.image_key!r} and proprioception "
            f"{list(observation.proprio_keys)}, but task {trained_task!r} gives {spec.image_key!r} and "
            f"{choices}; retrain the policy on a current dataset."
        )
    if action.dim != spec.action_dim or action.gripper_index != spec.gripper_index:
        raise DataError(
            f"checkpoint {stem} acts with {action.dim} dims (gripper {action.gripper_index}), but task "
            f"{trained_task!r} has {spec.action_dim} (gripper {spec.gripper_index}); retrain the policy."
        )
    if image_size is not None and image_size != observation.image_size:
        raise DataError(
            f"checkpoint {stem} was trained on {observation.image_size} px frames, but the env renders "
            f"{image_size} px; evaluate with image_size={observation.image_size} or train on {image_size} px "
            "data."
        )


def load_bc_policy(
    run_dir: Path,
    device: str | torch.device = "cpu",
    checkpoint: str = "best",
    *,
    task: str | None = None,
    image_size: int | None = None,
) -> BCPolicy:
    """Load the policy of a ``rrlfd train-bc`` run (what ``rrlfd eval --policy RUN`` calls).

    Args:
        run_dir: the run directory.
        device: where to run the policy.
        checkpoint: ``best`` (the lowest validation loss, the default) or ``last``.
        task: if given, the task the policy must have been trained on.
        image_size: if given, the frame size of the env it will act in.

    Returns:
        The policy.

    Raises:
        MissingFileError: if the run or its checkpoint does not exist.
        DataError: if the checkpoint does not match the run's ``run.json``, ``task`` or ``image_size``.
    """
    run = RunDir(Path(run_dir))
    if not run.run_info.is_file():
        raise MissingFileError(
            f"no BC run at {run.path} (missing {run.run_info.name}); pass a `rrlfd train-bc` run directory."
        )
    info = read_json(run.run_info)
    policy = load_bc_checkpoint(run.checkpoint(checkpoint), device, task=task, image_size=image_size)
    if info.get("task") != policy.task:
        raise DataError(
            f"{run.run_info} names task {info.get('task')!r}, but {checkpoint} was trained on "
            f"{policy.task!r}; the run directory is inconsistent."
        )
    env_size = info.get("env", {}).get("image_size")
    if env_size is not None and int(env_size) != policy.observation.image_size:
        raise DataError(
            f"{run.run_info} builds the env at {env_size} px, but {checkpoint} was trained on "
            f"{policy.observation.image_size} px frames; the run directory is inconsistent."
        )
    return policy
