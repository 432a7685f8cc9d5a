"""N-step transition adder and a uniform FIFO replay buffer for flat observations.

Shapes: B batch, F observation features, D action dims.

Transitions are (o_tm1, a_tm1, r_t, discount_t, o_t), as in Acme's ``NStepTransitionAdder`` (docs/original.md
§6.6), with one difference in bookkeeping: ``discount_t`` here is the **full bootstrap factor** γ^m·Π d (m ≤ n
the steps actually summed), so a learner uses it as it is. Acme stores γ^(m−1)·Π d and its learner multiplies
by γ again; the product is the same.
"""

from __future__ import annotations

import json
import os
from collections import deque
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor

from rrlfd.errors import DataError, MissingFileError
from rrlfd.utils import check_shape

_STATE_VERSION = 1
_ARRAY_KEYS = ("o_tm1", "a_tm1", "r_t", "discount_t", "o_t")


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


class TransitionSink(Protocol):
    """Where an adder writes its transitions (a local ``ReplayBuffer``, or later a remote one)."""

    def add(
        self, o_tm1: np.ndarray, a_tm1: np.ndarray, r_t: float, discount_t: float, o_t: np.ndarray
    ) -> None:
        """Store one transition: o_tm1 [F], a_tm1 [D], r_t, discount_t, o_t [F]."""
        ...


