"""The DMPO learner: one gradient update of the critic, the policy and the MPO duals per batch.

Shapes: B batch, N sampled actions, D action dims, K critic atoms, F observation features.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from rrlfd.errors import DataError
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.dmpo.losses import CriticLossStats, PolicyLossStats, categorical_critic_loss, mpo_policy_loss
from rrlfd.rl.dmpo.networks import CategoricalCritic, DMPONetworks, DualVariables, GaussianPolicy
from rrlfd.rl.encoders import split_observation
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

_STATE_VERSION = 1
_NETWORKS = ("policy", "critic", "target_policy", "target_critic", "duals")
"""What the resumable state holds by attribute name (``rl.optim.learner_state``)."""
_OPTIMIZERS = ("policy_optimizer", "critic_optimizer", "dual_optimizer")

Augment = Callable[[Tensor, torch.Generator], Tensor]
"""[B, F] observations and a generator → [B, F] augmented observations."""


class _Targets(NamedTuple):
    """What the target networks give at the next observation o_t (no gradient)."""

    mean: Tensor
    """[B, D] μ′ of the target policy."""
    std: Tensor
    """[B, D] σ′ of the target policy."""
    actions: Tensor
    """[N, B, D] actions sampled from it."""
    logits: Tensor
    """[N, B, K] target critic logits for them."""
    q_values: Tensor
    """[N, B] their expected values (the E-step's Q)."""


class _CriticStep(NamedTuple):
    loss: Tensor
    """[] detached critic loss."""
    stats: CriticLossStats
    grad_norm: Tensor
    """[] global gradient norm before clipping."""


class _PolicyStep(NamedTuple):
    loss: Tensor
    """[] detached MPO loss (policy and dual terms)."""
    stats: PolicyLossStats
    mean: Tensor
    """[B, D] detached μ of the online policy."""
    std: Tensor
    """[B, D] detached σ of the online policy."""
    grad_norm: Tensor | None
    """[] global gradient norm before clipping; None when the policy was held."""


class DMPOLearner:
    """Distributional MPO learner (Abdolmaleki et al. 2018; Acme ``acme/agents/tf/dmpo/learning.py``).

    Each ``update(batch)`` runs, in this order:

    1. targets under ``no_grad``: the target policy at the *next* observation o_t, N actions sampled from it,
       and the target critic's distributions for them (used both for the critic bootstrap and as the E-step's
       Q-values, as in Acme's TF DMPO, docs/original.md, pitfall 19);
    2. the critic step: categorical TD loss against the projected mixture, clipped to ``max_grad_norm``;
    3. the policy step: MPO loss with the online policy at o_t (behind a shared encoder: the target
       encoder's features of o_t, as in Acme), clipped to ``max_grad_norm``;
    4. the dual step: temperatures and multipliers (not clipped), then clamped to the log-space floor;
    5. the target sync: hard copies when the step count reaches a multiple of ``target_update_period``.

    An optimizer step whose loss or gradient is NaN or inf is skipped (``NonfiniteGuard``): its weights and
    Adam state stay as they were, so the target sync only ever copies finite weights. ``opt/nonfinite_steps``
    counts the skipped steps of each update, and ``cfg.max_nonfinite_updates`` such updates in a row raise
    ``TrainingError``.

    The targets are copies of the online networks at construction, so with P = ``target_update_period``
    learner step k uses the online weights from the start of step P·⌊k/P⌋: the same as Acme, which copies at
    the start of step k when k % P == 0 (step 0 included). If the online weights are changed after
    construction but before the first update (e.g. loaded from a checkpoint), call ``sync_targets()``.

    With ``cfg.compile`` the network part of step 1 and the forward passes of the two losses (with their
    backward) run as ``torch.compile`` graphs, built at the first update; the noise is drawn from the same
    generator outside them, and the optimizer steps, the clipping and the target sync stay eager.

    Args:
        cfg: the DMPO settings.
        networks: the online policy and critic (moved to ``device``).
        device: where the networks and the update run (``cpu`` or ``cuda``).
        seed: seed of the learner's own generator for the sampled actions.
        augment: applied to o_tm1 and o_t of every batch, drawing from the learner's generator (DrQ's random
            shift of the pixel columns, ``rrlfd.rl.encoders.random_shift``); None: no augmentation.
    """

    def __init__(
        self,
        cfg: DMPOConfig,
        networks: DMPONetworks,
        device: torch.device | str = "cpu",
        seed: int = 0,
        augment: Augment | None = None,
    ) -> None:
        self.cfg, self.augment = cfg, augment
        self.device = torch.device(device)
        self.policy: GaussianPolicy = networks.policy.to(self.device)  # or an EncodedPolicy (pixels)
        self.critic: CategoricalCritic = networks.critic.to(self.device)  # or an EncodedCritic
        self.target_policy: GaussianPolicy = copy.deepcopy(self.policy).requires_grad_(False)
        self.target_critic: CategoricalCritic = copy.deepcopy(self.critic).requires_grad_(False)
        # Encoded networks (pixels): o_t goes through the target encoder once, for the targets and the
        # policy loss, as in Acme; flat networks are their own heads.
        self._target_observation, self._target_critic_head = split_observation(self.target_critic)
        self._target_policy_head = split_observation(self.target_policy)[1]
        self._policy_head = split_observation(self.policy)[1]
        self.duals = DualVariables(self.policy.action_dim, cfg).to(self.device)
        self.policy_optimizer = adam(self.policy.parameters(), cfg.policy_lr)
        self.critic_optimizer = adam(self.critic.parameters(), cfg.critic_lr)
        self.dual_optimizer = adam(self.duals.parameters(), cfg.dual_lr)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.num_steps = 0
        self.nonfinite = NonfiniteGuard(cfg.max_nonfinite_updates, "dmpo", self.device)
        if cfg.compile:
            # Instance attributes shadow the eager methods; the noise and the optimizer steps stay outside.
            self._target_pass = torch.compile(self._target_pass, dynamic=False)
            self._critic_loss = torch.compile(self._critic_loss, dynamic=False)
            self._policy_loss = torch.compile(self._policy_loss, dynamic=False)

    # ------------------------------------------------------------------------------------------ update

    def update(self, batch: Transition) -> dict[str, Tensor]:
        """Run one learner step on ``batch``.

        Args:
            batch: B transitions (on any device; moved to the learner's), ``discount_t`` being the full
                bootstrap discount.

        Returns:
            Metrics as detached 0-d tensors on the learner's device (no host sync here), with names
            ``loss/...``, ``dual/...``, ``kl/...``, ``q/...``, ``policy/...``, ``opt/...``.

        Raises:
            TrainingError: on the ``cfg.max_nonfinite_updates``-th update in a row with a skipped step.
        """
        o_tm1, a_tm1, r_t, discount_t, o_t = self._check_batch(batch)
        if self.augment is not None:
            o_tm1, o_t = self.augment(o_tm1, self.generator), self.augment(o_t, self.generator)
        train_policy = self.num_steps >= self.cfg.critic_warmup_steps  # a burn-in holds the policy and duals
        x_t = self._encode_next(o_t)
        targets = self._targets(x_t)
        critic = self._critic_step(o_tm1, a_tm1, r_t, discount_t, targets)
        policy = self._policy_step(x_t, targets, train_policy)
        if train_policy:
            self._dual_step(policy.loss)
        self._target_sync()
        return {**_metrics(targets, critic, policy), "opt/nonfinite_steps": self.nonfinite.end_update()}

    def _encode_next(self, o_t: Tensor) -> Tensor:
        """[B, F] → the input of the heads at o_t: the target encoder's features (no gradient), or o_t."""
        if self._target_observation is None:
            return o_t
        with torch.no_grad(), self._autocast():
            return self._target_observation(o_t).float()

    def _targets(self, o_t: Tensor) -> _Targets:
        """Step 1, under ``no_grad``: π′(·|o_t), N actions a_j ~ π′ and Z′(o_t, a_j)."""
        shape = (self.cfg.num_samples, o_t.shape[0], self.policy.action_dim)
        noise = torch.randn(shape, generator=self.generator, device=self.device, dtype=o_t.dtype)  # [N, B, D]
        with torch.no_grad():
            return self._target_pass(o_t, noise)

    def _target_pass(self, o_t: Tensor, noise: Tensor) -> _Targets:
        """The network part of step 1 (compiled with ``cfg.compile``); ``noise`` is [N, B, D], N(0, 1)."""
        with self._autocast():
            mean, std = self._target_policy_head(o_t)  # [B, D] each
            actions = mean + std * noise  # [N, B, D]
            logits = self._target_critic_head.forward_tiled(o_t, actions)  # [N, B, K]
        q_values = self._target_critic_head.mean(logits)  # [N, B]
        return _Targets(mean, std, actions, logits, q_values)

    def _critic_step(
        self, o_tm1: Tensor, a_tm1: Tensor, r_t: Tensor, discount_t: Tensor, targets: _Targets
    ) -> _CriticStep:
        """Step 2: the categorical TD loss against the projected mixture; one clipped Adam step if finite."""
        loss, stats = self._critic_loss(o_tm1, a_tm1, r_t, discount_t, targets.logits)
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = self._clip_gradients(self.critic.parameters())
        self.nonfinite.step(self.critic_optimizer, loss, grad_norm)
        return _CriticStep(loss.detach(), stats, grad_norm)

    def _critic_loss(
        self, o_tm1: Tensor, a_tm1: Tensor, r_t: Tensor, discount_t: Tensor, target_logits: Tensor
    ) -> tuple[Tensor, CriticLossStats]:
        """The forward part of step 2 (compiled with ``cfg.compile``)."""
        with self._autocast():
            logits_tm1 = self.critic(o_tm1, a_tm1)  # [B, K]
        return categorical_critic_loss(logits_tm1, r_t, discount_t, target_logits, self.critic.atoms)

    def _policy_step(self, o_t: Tensor, targets: _Targets, train: bool) -> _PolicyStep:
        """Step 3: the MPO loss with the online policy at o_t; with ``train``, a clipped Adam step if finite.

        The one backward of the MPO loss also fills the duals' gradients (its stop-gradients keep the policy
        and the dual terms apart); ``_dual_step`` applies them. Without ``train`` (the critic burn-in) the
        loss only feeds the metrics and ``grad_norm`` is None.
        """
        loss, stats, mean, std = self._policy_loss(o_t, targets)
        grad_norm = None
        if train:
            self.policy_optimizer.zero_grad(set_to_none=True)
            self.dual_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = self._clip_gradients(self.policy.parameters())
            self.nonfinite.step(self.policy_optimizer, loss, grad_norm)
        return _PolicyStep(loss.detach(), stats, mean.detach(), std.detach(), grad_norm)

    def _policy_loss(self, o_t: Tensor, targets: _Targets) -> tuple[Tensor, PolicyLossStats, Tensor, Tensor]:
        """The forward part of step 3 (compiled with ``cfg.compile``): the loss, its stats, μ and σ."""
        with self._autocast():
            mean, std = self._policy_head(o_t)  # [B, D] each
        loss, stats = mpo_policy_loss(
            mean, std, targets.mean, targets.std, targets.actions, targets.q_values, self.duals(), self.cfg
        )
        return loss, stats, mean, std

    def _dual_step(self, loss: Tensor) -> None:
        """Step 4: one Adam step of the temperatures and multipliers (unclipped) if finite, then their floor.

        Args:
            loss: [] the MPO loss whose backward (in ``_policy_step``) filled the duals' gradients.
        """
        grad_norm = clip_gradients(self.duals.parameters(), None)
        if self.nonfinite.step(self.dual_optimizer, loss, grad_norm):
            self.duals.clamp_()

    def _target_sync(self) -> None:
        """Step 5: count the step and copy into the targets at each multiple of ``target_update_period``.

        The copy made at construction served steps 0 ... period - 1.
        """
        self.num_steps += 1
        if self.num_steps % self.cfg.target_update_period == 0:
            self.sync_targets()

    def _check_batch(self, batch: Transition) -> Transition:
        return checked_batch(batch, self.device, self.policy.obs_dim, self.policy.action_dim)

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        return bf16_autocast(self.device, self.cfg.use_bf16)

    def _clip_gradients(self, parameters: Iterable[nn.Parameter]) -> Tensor:
        return clip_gradients(parameters, self.cfg.max_grad_norm)

    # ------------------------------------------------------------------------------------------ state

    @torch.no_grad()
    def sync_targets(self) -> None:
        """Copy the online policy and critic (parameters and buffers) into the target networks."""
        # One multi-tensor copy in place of load_state_dict's per-key checks and copies.
        pairs = [(self.target_policy, self.policy), (self.target_critic, self.critic)]
        targets = [t for target, _ in pairs for t in (*target.parameters(), *target.buffers())]
        sources = [t for _, online in pairs for t in (*online.parameters(), *online.buffers())]
        torch._foreach_copy_(targets, sources)

    def policy_state(self) -> dict[str, Tensor]:
        """The online policy's weights, copied to the CPU, for an actor's ``update_weights``."""
        return cpu_state(self.policy)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: networks, targets, duals, optimizers, generator and step counts."""
        return {"version": _STATE_VERSION, **learner_state(self, _NETWORKS, _OPTIMIZERS)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()`` (from a learner with the same config and network sizes).

        Raises:
            DataError: if the state is of another format version or does not fit the networks.
        """
        if "duals" not in state:
            raise DataError(
                "the learner state is not a DMPO state (it has no dual variables); resume it with "
                "the learner that wrote it (`--learner`)."
            )
        if state.get("version") != _STATE_VERSION:
            raise DataError(
                f"learner state has format version {state.get('version')!r}, expected {_STATE_VERSION}; "
                "it was written by another rrlfd version."
            )
        load_learner_state(self, state, _NETWORKS, _OPTIMIZERS)


def _metrics(targets: _Targets, critic: _CriticStep, policy: _PolicyStep) -> dict[str, Tensor]:
    """The named metrics of one update (None values left out)."""
    stats = policy.stats
    metrics = {
        "loss/critic": critic.loss,
        "loss/policy": stats.loss_policy,
        "loss/policy_mean": stats.loss_policy_mean,
        "loss/policy_std": stats.loss_policy_std,
        "loss/kl_penalty": stats.loss_kl_penalty,
        "loss/alpha": stats.loss_alpha,
        "loss/temperature": stats.loss_temperature,
        "loss/penalty_temperature": stats.loss_penalty_temperature,
        "dual/temperature": stats.temperature,
        "dual/penalty_temperature": stats.penalty_temperature,
        "dual/alpha_mean": stats.alpha_mean,
        "dual/alpha_std": stats.alpha_std,
        "kl/q_rel": stats.kl_q_rel,
        "kl/mean_rel": stats.kl_mean_rel,
        "kl/std_rel": stats.kl_std_rel,
        "q/mean": targets.q_values.mean(),
        "q/min": stats.q_min,
        "q/max": stats.q_max,
        "q/online_tm1": critic.stats.q_tm1,
        "q/target_tm1": critic.stats.target_q,
        "policy/std_mean": policy.std.mean(),
        "policy/std_min": stats.std_min,
        "policy/std_max": stats.std_max,
        "policy/mean_abs": policy.mean.abs().mean(),
        "policy/out_of_bound_rate": stats.out_of_bound_rate,
        "opt/grad_norm_critic": critic.grad_norm,
        "opt/grad_norm_policy": policy.grad_norm,
    }
    return {name: value for name, value in metrics.items() if value is not None}
