"""The point-mass env, the actor, and train_dmpo: seeding, errors, and learning a sparse-reward task."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.errors import ConfigError
from rrlfd.rl.dmpo import DMPO_PRESETS
from rrlfd.rl.loop import ActionScaler, run_greedy_episodes, train_dmpo
from tests.rl.pointmass import PointMassEnv, random_success_rate

EVAL_SEEDS = range(1000, 1020)
SUCCESS_THRESHOLD = 0.9

# Small networks and batches, one learner step per env step after 500 steps, hard target copies every 10
# steps, and a wide initial std so that exploration finds the goal; the MPO constants are the paper's.
LEARNING_CFG = dataclasses.replace(
    DMPO_PRESETS["paper"],
    policy_hidden_sizes=(64, 64),
    critic_hidden_sizes=(64, 64),
    policy_init_std=1.0,
    num_samples=10,
    batch_size=128,
    min_replay_size=500,
    samples_per_insert=128.0,
    policy_lr=1e-3,
    critic_lr=1e-3,
    discount=0.95,
    target_update_period=10,
)
LEARNING_STEPS = 2000


def test_point_mass_dynamics_reward_and_limits():
    env = PointMassEnv(goal=(0.6, 0.6), goal_radius=0.15, max_step=0.1, max_episode_steps=5)
    obs, info = env.reset(seed=0)
    assert obs.shape == (2,) and obs.dtype == np.float32 and info[rk.INFO_SUCCESS] is False
    assert np.abs(obs).max() <= 0.5 and np.linalg.norm(obs - env.goal) > 0.15
    next_obs, reward, terminated, truncated, info = env.step(np.array([5.0, -0.5]))  # clipped to [1, -0.5]
    np.testing.assert_allclose(next_obs, obs + np.array([0.1, -0.05]), atol=1e-6)
    assert (reward, terminated, truncated, info[rk.INFO_SUCCESS]) == (0.0, False, False, False)
    for _ in range(3):
        *_, truncated, _ = env.step(np.zeros(2))
    assert not truncated
    *_, truncated, _ = env.step(np.zeros(2))
    assert truncated  # the fifth step
    env.reset(seed=1)
    env._position = np.array([0.5, 0.5], np.float32)
    _, reward, terminated, truncated, info = env.step(np.array([0.5, 0.5]))
    assert (reward, terminated, truncated, info[rk.INFO_SUCCESS]) == (1.0, True, False, True)
    with pytest.raises(ConfigError, match="`goal` must be a non-empty point"):
        PointMassEnv(goal=(2.0, 0.0))
    with pytest.raises(ConfigError, match="`goal_radius` must be > 0, got 0"):
        PointMassEnv(goal_radius=0)


def test_action_scaler_maps_the_unit_box_onto_the_env_bounds():
    scaler = ActionScaler.from_space(
        gym.spaces.Box(np.array([0.0, -2.0], np.float32), np.array([1.0, 2.0], np.float32))
    )
    np.testing.assert_allclose(scaler.to_env(np.array([-1.0, 0.5])), [0.0, 1.0])
    np.testing.assert_allclose(scaler.to_env(np.array([3.0, -9.0])), [1.0, -2.0])
    with pytest.raises(ConfigError, match="finite action bounds"):
        ActionScaler.from_space(gym.spaces.Box(-np.inf, np.inf, (2,), np.float32))


def test_train_dmpo_rejects_non_flat_observations():
    class DictObsEnv(PointMassEnv):
        def __init__(self):
            super().__init__()
            self.observation_space = gym.spaces.Dict({"position": self.observation_space})

    with pytest.raises(ConfigError, match="FlattenObservation"):
        train_dmpo(DictObsEnv, LEARNING_CFG, 10)


def test_train_dmpo_is_deterministic_under_a_seed():
    cfg = dataclasses.replace(LEARNING_CFG, batch_size=16, min_replay_size=50, samples_per_insert=16.0)
    runs = [train_dmpo(PointMassEnv, cfg, 150, seed=seed) for seed in (3, 3, 4)]
    assert runs[0].num_learner_steps == 101  # one per env step from step 50 to 150
    assert runs[0].episode_returns == runs[1].episode_returns
    assert runs[0].last_metrics == runs[1].last_metrics
    for a, b in zip(runs[0].actor.policy.parameters(), runs[1].actor.policy.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert runs[0].last_metrics != runs[2].last_metrics
    assert len(runs[0].replay) == 150  # every env step started one transition (episode ends flush the rest)


def test_dmpo_learns_the_sparse_point_mass_task_that_random_actions_fail():
    env = PointMassEnv()
    assert random_success_rate(env, EVAL_SEEDS) < SUCCESS_THRESHOLD / 2  # uniform random actions: about 5%

    result = train_dmpo(PointMassEnv, LEARNING_CFG, LEARNING_STEPS, seed=0)
    assert result.num_learner_steps == LEARNING_STEPS - LEARNING_CFG.min_replay_size + 1
    episodes = run_greedy_episodes(env, result.actor, EVAL_SEEDS)
    success_rate = np.mean([e.success for e in episodes])
    assert success_rate >= SUCCESS_THRESHOLD, f"greedy success rate {success_rate:.2f}"
    assert np.mean([e.length for e in episodes]) < 15  # the goal is at most ~11 diagonal steps away
