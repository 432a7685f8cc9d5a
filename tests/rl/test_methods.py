"""The paper's baselines as methods of the one RL loop: encoders, fine-tuning from BC, RL from scratch."""

import dataclasses
import functools
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from rrlfd.bc import load_bc_checkpoint
from rrlfd.envs import make_env
from rrlfd.errors import ConfigError
from rrlfd.experiments.pipeline import make_evaluator, rl_base_source
from rrlfd.policies import describe_run
from rrlfd.rl.dmpo import DMPO_PRESETS
from rrlfd.rl.encoders import DrQEncoder, ObservationNet, PixelLayout, random_shift
from rrlfd.rl.learners import build_learner
from rrlfd.rl.loop import run_greedy_episodes, train_dmpo
from rrlfd.rl.methods import METHODS, apply_method, method_name
from rrlfd.rl.replay import Transition, replay_nbytes
from rrlfd.rl.residual import RESIDUAL_PRESETS, ResidualTrainer, load_residual_policy
from rrlfd.rl.scratch import NullBase
from tests.bc.test_policy import ARTIFACT, ARTIFACT_SIZE
from tests.rl.interrupt import train_until_interrupted
from tests.rl.pointmass import PointMassEnv, random_success_rate

BC_ENV = {"image_size": ARTIFACT_SIZE, "frame_stack": 3}
PIXELS = 24
GOAL_RADIUS = 0.25  # a wider goal than the state test's 0.15: the blob's position is read to a pixel or so


class PixelPointMass(gym.Wrapper):
    """The point mass seen only through a camera: a [1, S, S] image of a bright blob at the point."""

    def __init__(self) -> None:
        super().__init__(PointMassEnv(goal_radius=GOAL_RADIUS))
        self.observation_space = gym.spaces.Box(0.0, 255.0, (PIXELS * PIXELS,), np.float32)
        grid = np.linspace(-1.0, 1.0, PIXELS, dtype=np.float32)
        self._y, self._x = np.meshgrid(grid, grid, indexing="ij")

    def _image(self, position: np.ndarray) -> np.ndarray:
        blob = np.exp(-((self._x - position[0]) ** 2 + (self._y - position[1]) ** 2) / 0.02)
        return np.round(255 * blob).astype(np.float32).ravel()

    def reset(self, **kwargs):
        position, info = self.env.reset(**kwargs)
        return self._image(position), info

    def step(self, action):
        position, *rest = self.env.step(action)
        return (self._image(position), *rest)


def test_random_shift_moves_each_stack_by_one_integer_offset_and_leaves_the_rest():
    layout = PixelLayout(start=2, frame_shape=(3, 8, 8), image_key="depth")
    obs = torch.cat(
        [torch.randn(5, 2), torch.randint(0, 256, (5, layout.size)).float(), torch.randn(5, 3)], 1
    )
    shifted = random_shift(obs, torch.Generator().manual_seed(0), layout)
    torch.testing.assert_close(layout.others(shifted), layout.others(obs))
    frames, moved = layout.frames(obs), layout.frames(shifted)
    padded = torch.nn.functional.pad(frames, (1, 1, 1, 1), mode="replicate")  # P = 1 at 8 px
    for i in range(5):
        crops = [padded[i, :, y : y + 8, x : x + 8] for y in range(3) for x in range(3)]
        assert any(torch.equal(moved[i], crop) for crop in crops)  # one offset for all 3 frames


def test_the_observation_net_gives_features_then_the_other_columns():
    layout = PixelLayout(start=4, frame_shape=(2, 20, 20), image_key="depth", crop_margin=2)
    net = ObservationNet(layout, 4 + layout.size + 6, DrQEncoder(layout.channels, layout.image_size), "drq")
    obs = torch.cat(
        [torch.randn(3, 4), torch.randint(0, 256, (3, layout.size)).float(), torch.randn(3, 6)], 1
    )
    out = net(obs)
    assert out.shape == (3, net.output_dim) and net.output_dim == 50 + 4 + 6
    torch.testing.assert_close(out[:, 50:], layout.others(obs))
    with pytest.raises(ConfigError, match="do not fit"):
        ObservationNet(layout, 10, DrQEncoder(2, 14 + 1), "drq")


def _small_pixel_learner():
    """(layout, encoder, learner): DMPO behind a DrQ encoder on 16 px frames beside 2 state columns."""
    layout = PixelLayout(start=0, frame_shape=(1, 16, 16), image_key="depth")
    cfg = dataclasses.replace(
        DMPO_PRESETS["paper"], policy_hidden_sizes=(8,), critic_hidden_sizes=(8,), num_samples=4
    )
    torch.manual_seed(0)
    net = ObservationNet(layout, layout.size + 2, DrQEncoder(1, 16), "drq")
    return layout, net, build_learner(cfg, layout.size + 2, 2, device="cpu", seed=0, observation=net)


