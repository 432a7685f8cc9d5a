"""Checkpoint files: safetensors weights with a JSON description, and torch-pickled training state.

Weights (``NAME.safetensors``) load without executing code or needing the training code; the JSON file
beside them (``NAME.json``) holds what is needed to rebuild the module (config, normalization statistics,
observation and action specs). Optimizer, replay and counter state for resuming go into a separate
``*.pt`` file. Every file is written to a temporary name and renamed, so an interrupted save never leaves a
half-written checkpoint behind.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import torch

from rrlfd.errors import DataError, MissingFileError
from rrlfd.utils import atomic_write, previous_path, to_jsonable

CHECKPOINT_FORMAT_VERSION = 1


def save_weights(stem: Path, state_dict: dict[str, torch.Tensor], metadata: dict[str, Any]) -> Path:
    """Write ``stem.safetensors`` (the tensors) and ``stem.json`` (``metadata``), each atomically.

    Args:
        stem: path without suffix, e.g. ``runs/bc/checkpoints/best``.
        state_dict: the module's tensors (made contiguous and moved to the CPU).
        metadata: JSON-able description (NumPy values are converted).

    Returns:
        The path of the ``.safetensors`` file.
    """
    from safetensors.torch import save_file

    stem = Path(stem)
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state_dict.items()}
    weights = stem.with_suffix(".safetensors")
    meta = {"format_version": CHECKPOINT_FORMAT_VERSION, **to_jsonable(metadata)}
    atomic_write(weights, lambda p: save_file(tensors, str(p)))
    atomic_write(stem.with_suffix(".json"), lambda p: p.write_text(json.dumps(meta, indent=2) + "\n"))
    return weights


def load_weights(stem: Path, device: str = "cpu") -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_weights`.

    Args:
        stem: path with or without the ``.safetensors``/``.json`` suffix.
        device: where to put the tensors.

    Returns:
        (state_dict, metadata).

    Raises:
        MissingFileError: either file is missing.
        DataError: either file is unreadable, or the format version is newer than this rrlfd.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    stem = Path(stem)
    if stem.suffix in (".safetensors", ".json"):
        stem = stem.with_suffix("")
    weights, meta_path = stem.with_suffix(".safetensors"), stem.with_suffix(".json")
    for path in (weights, meta_path):
        if not path.is_file():
            raise MissingFileError(f"checkpoint file {path} does not exist; check the run directory.")
    try:
        metadata = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"checkpoint metadata {meta_path} is not valid JSON ({err}).") from err
    version = metadata.get("format_version")
    if not isinstance(version, int) or version > CHECKPOINT_FORMAT_VERSION:
        raise DataError(
            f"checkpoint {meta_path} has format_version {version!r}; this rrlfd reads up to "
            f"{CHECKPOINT_FORMAT_VERSION}; upgrade rrlfd."
        )
    try:
        state_dict = load_file(str(weights), device=device)
    except (SafetensorError, OSError) as err:
        raise DataError(f"checkpoint weights {weights} are unreadable ({err}); the file is damaged.") from err
    return state_dict, metadata


def save_state(path: Path, state: dict[str, Any]) -> Path:
    """Atomically ``torch.save`` training state (optimizers, replay, counters) for resuming.

    The state it replaces stays beside it (``utils.previous_path``) for ``load_state`` to fall back on.
    """
    return atomic_write(Path(path), lambda p: torch.save(state, p), keep_previous=True)


def load_state(path: Path, device: str = "cpu") -> dict[str, Any]:
    """Load training state written by :func:`save_state` (trusted files of our own runs only).

    A damaged file is reported and the previous state, if it loads, is used instead (resuming from there).

    Raises:
        MissingFileError: the file is missing.
        DataError: the file is damaged and there is no loadable previous state.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"training state {path} does not exist; start a new run instead of resuming.")
    try:
        return _torch_load(path, device)
    except DataError as err:
        previous = previous_path(path)
        if not previous.is_file():
            raise DataError(f"{err}; delete it to start afresh.") from err
        warnings.warn(f"{err}; resuming from the previous state {previous} instead.", stacklevel=2)
        return _torch_load(previous, device)


def _torch_load(path: Path, device: str) -> dict[str, Any]:
    try:
        return torch.load(path, map_location=device, weights_only=False)
    except Exception as err:  # torch raises many kinds (EOFError, RuntimeError, UnpicklingError)
        raise DataError(f"training state {path} is unreadable ({err})") from err
