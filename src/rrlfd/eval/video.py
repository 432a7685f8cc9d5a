"""Writing rollout frames to MP4."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

_MIN_VIDEO_SIZE = 240  # small frames (64-84 px) are upscaled by an integer factor so that they can be watched


def _upscale(frame: np.ndarray, factor: int) -> np.ndarray:
    return frame if factor == 1 else frame.repeat(factor, axis=0).repeat(factor, axis=1)


def side_by_side(left: Sequence[np.ndarray], right: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Put two videos next to each other; the shorter one holds its last frame.

    Args:
        left: frames [H, W, 3] uint8.
        right: frames [H, W, 3] uint8 of the same size.

    Returns:
        frames [H, 2W + gap, 3].
    """
    n = max(len(left), len(right))
    gap = np.full((left[0].shape[0], 4, 3), 255, dtype=np.uint8)
    return [
        np.concatenate([left[min(i, len(left) - 1)], gap, right[min(i, len(right) - 1)]], axis=1)
        for i in range(n)
    ]


def write_video(path: Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    """Write RGB frames to an MP4 file (H.264 through imageio-ffmpeg).

    Args:
        path: output file (parents are created).
        frames: uint8 [H, W, 3] frames (grayscale [H, W] is expanded).
        fps: frames per second (the envs run at 10 Hz).

    Returns:
        The path written.
    """
    import imageio.v2 as imageio

    if not frames:
        raise ValueError(f"no frames to write to {path}.")
    path.parent.mkdir(parents=True, exist_ok=True)
    first = np.asarray(frames[0])
    factor = max(1, -(-_MIN_VIDEO_SIZE // max(first.shape[0], 1)))
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=1) as writer:
        for frame in frames:
            frame = np.asarray(frame)
            if frame.ndim == 2:
                frame = np.repeat(frame[..., None], 3, axis=-1)
            frame = _upscale(frame, factor)
            if frame.shape[0] % 2 or frame.shape[1] % 2:  # H.264 needs even sizes
                frame = np.pad(frame, ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)))
            writer.append_data(frame)
    return path
