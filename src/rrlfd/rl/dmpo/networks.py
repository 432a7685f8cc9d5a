"""DMPO's trainable parts: the Gaussian policy, the categorical critic and the MPO dual variables.

Shapes: B batch, N sampled actions, D action dims, K critic atoms, F observation features.

As in Acme 0.2.x (docs/original.md §5.4): the policy is a LayerNormMLP torso and a
``MultivariateNormalDiagHead``; the critic concatenates the observation and the action clipped to its bounds
(``CriticMultiplexer`` +
``ClipToSpec``), then a LayerNormMLP and a ``DiscreteValuedHead``. Network outputs are cast back to the dtype
of the input, so under bfloat16 autocast the losses still receive float32 tensors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rrlfd.nets.init import truncated_normal_, variance_scaling_
from rrlfd.nets.mlp import LayerNormMLP
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.dmpo.losses import DualValues, categorical_mean

HEAD_INIT_SCALE = 1e-4
"""Acme's ``MultivariateNormalDiagHead`` weights: VarianceScaling(1e-4), so the initial mean ≈ 0."""
MIN_LOG_DUAL = -18.0
"""Floor of the dual variables in log space (Acme's ``_MIN_LOG_TEMPERATURE`` / ``_MIN_LOG_ALPHA``)."""
DUAL_EPS = 1e-8
"""Added after the softplus so that no dual variable reaches zero (Acme's ``_MPO_FLOAT_EPSILON``)."""
TILED_CHUNK_ELEMENTS = 1 << 18
"""Activations (rows × widest layer) per chunk of ``CategoricalCritic.forward_tiled``: 1 MiB in float32."""
_SOFTPLUS_ZERO = math.log(2.0)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian policy: a LayerNormMLP torso and Acme's ``MultivariateNormalDiagHead``.

    mean = Linear(D) and σ = softplus(Linear(D))·σ₀/softplus(0) + σ_min. Both head layers start with
    VarianceScaling(1e-4) weights and zero biases, so at initialization the mean is about 0 and σ about σ₀ in
    every dimension.

    Args:
        obs_dim: F.
        action_dim: D.
        hidden_sizes: torso layer sizes (none: the head alone).
        init_std: σ₀.
        min_std: σ_min.
        torso: ``layernorm`` (Acme's LayerNormMLP) or ``tanh`` (Linear → tanh layers).
    """

    sample_bound: float | None = None
    """Actors store the sample unclipped (the critic clips it to the action bounds; pitfall 17)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        init_std: float,
        min_std: float,
        torso: str = "layernorm",
    ) -> None:
        super().__init__()
        self.torso = _policy_torso(obs_dim, hidden_sizes, torso)
        torso_dim = hidden_sizes[-1] if hidden_sizes else obs_dim
        self.mean_head = nn.Linear(torso_dim, action_dim)
        self.std_head = nn.Linear(torso_dim, action_dim)
        for head in (self.mean_head, self.std_head):
            variance_scaling_(head.weight, HEAD_INIT_SCALE)
            nn.init.zeros_(head.bias)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.init_std, self.min_std = init_std, min_std

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Return the Gaussian's parameters.

        Args:
            obs: [B, F] observations.

        Returns:
            [B, D] mean and [B, D] standard deviation, in the dtype of ``obs``.
        """
        h = self.torso(obs)
        mean = self.mean_head(h).to(obs.dtype)
        std_pre = self.std_head(h).to(obs.dtype)
        std = F.softplus(std_pre) * (self.init_std / _SOFTPLUS_ZERO) + self.min_std
        return mean, std


def _policy_torso(obs_dim: int, hidden_sizes: Sequence[int], kind: str) -> nn.Module:
    """The policy's torso; with no hidden layer the head alone (the fine-tuning copy of a linear BC head)."""
    if not hidden_sizes:
        return nn.Identity()
    if kind == "layernorm":
        return LayerNormMLP(obs_dim, hidden_sizes)
    layers: list[nn.Module] = []
    for size_in, size_out in zip([obs_dim, *hidden_sizes[:-1]], hidden_sizes, strict=True):
        layers += [nn.Linear(size_in, size_out), nn.Tanh()]
    return nn.Sequential(*layers)


