"""The N-env actor against the one-env loop, its per-env bookkeeping, and N-env training runs."""

import functools
from dataclasses import replace

import numpy as np
import pytest
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.envs import make_env
from rrlfd.envs.vector import EnvPool
from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.machine import machine_name
from rrlfd.rl.adders import NStepTransitionAdder
from rrlfd.rl.dmpo.networks import GaussianPolicy
from rrlfd.rl.residual import RESIDUAL_PRESETS, ResidualActionMap, ResidualTrainer, ScriptedBase
from rrlfd.rl.residual.actor import BaseBatch, ResidualActor
from tests.rl.interrupt import train_until_interrupted

HIGH = np.array([2.0, 0.075, 0.075, 0.075], np.float32)
ACTION_MAP = ResidualActionMap(np.array([1.0, 0.03, 0.03, 0.03], np.float32), 0, 1.0, -HIGH, HIGH)
_PROPRIO = ("grip_state", "grip_velocity", "linear_velocity", "tool_position")


class ReachBase:
    """A stateless base: the tool toward the cube it sees, gripper open (one instance, any batch)."""

    stateless = True
    feature_dim = 0
    action_std = np.array([1.0, 0.075, 0.075, 0.075], np.float32)

    def reset(self, env):
        assert "cube_position" in env.observation_space.spaces

    def base_outputs(self, obs):
        delta = np.asarray(obs["cube_position"]) - np.asarray(obs["tool_position"])  # [B, 3]
        env_action = np.concatenate([np.full((len(delta), 1), 2.0), np.clip(delta, -0.075, 0.075)], -1)
        env_action = torch.as_tensor(env_action, dtype=torch.float32)
        proprio = torch.as_tensor(np.concatenate([obs[k] for k in _PROPRIO], -1), dtype=torch.float32)
        return BaseOutput(
            env_action / torch.as_tensor(self.action_std), env_action, torch.zeros(len(delta), 0), proprio
        )


class Sink:
    def __init__(self):
        self.rows = []

    def add(self, *row):
        self.rows.append(row)


def _env(horizon):
    return functools.partial(make_env, "pick", image_size=None, max_episode_steps=horizon)


def _reference_loop(base, policy, seed, episode_seed, steps, horizon, sink):
    """The one-env loop written plainly: reset, base, sampled residual, step, n-step adder."""
    env, adder = _env(horizon)(), NStepTransitionAdder(sink, 3, 0.99)
    generator, next_seed, obs = torch.Generator().manual_seed(seed), episode_seed, None

    def observe(o):
        out = base.base_outputs({k: np.asarray(v)[None] for k, v in o.items()})
        return torch.cat([out.base_action, out.features, out.proprio], -1)[0].numpy(), out.env_action[
            0
        ].numpy()

    for _ in range(steps):
        if obs is None:
            obs, _ = env.reset(seed=next_seed)
            next_seed += 1
            base.reset(env)
            residual_obs, env_action = observe(obs)
            adder.add_first(residual_obs)
        with torch.no_grad():
            mean, std = policy(torch.as_tensor(residual_obs)[None])
            residual = (mean + std * torch.randn(mean.shape, generator=generator))[0].numpy()
        obs, reward, terminated, truncated, _ = env.step(ACTION_MAP.compose(env_action, residual))
        residual_obs, env_action = observe(obs)
        adder.add(residual, float(reward), residual_obs, terminated, truncated and not terminated)
        if terminated or truncated:
            obs = None
    env.close()


def _policy(init_std=0.5):
    torch.manual_seed(0)
    return GaussianPolicy(12, 4, (16,), init_std=init_std, min_std=1e-10)


