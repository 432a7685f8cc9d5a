"""The BC base policy: network, loss, config and presets, trainer, and the trained policy with its loader."""

from rrlfd.bc.config import (
    BC_INPUTS,
    BC_PRESETS,
    DEFAULT_INPUTS,
    DEFAULT_PRESET,
    BCConfig,
    BCInputs,
    PresetName,
    bc_input_keys,
    cpu_has_native_bf16,
)
from rrlfd.bc.loss import BCLossStats, bc_loss
from rrlfd.bc.network import BCNetwork, BCOutput
from rrlfd.bc.policy import (
    ActionSpec,
    BCPolicy,
    ObservationSpec,
    load_bc_checkpoint,
    load_bc_policy,
    save_bc_checkpoint,
)
from rrlfd.bc.trainer import BCTrainer, rebuild_norm_stats, train_bc

__all__ = [
    "BC_INPUTS",
    "BC_PRESETS",
    "DEFAULT_INPUTS",
    "DEFAULT_PRESET",
    "ActionSpec",
    "BCConfig",
    "BCInputs",
    "BCLossStats",
    "BCNetwork",
    "BCOutput",
    "BCPolicy",
    "BCTrainer",
    "ObservationSpec",
    "PresetName",
    "bc_input_keys",
    "bc_loss",
    "cpu_has_native_bf16",
    "load_bc_checkpoint",
    "load_bc_policy",
    "rebuild_norm_stats",
    "save_bc_checkpoint",
    "train_bc",
]
