"""DMPO losses against the rlax/distrax golden vectors (float64), plus the dual-direction checks."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from rrlfd.rl.dmpo import DMPO_PRESETS, DualValues, DualVariables, mpo_policy_loss
from rrlfd.rl.dmpo.losses import (
    action_penalty_cost,
    categorical_critic_loss,
    categorical_l2_project,
    categorical_td_loss,
    decoupled_gaussian_kl,
    e_step_weights_and_temperature_loss,
    gaussian_kl,
    kl_penalty_and_dual_loss,
    m_step_losses,
    mixture_log_probs,
    nonparametric_kl,
)

ATOL = 1e-5
D64 = torch.float64


@pytest.fixture
def golden(testdata: Path) -> dict[str, torch.Tensor]:
    with np.load(testdata / "dmpo_golden.npz") as data:
        return {k: torch.from_numpy(data[k]).to(D64) for k in data.files}


def close(actual: torch.Tensor, expected: torch.Tensor) -> None:
    assert actual.dtype == D64
    torch.testing.assert_close(actual.detach(), expected, rtol=0, atol=ATOL)


# ------------------------------------------------------------------------------------------ critic


@pytest.mark.parametrize("prefix", ["proj", "proj2"])
def test_l2_projection_matches_golden(golden, prefix):
    g = {k[len(prefix) + 1 :]: v for k, v in golden.items() if k.startswith(prefix + "_")}
    z_p = g["r"][:, None] + g["gamma"][:, None] * g["zq"]
    close(z_p, g["zp"])
    out = categorical_l2_project(z_p, g["p"], g["zq"])
    close(out, g["out"])
    close(out.sum(-1), torch.ones(8, dtype=D64))


def test_l2_projection_on_a_non_uniform_support_keeps_the_mean():
    z_q = torch.tensor([0.0, 0.1, 0.5, 1.5, 2.0], dtype=D64)
    z_p = torch.tensor([[0.05, 0.3, 1.0, 1.9, 5.0, -3.0]], dtype=D64)
    probs = torch.full((1, 6), 1 / 6, dtype=D64)
    out = categorical_l2_project(z_p, probs, z_q)
    # Mass at 0.05 splits 1:1 onto 0 and 0.1; 5.0 and -3.0 are clipped onto the end atoms.
    expected_mean = (probs * z_p.clamp(0.0, 2.0)).sum()
    close((out * z_q).sum(), expected_mean)
    close(out.sum(), torch.tensor(1.0, dtype=D64))
    close(out[0, 0], torch.tensor((0.5 + 1.0) / 6, dtype=D64))


def test_td_loss_matches_golden(golden):
    per_example = categorical_td_loss(golden["td_logits"], golden["td_target"])
    close(per_example, golden["td_loss"])
    close(per_example.mean(), golden["td_loss_mean"])


def test_critic_loss_with_one_sample_is_the_td_loss(golden):
    logits_tm1 = golden["td_logits"].clone().requires_grad_(True)
    target_logits = golden["proj_logits"].clone().requires_grad_(True)
    loss, stats = categorical_critic_loss(
        logits_tm1, golden["proj_r"], golden["proj_gamma"], target_logits[None], golden["proj_zq"]
    )
    close(loss, golden["td_loss_mean"])
    loss.backward()
    assert target_logits.grad is None  # stop-gradient on the target
    # d loss / d logits = (softmax(logits) - target) / B
    expected = (torch.softmax(golden["td_logits"], -1) - golden["td_target"]) / 8
    close(logits_tm1.grad, expected)
    close(stats.target_q, (golden["td_target"] * golden["proj_zq"]).sum(-1).mean())


def test_critic_bootstrap_is_the_mixture_of_the_sampled_distributions(golden):
    gen = torch.Generator().manual_seed(0)
    sampled_logits = torch.randn((5, 8, 51), generator=gen, dtype=D64) * 2  # [N, B, K]
    mixture = torch.softmax(sampled_logits, -1).mean(0)  # [B, K]
    close(mixture_log_probs(sampled_logits).exp(), mixture)
    zq, r, gamma = golden["proj_zq"], golden["proj_r"], golden["proj_gamma"]
    loss, _ = categorical_critic_loss(golden["td_logits"], r, gamma, sampled_logits, zq)
    target = categorical_l2_project(r[:, None] + gamma[:, None] * zq, mixture, zq)
    close(loss, categorical_td_loss(golden["td_logits"], target).mean())
    # Identical samples give the same target as one sample.
    single, _ = categorical_critic_loss(golden["td_logits"], r, gamma, golden["proj_logits"][None], zq)
    repeated, _ = categorical_critic_loss(
        golden["td_logits"], r, gamma, golden["proj_logits"].expand(4, 8, 51), zq
    )
    close(repeated, single)


# ------------------------------------------------------------------------------------------ E-step


@pytest.mark.parametrize("index", [0, 1])
def test_e_step_matches_golden(golden, index):
    q = golden["estep_q"].clone().requires_grad_(True)
    eta = golden["estep_eta"][index].clone().requires_grad_(True)
    epsilon = golden["estep_epsilon"].item()
    weights, loss = e_step_weights_and_temperature_loss(q, epsilon, eta)
    close(weights, golden["estep_weights"][index])
    close(loss, golden["estep_temp_loss"][index])
    close(nonparametric_kl(weights), golden["estep_kl_nonparametric"][index])
    loss.backward()
    close(eta.grad, golden["estep_temp_grad_eta"][index])
    assert q.grad is None  # Q carries no gradient (Acme stops it; rlax does not)
    assert not weights.requires_grad
    for b in range(q.shape[1]):  # the per-state losses of rlax
        _, loss_b = e_step_weights_and_temperature_loss(
            golden["estep_q"][:, b : b + 1], epsilon, eta.detach()
        )
        close(loss_b, golden["estep_temp_loss_per_b"][index, b])


def test_temperature_gradient_is_epsilon_minus_the_weights_kl(golden):
    eta = golden["estep_eta"][0].clone().requires_grad_(True)
    weights, loss = e_step_weights_and_temperature_loss(golden["estep_q"], 0.1, eta)
    (grad,) = torch.autograd.grad(loss, eta)
    close(grad, 0.1 - nonparametric_kl(weights).mean())


def test_action_penalty_cost_is_minus_the_l2_excess():
    actions = torch.tensor(
        [[[0.5, -0.9, 1.0], [1.5, 0.0, -3.0]], [[-1.2, 1.2, 0.0], [0.0, 0.0, 0.0]]], dtype=D64
    )  # [N=2, B=2, D=3]
    expected = torch.tensor([[0.0, -math.sqrt(0.5**2 + 2.0**2)], [-math.sqrt(2 * 0.2**2), 0.0]], dtype=D64)
    close(action_penalty_cost(actions), expected)


# ------------------------------------------------------------------------------------------ M-step


def test_gaussian_kls_match_golden(golden):
    tm, ts = golden["kl_target_mean"], golden["kl_target_std"]
    om, os_ = golden["kl_online_mean"], golden["kl_online_std"]
    close(gaussian_kl(tm, ts, om, os_), golden["kl_full"])
    close(gaussian_kl(tm, ts, om, os_), golden["kl_full_closed"])
    kl_mean, kl_std = decoupled_gaussian_kl(om, os_, tm, ts)
    close(kl_mean, golden["kl_mean"])
    close(kl_std, golden["kl_std"])
    close(gaussian_kl(tm, ts, om, ts), golden["kl_mean_closed"])


def test_m_step_losses_match_golden(golden):
    tm, ts = golden["kl_target_mean"], golden["kl_target_std"]
    om, os_ = golden["kl_online_mean"], golden["kl_online_std"]
    loss_mean, loss_std = m_step_losses(om, os_, tm, ts, golden["mstep_actions"], golden["mstep_weights"])
    close(loss_mean, golden["mstep_loss_mean"])
    close(loss_std, golden["mstep_loss_std"])


@pytest.mark.parametrize("part", ["mean", "std"])
def test_kl_penalty_and_dual_loss_match_golden(golden, part):
    kl_mean, kl_std = decoupled_gaussian_kl(
        golden["kl_online_mean"], golden["kl_online_std"], golden["kl_target_mean"], golden["kl_target_std"]
    )
    kl = {"mean": kl_mean, "std": kl_std}[part]
    close(kl.mean(0), golden[f"mstep_kl_{part}_batchmean"])
    alpha = golden[f"mstep_alpha_{part}"].expand(4).clone().requires_grad_(True)  # one value per dimension
    epsilon = golden[f"mstep_epsilon_{part}"].item()
    kl_leaf = kl.clone().requires_grad_(True)
    penalty, dual_loss = kl_penalty_and_dual_loss(kl_leaf, alpha, epsilon)
    close(penalty, golden[f"mstep_kl_penalty_{part}"])
    close(dual_loss, golden[f"mstep_alpha_loss_{part}"])
    # Stop-gradients: the penalty trains only the policy (through the KL), the dual loss only alpha.
    (grad_alpha_from_penalty,) = torch.autograd.grad(penalty, alpha, allow_unused=True)
    assert grad_alpha_from_penalty is None
    (grad_kl_from_dual,) = torch.autograd.grad(dual_loss, kl_leaf, allow_unused=True)
    assert grad_kl_from_dual is None
    (grad_alpha,) = torch.autograd.grad(dual_loss, alpha)
    close(grad_alpha, epsilon - kl.mean(0))
    for b in range(kl.shape[0]):
        penalty_b, dual_b = kl_penalty_and_dual_loss(kl[b : b + 1], alpha.detach(), epsilon)
        close(penalty_b, golden[f"mstep_kl_penalty_{part}_per_b"][b])
        close(dual_b, golden[f"mstep_alpha_loss_{part}_per_b"][b])


def _golden_policy_loss(golden, action_penalization=False):
    cfg = dataclasses.replace(
        DMPO_PRESETS["acme"],
        epsilon=golden["estep_epsilon"].item(),
        epsilon_mean=golden["mstep_epsilon_mean"].item(),
        epsilon_std=golden["mstep_epsilon_std"].item(),
        action_penalization=action_penalization,
    )
    online_mean = golden["kl_online_mean"].clone().requires_grad_(True)
    online_std = golden["kl_online_std"].clone().requires_grad_(True)
    duals = DualValues(
        temperature=golden["mstep_eta"].clone().requires_grad_(True),
        alpha_mean=golden["mstep_alpha_mean"].expand(4).clone().requires_grad_(True),
        alpha_std=golden["mstep_alpha_std"].expand(4).clone().requires_grad_(True),
        penalty_temperature=golden["mstep_eta"].clone().requires_grad_(True) if action_penalization else None,
    )
    loss, stats = mpo_policy_loss(
        online_mean,
        online_std,
        golden["kl_target_mean"],
        golden["kl_target_std"],
        golden["mstep_actions"],
        golden["estep_q"],
        duals,
        cfg,
    )
    return loss, stats, online_mean, online_std, duals, cfg


def test_mpo_policy_loss_total_and_gradients_match_golden(golden):
    loss, stats, online_mean, online_std, duals, cfg = _golden_policy_loss(golden)
    expected_policy = (
        golden["mstep_loss_mean"]
        + golden["mstep_loss_std"]
        + golden["mstep_kl_penalty_mean"]
        + golden["mstep_kl_penalty_std"]
    )
    expected_total = (
        expected_policy
        + golden["mstep_alpha_loss_mean"]
        + golden["mstep_alpha_loss_std"]
        + golden["estep_temp_loss"][0]
    )
    close(loss, expected_total)
    close(stats.loss_policy, expected_policy)
    close(stats.loss_policy_mean, golden["mstep_loss_mean"])
    close(stats.loss_temperature, golden["estep_temp_loss"][0])
    close(stats.kl_mean_rel, golden["kl_mean"].mean() / cfg.epsilon_mean)
    close(stats.kl_q_rel, golden["estep_kl_nonparametric"][0].mean() / cfg.epsilon)
    assert stats.loss_penalty_temperature is None and stats.penalty_temperature is None
    loss.backward()
    close(online_mean.grad, golden["mstep_grad_online_mean"])
    close(online_std.grad, golden["mstep_grad_online_std"])
    close(duals.temperature.grad, golden["estep_temp_grad_eta"][0])
    close(duals.alpha_mean.grad, cfg.epsilon_mean - golden["mstep_kl_mean_batchmean"])
    close(duals.alpha_std.grad, cfg.epsilon_std - golden["mstep_kl_std_batchmean"])


def test_action_penalization_adds_its_weights_and_temperature_loss(golden):
    plain, _, _, _, _, _ = _golden_policy_loss(golden, action_penalization=False)
    loss, stats, online_mean, online_std, duals, cfg = _golden_policy_loss(golden, action_penalization=True)
    cost = action_penalty_cost(golden["mstep_actions"])  # [N, B]
    assert (cost < 0).any()  # some golden actions lie outside [-1, 1]
    penalty_weights, loss_penalty = e_step_weights_and_temperature_loss(
        cost, cfg.epsilon_penalty, golden["mstep_eta"]
    )
    tm, ts = golden["kl_target_mean"], golden["kl_target_std"]
    extra_mean, extra_std = m_step_losses(
        golden["kl_online_mean"], golden["kl_online_std"], tm, ts, golden["mstep_actions"], penalty_weights
    )
    close(loss, plain + extra_mean + extra_std + loss_penalty)
    close(stats.loss_penalty_temperature, loss_penalty)
    loss.backward()
    assert duals.penalty_temperature.grad is not None and duals.penalty_temperature.grad != 0


def test_per_dimension_constraining_off_uses_one_summed_kl(golden):
    cfg = dataclasses.replace(DMPO_PRESETS["paper"], per_dim_constraining=False, action_penalization=False)
    duals = DualValues(
        temperature=torch.tensor(0.7, dtype=D64),
        alpha_mean=torch.tensor([0.5], dtype=D64),
        alpha_std=torch.tensor([2.0], dtype=D64),
        penalty_temperature=None,
    )
    args = (golden["kl_target_mean"], golden["kl_target_std"], golden["mstep_actions"], golden["estep_q"])
    loss, stats = mpo_policy_loss(golden["kl_online_mean"], golden["kl_online_std"], *args, duals, cfg)
    # With all alphas equal, sum_D alpha * mean_B KL_d equals alpha * mean_B sum_D KL: the same penalty.
    expected_penalty = golden["mstep_kl_penalty_mean"] + golden["mstep_kl_penalty_std"]
    close(stats.loss_kl_penalty, expected_penalty)
    close(stats.kl_mean_rel, golden["kl_mean"].sum(-1).mean() / cfg.epsilon_mean)


# ------------------------------------------------------------------------------------------ duals


def _dual_step(cfg, online_mean, q_values, seed=0):
    """One dual Adam step on the MPO loss; returns the duals' log values before and after."""
    gen = torch.Generator().manual_seed(seed)
    duals = DualVariables(2, cfg)
    before = {k: v.detach().clone() for k, v in duals.named_parameters()}
    target_mean = torch.zeros(16, 2)
    std = torch.full((16, 2), 0.3)
    actions = target_mean + std * torch.randn((20, 16, 2), generator=gen)
    loss, _ = mpo_policy_loss(online_mean, std, target_mean, std, actions, q_values, duals(), cfg)
    optimizer = torch.optim.Adam(duals.parameters(), lr=cfg.dual_lr)
    loss.backward()
    optimizer.step()
    duals.clamp_()
    return before, {k: v.detach().clone() for k, v in duals.named_parameters()}


