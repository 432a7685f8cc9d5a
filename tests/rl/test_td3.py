"""TD3: the config, the networks, the learner's losses and steps by hand, the learner registry, resuming and
learning the sparse point-mass task."""

import copy
import dataclasses
import io
import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rrlfd.errors import ConfigError, DataError
from rrlfd.machine import cpu_has_native_bf16
from rrlfd.rl.dmpo import DMPO_PRESETS, DMPOLearner, GaussianPolicy
from rrlfd.rl.learners import build_learner, learner_name, policy_from_spec, policy_spec, sample_actions
from rrlfd.rl.loop import run_greedy_episodes, train_dmpo
from rrlfd.rl.replay import Transition
from rrlfd.rl.schedule import UpdateSchedule
from rrlfd.rl.td3.config import TD3_PRESETS, TD3Config
from rrlfd.rl.td3.learner import TD3Learner
from rrlfd.rl.td3.networks import (
    DeterministicPolicy,
    EnsembleCritic,
    EnsembleLayerNorm,
    EnsembleLinear,
    make_td3_networks,
)
from tests.rl.pointmass import PointMassEnv, random_success_rate

torch.set_num_threads(1)

ADAM_EPS = 1e-8
LAYER_NORM_EPS = 1e-5

# A learner small enough to follow by hand: 2-D observations, 1-D actions, one hidden layer of 4 units, three
# LayerNorm critics of which the target takes the min over a random two.
HAND_CFG = TD3Config(
    policy_hidden_sizes=(4,),
    critic_hidden_sizes=(4,),
    num_critics=3,
    critic_min_over=2,
    target_noise=0.0,
    policy_delay=2,
    tau=0.1,
    policy_lr=1e-2,
    critic_lr=1e-2,
    batch_size=6,
    min_replay_size=1,
)
HAND_OBS_DIM, HAND_ACTION_DIM = 2, 1

DMPO_CFG = dataclasses.replace(
    DMPO_PRESETS["paper"], policy_hidden_sizes=(8, 8), critic_hidden_sizes=(8, 8), num_samples=4, batch_size=8
)


# ------------------------------------------------------------------------------------- hand computations


def params_of(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {name: p.detach().clone() for name, p in module.named_parameters()}


def flat_params(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in module.parameters()])


def hand_policy(params, obs, bound, num_layers):
    """bound·tanh(head(relu(... relu(W x + b)))) with plain torch ops, from the named parameters."""
    h = obs
    for i in range(num_layers):
        h = torch.relu(h @ params[f"torso.layers.{i}.weight"].T + params[f"torso.layers.{i}.bias"])
    return bound * torch.tanh(h @ params["head.weight"].T + params["head.bias"])


def hand_member_q(params, member, obs, action, bound, num_layers, layer_norm):
    """[B] one critic's Q(o, clip(a)): its own MLP, from the ensemble's named parameters."""
    h = torch.cat([obs, action.clamp(-bound, bound)], dim=-1)
    for i in range(num_layers):
        h = h @ params[f"layers.{i}.weight"][member] + params[f"layers.{i}.bias"][member, 0]
        if layer_norm:
            mean, var = h.mean(-1, keepdim=True), h.var(-1, unbiased=False, keepdim=True)
            h = (h - mean) / torch.sqrt(var + LAYER_NORM_EPS)
            h = h * params[f"norms.{i}.weight"][member, 0] + params[f"norms.{i}.bias"][member, 0]
        h = torch.relu(h)
    return (h @ params["head.weight"][member] + params["head.bias"][member, 0]).squeeze(-1)


def hand_q(params, obs, action, cfg):
    """[E, B] all the critics, member by member."""
    layers = len(cfg.critic_hidden_sizes)
    return torch.stack(
        [
            hand_member_q(params, e, obs, action, cfg.action_bound, layers, cfg.critic_layer_norm)
            for e in range(cfg.num_critics)
        ]
    )


def hand_first_adam_step(params, grads, lr):
    """Adam's first step from zero moments: θ − lr·g/(|g| + ε) (the bias corrections cancel)."""
    return {name: params[name] - lr * grads[name] / (grads[name].abs() + ADAM_EPS) for name in params}


