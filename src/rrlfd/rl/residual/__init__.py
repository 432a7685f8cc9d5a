"""The residual agent of RRLfD: DMPO on the frozen base policy's features, base action and proprioception."""

from rrlfd.rl.residual.actor import BaseBatch, ResidualActor
from rrlfd.rl.residual.agent import ResidualActionMap, ResidualPolicy, residual_observation
from rrlfd.rl.residual.base import ScriptedBase
from rrlfd.rl.residual.checkpoint import (
    load_residual_policy,
    read_residual_metadata,
    save_residual_checkpoint,
)
from rrlfd.rl.residual.config import RESIDUAL_PRESETS, ResidualConfig, ResidualPreset, describe_inputs
from rrlfd.rl.residual.trainer import EVAL_HISTORY_FILE, BaseFactory, Evaluator, ResidualTrainer

__all__ = [
    "EVAL_HISTORY_FILE",
    "RESIDUAL_PRESETS",
    "BaseBatch",
    "BaseFactory",
    "Evaluator",
    "ResidualActionMap",
    "ResidualActor",
    "ResidualConfig",
    "ResidualPolicy",
    "ResidualPreset",
    "ResidualTrainer",
    "ScriptedBase",
    "describe_inputs",
    "load_residual_policy",
    "read_residual_metadata",
    "residual_observation",
    "save_residual_checkpoint",
]