class CategoricalCritic(nn.Module):
    """Distributional critic: concat(obs, clip(action)) → LayerNormMLP → Linear(K) logits over fixed atoms.

    The head uses Sonnet's default init (truncated normal, std 1/sqrt(fan_in)) and a zero bias.

    Args:
        obs_dim: F.
        action_dim: D.
        hidden_sizes: torso layer sizes.
        num_atoms: K.
        vmin: value of the lowest atom.
        vmax: value of the highest atom.
        action_low: [D] (or scalar) lower action bound the critic clips to.
        action_high: [D] (or scalar) upper action bound the critic clips to.
    """

    atoms: Tensor
    action_low: Tensor
    action_high: Tensor

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        num_atoms: int,
        vmin: float,
        vmax: float,
        action_low: float | np.ndarray = -1.0,
        action_high: float | np.ndarray = 1.0,
    ) -> None:
        super().__init__()
        self.torso = LayerNormMLP(obs_dim + action_dim, hidden_sizes)
        self.head = nn.Linear(self.torso.output_dim, num_atoms)
        truncated_normal_(self.head.weight, 1.0 / math.sqrt(self.torso.output_dim))
        nn.init.zeros_(self.head.bias)
        self.register_buffer("atoms", torch.linspace(vmin, vmax, num_atoms))
        low = torch.as_tensor(action_low, dtype=torch.float32).expand(action_dim).clone()
        high = torch.as_tensor(action_high, dtype=torch.float32).expand(action_dim).clone()
        if not bool((low <= high).all()):
            raise ValueError(
                f"critic action bounds need low <= high, got low={low.tolist()}, high={high.tolist()}."
            )
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self._widest_layer = max(*hidden_sizes, num_atoms)

    def _clip(self, action: Tensor) -> Tensor:
        return torch.clamp(action, self.action_low.to(action.dtype), self.action_high.to(action.dtype))

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        """Return the logits of the value distribution.

        Args:
            obs: [B, F] observations.
            action: [B, D] actions (clipped to the bounds here).

        Returns:
            [B, K] logits, in the dtype of ``obs``.
        """
        x = torch.cat([obs, self._clip(action).to(obs.dtype)], dim=-1)  # [B, F + D]
        return self.head(self.torso(x)).to(obs.dtype)

    def forward_tiled(self, obs: Tensor, actions: Tensor) -> Tensor:
        """Evaluate N actions per observation without tiling the observations.

        The first layer W·[o; a] + b is computed as (W_o·o + b) once per state plus W_a·a per sample, which
        equals ``forward`` on the tiled pairs and saves most of that layer's work. The samples go through the
        network a few at a time (``TILED_CHUNK_ELEMENTS``): each row is computed exactly as in one pass, but
        the activations stay in the CPU caches and the allocator reuses their memory instead of page-faulting
        fresh megabytes at every layer.

        Args:
            obs: [B, F] observations.
            actions: [N, B, D] actions.

        Returns:
            [N, B, K] logits, in the dtype of ``obs``.
        """
        layer = self.torso.input_layer
        weight_obs, weight_action = layer.weight[:, : self.obs_dim], layer.weight[:, self.obs_dim :]
        h_obs = F.linear(obs, weight_obs, layer.bias)  # [B, H]
        actions = self._clip(actions).to(obs.dtype)  # [N, B, D]
        per_chunk = max(1, TILED_CHUNK_ELEMENTS // (obs.shape[0] * self._widest_layer))
        chunks = []
        for chunk in actions.split(per_chunk):  # [n, B, D] each
            h = F.linear(chunk, weight_action).add_(h_obs)  # [n, B, H]
            chunks.append(self.head(self.torso.forward_from_input_layer(h)))  # [n, B, K]
        return torch.cat(chunks).to(obs.dtype)

    def mean(self, logits: Tensor) -> Tensor:
        """Expected value of the distributions.

        Args:
            logits: [..., K] logits from this critic.

        Returns:
            [...] expected values.
        """
        return categorical_mean(logits, self.atoms.to(logits.dtype))


class DualVariables(nn.Module):
    """The MPO dual variables in log space: temperature, per-dimension α_mean and α_std, penalty temperature.

    Read them through ``forward()`` (softplus + 1e-8); after each optimizer step call ``clamp_()`` to keep
    them above the log-space floor. They are float32 whatever the networks use.

    Args:
        action_dim: D (the size of α when constraining per dimension).
        cfg: reads the initial values, ``per_dim_constraining`` and ``action_penalization``.
    """

    def __init__(self, action_dim: int, cfg: DMPOConfig) -> None:
        super().__init__()
        alpha_shape = (action_dim,) if cfg.per_dim_constraining else (1,)
        self.log_temperature = nn.Parameter(torch.full((1,), cfg.init_log_temperature))
        self.log_alpha_mean = nn.Parameter(torch.full(alpha_shape, cfg.init_log_alpha_mean))
        self.log_alpha_std = nn.Parameter(torch.full(alpha_shape, cfg.init_log_alpha_std))
        self.log_penalty_temperature: nn.Parameter | None = None
        if cfg.action_penalization:
            # MO-MPO: the penalty temperature starts at the same value as the temperature.
            self.log_penalty_temperature = nn.Parameter(torch.full((1,), cfg.init_log_temperature))

    def forward(self) -> DualValues:
        """Return the projected values softplus(log x) + 1e-8 (temperatures as 0-d tensors)."""

        def project(log_x: Tensor) -> Tensor:
            return F.softplus(log_x) + DUAL_EPS

        penalty = self.log_penalty_temperature
        return DualValues(
            temperature=project(self.log_temperature)[0],
            alpha_mean=project(self.log_alpha_mean),
            alpha_std=project(self.log_alpha_std),
            penalty_temperature=None if penalty is None else project(penalty)[0],
        )

    @torch.no_grad()
    def clamp_(self) -> None:
        """Clamp every log value to at least ``MIN_LOG_DUAL``, in place."""
        for parameter in self.parameters():
            parameter.clamp_(min=MIN_LOG_DUAL)


@dataclass
class DMPONetworks:
    """The online networks a DMPO learner trains (it makes the targets and the duals itself).

    Args:
        policy: the Gaussian policy.
        critic: the categorical critic.
    """

    policy: GaussianPolicy
    critic: CategoricalCritic


def make_dmpo_networks(
    obs_dim: int,
    action_dim: int,
    cfg: DMPOConfig,
    action_low: float | np.ndarray = -1.0,
    action_high: float | np.ndarray = 1.0,
) -> DMPONetworks:
    """Build the policy and the critic from the network fields of ``cfg``.

    Args:
        obs_dim: F, the size of the flat observation.
        action_dim: D.
        cfg: reads ``policy_hidden_sizes``, ``critic_hidden_sizes``, ``policy_init_std``, ``policy_min_std``,
            ``num_atoms``, ``vmin`` and ``vmax``.
        action_low: lower bound(s) the critic clips actions to (Acme: the action spec's minimum).
        action_high: upper bound(s) the critic clips actions to.

    Returns:
        The networks, on the CPU, in float32.
    """
    policy = GaussianPolicy(
        obs_dim,
        action_dim,
        cfg.policy_hidden_sizes,
        cfg.policy_init_std,
        cfg.policy_min_std,
        cfg.policy_torso,
    )
    critic = CategoricalCritic(
        obs_dim,
        action_dim,
        cfg.critic_hidden_sizes,
        cfg.num_atoms,
        cfg.vmin,
        cfg.vmax,
        action_low=action_low,
        action_high=action_high,
    )
    return DMPONetworks(policy=policy, critic=critic)
