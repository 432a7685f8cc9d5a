"""Uniform FIFO replay buffers of flat n-step transitions (the adders that make them: ``rrlfd.rl.adders``).

Shapes: B batch, F observation features, D action dims, P pixel columns of an observation (``pixel_slice``).

Transitions are (o_tm1, a_tm1, r_t, discount_t, o_t); ``discount_t`` is the full bootstrap factor
(``rrlfd.rl.adders``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from rrlfd.errors import DataError, MissingFileError
from rrlfd.rl.adders import TRANSITION_KEYS as _ARRAY_KEYS
from rrlfd.utils import atomic_write, check_shape

_STATE_VERSION = 1  # the format of a buffer without pixels
_PIXEL_STATE_VERSION = 2  # with ``pixel_slice``: adds the uint8 pixel arrays and the slice
_PIXEL_KEYS = ("o_tm1_pixels", "o_t_pixels")
_MAX_PIXEL = 255


class Transition(NamedTuple):
    """A batch of n-step transitions, as torch tensors."""

    o_tm1: Tensor
    """[B, F] observation the action was taken from."""
    a_tm1: Tensor
    """[B, D] action taken (as sampled, unclipped)."""
    r_t: Tensor
    """[B] n-step return Σ_k γ^k r_{t+k}."""
    discount_t: Tensor
    """[B] full bootstrap discount γ^m·Π d: 0 after a termination, γ^m after a truncation or m full steps."""
    o_t: Tensor
    """[B, F] observation m steps later (bootstrap state)."""


def checked_batch(batch: Transition, device: torch.device, obs_dim: int, action_dim: int) -> Transition:
    """``batch`` on ``device``, its shapes checked against F = ``obs_dim`` and D = ``action_dim``."""
    batch = Transition(*(x.to(device, non_blocking=True) for x in batch))
    batch_size = batch.o_tm1.shape[0]
    check_shape(batch.o_tm1, (batch_size, obs_dim), "batch o_tm1")
    check_shape(batch.a_tm1, (batch_size, action_dim), "batch a_tm1")
    check_shape(batch.r_t, (batch_size,), "batch r_t")
    check_shape(batch.discount_t, (batch_size,), "batch discount_t")
    check_shape(batch.o_t, (batch_size, obs_dim), "batch o_t")
    return batch


def _checked_pixel_slice(pixel_slice: tuple[int, int] | None, obs_dim: int) -> tuple[int, int] | None:
    """``pixel_slice`` as a tuple of two ints, checked against F = ``obs_dim`` (``None`` stays ``None``)."""
    if pixel_slice is None:
        return None
    values = tuple(pixel_slice)
    ints = all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in values)
    if len(values) != 2 or not ints or not 0 <= values[0] < values[1] <= obs_dim:
        raise ValueError(
            f"pixel_slice must be (a, b) with integers 0 <= a < b <= obs_dim ({obs_dim}), the observation "
            f"columns [a, b) that hold pixels; got {pixel_slice!r}."
        )
    return int(values[0]), int(values[1])


def replay_nbytes(
    obs_dim: int, action_dim: int, capacity: int, pixel_slice: tuple[int, int] | None = None
) -> int:
    """Bytes a full ``ReplayBuffer`` of these sizes takes in its arrays.

    With P = b − a pixel columns (P = 0 without ``pixel_slice``) it is capacity × (4·(2(F − P) + D + 2) + 2P):
    float32 o_tm1, o_t [F − P], a_tm1 [D], r_t, discount_t, and uint8 o_tm1_pixels, o_t_pixels [P].

    Args:
        obs_dim: F.
        action_dim: D.
        capacity: the number of transitions.
        pixel_slice: the observation columns [a, b) stored as uint8, or ``None``.

    Raises:
        ValueError: if ``pixel_slice`` is not 0 <= a < b <= F.
    """
    checked = _checked_pixel_slice(pixel_slice, obs_dim)
    num_pixels = 0 if checked is None else checked[1] - checked[0]
    float_bytes = np.dtype(np.float32).itemsize * (2 * (obs_dim - num_pixels) + action_dim + 2)
    return capacity * (float_bytes + np.dtype(np.uint8).itemsize * 2 * num_pixels)


class ReplayBuffer:
    """Uniform-sampling FIFO replay of flat float32 transitions, in preallocated NumPy arrays.

    Memory is capacity × (4·(2(F − P) + D + 2) + 2P) bytes, P = b − a the pixel columns of ``pixel_slice``
    (P = 0 without it: capacity × (2F + D + 2) × 4); see ``replay_nbytes`` and ``nbytes``. NumPy allocates
    pages only when they are written. Sampling draws indices with replacement from the buffer's own
    generator, like Reverb's uniform sampler.

    With ``pixel_slice=(a, b)``, columns [a, b) of every observation are pixel values (integers in 0..255
    carried as float32). They are kept as uint8 in ``o_tm1_pixels`` and ``o_t_pixels``, 4× less memory, and
    ``o_tm1``/``o_t`` keep the other columns, in order; ``sample`` puts the pixels back in their columns, so
    it returns exactly what was added.

    Args:
        obs_dim: F.
        action_dim: D.
        capacity: maximum number of transitions; the oldest is overwritten first.
        seed: seed of the sampling generator.
        pixel_slice: the observation columns [a, b) that hold pixels, or ``None`` (all float32).

    Raises:
        ValueError: if a size is not positive or ``pixel_slice`` is not 0 <= a < b <= F.
    """

    o_tm1: np.ndarray
    """float32 [capacity, F − P] (the columns outside ``pixel_slice``; [capacity, F] without it)."""
    a_tm1: np.ndarray
    """float32 [capacity, D]."""
    r_t: np.ndarray
    """float32 [capacity]."""
    discount_t: np.ndarray
    """float32 [capacity]."""
    o_t: np.ndarray
    """float32 [capacity, F − P]."""
    o_tm1_pixels: np.ndarray | None
    """uint8 [capacity, P], the ``pixel_slice`` columns of o_tm1 (``None`` without a ``pixel_slice``)."""
    o_t_pixels: np.ndarray | None
    """uint8 [capacity, P], the ``pixel_slice`` columns of o_t."""
    pixel_slice: tuple[int, int] | None
    """(a, b): observation columns [a, b) stored as uint8, or ``None``."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        capacity: int = 1_000_000,
        seed: int = 0,
        pixel_slice: tuple[int, int] | None = None,
    ) -> None:
        if capacity < 1 or obs_dim < 1 or action_dim < 1:
            raise ValueError(
                f"replay needs positive sizes, got capacity={capacity}, obs_dim={obs_dim}, "
                f"action_dim={action_dim}."
            )
        self.obs_dim, self.action_dim, self.capacity = obs_dim, action_dim, capacity
        self.pixel_slice = _checked_pixel_slice(pixel_slice, obs_dim)
        num_pixels = 0 if self.pixel_slice is None else self.pixel_slice[1] - self.pixel_slice[0]
        self.o_tm1 = np.zeros((capacity, obs_dim - num_pixels), np.float32)
        self.a_tm1 = np.zeros((capacity, action_dim), np.float32)
        self.r_t = np.zeros(capacity, np.float32)
        self.discount_t = np.zeros(capacity, np.float32)
        self.o_t = np.zeros((capacity, obs_dim - num_pixels), np.float32)
        self.o_tm1_pixels = self.o_t_pixels = None
        if num_pixels:
            self.o_tm1_pixels = np.zeros((capacity, num_pixels), np.uint8)
            self.o_t_pixels = np.zeros((capacity, num_pixels), np.uint8)
        self._next = 0
        self._size = 0
        self._num_added = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        """Number of transitions held."""
        return self._size

    @property
    def num_added(self) -> int:
        """Transitions added since creation (overwritten ones included)."""
        return self._num_added

    @property
    def nbytes(self) -> int:
        """Bytes the arrays take, ``replay_nbytes`` of this buffer's sizes (pages are allocated on write)."""
        return sum(getattr(self, k).nbytes for k in self._stored_keys())

    def _stored_keys(self) -> tuple[str, ...]:
        return _ARRAY_KEYS if self.pixel_slice is None else _ARRAY_KEYS + _PIXEL_KEYS

    def _check_pixels(self, obs: np.ndarray, name: str) -> None:
        """Raise ``DataError`` unless the ``pixel_slice`` columns of ``obs`` [..., F] are in 0..255, whole."""
        if self.pixel_slice is None:
            return
        pixels = np.asarray(obs)[..., self.pixel_slice[0] : self.pixel_slice[1]]
        if pixels.size == 0:
            return
        low, high = pixels.min(), pixels.max()
        if not (low >= 0 and high <= _MAX_PIXEL and np.array_equal(pixels, np.round(pixels))):
            raise DataError(
                f"replay {name} columns {list(self.pixel_slice)} (pixel_slice) must hold integers in "
                f"0..{_MAX_PIXEL}, got values in [{low:g}, {high:g}] or fractions; pass raw pixel values, "
                "not normalised ones, or build the replay without `pixel_slice`."
            )

    def _write_obs(self, key: str, index: int | np.ndarray, obs: np.ndarray) -> None:
        """Write ``obs`` ([F] at slot ``index``, or [M, F] at slots [M]) into ``key`` and its pixel array."""
        target = getattr(self, key)
        if self.pixel_slice is None:
            target[index] = obs
            return
        a, b = self.pixel_slice
        target[index, :a] = obs[..., :a]
        target[index, a:] = obs[..., b:]
        getattr(self, f"{key}_pixels")[index] = obs[..., a:b]  # exact: checked to be integers in 0..255

    def _read_obs(self, key: str, idx: np.ndarray) -> np.ndarray:
        """Rows ``idx`` [B] of observation ``key`` as float32 [B, F], pixels put back in their columns."""
        floats = getattr(self, key)[idx]  # [B, F - P]
        if self.pixel_slice is None:
            return floats
        a, b = self.pixel_slice
        obs = np.empty((len(idx), self.obs_dim), np.float32)  # [B, F]
        obs[:, :a] = floats[:, :a]
        obs[:, a:b] = np.take(getattr(self, f"{key}_pixels"), idx, axis=0)  # uint8 rows gathered, cast once
        obs[:, b:] = floats[:, a:]
        return obs

    def add(
        self, o_tm1: np.ndarray, a_tm1: np.ndarray, r_t: float, discount_t: float, o_t: np.ndarray
    ) -> None:
        """Store one transition, overwriting the oldest when full.

        Args:
            o_tm1: [F] observation.
            a_tm1: [D] action.
            r_t: n-step return.
            discount_t: full bootstrap discount.
            o_t: [F] bootstrap observation.

        Raises:
            ValueError: if a shape does not match the buffer's.
            DataError: if the ``pixel_slice`` columns are not integers in 0..255 (nothing is stored).
        """
        check_shape(o_tm1, (self.obs_dim,), "replay o_tm1")
        check_shape(a_tm1, (self.action_dim,), "replay a_tm1")
        check_shape(o_t, (self.obs_dim,), "replay o_t")
        self._check_pixels(o_tm1, "o_tm1")
        self._check_pixels(o_t, "o_t")
        i = self._next
        self._write_obs("o_tm1", i, np.asarray(o_tm1))
        self._write_obs("o_t", i, np.asarray(o_t))
        self.a_tm1[i], self.r_t[i], self.discount_t[i] = a_tm1, r_t, discount_t
        self._next = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self._num_added += 1

    def add_batch(self, batch: dict[str, np.ndarray]) -> None:
        """Store M transitions in order (``TransitionBuffer.drain``'s arrays), as M calls of ``add`` would.

        Raises:
            ValueError: if a shape does not match the buffer's.
            DataError: if the ``pixel_slice`` columns are not integers in 0..255 (nothing is stored).
        """
        count = len(batch["r_t"])
        check_shape(batch["o_tm1"], (count, self.obs_dim), "replay o_tm1")
        check_shape(batch["a_tm1"], (count, self.action_dim), "replay a_tm1")
        check_shape(batch["o_t"], (count, self.obs_dim), "replay o_t")
        self._check_pixels(batch["o_tm1"], "o_tm1")
        self._check_pixels(batch["o_t"], "o_t")
        skip = max(0, count - self.capacity)  # rows the batch itself would overwrite
        idx = (self._next + np.arange(skip, count)) % self.capacity  # [M - skip]
        for key in ("o_tm1", "o_t"):
            self._write_obs(key, idx, np.asarray(batch[key])[skip:])
        for key in ("a_tm1", "r_t", "discount_t"):
            getattr(self, key)[idx] = batch[key][skip:]
        self._next = int((self._next + count) % self.capacity)
        self._size = min(self._size + count, self.capacity)
        self._num_added += count

    def sample(self, batch_size: int, device: torch.device | str = "cpu") -> Transition:
        """Draw ``batch_size`` transitions uniformly, with replacement.

        Args:
            batch_size: B.
            device: where the returned tensors live.

        Returns:
            The batch, float32 (observations [B, F], pixels in their columns).

        Raises:
            ValueError: if the buffer is empty.
        """
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer; add transitions first.")
        idx = self.rng.integers(0, self._size, size=batch_size)  # [B]
        arrays = {k: getattr(self, k)[idx] for k in ("a_tm1", "r_t", "discount_t")}
        arrays.update(o_tm1=self._read_obs("o_tm1", idx), o_t=self._read_obs("o_t", idx))
        return Transition(*(torch.from_numpy(arrays[k]).to(device) for k in _ARRAY_KEYS))

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: the filled part of the arrays, the write position, the RNG state.

        A buffer without ``pixel_slice`` writes format version 1 (as before pixels existed); one with it
        writes version 2, which adds ``o_tm1_pixels``, ``o_t_pixels`` and ``pixel_slice`` [2].
        """
        state: dict[str, Any] = {k: getattr(self, k)[: self._size].copy() for k in self._stored_keys()}
        if self.pixel_slice is not None:
            state["pixel_slice"] = np.array(self.pixel_slice, np.int64)
        state.update(
            version=self._state_version(),
            capacity=self.capacity,
            next=self._next,
            size=self._size,
            num_added=self._num_added,
            rng_state=json.dumps(self.rng.bit_generator.state),
        )
        return state

    def _state_version(self) -> int:
        return _STATE_VERSION if self.pixel_slice is None else _PIXEL_STATE_VERSION

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()`` of a buffer with the same sizes, capacity and ``pixel_slice``.

        A state of a smaller buffer that was never filled past loads too (a run whose frame budget grows).
        Everything is checked before anything is written, so a refused state leaves the buffer as it was.

        Raises:
            DataError: if the state does not fit this buffer.
        """
        size = self._check_state(state)
        for k in self._stored_keys():
            getattr(self, k)[:size] = np.asarray(state[k])
        same_capacity = int(state["capacity"]) == self.capacity
        self._next = int(state["next"]) if same_capacity else size % self.capacity
        self._size, self._num_added = size, int(state["num_added"])
        self.rng.bit_generator.state = json.loads(str(state["rng_state"]))

    def _check_state(self, state: dict[str, Any]) -> int:
        """The size of ``state`` after checking that it fits this buffer (``DataError`` otherwise)."""
        version, capacity = int(state["version"]), int(state["capacity"])
        size = int(state["size"])
        grows = int(state["num_added"]) == size <= self.capacity  # nothing was overwritten yet
        if version not in (_STATE_VERSION, _PIXEL_STATE_VERSION) or not (capacity == self.capacity or grows):
            raise DataError(
                f"replay state (version {version}, capacity {capacity}) does not fit this buffer (version "
                f"{self._state_version()}, capacity {self.capacity}); build the buffer with the capacity it "
                "was saved with."
            )
        saved_slice = None
        if version == _PIXEL_STATE_VERSION:
            saved_slice = tuple(int(v) for v in np.asarray(state["pixel_slice"]).reshape(-1))
        if saved_slice != self.pixel_slice:
            raise DataError(
                f"replay state was saved with pixel_slice {saved_slice}, but this buffer has "
                f"{self.pixel_slice}; build the buffer with the `pixel_slice` it was saved with."
            )
        for k in self._stored_keys():
            array, target = np.asarray(state[k]), getattr(self, k)
            if array.shape != (size, *target.shape[1:]):
                raise DataError(
                    f"replay state array {k} has shape {list(array.shape)}, expected "
                    f"{[size, *target.shape[1:]]}; it was saved from a buffer of other sizes."
                )
            if k in _PIXEL_KEYS and array.dtype != np.uint8:
                raise DataError(
                    f"replay state array {k} has dtype {array.dtype}, expected uint8; the file is not a "
                    "replay state written by `ReplayBuffer.save`."
                )
        return size

    def save(self, path: Path) -> None:
        """Write ``state_dict()`` to an ``.npz`` file (atomically: an interrupted save keeps the old file)."""

        def write(tmp: Path) -> None:
            with tmp.open("wb") as f:
                np.savez(f, **self.state_dict())

        atomic_write(path, write)

    def load(self, path: Path) -> None:
        """Restore the buffer from a file written by ``save``.

        Raises:
            MissingFileError: if ``path`` does not exist.
            DataError: if the file does not fit this buffer.
        """
        if not path.is_file():
            raise MissingFileError(
                f"no replay state at {path}; pass the path that `ReplayBuffer.save` wrote."
            )
        with np.load(path) as data:
            self.load_state_dict({k: data[k] for k in data.files})


