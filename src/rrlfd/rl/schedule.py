"""When to run learner steps while acting: Acme's rule from ``acme/agents/agent.py`` (docs/original.md §6.1).

With n = observations − min_observations: no step while n < 0; if observations_per_step > 1, one step when
n is a multiple of int(observations_per_step); otherwise int(1 / observations_per_step) steps per observation.
An observation is one env step; the counter is advanced before the rule is applied, so the first learner step
comes at observation ``min_observations``.
"""

from __future__ import annotations

from dataclasses import dataclass

from rrlfd.errors import ConfigError


def num_learner_steps(num_observations: int, min_observations: int, observations_per_step: float) -> int:
    """Return how many learner steps to run after an observation (Acme's ``_calculate_num_learner_steps``).

    Args:
        num_observations: env steps observed so far, this one included.
        min_observations: env steps before the first learner step.
        observations_per_step: env steps per learner step (may be below 1: several steps per env step).

    Returns:
        How many learner steps to run now.
    """
    n = num_observations - min_observations
    if n < 0:
        return 0
    if observations_per_step > 1:
        return int(n % _whole(observations_per_step) == 0)
    return _whole(1 / observations_per_step)


def _whole(x: float) -> int:
    """int(x), but a float just below a whole number (1 / (1 / 93) = 92.99...) counts as that number."""
    return int(x + 1e-9)


@dataclass(frozen=True)
class UpdateSchedule:
    """Acme's update schedule.

    Args:
        min_observations: env steps before the first learner step (Acme: max(batch_size, min_replay_size)).
        observations_per_step: env steps per learner step (Acme: batch_size / samples_per_insert).
    """

    min_observations: int
    observations_per_step: float

    def __post_init__(self) -> None:
        """Check the fields; raises ``ConfigError``."""
        if self.min_observations < 0:
            raise ConfigError(f"`min_observations` must be >= 0, got {self.min_observations}.")
        if not self.observations_per_step > 0:
            raise ConfigError(f"`observations_per_step` must be > 0, got {self.observations_per_step}.")

    @classmethod
    def from_rates(cls, batch_size: int, min_replay_size: int, samples_per_insert: float) -> UpdateSchedule:
        """Build the schedule as Acme's DMPO agent does.

        Args:
            batch_size: transitions per learner step.
            min_replay_size: env steps before learning starts (raised to ``batch_size`` if smaller).
            samples_per_insert: replayed samples per inserted transition.

        Returns:
            The schedule (batch 256 and 32 samples per insert: one step every 8 env steps after 1000).
        """
        if not samples_per_insert > 0:
            raise ConfigError(f"`samples_per_insert` must be > 0, got {samples_per_insert}.")
        return cls(max(batch_size, min_replay_size), batch_size / samples_per_insert)

    def num_learner_steps(self, num_observations: int) -> int:
        """Learner steps to run after the ``num_observations``-th observation (see ``num_learner_steps``)."""
        return num_learner_steps(num_observations, self.min_observations, self.observations_per_step)

    def total_learner_steps(self, num_observations: int) -> int:
        """Learner steps the rule allows after ``num_observations`` observations in all.

        The running sum of ``num_learner_steps`` over observations 1 ... ``num_observations``.
        """
        first = max(self.min_observations, 1)  # observations are counted from 1
        if num_observations < first:
            return 0
        if self.observations_per_step > 1:
            period, start = _whole(self.observations_per_step), self.min_observations
            return (num_observations - start) // period - (first - 1 - start) // period
        return (num_observations - first + 1) * _whole(1 / self.observations_per_step)


@dataclass(frozen=True)
class ReplaySettings:
    """The fields every learner's config shares: replay, and when to stop on non-finite steps.

    Each config adds its own ``observations_per_step``.
    """

    discount: float = 0.99
    """γ: per-step discount."""
    n_step: int = 5
    """Length of the n-step returns stored in replay."""
    batch_size: int = 256
    """B: transitions per learner step."""
    min_replay_size: int = 1000
    """No learner step before this many env steps (and before ``batch_size`` of them)."""
    max_replay_size: int = 1_000_000
    """Capacity of the FIFO replay buffer."""

    # Faults.
    max_nonfinite_updates: int = 100
    """Stop the run after this many learner updates in a row with a NaN or inf loss or gradient (such an
    optimizer step is always skipped, and counted in ``opt/nonfinite_steps``)."""

    def check_replay(self) -> None:
        """Check the shared fields; raises ``ConfigError`` naming the field and the value received."""
        for name in ("n_step", "batch_size", "min_replay_size", "max_nonfinite_updates"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be at least 1, got {getattr(self, name)}.")
        if not 0 < self.discount <= 1:
            raise ConfigError(f"`discount` must be in (0, 1], got {self.discount}.")
        if self.max_replay_size < self.batch_size:
            raise ConfigError(
                f"`max_replay_size` must be >= `batch_size` ({self.batch_size}), got {self.max_replay_size}."
            )

    @property
    def min_observations(self) -> int:
        """Env steps before the first learner step: max(batch_size, min_replay_size), as in Acme."""
        return max(self.batch_size, self.min_replay_size)
