"""The TD3 learner: a critic-ensemble step every update, a policy step and a Polyak target step every d-th.

Shapes: B batch, D action dims, E critics, F observation features.
"""

from __future__ import annotations

import contextlib
import copy
from typing import Any

import torch
from torch import Tensor

from rrlfd.errors import DataError
from rrlfd.rl.optim import (
    NonfiniteGuard,
    adam,
    bf16_autocast,
    clip_gradients,
    cpu_state,
    learner_state,
    load_learner_state,
)
from rrlfd.rl.replay import Transition, checked_batch
from rrlfd.rl.td3.config import TD3Config
from rrlfd.rl.td3.networks import DeterministicPolicy, EnsembleCritic, TD3Networks

_STATE_VERSION = 1
_NETWORKS = ("policy", "critic", "target_policy", "target_critic")
"""What the resumable state holds by attribute name (``rl.optim.learner_state``)."""
_OPTIMIZERS = ("policy_optimizer", "critic_optimizer")


class TD3Learner:
    """TD3 (Fujimoto et al. 2018) with an ensemble of critics (RLPD, Ball et al. 2023) on n-step transitions.

    Each ``update(batch)`` runs, in this order:

    1. the target, under ``no_grad``: a′ = clip(μ′(o_t) + clip(ε, −c, c), ±bound) with ε ~ N(0, σ_t²)
       (target-policy smoothing), y = r_t + discount_t · min over ``critic_min_over`` critics drawn at
       random of Q′_e(o_t, a′) (``discount_t`` is the replay's full bootstrap discount γ^m·Π d), clipped to
       [``vmin``, ``vmax``] where they are set;
    2. the critic step: Σ_e mean_B (Q_e(o_tm1, a_tm1) − y)², one Adam step of all E critics;
    3. every ``policy_delay``-th update (the 2nd, 4th, ...): the policy step, −mean_{e,B} Q_e(o_tm1, μ(o_tm1))
       with the critics held (with ``bc_alpha``: −α/max(mean_B|Q̄|, ``bc_q_floor``)·mean_B Q̄ + mean_{B,D} μ²,
       TD3+BC's loss with the zero residual, the base, as the behaviour), then θ′ ← (1 − τ)θ′ + τθ for the
       policy and critics.

    An optimizer step whose loss or gradient is NaN or inf is skipped (``NonfiniteGuard``): its weights and
    Adam state stay as they were, so the Polyak step only ever mixes in finite weights.
    ``opt/nonfinite_steps`` counts the skipped steps of each update, and ``cfg.max_nonfinite_updates`` such
    updates in a row raise ``TrainingError``.

    Args:
        cfg: the TD3 settings.
        networks: the online policy and critics (moved to ``device``).
        device: where the networks and the update run.
        seed: seed of the learner's generator (smoothing noise, the critics drawn for the min).
    """

    def __init__(
        self, cfg: TD3Config, networks: TD3Networks, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.policy: DeterministicPolicy = networks.policy.to(self.device)
        self.critic: EnsembleCritic = networks.critic.to(self.device)
        self.target_policy: DeterministicPolicy = copy.deepcopy(self.policy).requires_grad_(False)
        self.target_critic: EnsembleCritic = copy.deepcopy(self.critic).requires_grad_(False)
        self.policy_optimizer = adam(self.policy.parameters(), cfg.policy_lr)
        self.critic_optimizer = adam(self.critic.parameters(), cfg.critic_lr)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.num_steps = 0
        self.nonfinite = NonfiniteGuard(cfg.max_nonfinite_updates, "td3", self.device)
        zero = torch.zeros((), device=self.device)
        # The policy's metrics from its last step, reported by every update so that their means stay means.
        self._policy_metrics = {"loss/policy": zero, "opt/grad_norm_policy": zero, "policy/action_abs": zero}

    def update(self, batch: Transition) -> dict[str, Tensor]:
        """Run one learner step on ``batch``; returns detached 0-d metrics on the learner's device.

        Raises:
            TrainingError: on the ``cfg.max_nonfinite_updates``-th update in a row with a skipped step.
        """
        o_tm1, a_tm1, r_t, discount_t, o_t = self._check_batch(batch)
        target = self._target(r_t, discount_t, o_t)
        metrics = self._critic_step(o_tm1, a_tm1, target)
        self.num_steps += 1
        if self.num_steps % self.cfg.policy_delay == 0:
            self._policy_metrics = self._policy_step(o_tm1)
            self._polyak()
        return {**metrics, **self._policy_metrics, "opt/nonfinite_steps": self.nonfinite.end_update()}

    @torch.no_grad()
    def _target(self, r_t: Tensor, discount_t: Tensor, o_t: Tensor) -> Tensor:
        """Step 1: [B] the TD target."""
        cfg, bound = self.cfg, self.cfg.action_bound
        with self._autocast():
            action = self.target_policy.action(o_t).float()  # [B, D]
        if cfg.target_noise > 0:
            noise = torch.randn(action.shape, generator=self.generator, device=self.device)
            clip = cfg.target_noise_clip * bound
            action = (action + (noise * cfg.target_noise * bound).clamp(-clip, clip)).clamp(-bound, bound)
        with self._autocast():
            q_next = self.target_critic(o_t, action).float()  # [E, B]
        members = torch.randperm(cfg.num_critics, generator=self.generator, device=self.device)
        q_min = q_next[members[: cfg.critic_min_over]].min(dim=0).values  # [B]
        target = r_t + discount_t * q_min
        if cfg.vmin is not None or cfg.vmax is not None:
            target = target.clamp(min=cfg.vmin, max=cfg.vmax)
        return target

    def _critic_step(self, o_tm1: Tensor, a_tm1: Tensor, target: Tensor) -> dict[str, Tensor]:
        """Step 2: the ensemble's squared TD error, one Adam step (if finite)."""
        with self._autocast():
            q = self.critic(o_tm1, a_tm1).float()  # [E, B]
        loss = (q - target).square().mean(dim=1).sum()
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = clip_gradients(self.critic.parameters(), self.cfg.max_grad_norm)
        self.nonfinite.step(self.critic_optimizer, loss, grad_norm)
        q = q.detach()
        return {
            "loss/critic": loss.detach(),
            "q/online_tm1": q.mean(),
            "q/target_tm1": target.mean(),
            "q/ensemble_std": q.std(dim=0).mean() if q.shape[0] > 1 else torch.zeros_like(loss),
            "opt/grad_norm_critic": grad_norm,
        }

    def _policy_step(self, o_tm1: Tensor) -> dict[str, Tensor]:
        """Step 3: ascend the critics' mean value of μ(o_tm1), the critics held; one Adam step (if finite)."""
        self.critic.requires_grad_(False)  # no critic weight gradients to compute
        try:
            with self._autocast():
                action = self.policy.action(o_tm1)  # [B, D]
                q = self.critic(o_tm1, action).float().mean(dim=0)  # [B]
            action = action.float()
            loss = -q.mean()
            if self.cfg.bc_alpha is not None:  # TD3+BC with the base as behaviour: a residual of 0
                scale = q.detach().abs().mean().clamp(min=self.cfg.bc_q_floor)
                loss = self.cfg.bc_alpha / scale * loss + action.square().mean()
        finally:
            self.critic.requires_grad_(True)
        self.policy_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = clip_gradients(self.policy.parameters(), self.cfg.max_grad_norm)
        self.nonfinite.step(self.policy_optimizer, loss, grad_norm)
        return {
            "loss/policy": loss.detach(),
            "opt/grad_norm_policy": grad_norm,
            "policy/action_abs": action.detach().abs().mean(),
        }

    @torch.no_grad()
    def _polyak(self) -> None:
        """θ′ ← θ′ + τ(θ − θ′) for both networks' parameters; buffers are copied."""
        pairs = [(self.target_policy, self.policy), (self.target_critic, self.critic)]
        targets = [p for target, _ in pairs for p in target.parameters()]
        sources = [p for _, online in pairs for p in online.parameters()]
        torch._foreach_lerp_(targets, sources, self.cfg.tau)
        for target, online in pairs:
            for t, s in zip(target.buffers(), online.buffers(), strict=True):
                t.copy_(s)

    def _check_batch(self, batch: Transition) -> Transition:
        return checked_batch(batch, self.device, self.policy.obs_dim, self.policy.action_dim)

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        return bf16_autocast(self.device, self.cfg.use_bf16)

    # ------------------------------------------------------------------------------------------ state

    def policy_state(self) -> dict[str, Tensor]:
        """The online policy's weights, copied to the CPU, for an actor's ``update_weights``."""
        return cpu_state(self.policy)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: networks, targets, optimizers, generator and step counts."""
        return {
            "version": _STATE_VERSION,
            **learner_state(self, _NETWORKS, _OPTIMIZERS),
            "policy_metrics": dict(self._policy_metrics),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()`` (from a learner with the same config).

        Raises:
            DataError: the state is of another learner, format version or network size.
        """
        if state.get("version") != _STATE_VERSION or "duals" in state:
            raise DataError(
                "the learner state is not a TD3 state of format version 1; resume it with the learner and "
                "the rrlfd version that wrote it."
            )
        load_learner_state(self, state, _NETWORKS, _OPTIMIZERS)
        self._policy_metrics = {k: v.to(self.device) for k, v in state["policy_metrics"].items()}
