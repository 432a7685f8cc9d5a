"""The train/validation split of a dataset, by timestep or by episode, reproducible and serializable.

As the original's ``create_split``: ``val_size`` < 1 is a fraction of the timesteps (or episodes), rounded,
at least 1; ``val_size`` >= 1 is a count. Without a seed the validation set is the tail: with
``by="timestep"`` the last 5 % of all timesteps (the end of the final demo or demos, docs/original.md,
pitfall 10), with ``by="episode"`` the last episodes. With a seed the validation items are drawn at random
(NumPy's ``default_rng(seed)``), the same for the same seed. ``DataSplit.to_dict`` stores the validation
indices themselves, so a later stage (residual training) rebuilds the same split, and so the same statistics,
bit for bit without depending on the random generator.

Shapes: N timesteps of all episodes concatenated in dataset order, E episodes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from rrlfd.errors import ConfigError, DataError

SplitBy = Literal["timestep", "episode"]


@dataclass(frozen=True)
class DataSplit:
    """Which timesteps of a dataset are for validation.

    Args:
        episode_lengths: T of each episode the split was made for, in dataset order.
        val_indices: sorted global indices (into the N concatenated timesteps) of the validation timesteps.
        by: whether whole episodes or single timesteps were drawn.
        val_size: the fraction or count it was made with.
        seed: the split seed (``None``: the tail, as the original).
    """

    episode_lengths: tuple[int, ...]
    val_indices: tuple[int, ...]
    by: SplitBy
    val_size: float
    seed: int | None

    def __post_init__(self) -> None:
        indices = np.asarray(self.val_indices, dtype=np.int64)
        if indices.size and (
            np.any(np.diff(indices) <= 0) or indices[0] < 0 or indices[-1] >= self.num_samples
        ):
            raise DataError(
                f"split: validation indices must be sorted, unique and below {self.num_samples}; rebuild the "
                "split from its dataset."
            )

    @property
    def num_samples(self) -> int:
        """N, the number of timesteps."""
        return int(sum(self.episode_lengths))

    @property
    def val_mask(self) -> np.ndarray:
        """[N] bool, True for validation timesteps."""
        mask = np.zeros(self.num_samples, dtype=bool)
        mask[list(self.val_indices)] = True
        return mask

    def indices(self, part: Literal["train", "val"]) -> np.ndarray:
        """[n] int64 sorted global indices of the ``part`` timesteps."""
        if part not in ("train", "val"):
            raise ValueError(f"`part` must be 'train' or 'val'; got {part!r}.")
        mask = self.val_mask if part == "val" else ~self.val_mask
        return np.flatnonzero(mask)

    def check_matches(self, episode_lengths: Sequence[int], source: str) -> None:
        """Raise ``DataError`` unless the split was made for episodes of exactly these lengths."""
        lengths = tuple(int(t) for t in episode_lengths)
        if lengths != self.episode_lengths:
            raise DataError(
                f"the saved split was made for {len(self.episode_lengths)} episodes ({self.num_samples} "
                f"steps), but {source} has {len(lengths)} ({sum(lengths)} steps); use the dataset (and "
                "episode limit) the split was made from."
            )

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict; ``from_dict`` rebuilds the identical split."""
        return {
            "by": self.by,
            "val_size": self.val_size,
            "seed": self.seed,
            "episode_lengths": list(self.episode_lengths),
            "val_indices": list(self.val_indices),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DataSplit:
        """Rebuild a split from ``to_dict``'s output."""
        seed = data["seed"]
        return cls(
            episode_lengths=tuple(int(t) for t in data["episode_lengths"]),
            val_indices=tuple(int(i) for i in data["val_indices"]),
            by=data["by"],
            val_size=float(data["val_size"]),
            seed=None if seed is None else int(seed),
        )


def _num_val(val_size: float, total: int, what: str) -> int:
    if val_size <= 0:
        raise ConfigError(f"`val_size` must be positive (a fraction below 1 or a count); got {val_size}.")
    count = max(1, round(val_size * total)) if val_size < 1 else int(val_size)
    if count >= total:
        raise ConfigError(
            f"`val_size` {val_size} leaves no training {what}s out of {total}; use a smaller fraction or "
            "count, or more demonstrations."
        )
    return count


def make_split(
    episode_lengths: Sequence[int],
    *,
    val_size: float = 0.05,
    by: SplitBy = "timestep",
    seed: int | None = None,
) -> DataSplit:
    """Split the timesteps of episodes of the given lengths into training and validation.

    Args:
        episode_lengths: T of each episode, in dataset order.
        val_size: fraction (< 1) or count (>= 1) of timesteps (``by="timestep"``) or episodes for validation.
        by: ``"timestep"`` draws single timesteps (the original's ``--noval_full_episodes``), ``"episode"``
            whole episodes.
        seed: ``None`` takes the tail (the original's default); an int draws at random with that seed.

    Returns:
        The split.

    Raises:
        ConfigError: if ``val_size`` leaves no training data.
    """
    lengths = tuple(int(t) for t in episode_lengths)
    if by not in ("timestep", "episode"):
        raise ConfigError(f"`by` must be 'timestep' or 'episode'; got {by!r}.")
    rng = None if seed is None else np.random.default_rng(seed)
    if by == "timestep":
        total = sum(lengths)
        count = _num_val(val_size, total, by)
        chosen = np.arange(total - count, total) if rng is None else rng.choice(total, count, replace=False)
        val = np.sort(chosen)
    else:
        count = _num_val(val_size, len(lengths), by)
        episodes = np.arange(len(lengths) - count, len(lengths))
        if rng is not None:
            episodes = np.sort(rng.choice(len(lengths), count, replace=False))
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        val = np.concatenate([np.arange(starts[e], starts[e] + lengths[e]) for e in episodes])
    return DataSplit(lengths, tuple(int(i) for i in val), by, float(val_size), seed)
