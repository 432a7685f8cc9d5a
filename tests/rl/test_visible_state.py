import functools
import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.bc import load_bc_checkpoint
from rrlfd.data.stats import ArrayStats
from rrlfd.envs import make_env
from rrlfd.errors import ConfigError, DataError
from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.rl.residual import (
    RESIDUAL_PRESETS,
    ResidualConfig,
    ResidualTrainer,
    ScriptedBase,
    load_residual_policy,
    residual_observation,
)
from rrlfd.rl.residual.visible_state import PolicyInputs, ResidualInputsBase, with_residual_inputs
from tests.bc.test_policy import ARTIFACT, ARTIFACT_SIZE


def _batch(obs):
    return {k: np.asarray(v)[None] for k, v in obs.items()}


def test_robot_leaves_the_base_as_it_is():
    base = ScriptedBase("pick")
    assert with_residual_inputs(base, "pick", PolicyInputs("robot")) is base


@pytest.mark.parametrize(
    ("task", "keys"), [("pick", (rk.CUBE_POSITION,)), ("push", (rk.CUBE_POSITION, rk.GOAL_POSITION))]
)
def test_full_appends_the_object_positions_after_the_proprioception(task, keys):
    env = make_env(task, image_size=None)
    obs, _ = env.reset(seed=3)
    plain, full = ScriptedBase(task), with_residual_inputs(ScriptedBase(task), task, PolicyInputs("full"))
    plain.reset(env)
    full.reset(env)
    a, b = plain.base_outputs(_batch(obs)), full.base_outputs(_batch(obs))
    torch.testing.assert_close(b.base_action, a.base_action)
    torch.testing.assert_close(b.env_action, a.env_action)
    # A scripted base's proprioception is raw, so the positions stay raw too.
    expected = np.concatenate([np.asarray(obs[k], np.float32) for k in keys])
    np.testing.assert_allclose(b.proprio[0, a.proprio.shape[1] :].numpy(), expected)
    assert residual_observation(b).shape[-1] == residual_observation(a).shape[-1] + 3 * len(keys)
    env.close()


def test_positions_use_the_tool_position_statistics_of_a_bc_base():
    tool = ArrayStats((0.5, 0.0, 0.1), (0.1, 0.2, 0.05), (True, True, True))
    inner = ScriptedBase("pick")
    inner.stats = SimpleNamespace(proprio={rk.TOOL_POSITION: tool})  # what a BCPolicy carries
    base = with_residual_inputs(inner, "pick", PolicyInputs("full"))
    assert isinstance(base, ResidualInputsBase)
    env = make_env("pick", image_size=None)
    obs, _ = env.reset(seed=4)
    base.reset(env)
    out = base.base_outputs(_batch(obs))
    cube = np.asarray(obs[rk.CUBE_POSITION], np.float32)
    np.testing.assert_allclose(out.proprio[0, -3:].numpy(), (cube - tool.mean) / tool.std, rtol=1e-5)
    with pytest.raises(DataError, match="cube_position"):
        base.base_outputs({k: v for k, v in _batch(obs).items() if k != rk.CUBE_POSITION})
    env.close()


@pytest.mark.parametrize("visible_state", ["robot", "full"])
def test_without_base_features_the_residual_sees_the_base_action_and_the_state_only(visible_state):
    bc = load_bc_checkpoint(ARTIFACT / "policy", task="pick", image_size=ARTIFACT_SIZE)
    inputs = dict(np.load(ARTIFACT / "inputs.npz"))
    batch = len(inputs[rk.TOOL_POSITION])
    inputs[rk.CUBE_POSITION] = np.random.default_rng(0).normal(size=(batch, 3)).astype(np.float32)
    with_features = with_residual_inputs(bc, "pick", PolicyInputs(visible_state)).base_outputs(inputs)
    base = with_residual_inputs(bc, "pick", PolicyInputs(visible_state, base_features=False))
    out = base.base_outputs(inputs)
    assert base.feature_dim == 0 and bc.feature_dim > 0
    assert out.features.shape == (batch, 0) and with_features.features.shape == (batch, bc.feature_dim)
    for name in ("base_action", "env_action", "proprio"):
        torch.testing.assert_close(getattr(out, name), getattr(with_features, name))
    obs_dim = residual_observation(out).shape[-1]
    assert obs_dim == 4 + 8 + (3 if visible_state == "full" else 0)


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="visible_state"):
        ResidualConfig(visible_state="objects")
    with pytest.raises(ConfigError, match="action_mean"):  # acting alone needs the base's action mean
        with_residual_inputs(SimpleNamespace(), "pick", PolicyInputs(predict_residual=False))


@pytest.mark.parametrize("base_features", [True, False])
def test_a_full_state_run_saves_and_reloads_with_the_object_positions(tmp_path, base_features):
    preset = RESIDUAL_PRESETS["tiny"]
    cfg = replace(
        preset.residual, frames=60, eval_every=60, eval_at_start=False, eval_episodes=1, eval_workers=1,
        checkpoint_every=60, log_every=30, visible_state="full", base_features=base_features,
    )  # fmt: skip
    factory = functools.partial(ScriptedBase, "pick")
    evaluate = make_evaluator("pick", {"image_size": None}, cfg)
    trainer = ResidualTrainer(
        tmp_path / "run", factory, "pick", {"image_size": None}, cfg, preset.dmpo, evaluate
    )
    trainer.train(progress=False)
    meta = json.loads((tmp_path / "run" / "checkpoints" / "final.json").read_text())
    assert meta["visible_state"] == "full" and meta["policy"]["obs_dim"] == 4 + 8 + 3
    assert meta["base_features"] is base_features
    policy = load_residual_policy(tmp_path / "run", factory)
    assert isinstance(policy.base, ResidualInputsBase) and policy.base.inputs.base_features is base_features
    env = make_env("pick", image_size=None)
    obs, _ = env.reset(seed=0)
    policy.reset(env)
    assert policy.act(obs).shape == (4,)
    env.close()
