"""The Ray backend on a one-machine Ray cluster (2 CPUs): K actor processes of N envs feed the driver."""

import functools
import json
from dataclasses import replace

import pytest

from rrlfd.errors import ConfigError
from rrlfd.experiments.pipeline import make_evaluator
from rrlfd.rl.residual import RESIDUAL_PRESETS, ResidualTrainer, ScriptedBase
from tests.rl.interrupt import train_until_interrupted

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _trainer(run_dir, actors, frames=200):
    preset = RESIDUAL_PRESETS["tiny"]
    settings = dict(eval_every=10**6, eval_episodes=1, eval_workers=1, checkpoint_every=80, log_every=40)
    cfg = replace(preset.residual, frames=frames, backend="ray", actors=actors, num_envs=2, **settings)
    env_kwargs = {"image_size": None, "max_episode_steps": 30}
    factory = functools.partial(ScriptedBase, "pick", 0.3)
    evaluate = make_evaluator("pick", env_kwargs, cfg)
    return ResidualTrainer(run_dir, factory, "pick", env_kwargs, cfg, preset.dmpo, evaluate)


def test_two_ray_actors_train_and_resume(cluster, tmp_path):
    train_until_interrupted(
        _trainer(tmp_path / "run", actors=2), after_steps=30
    )  # 4 envs a step: saved at 80
    resumed = _trainer(tmp_path / "run", actors=2)
    assert resumed.resuming and resumed.frames == 80
    summary = resumed.train(progress=False)
    assert summary["backend"] == "ray" and summary["actors"] == 2 and summary["num_envs"] == 2
    assert summary["frames"] == 200
    assert resumed.learner_steps == resumed.stack.schedule.total_learner_steps(200)
    pending = 4 * (resumed.learner_cfg.n_step - 1)
    assert 200 - pending <= resumed.replay.num_added <= 200  # every actor's transitions
    history = json.loads((tmp_path / "run" / "evaluations.json").read_text())["evaluations"]
    assert [e["frames"] for e in history] == [0, 200]


def test_resuming_with_other_actors_is_refused(cluster, tmp_path):
    trainer = _trainer(tmp_path / "run", actors=2, frames=120)
    trainer.train(progress=False)
    with pytest.raises(ConfigError, match="different run"):
        _trainer(tmp_path / "run", actors=1, frames=120)
