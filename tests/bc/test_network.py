"""BCNetwork: output shapes and layout, heads, the grip argmax -> +-2 mapping, training, input checks."""

import math

import pytest
import torch
from torch import nn

from rrlfd.bc.loss import bc_loss
from rrlfd.bc.network import BCNetwork, BCOutput
from rrlfd.errors import ConfigError


def _pick_net(in_channels: int = 3) -> BCNetwork:
    # Pick: 8 proprio scalars, action [grip, lin(3)], gripper first.
    return BCNetwork("resnet18_narrow", in_channels, proprio_dim=8, action_dim=4, gripper_index=0)


@pytest.mark.parametrize(("in_channels", "size"), [(3, 60), (9, 78)])
def test_resnet_output_shapes_with_gripper(in_channels: int, size: int) -> None:
    net = _pick_net(in_channels).eval()
    with torch.no_grad():
        out = net(torch.rand(5, in_channels, size, size) * 2 - 1, torch.randn(5, 8))
    assert out.features.shape == (5, 256)
    assert out.continuous.shape == (5, 4, 3)
    assert out.grip_logits is not None and out.grip_logits.shape == (5, 4, 2)
    # docs/original.md §4.3: no hidden FC layer, a single Dense(264 -> 20).
    assert isinstance(net.head, nn.Linear)
    assert (net.head.in_features, net.head.out_features) == (264, 20)


def test_handvil_output_shapes_without_gripper() -> None:
    # Door-like: 9 channels = 3 RGB frames at 128 px, 28-d action, no gripper.
    net = BCNetwork("handvil", 9, proprio_dim=6, action_dim=28, num_frames=3, image_size=128).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 9, 128, 128) * 2 - 1, torch.randn(2, 6))
    assert out.features.shape == (2, 200)
    assert out.continuous.shape == (2, 4, 28)
    assert out.grip_logits is None
    # docs/original.md §4.7 head: fc2 with 128 + robot_dim units and tanh, then the linear output.
    fc2, act, fc_out = net.head
    assert (fc2.in_features, fc2.out_features) == (206, 134)
    assert isinstance(act, nn.Tanh)
    assert (fc_out.in_features, fc_out.out_features) == (134, 4 * 28)


def test_head_option_overrides_the_encoder_default() -> None:
    net = BCNetwork("resnet18_narrow", 3, proprio_dim=2, action_dim=3, num_offsets=2, head="handvil")
    assert net.head_name == "handvil"
    assert net.head[0].out_features == 130
    out = net(torch.zeros(1, 3, 60, 60), torch.zeros(1, 2))
    assert out.continuous.shape == (1, 2, 3)


def test_output_layout_per_offset_block() -> None:
    """Per offset block: 2 grip logits (open, close) then the D - 1 continuous components."""
    net = _pick_net().eval()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.copy_(torch.arange(20.0))
        out = net(torch.zeros(2, 3, 60, 60), torch.zeros(2, 8))
    blocks = torch.arange(20.0).reshape(4, 5)
    torch.testing.assert_close(out.grip_logits, blocks[:, :2].expand(2, 4, 2))
    torch.testing.assert_close(out.continuous, blocks[:, 2:].expand(2, 4, 3))


def test_proprio_is_concatenated_after_the_features() -> None:
    net = _pick_net().eval()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.zero_()
        net.head.weight[2, 256] = 1.0  # first continuous output of offset 0 <- first proprio scalar
        out = net(torch.zeros(1, 3, 60, 60), torch.tensor([[7.0, 0, 0, 0, 0, 0, 0, 0]]))
    assert out.continuous[0, 0, 0].item() == 7.0


@pytest.mark.parametrize("gripper_index", [0, 2, 3])
def test_normalized_action_maps_grip_argmax_to_plus_minus_two(gripper_index: int) -> None:
    net = BCNetwork(
        "resnet18_narrow", 3, proprio_dim=0, action_dim=4, num_offsets=2, gripper_index=gripper_index
    )
    continuous = torch.tensor(
        [
            [[0.1, 0.2, 0.3], [9.0, 9.0, 9.0]],
            [[-0.1, -0.2, -0.3], [9.0, 9.0, 9.0]],
            [[0.5, 0.6, 0.7], [9.0, 9.0, 9.0]],
        ]
    )
    # Offset 0 decides: open (argmax 0) -> +2, close (argmax 1) -> -2, a tie -> open. Offset 1 is ignored.
    grip_logits = torch.tensor(
        [
            [[3.0, 1.0], [0.0, 9.0]],
            [[0.0, 5.0], [9.0, 0.0]],
            [[1.0, 1.0], [0.0, 9.0]],
        ]
    )
    action = net.normalized_action(BCOutput(torch.zeros(3, 256), continuous, grip_logits))
    grips = torch.tensor([2.0, -2.0, 2.0])
    expected = torch.cat(
        [continuous[:, 0, :gripper_index], grips[:, None], continuous[:, 0, gripper_index:]], 1
    )
    assert action.shape == (3, 4)
    torch.testing.assert_close(action, expected)
    assert action[:, gripper_index].tolist() == [2.0, -2.0, 2.0]


