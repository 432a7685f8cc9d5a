"""The BC encoder of the UR5 tasks: a ResNet-18 whose four residual stages have half the usual width.

This is the original's ``Resnet18Narrow32`` (docs/original.md §4.3, pitfall 14), written in plain torch:

| stage | layers | output for a 224 input |
|---|---|---|
| stem | zero-pad 3 → conv 7×7/2 valid, 64 → BN → ReLU | [B, 64, 112, 112] |
| pool | zero-pad 1 → max-pool 3×3/2 valid | [B, 64, 56, 56] |
| stage 1 | projection block 64 → 32, stride 1 + identity block | [B, 32, 56, 56] |
| stage 2 | projection block 32 → 64, stride 2 + identity block | [B, 64, 28, 28] |
| stage 3 | projection block 64 → 128, stride 2 + identity block | [B, 128, 14, 14] |
| stage 4 | projection block 128 → 256, stride 2 + identity block | [B, 256, 7, 7] |
| head | global average pool | [B, 256] |

All convolutions are bias-free; strided 3×3 convs use symmetric zero padding 1 (PyTorch style). BatchNorm
uses the Keras momentum (``conv_init.BN_MOMENTUM``). There is no hidden FC layer: the pooled features are the
output.

Shapes: B batch, C/H/W image (C = stacked frames × channels, early fusion), F feature dims.
"""

from __future__ import annotations

from torch import Tensor, nn

from rrlfd.errors import ConfigError
from rrlfd.nets.conv_init import batch_norm_2d, init_v1_
from rrlfd.utils import check_shape

DEFAULT_STEM_CHANNELS = 64
"""Filters of the stem conv (not halved, docs/original.md, pitfall 14)."""
DEFAULT_WIDTHS = (32, 64, 128, 256)
"""Filters of the four residual stages: half of ResNet-18's (64, 128, 256, 512)."""

_STEM_KERNEL = 7
_STEM_STRIDE = 2
_STEM_PADDING = 3
_POOL_KERNEL = 3
_POOL_STRIDE = 2
_POOL_PADDING = 1
_BLOCK_KERNEL = 3
_BLOCK_PADDING = 1
_DOWNSAMPLE_STRIDE = 2


class _BasicBlock(nn.Module):
    """Two 3×3 conv–BN layers plus a shortcut, then ReLU (ResNet v1 basic block).

    A projection block (``projection=True``) has a 1×1 conv + BN shortcut and may be strided; an identity
    block adds its input unchanged.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int, projection: bool) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(
            in_channels, out_channels, _BLOCK_KERNEL, stride=stride, padding=_BLOCK_PADDING, bias=False
        )
        self.bn1 = batch_norm_2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, _BLOCK_KERNEL, padding=_BLOCK_PADDING, bias=False)
        self.bn2 = batch_norm_2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module
        if projection:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                batch_norm_2d(out_channels),
            )
        else:
            self.shortcut = nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        """Map [B, C_in, H, W] to [B, C_out, H / stride, W / stride]."""
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.shortcut(x))


class ResNet18Narrow(nn.Module):
    """Half-width ResNet-18 encoder of RRLfD (Alakuijala et al. 2021), the original's ``Resnet18Narrow32``.

    It maps stacked frames scaled to [-1, 1] to a globally average-pooled feature vector. It works with
    ``channels_last`` inputs and weights (``model.to(memory_format=torch.channels_last)``).

    Args:
        in_channels: C, the input channels: 3 for three stacked depth frames, 9 for three RGB frames.
        stem_channels: filters of the stem conv.
        widths: filters of the four residual stages; the last one is the feature size F.

    Raises:
        ConfigError: if a channel count is not positive or ``widths`` does not have four entries.
    """

    def __init__(
        self,
        in_channels: int,
        stem_channels: int = DEFAULT_STEM_CHANNELS,
        widths: tuple[int, ...] = DEFAULT_WIDTHS,
    ) -> None:
        super().__init__()
        if in_channels < 1 or stem_channels < 1:
            raise ConfigError(
                f"ResNet18Narrow needs positive channel counts; got in_channels={in_channels}, "
                f"stem_channels={stem_channels}."
            )
        if len(widths) != len(DEFAULT_WIDTHS) or min(widths) < 1:
            raise ConfigError(
                f"ResNet18Narrow needs {len(DEFAULT_WIDTHS)} positive stage widths; got widths={widths}."
            )
        self.in_channels = in_channels
        self.stem = nn.Sequential(
            nn.Conv2d(
                in_channels,
                stem_channels,
                _STEM_KERNEL,
                stride=_STEM_STRIDE,
                padding=_STEM_PADDING,
                bias=False,
            ),
            batch_norm_2d(stem_channels),
            nn.ReLU(inplace=True),
        )
        # The original zero-pads before a valid max-pool. The input is a ReLU output (>= 0) and every window
        # holds at least one real pixel, so PyTorch's -inf padding gives exactly the same result.
        self.pool = nn.MaxPool2d(_POOL_KERNEL, stride=_POOL_STRIDE, padding=_POOL_PADDING)
        stages = []
        channels = stem_channels
        for index, width in enumerate(widths):
            stride = 1 if index == 0 else _DOWNSAMPLE_STRIDE
            stages.append(
                nn.Sequential(
                    _BasicBlock(channels, width, stride, projection=True),
                    _BasicBlock(width, width, 1, projection=False),
                )
            )
            channels = width
        self.stages = nn.Sequential(*stages)
        self.feature_dim = channels
        init_v1_(self)

    def forward(self, image: Tensor) -> Tensor:
        """Encode a batch of stacked frames.

        Args:
            image: [B, C, H, W] float frames in [-1, 1] (any H, W; 224 for the paper's 240 px crops).

        Returns:
            [B, F] globally average-pooled features (F = ``feature_dim``, 256 by default).

        Raises:
            ValueError: if ``image`` is not [B, C, H, W] with C = ``in_channels``.
        """
        check_shape(image, (None, self.in_channels, None, None), "ResNet18Narrow image")
        x = self.pool(self.stem(image))  # [B, 64, H / 4, W / 4]
        x = self.stages(x)  # [B, F, H / 32, W / 32]
        return x.mean(dim=(2, 3))  # [B, F]
