"""The BC training config (``BCConfig``) and its named presets (``BC_PRESETS``: ``paper``, ``cpu``, ``tiny``).

``paper`` reproduces the original's run.sh (docs/original.md §1.4, §4.6): the original frame size (240 px UR5,
128 px Adroit), 100 epochs of Adam (lr 1e-3, ε 1e-7, batch 64) in fp32, and validation on the last 5 % of the
timesteps, unseeded and augmented as the original (docs/original.md, pitfalls 10–11).

``cpu`` trains in minutes on a small CPU machine: 64 or 84 px data (any size), 30 epochs, channels_last, bf16
autocast only where the CPU computes bf16 natively, and a seeded 10 % split of whole episodes validated on
centre crops, so that the ``best`` checkpoint is the one that generalizes to unseen initial states.
Proprioception dimensions that never vary in the demos are only centred (``proprio_std_floor``, see
``rrlfd.data.stats``). Its speeds, with and without bf16, are in ``benchmarks/bc_train_speed.md``.

``tiny`` is for tests: a couple of epochs of a few small batches, fp32, any image size.

Every preset feeds the network the robot proprioception beside the frames (``data.inputs`` = ``robot``, the
paper); ``none`` (images only) and ``full`` (robot proprioception and the task's full state) are the paper's
BC input ablations (Alakuijala et al. 2021: proprioception helps BC on the UR5 tasks, not on Adroit), keyed
by ``bc_input_keys``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from rrlfd.bc.loss import DEFAULT_L2_WEIGHT
from rrlfd.bc.network import EncoderName, HeadName
from rrlfd.data import BCDataConfig
from rrlfd.data.bc_dataset import BC_INPUTS, DEFAULT_INPUTS, BCInputs, bc_input_keys
from rrlfd.errors import ConfigError
from rrlfd.machine import cpu_has_native_bf16

PresetName = Literal["paper", "cpu", "tiny"]
__all__ = [  # the input settings are defined with the data pipeline, which loads their keys
    "BC_INPUTS",
    "BC_PRESETS",
    "DEFAULT_INPUTS",
    "DEFAULT_PRESET",
    "BCConfig",
    "BCInputs",
    "PresetName",
    "bc_input_keys",
    "cpu_has_native_bf16",
]

ORIGINAL_IMAGE_SIZES = {"ur5": 240, "adroit": 128}
"""The original's frame size for each suite (docs/original.md §1.4), used by ``image_size="original"``."""
KERAS_ADAM_EPS = 1e-7
"""Adam's ε in Keras (the original's optimizer); PyTorch's default is 1e-8 (docs/original.md, pitfall 13)."""
DEFAULT_STD_FLOOR = 1e-6
"""The ``cpu``/``tiny`` proprioception std floor: dimensions with σ below it are only centred."""

_ENCODERS = ("resnet18_narrow", "handvil")
_HEADS = ("linear", "handvil")
_SELECT_BY = ("val_loss", "success")


