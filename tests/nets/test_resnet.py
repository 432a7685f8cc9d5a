"""ResNet18Narrow: shapes per stage, parameter count, Keras BatchNorm momentum, v1 init, channels_last."""

import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from rrlfd.errors import ConfigError
from rrlfd.nets.conv_init import BN_EPS, BN_MOMENTUM, conv_fan_out
from rrlfd.nets.resnet import ResNet18Narrow

# Parameters of the 3-channel (3 stacked depth frames) network, counted layer by layer in
# `_expected_num_params` below: stem 9,536; stages 48,448 + 131,712 + 525,568 + 2,099,712.
NUM_PARAMS_DEPTH = 2_814_976
# 9 input channels (3 stacked RGB frames) add 6 · 7 · 7 · 64 stem weights.
NUM_PARAMS_RGB = NUM_PARAMS_DEPTH + 6 * 7 * 7 * 64


def _expected_num_params(in_channels: int) -> int:
    def bn(c: int) -> int:
        return 2 * c  # gamma, beta

    total = 7 * 7 * in_channels * 64 + bn(64)
    channels = 64
    for width in (32, 64, 128, 256):
        projection = 9 * channels * width + 9 * width * width + channels * width + 3 * bn(width)
        identity = 2 * 9 * width * width + 2 * bn(width)
        total += projection + identity
        channels = width
    return total


@pytest.mark.parametrize(
    ("in_channels", "size"),
    [(3, 60), (3, 78), (3, 224), (9, 60), (9, 78)],
)
def test_output_shape(in_channels: int, size: int) -> None:
    net = ResNet18Narrow(in_channels).eval()
    with torch.no_grad():
        feats = net(torch.rand(2, in_channels, size, size) * 2 - 1)
    assert feats.shape == (2, 256)
    assert net.feature_dim == 256
    assert torch.isfinite(feats).all()


def test_stage_shapes_for_224_input() -> None:
    net = ResNet18Narrow(3).eval()
    shapes: dict[str, tuple[int, ...]] = {}
    modules = {"stem": net.stem, "pool": net.pool} | {f"stage{i + 1}": s for i, s in enumerate(net.stages)}
    for name, module in modules.items():
        module.register_forward_hook(lambda m, i, o, name=name: shapes.__setitem__(name, tuple(o.shape)))
    with torch.no_grad():
        net(torch.zeros(1, 3, 224, 224))
    assert shapes == {
        "stem": (1, 64, 112, 112),
        "pool": (1, 64, 56, 56),
        "stage1": (1, 32, 56, 56),
        "stage2": (1, 64, 28, 28),
        "stage3": (1, 128, 14, 14),
        "stage4": (1, 256, 7, 7),
    }


def test_parameter_count() -> None:
    assert _expected_num_params(3) == NUM_PARAMS_DEPTH
    assert _expected_num_params(9) == NUM_PARAMS_RGB
    assert sum(p.numel() for p in ResNet18Narrow(3).parameters()) == NUM_PARAMS_DEPTH
    assert sum(p.numel() for p in ResNet18Narrow(9).parameters()) == NUM_PARAMS_RGB


def test_convs_are_bias_free_and_bn_uses_keras_settings() -> None:
    net = ResNet18Narrow(3)
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    bns = [m for m in net.modules() if isinstance(m, nn.BatchNorm2d)]
    assert len(convs) == 1 + 4 * 5  # stem + per stage: 2 + 1 shortcut + 2
    assert all(c.bias is None for c in convs)
    assert len(bns) == len(convs)
    assert all(b.momentum == BN_MOMENTUM == 0.9 and b.eps == BN_EPS == 1e-5 for b in bns)


