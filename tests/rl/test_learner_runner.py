import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from rrlfd.rl.adders import TransitionBuffer
from rrlfd.rl.learner_runner import ConcurrentLearner, InlineLearner, RateLimiter
from rrlfd.rl.learning import LearningStack
from rrlfd.rl.residual import RESIDUAL_PRESETS
from rrlfd.rl.schedule import UpdateSchedule

OBS, ACT = 6, 2


def _stack(samples_per_insert=4.0):
    cfg = replace(RESIDUAL_PRESETS["tiny"].dmpo, samples_per_insert=samples_per_insert, min_replay_size=20)
    return LearningStack.build(cfg, OBS, ACT, frames=10_000, seed=0)


def _insert(buffer, rng, count):
    for _ in range(count):
        buffer.add(rng.normal(size=OBS), rng.normal(size=ACT), 0.0, 0.9, rng.normal(size=OBS))


def test_total_steps_are_the_running_sum_of_acmes_rule():
    for schedule in (UpdateSchedule(20, 4.0), UpdateSchedule(5, 0.5), UpdateSchedule(0, 1.0)):
        running = 0
        for n in range(1, 60):
            running += schedule.num_learner_steps(n)
            assert schedule.total_learner_steps(n) == running


def test_rate_limiter_bounds_both_sides():
    limiter = RateLimiter(UpdateSchedule(20, 4.0), error_steps=2)
    assert not limiter.learner_may_step(19, 0) and limiter.learner_may_step(20, 0)
    assert limiter.actors_may_act(28, 1) and not limiter.actors_may_act(32, 1)  # 3 steps behind at 32


def test_inline_learner_steps_as_acmes_schedule_per_frame():
    stack, reference = _stack(), _stack()
    buffer, rng = TransitionBuffer(), np.random.default_rng(0)
    weights = []
    runner = InlineLearner(stack, buffer, weights.append)
    for frames in range(1, 61):
        _insert(buffer, rng, 1)
        row = {k: v[0] for k, v in buffer.drain().items()}
        buffer.add(*row.values())
        reference.replay.add(*row.values())
        runner.observe(frames)
        reference.learn(frames)
    assert runner.steps == reference.learner.num_steps == stack.schedule.total_learner_steps(60)
    assert len(weights) == runner.steps  # weights after every learner step (sync_every 1)
    for key, value in reference.learner.policy.state_dict().items():
        np.testing.assert_array_equal(stack.learner.policy.state_dict()[key], value)


@pytest.mark.parametrize("slow", ["learner", "actor"])
def test_concurrent_learner_keeps_the_ratio(slow):
    stack = _stack()
    buffer, rng = TransitionBuffer(), np.random.default_rng(0)
    seen, update = [], stack.learner.update
    runner = None

    def timed_update(batch):
        if slow == "learner":
            time.sleep(0.01)
        seen.append(runner._frames)  # the frames inserted when the step was taken
        return update(batch)

    stack.learner.update = timed_update
    weights = []
    runner = ConcurrentLearner(stack, buffer, weights.append, sync_every=2, error_steps=3)
    assert threading.active_count() >= 2
    for frames in range(4, 201, 4):  # 4 env steps per actor step
        if slow == "actor":
            time.sleep(0.005)
        _insert(buffer, rng, 4)
        runner.observe(frames)
        behind = stack.schedule.total_learner_steps(frames) - runner.steps
        assert behind <= 3  # the actors never run more than error_steps ahead
    runner.close()
    assert runner.steps == stack.schedule.total_learner_steps(200)
    # The learner never ran past the schedule: step k came after the frames that allow it.
    for k, frames in enumerate(seen):
        assert k < stack.schedule.total_learner_steps(frames)
    assert weights and len(stack.replay) == 200


def test_a_failing_learner_stops_the_actors():
    stack = _stack()
    buffer, rng = TransitionBuffer(), np.random.default_rng(0)

    def broken(batch):
        raise ValueError("boom")

    stack.learner.update = broken
    runner = ConcurrentLearner(stack, buffer, lambda w: None, error_steps=0)
    _insert(buffer, rng, 40)
    with pytest.raises(RuntimeError, match="learner thread failed"):
        runner.observe(40)
