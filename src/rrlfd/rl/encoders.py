"""Trainable image encoders in front of an RL learner's networks, for the methods that learn from pixels.

Shapes: B batch, F flat observation, K pixel columns, C channels, S image side, E encoder features, R = F − K.

The actors and the replay deal in flat observations; for RL from images (the paper's from-scratch baseline)
and the fine-tuning of the whole BC network, K of the F columns are the stacked camera frames (uint8 values in
the replay). ``ObservationNet`` turns such an observation into [encoder features, the other columns], which
the policy and critic take as their input. As in Acme's DMPO learner (docs/original.md §7, the original's
``agents.ObservationNet``), the encoder is shared and trained by the critic's loss only: the policy sees its
output through a stop-gradient. The learner encodes o_t once with the *target* encoder, for the target
policy, the target critic and the policy loss, and o_tm1 with the online encoder for the critic's loss: two
encoder passes a step, as Acme's (``split_observation``). The learner augments each batch with DrQ's random
shift (Kostrikov et al. 2020, "Image Augmentation Is All You Need"): replicate padding and a random crop
back to the frame size.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor, nn

from rrlfd.data.augment import center_crop, fuse_frames, scale_to_unit
from rrlfd.errors import ConfigError
from rrlfd.nets.resnet import ResNet18Narrow

DRQ_SHIFT_PAD = 4
"""DrQ's padding at 84 px; scaled to the frame size (at least 1 pixel)."""
DRQ_FEATURES = 50
"""DrQ's encoder output size."""
ENCODERS = ("drq", "resnet18_narrow", "bc")
"""Trainable encoders: DrQ's conv net, a fresh half-width ResNet-18, or a copy of a BC network's encoder."""