def grads_of(loss_fn, params):
    """d loss / d params for a loss written over leaf copies of ``params``."""
    leaves = {name: p.clone().requires_grad_(True) for name, p in params.items()}
    loss = loss_fn(leaves)
    grads = torch.autograd.grad(loss, list(leaves.values()), allow_unused=True)
    return {
        name: torch.zeros_like(p) if g is None else g
        for (name, p), g in zip(params.items(), grads, strict=True)
    }


def assert_params_close(module, expected, **tolerances):
    for name, value in module.named_parameters():
        torch.testing.assert_close(value.detach(), expected[name], msg=name, **tolerances)


def make_learner(cfg=HAND_CFG, obs_dim=HAND_OBS_DIM, action_dim=HAND_ACTION_DIM, seed=0) -> TD3Learner:
    torch.manual_seed(seed)
    return TD3Learner(cfg, make_td3_networks(obs_dim, action_dim, cfg), seed=seed)


def make_batch(seed, batch_size=HAND_CFG.batch_size, obs_dim=HAND_OBS_DIM, action_dim=HAND_ACTION_DIM):
    gen = torch.Generator().manual_seed(seed)
    return Transition(
        o_tm1=torch.randn((batch_size, obs_dim), generator=gen),
        a_tm1=1.5 * torch.randn((batch_size, action_dim), generator=gen),  # some beyond the bound
        r_t=torch.rand((batch_size,), generator=gen),
        discount_t=0.9 * (torch.arange(batch_size) % 3 != 0).float(),  # every third a terminal step
        o_t=torch.randn((batch_size, obs_dim), generator=gen),
    )


# ---------------------------------------------------------------------------------------------- learner


def test_two_updates_match_td3_computed_by_hand():
    cfg, seed = HAND_CFG, 0
    learner = make_learner(cfg, seed=seed)
    bound, policy_layers = cfg.action_bound, len(cfg.policy_hidden_sizes)
    policy_0, critic_0 = params_of(learner.policy), params_of(learner.critic)
    gen = torch.Generator().manual_seed(seed)  # the learner's draws: no smoothing noise, one permutation

    # Update 1: the target from the (initial) target networks, the critic step; no policy step yet.
    batch = make_batch(1)
    members = torch.randperm(cfg.num_critics, generator=gen)[: cfg.critic_min_over]
    q_next = hand_q(critic_0, batch.o_t, hand_policy(policy_0, batch.o_t, bound, policy_layers), cfg)
    y = batch.r_t + batch.discount_t * q_next[members].min(dim=0).values
    y_all = batch.r_t + batch.discount_t * q_next.min(dim=0).values
    assert not torch.allclose(y, y_all)  # the subset matters for this seed and batch

    def critic_loss(params, batch=batch, y=y):
        return (hand_q(params, batch.o_tm1, batch.a_tm1, cfg) - y).square().mean(dim=1).sum()

    metrics = learner.update(batch)
    torch.testing.assert_close(metrics["loss/critic"], critic_loss(critic_0))
    torch.testing.assert_close(metrics["q/target_tm1"], y.mean())
    torch.testing.assert_close(
        metrics["q/online_tm1"], hand_q(critic_0, batch.o_tm1, batch.a_tm1, cfg).mean()
    )
    critic_1 = hand_first_adam_step(critic_0, grads_of(critic_loss, critic_0), cfg.critic_lr)
    assert not torch.equal(flat_params(learner.critic), torch.cat([p.reshape(-1) for p in critic_0.values()]))
    assert_params_close(learner.critic, critic_1, rtol=1e-5, atol=1e-6)
    assert_params_close(learner.policy, policy_0, rtol=0, atol=0)
    assert_params_close(learner.target_policy, policy_0, rtol=0, atol=0)
    assert_params_close(learner.target_critic, critic_0, rtol=0, atol=0)
    assert metrics["loss/policy"].item() == 0.0  # no policy step has run yet
    assert learner.num_steps == 1

    # Update 2: the next permutation, the critic step from the learner's critic, then the policy and targets.
    critic_1 = params_of(learner.critic)
    batch = make_batch(2)
    members = torch.randperm(cfg.num_critics, generator=gen)[: cfg.critic_min_over]
    q_next = hand_q(critic_0, batch.o_t, hand_policy(policy_0, batch.o_t, bound, policy_layers), cfg)
    y = batch.r_t + batch.discount_t * q_next[members].min(dim=0).values

    metrics = learner.update(batch)
    torch.testing.assert_close(metrics["loss/critic"], critic_loss(critic_1, batch, y))
    torch.testing.assert_close(metrics["q/target_tm1"], y.mean())
    critic_2 = params_of(learner.critic)
    assert not torch.equal(flat_params(learner.critic), torch.cat([p.reshape(-1) for p in critic_1.values()]))

    def policy_loss(params):
        action = hand_policy(params, batch.o_tm1, bound, policy_layers)
        return -hand_q(critic_2, batch.o_tm1, action, cfg).mean()

    torch.testing.assert_close(metrics["loss/policy"], policy_loss(policy_0))
    policy_2 = hand_first_adam_step(policy_0, grads_of(policy_loss, policy_0), cfg.policy_lr)
    assert_params_close(learner.policy, policy_2, rtol=1e-5, atol=1e-6)
    assert not torch.equal(learner.policy.head.weight.detach(), policy_0["head.weight"])

    # Polyak: θ′ = (1 − τ)θ′_old + τθ, with θ′_old the initial weights and θ the weights after the steps.
    policy_2, tau = params_of(learner.policy), cfg.tau
    for target, old, new in [
        (learner.target_policy, policy_0, policy_2),
        (learner.target_critic, critic_0, critic_2),
    ]:
        expected = {name: (1 - tau) * old[name] + tau * new[name] for name in old}
        assert_params_close(target, expected, rtol=1e-6, atol=1e-7)
        assert not torch.equal(flat_params(target), torch.cat([p.reshape(-1) for p in old.values()]))
    assert all(not p.requires_grad for p in learner.target_critic.parameters())
    assert all(p.requires_grad for p in learner.critic.parameters())  # the policy step gave them back

    # Update 3 is critic-only again: the policy and the targets hold, the policy metrics are repeated.
    policy_metrics = {k: metrics[k] for k in ("loss/policy", "opt/grad_norm_policy", "policy/action_abs")}
    target_policy, target_critic = flat_params(learner.target_policy), flat_params(learner.target_critic)
    metrics = learner.update(make_batch(3))
    assert_params_close(learner.policy, policy_2, rtol=0, atol=0)
    assert torch.equal(flat_params(learner.target_policy), target_policy)
    assert torch.equal(flat_params(learner.target_critic), target_critic)
    assert all(torch.equal(metrics[k], v) for k, v in policy_metrics.items())


