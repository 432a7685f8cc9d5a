"""The residual trained with TD3 instead of DMPO, and the exploration gate any learner can use."""

import functools
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from rrlfd.errors import ConfigError
from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.rl.residual import RESIDUAL_PRESETS, ResidualTrainer, ScriptedBase, load_residual_policy
from rrlfd.rl.residual.actor import ResidualGate
from rrlfd.rl.residual.checkpoint import read_residual_metadata
from rrlfd.rl.td3.networks import DeterministicPolicy
from tests.rl.interrupt import train_until_interrupted


def _trainer(run_dir, frames, learner="td3", **overrides):
    preset = RESIDUAL_PRESETS["tiny"]
    settings = dict(eval_every=10**6, eval_episodes=1, eval_workers=1, checkpoint_every=60, log_every=40)
    cfg = replace(preset.residual, frames=frames, learner=learner, **{**settings, **overrides})
    factory = functools.partial(ScriptedBase, "pick")
    evaluate = make_evaluator("pick", {"image_size": None}, cfg)
    return ResidualTrainer(
        run_dir, factory, "pick", {"image_size": None}, cfg, preset.learner_config(cfg), evaluate
    )


def _stored_actions(trainer):
    return trainer.replay.state_dict()["a_tm1"]  # [M, D] in the order they were added


def test_a_td3_residual_trains_checkpoints_and_loads_as_a_policy(tmp_path):
    trainer = _trainer(tmp_path / "run", 240)
    summary = trainer.train(progress=False)
    assert summary["learner"] == "td3" and summary["learner_steps"] > 0
    assert read_residual_metadata(tmp_path / "run")["learner"] == "td3"
    config = (tmp_path / "run" / "config.yaml").read_text()
    assert "td3:" in config and "dmpo:" not in config
    policy = load_residual_policy(tmp_path / "run", functools.partial(ScriptedBase, "pick"))
    assert isinstance(policy.policy, DeterministicPolicy)
    for key, value in trainer.learner.policy.state_dict().items():
        torch.testing.assert_close(policy.policy.state_dict()[key], value, rtol=0, atol=0)
    header = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[0]
    assert "loss/critic" in header and "q/ensemble_std" in header
    # The residual is bounded: every stored residual lies within ±action_bound.
    bound = trainer.learner_cfg.action_bound
    assert np.abs(_stored_actions(trainer)).max() <= bound + 1e-6


def test_a_td3_run_resumes_to_the_same_weights(tmp_path):
    # The scripted base's training episodes run to the 200-step horizon: saves at frames 200 and 400.
    straight = _trainer(tmp_path / "a", 480)
    straight.train(progress=False)
    train_until_interrupted(_trainer(tmp_path / "b", 480), after_steps=430)
    resumed = _trainer(tmp_path / "b", 480)
    assert resumed.resuming and resumed.frames == 400
    resumed.train(progress=False)
    assert resumed.learner_steps == straight.learner_steps
    for name in ("policy", "critic", "target_critic"):
        ours, theirs = (
            getattr(resumed.learner, name).state_dict(),
            getattr(straight.learner, name).state_dict(),
        )
        for key, value in theirs.items():
            torch.testing.assert_close(ours[key], value, rtol=0, atol=0)


def test_the_learner_settings_must_be_the_named_learners(tmp_path):
    preset = RESIDUAL_PRESETS["tiny"]
    cfg = replace(preset.residual, learner="td3")
    with pytest.raises(ConfigError, match="TD3Config"):
        ResidualTrainer(tmp_path / "run", ScriptedBase, "pick", {}, cfg, preset.dmpo, lambda f, d: {})
    with pytest.raises(ConfigError, match="learner"):
        replace(preset.residual, learner="sac")


def test_a_run_does_not_resume_with_another_learner(tmp_path):
    _trainer(tmp_path / "run", 60, learner="dmpo").train(progress=False)
    with pytest.raises(ConfigError, match="different run"):
        _trainer(tmp_path / "run", 60, learner="td3")


def test_the_gate_warms_up_then_ramps_the_residual_in():
    gate = ResidualGate(base_only_frames=100, ramp_frames=200)
    assert [gate.probability(f) for f in (0, 99, 100, 200, 300, 10**6)] == [0.0, 0.0, 0.0, 0.5, 1.0, 1.0]
    assert ResidualGate().probability(0) == 1.0
    with pytest.raises(ConfigError, match="base_only_frames"):
        replace(RESIDUAL_PRESETS["tiny"].residual, base_only_frames=-1)


@pytest.mark.parametrize("learner", ["dmpo", "td3"])
def test_base_only_frames_store_zero_residuals_then_sampled_ones(tmp_path, learner):
    trainer = _trainer(tmp_path / "run", 120, learner=learner, base_only_frames=60, eval_at_start=False)
    trainer.train(progress=False)
    actions = _stored_actions(trainer)  # one-env run: transitions in frame order
    assert len(actions) >= 100
    np.testing.assert_array_equal(actions[:60], 0.0)
    assert np.abs(actions[60:]).min(axis=1).max() > 0  # sampled residuals after the warm-up


def test_the_ramp_applies_the_residual_to_a_growing_share_of_steps(tmp_path):
    trainer = _trainer(
        tmp_path / "run", 400, exploration_ramp_frames=400, eval_at_start=False, checkpoint_every=1000
    )
    trainer.train(progress=False)
    applied = np.abs(_stored_actions(trainer)).max(axis=1) > 0  # [M]
    first, last = applied[:150].mean(), applied[-150:].mean()
    assert first < 0.35 and last > 0.6  # about 0.19 and 0.81 expected


def test_train_residual_cli_takes_the_learner_and_its_flags(tmp_path):
    from rrlfd.cli import main

    out = tmp_path / "run"
    argv = [
        "train-residual", "--base", "scripted", "--task", "pick", "--out", str(out), "--preset", "tiny",
        "--learner", "td3", "--td3.num-critics", "3", "--frames", "60", "--residual.eval-episodes", "1",
        "--no-progress",
    ]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["learner"] == "td3"
    assert "num_critics: 3" in (out / "config.yaml").read_text()


def test_a_td3_run_mixes_demos_into_its_batches_and_resumes(tmp_path):
    from rrlfd.data.collect import CollectConfig, collect_demos
    from rrlfd.rl.replay import MixedReplay

    demos = tmp_path / "pick.h5"
    config = CollectConfig(task="pick", episodes=2, out=demos, image_size=8, viewpoints=1)
    collect_demos(config, progress=False)
    run = tmp_path / "run"
    trainer = _trainer(run, 130, demos=str(demos), demo_fraction=0.25)
    assert isinstance(trainer.replay, MixedReplay) and trainer.replay.num_demo_rows(16) == 4
    summary = trainer.train(progress=False)
    assert summary["demo_episodes"] == 2 and summary["demo_steps"] > 100 and summary["learner_steps"] > 0
    resumed = _trainer(run, 200, demos=str(demos), demo_fraction=0.25)
    assert resumed.resuming and resumed.train(progress=False)["frames"] == 200
    with pytest.raises(ConfigError, match="different run"):
        _trainer(run, 200, demos=str(demos), demo_fraction=0.5)
