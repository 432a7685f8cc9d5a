"""bc_loss on hand-made batches whose terms are worked out by hand (docs/original.md §4.5)."""

import math

import pytest
import torch

from rrlfd.bc.loss import bc_loss
from rrlfd.bc.network import BCOutput


def _grip_batch(requires_grad: bool = False) -> tuple[BCOutput, torch.Tensor, torch.Tensor]:
    # B = 2, K = 2, Dc = 2.
    continuous = torch.tensor(
        [[[1.0, 2.0], [0.0, 0.0]], [[0.0, -1.0], [3.0, 1.0]]], requires_grad=requires_grad
    )
    target = torch.tensor([[[0.0, 2.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 1.0]]])
    grip_logits = torch.tensor(
        [[[0.0, 0.0], [1.0, 0.0]], [[2.0, 0.0], [0.0, 3.0]]], requires_grad=requires_grad
    )
    labels = torch.tensor([[0, 0], [1, 1]])  # [B, K]; 1 = close
    return BCOutput(torch.zeros(2, 4), continuous, grip_logits), target, labels


# Squared errors: offset 0 -> b0 [1, 0], b1 [0, 4]; offset 1 -> b0 [1, 1], b1 [4, 0].
L2_PER_OFFSET = (5.0 / 4.0, 6.0 / 4.0)
# Cross-entropy -log softmax(logits)[label]:
#   offset 0: b0 logits [0, 0], label 0 -> log 2;          b1 logits [2, 0], label 1 -> log(1 + e^2)
#   offset 1: b0 logits [1, 0], label 0 -> log(1 + e^-1);  b1 logits [0, 3], label 1 -> log(1 + e^-3)
CE_PER_OFFSET = (
    (math.log(2.0) + math.log(1.0 + math.e**2)) / 2.0,  # 1.410038
    (math.log(1.0 + math.e**-1) + math.log(1.0 + math.e**-3)) / 2.0,  # 0.180925
)
# Argmax (ties -> 0): [0, 0] vs labels [0, 1] at offset 0, [0, 1] vs [0, 1] at offset 1: 3 of 4 right.
GRIP_ACCURACY = 0.75


def test_loss_with_gripper_matches_hand_computation() -> None:
    output, target, labels = _grip_batch()
    loss, stats = bc_loss(output, target, labels)
    l2 = sum(L2_PER_OFFSET)  # 2.75
    ce = sum(CE_PER_OFFSET)  # 1.590963
    assert loss.item() == pytest.approx(0.9 * l2 + 0.1 * ce, rel=1e-6)
    assert loss.item() == pytest.approx(2.6340963, rel=1e-6)
    assert stats.l2.item() == pytest.approx(l2, rel=1e-6)
    assert stats.ce is not None and stats.ce.item() == pytest.approx(ce, rel=1e-6)
    torch.testing.assert_close(stats.l2_per_offset, torch.tensor(L2_PER_OFFSET))
    assert stats.ce_per_offset is not None
    torch.testing.assert_close(stats.ce_per_offset, torch.tensor(CE_PER_OFFSET))
    assert stats.grip_accuracy is not None and stats.grip_accuracy.item() == GRIP_ACCURACY


@pytest.mark.parametrize("l2_weight", [0.0, 0.5, 1.0])
def test_l2_weight_mixes_the_terms(l2_weight: float) -> None:
    output, target, labels = _grip_batch()
    loss, _ = bc_loss(output, target, labels, l2_weight=l2_weight)
    expected = l2_weight * sum(L2_PER_OFFSET) + (1.0 - l2_weight) * sum(CE_PER_OFFSET)
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_loss_without_gripper_is_mse_over_all_outputs() -> None:
    continuous = torch.tensor([[[1.0], [2.0]], [[3.0], [4.0]]])  # [B=2, K=2, Dc=1]
    output = BCOutput(torch.zeros(2, 4), continuous, None)
    loss, stats = bc_loss(output, torch.zeros(2, 2, 1), None, l2_weight=0.3)  # lambda is not used
    assert loss.item() == pytest.approx((1 + 4 + 9 + 16) / 4)  # 7.5
    assert stats.l2.item() == pytest.approx(7.5)
    torch.testing.assert_close(stats.l2_per_offset, torch.tensor([(1 + 9) / 2, (4 + 16) / 2]))
    assert stats.ce is None and stats.ce_per_offset is None and stats.grip_accuracy is None


def test_gradients_flow_and_stats_are_detached() -> None:
    output, target, labels = _grip_batch(requires_grad=True)
    loss, stats = bc_loss(output, target, labels)
    loss.backward()
    assert output.continuous.grad is not None and output.grip_logits.grad is not None
    # d loss / d pred = 0.9 * 2 * (pred - target) / (B * Dc) for each offset's L2 term.
    expected = 0.9 * 2.0 * (output.continuous.detach() - target) / 4.0
    torch.testing.assert_close(output.continuous.grad, expected)
    for value in stats:
        assert value is not None and not value.requires_grad


def test_bf16_outputs_give_a_float32_loss() -> None:
    output, target, labels = _grip_batch()
    half = BCOutput(output.features, output.continuous.bfloat16(), output.grip_logits.bfloat16())
    loss, _ = bc_loss(half, target, labels)
    assert loss.dtype == torch.float32
    assert loss.item() == pytest.approx(2.6340963, rel=1e-3)


def test_user_errors() -> None:
    output, target, labels = _grip_batch()
    with pytest.raises(
        ValueError, match=r"BC continuous target: expected shape \[2, 2, 2\], got \[2, 2, 3\]"
    ):
        bc_loss(output, torch.zeros(2, 2, 3), labels)
    with pytest.raises(ValueError, match=r"BC grip label: expected shape \[2, 2\], got \[2\]"):
        bc_loss(output, target, labels[:, 0])
    with pytest.raises(ValueError, match="`grip_label` is None"):
        bc_loss(output, target, None)
    with pytest.raises(ValueError, match="integer tensor of class indices.*torch.float32"):
        bc_loss(output, target, labels.float())
    with pytest.raises(ValueError, match=r"`l2_weight` must be in \[0, 1\]; got 1.5"):
        bc_loss(output, target, labels, l2_weight=1.5)
    continuous_only = BCOutput(output.features, output.continuous, None)
    with pytest.raises(ValueError, match="no gripper logits"):
        bc_loss(continuous_only, target, labels)