def test_target_policy_smoothing_noise_is_clipped_and_the_action_stays_in_bounds():
    cfg = dataclasses.replace(
        HAND_CFG, action_bound=0.8, target_noise=0.5, target_noise_clip=0.3, critic_hidden_sizes=(8,)
    )
    seed, batch_size = 3, 64
    learner = make_learner(cfg, action_dim=2, seed=seed)
    with torch.no_grad():  # target mean near +bound in the first dim (the outer clip acts), 0 in the second
        learner.target_policy.head.bias.copy_(torch.tensor([3.0, 0.0]))
    seen = []
    learner.target_critic.register_forward_pre_hook(lambda _m, args: seen.append(args[1].clone()))
    target_policy, target_critic = params_of(learner.target_policy), params_of(learner.target_critic)
    batch = make_batch(4, batch_size=batch_size, action_dim=2)
    metrics = learner.update(batch)

    gen = torch.Generator().manual_seed(seed)  # the learner's draws: the noise, then the permutation
    noise = torch.randn((batch_size, 2), generator=gen) * cfg.target_noise * cfg.action_bound
    members = torch.randperm(cfg.num_critics, generator=gen)[: cfg.critic_min_over]
    mean = hand_policy(target_policy, batch.o_t, cfg.action_bound, 1)
    clip, bound = cfg.target_noise_clip * cfg.action_bound, cfg.action_bound
    expected = (mean + noise.clamp(-clip, clip)).clamp(-bound, bound)

    assert len(seen) == 1
    action = seen[0]
    torch.testing.assert_close(action, expected)
    assert action.abs().max() <= bound
    assert ((action - mean).abs() <= clip + 1e-6).all()
    assert (noise.abs() > clip).any() and (action == bound).any()  # both clips were exercised
    assert not torch.allclose(action, (mean + noise).clamp(-bound, bound))  # without the noise clip
    y = batch.r_t + batch.discount_t * hand_q(target_critic, batch.o_t, expected, cfg)[members].min(0).values
    torch.testing.assert_close(metrics["q/target_tm1"], y.mean())


