"""Acme's learner-step schedule on small numbers."""

import pytest

from rrlfd.errors import ConfigError
from rrlfd.rl.schedule import UpdateSchedule, num_learner_steps


def steps_over(schedule: UpdateSchedule, num_observations: int) -> list[int]:
    return [schedule.num_learner_steps(i) for i in range(1, num_observations + 1)]


def test_one_step_every_observations_per_step_after_min_observations():
    schedule = UpdateSchedule.from_rates(batch_size=8, min_replay_size=5, samples_per_insert=2.0)
    assert schedule == UpdateSchedule(min_observations=8, observations_per_step=4.0)
    steps = steps_over(schedule, 20)
    assert [i for i, k in enumerate(steps, start=1) if k] == [8, 12, 16, 20]
    assert max(steps) == 1


def test_several_steps_per_observation_when_the_ratio_is_below_one():
    schedule = UpdateSchedule.from_rates(batch_size=4, min_replay_size=6, samples_per_insert=16.0)
    assert schedule.observations_per_step == 0.25
    assert steps_over(schedule, 8) == [0, 0, 0, 0, 0, 4, 4, 4]


def test_ratio_one_and_fractional_ratios_truncate_like_acme():
    assert [num_learner_steps(i, 3, 1.0) for i in range(1, 6)] == [0, 0, 1, 1, 1]
    # observations_per_step 2.5 -> int(2.5) = 2: a step every 2 observations.
    assert [num_learner_steps(i, 2, 2.5) for i in range(1, 8)] == [0, 1, 0, 1, 0, 1, 0]
    # observations_per_step 0.4 -> int(1 / 0.4) = 2 steps per observation.
    assert num_learner_steps(10, 2, 0.4) == 2


def test_rrlfd_defaults_give_one_step_per_eight_env_steps_from_step_1000():
    schedule = UpdateSchedule.from_rates(256, 1000, 32.0)
    steps = steps_over(schedule, 1024)
    assert sum(steps) == 4 and steps[999] == 1 and steps[1007] == 1 and steps[1000] == 0


def test_invalid_schedules_raise():
    with pytest.raises(ConfigError, match="`observations_per_step` must be > 0, got 0.0"):
        UpdateSchedule(10, 0.0)
    with pytest.raises(ConfigError, match="`samples_per_insert` must be > 0, got -1"):
        UpdateSchedule.from_rates(8, 10, -1)
