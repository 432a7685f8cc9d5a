"""``rrlfd train-rl``: train one of the paper's RL methods (the residual or a baseline), or resume it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.methods import METHODS, MethodName, apply_method
from rrlfd.rl.residual.config import RESIDUAL_PRESETS, ResidualConfig
from rrlfd.rl.td3.config import TD3Config
from rrlfd.utils import print_json_line

PresetName = Literal["paper", "cpu", "fast", "tiny"]
DEFAULT_PRESET: PresetName = "cpu"
PREPARSED = ("--method",)
"""Flags read before parsing: the method's settings are the defaults the other flags override."""
ALIASES = {
    "--frames": "--residual.frames",
    "--seed": "--residual.seed",
    "--num-envs": "--residual.num-envs",
    "--reward": "--residual.reward",
    "--device": "--residual.device",
    "--learner": "--residual.learner",
}
"""Short forms of the flags users type most."""


@dataclass(frozen=True)
class Args:
    """Train an RL method of the paper's comparisons with DMPO, evaluated on the held-out states.

    `residual` (RRLfD) corrects a frozen BC base; `finetune-frozen` / `finetune-full` start the policy as
    the BC network's (encoder frozen, or trained from the camera frames); `scratch-image` learns from the
    camera frames and the robot state, `scratch-state` from the robot state and the object positions. Every
    method shares the learner, replay, schedule, evaluation and resume of `train-residual` (the same
    `--residual.`, `--dmpo.` flags; `--reward sparse|dense`, `--frames`, `--seed`, `--num-envs`,
    `--learner`).
    """

    out: Path
    """The run directory; an existing one must hold this same run (it is resumed)."""
    method: MethodName = "residual"
    """`residual`, `finetune-frozen`, `finetune-full`, `scratch-image` or `scratch-state`."""
    task: str | None = None
    """The task (required without `--bc`; checked against the BC run's task)."""
    bc: str | None = None
    """The BC run (`rrlfd train-bc`): the base of `residual` and `finetune-*`; for `scratch-image` only its
    camera settings are used, so that both see the same frames."""
    image_size: int | None = None
    """`scratch-image` without `--bc`: the camera's size in px (default 64 on UR5, 84 on Adroit)."""
    preset: PresetName = DEFAULT_PRESET
    """Defaults for the RL and learner settings: `paper`, `cpu`, `fast` or `tiny`."""
    residual: ResidualConfig = RESIDUAL_PRESETS[DEFAULT_PRESET].residual
    dmpo: DMPOConfig = RESIDUAL_PRESETS[DEFAULT_PRESET].dmpo
    td3: TD3Config = RESIDUAL_PRESETS[DEFAULT_PRESET].td3
    progress: bool = True
    """Show a progress bar on stderr."""


def default_args(preset: str, config: Path | None, method: str | None = None) -> Args:
    """The defaults of ``--preset`` with the settings ``--method`` fixes."""
    from rrlfd.errors import ConfigError

    if config is not None:
        raise ConfigError("`rrlfd train-rl` takes no `--config`; resume a run by passing its `--out` again.")
    settings = RESIDUAL_PRESETS[preset]
    name = method if method in METHODS else "residual"  # tyro then rejects an unknown `--method`
    residual, dmpo = apply_method(name, settings.residual, settings.dmpo)
    return Args(out=tyro.MISSING, method=name, preset=preset, residual=residual, dmpo=dmpo,  # type: ignore[arg-type]
                td3=settings.td3)  # fmt: skip


def run(args: Args) -> dict[str, Any]:
    """Train (or resume) and print the summary line."""
    from rrlfd.experiments.pipeline import rl_base_source, train_residual

    source = rl_base_source(args.method, args.task, args.bc, args.image_size)
    summary = train_residual(
        source, out=args.out, preset=args.preset, residual=args.residual, dmpo=args.dmpo, td3=args.td3,
        progress=args.progress,
    )  # fmt: skip
    print_json_line(summary, args.out / "summary.json")
    return summary
