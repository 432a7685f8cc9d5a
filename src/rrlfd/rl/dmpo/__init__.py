"""Distributional MPO (DMPO) in PyTorch: config, networks, losses and learner."""

from rrlfd.rl.dmpo.config import DMPO_PRESETS, DMPOConfig
from rrlfd.rl.dmpo.learner import DMPOLearner
from rrlfd.rl.dmpo.losses import (
    CriticLossStats,
    DualValues,
    PolicyLossStats,
    categorical_critic_loss,
    mpo_policy_loss,
)
from rrlfd.rl.dmpo.networks import (
    CategoricalCritic,
    DMPONetworks,
    DualVariables,
    GaussianPolicy,
    make_dmpo_networks,
)

__all__ = [
    "DMPO_PRESETS",
    "CategoricalCritic",
    "CriticLossStats",
    "DMPOConfig",
    "DMPOLearner",
    "DMPONetworks",
    "DualValues",
    "DualVariables",
    "GaussianPolicy",
    "PolicyLossStats",
    "categorical_critic_loss",
    "make_dmpo_networks",
    "mpo_policy_loss",
]
