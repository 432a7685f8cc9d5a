"""``rrlfd quickstart``: the whole RRLfD pipeline at small scale, ending with a report to look at.

Stages (each one is reused or resumed when the command runs again in the same ``--out``):

1. collect scripted-expert demos with viewpoint randomization (``OUT/demos.h5``);
2. train the BC base policy (``OUT/bc``);
3. evaluate BC on the held-out states (``OUT/bc/eval/...``);
4. train the residual policy with DMPO on the frozen BC policy for a fixed frame budget (``OUT/residual``;
   on the UR5 tasks the ``cpu`` preset shows it the base action, the robot state and the objects' positions
   instead of the BC features, ``--visible-state`` and ``--base-features``);
5. evaluate the residual agent on the same held-out states (the residual run's last evaluation);
6. write ``OUT/report/index.html`` and print the summary line.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from rrlfd.utils import print_json_line

PresetName = Literal["cpu", "tiny"]
STAGES_FILE = "stages.json"


@dataclass(frozen=True)
class Args:
    """Run the whole pipeline (demos, BC, BC eval, residual RL, residual eval, report) at small scale.

    The `cpu` preset is sized for a 2-core laptop-class CPU (27 minutes measured on an AMD EPYC, 13 on a
    Xeon); `tiny` checks the plumbing in a minute or two. Running it again in the same `--out` reuses the
    finished stages and resumes an interrupted one.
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
    """Whether the residual sees the BC features (the paper: True). Default: the preset's on UR5 (`cpu`:
    False, the original's full-state residual), True on Adroit."""
    seed: int = 0
    """Seed of the demo seeds, BC and the residual (a different seed is a different experiment)."""
    workers: int = 0
    """Evaluation worker processes (0: one per core)."""
    progress: bool = True
    """Show progress bars."""


@dataclass(frozen=True)
class QuickstartPreset:
    """The sizes of a quickstart."""

    demos: int
    image_size: int
    camera: str
    viewpoints: int
    bc_preset: str
    epochs: int
    residual_preset: str
    visible_state: str
    base_features: bool
    frames: int
    eval_every: int
    eval_episodes: int


QUICKSTART_PRESETS: dict[str, QuickstartPreset] = {
    # Sized from benchmarks/bc_success.md: at 64 px BC needs about 100 demos to reach 25-66 % on Pick
    # (30 demos give 1 %); 12 epochs take 3.5-9.5 min on 2 cores. The residual is the `fast` learner (a 3x256
    # critic stepped once per 4 env steps, γ = 0.999) for 25k frames. With the paper's inputs (the BC
    # features and the robot state) it did not beat these bases reliably (-21 ... +17 points over many
    # runs; more frames, other bases, other learner settings did not change that), and the bases fail
    # mostly by misplacing the cube. So on UR5 the residual sees the base action, the robot state and the
    # cube's position, and not the BC features: the original's full-state residual. On the three seeds it
    # gained +16.5, +11.5, +9.5 points on 200 held-out states (p <= 0.025) alone with two threads, and
    # 28.5-48 points by 50k frames (one thread; about twice the residual stage's time, which would take the
    # pipeline past 30 minutes on the slower of our machines). With the features kept as well it had gained
    # 5.7 on average over nine runs, losing in two (benchmarks/residual_tuning.md).
    # 200 held-out states, not the paper's 100: the residual flips 20-40 % of the states both ways, so a
    # 100-state comparison cannot tell a 10-point gain from none (p = 0.06 and 0.19 on two of the seeds,
    # where the same policies on 200 states give p < 0.002). Evaluations do not change the training run.
    "cpu": QuickstartPreset(
        demos=100,
        image_size=64,
        camera="workspace",
        viewpoints=5,
        bc_preset="cpu",
        epochs=12,
        residual_preset="fast",
        visible_state="full",
        base_features=False,
        frames=25_000,
        eval_every=12_500,
        eval_episodes=200,
    ),
    "tiny": QuickstartPreset(
        demos=2,
        image_size=32,
        camera="workspace",
        viewpoints=2,
        bc_preset="tiny",
        epochs=1,
        residual_preset="tiny",
        visible_state="robot",
        base_features=True,
        frames=200,
        eval_every=100,
        eval_episodes=2,
    ),
}


def residual_inputs(args: Args, preset: QuickstartPreset, suite: str) -> tuple[str, bool]:
    """(visible_state, base_features): the flags, else the preset's on UR5; on Adroit, the paper's.

    Adroit has no object positions, so its residual sees the robot state and the BC features.
    """
    ur5 = suite == "ur5"
    visible_state = args.visible_state or (preset.visible_state if ur5 else "robot")
    base_features = args.base_features
    if base_features is None:
        base_features = preset.base_features if ur5 else True
    return visible_state, base_features