def test_normalized_action_without_gripper_is_offset_zero() -> None:
    net = BCNetwork("resnet18_narrow", 3, proprio_dim=0, action_dim=5, num_offsets=3)
    continuous = torch.randn(2, 3, 5)
    action = net.normalized_action(BCOutput(torch.zeros(2, 256), continuous, None))
    torch.testing.assert_close(action, continuous[:, 0])


def test_head_init_is_v1() -> None:
    torch.manual_seed(0)
    net = BCNetwork("resnet18_narrow", 3, proprio_dim=8, action_dim=28, num_offsets=4)  # Dense(264 -> 112)
    kernel_limit = math.sqrt(3.0 / 264)
    bias_limit = math.sqrt(1.0 / 112)
    assert net.head.weight.abs().max().item() <= kernel_limit
    assert net.head.weight.abs().max().item() > 0.99 * kernel_limit
    assert abs(net.head.weight.std().item() / (kernel_limit / math.sqrt(3.0)) - 1.0) < 0.05
    assert net.head.bias.abs().max().item() <= bias_limit
    assert net.head.bias.abs().max().item() > 0.8 * bias_limit


def test_adam_steps_on_a_fixed_batch_reduce_the_loss() -> None:
    torch.manual_seed(0)
    net = _pick_net().train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, eps=1e-7)
    image = torch.rand(8, 3, 60, 60) * 2 - 1
    proprio = torch.randn(8, 8)
    target = torch.randn(8, 4, 3)
    labels = torch.randint(0, 2, (8, 4))
    losses = []
    for _ in range(6):
        loss, _ = bc_loss(net(image, proprio), target, labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def test_channels_last_and_bf16_autocast_forward() -> None:
    torch.manual_seed(0)
    net = _pick_net(9).train().to(memory_format=torch.channels_last)
    image = (torch.rand(4, 9, 60, 60) * 2 - 1).contiguous(memory_format=torch.channels_last)
    labels = torch.randint(0, 2, (4, 4))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(image, torch.randn(4, 8))
        loss, stats = bc_loss(out, torch.zeros(4, 4, 3), labels)
    assert out.continuous.dtype == torch.bfloat16
    assert loss.dtype == torch.float32 and torch.isfinite(loss)
    loss.backward()
    assert net.encoder.stem[0].weight.grad is not None


def test_input_errors() -> None:
    net = _pick_net()
    image = torch.zeros(2, 3, 60, 60)
    with pytest.raises(ValueError, match=r"BC proprio: expected shape \[2, 8\], got \[2, 7\]"):
        net(image, torch.zeros(2, 7))
    with pytest.raises(ValueError, match=r"BC proprio: expected shape \[2, 8\], got None"):
        net(image)
    with pytest.raises(ValueError, match=r"BC image: expected shape \[\*, 3, \*, \*\], got \[2, 9, 60, 60\]"):
        net(torch.zeros(2, 9, 60, 60), torch.zeros(2, 8))
    with pytest.raises(ValueError, match="float tensor scaled to \\[-1, 1\\]; got dtype torch.uint8"):
        net(torch.zeros(2, 3, 60, 60, dtype=torch.uint8), torch.zeros(2, 8))
    with pytest.raises(ValueError, match="BC continuous"):
        net.normalized_action(BCOutput(torch.zeros(2, 256), torch.zeros(2, 4, 4), torch.zeros(2, 4, 2)))
    with pytest.raises(ValueError, match="no gripper logits"):
        net.normalized_action(BCOutput(torch.zeros(2, 256), torch.zeros(2, 4, 3), None))


def test_image_only_network_takes_no_proprio() -> None:
    net = BCNetwork("resnet18_narrow", 3, proprio_dim=0, action_dim=4, gripper_index=0).eval()
    with torch.no_grad():
        out = net(torch.zeros(1, 3, 60, 60))
    assert net.head.in_features == 256
    assert out.continuous.shape == (1, 4, 3)


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match="unknown BC encoder 'vit'"):
        BCNetwork("vit", 3, 8, 4)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown BC head 'mlp'"):
        BCNetwork("resnet18_narrow", 3, 8, 4, head="mlp")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"`gripper_index` must be in \[0, 4\).*got 4"):
        BCNetwork("resnet18_narrow", 3, 8, 4, gripper_index=4)
    with pytest.raises(ConfigError, match="action_dim >= 2.*got action_dim=1"):
        BCNetwork("resnet18_narrow", 3, 8, 1, gripper_index=0)
    with pytest.raises(ConfigError, match="num_offsets=0"):
        BCNetwork("resnet18_narrow", 3, 8, 4, num_offsets=0)
    with pytest.raises(ConfigError, match="needs `image_size`"):
        BCNetwork("handvil", 9, 8, 28)
    with pytest.raises(ConfigError, match="in_channels=8, num_frames=3"):
        BCNetwork("handvil", 8, 8, 28, image_size=64)
