"""DMPO losses as pure functions: the categorical critic loss and the MPO policy loss.

Shapes: B batch, N sampled actions, D action dims, K critic atoms.

The formulas follow Acme's TF DMPO (``acme/tf/losses/mpo.py``, ``acme/tf/losses/distributional.py``,
``acme/agents/tf/dmpo/learning.py``); the golden vectors in ``tests/testdata/dmpo_golden.npz`` (made with rlax
and distrax) pin the numbers. Every function works in the dtype of its inputs (the tests run in float64).
Each loss returns ``(loss, stats)`` with ``stats`` a NamedTuple of detached 0-d tensors.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

if TYPE_CHECKING:
    from rrlfd.rl.dmpo.config import DMPOConfig

ACTION_PENALTY_BOUND = 1.0
"""MO-MPO penalizes sampled actions outside [-1, 1]^D (hard-coded in Acme: actions must be normalized)."""
_HALF_LOG_TWO_PI = 0.5 * math.log(2.0 * math.pi)


# ----------------------------------------------------------------------------------------- critic


class CriticLossStats(NamedTuple):
    """Diagnostics of the critic loss (detached 0-d tensors)."""

    q_tm1: Tensor
    """Mean over B of the online critic's expected value at (o_tm1, a_tm1)."""
    target_q: Tensor
    """Mean over B of the expected value of the projected target distribution."""


def categorical_l2_project(z_p: Tensor, probs: Tensor, z_q: Tensor) -> Tensor:
    """Project the distribution (z_p, probs) onto the support z_q (the L2 / Cramér projection of C51).

    Each source atom is clipped into [z_q[0], z_q[-1]] and its mass split between the two neighbouring support
    atoms in proportion to (1 - |z - z_q[j]| / spacing)₊, i.e. linearly. The support may be non-uniform
    (increasing). Equal to Acme's ``l2_project`` but with [B, Kp] work instead of [B, K, Kp].

    Args:
        z_p: [B, Kp] source atoms (for a TD target, r + γ·z).
        probs: [B, Kp] source probabilities; rows sum to 1.
        z_q: [K] target support, increasing.

    Returns:
        [B, K] projected probabilities; rows sum to 1.
    """
    num_atoms = z_q.shape[0]
    z = z_p.clamp(z_q[0], z_q[-1])  # [B, Kp]
    upper = torch.searchsorted(z_q, z.contiguous(), right=True).clamp(1, num_atoms - 1)  # [B, Kp]
    lower = upper - 1  # [B, Kp], z_q[lower] <= z <= z_q[upper]
    z_lower = z_q[lower]  # [B, Kp]
    upper_share = (z - z_lower) / (z_q[upper] - z_lower)  # [B, Kp], in [0, 1]
    out = torch.zeros(z_p.shape[0], num_atoms, dtype=probs.dtype, device=probs.device)  # [B, K]
    out.scatter_add_(1, lower, probs * (1.0 - upper_share))
    out.scatter_add_(1, upper, probs * upper_share)
    return out


def categorical_td_loss(logits_tm1: Tensor, target_probs: Tensor) -> Tensor:
    """Cross-entropy from the projected target distribution to the online critic.

    Args:
        logits_tm1: [B, K] online critic logits for (o_tm1, a_tm1).
        target_probs: [B, K] target distribution projected onto the atoms; rows sum to 1 (treated as given).

    Returns:
        [B] loss for each example (the caller takes the mean).
    """
    return -(target_probs * F.log_softmax(logits_tm1, dim=-1)).sum(-1)


def mixture_log_probs(logits: Tensor) -> Tensor:
    """Log-probabilities of the equal-weight mixture of N categorical distributions.

    Acme's DMPO bootstraps from this mixture over the N target-policy samples: logsumexp over N of the
    per-sample log-softmax (Acme leaves out the -log N, which the softmax later removes).

    Args:
        logits: [N, B, K] logits of the N distributions.

    Returns:
        [B, K] log-probabilities of the mixture.
    """
    return torch.logsumexp(F.log_softmax(logits, dim=-1), dim=0) - math.log(logits.shape[0])