class NStepTransitionAdder:
    """Turn a stream of env steps into n-step transitions (Acme ``NStepTransitionAdder`` semantics).

    For a step t with m = min(n, steps left in the episode) it emits
    R = Σ_{k<m} γ^k (Π_{i<k} d_{t+i}) r_{t+k} and discount γ^m·Π_{i<m} d_{t+i}, with d = 0 on the step that
    terminates the episode and 1 otherwise. At the end of an episode (termination or truncation) it emits the
    shorter transitions of the last n − 1 steps: after a truncation they bootstrap from the last observation,
    after a termination their discount is 0.

    Args:
        sink: receives each transition.
        n_step: n.
        discount: γ.
    """

    def __init__(self, sink: TransitionSink, n_step: int, discount: float) -> None:
        if n_step < 1:
            raise ValueError(f"n_step must be at least 1, got {n_step}.")
        if not 0 < discount <= 1:
            raise ValueError(f"discount must be in (0, 1], got {discount}.")
        self.sink, self.n_step, self.discount = sink, n_step, discount
        self._pending: deque[tuple[np.ndarray, np.ndarray, float, float]] = deque()
        self._obs: np.ndarray | None = None
        self._started = False

    def add_first(self, obs: np.ndarray) -> None:
        """Start an episode at observation ``obs`` [F] (drops anything pending from an unfinished episode)."""
        self._pending.clear()
        self._obs = np.array(obs, np.float32)
        self._started = True

    def add(
        self, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool, truncated: bool
    ) -> None:
        """Record one env step from the current observation and emit the transitions it completes.

        Args:
            action: [D] the action taken.
            reward: the reward received.
            next_obs: [F] the observation after the step.
            terminated: the episode ended in a terminal state (no bootstrap).
            truncated: the episode was cut by a time limit (bootstrap from ``next_obs``).

        Raises:
            RuntimeError: if ``add_first`` was not called for this episode.
        """
        if not self._started or self._obs is None:
            raise RuntimeError(
                "NStepTransitionAdder.add called before add_first; start each episode with it."
            )
        step_discount = 0.0 if terminated else 1.0
        self._pending.append((self._obs, np.array(action, np.float32), float(reward), step_discount))
        self._obs = np.array(next_obs, np.float32)
        if len(self._pending) == self.n_step:
            self._emit_oldest()
        if terminated or truncated:
            while self._pending:
                self._emit_oldest()
            self._started = False

    def truncate(self) -> None:
        """End the running episode as a truncation: emit what is pending, bootstrapping from the last obs.

        An episode cut by an interrupted run is cut by a time limit of the run's making.
        """
        while self._pending:
            self._emit_oldest()
        self._started = False

    def state_dict(self) -> dict[str, Any]:
        """The running episode's pending steps and last observation (to resume an interrupted run)."""
        return {"pending": list(self._pending), "obs": self._obs, "started": self._started}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()``."""
        self._pending = deque(state["pending"])
        self._obs, self._started = state["obs"], bool(state["started"])

    def _emit_oldest(self) -> None:
        n_step_return, bootstrap = 0.0, 1.0  # bootstrap: Π (γ·d) over the steps summed so far
        for _, _, reward, step_discount in self._pending:
            n_step_return += bootstrap * reward
            bootstrap *= self.discount * step_discount
        o_tm1, a_tm1, _, _ = self._pending.popleft()
        assert self._obs is not None  # set by add_first/add before any emission
        self.sink.add(o_tm1, a_tm1, n_step_return, bootstrap, self._obs)


class TransitionBuffer:
    """A sink that keeps transitions until they are drained.

    The actors' adders write here; the learner's side inserts the drained batch with
    ``ReplayBuffer.add_batch`` (in another thread, or after shipping it from another process).
    """

    def __init__(self) -> None:
        self._rows: list[tuple[np.ndarray, np.ndarray, float, float, np.ndarray]] = []
        self._chunks: list[dict[str, np.ndarray]] = []

    def add(
        self, o_tm1: np.ndarray, a_tm1: np.ndarray, r_t: float, discount_t: float, o_t: np.ndarray
    ) -> None:
        """Keep one transition."""
        self._rows.append((o_tm1, a_tm1, r_t, discount_t, o_t))

    def add_batch(self, batch: dict[str, np.ndarray] | None) -> None:
        """Keep M transitions drained from another buffer (``None``: none)."""
        self._close_rows()
        if batch is not None:
            self._chunks.append(batch)

    def _close_rows(self) -> None:
        if self._rows:
            columns = zip(*self._rows, strict=True)
            self._chunks.append(
                {k: np.asarray(np.stack(c), np.float32) for k, c in zip(_ARRAY_KEYS, columns, strict=True)}
            )
            self._rows = []

    def drain(self) -> dict[str, np.ndarray] | None:
        """The waiting transitions as arrays (``o_tm1`` [M, F], ...), oldest first; ``None`` if none."""
        self._close_rows()
        chunks, self._chunks = self._chunks, []
        if not chunks:
            return None
        return {k: np.concatenate([c[k] for c in chunks]) for k in _ARRAY_KEYS}


class ReplayBuffer:
    """Uniform-sampling FIFO replay of flat float32 transitions, in preallocated NumPy arrays.

    Memory is capacity × (2F + D + 2) × 4 bytes (NumPy allocates pages only when they are written). Sampling
    draws indices with replacement from the buffer's own generator, like Reverb's uniform sampler.

    Args:
        obs_dim: F.
        action_dim: D.
        capacity: maximum number of transitions; the oldest is overwritten first.
        seed: seed of the sampling generator.
    """

    o_tm1: np.ndarray
    """float32 [capacity, F]."""
    a_tm1: np.ndarray
    """float32 [capacity, D]."""
    r_t: np.ndarray
    """float32 [capacity]."""
    discount_t: np.ndarray
    """float32 [capacity]."""
    o_t: np.ndarray
    """float32 [capacity, F]."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int = 1_000_000, seed: int = 0) -> None:
        if capacity < 1 or obs_dim < 1 or action_dim < 1:
            raise ValueError(
                f"replay needs positive sizes, got capacity={capacity}, obs_dim={obs_dim}, "
                f"action_dim={action_dim}."
            )
        self.obs_dim, self.action_dim, self.capacity = obs_dim, action_dim, capacity
        self.o_tm1 = np.zeros((capacity, obs_dim), np.float32)
        self.a_tm1 = np.zeros((capacity, action_dim), np.float32)
        self.r_t = np.zeros(capacity, np.float32)
        self.discount_t = np.zeros(capacity, np.float32)
        self.o_t = np.zeros((capacity, obs_dim), np.float32)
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
        """
        check_shape(o_tm1, (self.obs_dim,), "replay o_tm1")
        check_shape(a_tm1, (self.action_dim,), "replay a_tm1")
        check_shape(o_t, (self.obs_dim,), "replay o_t")
        i = self._next
        self.o_tm1[i], self.a_tm1[i], self.o_t[i] = o_tm1, a_tm1, o_t
        self.r_t[i], self.discount_t[i] = r_t, discount_t
        self._next = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self._num_added += 1

    def add_batch(self, batch: dict[str, np.ndarray]) -> None:
        """Store M transitions in order (``TransitionBuffer.drain``'s arrays), as M calls of ``add`` would."""
        count = len(batch["r_t"])
        check_shape(batch["o_tm1"], (count, self.obs_dim), "replay o_tm1")
        check_shape(batch["a_tm1"], (count, self.action_dim), "replay a_tm1")
        check_shape(batch["o_t"], (count, self.obs_dim), "replay o_t")
        skip = max(0, count - self.capacity)  # rows the batch itself would overwrite
        idx = (self._next + np.arange(skip, count)) % self.capacity  # [M - skip]
        for key in _ARRAY_KEYS:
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
            The batch.

        Raises:
            ValueError: if the buffer is empty.
        """
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer; add transitions first.")
        idx = self.rng.integers(0, self._size, size=batch_size)  # [B]
        return Transition(*(torch.from_numpy(getattr(self, k)[idx]).to(device) for k in _ARRAY_KEYS))

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: the filled part of the arrays, the write position, the RNG state."""
        state: dict[str, Any] = {k: getattr(self, k)[: self._size].copy() for k in _ARRAY_KEYS}
        state.update(
            version=_STATE_VERSION,
            capacity=self.capacity,
            next=self._next,
            size=self._size,
            num_added=self._num_added,
            rng_state=json.dumps(self.rng.bit_generator.state),
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()`` of a buffer with the same sizes and capacity.

        Raises:
            DataError: if the state does not fit this buffer.
        """
        if int(state["version"]) != _STATE_VERSION or int(state["capacity"]) != self.capacity:
            raise DataError(
                f"replay state (version {int(state['version'])}, capacity {int(state['capacity'])}) does "
                f"not fit this buffer (version {_STATE_VERSION}, capacity {self.capacity}); build the buffer "
                "with the capacity it was saved with."
            )
        size = int(state["size"])
        for k in _ARRAY_KEYS:
            array = np.asarray(state[k])
            target = getattr(self, k)
            if array.shape != (size, *target.shape[1:]):
                raise DataError(
                    f"replay state array {k} has shape {list(array.shape)}, expected "
                    f"{[size, *target.shape[1:]]}; it was saved from a buffer of other sizes."
                )
            target[:size] = array
        self._size, self._next, self._num_added = size, int(state["next"]), int(state["num_added"])
        self.rng.bit_generator.state = json.loads(str(state["rng_state"]))

    def save(self, path: Path) -> None:
        """Write ``state_dict()`` to an ``.npz`` file (atomically: an interrupted save keeps the old file)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            with tmp.open("wb") as f:
                np.savez(f, **self.state_dict())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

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