def test_without_smoothing_the_target_critic_sees_the_target_policy_action():
    learner = make_learner()
    seen = []
    learner.target_critic.register_forward_pre_hook(lambda _m, args: seen.append(args))
    batch = make_batch(5)
    learner.update(batch)
    (obs, action), mean = seen[0], learner.target_policy.action(batch.o_t)
    torch.testing.assert_close(obs, batch.o_t, rtol=0, atol=0)
    torch.testing.assert_close(action, mean, rtol=0, atol=0)


def test_value_bounds_clip_the_td_target_that_the_critic_fits():
    vmin, vmax = 0.3, 0.8
    batch = make_batch(6, batch_size=32)
    unbounded = make_learner(dataclasses.replace(HAND_CFG, batch_size=32), seed=1)
    y = unbounded._target(batch.r_t, batch.discount_t, batch.o_t)  # the same draws as the bounded learner's
    assert (y < vmin).any() and (y > vmax).any()  # both bounds act on this batch
    cfg = dataclasses.replace(HAND_CFG, batch_size=32, vmin=vmin, vmax=vmax)
    learner = make_learner(cfg, seed=1)
    critic_0 = params_of(learner.critic)
    metrics = learner.update(batch)
    clipped = y.clamp(vmin, vmax)
    torch.testing.assert_close(metrics["q/target_tm1"], clipped.mean())
    q = hand_q(critic_0, batch.o_tm1, batch.a_tm1, cfg)
    torch.testing.assert_close(metrics["loss/critic"], (q - clipped).square().mean(dim=1).sum())
    lower_only = make_learner(dataclasses.replace(cfg, vmax=None), seed=1)
    torch.testing.assert_close(lower_only._target(batch.r_t, batch.discount_t, batch.o_t), y.clamp(min=vmin))


def test_gradient_clipping_logs_the_raw_norms_and_bounds_the_steps():
    cfg = dataclasses.replace(HAND_CFG, max_grad_norm=1e-4, policy_delay=1)
    learner = make_learner(cfg)
    metrics = learner.update(make_batch(0))
    for module, name in [(learner.critic, "opt/grad_norm_critic"), (learner.policy, "opt/grad_norm_policy")]:
        clipped = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in module.parameters()]))
        assert metrics[name].item() > 1e-3  # logged before clipping
        assert clipped.item() == pytest.approx(1e-4, rel=1e-4)
    for name, value in metrics.items():
        assert value.dim() == 0 and not value.requires_grad and math.isfinite(value.item()), name


def test_update_checks_the_batch_shapes():
    learner = make_learner()
    batch = make_batch(0)
    with pytest.raises(ValueError, match=r"batch a_tm1: expected shape \[6, 1\], got \[6, 2\]"):
        learner.update(batch._replace(a_tm1=batch.a_tm1.expand(6, 2)))


def test_bf16_update_runs_and_stays_close_to_float32():
    cfg = dataclasses.replace(TD3_PRESETS["fast"], policy_delay=1)  # the policy step runs too
    fp32 = make_learner(cfg, obs_dim=268, action_dim=4)
    bf16 = make_learner(dataclasses.replace(cfg, use_bf16=True), obs_dim=268, action_dim=4)
    batch = make_batch(0, batch_size=256, obs_dim=268, action_dim=4)
    expected, metrics = fp32.update(batch), bf16.update(batch)
    for name, value in metrics.items():
        assert value.dtype == torch.float32 and math.isfinite(value.item()), name
    for name in ("loss/critic", "q/target_tm1", "loss/policy"):
        assert metrics[name].item() == pytest.approx(expected[name].item(), rel=0.05, abs=1e-3), name
    assert all(p.dtype == torch.float32 for p in bf16.critic.parameters())  # the weights stay float32
    assert not torch.equal(flat_params(bf16.critic), flat_params(fp32.critic))  # it really ran in bf16
    assert not torch.equal(flat_params(bf16.policy), flat_params(fp32.policy))


# --------------------------------------------------------------------------------------------- networks