@dataclass(frozen=True)
class BCConfig:
    """How to train the BC base policy of RRLfD (Alakuijala et al. 2021); defaults are the ``paper`` preset.

    Validation runs once before training and after every epoch; the checkpoint of the lowest validation
    loss is kept as ``best`` (the original's ``ckpt``; ``select_by`` chooses by rollouts instead) and the
    last one as ``last``.
    """

    # Data.
    data: BCDataConfig = field(default_factory=lambda: BCDataConfig(augment_val=True))
    """Frames, augmentation, targets, split and normalization (``rrlfd.data.BCDataConfig``)."""
    image_size: int | Literal["original"] | None = "original"
    """S the dataset's frames must have: a size, `original` (240 px UR5, 128 px Adroit) or None (any)."""

    # Network.
    encoder: EncoderName = "resnet18_narrow"
    """Image encoder: the half-width ResNet-18 of the original, or the hand_vil convnet."""
    head: HeadName | None = None
    """Action head: `linear` (the ResNet's), `handvil` (Dense-tanh-Dense), or None for the encoder's own."""

    # Loss.
    l2_weight: float = DEFAULT_L2_WEIGHT
    """λ: weight of the regression term; the gripper cross-entropy gets 1 − λ (no gripper: MSE only)."""

    # Optimization.
    epochs: int = 100
    """Passes over the training split."""
    batch_size: int = 64
    """Samples per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate (no schedule, no weight decay, no gradient clipping)."""
    adam_eps: float = KERAS_ADAM_EPS
    """Adam ε (the Keras default of the original)."""
    max_batches_per_epoch: int | None = None
    """Stop each epoch after this many batches (None: the whole training split)."""

    # Precision.
    bf16: bool = False
    """Train and validate under bf16 autocast (the loss is computed in fp32)."""
    bf16_simulated: bool = False
    """Train and validate with bf16 autocast's roundings on fp32 kernels (``rrlfd.bc.bf16_simulation``): what
    bf16 does to the result, measured at fp32 speed on a CPU where real bf16 is emulated and slow."""
    channels_last: bool = False
    """Keep the network and its images in channels_last memory format (faster convolutions on CPU)."""

    # Checkpoint selection.
    select_by: Literal["val_loss", "success"] = "val_loss"
    """What makes the `best` checkpoint: the lowest validation loss (the original), or the most successes
    in `select_episodes` rollouts after each epoch (robomimic keeps its best-success checkpoint so), ties
    going to the lower validation loss. A low validation loss need not mean a policy that succeeds."""
    select_episodes: int = 20
    """Rollouts per epoch with `select_by success`, from reset seed `select_seed` on."""
    select_seed: int = 9000
    """The rollouts' first seed: apart from the held-out evaluation's (5000 on) and from the demos'."""

    # Reproducibility.
    seed: int = 0
    """Seed of the network initialization, the sample order and the augmentations."""

    def __post_init__(self) -> None:
        if self.encoder not in _ENCODERS:
            raise ConfigError(f"`encoder` must be one of {_ENCODERS}; got {self.encoder!r}.")
        if self.head is not None and self.head not in _HEADS:
            raise ConfigError(f"`head` must be one of {_HEADS} or None; got {self.head!r}.")
        if isinstance(self.image_size, str) and self.image_size != "original":
            raise ConfigError(f"`image_size` must be a size, 'original' or None; got {self.image_size!r}.")
        if isinstance(self.image_size, int) and self.image_size < 1:
            raise ConfigError(f"`image_size` must be positive; got {self.image_size}.")
        if not 0.0 <= self.l2_weight <= 1.0:
            raise ConfigError(f"`l2_weight` must be in [0, 1]; got {self.l2_weight}.")
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(
                f"`epochs` and `batch_size` must be at least 1; got epochs={self.epochs}, "
                f"batch_size={self.batch_size}."
            )
        if self.learning_rate <= 0 or self.adam_eps <= 0:
            raise ConfigError(
                f"`learning_rate` and `adam_eps` must be positive; got {self.learning_rate}, {self.adam_eps}."
            )
        if self.bf16 and self.bf16_simulated:
            raise ConfigError(
                "`bf16` and `bf16_simulated` exclude each other; pass `--no-bf16` with `--bf16-simulated`."
            )
        if self.select_by not in _SELECT_BY:
            raise ConfigError(f"`select_by` must be one of {_SELECT_BY}; got {self.select_by!r}.")
        if self.select_episodes < 1:
            raise ConfigError(f"`select_episodes` must be at least 1; got {self.select_episodes}.")
        if self.max_batches_per_epoch is not None and self.max_batches_per_epoch < 1:
            raise ConfigError(
                f"`max_batches_per_epoch` must be at least 1; got {self.max_batches_per_epoch}."
            )

    def expected_image_size(self, suite: str) -> int | None:
        """The frame size the dataset must have for a task of ``suite`` (``None``: any)."""
        if self.image_size == "original":
            return ORIGINAL_IMAGE_SIZES[suite]
        return self.image_size

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able (and YAML-able) dict; ``from_dict`` rebuilds the identical config."""
        out = asdict(self)
        out["data"]["target_offsets"] = list(self.data.target_offsets)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BCConfig:
        """Rebuild a config from ``to_dict``'s output."""
        values = dict(data)
        data_values = dict(values.pop("data"))
        data_values["target_offsets"] = tuple(data_values["target_offsets"])
        return cls(data=BCDataConfig(**data_values), **values)


BC_PRESETS: dict[str, BCConfig] = {
    "paper": BCConfig(),
    "cpu": BCConfig(
        data=BCDataConfig(
            val_size=0.1, split_by="episode", split_seed=0, proprio_std_floor=DEFAULT_STD_FLOOR
        ),
        image_size=None,
        epochs=30,
        bf16=cpu_has_native_bf16(),
        channels_last=True,
    ),
    "tiny": BCConfig(
        data=BCDataConfig(val_size=0.1, split_seed=0, proprio_std_floor=DEFAULT_STD_FLOOR),
        image_size=None,
        epochs=2,
        batch_size=8,
        max_batches_per_epoch=3,
    ),
}
"""The named configs: ``paper`` (the original), ``cpu`` (this 2-core machine; bf16 where native), ``tiny``."""
DEFAULT_PRESET: PresetName = "cpu"
