import functools
from dataclasses import replace

import numpy as np
import pytest
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.envs import make_env
from rrlfd.envs.vector import EnvPool
from rrlfd.errors import ConfigError
from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.rl.adders import NStepTransitionAdder
from rrlfd.rl.dmpo.networks import GaussianPolicy
from rrlfd.rl.residual import (
    RESIDUAL_PRESETS,
    ResidualActionMap,
    ResidualConfig,
    ResidualPolicy,
    ResidualTrainer,
    ScriptedBase,
    load_residual_policy,
    residual_observation,
)
from rrlfd.rl.residual.actor import BaseBatch, ResidualActor
from tests.rl.interrupt import train_until_interrupted

PICK_HIGH = np.array([2.0, 0.075, 0.075, 0.075], np.float32)
SIGMA = np.array([1.0, 0.03, 0.02, 0.05], np.float32)


def _map(scale=1.0):
    return ResidualActionMap(SIGMA, 0, scale, -PICK_HIGH, PICK_HIGH)


def test_composition_is_centered_with_a_raw_gripper():
    base_env = np.array([2.0, 0.01, -0.02, 0.0], np.float32)
    residual = np.array([-0.5, 1.0, -1.0, 0.5], np.float32)
    action = _map(scale=0.5).compose(base_env, residual)
    # gripper: raw sum; continuous: base + c·σ·r (no mean shift)
    np.testing.assert_allclose(
        action, [1.5, 0.01 + 0.5 * 0.03, -0.02 - 0.5 * 0.02, 0.5 * 0.5 * 0.05], rtol=1e-6
    )
    # clipped to the env bounds
    np.testing.assert_allclose(
        _map().compose(base_env, np.array([-9.0, 9.0, 0, 0])), [-2.0, 0.075, -0.02, 0.0]
    )
    # the base's discrete gripper choice flips only when |r_grip| > 2 (docs/original.md, pitfall 16)
    assert (
        _map().compose(base_env, np.array([-1.9, 0, 0, 0]))[0]
        > 0
        > _map().compose(base_env, [-2.1, 0, 0, 0])[0]
    )


def test_critic_bounds_cancel_any_base_action():
    low, high = _map().critic_bounds()
    np.testing.assert_allclose(
        high, [4.0, 0.15 / 0.03, 0.15 / 0.02, 0.15 / 0.05], rtol=1e-6
    )  # docs/original.md §5.3 for Pick
    np.testing.assert_allclose(low, -high)


def test_observation_order_is_base_action_features_proprio():
    out = BaseOutput(
        torch.full((2, 4), 1.0), torch.zeros(2, 4), torch.full((2, 3), 2.0), torch.full((2, 5), 3.0)
    )
    obs = residual_observation(out)
    assert obs.shape == (2, 12)
    assert obs[0].tolist() == [1.0] * 4 + [2.0] * 3 + [3.0] * 5


def test_initial_residual_is_near_zero_so_the_agent_starts_as_its_base():
    env = make_env("pick", image_size=None)
    base = ScriptedBase("pick")
    torch.manual_seed(0)
    policy = GaussianPolicy(4 + 8, 4, (32, 32), init_std=0.1, min_std=1e-10)
    agent = ResidualPolicy(base, policy, _map())
    obs, _ = env.reset(seed=3)
    agent.reset(env)
    reference = ScriptedBase("pick")
    reference.reset(env)
    expected = reference.base_outputs({k: np.asarray(v)[None] for k, v in obs.items()}).env_action[0].numpy()
    # The mean head starts with VarianceScaling(1e-4) weights: residual means of a few 1e-3 residual units
    # (measured: at most 5.2e-3 here, 7e-3 over torch seeds 0-5), where a default-initialized mean head
    # gives 0.07-0.4. Compared in residual units, (env action - base action) / (c·σ), with c = 1.
    residual_units = (agent.act(obs) - expected) / SIGMA
    assert np.abs(residual_units).max() < 1e-2
    env.close()


class _RecordingSink:
    """A replay stand-in that keeps every transition the adder emits."""

    def __init__(self):
        self.transitions = []

    def add(self, o_tm1, a_tm1, r_t, discount_t, o_t):
        self.transitions.append((o_tm1, a_tm1, r_t, discount_t, o_t))