def test_alpha_mean_grows_when_the_mean_kl_exceeds_its_bound_and_shrinks_below():
    cfg = DMPO_PRESETS["paper"]
    q_values = torch.randn(20, 16, generator=torch.Generator().manual_seed(1))
    far = torch.full((16, 2), 0.5)  # KL = 0.5^2 / (2 * 0.3^2) = 1.4 >> 1e-3 per dimension
    before, after = _dual_step(cfg, far, q_values)
    assert (after["log_alpha_mean"] > before["log_alpha_mean"]).all()
    before, after = _dual_step(cfg, torch.zeros(16, 2), q_values)  # KL = 0 < epsilon_mean
    assert (after["log_alpha_mean"] < before["log_alpha_mean"]).all()
    assert (after["log_alpha_std"] < before["log_alpha_std"]).all()  # online std == target std: KL = 0


def test_temperature_grows_when_the_weights_are_too_peaked_and_shrinks_when_flat():
    cfg = DMPO_PRESETS["paper"]
    spread = 20.0 * torch.randn(
        20, 16, generator=torch.Generator().manual_seed(2)
    )  # softmax(Q / 1.3) ≈ one-hot
    before, after = _dual_step(cfg, torch.zeros(16, 2), spread)
    assert after["log_temperature"] > before["log_temperature"]
    flat = torch.zeros(20, 16)  # uniform weights: KL = 0 < epsilon
    before, after = _dual_step(cfg, torch.zeros(16, 2), flat)
    assert after["log_temperature"] < before["log_temperature"]


def test_dual_variables_start_at_softplus_of_the_preset_and_respect_the_floor():
    cfg = DMPO_PRESETS["acme"]
    duals = DualVariables(3, cfg)
    values = duals()
    torch.testing.assert_close(values.temperature, torch.tensor(math.log1p(math.exp(10.0)) + 1e-8))
    torch.testing.assert_close(values.penalty_temperature, values.temperature)
    assert values.alpha_mean.shape == (3,) and values.alpha_std.shape == (3,)
    torch.testing.assert_close(values.alpha_std, torch.full((3,), 1000.0))
    with torch.no_grad():
        duals.log_alpha_mean.fill_(-30.0)
    duals.clamp_()
    assert (duals.log_alpha_mean == -18.0).all()
    assert (duals().alpha_mean > 0).all()
    no_penalty = DualVariables(
        3, dataclasses.replace(cfg, action_penalization=False, per_dim_constraining=False)
    )
    assert no_penalty.log_penalty_temperature is None and no_penalty.log_alpha_mean.shape == (1,)