def test_bn_running_stats_follow_keras_momentum() -> None:
    """Keras momentum 0.1: running <- 0.1 * running + 0.9 * batch (docs/original.md, pitfall 12)."""
    torch.manual_seed(0)
    net = ResNet18Narrow(3).train()
    stem_conv, stem_bn = net.stem[0], net.stem[1]
    captured = {}
    stem_conv.register_forward_hook(lambda m, i, o: captured.__setitem__("conv", o.detach().clone()))
    with torch.no_grad():
        stem_bn.running_mean.fill_(0.5)
        stem_bn.running_var.fill_(2.0)
        net(torch.rand(4, 3, 60, 60) * 2 - 1)
    conv_out = captured["conv"]  # [B, 64, h, w]
    batch_mean = conv_out.mean(dim=(0, 2, 3))
    batch_var = conv_out.var(dim=(0, 2, 3), unbiased=True)
    torch.testing.assert_close(stem_bn.running_mean, 0.1 * 0.5 + 0.9 * batch_mean)
    torch.testing.assert_close(stem_bn.running_var, 0.1 * 2.0 + 0.9 * batch_var)
    # PyTorch's default momentum (0.1) would leave the running mean near its old value instead.
    assert not torch.allclose(stem_bn.running_mean, 0.9 * 0.5 + 0.1 * batch_mean)


def test_conv_init_matches_variance_scaling_fan_out() -> None:
    torch.manual_seed(0)
    net = ResNet18Narrow(3)
    stage4_conv = net.stages[3][1].conv2  # 256 x 256 x 3 x 3: 589,824 weights
    fan_out = conv_fan_out(stage4_conv.weight)
    assert fan_out == 256 * 9
    target_std = math.sqrt(2.0 / fan_out)
    w = stage4_conv.weight.detach()
    assert abs(w.std().item() / target_std - 1.0) < 0.01
    assert abs(w.mean().item()) < 0.01 * target_std
    # Truncated at two standard deviations of the underlying normal (whose std is target / 0.8796).
    limit = 2.0 * target_std / 0.87962566103423978
    assert w.abs().max().item() <= limit
    assert w.abs().max().item() > 0.95 * limit
    stem = net.stem[0].weight.detach()  # fan_out = 7 * 7 * 64
    assert abs(stem.std().item() / math.sqrt(2.0 / (49 * 64)) - 1.0) < 0.05
    for bn in (m for m in net.modules() if isinstance(m, nn.BatchNorm2d)):
        assert torch.equal(bn.weight, torch.ones_like(bn.weight))
        assert torch.equal(bn.bias, torch.zeros_like(bn.bias))


def test_channels_last_gives_the_same_features() -> None:
    torch.manual_seed(0)
    net = ResNet18Narrow(9).eval()
    image = torch.rand(2, 9, 60, 60) * 2 - 1
    with torch.no_grad():
        reference = net(image)
        net_cl = net.to(memory_format=torch.channels_last)
        feats = net_cl(image.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(feats, reference, rtol=1e-4, atol=1e-5)


def test_max_pool_padding_equals_zero_padding_after_relu() -> None:
    """The original zero-pads before a valid max-pool; -inf padding is the same on ReLU outputs."""
    x = torch.relu(torch.randn(2, 4, 11, 11))
    net = ResNet18Narrow(3)
    expected = F.max_pool2d(F.pad(x, (1, 1, 1, 1)), kernel_size=3, stride=2)
    torch.testing.assert_close(net.pool(x), expected, rtol=0, atol=0)


def test_wrong_input_shape_raises() -> None:
    net = ResNet18Narrow(3)
    with pytest.raises(
        ValueError, match=r"ResNet18Narrow image: expected shape \[\*, 3, \*, \*\], got \[2, 9"
    ):
        net(torch.zeros(2, 9, 60, 60))
    with pytest.raises(ValueError, match="ResNet18Narrow image"):
        net(torch.zeros(3, 60, 60))


def test_bad_config_raises() -> None:
    with pytest.raises(ConfigError, match="in_channels=0"):
        ResNet18Narrow(0)
    with pytest.raises(ConfigError, match=r"widths=\(32, 64\)"):
        ResNet18Narrow(3, widths=(32, 64))