def test_actor_stores_the_raw_residual_not_the_env_action():
    pool = EnvPool(functools.partial(make_env, "pick", image_size=None), 1)
    sink = _RecordingSink()
    policy = GaussianPolicy(12, 4, (32,), init_std=3.0, min_std=1e-10)  # wide: residuals beyond the bounds
    bases = BaseBatch(functools.partial(ScriptedBase, "pick"), 1)
    actor = ResidualActor(pool, bases, policy, _map(), [NStepTransitionAdder(sink, 1, 0.99)], 0, 7)
    sampled = []
    original = actor.sample_residual
    actor.sample_residual = lambda obs: sampled.append(original(obs)) or sampled[-1]
    for _ in range(20):
        actor.step()
    stored = [a_tm1 for _, a_tm1, _, _, _ in sink.transitions]
    assert actor.episodes[0].seed == 7 and len(stored) == 20
    np.testing.assert_array_equal(np.stack(stored), np.concatenate(sampled))
    assert np.abs(np.stack(stored)).max() > 2.0  # unclipped
    pool.close()


@pytest.mark.parametrize("bootstrap", [True, False])
def test_time_limit_is_a_truncation_or_the_end_of_the_task(bootstrap):
    pool = EnvPool(functools.partial(make_env, "pick", image_size=None, max_episode_steps=6), 1)
    sink = _RecordingSink()
    policy = GaussianPolicy(12, 4, (32,), init_std=0.1, min_std=1e-10)
    adder = NStepTransitionAdder(sink, 1, 0.9)
    bases = BaseBatch(functools.partial(ScriptedBase, "pick"), 1)
    actor = ResidualActor(pool, bases, policy, _map(), [adder], 0, 7, bootstrap_time_limit=bootstrap)
    ended = [actor.step() for _ in range(6)]
    discounts = [discount_t for _, _, _, discount_t, _ in sink.transitions]
    assert [len(e) for e in ended] == [0] * 5 + [1] and not ended[-1][0].success  # time limit, no success
    # 1-step transitions: γ on every step; the last one bootstraps (γ) or ends the task (0).
    np.testing.assert_allclose(discounts, [0.9] * 5 + [0.9 if bootstrap else 0.0], rtol=1e-6)
    pool.close()


def test_config_validation():
    with pytest.raises(ConfigError, match="residual_scale"):
        ResidualConfig(residual_scale=0.0)
    with pytest.raises(ConfigError, match="eval_every"):
        ResidualConfig(eval_every=0)
    with pytest.raises(ConfigError, match="backend"):
        ResidualConfig(backend="mpi")
    with pytest.raises(ConfigError, match="num_envs"):
        ResidualConfig(num_envs=0)


def _trainer(run_dir, frames, **overrides):
    preset = RESIDUAL_PRESETS["tiny"]
    settings = dict(eval_every=120, eval_episodes=1, eval_workers=1, checkpoint_every=60, log_every=40)
    cfg = replace(preset.residual, frames=frames, **{**settings, **overrides})
    factory = functools.partial(ScriptedBase, "pick")
    evaluate = make_evaluator("pick", {"image_size": None}, cfg)
    return ResidualTrainer(run_dir, factory, "pick", {"image_size": None}, cfg, preset.dmpo, evaluate)


