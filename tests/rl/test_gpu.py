"""The learner and the residual run on a CUDA device (skipped without one; benchmarks/gpu_check.sh)."""

import functools
from dataclasses import replace

import pytest
import torch

from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.rl.learners import build_learner
from rrlfd.rl.replay import Transition
from rrlfd.rl.residual import RESIDUAL_PRESETS, ResidualTrainer, ScriptedBase

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


@pytest.mark.parametrize("bf16", [False, True])
@pytest.mark.parametrize("name", ["dmpo", "td3"])
def test_learner_updates_on_the_gpu(name, bf16):
    cfg = replace(getattr(RESIDUAL_PRESETS["fast"], name), use_bf16=bf16)
    learner = build_learner(cfg, 268, 4, device="cuda", seed=0, action_low=-2, action_high=2)
    gen = torch.Generator().manual_seed(0)
    batch = Transition(
        torch.randn(256, 268, generator=gen), torch.randn(256, 4, generator=gen),
        torch.rand(256, generator=gen), torch.full((256,), 0.9), torch.randn(256, 268, generator=gen),
    )  # fmt: skip
    for _ in range(3):
        metrics = learner.update(batch)
    assert all(torch.isfinite(v).all() for v in metrics.values())
    assert all(p.device.type == "cuda" for p in learner.critic.parameters())
    assert all(v.device.type == "cpu" for v in learner.policy_state().values())


def test_a_residual_run_with_the_learner_on_the_gpu(tmp_path):
    preset = RESIDUAL_PRESETS["tiny"]
    cfg = replace(preset.residual, frames=200, num_envs=2, device="cuda", eval_episodes=1)
    env_kwargs = {"image_size": None}
    trainer = ResidualTrainer(
        tmp_path / "run", functools.partial(ScriptedBase, "pick"), "pick", env_kwargs, cfg, preset.dmpo,
        make_evaluator("pick", env_kwargs, cfg),
    )  # fmt: skip
    summary = trainer.train(progress=False)
    assert summary["frames"] == 200 and summary["learner_steps"] > 0
