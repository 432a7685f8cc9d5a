"""Residual policy checkpoints (safetensors + JSON) and loading a residual run as an evaluation policy.

A residual run directory holds ``checkpoints/{final,latest,residual_<frames>}.safetensors`` with the policy
network, and its JSON the network sizes, the residual action map (σ, gripper column, scale c, env bounds), the
task and the base's id (``base_run``: a BC run directory, ``scripted``, ``python:module:factory``). Loading
takes a factory of the frozen base; ``rrlfd.policies`` builds it from that id.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from rrlfd import checkpoint as ckpt
from rrlfd import runs
from rrlfd.base_policy import BasePolicy
from rrlfd.errors import DataError, MissingFileError
from rrlfd.rl.learners import LearnerConfig, learner_name, policy_from_spec, policy_spec
from rrlfd.rl.residual.agent import ResidualActionMap, ResidualPolicy
from rrlfd.rl.residual.visible_state import PolicyInputs, with_residual_inputs

RESIDUAL_KIND = "residual"
RESIDUAL_FORMAT_VERSION = 1
_DEFAULT_CHECKPOINTS = ("final", "latest")
_PAPER_INPUTS = PolicyInputs()


def save_residual_checkpoint(
    stem: Path,
    policy: nn.Module,
    *,
    learner: LearnerConfig,
    action_map: ResidualActionMap,
    task: str,
    base_run: str | Path | None,
    frames: int,
    inputs: PolicyInputs = _PAPER_INPUTS,
    residual_inputs: str | None = None,
    method: str = "residual",
) -> Path:
    """Write the residual policy's weights and what is needed to rebuild the agent around them."""
    metadata = {
        "kind": RESIDUAL_KIND,
        "residual_format_version": RESIDUAL_FORMAT_VERSION,
        "task": task,
        "base_run": None if base_run is None else str(base_run),
        "frames": frames,
        "visible_state": inputs.visible_state,
        "base_features": inputs.base_features,
        "inputs": inputs.to_dict(),
        "method": method,
        "residual_inputs": residual_inputs,
        "learner": learner_name(learner),
        "policy": policy_spec(learner, policy),
        "action_map": {
            "action_std": action_map.action_std,
            "gripper_index": action_map.gripper_index,
            "residual_scale": action_map.residual_scale,
            "low": action_map.low,
            "high": action_map.high,
        },
    }
    return ckpt.save_weights(stem, policy.state_dict(), metadata)


def checkpoint_inputs(meta: dict[str, Any]) -> PolicyInputs:
    """What the checkpoint's policy saw (written before the options existed: the robot and the features)."""
    if "inputs" in meta:
        return PolicyInputs.from_dict(meta["inputs"])
    return PolicyInputs(meta.get("visible_state", "robot"), bool(meta.get("base_features", True)))


def _checkpoint_stem(run_dir: Path, checkpoint: str | None) -> Path:
    folder = runs.RunDir(run_dir)
    names = (checkpoint,) if checkpoint is not None else _DEFAULT_CHECKPOINTS
    for name in names:
        stem = folder.checkpoint(name)
        if stem.with_suffix(".safetensors").is_file():
            return stem
    raise MissingFileError(
        f"no residual checkpoint {' or '.join(names)} in {folder.path / runs.CHECKPOINT_DIR}; the run has "
        "not saved a policy yet (train longer, or pass an existing checkpoint name)."
    )


def read_residual_metadata(run_dir: Path, checkpoint: str | None = None) -> dict[str, Any]:
    """The JSON description of a residual checkpoint (``final``, else ``latest``, by default).

    Raises:
        MissingFileError: no such checkpoint.
        DataError: the checkpoint is not a residual policy of this format.
    """
    return _load_checked(run_dir, checkpoint)[1]


def _load_checked(run_dir: Path, checkpoint: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
    state, meta = ckpt.load_weights(_checkpoint_stem(Path(run_dir), checkpoint))
    if meta.get("kind") != RESIDUAL_KIND or meta.get("residual_format_version") != RESIDUAL_FORMAT_VERSION:
        raise DataError(f"{run_dir}: the checkpoint is not an rrlfd residual policy (format version 1).")
    return state, meta


def load_residual_policy(
    run_dir: Path, base_factory: Callable[[], BasePolicy], checkpoint: str | None = None
) -> ResidualPolicy:
    """Load a residual run as a deterministic policy (base + mean residual).

    Args:
        run_dir: a run directory of ``rrlfd train-residual``.
        base_factory: builds the frozen base the residual was trained on (``rrlfd.policies`` builds it from
            the run's ``base_run``).
        checkpoint: the checkpoint name (default: ``final``, else ``latest``).

    Raises:
        MissingFileError: no checkpoint.
        DataError: the checkpoint is not a residual policy or does not fit its base.
    """
    import torch

    state, meta = _load_checked(run_dir, checkpoint)
    frozen = base_factory()
    base = with_residual_inputs(frozen, meta["task"], checkpoint_inputs(meta))
    bc_encoder = getattr(getattr(frozen, "network", None), "encoder", None)
    policy = policy_from_spec(meta.get("learner", "dmpo"), meta["policy"], bc_encoder)
    try:
        policy.load_state_dict(state)
    except RuntimeError as err:
        raise DataError(f"{run_dir}: the residual weights do not fit their metadata ({err}).") from err
    a = meta["action_map"]
    action_map = ResidualActionMap(
        action_std=np.asarray(a["action_std"], np.float32),
        gripper_index=a["gripper_index"],
        residual_scale=float(a["residual_scale"]),
        low=np.asarray(a["low"], np.float32),
        high=np.asarray(a["high"], np.float32),
    )
    base_std = np.asarray(torch.as_tensor(base.action_std).cpu(), np.float32)
    if base_std.shape != action_map.action_std.shape or not np.allclose(base_std, action_map.action_std):
        raise DataError(
            f"{run_dir}: the base's action σ {base_std.tolist()} differs from the σ the residual was "
            f"trained with ({action_map.action_std.tolist()}); the base run changed after that."
        )
    return ResidualPolicy(base, policy, action_map)