def categorical_mean(logits: Tensor, atoms: Tensor) -> Tensor:
    """Expected value of categorical distributions over ``atoms``.

    Args:
        logits: [..., K] logits.
        atoms: [K] atom values.

    Returns:
        [...] expected values.
    """
    return (F.softmax(logits, dim=-1) * atoms).sum(-1)


def categorical_critic_loss(
    logits_tm1: Tensor, r_t: Tensor, discount_t: Tensor, target_logits_t: Tensor, atoms: Tensor
) -> tuple[Tensor, CriticLossStats]:
    """Distributional TD loss of DMPO: bootstrap from the mixture over the N sampled next actions.

    The target is the projection of r_t + discount_t·z onto ``atoms``, z distributed as the mixture of the
    target critic's N distributions at the next state; no gradient flows into it.

    Args:
        logits_tm1: [B, K] online critic logits at (o_tm1, a_tm1).
        r_t: [B] n-step returns.
        discount_t: [B] full bootstrap discounts (γ^n·Π d; zero at a termination).
        target_logits_t: [N, B, K] target critic logits at (o_t, a_j), a_j ~ target policy.
        atoms: [K] critic support.

    Returns:
        The mean loss over B, and stats.
    """
    with torch.no_grad():
        target_probs_t = mixture_log_probs(target_logits_t).exp()  # [B, K]
        z_t = r_t[:, None] + discount_t[:, None] * atoms  # [B, K]
        target_probs = categorical_l2_project(z_t, target_probs_t, atoms)  # [B, K]
    loss = categorical_td_loss(logits_tm1, target_probs).mean()
    stats = CriticLossStats(
        q_tm1=categorical_mean(logits_tm1.detach(), atoms).mean(),
        target_q=(target_probs * atoms).sum(-1).mean(),
    )
    return loss, stats


# ------------------------------------------------------------------------------------------ duals


class DualValues(NamedTuple):
    """The MPO dual variables after projection (softplus(log x) + 1e-8)."""

    temperature: Tensor
    """[] η of the E-step."""
    alpha_mean: Tensor
    """[D] (or [1]) multipliers of the mean constraint."""
    alpha_std: Tensor
    """[D] (or [1]) multipliers of the std constraint."""
    penalty_temperature: Tensor | None
    """[] temperature of the action-penalization objective (None when it is off)."""


# ----------------------------------------------------------------------------------------- E-step


def e_step_weights_and_temperature_loss(
    q_values: Tensor, epsilon: float, temperature: Tensor
) -> tuple[Tensor, Tensor]:
    """Weights of the non-parametric policy and the temperature's dual loss.

    w = softmax_N(Q/η) and L_η = η·(ε + mean_B logsumexp_N(Q/η) − log N); Q and w carry no gradient, η does.

    Args:
        q_values: [N, B] values of the sampled actions (for MO-MPO, the action costs).
        epsilon: ε, the KL bound between the non-parametric and the target policy.
        temperature: [] η > 0 (already projected, e.g. softplus(log η) + 1e-8).

    Returns:
        [N, B] weights (columns sum to 1) and the [] temperature loss.
    """
    tempered_q = q_values.detach() / temperature  # [N, B]
    weights = F.softmax(tempered_q, dim=0).detach()  # [N, B]
    log_num_samples = math.log(q_values.shape[0])
    loss_temperature = temperature * (epsilon + torch.logsumexp(tempered_q, dim=0).mean() - log_num_samples)
    return weights, loss_temperature


def nonparametric_kl(weights: Tensor) -> Tensor:
    """KL(w ‖ uniform) of the E-step weights, the diagnostic Acme logs (as ``kl_q_rel`` after dividing by ε).

    Args:
        weights: [N, B] weights; columns sum to 1.

    Returns:
        [B] KL per state.
    """
    return torch.xlogy(weights, weights.shape[0] * weights).sum(0)


