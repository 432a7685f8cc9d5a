"""Batched evaluation: the same episodes as one at a time, the seed schedule, idle envs, the num_envs rule."""

import functools
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.bc import load_bc_checkpoint
from rrlfd.envs import make_env
from rrlfd.eval.batch import AUTO_NUM_ENVS, PolicyBatch, resolve_num_envs, run_batched_episodes
from rrlfd.eval.protocol import EvalConfig, evaluate_policy
from rrlfd.experts import make_expert
from rrlfd.rl.dmpo.networks import GaussianPolicy
from rrlfd.rl.residual import ResidualActionMap, ResidualPolicy, ScriptedBase

ARTIFACT = Path(__file__).resolve().parents[1] / "testdata" / "bc_checkpoint"
ARTIFACT_SIZE = 48
HIGH = np.array([2.0, 0.075, 0.075, 0.075], np.float32)
STATE_ONLY = {"image_size": None, "max_episode_steps": 40}


def _reach(obs):
    """[B, 4] gripper open, tool toward the cube: elementwise, so any batch gives the same rows."""
    delta = np.asarray(obs["cube_position"]) - np.asarray(obs["tool_position"])  # [B, 3]
    return np.concatenate([np.full((len(delta), 1), 2.0), np.clip(delta, -0.075, 0.075)], -1).astype(
        np.float32
    )


class ReachPolicy:
    """A stateless policy with an exact batched ``act_batch`` (it counts its calls)."""

    stateless = True

    def __init__(self):
        self.batch_sizes = []

    def reset(self, env):
        assert "cube_position" in env.observation_space.spaces

    def act(self, obs):
        return _reach({k: np.asarray(v)[None] for k, v in obs.items()})[0]

    def act_batch(self, obs):
        self.batch_sizes.append(len(obs["tool_position"]))
        return _reach(obs)


class ReachBase(ReachPolicy):
    """The same as a residual's base (no features)."""

    feature_dim = 0
    action_std = np.ones(4, np.float32)

    def base_outputs(self, obs):
        env_action = torch.as_tensor(_reach(obs))
        proprio = torch.as_tensor(np.asarray(obs["tool_position"]), dtype=torch.float32)
        return BaseOutput(env_action, env_action, torch.zeros(len(env_action), 0), proprio)


def _episodes(result):
    return [(e.seed, e.success, e.length, e.total_reward, e.terminated) for e in result.episodes]


@pytest.mark.parametrize(
    ("factory", "layouts"),
    [(functools.partial(make_expert, "pick"), [(1, 3)]), (ReachPolicy, [(1, 3), (2, 2)])],
    ids=["expert-per-env", "stateless"],
)
def test_batched_episodes_are_the_one_at_a_time_episodes(factory, layouts):
    def run(workers, num_envs):
        cfg = EvalConfig(episodes=5, seed=5000, workers=workers, num_envs=num_envs)
        return _episodes(evaluate_policy("pick", STATE_ONLY, factory, cfg))

    one = run(1, 1)
    assert [e[0] for e in one] == list(range(5000, 5005))
    for workers, num_envs in layouts:  # bit for bit: rewards summed as floats, actions passed as they are
        assert run(workers, num_envs) == one, (workers, num_envs)


class _CountingEnv(gym.Env):
    """Episode of seed s: ``LENGTHS[s]`` steps of reward 1; observation x = 10·s + t; success for even s."""

    LENGTHS = (3, 1, 2, 1, 1)
    observation_space = gym.spaces.Dict({"x": gym.spaces.Box(-np.inf, np.inf, (1,))})
    action_space = gym.spaces.Box(-np.inf, np.inf, (1,))

    def __init__(self):
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        self.seed_, self.t = seed, 0
        return {"x": np.array([10.0 * seed], np.float32)}, {}

    def step(self, action):
        assert action[0] == 10 * self.seed_ + self.t  # the row of this env's observation
        self.steps, self.t = self.steps + 1, self.t + 1
        done = self.t == self.LENGTHS[self.seed_]
        obs = {"x": np.array([10.0 * self.seed_ + self.t], np.float32)}
        return obs, 1.0, done, False, {"success": done and self.seed_ % 2 == 0}


class _EchoPolicy:
    stateless = True

    def __init__(self):
        self.batches = []

    def reset(self, env):
        pass

    def act_batch(self, obs):
        self.batches.append(obs["x"][:, 0].tolist())
        return obs["x"]


