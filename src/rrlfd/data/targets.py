"""BC action targets at time offsets, and the binary gripper labels (docs/original.md §4.2).

For step t of an episode of T steps and offset o the target is the action at index min(t + o, T − 1)
(offset 0 is the current action). The gripper label of each target index k is 1 (close) if the gripper
value g[k] < 0 and 0 (open) otherwise, where g is the recorded gripper command or, with
``grip_action_from_state``, the observed ``grip_velocity`` of each step (it lags the command by one step).
With ``early_closing`` g[k] is replaced by the future value g[min(k + L, T − 1)] where the two differ in sign
(L = 5), so the label switches L steps early.

Shapes: T steps of an episode, K target offsets, D action dims.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

GRIP_OPEN = 0
"""Label of an open (or opening) gripper."""
GRIP_CLOSE = 1
"""Label of a closed (or closing) gripper."""
EARLY_CLOSING_STEPS = 5
"""L: how many steps early the gripper label switches with ``early_closing``."""


def offset_indices(length: int, offsets: Sequence[int]) -> np.ndarray:
    """Return the [T, K] int64 target indices min(t + o, T − 1) of an episode of ``length`` steps."""
    if length < 1:
        raise ValueError(f"an episode needs at least one step; got length {length}.")
    if any(o < 0 for o in offsets):
        raise ValueError(f"target offsets must be non-negative; got {list(offsets)}.")
    steps = (
        np.arange(length, dtype=np.int64)[:, None] + np.asarray(offsets, dtype=np.int64)[None, :]
    )  # [T, K]
    return np.minimum(steps, length - 1)


def continuous_dims(action_dim: int, gripper_index: int | None) -> np.ndarray:
    """Return the indices of the action dims other than the gripper command ([Dc] int64)."""
    return np.asarray([d for d in range(action_dim) if d != gripper_index], dtype=np.int64)


def early_closing(grip: np.ndarray, steps: int = EARLY_CLOSING_STEPS) -> np.ndarray:
    """Replace g[k] by g[min(k + steps, T − 1)] wherever the two have opposite signs.

    Args:
        grip: [T] gripper values of an episode.
        steps: L, how far to look ahead.

    Returns:
        [T] the shifted values.
    """
    future = grip[np.minimum(np.arange(len(grip)) + steps, len(grip) - 1)]  # [T]
    return np.where(grip * future < 0, future, grip)


def gripper_labels(
    grip: np.ndarray, offsets: Sequence[int], *, early_closing_steps: int | None = EARLY_CLOSING_STEPS
) -> np.ndarray:
    """Return the [T, K] int64 gripper labels of an episode (1 = close, 0 = open).

    Args:
        grip: [T] gripper values (the recorded command, or the observed ``grip_velocity``).
        offsets: the K target offsets.
        early_closing_steps: L of ``early_closing``, or ``None`` to switch labels when the values do.
    """
    values = np.asarray(grip, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"gripper values: expected shape [T], got {list(values.shape)}.")
    if early_closing_steps is not None:
        values = early_closing(values, early_closing_steps)
    targets = values[offset_indices(len(values), offsets)]  # [T, K]
    return np.where(targets < 0, GRIP_CLOSE, GRIP_OPEN).astype(np.int64)