def test_training_evaluates_at_frame_zero_and_checkpoints(tmp_path):
    summary = _trainer(tmp_path / "run", 240).train(progress=False)
    assert summary["frames"] == 240 and summary["learner_steps"] > 0
    evals = [0, 120, 240]
    history = __import__("json").loads((tmp_path / "run" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in history] == evals
    assert history[0]["success_rate"] == 1.0  # the scripted base solves seed 5000; the residual starts at ~0
    policy = load_residual_policy(tmp_path / "run", functools.partial(ScriptedBase, "pick"))
    env = make_env("pick", image_size=None)
    obs, _ = env.reset(seed=0)
    policy.reset(env)
    assert policy.act(obs).shape == (4,)
    env.close()
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert "loss/critic" in rows[0] and "eval/success_rate" in rows[0] and "charts/sps" in rows[0]


def test_evaluation_at_frame_zero_can_be_left_to_the_caller(tmp_path):
    # The quickstart evaluates the BC base itself, so the residual run starts evaluating after learning.
    _trainer(tmp_path / "run", 130, eval_at_start=False).train(progress=False)
    history = __import__("json").loads((tmp_path / "run" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in history] == [120, 130]


def test_resume_continues_to_the_same_weights(tmp_path):
    # Training episodes of the noisy open-loop script run to the 200-step horizon:
    # saves at frames 200 and 400.
    straight = _trainer(tmp_path / "a", 480)
    straight.train(progress=False)

    train_until_interrupted(_trainer(tmp_path / "b", 480), after_steps=430)
    resumed = _trainer(tmp_path / "b", 480, eval_workers=2)  # evaluating in more processes is the same run
    assert resumed.resuming and resumed.frames == 400
    resumed.train(progress=False)
    for key, value in straight.learner.policy.state_dict().items():
        torch.testing.assert_close(resumed.learner.policy.state_dict()[key], value, rtol=0, atol=0)
    assert resumed.learner_steps == straight.learner_steps


def test_a_different_run_in_the_same_directory_is_refused(tmp_path):
    _trainer(tmp_path / "run", 60).train(progress=False)
    with pytest.raises(ConfigError, match="different run"):
        _trainer(tmp_path / "run", 60, seed=1)


def test_a_run_written_before_the_one_directory_layout_resumes_and_reads_back(tmp_path):
    # Runs written before this layout: no `preset` in config.yaml, evaluations as eval/residual_<frames>.csv
    # and records without `eval_dir`.
    import json
    import shutil

    import yaml

    from rrlfd.experiments.quickstart import final_residual_success

    run = tmp_path / "old"
    train_until_interrupted(_trainer(run, 480), after_steps=430)
    config = yaml.safe_load((run / "config.yaml").read_text())
    del config["preset"]
    (run / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    for folder in sorted((run / "eval").iterdir()):
        shutil.move(folder / "episodes.csv", folder.with_suffix(".csv"))
        shutil.rmtree(folder)

    resumed = _trainer(run, 480)
    assert resumed.resuming and resumed.frames == 400
    resumed.evaluations = [{k: v for k, v in e.items() if k != "eval_dir"} for e in resumed.evaluations]
    summary = resumed.train(progress=False)
    assert summary["frames"] == 480
    history = json.loads((run / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in history] == [0, 120, 240, 360, 480]
    # The old CSV of an evaluation reads back as the new directory does.
    old = {k: v for k, v in history[1].items() if k != "eval_dir"}
    (run / "evaluations.json").write_text(json.dumps({"evaluations": [old]}))
    record, per_seed, _ = final_residual_success(run)
    assert record["frames"] == 120 and set(per_seed) == {5000}


def test_a_run_resumes_with_a_larger_budget_and_evaluates_at_given_frames(tmp_path):
    run = tmp_path / "run"
    first = _trainer(run, 130, eval_frames=(60,), eval_at_start=False)  # a sweep's budgets capped
    first.train(progress=False)
    resumed = _trainer(run, 260, eval_frames=(60, 200), eval_at_start=False)  # the budget and its points grow
    assert resumed.resuming and resumed.frames == 130 and resumed.replay.capacity == 260
    added = resumed.replay.num_added
    resumed.train(progress=False)
    assert resumed.frames == 260 and resumed.replay.num_added > added
    history = __import__("json").loads((run / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in history] == [60, 130, 200, 260]
    with pytest.raises(ConfigError, match="eval_frames"):
        ResidualConfig(eval_frames=(0,))


@pytest.mark.parametrize("reward", ["sparse", "dense"])
def test_the_training_reward_is_the_one_asked_for(tmp_path, reward):
    # The noisy script fails its 60-frame episode: a sparse run stores only zero rewards, a dense one the
    # env's shaped reward (the replay's n-step returns).
    _trainer(tmp_path / "run", 60, reward=reward, eval_at_start=False).train(progress=False)
    rewards = np.load(tmp_path / "run" / "replay.npz")["r_t"]
    assert len(rewards) > 0
    if reward == "sparse":
        assert np.all(rewards == 0.0)
    else:
        assert np.all(rewards != 0.0) and len(np.unique(rewards)) > 1


def test_sigterm_stops_at_the_episode_end_with_the_state_saved_and_the_run_resumes_exactly(tmp_path):
    # SIGTERM (as `kill` sends it) arrives mid-episode: with one env the trainer goes on to the episode's
    # end (200 steps: the noisy script runs to the horizon), saves and stops; the next call continues from
    # there to the weights of an uninterrupted run, though no checkpoint was scheduled before the end.
    import os
    import signal

    settings = dict(eval_at_start=False, checkpoint_every=10_000, eval_every=10_000)
    straight = _trainer(tmp_path / "a", 800, **settings)
    straight.train(progress=False)
    trainer = _trainer(tmp_path / "b", 800, **settings)
    act_and_learn = trainer._act_and_learn

    def signalled_at_frame_300():  # mid-episode, whatever the machine's speed (a timer raced a fast run)
        if trainer.frames == 300:
            os.kill(os.getpid(), signal.SIGTERM)
        return act_and_learn()

    trainer._act_and_learn = signalled_at_frame_300
    with pytest.raises(KeyboardInterrupt):
        trainer.train(progress=False)
    assert trainer.frames == 400  # the end of the episode the signal arrived in
    resumed = _trainer(tmp_path / "b", 800, **settings)
    assert resumed.frames == trainer.frames
    resumed.train(progress=False)
    for key, value in straight.learner.policy.state_dict().items():
        torch.testing.assert_close(resumed.learner.policy.state_dict()[key], value, rtol=0, atol=0)
    assert resumed.episodes == straight.episodes