class MixedReplay:
    """Replay whose every batch mixes a fixed share of demo transitions into the online ones.

    RLPD (Ball et al. 2023, "Efficient Online Reinforcement Learning with Offline Data") draws each learner
    batch half from the offline data and half from online replay ("symmetric sampling"). Here a batch of B
    rows holds B − round(f·B) online rows first, then round(f·B) demo rows (Python's ``round``: halves go to
    the even count), each part drawn uniformly with replacement by its own buffer's generator.

    It stands in for the online ``ReplayBuffer``: writes, sizes and counts are the online buffer's. The demo
    buffer is never written to; a run rebuilds it from the demo file when it resumes (the same transitions in
    the same order), so ``state_dict()`` holds the online buffer's state plus the demo buffer's size (checked
    on load) and its sampler's state, and ``save``/``load`` write and read all of it in one ``.npz`` file.

    Args:
        online: the buffer the actors write into.
        demos: the demo transitions (``rrlfd.rl.residual.demos.demo_transitions``).
        demo_fraction: f in [0, 1), the share of demo rows in a batch.

    Raises:
        ValueError: ``demo_fraction`` is outside [0, 1), the demo buffer is empty while f > 0, or the two
            buffers' sizes F, D or their ``pixel_slice`` differ.
    """

    pixel_slice: tuple[int, int] | None
    """The observation columns [a, b) both buffers keep as uint8 (``ReplayBuffer.pixel_slice``)."""

    def __init__(self, online: ReplayBuffer, demos: ReplayBuffer, demo_fraction: float) -> None:
        if isinstance(demo_fraction, bool) or not 0.0 <= demo_fraction < 1.0:
            raise ValueError(
                f"demo_fraction must be in [0, 1) (the share of demo rows in a batch); got {demo_fraction!r}."
            )
        if demo_fraction > 0 and len(demos) == 0:
            raise ValueError(
                "the demo buffer is empty; fill it with `demo_transitions`, or set demo_fraction to 0."
            )
        if (demos.obs_dim, demos.action_dim) != (online.obs_dim, online.action_dim):
            raise ValueError(
                f"demo transitions have obs_dim {demos.obs_dim} and action_dim {demos.action_dim}, but the "
                f"online replay has {online.obs_dim} and {online.action_dim}; replay the demos through the "
                "training base."
            )
        if demos.pixel_slice != online.pixel_slice:
            raise ValueError(
                f"demo replay has pixel_slice {demos.pixel_slice}, but the online replay has "
                f"{online.pixel_slice}; build both buffers with the same `pixel_slice`."
            )
        self.online, self.demos, self.demo_fraction = online, demos, float(demo_fraction)
        self.pixel_slice = online.pixel_slice

    @property
    def obs_dim(self) -> int:
        """F."""
        return self.online.obs_dim

    @property
    def action_dim(self) -> int:
        """D."""
        return self.online.action_dim

    @property
    def capacity(self) -> int:
        """The online buffer's capacity."""
        return self.online.capacity

    @property
    def nbytes(self) -> int:
        """Bytes both buffers' arrays take (``ReplayBuffer.nbytes`` of each)."""
        return self.online.nbytes + self.demos.nbytes

    def __len__(self) -> int:
        """Online transitions held (the demo ones are not counted)."""
        return len(self.online)

    @property
    def num_added(self) -> int:
        """Online transitions added since creation."""
        return self.online.num_added

    def add(
        self, o_tm1: np.ndarray, a_tm1: np.ndarray, r_t: float, discount_t: float, o_t: np.ndarray
    ) -> None:
        """Store one online transition (``ReplayBuffer.add``)."""
        self.online.add(o_tm1, a_tm1, r_t, discount_t, o_t)

    def add_batch(self, batch: dict[str, np.ndarray]) -> None:
        """Store M online transitions (``ReplayBuffer.add_batch``)."""
        self.online.add_batch(batch)

    def num_demo_rows(self, batch_size: int) -> int:
        """round(f·B), the demo rows in a batch of ``batch_size``."""
        return round(self.demo_fraction * batch_size)

    def sample(self, batch_size: int, device: torch.device | str = "cpu") -> Transition:
        """Draw B − round(f·B) online transitions, then round(f·B) demo ones, into one batch of B rows.

        Args:
            batch_size: B.
            device: where the returned tensors live.

        Returns:
            The batch, online rows first.

        Raises:
            ValueError: if the online buffer is empty and the batch needs online rows.
        """
        num_demo = self.num_demo_rows(batch_size)
        parts = []
        if batch_size - num_demo > 0:
            parts.append(self.online.sample(batch_size - num_demo, device))
        if num_demo > 0:
            parts.append(self.demos.sample(num_demo, device))
        if len(parts) == 1:
            return parts[0]
        return Transition(*(torch.cat(columns) for columns in zip(*parts, strict=True)))  # [B, ...] each

    def state_dict(self) -> dict[str, Any]:
        """The online buffer's ``state_dict()`` plus ``demo_size`` and ``demo_rng_state``."""
        return {
            **self.online.state_dict(),
            "demo_size": len(self.demos),
            "demo_rng_state": json.dumps(self.demos.rng.bit_generator.state),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()``, with the demo buffer rebuilt from the same demos.

        Raises:
            DataError: if the state has no demo sampler, or was saved with another number of demo transitions,
                or does not fit the online buffer.
        """
        state = dict(state)
        if "demo_rng_state" not in state or "demo_size" not in state:
            raise DataError(
                "replay state has no demo sampler state (it was saved by a plain ReplayBuffer); resume with "
                "the demo settings it was saved with."
            )
        demo_size, rng_state = int(state.pop("demo_size")), str(state.pop("demo_rng_state"))
        if demo_size != len(self.demos):
            raise DataError(
                f"replay state was saved with {demo_size} demo transitions, but the demo buffer holds "
                f"{len(self.demos)}; resume with the same demo file and `max_episodes`."
            )
        self.online.load_state_dict(state)
        self.demos.rng.bit_generator.state = json.loads(rng_state)

    def save(self, path: Path) -> None:
        """Write ``state_dict()`` to an ``.npz`` file, atomically (``ReplayBuffer.save`` with this state)."""
        ReplayBuffer.save(self, path)  # type: ignore[arg-type]  # it only reads ``self.state_dict()``

    def load(self, path: Path) -> None:
        """Restore the state from a file written by ``save`` (``ReplayBuffer.load`` with this state).

        Raises:
            MissingFileError: if ``path`` does not exist.
            DataError: if the file does not fit (see ``load_state_dict``).
        """
        ReplayBuffer.load(self, path)  # type: ignore[arg-type]  # it only calls ``self.load_state_dict``
