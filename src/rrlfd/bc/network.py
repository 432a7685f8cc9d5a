"""The BC network: an image encoder, the proprioception concatenated to its features, and the action head.

docs/original.md §4.3–4.4 and §4.7. The encoder features and the normalized proprioception are concatenated in
the original's order [features, proprioception]. The head predicts the action at each of the K target offsets
(t, t+10, t+20, t+30 by default):

- ``"linear"`` (the ResNet's, docs/original.md §4.3): one Dense layer, no hidden layer, no activation (264 →
20 for Pick);
- ``"handvil"`` (docs/original.md §4.7): Dense(128 + P) → tanh → Dense.

Output layout, per offset block: with a binary gripper, 2 logits (0 = open, 1 = close) followed by the D − 1
normalized continuous components; without one (Adroit), the D normalized continuous components. The gripper
command is never normalized: at inference it is +2 (open) or −2 (close), docs/original.md §4.4.

Shapes: B batch, K target offsets, D action dims (Dc continuous ones), F feature dims, P proprioception dims,
C/H/W image.
"""

from __future__ import annotations

from typing import Literal, NamedTuple, get_args

import torch
from torch import Tensor, nn

from rrlfd.errors import ConfigError
from rrlfd.nets.conv_init import init_v1_
from rrlfd.nets.handvil import HandVilNet
from rrlfd.nets.resnet import ResNet18Narrow
from rrlfd.utils import check_shape

EncoderName = Literal["resnet18_narrow", "handvil"]
HeadName = Literal["linear", "handvil"]

NUM_GRIP_CLASSES = 2
"""Gripper classes per offset: 0 = open, 1 = close."""
GRIP_OPEN = 0
"""Class index of "open"."""
GRIP_CLOSE = 1
"""Class index of "close"."""
GRIP_COMMAND = 2.0
"""Magnitude of the gripper command: +2 opens, -2 closes (never normalized)."""
DEFAULT_NUM_OFFSETS = 4
"""K of the original: targets at t, t+10, t+20, t+30."""
HANDVIL_HIDDEN_BASE = 128
"""The hand_vil head's hidden layer has this many units plus the proprioception size."""

_DEFAULT_HEAD: dict[str, HeadName] = {"resnet18_narrow": "linear", "handvil": "handvil"}


class BCOutput(NamedTuple):
    """What the BC network predicts for a batch.

    Attributes:
        features: [B, F] encoder features (the residual agent's ``feats``).
        continuous: [B, K, Dc] normalized continuous action components at each offset, in the env's action
            order with the gripper removed.
        grip_logits: [B, K, 2] gripper logits (0 = open, 1 = close), or ``None`` without a binary gripper.
    """

    features: Tensor
    continuous: Tensor
    grip_logits: Tensor | None


