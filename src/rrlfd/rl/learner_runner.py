"""Where the learner's steps run: inline between acting steps, or in a thread beside the actors.

Both keep Acme's ratio: after ``n`` env steps the learner has taken ``schedule.total_learner_steps(n)``
steps (one per ``batch_size / samples_per_insert`` env steps after ``min_observations``), so what is learned
per frame does not depend on how fast the machine is. Inline, the actor waits for every step (a run is a
function of its seed). Beside the actors, a rate limiter (Reverb's ``SampleToInsertRatio`` as Acme's agents
set it up, counted in learner steps) lets the actors run at most ``error_steps`` learner steps ahead and
stops the learner when it has caught up; the actors pull new weights every ``sync_every`` learner steps
(Acme's ``VariableClient`` period). Actors reach the learner only through a ``TransitionBuffer``
(transitions in) and the weights callback (weights out), so they can live in other processes or machines.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch

from rrlfd.errors import RrlfdError
from rrlfd.rl.adders import TransitionBuffer
from rrlfd.rl.learning import LearningStack
from rrlfd.rl.schedule import UpdateSchedule

WeightsCallback = Callable[[dict[str, torch.Tensor]], None]
"""Receives the policy weights (``DMPOLearner.policy_state()``), in the acting thread."""


@dataclass(frozen=True)
class RateLimiter:
    """Reverb's SampleToInsertRatio in learner steps: the learner keeps behind the schedule, the actors ahead.

    The actors may not get more than ``error_steps`` learner steps ahead of the learner.

    Args:
        schedule: the update schedule (steps allowed after n observations).
        error_steps: how far the actors may run ahead, in learner steps (0: they wait for every step).
    """

    schedule: UpdateSchedule
    error_steps: float = 0.0

    def learner_may_step(self, observations: int, learner_steps: int) -> bool:
        """Whether the learner may take another step."""
        return learner_steps < self.schedule.total_learner_steps(observations)

    def actors_may_act(self, observations: int, learner_steps: int) -> bool:
        """Whether the actors may insert more transitions."""
        return self.schedule.total_learner_steps(observations) - learner_steps <= self.error_steps


class InlineLearner:
    """Runs the learner steps the schedule allows in the acting thread, right after each insert.

    Args:
        stack: the learner, replay and schedule.
        buffer: where the actors' adders write.
        on_weights: receives new policy weights.
        sync_every: send weights when the learner has taken this many steps since the last send.
        learner_steps: steps already taken (a resumed run).
    """

    def __init__(
        self,
        stack: LearningStack,
        buffer: TransitionBuffer,
        on_weights: WeightsCallback,
        sync_every: int = 1,
        learner_steps: int = 0,
    ) -> None:
        self.stack, self.buffer, self.on_weights, self.sync_every = stack, buffer, on_weights, sync_every
        self.steps = self._synced = learner_steps
        # Two locks, so that inserting never waits for a whole learner step.
        self._replay_lock = threading.Lock()  # the replay (its arrays and its sampler)
        self._learner_lock = threading.Lock()  # the learner and the metric sums

    def _insert(self) -> None:
        batch = self.buffer.drain()
        if batch is not None:
            with self._replay_lock:
                self.stack.replay.add_batch(batch)

    def _update(self) -> None:
        """One learner step, counted."""
        stack = self.stack
        with self._replay_lock:
            batch = stack.replay.sample(stack.cfg.batch_size, stack.learner.device)
        with self._learner_lock:
            stack.metrics.add(stack.learner.update(batch))
            self.steps += 1

    def observe(self, frames: int) -> None:
        """Insert what the actors added and run the steps the schedule allows after ``frames`` env steps."""
        self._insert()
        for _ in range(self.stack.schedule.total_learner_steps(frames) - self.steps):
            self._update()
        if self.steps - self._synced >= self.sync_every:
            self._synced = self.steps
            self.on_weights(self.stack.learner.policy_state())

    @contextlib.contextmanager
    def pause(self) -> Iterator[None]:
        """Hold the learner between steps and the replay between samples (to save or evaluate them)."""
        with self._learner_lock, self._replay_lock:
            yield

    def take_metrics(self) -> dict[str, float]:
        """The learner metrics' means since the last call."""
        with self._learner_lock:
            means = self.stack.metrics.mean()
            self.stack.metrics.reset()
        return means

    def close(self) -> None:
        """Nothing runs beside the actors."""


class ConcurrentLearner(InlineLearner):
    """Runs the learner in its own thread, held to the schedule by a ``RateLimiter``.

    Args:
        stack, buffer, on_weights, sync_every, learner_steps: as ``InlineLearner``.
        error_steps: how many learner steps the actors may run ahead.
        threads: torch intra-op threads of the learner thread (0: leave torch's setting).
    """

    def __init__(
        self,
        stack: LearningStack,
        buffer: TransitionBuffer,
        on_weights: WeightsCallback,
        sync_every: int = 1,
        learner_steps: int = 0,
        error_steps: float = 8.0,
        threads: int = 0,
    ) -> None:
        super().__init__(stack, buffer, on_weights, sync_every, learner_steps)
        self.limiter = RateLimiter(stack.schedule, error_steps)
        self._frames = 0
        self._changed = threading.Condition()
        self._weights: dict[str, torch.Tensor] | None = None
        self._stop = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(threads,), name="learner", daemon=True)
        self._thread.start()

    def _run(self, threads: int) -> None:
        if threads > 0:
            torch.set_num_threads(threads)
        try:
            while self._wait_for_work():
                self._update()
                with self._changed:
                    if self.steps - self._synced >= self.sync_every:
                        self._synced = self.steps
                        self._weights = self.stack.learner.policy_state()
                    self._changed.notify_all()
        except BaseException as error:  # noqa: BLE001 - re-raised in the acting thread
            with self._changed:
                self._error = error
                self._changed.notify_all()

    def _wait_for_work(self) -> bool:
        with self._changed:
            self._changed.wait_for(
                lambda: self._stop or self.limiter.learner_may_step(self._frames, self.steps)
            )
            return not self._stop

    def observe(self, frames: int) -> None:
        """Insert, let the learner go on, and wait while the actors are too far ahead of it."""
        self._insert()
        with self._changed:
            self._frames = frames
            self._changed.notify_all()
            self._changed.wait_for(
                lambda: self._error is not None or self.limiter.actors_may_act(frames, self.steps)
            )
            weights, self._weights = self._weights, None
            if isinstance(self._error, RrlfdError):  # the user's to fix (non-finite losses): its own message
                raise self._error
            if self._error is not None:
                raise RuntimeError("the learner thread failed") from self._error
        if weights is not None:
            self.on_weights(weights)

    def close(self) -> None:
        """Let the learner take the steps the schedule still allows, then stop its thread."""
        with self._changed:
            self._changed.wait_for(
                lambda: self._error is not None or not self.limiter.learner_may_step(self._frames, self.steps)
            )
            self._stop = True
            self._changed.notify_all()
        self._thread.join()