def test_the_shared_encoder_is_trained_by_the_critic_loss_only():
    layout, net, learner = _small_pixel_learner()
    assert learner.policy.observation is learner.critic.observation  # one encoder
    before = {k: v.clone() for k, v in net.state_dict().items()}
    obs = torch.cat([torch.randint(0, 256, (8, layout.size)).float(), torch.randn(8, 2)], 1)
    batch = Transition(obs, torch.randn(8, 2), torch.rand(8), torch.full((8,), 0.99), obs.clone())
    learner.update(batch)
    assert any(not torch.equal(before[k], v) for k, v in net.state_dict().items())
    encoder_params = set(map(id, net.parameters()))
    policy_state = learner.policy_optimizer.state
    assert not any(id(p) in encoder_params for p in policy_state)  # Adam never stepped them for the policy
    assert all(p in learner.critic_optimizer.state for p in net.parameters())


def test_a_learner_step_encodes_o_tm1_online_and_o_t_once_with_the_target_encoder_as_acme():
    layout, net, learner = _small_pixel_learner()
    o_tm1 = torch.cat([torch.randint(0, 256, (8, layout.size)).float(), torch.randn(8, 2)], 1)
    o_t = torch.cat([torch.randint(0, 256, (8, layout.size)).float(), torch.randn(8, 2)], 1)
    seen = {"online": [], "target critic": [], "target policy": []}
    encoders = {"online": net, "target critic": learner.target_critic.observation,
                "target policy": learner.target_policy.observation}  # fmt: skip
    for name, module in encoders.items():
        module.register_forward_hook(lambda m, args, out, name=name: seen[name].append(args[0]))
    learner.update(Transition(o_tm1, torch.randn(8, 2), torch.rand(8), torch.full((8,), 0.99), o_t))
    assert [len(v) for v in seen.values()] == [1, 1, 0]  # two encoder passes a step
    # The critic's loss reads o_tm1 with the online encoder; the targets and the policy loss share the target
    # encoder's pass over o_t (the frames are shifted by DrQ's augmentation, the robot columns are not).
    torch.testing.assert_close(seen["online"][0][:, -2:], o_tm1[:, -2:])
    torch.testing.assert_close(seen["target critic"][0][:, -2:], o_t[:, -2:])


def test_dmpo_learns_the_point_mass_from_pixels_through_a_trained_encoder():
    eval_seeds = range(1000, 1020)
    random = random_success_rate(PointMassEnv(goal_radius=GOAL_RADIUS), eval_seeds)
    cfg = dataclasses.replace(
        DMPO_PRESETS["paper"], policy_hidden_sizes=(64, 64), critic_hidden_sizes=(64, 64),
        policy_init_std=1.0, num_samples=10, batch_size=64, min_replay_size=500, samples_per_insert=64.0,
        policy_lr=1e-3, critic_lr=1e-3, discount=0.95, target_update_period=10,
    )  # fmt: skip
    layout = PixelLayout(start=0, frame_shape=(1, PIXELS, PIXELS), image_key="depth")

    def encoder():
        return ObservationNet(layout, layout.size, DrQEncoder(1, PIXELS), "drq")

    result = train_dmpo(PixelPointMass, cfg, 2000, seed=0, observation=encoder)
    assert result.replay.pixel_slice == (0, layout.size)
    episodes = run_greedy_episodes(PixelPointMass(), result.actor, eval_seeds)
    success = np.mean([e.success for e in episodes])
    assert success >= 0.6 and success >= 3 * random, (success, random)


def _bc_factory():
    return load_bc_checkpoint(ARTIFACT / "policy", task="pick", image_size=ARTIFACT_SIZE)


def _trainer(run_dir, method, frames=60, base="bc", dmpo_changes=(), **overrides):
    preset = RESIDUAL_PRESETS["tiny"]
    residual, dmpo = apply_method(method, preset.residual, preset.dmpo)
    dmpo = dataclasses.replace(dmpo, **dict(dmpo_changes))
    cfg = dataclasses.replace(
        residual, frames=frames, eval_every=frames, eval_episodes=1, eval_workers=1, checkpoint_every=40,
        log_every=20, **overrides,
    )  # fmt: skip
    if base == "bc":
        factory, env, base_id = _bc_factory, BC_ENV, "bc-artifact"
    else:
        camera = METHODS[method].camera
        factory = functools.partial(NullBase, "pick", ARTIFACT_SIZE if camera else None)
        env, base_id = factory().env_kwargs, "none"
    evaluate = make_evaluator("pick", env, cfg)
    return ResidualTrainer(run_dir, factory, "pick", env, cfg, dmpo, evaluate, base_id=base_id)


def _bc_and_policy_actions(policy, steps=30):
    bc, env = _bc_factory(), make_env("pick", **BC_ENV)
    obs, _ = env.reset(seed=5000)
    bc.reset(env)
    policy.reset(env)
    pairs = []
    for _ in range(steps):
        action = bc.act(obs)
        pairs.append((action, policy.act(obs)))
        obs, *_ = env.step(action)
    env.close()
    return np.array(pairs)  # [T, 2, D]


