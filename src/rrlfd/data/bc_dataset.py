"""The BC training data: samples of stacked frames, proprioception, action targets and gripper labels.

A sample for step t (docs/original.md §4.1–4.2) holds, under the ``rrlfd.keys`` batch keys:

- ``BATCH_IMAGE`` float32 [T·C, h, w]: frames t − 2, t − 1, t of one viewpoint (a random one per sample in
  training when V > 1, view 0 otherwise), augmented and randomly cropped in training, centre-cropped
  otherwise (``rrlfd.data.augment``), scaled to [-1, 1];
- ``BATCH_PROPRIO`` float32 [P]: the non-image inputs of step t chosen by ``BCDataConfig.inputs``
  (``bc_input_keys``: the robot proprioception, nothing, or the robot proprioception and the full state),
  concatenated in that order, normalized; absent when there are none;
- ``BATCH_ACTION`` float32 [K, Dc]: the normalized actions at indices min(t + o, T − 1) for the K offsets,
  without the gripper column;
- ``BATCH_GRIP_LABEL`` int64 [K] (tasks with a gripper): 1 = close, 0 = open (``rrlfd.data.targets``);
- ``BATCH_RAW_ACTION`` float32 [D]: the recorded action of step t.

The decompressed uint8 frames are held in RAM (``DemoArrays``). DataLoader worker processes (forked) share
them copy-on-write. Reproducibility does not depend on the workers: ``SeededSampler`` runs in the main
process and yields ``(index, sample_seed)`` pairs, drawn from ``default_rng([seed, epoch])``; a sample's
viewpoint and augmentation come from ``default_rng(sample_seed)`` only. So a loader built with the same
seed yields the same batches with 0, 1 or 2 workers, and every epoch draws fresh augmentations.

Validation samples are centre-cropped, not augmented, unless ``augment_val`` (the original augments them too,
docs/original.md, pitfall 11, which makes the validation loss noisy).

Shapes: N timesteps, T stacked frames, C channels per frame, h = w crop size, K target offsets, D action dims
(Dc without the gripper), P proprioception dims, V viewpoints, S image size.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler, default_collate

from rrlfd import keys as rk
from rrlfd.data.augment import (
    MAX_ROTATION_DEG,
    MAX_TRANSLATION_FRACTION,
    Interpolation,
    augment_frames,
    center_crop,
    crop_margin,
    draw_augment_params,
    fuse_frames,
    scale_to_unit,
    stack_indices,
)
from rrlfd.data.hdf5 import DatasetReader, EpisodeData, open_dataset
from rrlfd.data.split import DataSplit, SplitBy, make_split
from rrlfd.data.stats import Normalizer, NormStats, compute_norm_stats
from rrlfd.data.targets import EARLY_CLOSING_STEPS, continuous_dims, gripper_labels, offset_indices
from rrlfd.envs import TaskSpec, get_task
from rrlfd.errors import ConfigError, DataError

_SEED_BOUND = 2**63 - 1

BCInputs = Literal["robot", "none", "full"]
BC_INPUTS: tuple[BCInputs, ...] = ("robot", "none", "full")
"""The settings of ``BCDataConfig.inputs`` (the paper's BC input ablations, Alakuijala et al. 2021)."""
DEFAULT_INPUTS: BCInputs = "robot"
"""The paper's BC inputs, and what a config or run written before ``inputs`` existed used."""


def check_inputs(inputs: str) -> None:
    """Raise ``ConfigError`` unless ``inputs`` is one of ``BC_INPUTS``."""
    if inputs not in BC_INPUTS:
        raise ConfigError(f"`inputs` must be one of {BC_INPUTS}; got {inputs!r}.")


def bc_input_keys(spec: TaskSpec, inputs: str = DEFAULT_INPUTS) -> tuple[str, ...]:
    """The non-image observation keys BC feeds its network, in concatenation order.

    Args:
        spec: the task.
        inputs: ``robot`` (the task's proprioception keys, the paper), ``none`` (images only) or ``full``
            (the proprioception keys followed by ``spec.full_state_keys``: object positions on UR5, the
            ``full_state`` vector on Adroit).

    Raises:
        ConfigError: for an unknown ``inputs``.
    """
    check_inputs(inputs)
    if inputs == "none":
        return ()
    if inputs == "full":
        return (*spec.proprio_keys, *spec.full_state_keys)
    return spec.proprio_keys


def _loaded_keys(spec: TaskSpec, inputs: str) -> tuple[str, ...]:
    """The keys ``DemoArrays`` loads: the inputs, plus ``grip_velocity`` for the gripper labels."""
    keys = bc_input_keys(spec, inputs)
    labels_from_state = spec.gripper_index is not None and rk.GRIP_VELOCITY in spec.proprio_keys
    return (*keys, rk.GRIP_VELOCITY) if labels_from_state and rk.GRIP_VELOCITY not in keys else keys


def _missing_inputs_error(
    source: str, spec: TaskSpec, inputs: str, missing: Sequence[str]
) -> ConfigError | DataError:
    """The error for demos without some input keys: a ConfigError for full-state keys, else a DataError."""
    if inputs == "full" and set(missing) <= set(spec.full_state_keys):
        return ConfigError(
            f"{source} has no full-state key {', '.join(f'`{k}`' for k in missing)}, which `inputs` 'full' "
            "needs; re-collect the demos with a current rrlfd or use `inputs` 'robot'."
        )
    return DataError(f"{source} has no observation key `{missing[0]}`.")


@dataclass(frozen=True)
class BCDataConfig:
    """How demonstrations become BC samples (defaults: the original's run.sh settings)."""

    # Frames and crop.
    num_frames: int = 3
    """T: frames stacked per sample (t − 2, t − 1, t), oldest first."""
    crop_margin: int | None = None
    """M in pixels (crop size S − M); default round(S·16/240): 16 at 240 px, 6 at 84 px, 4 at 64 px."""

    # Augmentation.
    augment: bool = True
    """Training samples: random rotation, translation and crop (else the centre crop)."""
    augment_val: bool = False
    """Validation samples: augment them too, as the original (noisy validation loss); else centre crop."""
    max_rotation_deg: float = MAX_ROTATION_DEG
    """Rotations are drawn from U(±this) degrees."""
    max_translation_fraction: float = MAX_TRANSLATION_FRACTION
    """Translations are drawn from round(U(±this·S)) pixels per axis."""
    interpolation: Interpolation = "nearest"
    """Resampling of the rotation (``nearest`` is PIL's default, as the original)."""
    random_view: bool = True
    """Training samples of multi-view datasets use a random viewpoint (else view 0)."""

    # Targets.
    target_offsets: tuple[int, ...] = (0, 10, 20, 30)
    """K offsets o of the action targets min(t + o, T − 1)."""
    grip_action_from_state: bool = True
    """Gripper labels from the observed `grip_velocity` of each step (lags the command), not the action."""
    early_closing: bool = True
    """Switch gripper labels 5 steps before the gripper value changes sign."""

    # Episodes and split.
    max_episodes: int | None = None
    """Use only the first this many episodes of the dataset."""
    val_size: float = 0.05
    """Validation share: a fraction (< 1) or a count (>= 1) of timesteps or episodes."""
    split_by: SplitBy = "timestep"
    """Draw validation timesteps (the original's `--noval_full_episodes`) or whole episodes."""
    split_seed: int | None = None
    """Seed of the split; none takes the last timesteps or episodes, as the original."""

    # Inputs.
    inputs: BCInputs = DEFAULT_INPUTS
    """Non-image inputs: `robot` proprioception (the paper), `none` (images only), `full` (+ full state)."""

    # Normalization.
    proprio_std_floor: float | None = None
    """Proprioception dimensions whose std is below this are only centred (std 1); none: the original."""

    def __post_init__(self) -> None:
        check_inputs(self.inputs)
        if self.num_frames < 1:
            raise ConfigError(f"`num_frames` must be at least 1; got {self.num_frames}.")
        if self.crop_margin is not None and self.crop_margin < 0:
            raise ConfigError(f"`crop_margin` must be non-negative; got {self.crop_margin}.")
        if self.max_rotation_deg < 0 or not 0 <= self.max_translation_fraction < 1:
            raise ConfigError(
                f"`max_rotation_deg` must be >= 0 and `max_translation_fraction` in [0, 1); got "
                f"{self.max_rotation_deg}, {self.max_translation_fraction}."
            )
        if not self.target_offsets or min(self.target_offsets) < 0:
            raise ConfigError(f"`target_offsets` must be non-empty and >= 0; got {self.target_offsets}.")
        if self.max_episodes is not None and self.max_episodes < 1:
            raise ConfigError(f"`max_episodes` must be at least 1; got {self.max_episodes}.")
        if self.val_size <= 0:
            raise ConfigError(f"`val_size` must be positive; got {self.val_size}.")
        if self.proprio_std_floor is not None and self.proprio_std_floor <= 0:
            raise ConfigError(f"`proprio_std_floor` must be positive or None; got {self.proprio_std_floor}.")


@dataclass(frozen=True)
class DemoArrays:
    """The episodes of a dataset concatenated in RAM: what the BC pipeline needs of them.

    Args:
        image_key: ``depth`` or ``rgb``.
        frames: uint8 [N, V, S, S] or [N, V, S, S, 3].
        proprio: key -> float32 [N, n] of the loaded keys: the inputs (``bc_input_keys``) in concatenation
            order, and ``grip_velocity`` for the gripper labels.
        actions: float32 [N, D] recorded actions.
        episode_lengths: T of each episode (they sum to N).
    """

    image_key: str
    frames: np.ndarray
    proprio: dict[str, np.ndarray]
    actions: np.ndarray
    episode_lengths: tuple[int, ...]

    @classmethod
    def from_episodes(
        cls, episodes: Sequence[EpisodeData], spec: TaskSpec, inputs: str = DEFAULT_INPUTS
    ) -> DemoArrays:
        """Concatenate in-memory episodes (frames [T, V, S, S(, 3)]) with the keys of ``inputs``."""
        if not episodes:
            raise DataError("no episodes to train on; collect or ingest demonstrations first.")
        keys = _loaded_keys(spec, inputs)
        for index, episode in enumerate(episodes):
            if spec.image_key not in episode.obs:
                raise DataError(f"episode {index} has no observation key `{spec.image_key}`.")
            missing = [key for key in keys if key not in episode.obs]
            if missing:
                raise _missing_inputs_error(f"episode {index}", spec, inputs, missing)
            frame_ndim = 4 if spec.image_key == rk.DEPTH else 5
            if episode.obs[spec.image_key].ndim != frame_ndim:
                shape = list(episode.obs[spec.image_key].shape)
                raise DataError(f"episode {index}: frames must be [T, V, S, S(, 3)]; got shape {shape}.")
        return cls(
            spec.image_key,
            np.concatenate([e.obs[spec.image_key] for e in episodes]),
            {k: np.concatenate([e.obs[k] for e in episodes]).astype(np.float32) for k in keys},
            np.concatenate([e.actions for e in episodes]).astype(np.float32),
            tuple(e.length for e in episodes),
        )

    @classmethod
    def from_reader(
        cls,
        reader: DatasetReader,
        spec: TaskSpec,
        max_episodes: int | None = None,
        inputs: str = DEFAULT_INPUTS,
    ) -> DemoArrays:
        """Load the first ``max_episodes`` episodes (all by default) of a dataset, one at a time.

        ``inputs`` (``BCDataConfig.inputs``) picks the keys loaded beside the frames (``bc_input_keys``).

        Raises:
            ConfigError: for ``inputs`` ``full`` on a dataset without the task's full-state keys.
            DataError: for a dataset of another task, without episodes, or without some other key.
        """
        if reader.info.task != spec.name:
            raise DataError(f"{reader.path} holds task {reader.info.task!r}, not {spec.name!r}.")
        count = len(reader) if max_episodes is None else min(max_episodes, len(reader))
        if count == 0:
            raise DataError(f"{reader.path} has no episodes; collect demonstrations into it first.")
        lengths = reader.episode_lengths[:count]
        proprio_keys = _loaded_keys(spec, inputs)
        missing = [key for key in proprio_keys if key not in reader.info.obs_keys]
        if missing:
            raise _missing_inputs_error(str(reader.path), spec, inputs, missing)
        keys = (spec.image_key, *proprio_keys)
        frames = proprio = actions = None
        start = 0
        for index in range(count):
            episode = reader.episode(index, keys)
            if frames is None:  # preallocate, so RAM peaks at the dataset plus one episode
                total = sum(lengths)
                frames = np.empty((total, *episode.obs[spec.image_key].shape[1:]), dtype=np.uint8)
                proprio = {k: np.empty((total, episode.obs[k].shape[1]), np.float32) for k in proprio_keys}
                actions = np.empty((total, episode.actions.shape[1]), dtype=np.float32)
            assert proprio is not None and actions is not None
            stop = start + episode.length
            frames[start:stop] = episode.obs[spec.image_key]
            for key in proprio_keys:
                proprio[key][start:stop] = episode.obs[key]
            actions[start:stop] = episode.actions
            start = stop
        assert frames is not None and proprio is not None and actions is not None
        return cls(spec.image_key, frames, proprio, actions, tuple(lengths))

    @property
    def num_views(self) -> int:
        """V."""
        return int(self.frames.shape[1])

    @property
    def image_size(self) -> int:
        """S."""
        return int(self.frames.shape[2])


def _input_arrays(arrays: DemoArrays, spec: TaskSpec, inputs: str) -> dict[str, np.ndarray]:
    """The [N, n] arrays of the ``inputs`` keys, in concatenation order."""
    keys = bc_input_keys(spec, inputs)
    missing = [key for key in keys if key not in arrays.proprio]
    if missing:
        raise DataError(
            f"the loaded demos lack `{missing[0]}` of `inputs` {inputs!r}; load them with "
            f"`DemoArrays.from_reader(..., inputs={inputs!r})`."
        )
    return {key: arrays.proprio[key] for key in keys}


def compute_bc_stats(
    arrays: DemoArrays,
    spec: TaskSpec,
    data_split: DataSplit,
    proprio_std_floor: float | None = None,
    inputs: str = DEFAULT_INPUTS,
) -> NormStats:
    """Compute the normalization statistics of the training timesteps of ``data_split``.

    ``proprio_std_floor`` is ``BCDataConfig.proprio_std_floor`` (see ``compute_norm_stats``); ``inputs``
    (``BCDataConfig.inputs``) picks the proprioception keys the statistics cover (``bc_input_keys``).
    """
    data_split.check_matches(arrays.episode_lengths, "the dataset")
    rows = data_split.indices("train")
    proprio = {key: values[rows] for key, values in _input_arrays(arrays, spec, inputs).items()}
    return compute_norm_stats(
        arrays.actions[rows], proprio, spec.gripper_index, proprio_std_floor=proprio_std_floor
    )


@contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run the body with one torch intra-op thread, as in a DataLoader worker.

    Loading in the main process too: on one sample's ~10⁵ elements, an OpenMP team costs far more than it
    saves (30 vs 420 samples/s for 84 px RGB on the 2 busy cores of this machine).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _collate(samples: list[dict[str, Tensor]]) -> dict[str, Tensor]:
    """Stack samples into a batch with one intra-op thread (50 ms less per batch of 64 RGB samples)."""
    with _one_torch_thread():
        return default_collate(samples)


def _as_arrays(
    source: DatasetReader | Sequence[EpisodeData] | DemoArrays,
    spec: TaskSpec,
    max_episodes: int | None,
    inputs: str,
) -> DemoArrays:
    if isinstance(source, DemoArrays):
        return source
    if isinstance(source, DatasetReader):
        return DemoArrays.from_reader(source, spec, max_episodes, inputs)
    episodes = list(source)
    return DemoArrays.from_episodes(
        episodes if max_episodes is None else episodes[:max_episodes], spec, inputs
    )


class BCDataset(Dataset[dict[str, Tensor]]):
    """BC samples of the training or validation part of a dataset (see the module docstring).

    Index it with ``(index, sample_seed)`` pairs (``SeededSampler``) for fresh augmentation each epoch; a
    plain ``dataset[i]`` uses ``sample_seed = i`` (the same draw every time).

    Args:
        source: a reader, in-memory episodes, or ``DemoArrays`` (share one between train and val datasets
            to hold the frames once).
        task_spec: the task (image and proprioception keys, gripper index); ``cfg.inputs`` picks the keys.
        cfg: the data options.
        split: ``"train"`` or ``"val"``.
        stats: the normalization statistics (default: computed from the training part).
        data_split: the train/validation split (default: ``make_split`` with ``cfg``'s settings).
    """

    def __init__(
        self,
        source: DatasetReader | Sequence[EpisodeData] | DemoArrays,
        task_spec: TaskSpec,
        cfg: BCDataConfig,
        split: Literal["train", "val"] = "train",
        stats: NormStats | None = None,
        data_split: DataSplit | None = None,
    ) -> None:
        if split not in ("train", "val"):
            raise ValueError(f"`split` must be 'train' or 'val'; got {split!r}.")
        arrays = _as_arrays(source, task_spec, cfg.max_episodes, cfg.inputs)
        if data_split is None:
            data_split = make_split(
                arrays.episode_lengths, val_size=cfg.val_size, by=cfg.split_by, seed=cfg.split_seed
            )
        data_split.check_matches(arrays.episode_lengths, "the dataset")
        self.arrays, self.spec, self.cfg, self.split, self.data_split = (
            arrays,
            task_spec,
            cfg,
            split,
            data_split,
        )
        if stats is None:
            stats = compute_bc_stats(arrays, task_spec, data_split, cfg.proprio_std_floor, cfg.inputs)
        self.stats = stats
        self.margin = crop_margin(arrays.image_size, cfg.crop_margin)
        self.indices = data_split.indices(split)
        self._augment = cfg.augment if split == "train" else cfg.augment_val
        self._stack = stack_indices(arrays.episode_lengths, cfg.num_frames)  # [N, T]
        self._precompute_targets(Normalizer.from_stats(self.stats))

    def _precompute_targets(self, normalizer: Normalizer) -> None:
        """Normalize proprioception and action targets, and make the gripper labels, for every timestep."""
        arrays, spec, cfg = self.arrays, self.spec, self.cfg
        with torch.no_grad(), _one_torch_thread():
            inputs = _input_arrays(arrays, spec, cfg.inputs)
            proprio = {key: torch.from_numpy(values) for key, values in inputs.items()}
            self._proprio = normalizer.normalize_proprio(proprio).numpy() if proprio else None  # [N, P]
            actions = normalizer.normalize_action(torch.from_numpy(arrays.actions)).numpy()  # [N, D]
        starts = np.concatenate([[0], np.cumsum(arrays.episode_lengths)[:-1]]).astype(np.int64)
        targets = np.concatenate(
            [
                s + offset_indices(t, cfg.target_offsets)
                for s, t in zip(starts, arrays.episode_lengths, strict=True)
            ]
        )  # [N, K] global indices
        keep = continuous_dims(arrays.actions.shape[1], spec.gripper_index)
        self._targets = np.ascontiguousarray(actions[targets][:, :, keep])  # [N, K, Dc]
        self._labels = None
        if spec.gripper_index is not None:
            if cfg.grip_action_from_state:
                if rk.GRIP_VELOCITY not in arrays.proprio:
                    raise DataError("`grip_action_from_state` needs the `grip_velocity` observation key.")
                grip = arrays.proprio[rk.GRIP_VELOCITY][:, 0]
            else:
                grip = arrays.actions[:, spec.gripper_index]
            steps = EARLY_CLOSING_STEPS if cfg.early_closing else None
            self._labels = np.concatenate(
                [
                    gripper_labels(grip[s : s + t], cfg.target_offsets, early_closing_steps=steps)
                    for s, t in zip(starts, arrays.episode_lengths, strict=True)
                ]
            )  # [N, K]

    @property
    def crop_size(self) -> int:
        """H = w, the side of the cropped frames."""
        return self.arrays.image_size - self.margin

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Tensor]:
        position, sample_seed = (key, key) if isinstance(key, (int, np.integer)) else key
        with _one_torch_thread():
            return self._sample(int(position), int(sample_seed))

    def _sample(self, position: int, sample_seed: int) -> dict[str, Tensor]:
        step = int(self.indices[position])
        rng = np.random.default_rng(sample_seed)
        view = 0
        if self.split == "train" and self.cfg.random_view and self.arrays.num_views > 1:
            view = int(rng.integers(self.arrays.num_views))
        frames = torch.from_numpy(self.arrays.frames[self._stack[step], view])  # [T, S, S(, 3)]
        images = fuse_frames(frames[None], self.arrays.image_key)  # [1, T·C, S, S]
        if self._augment:
            params = draw_augment_params(
                rng,
                1,
                self.arrays.image_size,
                self.margin,
                max_rotation_deg=self.cfg.max_rotation_deg,
                max_translation_fraction=self.cfg.max_translation_fraction,
            )
            images = augment_frames(images, params, self.margin, self.cfg.interpolation)
        else:
            images = center_crop(images, self.margin)
        sample = {
            rk.BATCH_IMAGE: scale_to_unit(images[0]),
            rk.BATCH_ACTION: torch.from_numpy(self._targets[step]),
            rk.BATCH_RAW_ACTION: torch.from_numpy(self.arrays.actions[step]),
        }
        if self._proprio is not None:
            sample[rk.BATCH_PROPRIO] = torch.from_numpy(self._proprio[step])
        if self._labels is not None:
            sample[rk.BATCH_GRIP_LABEL] = torch.from_numpy(self._labels[step])
        return sample