def test_one_env_actor_stores_what_the_one_env_loop_stores():
    reference, sink = Sink(), Sink()
    _reference_loop(ScriptedBase("pick", action_noise=0.3), _policy(), 5, 11, 70, 30, reference)
    pool = EnvPool(_env(30), 1)
    bases = BaseBatch(functools.partial(ScriptedBase, "pick", action_noise=0.3), 1)
    actor = ResidualActor(pool, bases, _policy(), ACTION_MAP, [NStepTransitionAdder(sink, 3, 0.99)], 5, 11)
    for _ in range(70):
        actor.step()
    pool.close()
    assert len(sink.rows) == len(reference.rows) > 60
    for ours, theirs in zip(sink.rows, reference.rows, strict=True):
        for a, b in zip(ours, theirs, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("processes", [False, True])
def test_each_env_keeps_its_own_episodes_and_seeds(processes):
    """N = 3 envs with a near-deterministic residual: env i's transitions are those of a one-env run of
    the episode it was given, and the episodes' seeds go in the order they start."""
    horizon, num_envs = 7, 3
    sinks = [Sink() for _ in range(num_envs)]
    pool = EnvPool(_env(horizon), num_envs, processes=processes)
    adders = [NStepTransitionAdder(s, 3, 0.99) for s in sinks]
    actor = ResidualActor(pool, BaseBatch(ReachBase, num_envs), _policy(1e-9), ACTION_MAP, adders, 0, 20)
    ended = [actor.step() for _ in range(2 * horizon)]
    pool.close()
    assert [len(e) for e in ended] == [0] * 6 + [3] + [0] * 6 + [3]
    assert [ep.seed for ep in ended[6]] == [20, 21, 22] and [ep.seed for ep in ended[13]] == [23, 24, 25]
    for i, sink in enumerate(sinks):
        reference = Sink()
        for seed in (20 + i, 23 + i):
            _reference_loop(ReachBase(), _policy(1e-9), 0, seed, horizon, horizon, reference)
        assert len(sink.rows) == len(reference.rows) == 2 * horizon
        for ours, theirs in zip(sink.rows, reference.rows, strict=True):
            for a, b in zip(ours, theirs, strict=True):
                np.testing.assert_allclose(a, b, atol=1e-5)


def _trainer(run_dir, frames=240, **overrides):
    preset = RESIDUAL_PRESETS["tiny"]
    settings = dict(eval_every=10**6, eval_episodes=1, eval_workers=1, checkpoint_every=60, log_every=40)
    cfg = replace(preset.residual, frames=frames, **{**settings, **overrides})
    factory = functools.partial(ScriptedBase, "pick", 0.3)
    env_kwargs = {"image_size": None, "max_episode_steps": 50}
    evaluate = make_evaluator("pick", env_kwargs, cfg)
    return ResidualTrainer(run_dir, factory, "pick", env_kwargs, cfg, preset.dmpo, evaluate)


def _weights(trainer):
    return {k: v.clone() for k, v in trainer.learner.policy.state_dict().items()}


def test_the_same_seed_and_n_give_the_same_run(tmp_path):
    first = _trainer(tmp_path / "a", num_envs=2)
    first.train(progress=False)
    second = _trainer(tmp_path / "b", num_envs=2)
    second.train(progress=False)
    assert first.frames == second.frames == 240 and first.learner_steps == second.learner_steps > 0
    for key, value in _weights(first).items():
        torch.testing.assert_close(_weights(second)[key], value, rtol=0, atol=0)


def test_resume_mid_run_with_several_envs(tmp_path):
    # Interrupted after the checkpoint at 120 frames, mid-episode for every env.
    train_until_interrupted(_trainer(tmp_path / "run", num_envs=3), after_steps=45)
    resumed = _trainer(tmp_path / "run", num_envs=3)
    assert resumed.resuming and resumed.frames == 120
    assert resumed.learner_steps == resumed.stack.schedule.total_learner_steps(120)
    # The episodes cut by the interruption end as truncations: every frame's transition is kept.
    cut = resumed.buffer.drain()
    assert resumed.replay.num_added + len(cut["r_t"]) == 120
    resumed.buffer.add_batch(cut)
    summary = resumed.train(progress=False)
    assert summary["frames"] == 240 and summary["num_envs"] == 3
    assert resumed.learner_steps == resumed.stack.schedule.total_learner_steps(240)
    pending = 3 * (resumed.learner_cfg.n_step - 1)  # at most, in the adders of the running episodes
    assert 240 - pending <= resumed.replay.num_added <= 240


def test_a_run_with_the_learner_beside_the_actors_keeps_the_schedule(tmp_path):
    trainer = _trainer(tmp_path / "run", num_envs=2, learner_thread=True, rate_error_steps=2)
    summary = trainer.train(progress=False)
    assert summary["learner_thread"] and summary["train_frames_per_s"] > 0
    assert summary["machine"] == machine_name()
    assert trainer.learner_steps == trainer.stack.schedule.total_learner_steps(240)


def test_a_run_of_the_one_env_loop_resumes(tmp_path):
    """A run written before N envs (state version 1, no acting options in config.yaml) resumes."""
    import yaml

    from rrlfd import checkpoint as ckpt

    run = tmp_path / "run"
    train_until_interrupted(_trainer(run, frames=240), after_steps=110)  # saved at the episode end at 100
    state = ckpt.load_state(run / "train_state.pt")
    actor = state.pop("actor")
    state.update(version=1, actor_generator=actor["generator"], next_episode_seed=actor["next_episode_seed"])
    ckpt.save_state(run / "train_state.pt", state)
    config = yaml.safe_load((run / "config.yaml").read_text())
    added = ("num_envs", "env_runner", "learner_thread", "rate_error_steps", "learner_threads")
    for key in (*added, "weight_sync_every", "backend", "actors"):
        config["residual"].pop(key)
    config["dmpo"].pop("compile")
    (run / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    resumed = _trainer(run, frames=240)
    assert resumed.resuming and resumed.frames == state["frames"] > 0
    assert resumed.train(progress=False)["frames"] == 240