@pytest.mark.parametrize("method", ["finetune-frozen", "finetune-full"])
def test_fine_tuning_starts_from_exactly_the_bc_policys_actions(tmp_path, method):
    trainer = _trainer(tmp_path / "run", method, frames=40)
    summary = trainer.train(progress=False)
    assert summary["method"] == method and summary["initial_success"] is not None
    start = load_residual_policy(tmp_path / "run", _bc_factory, checkpoint="residual_000000000")
    pairs = _bc_and_policy_actions(start)
    np.testing.assert_allclose(pairs[:, 1], pairs[:, 0], rtol=0, atol=1e-6)
    meta = json.loads((tmp_path / "run" / "checkpoints" / "final.json").read_text())
    assert meta["inputs"]["predict_residual"] is False and meta["policy"]["torso"] == "tanh"  # hand_vil head
    assert ("pixels" in meta["policy"]) is (method == "finetune-full")


@pytest.mark.parametrize(
    ("method", "base"),
    [
        ("finetune-frozen", "bc"),
        ("finetune-full", "bc"),
        ("scratch-image", "none"),
        ("scratch-state", "none"),
    ],
)
def test_every_method_resumes_to_the_weights_of_an_uninterrupted_run(tmp_path, method, base):
    # Training episodes of the tiny budget run to the 200-step horizon: the state is saved at frame 200.
    straight = _trainer(tmp_path / "a", method, frames=240, base=base)
    straight.train(progress=False)
    train_until_interrupted(_trainer(tmp_path / "b", method, frames=240, base=base), after_steps=220)
    resumed = _trainer(tmp_path / "b", method, frames=240, base=base)
    assert resumed.resuming and resumed.frames == 200
    resumed.train(progress=False)
    for key, value in straight.learner.policy.state_dict().items():
        torch.testing.assert_close(resumed.learner.policy.state_dict()[key], value, rtol=0, atol=0)


def test_rl_from_images_keeps_its_frames_as_uint8_and_states_the_replay_memory(tmp_path):
    trainer = _trainer(tmp_path / "run", "scratch-image", frames=30, base="none")
    layout = trainer.learner.policy.observation.layout
    assert trainer.replay.pixel_slice == layout.columns == (0, 3 * ARTIFACT_SIZE**2)
    obs_dim = trainer.learner.policy.obs_dim
    assert trainer.replay_bytes == replay_nbytes(obs_dim, 4, 30, layout.columns)
    assert trainer.replay_bytes < replay_nbytes(obs_dim, 4, 30) / 3.5  # uint8 frames, float32 state
    summary = trainer.train(progress=False)
    assert summary["replay_bytes"] == trainer.replay_bytes and summary["method"] == "scratch-image"
    assert describe_run(tmp_path / "run")["method"] == "scratch-image"  # what `rrlfd eval` reports


def test_methods_name_their_settings_and_refuse_what_does_not_fit():
    preset = RESIDUAL_PRESETS["tiny"]
    for name, method in METHODS.items():
        residual, _ = apply_method(name, preset.residual, preset.dmpo)
        assert method_name(residual, "none:64" if method.base == "none" else "/runs/bc") == name
    with pytest.raises(ConfigError, match="predict_residual"):
        dataclasses.replace(preset.residual, init_from_bc=True)
    with pytest.raises(ConfigError, match="DMPO"):
        dataclasses.replace(preset.residual, encoder="drq", learner="td3")
    with pytest.raises(ConfigError, match="--bc RUN_DIR"):
        rl_base_source("finetune-frozen", "pick", None, None)
    with pytest.raises(ConfigError, match="--task"):
        rl_base_source("scratch-state", None, None, None)
    assert rl_base_source("scratch-image", "door", None, None).env_kwargs["image_size"] == 84
    assert rl_base_source("scratch-state", "pick", None, None).env_kwargs == {"image_size": None}


def test_the_fine_tuning_policy_a_gaussian_head_without_hidden_layers_learns_the_point_mass():
    # Fine-tuning trains the copied linear BC head: a policy with no hidden layer, here on the position alone.
    from tests.rl.test_loop import LEARNING_CFG, LEARNING_STEPS

    cfg = dataclasses.replace(LEARNING_CFG, policy_hidden_sizes=())
    result = train_dmpo(PointMassEnv, cfg, LEARNING_STEPS, seed=0)
    assert isinstance(result.learner.policy.torso, torch.nn.Identity)
    seeds = range(1000, 1020)
    random = random_success_rate(PointMassEnv(), seeds)  # about 5 %
    success = np.mean([e.success for e in run_greedy_episodes(PointMassEnv(), result.actor, seeds)])
    assert success >= max(0.3, 4 * random), (success, random)  # 0.5 on the AMD; the 3x64 policy: 0.9+


def test_a_replay_too_big_for_the_machine_is_refused_up_front_and_leaves_the_directory_free(tmp_path):
    with pytest.raises(ConfigError, match="GiB when full"):
        _trainer(
            tmp_path / "run",
            "scratch-image",
            frames=10**9,
            base="none",
            dmpo_changes={"max_replay_size": 10**9},
        )
    assert not (tmp_path / "run" / "config.yaml").exists()
    _trainer(tmp_path / "run", "scratch-image", frames=30, base="none")  # the same directory, a fitting run
