"""TD3's networks: a bounded deterministic policy and an ensemble of critics evaluated in one batched pass.

Shapes: B batch, D action dims, E critics, F observation features, H hidden units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rrlfd.nets.init import variance_scaling_
from rrlfd.nets.mlp import LAYER_NORM_EPS, MLP
from rrlfd.rl.td3.config import TD3Config

POLICY_HEAD_INIT_SCALE = 1e-4
"""The policy's last layer starts near zero (as DMPO's Gaussian head), so a residual starts as the base."""


def _relu(x: Tensor) -> Tensor:
    return F.relu(x)


def _default_init_(weight: Tensor) -> Tensor:
    """PyTorch's ``nn.Linear`` default (kaiming-uniform with a = √5), for one [out, in] weight."""
    nn.init.kaiming_uniform_(weight, a=math.sqrt(5))
    return weight


class DeterministicPolicy(nn.Module):
    """a = action_bound·tanh(MLP(o)), with a fixed exploration σ.

    ``forward`` returns ``(mean, std)`` like ``GaussianPolicy``, so the same actors sample from it (mean +
    σ·noise) and the same evaluation takes the mean; ``sample_bound`` tells the actors to clip the sample.

    Args:
        obs_dim: F.
        action_dim: D.
        hidden_sizes: the ReLU MLP's layer sizes.
        action_bound: the output bound.
        exploration_std: σ of the acting noise, in action units (a buffer: it travels with the weights).
    """

    exploration_std: Tensor

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        action_bound: float,
        exploration_std: float,
    ) -> None:
        super().__init__()
        self.torso = MLP(obs_dim, hidden_sizes, activation=_relu, activate_final=True, w_init=_default_init_)
        self.head = nn.Linear(self.torso.output_dim, action_dim)
        variance_scaling_(self.head.weight, POLICY_HEAD_INIT_SCALE)
        nn.init.zeros_(self.head.bias)
        self.register_buffer("exploration_std", torch.tensor(float(exploration_std)))
        self.obs_dim, self.action_dim, self.hidden_sizes = obs_dim, action_dim, tuple(hidden_sizes)
        self.sample_bound = float(action_bound)

    def action(self, obs: Tensor) -> Tensor:
        """[B, F] → [B, D] the deterministic action, within ±action_bound."""
        return self.sample_bound * torch.tanh(self.head(self.torso(obs)))

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """[B, F] → ([B, D] action, [B, D] exploration σ)."""
        mean = self.action(obs)
        return mean, self.exploration_std.expand_as(mean)


class EnsembleLinear(nn.Module):
    """E independent linear layers applied in one batched matmul: [E, B, I] → [E, B, O]."""

    def __init__(self, num_members: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_members, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(num_members, 1, out_dim))
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default init, for each member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        """[E, B, I] (or [B, I], shared by all members) → [E, B, O]."""
        if x.dim() == 2:
            x = x.expand(self.weight.shape[0], *x.shape)
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the last axis with a scale and an offset per member: [E, B, H] → [E, B, H]."""

    def __init__(self, num_members: int, size: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_members, 1, size))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, size))

    def forward(self, x: Tensor) -> Tensor:
        """Normalize each row, then scale and shift it with its member's parameters."""
        return F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS) * self.weight + self.bias


class EnsembleCritic(nn.Module):
    """E critics Q_e(o, clip(a)): ReLU MLPs, optionally LayerNorm after each hidden layer, in one pass.

    Args:
        obs_dim: F.
        action_dim: D.
        hidden_sizes: each critic's layer sizes.
        num_critics: E.
        layer_norm: LayerNorm (with scale and offset) before each ReLU.
        action_bound: actions are clipped to ±this before the critics see them.
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        num_critics: int,
        layer_norm: bool,
        action_bound: float,
    ) -> None:
        super().__init__()
        sizes = [obs_dim + action_dim, *hidden_sizes]
        self.layers = nn.ModuleList(
            EnsembleLinear(num_critics, i, o) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.norms = nn.ModuleList(
            EnsembleLayerNorm(num_critics, size) if layer_norm else nn.Identity() for size in hidden_sizes
        )
        self.head = EnsembleLinear(num_critics, sizes[-1], 1)
        self.obs_dim, self.action_dim, self.num_critics = obs_dim, action_dim, num_critics
        self.action_bound = float(action_bound)

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        """[B, F], [B, D] → [E, B] the critics' values."""
        action = torch.clamp(action, -self.action_bound, self.action_bound)
        h = torch.cat([obs, action.to(obs.dtype)], dim=-1)  # [B, F + D]
        for layer, norm in zip(self.layers, self.norms, strict=True):
            h = F.relu(norm(layer(h)))  # [E, B, H]
        return self.head(h).squeeze(-1)


@dataclass
class TD3Networks:
    """The online networks a TD3 learner trains (it makes the targets itself)."""

    policy: DeterministicPolicy
    critic: EnsembleCritic


def make_td3_networks(obs_dim: int, action_dim: int, cfg: TD3Config) -> TD3Networks:
    """Build the policy and the critics from the network fields of ``cfg`` (CPU, float32)."""
    bound = cfg.action_bound
    policy = DeterministicPolicy(
        obs_dim, action_dim, cfg.policy_hidden_sizes, bound, cfg.exploration_std * bound
    )
    critic = EnsembleCritic(
        obs_dim, action_dim, cfg.critic_hidden_sizes, cfg.num_critics, cfg.critic_layer_norm, bound
    )
    return TD3Networks(policy, critic)
