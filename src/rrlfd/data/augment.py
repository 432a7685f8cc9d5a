"""Image preprocessing of the BC pipeline: frame stacking, rotation/translation, crop, scaling to [-1, 1].

As the original (docs/original.md §4.1, pitfall 15): the last ``num_frames`` frames are stacked oldest first
(the first frame of the episode repeated at its start); in training one random rotation (±5°) and one integer
translation (±4 % of the image size) per sample, shared by its frames, about the image centre, fill 255 (far
depth), then a random crop; at evaluation and validation a centre crop. The crop margin M is 16 px at 240 px,
scaled with the image size (``crop_margin``); crop offsets are drawn from 0 ... M − 1 and the centre crop
uses offset M // 2 (8 at 240 px). Frames are fused early: frame t, channel c becomes channel t·C + c, with
C = 1 for depth and C = 3 for RGB. Pixel values v become (v − 127.5)/127.5.

Rotation: a positive angle turns the content counter-clockwise on screen (as PIL's ``rotate``). Translation:
(tx, ty) moves the content tx pixels right and ty pixels down. The warp and the crop are one ``grid_sample``
over pixel centres, so with no rotation and no translation it returns the crop exactly.

Shapes: B batch, T stacked frames, C channels per frame, H = W = S image size, h = w = S − M crop size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from rrlfd import keys as rk

REFERENCE_IMAGE_SIZE = 240
"""The original's image size, at which the crop margin is ``REFERENCE_CROP_MARGIN``."""
REFERENCE_CROP_MARGIN = 16
MAX_ROTATION_DEG = 5.0
MAX_TRANSLATION_FRACTION = 0.04
FAR_FILL = 255.0
"""Value of pixels rotated or shifted in from outside the image (far depth)."""
_PIXEL_CENTRE = 127.5
RGB_CHANNELS = 3

Interpolation = Literal["nearest", "bilinear"]


def crop_margin(image_size: int, margin: int | None = None) -> int:
    """Return the crop margin M: ``margin`` if given, else round(S·16/240)."""
    if margin is None:
        margin = round(image_size * REFERENCE_CROP_MARGIN / REFERENCE_IMAGE_SIZE)
    if not 0 <= margin < image_size:
        raise ValueError(f"crop margin must be in [0, {image_size}); got {margin}.")
    return margin


def channels_per_frame(image_key: str) -> int:
    """C: 1 for depth frames, 3 for RGB."""
    if image_key not in rk.IMAGE_KEYS:
        raise ValueError(f"unknown image key {image_key!r}; expected one of {rk.IMAGE_KEYS}.")
    return RGB_CHANNELS if image_key == rk.RGB else 1


def stack_indices(episode_lengths: tuple[int, ...] | list[int], num_frames: int) -> np.ndarray:
    """Return [N, T] int64 global frame indices of each step's stack, oldest first, clamped at episode start.

    Args:
        episode_lengths: T of each episode (N = their sum; episodes are concatenated in order).
        num_frames: T, the number of stacked frames.
    """
    if num_frames < 1:
        raise ValueError(f"`num_frames` must be at least 1; got {num_frames}.")
    parts = []
    start = 0
    for length in episode_lengths:
        steps = np.arange(length, dtype=np.int64)[:, None] - np.arange(num_frames - 1, -1, -1)[None, :]
        parts.append(start + np.maximum(steps, 0))
        start += length
    return np.concatenate(parts) if parts else np.zeros((0, num_frames), dtype=np.int64)


def fuse_frames(frames: Tensor, image_key: str) -> Tensor:
    """Early fusion: [B, T, S, S] depth or [B, T, S, S, 3] RGB frames -> [B, T·C, S, S]."""
    if channels_per_frame(image_key) == 1:
        if frames.ndim != 4:
            raise ValueError(f"depth frames: expected [B, T, S, S], got {list(frames.shape)}.")
        return frames
    if frames.ndim != 5 or frames.shape[-1] != RGB_CHANNELS:
        raise ValueError(f"RGB frames: expected [B, T, S, S, 3], got {list(frames.shape)}.")
    batch, num_frames, height, width, _ = frames.shape
    return frames.permute(0, 1, 4, 2, 3).reshape(batch, num_frames * RGB_CHANNELS, height, width)


def scale_to_unit(images: Tensor) -> Tensor:
    """Map pixel values 0 ... 255 to [-1, 1] as float32."""
    return (images.to(torch.float32) - _PIXEL_CENTRE) / _PIXEL_CENTRE


def center_crop(images: Tensor, margin: int) -> Tensor:
    """Crop [B, C, S, S] images to [B, C, S − M, S − M] at offset M // 2."""
    size = images.shape[-1] - margin
    offset = margin // 2
    return images[..., offset : offset + size, offset : offset + size]


