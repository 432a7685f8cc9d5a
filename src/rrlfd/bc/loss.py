"""The BC loss: MSE on the continuous action components plus cross-entropy on the binary gripper.

docs/original.md §4.5.

With a binary gripper, summed over the K offset blocks:

    loss = λ · Σ_k L2_k + (1 − λ) · Σ_k CE_k,

with L2_k the mean squared error of offset k over its Dc components and the batch, CE_k the mean over the
batch of the gripper cross-entropy of offset k (label 1 = close, 0 = open), and λ = ``l2_weight`` (0.9).
For continuous action spaces (no gripper) the loss is the MSE over all outputs, mean over B, K and Dc;
λ is not used. The loss is computed in float32 even if the network ran under bf16 autocast.

Shapes: B batch, K target offsets, Dc continuous action dims.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from rrlfd.bc.network import NUM_GRIP_CLASSES, BCOutput
from rrlfd.utils import check_shape

DEFAULT_L2_WEIGHT = 0.9
"""λ of the original: weight of the regression term (the cross-entropy gets 1 − λ)."""


class BCLossStats(NamedTuple):
    """The terms of the BC loss, detached (no ``.item()``: the caller converts at its log interval).

    Attributes:
        l2: [] the regression term: Σ_k L2_k with a gripper, the MSE over all outputs without one.
        ce: [] Σ_k CE_k, the gripper cross-entropy term; ``None`` without a gripper.
        l2_per_offset: [K] L2_k, the MSE of each offset.
        ce_per_offset: [K] CE_k, the mean cross-entropy of each offset; ``None`` without a gripper.
        grip_accuracy: [] fraction of (sample, offset) pairs whose argmax matches the label; ``None`` without
            a gripper.
    """

    l2: Tensor
    ce: Tensor | None
    l2_per_offset: Tensor
    ce_per_offset: Tensor | None
    grip_accuracy: Tensor | None


def bc_loss(
    output: BCOutput,
    target_continuous: Tensor,
    grip_label: Tensor | None = None,
    l2_weight: float = DEFAULT_L2_WEIGHT,
) -> tuple[Tensor, BCLossStats]:
    """Compute the BC loss of a batch.

    Args:
        output: the BC network's prediction (``continuous`` [B, K, Dc], ``grip_logits`` [B, K, 2] or None).
        target_continuous: [B, K, Dc] normalized continuous targets (``rrlfd.keys.BATCH_ACTION``).
        grip_label: [B, K] integer gripper labels, 1 = close, 0 = open (``rrlfd.keys.BATCH_GRIP_LABEL``);
            required exactly when the output has gripper logits.
        l2_weight: λ, the weight of the regression term; the cross-entropy term gets 1 − λ.

    Returns:
        The scalar loss [] and its terms (``BCLossStats``).

    Raises:
        ValueError: if the shapes do not match, ``grip_label`` is given without gripper logits (or is
            missing with them) or is not an integer tensor, or ``l2_weight`` is outside [0, 1].
    """
    if not 0.0 <= l2_weight <= 1.0:
        raise ValueError(f"`l2_weight` must be in [0, 1]; got {l2_weight}.")
    check_shape(target_continuous, tuple(output.continuous.shape), "BC continuous target")
    batch_size, num_offsets, _ = output.continuous.shape
    squared_error = (output.continuous.float() - target_continuous.float()).square()  # [B, K, Dc]
    l2_per_offset = squared_error.mean(dim=(0, 2))  # [K]

    if output.grip_logits is None:
        if grip_label is not None:
            raise ValueError(
                "got `grip_label` but the BC output has no gripper logits; pass None for continuous actions."
            )
        loss = squared_error.mean()
        stats = BCLossStats(
            l2=loss.detach(),
            ce=None,
            l2_per_offset=l2_per_offset.detach(),
            ce_per_offset=None,
            grip_accuracy=None,
        )
        return loss, stats

    if grip_label is None:
        raise ValueError("the BC output has gripper logits but `grip_label` is None; pass the [B, K] labels.")
    if torch.is_floating_point(grip_label) or grip_label.dtype == torch.bool:
        raise ValueError(
            f"`grip_label` must be an integer tensor of class indices (1 = close, 0 = open); got dtype "
            f"{grip_label.dtype}."
        )
    check_shape(grip_label, (batch_size, num_offsets), "BC grip label")
    check_shape(output.grip_logits, (batch_size, num_offsets, NUM_GRIP_CLASSES), "BC grip logits")
    logits = output.grip_logits.float()  # [B, K, 2]
    labels = grip_label.long()  # [B, K]
    cross_entropy = F.cross_entropy(
        logits.reshape(batch_size * num_offsets, NUM_GRIP_CLASSES), labels.reshape(-1), reduction="none"
    ).reshape(batch_size, num_offsets)  # [B, K]
    ce_per_offset = cross_entropy.mean(dim=0)  # [K]
    l2 = l2_per_offset.sum()
    ce = ce_per_offset.sum()
    loss = l2_weight * l2 + (1.0 - l2_weight) * ce
    grip_accuracy = (logits.argmax(dim=-1) == labels).float().mean()
    stats = BCLossStats(
        l2=l2.detach(),
        ce=ce.detach(),
        l2_per_offset=l2_per_offset.detach(),
        ce_per_offset=ce_per_offset.detach(),
        grip_accuracy=grip_accuracy.detach(),
    )
    return loss, stats
