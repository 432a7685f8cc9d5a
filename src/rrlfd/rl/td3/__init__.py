"""TD3 with the newer residual methods' options (critic ensemble, LayerNorm, update ratio, bounded output)."""

from rrlfd.rl.td3.config import TD3_PRESETS, TD3Config
from rrlfd.rl.td3.learner import TD3Learner
from rrlfd.rl.td3.networks import DeterministicPolicy, EnsembleCritic, TD3Networks, make_td3_networks

__all__ = [
    "TD3_PRESETS",
    "DeterministicPolicy",
    "EnsembleCritic",
    "TD3Config",
    "TD3Learner",
    "TD3Networks",
    "make_td3_networks",
]