def preprocess_frames(frames: np.ndarray | Tensor, image_key: str, margin: int) -> Tensor:
    """The evaluation-time preprocessing of stacked uint8 frames, exactly as the BC data pipeline applies it.

    Args:
        frames: uint8 stacked frames, [T, S, S] (depth) or [T, S, S, 3] (RGB), or a batch of them
            [B, T, S, S(, 3)]; oldest frame first (``FrameStack``'s layout).
        image_key: ``depth`` or ``rgb``.
        margin: the crop margin M (``crop_margin(image_size)``).

    Returns:
        [B, T·C, S − M, S − M] float32 in [-1, 1] (B = 1 for unbatched input).
    """
    images = torch.as_tensor(frames)
    frame_ndim = 3 if channels_per_frame(image_key) == 1 else 4
    if images.ndim == frame_ndim:
        images = images[None]
    return scale_to_unit(center_crop(fuse_frames(images, image_key), margin))


@dataclass(frozen=True)
class AugmentParams:
    """Random augmentation of a batch.

    Args:
        angle_deg: [B] rotation angles in degrees.
        shift: [B, 2] integer translations (tx, ty) in pixels.
        crop_offset: [B, 2] crop offsets (x0, y0) in pixels, each in 0 ... M − 1.
    """

    angle_deg: np.ndarray
    shift: np.ndarray
    crop_offset: np.ndarray


def draw_augment_params(
    rng: np.random.Generator,
    batch_size: int,
    image_size: int,
    margin: int,
    *,
    max_rotation_deg: float = MAX_ROTATION_DEG,
    max_translation_fraction: float = MAX_TRANSLATION_FRACTION,
) -> AugmentParams:
    """Draw angles ~ U(±max), translations round(U(±fraction·S)) per axis, crop offsets ~ U{0 ... M − 1}."""
    angle = rng.uniform(-max_rotation_deg, max_rotation_deg, size=batch_size)
    limit = max_translation_fraction * image_size
    shift = np.rint(rng.uniform(-limit, limit, size=(batch_size, 2))).astype(np.int64)
    crop = rng.integers(0, max(margin, 1), size=(batch_size, 2))
    return AugmentParams(angle, shift, crop)


def augment_frames(
    images: Tensor, params: AugmentParams, margin: int, interpolation: Interpolation = "nearest"
) -> Tensor:
    """Rotate and translate [B, C, S, S] images about their centre (fill 255), then crop them.

    Args:
        images: [B, C, S, S] pixel values 0 ... 255 (any dtype).
        params: the batch's rotation, translation and crop offsets.
        margin: M; the output is S − M pixels wide.
        interpolation: ``nearest`` (PIL's default, as the original) or ``bilinear``.

    Returns:
        [B, C, S − M, S − M] float32 pixel values 0 ... 255 (not scaled).
    """
    batch, _, height, width = images.shape
    if height != width:
        raise ValueError(f"frames must be square; got {height}x{width}.")
    size = width - margin
    angle = torch.as_tensor(np.deg2rad(params.angle_deg), dtype=torch.float32).reshape(batch, 1, 1)
    shift = torch.as_tensor(params.shift, dtype=torch.float32).reshape(batch, 1, 1, 2)
    crop = torch.as_tensor(params.crop_offset, dtype=torch.float32).reshape(batch, 1, 1, 2)
    centre = (width - 1) / 2
    pixels = torch.arange(size, dtype=torch.float32)
    out_x = pixels.reshape(1, 1, size) + crop[..., 0]  # [B, 1, w]: output pixel in full-image coordinates
    out_y = pixels.reshape(1, size, 1) + crop[..., 1]  # [B, h, 1]
    # Undo the translation, then the rotation: p_in = Rᵀ(p_out − c − t) + c with R the on-screen CCW turn.
    dx = out_x - centre - shift[..., 0]  # [B, 1, w]
    dy = out_y - centre - shift[..., 1]  # [B, h, 1]
    cos, sin = torch.cos(angle), torch.sin(angle)
    in_x = cos * dx - sin * dy + centre  # [B, h, w]
    in_y = sin * dx + cos * dy + centre  # [B, h, w]
    grid = torch.stack([(2 * in_x + 1) / width - 1, (2 * in_y + 1) / height - 1], dim=-1)  # [B, h, w, 2]
    flipped = FAR_FILL - images.to(torch.float32)  # zero padding of 255 − x is a 255 fill of x
    warped = F.grid_sample(flipped, grid, mode=interpolation, padding_mode="zeros", align_corners=False)
    return FAR_FILL - warped
