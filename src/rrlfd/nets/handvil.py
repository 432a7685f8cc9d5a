"""The Adroit alternative BC encoder: the small conv net of Jain et al. (2019), with late fusion.

This is the original's ``HandVilNet`` up to its first dense layer (docs/original.md §4.7). Each frame goes
through the same convolutions on its own:

| layer | output for a 128 input |
|---|---|
| conv 3×3 valid, 16 → BN → ReLU → max-pool 2 | [16, 63, 63] |
| conv 3×3 valid, 32 → BN → ReLU → max-pool 2 → dropout 0.2 | [32, 30, 30] |
| conv 3×3 valid, 32 → BN → ReLU → max-pool 2 | [32, 14, 14] |
| conv 3×3 valid, 32 → BN → ReLU → flatten | [4608] |

The T flattened maps are concatenated (frame-major, oldest first) and fc1 (200, tanh) gives the features. The
rest of the original head (fc2 with 128 + robot_dim units, tanh, then the output layer) is the ``"handvil"``
head of ``rrlfd.bc.network.BCNetwork``.

Shapes: B batch, T frames, C/H/W image (C = T · channels per frame), F feature dims.
"""

from __future__ import annotations

from torch import Tensor, nn

from rrlfd.errors import ConfigError
from rrlfd.nets.conv_init import batch_norm_2d, init_v1_
from rrlfd.utils import check_shape

FEATURE_DIM = 200
"""Units of fc1, the feature size given to the residual agent (the original's ``base_feat_size``)."""
DEFAULT_IMAGE_SIZE = 128
"""Adroit frame size of the original."""
DROPOUT_RATE = 0.2
"""Dropout after the second conv block."""

_CONV_FILTERS = (16, 32, 32, 32)
_KERNEL = 3
_POOL = 2
_DROPOUT_AFTER = 1  # index of the conv block followed by dropout
_NUM_POOLED_BLOCKS = 3  # the last conv block has no max-pool


def conv_output_size(image_size: int) -> int:
    """Return the side of the last conv map for a square frame of side ``image_size`` (12 for 128)."""
    size = image_size
    for index in range(len(_CONV_FILTERS)):
        size -= _KERNEL - 1  # valid 3×3 conv
        if index < _NUM_POOLED_BLOCKS:
            size //= _POOL
    return size


def min_image_size() -> int:
    """Return the smallest frame side for which the last conv map is not empty (38)."""
    size = 1
    while conv_output_size(size) < 1:
        size += 1
    return size


class HandVilNet(nn.Module):
    """Late-fusion conv encoder of hand_vil (Jain et al. 2019), used for Adroit by RRLfD (Alakuijala 2021).

    Args:
        num_frames: T, the number of stacked frames in the input.
        frame_channels: channels per frame (3 for RGB).
        image_size: side of the square input frames (H = W).

    Raises:
        ConfigError: if a count is not positive or the frames are too small for the four conv blocks.
    """

    def __init__(
        self, num_frames: int = 3, frame_channels: int = 3, image_size: int = DEFAULT_IMAGE_SIZE
    ) -> None:
        super().__init__()
        if num_frames < 1 or frame_channels < 1:
            raise ConfigError(
                f"HandVilNet needs positive counts; got num_frames={num_frames}, "
                f"frame_channels={frame_channels}."
            )
        map_size = conv_output_size(image_size)
        if map_size < 1:
            raise ConfigError(
                f"HandVilNet frames of {image_size} px are too small for its four conv blocks; use frames "
                f"of at least {min_image_size()} px."
            )
        self.num_frames = num_frames
        self.frame_channels = frame_channels
        self.image_size = image_size
        layers: list[nn.Module] = []
        channels = frame_channels
        for index, filters in enumerate(_CONV_FILTERS):
            layers += [nn.Conv2d(channels, filters, _KERNEL), batch_norm_2d(filters), nn.ReLU(inplace=True)]
            if index < _NUM_POOLED_BLOCKS:
                layers.append(nn.MaxPool2d(_POOL))
            if index == _DROPOUT_AFTER:
                layers.append(nn.Dropout(DROPOUT_RATE))
            channels = filters
        self.convs = nn.Sequential(*layers)
        self.frame_feature_dim = channels * map_size * map_size
        self.fc1 = nn.Linear(num_frames * self.frame_feature_dim, FEATURE_DIM)
        self.feature_dim = FEATURE_DIM
        init_v1_(self)

    @property
    def in_channels(self) -> int:
        """C, the input channels: frames × channels per frame."""
        return self.num_frames * self.frame_channels

    def forward(self, image: Tensor) -> Tensor:
        """Encode a batch of stacked frames.

        Args:
            image: [B, C, H, W] float frames in [-1, 1], C = T · channels per frame with frame t in channels
                [t · c, (t + 1) · c), oldest first; H = W = ``image_size``.

        Returns:
            [B, F] features, F = 200, in (-1, 1).

        Raises:
            ValueError: if ``image`` does not have the shape above.
        """
        size = self.image_size
        check_shape(image, (None, self.in_channels, size, size), "HandVilNet image")
        batch_size = image.shape[0]
        frames = image.reshape(
            batch_size * self.num_frames, self.frame_channels, size, size
        )  # [B·T, c, H, W]
        maps = self.convs(frames)  # [B·T, 32, h, w]
        fused = maps.reshape(batch_size, self.num_frames * self.frame_feature_dim)  # [B, T·32·h·w]
        return self.fc1(fused).tanh()  # [B, F]
