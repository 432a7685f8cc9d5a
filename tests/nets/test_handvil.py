"""HandVilNet: per-frame conv shapes, late fusion, dropout, init and input checks."""

import math

import pytest
import torch
from torch import nn

from rrlfd.errors import ConfigError
from rrlfd.nets.conv_init import BN_MOMENTUM
from rrlfd.nets.handvil import FEATURE_DIM, HandVilNet, conv_output_size, min_image_size


def test_feature_shape_and_range_for_128px_rgb() -> None:
    torch.manual_seed(0)
    net = HandVilNet(num_frames=3, frame_channels=3, image_size=128).eval()
    with torch.no_grad():
        feats = net(torch.rand(2, 9, 128, 128) * 2 - 1)
    assert feats.shape == (2, FEATURE_DIM) == (2, 200)
    assert net.feature_dim == 200
    assert feats.abs().max() < 1.0  # tanh


def test_conv_map_sizes_follow_the_spec() -> None:
    # 128 -> 126 -> 63 -> 61 -> 30 -> 28 -> 14 -> 12: 12 * 12 * 32 = 4608 per frame.
    assert conv_output_size(128) == 12
    net = HandVilNet(num_frames=3, frame_channels=3, image_size=128)
    assert net.frame_feature_dim == 4608
    assert net.fc1.in_features == 3 * 4608
    with torch.no_grad():
        maps = net.convs.eval()(torch.zeros(1, 3, 128, 128))
    assert maps.shape == (1, 32, 12, 12)
    assert min_image_size() == 38
    assert conv_output_size(38) == 1 and conv_output_size(37) == 0


def test_late_fusion_runs_the_convs_on_each_frame() -> None:
    torch.manual_seed(0)
    net = HandVilNet(num_frames=3, frame_channels=3, image_size=64).eval()
    image = torch.rand(2, 9, 64, 64) * 2 - 1
    with torch.no_grad():
        per_frame = [net.convs(image[:, 3 * t : 3 * (t + 1)]).flatten(1) for t in range(3)]
        expected = torch.tanh(net.fc1(torch.cat(per_frame, dim=1)))
        torch.testing.assert_close(net(image), expected)
    # Changing the last frame changes only the last frame's block of conv maps.
    changed = image.clone()
    changed[:, 6:] = 0.0
    with torch.no_grad():
        maps = net.convs(changed.reshape(6, 3, 64, 64)).reshape(2, 3, -1)
        torch.testing.assert_close(maps[:, 0], per_frame[0])
        torch.testing.assert_close(maps[:, 1], per_frame[1])
        assert not torch.allclose(maps[:, 2], per_frame[2])


def test_dropout_only_in_training() -> None:
    torch.manual_seed(0)
    net = HandVilNet(num_frames=1, frame_channels=3, image_size=64)
    dropouts = [m for m in net.modules() if isinstance(m, nn.Dropout)]
    assert len(dropouts) == 1 and dropouts[0].p == 0.2
    image = torch.rand(4, 3, 64, 64)
    with torch.no_grad():
        net.eval()
        torch.testing.assert_close(net(image), net(image))
        net.train()
        assert not torch.allclose(net(image), net(image))


def test_v1_init_and_keras_batch_norm() -> None:
    torch.manual_seed(0)
    net = HandVilNet(num_frames=3, frame_channels=3, image_size=128)
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [16, 32, 32, 32]
    assert all(torch.equal(c.bias, torch.zeros_like(c.bias)) for c in convs)
    assert all(m.momentum == BN_MOMENTUM for m in net.modules() if isinstance(m, nn.BatchNorm2d))
    last_conv = convs[-1].weight.detach()  # 32 x 32 x 3 x 3, fan_out = 288
    assert abs(last_conv.std().item() / math.sqrt(2.0 / 288) - 1.0) < 0.05
    fc1 = net.fc1
    kernel_limit = math.sqrt(3.0 / fc1.in_features)
    assert fc1.weight.abs().max().item() <= kernel_limit
    assert abs(fc1.weight.std().item() / (kernel_limit / math.sqrt(3.0)) - 1.0) < 0.01
    bias_limit = math.sqrt(1.0 / fc1.out_features)
    assert fc1.bias.abs().max().item() <= bias_limit
    assert fc1.bias.abs().max().item() > 0.8 * bias_limit


def test_wrong_input_shape_raises() -> None:
    net = HandVilNet(num_frames=3, frame_channels=3, image_size=64)
    with pytest.raises(
        ValueError, match=r"HandVilNet image: expected shape \[\*, 9, 64, 64\], got \[1, 9, 60"
    ):
        net(torch.zeros(1, 9, 60, 60))
    with pytest.raises(ValueError, match="HandVilNet image"):
        net(torch.zeros(1, 3, 64, 64))


def test_bad_config_raises() -> None:
    with pytest.raises(ConfigError, match="32 px are too small.*at least 38 px"):
        HandVilNet(image_size=32)
    with pytest.raises(ConfigError, match="num_frames=0"):
        HandVilNet(num_frames=0)