def test_each_env_takes_the_next_seed_and_idle_envs_are_not_stepped():
    envs, policy = [_CountingEnv() for _ in range(3)], _EchoPolicy()
    seeds = iter(range(5))
    results = list(run_batched_episodes(envs, PolicyBatch(policy, _EchoPolicy, 3), lambda: next(seeds, None)))
    # The first seeds start in env order; the second env then runs the last two and the third falls idle.
    assert policy.batches == [[0, 10, 20], [1, 30, 21], [2, 40, 2]]  # one call a step, padded with a copy
    assert [r.seed for r in results] == [1, 3, 2, 0, 4]
    assert [(r.length, r.total_reward, r.success) for r in sorted(results, key=lambda r: r.seed)] == [
        (3, 3.0, True), (1, 1.0, False), (2, 2.0, True), (1, 1.0, False), (1, 1.0, True)
    ]  # fmt: skip
    assert [env.steps for env in envs] == [3, 3, 2]


def test_num_envs_rule_and_a_stateless_residual():
    assert resolve_num_envs(0, ReachPolicy(), 100) == AUTO_NUM_ENVS
    assert resolve_num_envs(0, make_expert("pick"), 100) == 1  # reads the live scene: one at a time
    assert resolve_num_envs(5, make_expert("pick"), 3) == 3  # never more than the process's episodes
    torch.manual_seed(0)
    network = GaussianPolicy(4 + 3, 4, (16,), init_std=0.1, min_std=1e-10)
    action_map = ResidualActionMap(np.full(4, 0.5, np.float32), 0, 1.0, -HIGH, HIGH)
    residual = ResidualPolicy(ReachBase(), network, action_map)
    assert residual.stateless and not ResidualPolicy(ScriptedBase("pick"), network, action_map).stateless
    env = make_env("pick", image_size=None)
    observations = [env.reset(seed=s)[0] for s in range(3)]
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    rows = np.stack([residual.act(o) for o in observations])
    np.testing.assert_allclose(residual.act_batch(batch), rows, atol=1e-6)
    env.close()


def test_bc_policy_batched_episodes():
    factory = functools.partial(
        load_bc_checkpoint, ARTIFACT / "policy", task="pick", image_size=ARTIFACT_SIZE
    )
    env_kwargs = {"image_size": ARTIFACT_SIZE, "frame_stack": 3, "reward": "dense", "max_episode_steps": 30}

    def run(workers, num_envs):
        cfg = EvalConfig(episodes=4, workers=workers, num_envs=num_envs)
        return _episodes(evaluate_policy("pick", env_kwargs, factory, cfg))

    one, four = run(1, 1), run(1, 4)
    assert run(2, 4) == four  # two envs per process, acting in padded batches of four: the same episodes
    # A batched conv/matmul call rounds differently from a batch-1 call (other kernels): over these short
    # episodes the outcomes and lengths agree, the dense returns to float rounding.
    assert [e[:3] for e in one] == [e[:3] for e in four]
    np.testing.assert_allclose([e[3] for e in four], [e[3] for e in one], rtol=1e-6)
    policy = factory()
    env = make_env("pick", **env_kwargs)
    observations = [env.reset(seed=s)[0] for s in range(3)]
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    rows = np.stack([policy.act(o) for o in observations])
    np.testing.assert_allclose(policy.act_batch(batch), rows, atol=1e-5)
    # Padded to a fixed batch, an action depends on its observation alone, not on the other active envs.
    policies = PolicyBatch(policy, factory, 3, batch_size=4)
    full = policies.act(observations, [0, 1, 2])
    assert np.array_equal(policies.act(observations[1:2], [1])[0], full[1])
    env.close()


def test_videos_from_a_batch_of_envs(tmp_path):
    factory = functools.partial(make_expert, "pick")

    def videos(num_envs):
        cfg = EvalConfig(
            episodes=2, workers=1, num_envs=num_envs, video_dir=tmp_path / str(num_envs), num_videos=1
        )
        return [v.name for v in evaluate_policy("pick", {"image_size": None}, factory, cfg).videos]

    assert videos(2) == videos(1) == ["seed5000_success.mp4"]
    assert (tmp_path / "2" / "seed5000_success.mp4").stat().st_size > 1000
