"""The learners a method can train with, by name: each one's config, its learner and its policy network.

Shapes: F observation features, D action dims.

A learner is anything with ``update(batch) -> metrics``, ``policy_state()``, ``state_dict()`` /
``load_state_dict()``, ``device``, ``num_steps`` and a ``policy`` module whose ``forward(obs)`` gives
``(mean, std)`` (actors sample mean + std·noise, evaluation takes the mean) and whose ``sample_bound``
(None or a float) says where actors clip the sample. Its config gives the replay and schedule fields
(``n_step``, ``discount``, ``batch_size``, ``max_replay_size``, ``min_observations``,
``observations_per_step``).
"""

from __future__ import annotations

import functools
from typing import Any, Literal, Protocol

import numpy as np
import torch
from torch import Tensor, nn

from rrlfd.errors import ConfigError, DataError
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.dmpo.learner import DMPOLearner
from rrlfd.rl.dmpo.networks import DMPONetworks, GaussianPolicy, make_dmpo_networks
from rrlfd.rl.encoders import (
    EncodedCritic,
    EncodedPolicy,
    ObservationNet,
    PixelLayout,
    make_encoder,
    random_shift,
)
from rrlfd.rl.replay import Transition
from rrlfd.rl.td3.config import TD3Config
from rrlfd.rl.td3.learner import TD3Learner
from rrlfd.rl.td3.networks import DeterministicPolicy, make_td3_networks

LearnerName = Literal["dmpo", "td3"]
LearnerConfig = DMPOConfig | TD3Config
LEARNER_CONFIGS: dict[str, type[DMPOConfig] | type[TD3Config]] = {"dmpo": DMPOConfig, "td3": TD3Config}
"""Each learner's config class, by the name ``--learner`` takes."""


class Learner(Protocol):
    """What the trainers and the learner runners use of a learner."""

    device: torch.device
    num_steps: int
    policy: nn.Module

    def update(self, batch: Transition) -> dict[str, Tensor]:
        """One learner step; detached 0-d metrics."""
        ...

    def policy_state(self) -> dict[str, Tensor]:
        """The policy's weights on the CPU."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """What resuming needs."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()``."""
        ...


def learner_name(cfg: LearnerConfig) -> LearnerName:
    """The name of the learner ``cfg`` configures."""
    if isinstance(cfg, DMPOConfig):
        return "dmpo"
    if isinstance(cfg, TD3Config):
        return "td3"
    raise ConfigError(f"no learner takes a {type(cfg).__name__}; pass a DMPOConfig or a TD3Config.")


def build_learner(
    cfg: LearnerConfig,
    obs_dim: int,
    action_dim: int,
    *,
    device: torch.device | str,
    seed: int,
    action_low: float | np.ndarray = -1.0,
    action_high: float | np.ndarray = 1.0,
    observation: ObservationNet | None = None,
) -> DMPOLearner | TD3Learner:
    """The learner ``cfg`` names, with fresh networks (drawn from torch's global generator).

    ``action_low`` / ``action_high`` bound the actions DMPO's critic sees; TD3's critics clip to its policy's
    ``action_bound``. With ``observation`` (an encoder of the pixel columns, ``rrlfd.rl.encoders``) the DMPO
    policy and critic sit behind it and every batch gets DrQ's random shift.

    Raises:
        ConfigError: ``observation`` with TD3.
    """
    if isinstance(cfg, TD3Config):
        if observation is not None:
            raise ConfigError("learning from camera frames trains with DMPO here; pass `--learner dmpo`.")
        return TD3Learner(cfg, make_td3_networks(obs_dim, action_dim, cfg), device=device, seed=seed)
    if observation is None:
        networks = make_dmpo_networks(
            obs_dim, action_dim, cfg, action_low=action_low, action_high=action_high
        )
        return DMPOLearner(cfg, networks, device=device, seed=seed)
    inner = make_dmpo_networks(
        observation.output_dim, action_dim, cfg, action_low=action_low, action_high=action_high
    )
    networks = DMPONetworks(
        EncodedPolicy(observation, inner.policy), EncodedCritic(observation, inner.critic)
    )  # type: ignore[arg-type]
    shift = functools.partial(random_shift, layout=observation.layout)
    return DMPOLearner(cfg, networks, device=device, seed=seed, augment=shift)


def policy_spec(cfg: LearnerConfig, policy: nn.Module) -> dict[str, Any]:
    """What rebuilds ``policy`` (checkpoint metadata): sizes, per learner its output settings, its encoder."""
    spec: dict[str, Any] = {"obs_dim": policy.obs_dim, "action_dim": policy.action_dim}
    spec["hidden_sizes"] = list(cfg.policy_hidden_sizes)
    if isinstance(policy, EncodedPolicy):
        spec["pixels"] = policy.observation.layout.to_dict()
        spec["encoder"] = policy.observation.encoder_name
    if isinstance(cfg, TD3Config):
        return {**spec, "action_bound": cfg.action_bound, "exploration_std": cfg.exploration_std}
    return {**spec, "init_std": cfg.policy_init_std, "min_std": cfg.policy_min_std, "torso": cfg.policy_torso}


def policy_from_spec(
    learner: str, spec: dict[str, Any], bc_encoder: nn.Module | None = None
) -> GaussianPolicy | DeterministicPolicy | EncodedPolicy:
    """An untrained policy of the shape ``policy_spec`` described, for ``learner``'s weights.

    Args:
        learner: ``dmpo`` or ``td3``.
        spec: the checkpoint's ``policy`` entry.
        bc_encoder: the base's BC encoder, when the policy's encoder is a copy of it (its architecture).
    """
    sizes = (spec["obs_dim"], spec["action_dim"], spec["hidden_sizes"])
    torso = spec.get("torso", "layernorm")  # checkpoints before the option: Acme's LayerNormMLP
    if learner == "dmpo" and "pixels" in spec:
        layout = PixelLayout.from_dict(spec["pixels"])
        encoder = make_encoder(spec["encoder"], layout, bc_encoder)
        observation = ObservationNet(layout, spec["obs_dim"], encoder, spec["encoder"])
        inner = GaussianPolicy(observation.output_dim, *sizes[1:], spec["init_std"], spec["min_std"], torso)
        return EncodedPolicy(observation, inner)
    if learner == "dmpo":
        return GaussianPolicy(*sizes, spec["init_std"], spec["min_std"], torso)
    if learner == "td3":
        bound = float(spec["action_bound"])
        return DeterministicPolicy(*sizes, bound, float(spec["exploration_std"]) * bound)
    raise DataError(
        f"the checkpoint's learner {learner!r} is not one this rrlfd has ({', '.join(LEARNER_CONFIGS)})."
    )


def sample_actions(policy: nn.Module, obs: Tensor, generator: torch.Generator) -> Tensor:
    """[B, F] → [B, D] mean + std·noise from ``policy``, clipped to its ``sample_bound`` if it has one."""
    with torch.no_grad():
        mean, std = policy(obs)  # [B, D] each
        action = mean + std * torch.randn(mean.shape, generator=generator)
    bound = policy.sample_bound
    return action if bound is None else action.clamp(-bound, bound)