class BCNetwork(nn.Module):
    """Behavioural-cloning network of RRLfD (Alakuijala et al. 2021): encoder, [features, proprio], head.

    Args:
        encoder: ``"resnet18_narrow"`` (UR5, early fusion) or ``"handvil"`` (Adroit alternative, late fusion).
        in_channels: C, the image channels: frames × channels per frame (3 for 3 depth frames, 9 for 3 RGB).
        proprio_dim: P, the size of the normalized proprioception vector (0 for image only).
        action_dim: D, the size of the env's action vector (the gripper command included).
        num_offsets: K, the number of target offsets predicted.
        gripper_index: index of the binary gripper command in the env action, or ``None`` (all continuous).
        num_frames: T, the frames stacked in ``in_channels`` (``"handvil"`` splits the channels into frames).
        image_size: side of the square input frames; required by ``"handvil"``, whose fc1 depends on it.
        head: ``"linear"`` or ``"handvil"``; ``None`` picks the encoder's own (``"linear"`` for the ResNet,
            ``"handvil"`` for HandVilNet).

    Raises:
        ConfigError: if a size is not positive, ``gripper_index`` is outside the action, the encoder or head
            is unknown, or the channels or image size do not suit the encoder.
    """

    def __init__(
        self,
        encoder: EncoderName,
        in_channels: int,
        proprio_dim: int,
        action_dim: int,
        *,
        num_offsets: int = DEFAULT_NUM_OFFSETS,
        gripper_index: int | None = None,
        num_frames: int = 3,
        image_size: int | None = None,
        head: HeadName | None = None,
    ) -> None:
        super().__init__()
        _check_config(encoder, proprio_dim, action_dim, num_offsets, gripper_index, head)
        self.encoder_name = encoder
        self.proprio_dim = proprio_dim
        self.action_dim = action_dim
        self.num_offsets = num_offsets
        self.gripper_index = gripper_index
        self.head_name: HeadName = _DEFAULT_HEAD[encoder] if head is None else head
        self.encoder = _build_encoder(encoder, in_channels, num_frames, image_size)
        self.in_channels = in_channels
        self.feature_dim: int = self.encoder.feature_dim
        self.continuous_dim = action_dim - 1 if gripper_index is not None else action_dim
        self.num_grip_logits = NUM_GRIP_CLASSES if gripper_index is not None else 0
        self.block_dim = self.num_grip_logits + self.continuous_dim
        head_in = self.feature_dim + proprio_dim
        head_out = num_offsets * self.block_dim
        if self.head_name == "linear":
            self.head: nn.Module = nn.Linear(head_in, head_out)
        else:
            hidden = HANDVIL_HIDDEN_BASE + proprio_dim
            self.head = nn.Sequential(nn.Linear(head_in, hidden), nn.Tanh(), nn.Linear(hidden, head_out))
        init_v1_(self.head)

    def forward(self, image: Tensor, proprio: Tensor | None = None) -> BCOutput:
        """Predict the actions at the K offsets.

        Args:
            image: [B, C, H, W] float frames scaled to [-1, 1] (``rrlfd.keys.BATCH_IMAGE``).
            proprio: [B, P] normalized proprioception (``rrlfd.keys.BATCH_PROPRIO``); ``None`` only if P = 0.

        Returns:
            The features, continuous components and gripper logits (``BCOutput``).

        Raises:
            ValueError: if ``image`` is not a float tensor of shape [B, C, H, W] or ``proprio`` is not [B, P].
        """
        if not torch.is_floating_point(image):
            raise ValueError(
                f"BC image must be a float tensor scaled to [-1, 1]; got dtype {image.dtype} (convert uint8 "
                "frames with (x - 127.5) / 127.5)."
            )
        check_shape(image, (None, self.in_channels, None, None), "BC image")
        batch_size = image.shape[0]
        features = self.encoder(image)  # [B, F]
        if proprio is None:
            if self.proprio_dim > 0:
                raise ValueError(f"BC proprio: expected shape [{batch_size}, {self.proprio_dim}], got None.")
            head_in = features
        else:
            check_shape(proprio, (batch_size, self.proprio_dim), "BC proprio")
            head_in = torch.cat([features, proprio.to(features.dtype)], dim=1)  # [B, F + P]
        blocks = self.head(head_in).reshape(batch_size, self.num_offsets, self.block_dim)  # [B, K, block]
        grip_logits = blocks[..., : self.num_grip_logits] if self.num_grip_logits else None  # [B, K, 2]
        continuous = blocks[..., self.num_grip_logits :]  # [B, K, Dc]
        return BCOutput(features=features, continuous=continuous, grip_logits=grip_logits)

    def normalized_action(self, output: BCOutput) -> Tensor:
        """Turn the offset-0 prediction into a normalized action in the env's action layout.

        The gripper component is +2 if "open" has the larger logit (ties go to open) and −2 otherwise; it is
        never normalized. The continuous components are as predicted; the caller denormalizes them.

        Args:
            output: the network's output for a batch.

        Returns:
            [B, D] normalized actions.

        Raises:
            ValueError: if ``output`` does not match this network's layout.
        """
        batch_size = output.continuous.shape[0]
        check_shape(output.continuous, (batch_size, self.num_offsets, self.continuous_dim), "BC continuous")
        continuous = output.continuous[:, 0]  # [B, Dc]
        if self.gripper_index is None:
            return continuous
        if output.grip_logits is None:
            raise ValueError(
                "BC output has no gripper logits, but this network has a gripper at index "
                f"{self.gripper_index}; pass the output of this network's forward."
            )
        check_shape(output.grip_logits, (batch_size, self.num_offsets, NUM_GRIP_CLASSES), "BC grip logits")
        is_open = output.grip_logits[:, 0].argmax(dim=-1) == GRIP_OPEN  # [B]
        grip = torch.where(is_open, GRIP_COMMAND, -GRIP_COMMAND).to(continuous.dtype)  # [B]
        index = self.gripper_index
        return torch.cat([continuous[:, :index], grip[:, None], continuous[:, index:]], dim=1)  # [B, D]


def _check_config(
    encoder: str,
    proprio_dim: int,
    action_dim: int,
    num_offsets: int,
    gripper_index: int | None,
    head: str | None,
) -> None:
    if encoder not in _DEFAULT_HEAD:
        raise ConfigError(
            f"unknown BC encoder {encoder!r}; choose one of: {', '.join(get_args(EncoderName))}."
        )
    if head is not None and head not in get_args(HeadName):
        raise ConfigError(f"unknown BC head {head!r}; choose one of: {', '.join(get_args(HeadName))}.")
    if proprio_dim < 0 or num_offsets < 1:
        raise ConfigError(
            f"BCNetwork needs proprio_dim >= 0 and num_offsets >= 1; got proprio_dim={proprio_dim}, "
            f"num_offsets={num_offsets}."
        )
    min_action_dim = 1 if gripper_index is None else 2
    if action_dim < min_action_dim:
        raise ConfigError(
            f"BCNetwork needs action_dim >= {min_action_dim} (a gripper plus at least one continuous "
            f"component when gripper_index is set); got action_dim={action_dim}."
        )
    if gripper_index is not None and not 0 <= gripper_index < action_dim:
        raise ConfigError(
            f"`gripper_index` must be in [0, {action_dim}) for action_dim={action_dim}; got {gripper_index}."
        )


def _build_encoder(
    encoder: EncoderName, in_channels: int, num_frames: int, image_size: int | None
) -> ResNet18Narrow | HandVilNet:
    if encoder == "resnet18_narrow":
        return ResNet18Narrow(in_channels)
    if image_size is None:
        raise ConfigError("the handvil encoder needs `image_size` (its fc1 depends on it); got None.")
    if num_frames < 1 or in_channels % num_frames != 0:
        raise ConfigError(
            f"the handvil encoder splits the channels into frames, so `in_channels` must be a multiple of "
            f"`num_frames`; got in_channels={in_channels}, num_frames={num_frames}."
        )
    return HandVilNet(num_frames=num_frames, frame_channels=in_channels // num_frames, image_size=image_size)