@dataclass(frozen=True)
class PixelLayout:
    """Where the stacked camera frames sit in a flat observation.

    Args:
        start: the first pixel column.
        frame_shape: [T, S, S] (depth) or [T, S, S, 3] (RGB), the ``FrameStack`` layout.
        image_key: ``depth`` or ``rgb``.
        crop_margin: M of the centre crop the encoder sees (the BC policy's at inference; 0: none).
    """

    start: int
    frame_shape: tuple[int, ...]
    image_key: str
    crop_margin: int = 0

    @property
    def size(self) -> int:
        """K, the number of pixel columns."""
        return math.prod(self.frame_shape)

    @property
    def stop(self) -> int:
        """One past the last pixel column."""
        return self.start + self.size

    @property
    def columns(self) -> tuple[int, int]:
        """(start, stop), the replay's ``pixel_slice``."""
        return self.start, self.stop

    @property
    def channels(self) -> int:
        """C of the fused frames: T for depth, 3·T for RGB."""
        return self.frame_shape[0] * (3 if len(self.frame_shape) == 4 else 1)

    @property
    def image_size(self) -> int:
        """S − M, the side of the images the encoder sees."""
        return self.frame_shape[1] - self.crop_margin

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (checkpoint metadata)."""
        return {**asdict(self), "frame_shape": list(self.frame_shape)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PixelLayout:
        """Inverse of ``to_dict``."""
        return cls(int(data["start"]), tuple(int(n) for n in data["frame_shape"]), str(data["image_key"]),
                   int(data["crop_margin"]))  # fmt: skip

    def frames(self, obs: Tensor) -> Tensor:
        """[B, F] → [B, C, S, S] fused frames (pixel values 0 ... 255, float)."""
        pixels = obs[:, self.start : self.stop].reshape(obs.shape[0], *self.frame_shape)
        return fuse_frames(pixels, self.image_key)

    def others(self, obs: Tensor) -> Tensor:
        """[B, F] → [B, R], the columns that are not pixels."""
        return torch.cat([obs[:, : self.start], obs[:, self.stop :]], dim=-1)


class DrQEncoder(nn.Module):
    """DrQ's encoder: four 3×3 convs of 32 filters (the first of stride 2), ReLU, Linear → LayerNorm → tanh.

    Args:
        in_channels: C.
        image_size: S − M of its inputs.
    """

    def __init__(self, in_channels: int, image_size: int) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(in_channels, 32, 3, stride=2), nn.ReLU()]
        for _ in range(3):
            layers += [nn.Conv2d(32, 32, 3, stride=1), nn.ReLU()]
        self.convs = nn.Sequential(*layers)
        side = (image_size - 3) // 2 + 1 - 6
        if side < 1:
            raise ConfigError(f"the drq encoder needs images of at least 15 px; got {image_size}.")
        self.head = nn.Sequential(nn.Linear(32 * side * side, DRQ_FEATURES), nn.LayerNorm(DRQ_FEATURES),
                                  nn.Tanh())  # fmt: skip
        self.feature_dim = DRQ_FEATURES

    def forward(self, images: Tensor) -> Tensor:
        """[B, C, S, S] in [-1, 1] → [B, E]."""
        return self.head(self.convs(images).flatten(1))


class ObservationNet(nn.Module):
    """A flat observation with pixels → [encoder features, the other columns].

    Args:
        layout: where the frames are.
        obs_dim: F.
        encoder: maps [B, C, S − M, S − M] images in [-1, 1] to [B, E]; has ``feature_dim``.
        encoder_name: its name in ``ENCODERS`` (checkpoint metadata).
    """

    def __init__(self, layout: PixelLayout, obs_dim: int, encoder: nn.Module, encoder_name: str) -> None:
        super().__init__()
        if not 0 <= layout.start < layout.stop <= obs_dim:
            raise ConfigError(f"pixel columns {layout.columns} do not fit a {obs_dim}-d observation.")
        self.layout, self.obs_dim, self.encoder = layout, obs_dim, encoder
        self.encoder_name = encoder_name
        self.output_dim = int(encoder.feature_dim) + obs_dim - layout.size

    def forward(self, obs: Tensor) -> Tensor:
        """[B, F] → [B, E + R]."""
        images = scale_to_unit(center_crop(self.layout.frames(obs), self.layout.crop_margin))
        return torch.cat([self.encoder(images.to(obs.dtype)), self.layout.others(obs)], dim=-1)


def make_encoder(name: str, layout: PixelLayout, bc_encoder: nn.Module | None = None) -> nn.Module:
    """The trainable encoder ``name`` (one of ``ENCODERS``) for images of ``layout``.

    Raises:
        ConfigError: an unknown name, or ``bc`` without a BC network's encoder.
    """
    if name == "drq":
        return DrQEncoder(layout.channels, layout.image_size)
    if name == "resnet18_narrow":
        return ResNet18Narrow(layout.channels)
    if name == "bc":
        if bc_encoder is None:
            raise ConfigError(
                "`encoder` 'bc' copies a BC network's encoder; train on a BC base (`--bc RUN`)."
            )
        return copy.deepcopy(bc_encoder).requires_grad_(True).train()
    raise ConfigError(f"unknown encoder {name!r}; choose one of: {', '.join(ENCODERS)}.")


class EncodedPolicy(nn.Module):
    """A policy behind a shared ``ObservationNet`` whose output it sees through a stop-gradient (Acme's DMPO).

    ``obs_dim`` is the flat F; ``forward`` and ``sample_bound`` are the inner policy's.
    """

    def __init__(self, observation: ObservationNet, policy: nn.Module) -> None:
        super().__init__()
        self.observation, self.inner = observation, policy
        self.obs_dim, self.action_dim = observation.obs_dim, policy.action_dim
        self.sample_bound = policy.sample_bound

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """[B, F] → ([B, D], [B, D]) the inner policy's (mean, std)."""
        return self.inner(self.observation(obs).detach())


class EncodedCritic(nn.Module):
    """A categorical critic behind the shared ``ObservationNet`` (the critic's loss trains the encoder)."""

    def __init__(self, observation: ObservationNet, critic: nn.Module) -> None:
        super().__init__()
        self.observation, self.inner = observation, critic
        self.obs_dim, self.action_dim = observation.obs_dim, critic.action_dim

    @property
    def atoms(self) -> Tensor:
        """[K] the inner critic's atoms."""
        return self.inner.atoms

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        """[B, F], [B, D] → [B, K] logits."""
        return self.inner(self.observation(obs), action)

    def forward_tiled(self, obs: Tensor, actions: Tensor) -> Tensor:
        """[B, F], [N, B, D] → [N, B, K] logits (the observation encoded once)."""
        return self.inner.forward_tiled(self.observation(obs), actions)

    def mean(self, logits: Tensor) -> Tensor:
        """[..., K] → [...] expected values."""
        return self.inner.mean(logits)


def split_observation(network: nn.Module) -> tuple[nn.Module | None, nn.Module]:
    """(the shared ``ObservationNet``, the network behind it) of an encoded network, else (None, network)."""
    if isinstance(network, (EncodedPolicy, EncodedCritic)):
        return network.observation, network.inner
    return None, network


def random_shift(obs: Tensor, generator: torch.Generator, layout: PixelLayout) -> Tensor:
    """DrQ's augmentation of the pixel columns: pad each image by P (replicating the border), crop S × S back.

    P = round(4·S/84), at least 1; every sample gets its own integer offset in 0 ... 2P, and the same one for
    all its stacked frames, so the pixels stay integers (the replay's uint8 values).

    Args:
        obs: [B, F] flat observations.
        generator: draws the offsets (the learner's, so a resumed run draws the same ones).
        layout: where the frames are.

    Returns:
        [B, F] with the frames shifted (a new tensor).
    """
    frames = obs[:, layout.start : layout.stop].reshape(obs.shape[0], *layout.frame_shape)
    rgb = len(layout.frame_shape) == 4
    images = frames.movedim(-1, 2) if rgb else frames  # [B, T(, 3), S, S]
    batch, side = obs.shape[0], layout.frame_shape[1]
    pad = max(1, round(DRQ_SHIFT_PAD * side / 84))
    flat = images.reshape(batch, -1, side, side)
    padded = nn.functional.pad(flat, (pad, pad, pad, pad), mode="replicate")  # [B, C, S + 2P, S + 2P]
    offsets = torch.randint(0, 2 * pad + 1, (batch, 2), generator=generator, device=obs.device)
    base = torch.arange(side, device=obs.device)
    rows = (offsets[:, 0:1] + base)[:, None, :, None]  # [B, 1, S, 1]
    cols = (offsets[:, 1:2] + base)[:, None, None, :]  # [B, 1, 1, S]
    index = torch.arange(batch, device=obs.device)[:, None, None, None]
    channel = torch.arange(flat.shape[1], device=obs.device)[None, :, None, None]
    shifted = padded[index, channel, rows, cols].reshape(images.shape)
    shifted = shifted.movedim(2, -1) if rgb else shifted
    out = obs.clone()
    out[:, layout.start : layout.stop] = shifted.reshape(batch, -1)
    return out


__all__ = [
    "ENCODERS",
    "DrQEncoder",
    "EncodedCritic",
    "EncodedPolicy",
    "ObservationNet",
    "PixelLayout",
    "make_encoder",
    "random_shift",
    "split_observation",
]