def test_deterministic_policy_is_bounded_starts_near_zero_and_reports_its_exploration_std():
    cfg = TD3Config(policy_hidden_sizes=(16, 16), action_bound=0.5, exploration_std=0.2)
    torch.manual_seed(0)
    policy = make_td3_networks(3, 2, cfg).policy
    obs = 3.0 * torch.randn(256, 3)
    mean, std = policy(obs)
    assert mean.shape == std.shape == (256, 2)
    assert 0 < mean.abs().max() < 0.05 * cfg.action_bound  # the 1e-4-scaled head starts near zero
    torch.testing.assert_close(std, torch.full((256, 2), 0.1))  # exploration_std in action units: 0.2 · 0.5
    assert policy.sample_bound == 0.5
    torch.testing.assert_close(policy.action(obs), mean, rtol=0, atol=0)
    with torch.no_grad():
        policy.head.weight.normal_(0.0, 10.0)
    mean, _ = policy(obs)
    assert mean.abs().max() <= 0.5 and mean.abs().max() > 0.49  # saturated, still within the bound
    torch.testing.assert_close(mean, hand_policy(params_of(policy), obs, 0.5, 2))


@pytest.mark.parametrize("layer_norm", [True, False])
def test_ensemble_critic_members_are_independent_mlps_of_the_clipped_action(layer_norm):
    cfg = TD3Config(critic_hidden_sizes=(8, 6), num_critics=3, critic_layer_norm=layer_norm, action_bound=0.5)
    torch.manual_seed(1)
    critic = make_td3_networks(4, 2, cfg).critic
    assert isinstance(critic, EnsembleCritic) and critic.num_critics == 3 and critic.action_bound == 0.5
    assert all(isinstance(n, EnsembleLayerNorm) == layer_norm for n in critic.norms)
    with torch.no_grad():  # LayerNorm scales and offsets that differ from the identity and per member
        for norm in critic.norms:
            if layer_norm:
                norm.weight.uniform_(0.5, 1.5)
                norm.bias.uniform_(-0.2, 0.2)
    obs, action = torch.randn(10, 4), 2.0 * torch.randn(10, 2)
    q = critic(obs, action)
    assert q.shape == (3, 10)
    assert not torch.allclose(q[0], q[1]) and not torch.allclose(q[1], q[2])
    torch.testing.assert_close(q, critic(obs, action.clamp(-0.5, 0.5)), rtol=0, atol=0)
    assert not torch.allclose(q, critic(obs, 0.5 * torch.tanh(torch.randn(10, 2))))  # actions do matter
    torch.testing.assert_close(q, hand_q(params_of(critic), obs, action, cfg))


def test_ensemble_linear_and_layer_norm_apply_each_members_own_parameters():
    torch.manual_seed(2)
    linear, norm = EnsembleLinear(3, 4, 5), EnsembleLayerNorm(3, 5)
    assert linear.weight.shape == (3, 4, 5) and linear.bias.shape == (3, 1, 5)
    assert linear.weight.abs().max() <= 0.5 and linear.bias.abs().max() <= 0.5  # U(±1/√in)
    x = torch.randn(3, 7, 4)  # one input per member
    out = linear(x)
    for e in range(3):
        torch.testing.assert_close(out[e], x[e] @ linear.weight[e] + linear.bias[e])
    shared = linear(x[0])  # [B, I]: the same input for every member
    for e in range(3):
        torch.testing.assert_close(shared[e], x[0] @ linear.weight[e] + linear.bias[e])
    with torch.no_grad():
        norm.weight.uniform_(0.5, 1.5)
        norm.bias.uniform_(-1.0, 1.0)
    normed = norm(out)
    for e in range(3):
        expected = F.layer_norm(out[e], (5,), norm.weight[e, 0], norm.bias[e, 0], eps=LAYER_NORM_EPS)
        torch.testing.assert_close(normed[e], expected)


