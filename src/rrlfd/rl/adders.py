"""The n-step transition adder (Acme's ``NStepTransitionAdder``) and the buffer actors' transitions wait in.

Shapes: F observation features, D action dims.

Transitions are (o_tm1, a_tm1, r_t, discount_t, o_t), as in Acme's ``NStepTransitionAdder`` (docs/original.md
§6.6), with one difference in bookkeeping: ``discount_t`` here is the **full bootstrap factor** γ^m·Π d (m ≤ n
the steps actually summed), so a learner uses it as it is. Acme stores γ^(m−1)·Π d and its learner multiplies
by γ again; the product is the same.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Protocol

import numpy as np

TRANSITION_KEYS = ("o_tm1", "a_tm1", "r_t", "discount_t", "o_t")
"""The arrays of a batch of transitions, in ``Transition``'s order."""
_ARRAY_KEYS = TRANSITION_KEYS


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