def action_penalty_cost(actions: Tensor, bound: float = ACTION_PENALTY_BOUND) -> Tensor:
    """MO-MPO action-penalization objective: −‖a − clip(a, −bound, bound)‖₂, zero inside the box.

    Args:
        actions: [N, B, D] sampled actions.
        bound: half-width of the allowed box.

    Returns:
        [N, B] cost (≤ 0), used like a Q-value with its own temperature.
    """
    return -torch.linalg.vector_norm(actions - actions.clamp(-bound, bound), dim=-1)


class EStep(NamedTuple):
    """The E-step's parts (``mpo_e_step``)."""

    weights: Tensor
    """[N, B] weights of the sampled actions (columns sum to 1, or to 2 with action penalization)."""
    loss_temperature: Tensor
    """[] dual loss of the temperature η."""
    loss_penalty_temperature: Tensor | None
    """[] dual loss of the action-penalization temperature (None when it is off)."""
    kl_q: Tensor
    """[B] KL(w ‖ uniform) of the value weights alone (``nonparametric_kl``)."""


def mpo_e_step(q_values: Tensor, actions: Tensor, duals: DualValues, cfg: DMPOConfig) -> EStep:
    """Re-weight the sampled actions by their values and, with MO-MPO, by their out-of-bound cost.

    Reads ``epsilon``, ``epsilon_penalty`` and ``action_penalization`` from ``cfg``. With action penalization
    the weights are the sum of the value weights and the penalty weights, each a softmax over N with its own
    temperature.

    Args:
        q_values: [N, B] values of the sampled actions (no gradient flows into them).
        actions: [N, B, D] the sampled actions (no gradient).
        duals: the projected dual variables (``temperature``, ``penalty_temperature``).
        cfg: the DMPO settings.

    Returns:
        The weights, the temperature losses and the weights' KL.

    Raises:
        ValueError: if action penalization is on but ``duals.penalty_temperature`` is None.
    """
    weights, loss_temperature = e_step_weights_and_temperature_loss(q_values, cfg.epsilon, duals.temperature)
    kl_q = nonparametric_kl(weights)  # [B]
    loss_penalty_temperature = None
    if cfg.action_penalization:
        if duals.penalty_temperature is None:
            raise ValueError("action penalization is on but `duals.penalty_temperature` is None.")
        penalty_weights, loss_penalty_temperature = e_step_weights_and_temperature_loss(
            action_penalty_cost(actions), cfg.epsilon_penalty, duals.penalty_temperature
        )
        weights = weights + penalty_weights  # [N, B], columns now sum to 2
    return EStep(weights, loss_temperature, loss_penalty_temperature, kl_q)


# ----------------------------------------------------------------------------------------- M-step


def gaussian_kl(mean_1: Tensor, std_1: Tensor, mean_2: Tensor, std_2: Tensor) -> Tensor:
    """Per-dimension KL(N(mean_1, std_1²) ‖ N(mean_2, std_2²)).

    Args:
        mean_1: [B, D] mean of the first distribution (in MPO: the target policy).
        std_1: [B, D] its standard deviation.
        mean_2: [B, D] mean of the second distribution (in MPO: the online or a decoupled policy).
        std_2: [B, D] its standard deviation.

    Returns:
        [B, D] KL of each dimension.
    """
    return (
        torch.log(std_2 / std_1)
        + (std_1.square() + (mean_1 - mean_2).square()) / (2.0 * std_2.square())
        - 0.5
    )