class SeededSampler(Sampler[tuple[int, int]]):
    """Yield ``(index, sample_seed)`` for every sample, from ``default_rng([seed, epoch])``.

    Each iteration is the next epoch: a new order (if ``shuffle``) and new sample seeds, the same for the
    same ``seed`` whatever the number of DataLoader workers.

    Args:
        num_samples: the dataset's length.
        seed: the run's seed.
        shuffle: visit the samples in a random order (else in order).
    """

    def __init__(self, num_samples: int, seed: int, shuffle: bool = True) -> None:
        self.num_samples, self.seed, self.shuffle = num_samples, seed, shuffle
        self.epoch = 0

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[tuple[int, int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        self.epoch += 1
        order = rng.permutation(self.num_samples) if self.shuffle else np.arange(self.num_samples)
        seeds = rng.integers(0, _SEED_BOUND, size=self.num_samples)
        return iter(zip(order.tolist(), seeds.tolist(), strict=True))


def make_bc_dataloaders(
    path: Path | str,
    task: str,
    cfg: BCDataConfig,
    batch_size: int,
    num_workers: int = 0,
    seed: int = 0,
    *,
    image_size: int | None = None,
    data_split: DataSplit | None = None,
) -> tuple[DataLoader, DataLoader, NormStats, DataSplit]:
    """Load a dataset into RAM and build the training and validation loaders.

    The training loader shuffles, augments (``cfg.augment``) and drops the last incomplete batch (a tiny
    final batch would dominate BatchNorm's running statistics, which follow the latest batches with the
    original's momentum). The validation loader runs in the main process, in order, without augmentation
    (unless ``cfg.augment_val``). Both are reproducible from ``seed``.

    Args:
        path: the HDF5 dataset.
        task: the task it must hold.
        cfg: the data options.
        batch_size: samples per batch.
        num_workers: DataLoader worker processes of the training loader (0: load in the main process).
        seed: seed of the sample order and augmentations.
        image_size: if given, the frame size the dataset must have.
        data_split: a saved split to reuse (default: a new one from ``cfg``).

    Returns:
        ``(train_loader, val_loader, stats, split)``; save ``stats.to_dict()`` and ``split.to_dict()`` with
        the run, so that a later stage rebuilds the same split and statistics.

    Raises:
        MissingFileError, DataError: for a missing, damaged or mismatched dataset.
        ConfigError: for ``cfg.inputs`` ``full`` on a dataset without the task's full-state keys.
    """
    if batch_size < 1 or num_workers < 0:
        raise ConfigError(
            f"`batch_size` must be >= 1 and `num_workers` >= 0; got {batch_size}, {num_workers}."
        )
    spec = get_task(task)
    with open_dataset(path, task=task, image_size=image_size) as reader:
        arrays = DemoArrays.from_reader(reader, spec, cfg.max_episodes, cfg.inputs)
    if data_split is None:
        data_split = make_split(
            arrays.episode_lengths, val_size=cfg.val_size, by=cfg.split_by, seed=cfg.split_seed
        )
    data_split.check_matches(arrays.episode_lengths, str(path))
    stats = compute_bc_stats(arrays, spec, data_split, cfg.proprio_std_floor, cfg.inputs)
    train = BCDataset(arrays, spec, cfg, "train", stats, data_split)
    val = BCDataset(arrays, spec, cfg, "val", stats, data_split)
    train_loader = DataLoader(
        train,
        batch_size=batch_size,
        sampler=SeededSampler(len(train), seed, shuffle=True),
        num_workers=num_workers,
        collate_fn=_collate,
        drop_last=len(train) > batch_size,
        persistent_workers=num_workers > 0,
        generator=torch.Generator().manual_seed(seed),  # not the global RNG: the loader leaves it untouched
    )
    val_loader = DataLoader(
        val,
        batch_size=batch_size,
        sampler=SeededSampler(len(val), seed, shuffle=False),
        collate_fn=_collate,
        generator=torch.Generator().manual_seed(seed),
    )
    return train_loader, val_loader, stats, data_split
