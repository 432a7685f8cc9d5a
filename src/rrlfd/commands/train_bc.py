"""``rrlfd train-bc``: train the BC base policy on a demonstration dataset (or resume / report a run)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from rrlfd.bc.config import BC_PRESETS, DEFAULT_PRESET, BCConfig, PresetName
from rrlfd.utils import print_json_line

_DEFAULT = BC_PRESETS[DEFAULT_PRESET]


@dataclass(frozen=True)
class Args:
    """Train the BC policy (0.9·MSE + 0.1·CE, Adam) on an HDF5 dataset into a run directory.

    The preset gives the defaults (`paper`: the original, `cpu`: this 2-core machine, `tiny`: tests); explicit
    flags override them. The resolved config goes to `OUT/config.yaml`, the final JSON line to
    `OUT/summary.json`; `rrlfd eval --policy OUT` evaluates the `best` checkpoint.
    """

    data: Path
    """The HDF5 dataset (`rrlfd collect` / `rrlfd ingest`)."""
    out: Path
    """The run directory (e.g. `runs/pick_bc`); an existing one must hold this same run."""
    preset: PresetName = DEFAULT_PRESET
    """Defaults for every other flag: `paper`, `cpu` or `tiny`."""
    task: str | None = None
    """The task the dataset must hold (default: the dataset's)."""
    epochs: int = _DEFAULT.epochs
    """Training epochs."""
    image_size: int | Literal["original"] | None = _DEFAULT.image_size
    """Frame size the dataset must have: a size, `original` (240 px UR5, 128 px Adroit) or None (any)."""
    max_demos: int | None = _DEFAULT.data.max_episodes
    """Use only the first this many episodes of the dataset (None: all)."""
    bf16: bool = _DEFAULT.bf16
    """Train under bf16 autocast, the loss in fp32 (faster on GPUs and CPUs with AMX or AVX512-BF16;
    emulated and several times slower on AVX2-only CPUs; the `cpu` preset's default follows this CPU)."""
    bf16_simulated: bool = False
    """Train with bf16 autocast's roundings on fp32 kernels (not with `--bf16`): what bf16 does to the
    result, at about fp32 speed on a CPU where real bf16 is slow."""
    seed: int = _DEFAULT.seed
    """Seed of the initialization, sample order and augmentations."""
    workers: int = 0
    """DataLoader worker processes (0: load in the main process); the result does not depend on it."""
    resume: bool = True
    """Continue the unfinished run in `--out` (its train_state.pt); `--no-resume` refuses to touch it."""
    device: str = "cpu"
    """Torch device to train on."""
    progress: bool = True
    """Show a progress bar per epoch on stderr."""

    def config(self) -> BCConfig:
        """The preset's config with this command's overrides."""
        base = BC_PRESETS[self.preset]
        return dataclasses.replace(
            base,
            data=dataclasses.replace(base.data, max_episodes=self.max_demos),
            image_size=self.image_size,
            epochs=self.epochs,
            bf16=self.bf16,
            bf16_simulated=self.bf16_simulated,
            seed=self.seed,
        )

    @classmethod
    def from_preset(cls, preset: PresetName, data: Path, out: Path, **overrides: Any) -> Args:
        """The arguments of ``--preset PRESET`` with ``overrides`` (what the CLI builds from its flags)."""
        return dataclasses.replace(PRESETS[preset], data=data, out=out, **overrides)


def _preset_args(name: PresetName) -> Args:
    cfg = BC_PRESETS[name]
    return Args(
        data=tyro.MISSING,  # type: ignore[arg-type]  # required flags
        out=tyro.MISSING,  # type: ignore[arg-type]
        preset=name,
        epochs=cfg.epochs,
        image_size=cfg.image_size,
        max_demos=cfg.data.max_episodes,
        bf16=cfg.bf16,
        seed=cfg.seed,
    )


PRESETS: dict[str, Args] = {name: _preset_args(name) for name in BC_PRESETS}  # type: ignore[arg-type]
"""The defaults of each `--preset` (``rrlfd.cli`` applies them before the explicit flags)."""


def run(args: Args) -> dict[str, Any]:
    """Train, resume or report the run, and print the summary line."""
    from rrlfd.bc.trainer import train_bc

    summary = train_bc(
        args.config(),
        args.data,
        args.out,
        task=args.task,
        preset=args.preset,
        workers=args.workers,
        resume=args.resume,
        device=args.device,
        progress=args.progress,
    )
    print_json_line(summary)
    return summary
