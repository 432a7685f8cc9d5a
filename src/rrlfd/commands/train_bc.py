"""``rrlfd train-bc``: train the BC base policy on a demonstration dataset (or resume / report a run)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from rrlfd.bc.config import BC_PRESETS, DEFAULT_PRESET, BCConfig, PresetName
from rrlfd.utils import print_json_line

ALIASES = {
    "--epochs": "--bc.epochs",
    "--max-demos": "--bc.data.max-episodes",
    "--seed": "--bc.seed",
    "--image-size": "--bc.image-size",
    "--bf16": "--bc.bf16",
    "--no-bf16": "--bc.no-bf16",
    "--bf16-simulated": "--bc.bf16-simulated",
}
"""Short forms of the flags users type most."""


@dataclass(frozen=True)
class Args:
    """Train the BC policy (0.9·MSE + 0.1·CE, Adam) on an HDF5 dataset into a run directory.

    The preset gives the defaults (`paper`: the original, `cpu`: a 2-core machine, `tiny`: tests); `--config
    RUN/config.yaml` starts from a run's settings instead; explicit flags override either. The resolved config
    goes to `OUT/config.yaml`, the final JSON line to `OUT/summary.json`; `rrlfd eval --policy OUT` evaluates
    the `best` checkpoint. Short forms: `--epochs`, `--max-demos`, `--seed`, `--image-size`, `--bf16` (for
    `--bc.epochs`, `--bc.data.max-episodes`, `--bc.seed`, `--bc.image-size`, `--bc.bf16`).
    """

    data: Path
    """The HDF5 dataset (`rrlfd collect` / `rrlfd ingest`)."""
    out: Path
    """The run directory (e.g. `runs/pick_bc`); an existing one must hold this same run."""
    preset: PresetName = DEFAULT_PRESET
    """Defaults of the BC settings: `paper`, `cpu` or `tiny`."""
    config: Path | None = None
    """A BC run's config.yaml whose settings (dataset, task, BC config) are the defaults instead."""
    task: str | None = None
    """The task the dataset must hold (default: the dataset's)."""
    bc: BCConfig = BC_PRESETS[DEFAULT_PRESET]
    workers: int = 0
    """DataLoader worker processes (0: load in the main process); the result does not depend on it."""
    resume: bool = True
    """Continue the unfinished run in `--out` (its train_state.pt); `--no-resume` refuses to touch it."""
    device: str = "cpu"
    """Torch device to train on."""
    progress: bool = True
    """Show a progress bar per epoch on stderr."""

    @classmethod
    def from_preset(cls, preset: PresetName, data: Path, out: Path, **overrides: Any) -> Args:
        """The arguments of ``--preset PRESET`` with ``BCConfig`` ``overrides`` (what the CLI builds)."""
        return dataclasses.replace(
            default_args(preset, None),
            data=data,
            out=out,
            bc=dataclasses.replace(BC_PRESETS[preset], **overrides),
        )


def default_args(preset: str, config: Path | None) -> Args:
    """The defaults of ``--preset`` or, with ``--config``, of the run the file describes."""
    from rrlfd import runs

    if config is None:
        return Args(data=tyro.MISSING, out=tyro.MISSING, preset=preset, bc=BC_PRESETS[preset])  # type: ignore[arg-type]
    stored = runs.read_yaml(config)
    return Args(
        data=Path(stored["data"]["path"]),
        out=tyro.MISSING,  # type: ignore[arg-type]
        preset=stored.get("preset", preset),
        config=config,
        task=stored["task"],
        bc=BCConfig.from_dict(stored["config"]),
    )


def run(args: Args) -> dict[str, Any]:
    """Train, resume or report the run, and print the summary line."""
    from rrlfd.bc.trainer import train_bc

    summary = train_bc(
        args.bc,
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
