"""The residual agent of RRLfD: DMPO on the frozen BC policy's features, base action and proprioception."""

from rrlfd.rl.residual.agent import ResidualActionMap, ResidualActor, ResidualPolicy, residual_observation
from rrlfd.rl.residual.base import ScriptedBase
from rrlfd.rl.residual.checkpoint import load_residual_policy, save_residual_checkpoint
from rrlfd.rl.residual.config import RESIDUAL_PRESETS, ResidualConfig, ResidualPreset
from rrlfd.rl.residual.trainer import ResidualTrainer, train_residual

__all__ = [
    "RESIDUAL_PRESETS",
    "ResidualActionMap",
    "ResidualActor",
    "ResidualConfig",
    "ResidualPolicy",
    "ResidualPreset",
    "ResidualTrainer",
    "ScriptedBase",
    "load_residual_policy",
    "residual_observation",
    "save_residual_checkpoint",
    "train_residual",
]
