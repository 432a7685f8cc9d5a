"""``rrlfd quickstart``: the whole RRLfD pipeline at small scale, ending with a report to look at.

Stages (each one is reused or resumed when the command runs again in the same ``--out``):

1. collect scripted-expert demos with viewpoint randomization (``OUT/demos.h5``);
2. train the BC base policy (``OUT/bc``);
3. evaluate BC on the held-out states (``OUT/bc/eval/...``);
4. train the residual policy (TD3 at the `cpu` preset, or DMPO) on the frozen BC policy for a fixed frame
   budget (``OUT/residual``; on UR5 at the `cpu` preset it is the original's full-state residual, which
   reads the objects' positions and not the BC features; ``--visible-state robot`` gives it the paper's
   inputs, the BC features and the robot state);
5. evaluate the residual agent on the same held-out states (the residual run's last evaluation);
6. write ``OUT/report/index.html`` and print the summary line.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from rrlfd.utils import print_json_line

PresetName = Literal["cpu", "tiny"]


@dataclass(frozen=True)
class Args:
    """Run the whole pipeline (demos, BC, BC eval, residual RL, residual eval, report) at small scale.

    The `cpu` preset is sized for a 2-core laptop-class CPU (its times: docs/results.md); `tiny` checks the
    plumbing in a minute or two. Running it again in the same `--out` reuses the finished stages and resumes
    an interrupted one.
    """

    task: str = "pick"
    """Task (see `rrlfd envs`); Adroit tasks need `--expert`."""
    out: Path = Path("runs/quickstart")
    """Directory for every stage's output and the report."""
    preset: PresetName = "cpu"
    """`cpu` (the README's quickstart) or `tiny` (a smoke test)."""
    expert: Path | None = None
    """Expert policy file for Adroit tasks (a DAPG pickle or an rrlfd state policy)."""
    demos: int | None = None
    """Number of demonstrations (default: the preset's)."""
    image_size: int | None = None
    """Camera resolution (default: the preset's)."""
    camera: Literal["mime", "workspace"] | None = None
    """UR5 fixed camera (default: the preset's; `workspace` frames the table closely, for small images)."""
    epochs: int | None = None
    """BC epochs (default: the preset's)."""
    frames: int | None = None
    """Residual training frames (default: the preset's)."""
    eval_every: int | None = None
    """Evaluate the residual every this many frames, and at the end (default: the preset's)."""
    eval_episodes: int | None = None
    """Held-out episodes per evaluation (default: the preset's)."""
    visible_state: Literal["robot", "full"] | None = None
    """What state the residual sees beside the base action (and BC features): `robot` (the paper's RRLfD) or
    `full` (also the object positions; UR5 only). Default: the preset's on UR5, `robot` on Adroit."""
    base_features: bool | None = None
    """Whether the residual sees the BC features (the paper: True; False with `--visible-state full`: the
    original's full-state residual). Default: with `--visible-state`, True for `robot` and False for `full`;
    without it, the preset's on UR5, True on Adroit."""
    learner: Literal["dmpo", "td3"] | None = None
    """The residual's learner: `dmpo` (the paper's) or `td3` (default: the preset's)."""
    c: float | None = None
    """The residual's scale c: env action = base + c·σ·residual (default: the preset's)."""
    exploration_std: float | None = None
    """TD3's acting noise σ, in units of the action bound (default: the preset's; TD3 only)."""
    seed: int = 0
    """Seed of the demo seeds, BC and the residual (a different seed is a different experiment)."""
    workers: int = 0
    """Evaluation worker processes (0: one per core)."""
    progress: bool = True
    """Show progress bars."""


def plan(args: Args) -> Any:
    """The quickstart's settings: the preset's sizes with the flags applied (``QuickstartPlan``)."""
    from rrlfd.envs import get_task
    from rrlfd.errors import ConfigError
    from rrlfd.experiments.quickstart import QUICKSTART_PRESETS, QuickstartPlan, residual_inputs

    spec = get_task(args.task)
    if spec.suite == "adroit" and args.expert is None:
        raise ConfigError(f"task {spec.name!r} needs an expert policy for its demos; pass `--expert PATH`.")
    preset = QUICKSTART_PRESETS[args.preset]
    visible_state, base_features = residual_inputs(args.visible_state, args.base_features, preset, spec.suite)
    flags = ("demos", "image_size", "camera", "epochs", "frames", "eval_every", "eval_episodes", "learner")
    overrides = {name: getattr(args, name) for name in flags if getattr(args, name)}
    if args.c is not None:
        overrides["residual_scale"] = args.c
    if args.exploration_std is not None:
        overrides["exploration_std"] = args.exploration_std
    sizes = dataclasses.replace(preset, **overrides, visible_state=visible_state, base_features=base_features)
    if sizes.exploration_std is not None and sizes.learner != "td3":
        raise ConfigError("`--exploration-std` is TD3's acting noise; pass `--learner td3` with it.")
    return QuickstartPlan(spec, args.out, sizes, args.expert, args.seed, args.workers, args.progress)


def run(args: Args) -> dict[str, Any]:
    """Run (or continue) the pipeline and print the summary line."""
    from rrlfd.experiments.quickstart import run_quickstart

    summary = run_quickstart(plan(args))
    for name, seconds in summary["stages"].items():
        print(f"{name:<28}{seconds:>8.0f} s")
    print(
        f"BC success {summary['bc_success']:.1%} -> residual success {summary['residual_success']:.1%} "
        f"after {summary['frames']} frames ({summary['residual_inputs']}); report: {summary['report']}"
    )
    if "paired" in summary:
        paired = summary["paired"]
        print(
            f"paired on the same states: {paired['gained']} gained, {paired['lost']} lost "
            f"(sign test p = {paired['p_value']:.2g})"
        )
    print_json_line(summary, args.out / "summary.json")
    return summary