def decoupled_gaussian_kl(
    online_mean: Tensor, online_std: Tensor, target_mean: Tensor, target_std: Tensor
) -> tuple[Tensor, Tensor]:
    """KLs from the target policy to the two decoupled online policies, per dimension.

    Args:
        online_mean: [B, D] μ of the online policy.
        online_std: [B, D] σ of the online policy.
        target_mean: [B, D] μ′ of the target policy.
        target_std: [B, D] σ′ of the target policy.

    Returns:
        [B, D] KL(N(μ′, σ′) ‖ N(μ, σ′)) (the mean's change) and [B, D] KL(N(μ′, σ′) ‖ N(μ′, σ)) (the std's).
    """
    kl_mean = (target_mean - online_mean).square() / (2.0 * target_std.square())
    kl_std = gaussian_kl(target_mean, target_std, target_mean, online_std)
    return kl_mean, kl_std


def gaussian_log_prob(actions: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Log-density of a diagonal Gaussian, summed over the action dimensions.

    Args:
        actions: [N, B, D] sampled actions.
        mean: [B, D] mean.
        std: [B, D] standard deviation.

    Returns:
        [N, B] log-densities.
    """
    z = (actions - mean) / std  # [N, B, D]
    return (-0.5 * z.square() - torch.log(std) - _HALF_LOG_TWO_PI).sum(-1)


def m_step_losses(
    online_mean: Tensor,
    online_std: Tensor,
    target_mean: Tensor,
    target_std: Tensor,
    actions: Tensor,
    weights: Tensor,
) -> tuple[Tensor, Tensor]:
    """Weighted maximum-likelihood losses of the decoupled M-step.

    L_mean = −mean_B Σ_N w·log N(a; μ, σ′) (online mean, target std) and
    L_std = −mean_B Σ_N w·log N(a; μ′, σ) (target mean, online std).

    Args:
        online_mean: [B, D] μ.
        online_std: [B, D] σ.
        target_mean: [B, D] μ′.
        target_std: [B, D] σ′.
        actions: [N, B, D] the sampled actions.
        weights: [N, B] E-step weights (no gradient).

    Returns:
        The [] mean loss and the [] std loss.
    """
    loss_mean = -(weights * gaussian_log_prob(actions, online_mean, target_std)).sum(0).mean()
    loss_std = -(weights * gaussian_log_prob(actions, target_mean, online_std)).sum(0).mean()
    return loss_mean, loss_std


def kl_penalty_and_dual_loss(kl: Tensor, alpha: Tensor, epsilon: float) -> tuple[Tensor, Tensor]:
    """Lagrangian terms of one KL constraint, with the stop-gradients that split policy and dual.

    penalty = Σ_D sg(α)·mean_B KL trains the policy; dual = Σ_D α·(ε − sg(mean_B KL)) trains α.

    Args:
        kl: [B, D] KL per state and dimension ([B, 1] when the dimensions share one constraint).
        alpha: [D] (or [1]) Lagrange multipliers, already projected (> 0).
        epsilon: the KL bound per dimension.

    Returns:
        The [] penalty and the [] dual loss.
    """
    mean_kl = kl.mean(0)  # [D]
    penalty = (alpha.detach() * mean_kl).sum()
    dual_loss = (alpha * (epsilon - mean_kl.detach())).sum()
    return penalty, dual_loss


class KLConstraints(NamedTuple):
    """The M-step's KL constraints on the mean and on the std (``kl_constraint_losses``)."""

    kl_mean: Tensor
    """[B, D] (or [B, 1]) KL(N(μ′, σ′) ‖ N(μ, σ′)), detached."""
    kl_std: Tensor
    """[B, D] (or [B, 1]) KL(N(μ′, σ′) ‖ N(μ′, σ)), detached."""
    penalty_mean: Tensor
    """[] Σ_D sg(α_mean)·mean_B KL_mean (trains the policy)."""
    penalty_std: Tensor
    """[] Σ_D sg(α_std)·mean_B KL_std (trains the policy)."""
    loss_alpha_mean: Tensor
    """[] dual loss of the mean multipliers."""
    loss_alpha_std: Tensor
    """[] dual loss of the std multipliers."""


def kl_constraint_losses(
    online_mean: Tensor,
    online_std: Tensor,
    target_mean: Tensor,
    target_std: Tensor,
    duals: DualValues,
    cfg: DMPOConfig,
) -> KLConstraints:
    """Penalties and dual losses of the decoupled KL constraints, per dimension or summed over D.

    Reads ``epsilon_mean``, ``epsilon_std`` and ``per_dim_constraining`` from ``cfg``.

    Args:
        online_mean: [B, D] μ.
        online_std: [B, D] σ.
        target_mean: [B, D] μ′ (no gradient).
        target_std: [B, D] σ′ (no gradient).
        duals: the projected dual variables (``alpha_mean``, ``alpha_std``: [D], or [1] when summed).
        cfg: the DMPO settings.

    Returns:
        The KLs, the penalties and the dual losses.
    """
    kl_mean, kl_std = decoupled_gaussian_kl(online_mean, online_std, target_mean, target_std)  # [B, D] each
    if not cfg.per_dim_constraining:
        kl_mean, kl_std = kl_mean.sum(-1, keepdim=True), kl_std.sum(-1, keepdim=True)  # [B, 1] each
    penalty_mean, loss_alpha_mean = kl_penalty_and_dual_loss(kl_mean, duals.alpha_mean, cfg.epsilon_mean)
    penalty_std, loss_alpha_std = kl_penalty_and_dual_loss(kl_std, duals.alpha_std, cfg.epsilon_std)
    return KLConstraints(
        kl_mean.detach(), kl_std.detach(), penalty_mean, penalty_std, loss_alpha_mean, loss_alpha_std
    )


class PolicyLossStats(NamedTuple):
    """Diagnostics of the MPO policy loss (detached 0-d tensors; None where a part is switched off)."""

    loss_policy: Tensor
    """What trains the policy: L_mean + L_std + KL penalties (not the total loss)."""
    loss_policy_mean: Tensor
    """L_mean, the weighted NLL with the online mean and the target std."""
    loss_policy_std: Tensor
    """L_std, the weighted NLL with the target mean and the online std."""
    loss_kl_penalty: Tensor
    """Σ_D sg(α)·KL for the mean and the std constraints."""
    loss_alpha: Tensor
    """Dual losses of the mean and std multipliers."""
    loss_temperature: Tensor
    """Dual loss of the E-step temperature."""
    loss_penalty_temperature: Tensor | None
    """Dual loss of the action-penalization temperature."""
    temperature: Tensor
    penalty_temperature: Tensor | None
    alpha_mean: Tensor
    """Mean over D of the mean multipliers."""
    alpha_std: Tensor
    """Mean over D of the std multipliers."""
    kl_q_rel: Tensor
    """Mean KL(w ‖ uniform) / ε; about 1 once the temperature has adapted."""
    kl_mean_rel: Tensor
    """Mean KL of the mean / ε_mean; about 1 while the constraint binds."""
    kl_std_rel: Tensor
    """Mean KL of the std / ε_std."""
    q_min: Tensor
    """Mean over B of the smallest Q among the N samples."""
    q_max: Tensor
    """Mean over B of the largest Q among the N samples."""
    std_min: Tensor
    """Mean over B of the online policy's smallest σ."""
    std_max: Tensor
    """Mean over B of the online policy's largest σ."""
    out_of_bound_rate: Tensor
    """Fraction of sampled actions with some dimension outside [-1, 1]."""


def mpo_policy_loss(
    online_mean: Tensor,
    online_std: Tensor,
    target_mean: Tensor,
    target_std: Tensor,
    actions: Tensor,
    q_values: Tensor,
    duals: DualValues,
    cfg: DMPOConfig,
) -> tuple[Tensor, PolicyLossStats]:
    """MPO loss with decoupled Gaussian M-step, per-dimension KL constraints and action penalization.

    Reads ``epsilon``, ``epsilon_penalty``, ``epsilon_mean``, ``epsilon_std``, ``action_penalization`` and
    ``per_dim_constraining`` from ``cfg``. The scalar returned is
    L_mean + L_std + penalty_mean + penalty_std + dual_mean + dual_std + L_η (+ L_η_penalty); thanks to the
    stop-gradients its gradient trains the policy through the first four terms and the duals through the rest.
    The parts: the E-step (``mpo_e_step``), the decoupled M-step (``m_step_losses``) and its KL constraints
    (``kl_constraint_losses``).

    Args:
        online_mean: [B, D] μ of the online policy (with gradient).
        online_std: [B, D] σ of the online policy (with gradient).
        target_mean: [B, D] μ′ of the target policy.
        target_std: [B, D] σ′ of the target policy.
        actions: [N, B, D] actions sampled from the target policy.
        q_values: [N, B] their values (no gradient flows into them).
        duals: the projected dual variables.
        cfg: the DMPO settings.

    Returns:
        The [] total loss, and stats.
    """
    actions = actions.detach()
    target_mean, target_std = target_mean.detach(), target_std.detach()
    e_step = mpo_e_step(q_values, actions, duals, cfg)
    loss_policy_mean, loss_policy_std = m_step_losses(
        online_mean, online_std, target_mean, target_std, actions, e_step.weights
    )
    kl = kl_constraint_losses(online_mean, online_std, target_mean, target_std, duals, cfg)

    loss_policy = loss_policy_mean + loss_policy_std + kl.penalty_mean + kl.penalty_std
    loss_dual = kl.loss_alpha_mean + kl.loss_alpha_std + e_step.loss_temperature
    if e_step.loss_penalty_temperature is not None:
        loss_dual = loss_dual + e_step.loss_penalty_temperature
    loss = loss_policy + loss_dual
    m_step = (loss_policy_mean, loss_policy_std)
    return loss, _policy_loss_stats(
        loss_policy, m_step, e_step, kl, online_std, actions, q_values, duals, cfg
    )


@torch.no_grad()
def _policy_loss_stats(
    loss_policy: Tensor,
    m_step: tuple[Tensor, Tensor],
    e_step: EStep,
    kl: KLConstraints,
    online_std: Tensor,
    actions: Tensor,
    q_values: Tensor,
    duals: DualValues,
    cfg: DMPOConfig,
) -> PolicyLossStats:
    """The diagnostics of ``mpo_policy_loss`` (shapes as there); ``m_step`` is (L_mean, L_std)."""
    loss_policy_mean, loss_policy_std = m_step

    def sg(x: Tensor | None) -> Tensor | None:
        return None if x is None else x.detach()

    q = q_values.detach()
    return PolicyLossStats(
        loss_policy=loss_policy.detach(),
        loss_policy_mean=loss_policy_mean.detach(),
        loss_policy_std=loss_policy_std.detach(),
        loss_kl_penalty=(kl.penalty_mean + kl.penalty_std).detach(),
        loss_alpha=(kl.loss_alpha_mean + kl.loss_alpha_std).detach(),
        loss_temperature=e_step.loss_temperature.detach(),
        loss_penalty_temperature=sg(e_step.loss_penalty_temperature),
        temperature=duals.temperature.detach(),
        penalty_temperature=sg(duals.penalty_temperature) if cfg.action_penalization else None,
        alpha_mean=duals.alpha_mean.detach().mean(),
        alpha_std=duals.alpha_std.detach().mean(),
        kl_q_rel=e_step.kl_q.mean() / cfg.epsilon,
        kl_mean_rel=kl.kl_mean.mean() / cfg.epsilon_mean,
        kl_std_rel=kl.kl_std.mean() / cfg.epsilon_std,
        q_min=q.min(0).values.mean(),
        q_max=q.max(0).values.mean(),
        std_min=online_std.detach().min(-1).values.mean(),
        std_max=online_std.detach().max(-1).values.mean(),
        out_of_bound_rate=(actions.abs() > ACTION_PENALTY_BOUND).any(-1).to(q.dtype).mean(),
    )
