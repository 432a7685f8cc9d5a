import functools

import numpy as np
import pytest

from rrlfd.envs import make_env
from rrlfd.envs.vector import EnvPool, SpacesView

_PICK = functools.partial(make_env, "pick", image_size=32, max_episode_steps=5)


def _rollout(pool, seeds, steps):
    """Reset every env, then step them with fixed actions; returns observations and rewards."""
    indices = list(range(pool.num_envs))
    out = [pool.reset(indices, seeds)]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        batch = pool.step(indices, rng.uniform(-1, 1, (pool.num_envs, 4)).astype(np.float32))
        out.append(batch.obs)
        out.append({"reward": batch.rewards, "done": batch.terminated | batch.truncated})
    return out


def test_workers_and_inline_envs_give_the_same_steps():
    with EnvPool(_PICK, 2) as inline, EnvPool(_PICK, 2, processes=True) as workers:
        assert isinstance(workers.env_view(0), SpacesView) and inline.env_view(1) is inline.envs[1]
        assert workers.observation_space == inline.observation_space
        for a, b in zip(_rollout(inline, [3, 4], 5), _rollout(workers, [3, 4], 5), strict=True):
            assert a.keys() == b.keys()
            for key in a:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_a_subset_steps_and_each_env_is_its_own_seed():
    with EnvPool(_PICK, 3) as pool:
        first = pool.reset([0, 1, 2], [7, 8, 7])
        np.testing.assert_array_equal(first["depth"][0], first["depth"][2])
        assert not np.array_equal(first["depth"][0], first["depth"][1])
        batch = pool.step([2], np.zeros((1, 4), np.float32))
        assert batch.obs["depth"].shape[0] == 1 and batch.rewards.shape == (1,)


def test_a_failing_worker_reports_its_traceback():
    with EnvPool(_PICK, 1, processes=True) as pool:
        pool.reset([0], [0])
        with pytest.raises(RuntimeError, match="env worker 0 failed"):
            pool.step([0], np.zeros((1, 7), np.float32))  # wrong action size


def test_a_pool_needs_an_env():
    with pytest.raises(ValueError, match="at least one env"):
        EnvPool(_PICK, 0)
