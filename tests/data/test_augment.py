"""Frame stacking, rotation/translation, crop and the evaluation-time preprocessing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.data import (
    AugmentParams,
    augment_frames,
    center_crop,
    crop_margin,
    draw_augment_params,
    fuse_frames,
    preprocess_frames,
    stack_indices,
)


def _params(
    angle: float = 0.0, shift: tuple[int, int] = (0, 0), crop: tuple[int, int] = (0, 0)
) -> AugmentParams:
    return AugmentParams(np.array([angle]), np.array([shift]), np.array([crop]))


def test_crop_margin_scales_with_the_image_size() -> None:
    assert [crop_margin(s) for s in (240, 128, 84, 64)] == [16, 9, 6, 4]
    assert crop_margin(84, 10) == 10
    with pytest.raises(ValueError, match="crop margin must be in"):
        crop_margin(8, 8)


def test_stack_indices_repeat_the_first_frame_of_each_episode() -> None:
    np.testing.assert_array_equal(
        stack_indices((3, 2), 3), [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4]]
    )


def test_fuse_frames_puts_frame_major_channels() -> None:
    frames = torch.arange(2 * 3 * 4 * 4 * 3).reshape(2, 3, 4, 4, 3)  # [B, T, S, S, 3]
    fused = fuse_frames(frames, rk.RGB)
    assert fused.shape == (2, 9, 4, 4)
    assert torch.equal(fused[1, 3 * 2 + 1], frames[1, 2, :, :, 1])  # frame 2, green
    with pytest.raises(ValueError, match=r"depth frames: expected \[B, T, S, S\]"):
        fuse_frames(frames, rk.DEPTH)


def test_translation_moves_the_content_right_and_down_and_fills_255() -> None:
    image = torch.zeros(1, 1, 16, 16)
    image[0, 0, 5, 7] = 100.0  # row 5, column 7
    out = augment_frames(image, _params(shift=(3, -2)), margin=0)
    assert out[0, 0, 3, 10] == 100.0 and out[0, 0, 5, 7] == 0.0
    assert torch.all(out[0, 0, :, :3] == 255.0)  # shifted in from the left: far depth
    assert torch.all(out[0, 0, -2:, :] == 255.0)  # shifted in from the bottom


def test_positive_rotation_turns_the_content_counter_clockwise_about_the_centre() -> None:
    image = torch.zeros(1, 1, 17, 17)  # centre pixel (8, 8)
    image[0, 0, 8, 13] = 50.0  # right of the centre
    out = augment_frames(image, _params(angle=90.0), margin=0)
    assert out[0, 0, 3, 8] == 50.0  # now above it
    corners = augment_frames(torch.zeros(1, 1, 17, 17), _params(angle=5.0), margin=0)
    assert corners[0, 0, 0, 0] == 255.0 and corners[0, 0, 8, 8] == 0.0


@pytest.mark.parametrize("interpolation", ["nearest", "bilinear"])
def test_identity_warp_is_exactly_the_crop(interpolation: str) -> None:
    images = torch.randint(0, 256, (2, 3, 24, 24)).float()
    params = AugmentParams(np.zeros(2), np.zeros((2, 2), np.int64), np.array([[1, 3], [2, 2]]))
    out = augment_frames(images, params, margin=4, interpolation=interpolation)  # type: ignore[arg-type]
    assert out.shape == (2, 3, 20, 20)
    torch.testing.assert_close(out[0], images[0, :, 3:23, 1:21], atol=1e-3, rtol=0)  # crop (x0, y0) = (1, 3)
    torch.testing.assert_close(out[1], center_crop(images, 4)[1], atol=1e-3, rtol=0)
    if interpolation == "nearest":
        assert torch.equal(out[1], center_crop(images, 4)[1])


def test_augmentation_is_deterministic_under_a_seed() -> None:
    images = torch.randint(0, 256, (4, 3, 32, 32)).float()
    first = draw_augment_params(np.random.default_rng(7), 4, 32, 4)
    again = draw_augment_params(np.random.default_rng(7), 4, 32, 4)
    other = draw_augment_params(np.random.default_rng(8), 4, 32, 4)
    assert torch.equal(augment_frames(images, first, 4), augment_frames(images, again, 4))
    assert not torch.equal(augment_frames(images, first, 4), augment_frames(images, other, 4))
    many = draw_augment_params(np.random.default_rng(0), 10_000, 240, 16)
    assert np.abs(many.angle_deg).max() <= 5.0 and np.abs(many.shift).max() == 10  # round(9.6)
    assert many.crop_offset.min() == 0 and many.crop_offset.max() == 15


@pytest.mark.parametrize(("image_key", "channels"), [(rk.DEPTH, 1), (rk.RGB, 3)])
def test_preprocess_frames_accepts_single_stacks_and_batches(image_key: str, channels: int) -> None:
    rgb = (3,) if image_key == rk.RGB else ()
    frames = np.random.default_rng(0).integers(0, 256, (3, 20, 20, *rgb)).astype(np.uint8)
    single = preprocess_frames(frames, image_key, margin=4)
    batch = preprocess_frames(np.stack([frames, frames]), image_key, margin=4)
    assert single.shape == (1, 3 * channels, 16, 16) and batch.shape == (2, 3 * channels, 16, 16)
    assert single.dtype == torch.float32 and single.min() >= -1 and single.max() <= 1
    assert torch.equal(batch[1], single[0])
    expected = (frames[2, 2:18, 2:18].astype(np.float32) - 127.5) / 127.5  # the newest frame, centre crop
    last = single[0, -channels:].numpy().transpose(1, 2, 0)  # [16, 16, C]
    np.testing.assert_array_equal(last, expected.reshape(16, 16, channels))