# ----------------------------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"num_critics": 2, "critic_min_over": 3},
            r"`critic_min_over` \(3\) must be at most `num_critics` \(2\)",
        ),
        ({"updates_per_step": 1.5}, "`updates_per_step` above 1 must be a whole number, got 1.5"),
        ({"updates_per_step": 0}, "`updates_per_step` must be > 0"),
        ({"target_noise": -0.1}, "`target_noise` must be >= 0, got -0.1"),
        ({"target_noise_clip": -1.0}, "`target_noise_clip` must be >= 0"),
        ({"exploration_std": -0.5}, "`exploration_std` must be >= 0"),
        ({"tau": 0.0}, "`tau` must be > 0, got 0.0"),
        ({"tau": 1.5}, r"`tau` must be in \(0, 1\], got 1.5"),
        ({"discount": 0.0}, "`discount` must be in"),
        ({"policy_delay": 0}, "`policy_delay` must be at least 1"),
        ({"num_critics": 0, "critic_min_over": 0}, "`num_critics` must be at least 1"),
        ({"critic_hidden_sizes": ()}, "`critic_hidden_sizes` must be a non-empty list"),
        ({"action_bound": 0.0}, "`action_bound` must be > 0"),
        ({"max_grad_norm": 0.0}, "`max_grad_norm` must be > 0 or None"),
        ({"vmin": 1.0, "vmax": 1.0}, "`vmin` must be below `vmax`, got vmin=1.0 and vmax=1.0"),
        ({"bc_q_floor": -0.1}, "`bc_q_floor` must be >= 0"),
        ({"batch_size": 64, "max_replay_size": 32}, "`max_replay_size` must be >= `batch_size` \\(64\\)"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        TD3Config(**overrides)


def test_config_schedule_fields_give_the_update_to_data_ratio():
    cfg = TD3Config(batch_size=64, min_replay_size=200, updates_per_step=4)
    assert cfg.min_observations == 200 and cfg.observations_per_step == 0.25
    assert TD3Config(batch_size=300, min_replay_size=200).min_observations == 300
    assert TD3Config(updates_per_step=0.5).observations_per_step == 2.0
    assert TD3Config(tau=1.0, updates_per_step=1).observations_per_step == 1.0  # the bounds are allowed
    for ratio in [*range(1, 21), 0.5, 0.25]:
        cfg = TD3Config(batch_size=4, min_replay_size=10, updates_per_step=ratio)
        schedule = UpdateSchedule(cfg.min_observations, cfg.observations_per_step)
        steps = [schedule.num_learner_steps(n) for n in range(1, 51)]
        assert sum(steps[:9]) == 0 and sum(steps) == pytest.approx(41 * ratio, abs=1), ratio


def test_presets_build_learners_that_update():
    assert TD3_PRESETS["td3"].critic_layer_norm is False and TD3_PRESETS["td3"].num_critics == 2
    assert TD3_PRESETS["fast"].critic_layer_norm and TD3_PRESETS["fast"].updates_per_step == 0.5
    for name, cfg in TD3_PRESETS.items():
        learner = build_learner(cfg, 3, 2, device="cpu", seed=0)
        metrics = learner.update(make_batch(0, batch_size=cfg.batch_size, obs_dim=3, action_dim=2))
        assert all(math.isfinite(v.item()) for v in metrics.values()), name
        assert learner.critic.num_critics == cfg.num_critics, name


# --------------------------------------------------------------------------------------------- registry


def test_build_learner_and_learner_name_follow_the_config_type():
    td3 = build_learner(TD3_PRESETS["tiny"], 3, 2, device="cpu", seed=0)
    assert isinstance(td3, TD3Learner) and isinstance(td3.policy, DeterministicPolicy)
    assert td3.policy.obs_dim == 3 and td3.policy.action_dim == 2 and td3.policy.hidden_sizes == (32, 32)
    dmpo = build_learner(DMPO_CFG, 3, 2, device="cpu", seed=0)
    assert isinstance(dmpo, DMPOLearner) and isinstance(dmpo.policy, GaussianPolicy)
    assert learner_name(TD3Config()) == "td3" and learner_name(DMPO_CFG) == "dmpo"
    with pytest.raises(ConfigError, match="no learner takes a dict"):
        learner_name({})


@pytest.mark.parametrize("name", ["td3", "dmpo"])
def test_policy_from_spec_rebuilds_the_policy_for_its_weights(name):
    cfg = (
        TD3Config(policy_hidden_sizes=(8, 8), action_bound=0.5, exploration_std=0.3)
        if name == "td3"
        else DMPO_CFG
    )
    learner = build_learner(cfg, 3, 2, device="cpu", seed=0)
    with torch.no_grad():  # weights far from any fresh init
        for p in learner.policy.parameters():
            p.add_(torch.randn_like(p))
    spec = json.loads(json.dumps(policy_spec(cfg, learner.policy)))  # checkpoint metadata is JSON
    rebuilt = policy_from_spec(name, spec)
    assert type(rebuilt) is type(learner.policy)
    obs = torch.randn(16, 3)
    if name == "td3":  # the exploration σ is right before the weights (and the buffer) are loaded
        torch.testing.assert_close(rebuilt(obs)[1], torch.full((16, 2), 0.15))
    rebuilt.load_state_dict(learner.policy_state())
    for got, expected in zip(rebuilt(obs), learner.policy(obs), strict=True):
        torch.testing.assert_close(got, expected, rtol=0, atol=0)
    assert rebuilt.sample_bound == learner.policy.sample_bound
    if name == "td3":
        assert rebuilt.sample_bound == 0.5 and rebuilt.exploration_std.item() == pytest.approx(0.15)


def test_policy_from_spec_rejects_an_unknown_learner():
    spec = policy_spec(TD3Config(), make_td3_networks(3, 2, TD3Config()).policy)
    with pytest.raises(DataError, match="learner 'sac' is not one this rrlfd has"):
        policy_from_spec("sac", spec)


def test_sample_actions_clips_td3_samples_to_the_bound_and_leaves_gaussian_samples_alone():
    obs = torch.randn(512, 3)
    td3_cfg = TD3Config(policy_hidden_sizes=(8,), action_bound=0.5, exploration_std=1.0)
    td3_policy = make_td3_networks(3, 2, td3_cfg).policy
    action = sample_actions(td3_policy, obs, torch.Generator().manual_seed(0))
    mean, std = td3_policy(obs)
    noise = torch.randn(mean.shape, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(action, (mean + std * noise).clamp(-0.5, 0.5))
    assert (action.abs() == 0.5).float().mean() > 0.3  # σ = 0.5 around ≈0: about 1/3 of samples clipped

    dmpo_policy = GaussianPolicy(3, 2, (8,), init_std=1.0, min_std=1e-6)
    assert dmpo_policy.sample_bound is None
    action = sample_actions(dmpo_policy, obs, torch.Generator().manual_seed(0))
    mean, std = dmpo_policy(obs)
    torch.testing.assert_close(action, mean + std * noise)
    assert action.abs().max() > 2.0  # unclipped (the critic clips; pitfall 17)


# ------------------------------------------------------------------------------------------------ state


def test_state_dict_round_trip_gives_identical_next_updates():
    cfg = dataclasses.replace(HAND_CFG, target_noise=0.2, critic_hidden_sizes=(8, 8), batch_size=16)
    learner = make_learner(cfg, seed=0)
    for i in range(2):
        learner.update(make_batch(i, batch_size=16))
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    resumed = make_learner(cfg, seed=123)  # other weights, other generator
    assert not torch.equal(flat_params(resumed.critic), flat_params(learner.critic))
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    assert resumed.num_steps == 2
    for i in range(2, 5):  # a critic-only update (the restored policy metrics), a policy update, one more
        expected, actual = learner.update(make_batch(i, batch_size=16)), resumed.update(make_batch(i, 16))
        assert actual.keys() == expected.keys()
        for name in expected:
            assert torch.equal(actual[name], expected[name]), (i, name)
    for name in ("policy", "critic", "target_policy", "target_critic"):
        assert torch.equal(flat_params(getattr(resumed, name)), flat_params(getattr(learner, name))), name
    assert torch.equal(resumed.generator.get_state(), learner.generator.get_state())


def test_load_state_dict_rejects_dmpo_states_other_versions_and_other_sizes():
    learner = make_learner()
    dmpo_state = build_learner(DMPO_CFG, HAND_OBS_DIM, HAND_ACTION_DIM, device="cpu", seed=0).state_dict()
    with pytest.raises(DataError, match="not a TD3 state"):
        learner.load_state_dict(dmpo_state)
    state = learner.state_dict()
    with pytest.raises(DataError, match="not a TD3 state of format version 1"):
        learner.load_state_dict({**state, "version": 0})
    with pytest.raises(DataError, match="does not fit these networks"):
        make_learner(obs_dim=HAND_OBS_DIM + 1).load_state_dict(state)


# ------------------------------------------------------------------------------------ training with TD3

# Small networks, RLPD's ensemble of ten LayerNorm critics (min over two), a random-action phase of 1000 steps
# (the policy starts at ≈0 and σ = 1 explores), one learner step every second env step and a policy step with
# each of them. Fewer critics or a policy step every second update get stuck more often in the local optimum
# of always moving diagonally (about 40% success); this learns 0.9-1.0 for each of seeds 0-10.
POINT_MASS_CFG = TD3Config(
    policy_hidden_sizes=(64, 64),
    critic_hidden_sizes=(64, 64),
    num_critics=10,
    critic_min_over=2,
    exploration_std=1.0,
    policy_lr=1e-3,
    critic_lr=1e-3,
    policy_delay=1,
    tau=0.05,
    discount=0.99,
    batch_size=64,
    min_replay_size=1000,
    updates_per_step=0.5,
)
POINT_MASS_STEPS = 5000
EVAL_SEEDS = range(1000, 1020)
SUCCESS_THRESHOLD = 0.8


def test_train_dmpo_with_td3_is_deterministic_under_a_seed_and_stores_clipped_actions():
    cfg = dataclasses.replace(
        TD3_PRESETS["tiny"], exploration_std=2.0, action_bound=0.5, min_replay_size=100, updates_per_step=2
    )
    runs = [train_dmpo(PointMassEnv, cfg, 200, seed=seed) for seed in (3, 3, 4)]
    assert runs[0].num_learner_steps == runs[0].learner.num_steps == 2 * 101  # two per env step from 100 on
    assert isinstance(runs[0].learner, TD3Learner)
    assert len(runs[0].episode_returns) >= 6 and runs[0].episode_returns == runs[1].episode_returns
    assert runs[0].last_metrics == runs[1].last_metrics
    for name in ("policy", "critic", "target_policy", "target_critic"):
        a, b = (flat_params(getattr(run.learner, name)) for run in runs[:2])
        assert torch.equal(a, b), name
    assert torch.equal(flat_params(runs[0].actor.policy), flat_params(runs[0].learner.policy))
    assert runs[0].last_metrics != runs[2].last_metrics
    actions = runs[0].replay.a_tm1[: len(runs[0].replay)]
    assert np.abs(actions).max() <= 0.5 and (np.abs(actions) == 0.5).mean() > 0.5  # σ = 1 clipped at 0.5


NATIVE_BF16 = pytest.mark.skipif(not cpu_has_native_bf16(), reason="this CPU emulates bf16 (slow)")


@pytest.mark.parametrize("bf16", [False, pytest.param(True, marks=NATIVE_BF16)])
def test_td3_learns_the_sparse_point_mass_task_that_random_actions_fail(bf16):
    env = PointMassEnv()
    assert random_success_rate(env, EVAL_SEEDS) < 0.2  # uniform random actions: about 5%

    cfg = dataclasses.replace(POINT_MASS_CFG, use_bf16=bf16)
    result = train_dmpo(PointMassEnv, cfg, POINT_MASS_STEPS, seed=0)
    assert result.num_learner_steps == (POINT_MASS_STEPS - POINT_MASS_CFG.min_replay_size) // 2 + 1
    episodes = run_greedy_episodes(env, result.actor, EVAL_SEEDS)
    success_rate = np.mean([e.success for e in episodes])
    assert success_rate >= SUCCESS_THRESHOLD, f"greedy success rate {success_rate:.2f}"
    assert np.mean([e.length for e in episodes]) < 15  # the goal is at most ~11 diagonal steps away


@pytest.mark.parametrize("floor", [0.0, 100.0])
def test_bc_alpha_gives_td3_plus_bc_loss_with_the_zero_residual_as_behaviour(floor):
    torch.manual_seed(0)
    cfg = TD3Config(
        policy_hidden_sizes=(8,), critic_hidden_sizes=(8,), batch_size=4, min_replay_size=4,
        policy_delay=1, bc_alpha=2.5, bc_q_floor=floor,
    )  # fmt: skip
    learner = TD3Learner(cfg, make_td3_networks(3, 2, cfg), seed=0)
    gen = torch.Generator().manual_seed(1)
    batch = Transition(
        torch.randn(4, 3, generator=gen), torch.rand(4, 2, generator=gen) * 2 - 1, torch.ones(4),
        torch.full((4,), 0.9), torch.randn(4, 3, generator=gen),
    )  # fmt: skip
    policy_before = copy.deepcopy(learner.policy)
    metrics = learner.update(batch)
    with torch.no_grad():  # the critic after its step, the policy before its step
        action = policy_before.action(batch.o_tm1)
        q = learner.critic(batch.o_tm1, action).mean(dim=0)
        scale = q.abs().mean() if floor == 0 else torch.tensor(floor)  # |Q| of a fresh critic is below 100
        expected = -2.5 / scale * q.mean() + action.square().mean()
    assert q.abs().mean() < 100
    torch.testing.assert_close(metrics["loss/policy"], expected)
    with pytest.raises(ConfigError, match="bc_alpha"):
        TD3Config(bc_alpha=0.0)