def _stage(stages: dict[str, Any], name: str, started: float, reused: bool) -> None:
    """Record a stage's time (a reused stage keeps the time it took when it ran, if this run did it)."""
    if reused and name in stages:
        stages[name] = {**stages[name], "reused": True}
    else:
        stages[name] = {"seconds": round(time.perf_counter() - started, 1), "reused": reused}


def run(args: Args) -> dict[str, Any]:
    """Run (or continue) the pipeline and print the summary line."""
    from rrlfd import runs
    from rrlfd.bc.config import BC_PRESETS
    from rrlfd.bc.policy import load_bc_policy
    from rrlfd.bc.trainer import train_bc
    from rrlfd.data import open_dataset
    from rrlfd.data.collect import CollectConfig, collect_demos
    from rrlfd.envs import get_task
    from rrlfd.errors import ConfigError
    from rrlfd.eval.policies import read_run_info
    from rrlfd.eval.protocol import EvalConfig, default_eval_dir, evaluate, read_per_seed_success
    from rrlfd.eval.report import VIDEO_FILE, film_comparison, write_report
    from rrlfd.eval.stats import paired_sign_test
    from rrlfd.rl.residual.checkpoint import load_residual_policy
    from rrlfd.rl.residual.config import RESIDUAL_PRESETS
    from rrlfd.rl.residual.trainer import train_residual

    spec = get_task(args.task)
    preset = QUICKSTART_PRESETS[args.preset]
    demos = args.demos or preset.demos
    image_size = args.image_size or preset.image_size
    epochs = args.epochs or preset.epochs
    frames = args.frames or preset.frames
    eval_episodes = args.eval_episodes or preset.eval_episodes
    if spec.suite == "adroit" and args.expert is None:
        raise ConfigError(f"task {spec.name!r} needs an expert policy for its demos; pass `--expert PATH`.")
    viewpoints = preset.viewpoints if spec.suite == "ur5" else 1
    camera = args.camera or preset.camera
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    stages_path = out / STAGES_FILE
    stages: dict[str, Any] = runs.read_json(stages_path) if stages_path.is_file() else {}
    start_all = time.perf_counter()

    # 1. Demonstrations.
    data = out / "demos.h5"
    started = time.perf_counter()
    have = 0
    if data.is_file():
        with open_dataset(data, task=spec.name, image_size=image_size) as reader:
            have = len(reader)
    if have < demos:
        collect_demos(
            CollectConfig(
                task=spec.name,
                episodes=demos - have,
                out=data,
                image_size=image_size,
                viewpoints=viewpoints,
                **({"camera": camera} if spec.suite == "ur5" else {}),
                seed=None if have else args.seed * 100_000,
                expert=args.expert,
                append=have > 0,
            ),
            progress=args.progress,
        )
    _stage(stages, "collect demos", started, reused=have >= demos)
    runs.write_json(stages_path, stages)

    # 2. BC.
    bc_dir = out / "bc"
    started = time.perf_counter()
    bc_base = BC_PRESETS[preset.bc_preset]
    bc_cfg = dataclasses.replace(
        bc_base,
        data=dataclasses.replace(bc_base.data, max_episodes=demos),
        image_size=image_size,
        epochs=epochs,
        seed=args.seed,
    )
    bc_summary = train_bc(
        bc_cfg, data, bc_dir, task=spec.name, preset=preset.bc_preset, progress=args.progress
    )
    _stage(stages, "train BC", started, reused=bool(bc_summary.get("existing")))
    runs.write_json(stages_path, stages)

    # 3. BC evaluation on the held-out states.
    eval_cfg = EvalConfig(episodes=eval_episodes, workers=args.workers)
    bc_eval_dir = default_eval_dir(bc_dir, eval_cfg.seed, eval_cfg.episodes)
    started = time.perf_counter()
    reused = (bc_eval_dir / "summary.json").is_file()
    if reused:
        bc_eval = runs.read_json(bc_eval_dir / "summary.json")
    else:
        env_kwargs = dict(read_run_info(bc_dir).get("env", {}))
        result = evaluate(spec.name, env_kwargs, functools.partial(load_bc_policy, bc_dir), eval_cfg)
        result.write_csv(bc_eval_dir / "episodes.csv")
        bc_eval = result.summary()
        bc_eval["per_seed_success"] = {str(e.seed): e.success for e in result.episodes}
        runs.write_json(bc_eval_dir / "summary.json", bc_eval)
    _stage(stages, "evaluate BC", started, reused)
    runs.write_json(stages_path, stages)

    # 4-5. Residual RL, evaluated during training and at the end (the BC evaluation above is its frame 0:
    # evaluating the barely-initialized residual as well would cost a stage's worth of time and say the same).
    res_dir = out / "residual"
    started = time.perf_counter()
    res_preset = RESIDUAL_PRESETS[preset.residual_preset]
    visible_state, base_features = residual_inputs(args, preset, spec.suite)
    res_cfg = dataclasses.replace(
        res_preset.residual,
        frames=frames,
        eval_every=args.eval_every or preset.eval_every,
        eval_episodes=eval_episodes,
        eval_workers=args.workers,
        eval_at_start=False,
        seed=args.seed,
        visible_state=visible_state,
        base_features=base_features,
    )
    done_before = (res_dir / "summary.json").is_file()
    res_summary = train_residual(
        bc_dir, res_dir, res_cfg, res_preset.dmpo, task=spec.name, progress=args.progress
    )
    runs.write_json(res_dir / "summary.json", res_summary)
    _stage(stages, "train + evaluate residual", started, reused=done_before)
    runs.write_json(stages_path, stages)

    # 6. Report.
    started = time.perf_counter()
    evaluations = runs.read_json(res_dir / "evaluations.json")["evaluations"]
    final = evaluations[-1]
    final_csv = res_dir / "eval" / f"residual_{final['frames']:09d}.csv"
    residual_success = read_per_seed_success(final_csv)
    base_success = {int(k): v for k, v in bc_eval.get("per_seed_success", {}).items()}
    paired = paired_sign_test(base_success, residual_success) if base_success and residual_success else None
    env_kwargs = dict(read_run_info(bc_dir).get("env", {}))
    report_dir = out / "report"
    comparison = film_comparison(
        spec.name,
        env_kwargs,
        functools.partial(load_bc_policy, bc_dir),
        functools.partial(load_residual_policy, res_dir),
        [eval_cfg.seed + e for e in range(eval_episodes)],
        report_dir / VIDEO_FILE,
        base_success=base_success,
        residual_success=residual_success,
    )
    _stage(stages, "report", started, reused=False)
    runs.write_json(stages_path, stages)
    stage_seconds = {name: s["seconds"] for name, s in stages.items()}
    residual_eval = {**final, "episodes": final["episodes"]}
    index = write_report(
        report_dir,
        title=f"RRLfD quickstart: {spec.name}",
        task=spec.name,
        base=bc_eval,
        residual=residual_eval,
        evaluations=evaluations,
        stages=stage_seconds,
        comparison=comparison,
        paired=paired,
        settings={
            "demonstrations": f"{demos} (viewpoints: {viewpoints})",
            "image size": f"{image_size} px",
            **({"camera": camera} if spec.suite == "ur5" else {}),
            "BC epochs": epochs,
            "residual frames": frames,
            "held-out episodes": eval_episodes,
            "seed": args.seed,
        },
        links={
            "residual metrics.csv": res_dir / runs.METRICS_FILE,
            "BC metrics.csv": bc_dir / runs.METRICS_FILE,
            "residual evaluations.json": res_dir / "evaluations.json",
            "BC evaluation episodes.csv": bc_eval_dir / "episodes.csv",
        },
    )
    for name, seconds in stage_seconds.items():
        tag = " (reused)" if stages[name].get("reused") else ""
        print(f"{name:<28}{seconds:>8.0f} s{tag}")
    print(
        f"BC success {bc_eval['success_rate']:.1%} -> residual success {final['success_rate']:.1%} "
        f"after {final['frames']} frames; report: {index}"
    )
    if paired is not None:
        print(
            f"paired on the same states: {paired.gained} gained, {paired.lost} lost "
            f"(sign test p = {paired.p_value:.2g})"
        )
    summary = {
        "task": spec.name,
        "bc_success": bc_eval["success_rate"],
        "bc_ci95": bc_eval["ci95"],
        "residual_success": final["success_rate"],
        "residual_ci95": final["ci95"],
        "frames": final["frames"],
        **({"paired": paired.as_dict()} if paired is not None else {}),
        "seconds": round(sum(stage_seconds.values()), 1),
        "seconds_this_call": round(time.perf_counter() - start_all, 1),
        "stages": stage_seconds,
        "report": str(index),
    }
    print_json_line(summary, out / "summary.json")
    return summary
