"""``rrlfd train-residual``: train a residual policy (DMPO or TD3) on top of a frozen base (or resume it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.residual.config import RESIDUAL_PRESETS, ResidualConfig
from rrlfd.rl.td3.config import TD3Config
from rrlfd.utils import print_json_line

PresetName = Literal["paper", "cpu", "fast", "tiny"]
DEFAULT_PRESET: PresetName = "cpu"
ALIASES = {
    "--bc": "--base",
    "--frames": "--residual.frames",
    "--c": "--residual.residual-scale",
    "--seed": "--residual.seed",
    "--num-envs": "--residual.num-envs",
    "--backend": "--residual.backend",
    "--actors": "--residual.actors",
    "--device": "--residual.device",
    "--learner": "--residual.learner",
}
"""Short forms of the flags users type most."""


@dataclass(frozen=True)
class Args:
    """Train a residual policy on a frozen base: its features, its action and the robot state.

    Evaluates at frame 0 and every `--residual.eval-every` frames on the held-out states (base + mean
    residual), logs curves to OUT/metrics.csv and TensorBoard, checkpoints, and resumes from OUT after an
    interruption. `--learner dmpo` (the paper's, `--dmpo.` flags) or `td3` (`--td3.` flags). The preset gives
    the defaults (`paper`: the original's run.sh, `cpu`: about an hour on 2 cores, `fast`: short budgets,
    `tiny`: tests); `--config RUN/config.yaml` starts from a run's settings instead. Short forms: `--bc RUN`
    (`--base bc:RUN`), `--learner`, `--frames`, `--c`, `--seed`, `--num-envs`, `--backend`, `--actors`,
    `--device` (the `--residual.` flags of the same names; `--c` is `--residual.residual-scale`).
    """

    base: str
    """The frozen base: `bc:RUN_DIR` (a `rrlfd train-bc` run), `scripted` or `scripted:NOISE` (the UR5
    scripted expert, with Gaussian action noise), or `python:package.module:factory` (`factory(task)` returns
    a BasePolicy)."""
    out: Path
    """The residual run directory; an existing one must hold this same run (it is resumed)."""
    task: str | None = None
    """The task (required for a base that is not a BC run; checked against a BC run's task)."""
    preset: PresetName = DEFAULT_PRESET
    """Defaults for the residual and learner settings: `paper`, `cpu`, `fast` or `tiny`."""
    config: Path | None = None
    """A residual run's config.yaml whose settings (base, task, residual, learner) are the defaults."""
    residual: ResidualConfig = RESIDUAL_PRESETS[DEFAULT_PRESET].residual
    dmpo: DMPOConfig = RESIDUAL_PRESETS[DEFAULT_PRESET].dmpo
    td3: TD3Config = RESIDUAL_PRESETS[DEFAULT_PRESET].td3
    progress: bool = True
    """Show a progress bar on stderr."""


def default_args(preset: str, config: Path | None) -> Args:
    """The defaults of ``--preset`` or, with ``--config``, of the run the file describes."""
    from rrlfd import runs
    from rrlfd.errors import ConfigError

    if config is None:
        settings = RESIDUAL_PRESETS[preset]
        return Args(base=tyro.MISSING, out=tyro.MISSING, preset=preset, residual=settings.residual,  # type: ignore[arg-type]
                    dmpo=settings.dmpo, td3=settings.td3)  # fmt: skip
    stored, settings = runs.read_yaml(config), RESIDUAL_PRESETS[preset]
    if stored.get("base_run") in (None, "None"):
        raise ConfigError(
            f"{config} is a run on a base built in Python, which `--config` cannot rebuild; pass `--base`."
        )
    return Args(
        base=stored["base_run"],
        out=tyro.MISSING,  # type: ignore[arg-type]
        task=stored["task"],
        preset=stored.get("preset", preset),
        config=config,
        residual=runs.config_from_dict(ResidualConfig, stored["residual"], config),
        # A run stores the settings of its own learner; the other keeps the preset's.
        dmpo=runs.config_from_dict(DMPOConfig, stored["dmpo"], config) if "dmpo" in stored else settings.dmpo,
        td3=runs.config_from_dict(TD3Config, stored["td3"], config) if "td3" in stored else settings.td3,
    )


def run(args: Args) -> dict[str, Any]:
    """Train (or resume) and print the summary line."""
    from rrlfd.experiments.pipeline import train_residual

    summary = train_residual(
        args.base, args.task, args.out, preset=args.preset, residual=args.residual, dmpo=args.dmpo,
        td3=args.td3, progress=args.progress,
    )  # fmt: skip
    print_json_line(summary, args.out / "summary.json")
    return summary
