"""The whole RRLfD pipeline at small scale, as named stages that reuse or resume what a previous call did.

Stages: collect expert demos (``OUT/demos.h5``), train BC (``OUT/bc``), evaluate BC on the held-out states,
train and evaluate the residual on the frozen BC policy (``OUT/residual``), write the report: the BC row and
the residual's evaluation rows go into ``OUT/report/results.csv`` and ``rrlfd results``' page builder writes
``OUT/report/index.html`` from them, with the quickstart's own sections (the paired sign test, the stages, the
settings, the files). Each stage's time is kept in ``OUT/stages.json``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.bc import BC_PRESETS, load_bc_policy, train_bc
from rrlfd.data import open_dataset
from rrlfd.data.collect import CollectConfig, collect_demos
from rrlfd.envs import TaskSpec
from rrlfd.eval.protocol import (
    SUMMARY_FILE,
    EvalConfig,
    default_eval_dir,
    evaluate_to_dir,
    read_per_seed_success,
)
from rrlfd.eval.report import links_section, paired_paragraph, settings_section, stages_section
from rrlfd.eval.stats import PairedComparison, paired_sign_test
from rrlfd.experiments.aggregates import aggregate
from rrlfd.experiments.paired import evaluation_dir
from rrlfd.experiments.pipeline import train_residual
from rrlfd.experiments.results import RESULTS_MD, film_videos, write_results
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, row_from_evaluation, write_rows
from rrlfd.machine import machine_name, usable_cores
from rrlfd.policies import read_run_info
from rrlfd.rl.residual import EVAL_HISTORY_FILE, RESIDUAL_PRESETS, describe_inputs
from rrlfd.rl.td3 import TD3Config

STAGES_FILE = "stages.json"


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
    num_envs: int
    learner: str = "dmpo"
    """The residual's learner (``ResidualConfig.learner``), with the residual preset's settings for it."""
    residual_scale: float = 1.0
    """c, the residual's scale (``ResidualConfig.residual_scale``)."""
    exploration_std: float | None = None
    """TD3's acting σ (``TD3Config.exploration_std``; ``None``: the residual preset's)."""


QUICKSTART_PRESETS: dict[str, QuickstartPreset] = {
    # The sizes, and why the residual sees the original's full state (robot state + object positions, no BC
    # features) on 8 envs and learns with TD3 for 50k frames: on one of three bases the paper's inputs did
    # not beat BC at this budget (docs/results.md, benchmarks/residual_{throughput,learners}.md).
    "cpu": QuickstartPreset(
        demos=100, image_size=64, camera="workspace", viewpoints=5, bc_preset="cpu", epochs=12,
        residual_preset="fast", visible_state="full", base_features=False, frames=50_000, eval_every=50_000,
        eval_episodes=200, num_envs=8, learner="td3",
    ),
    "tiny": QuickstartPreset(
        demos=2, image_size=32, camera="workspace", viewpoints=2, bc_preset="tiny", epochs=1,
        residual_preset="tiny", visible_state="robot", base_features=True, frames=200, eval_every=100,
        eval_episodes=2, num_envs=1,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class QuickstartPlan:
    """Every setting of one quickstart, resolved from the command's flags and its preset.

    Args:
        spec: the task.
        out: the directory of every stage's output.
        sizes: the preset with the flags applied.
        expert: the expert policy file (Adroit).
        seed: seed of the demo seeds, BC and the residual.
        workers: worker processes of the demo collection and the evaluations (0: one per core).
        progress: show progress bars.
    """

    spec: TaskSpec
    out: Path
    sizes: QuickstartPreset
    expert: Path | None
    seed: int
    workers: int
    progress: bool

    @property
    def eval_config(self) -> EvalConfig:
        """The held-out states both BC and the residual are evaluated on."""
        return EvalConfig(episodes=self.sizes.eval_episodes, workers=self.workers)


class _Stages:
    """Times the stages and records them in ``OUT/stages.json`` after each one."""

    def __init__(self, out: Path) -> None:
        self.path = out / STAGES_FILE
        self.times: dict[str, Any] = runs.read_json(self.path) if self.path.is_file() else {}

    def done(self, name: str, started: float, reused: bool) -> None:
        """Record a stage (a reused stage keeps the time it took when it ran, if this run did it)."""
        if reused and name in self.times:
            self.times[name] = {**self.times[name], "reused": True}
        else:
            self.times[name] = {"seconds": round(time.perf_counter() - started, 1), "reused": reused}
        runs.write_json(self.path, self.times)

    def seconds(self) -> dict[str, float]:
        """Stage name -> seconds."""
        return {name: stage["seconds"] for name, stage in self.times.items()}


def collect_stage(plan: QuickstartPlan) -> tuple[Path, bool]:
    """Record the missing expert demos into ``OUT/demos.h5``; returns the file and whether it was complete."""
    data, sizes, spec = plan.out / "demos.h5", plan.sizes, plan.spec
    have = 0
    if data.is_file():
        with open_dataset(data, task=spec.name, image_size=sizes.image_size) as reader:
            have = len(reader)
    if have < sizes.demos:
        collect_demos(
            CollectConfig(
                task=spec.name,
                episodes=sizes.demos - have,
                out=data,
                image_size=sizes.image_size,
                viewpoints=sizes.viewpoints if spec.suite == "ur5" else 1,
                **({"camera": sizes.camera} if spec.suite == "ur5" else {}),
                seed=None if have else plan.seed * 100_000,
                expert=plan.expert,
                append=have > 0,
                workers=plan.workers or usable_cores(),  # the kept episodes do not depend on it
            ),
            progress=plan.progress,
        )
    return data, have >= sizes.demos


def bc_stage(plan: QuickstartPlan, data: Path) -> tuple[Path, bool]:
    """Train (or reuse) the BC base in ``OUT/bc``; returns the run and whether it was reused."""
    sizes, bc_dir = plan.sizes, plan.out / "bc"
    preset = BC_PRESETS[sizes.bc_preset]
    cfg = dataclasses.replace(
        preset,
        data=dataclasses.replace(preset.data, max_episodes=sizes.demos),
        image_size=sizes.image_size,
        epochs=sizes.epochs,
        seed=plan.seed,
    )
    summary = train_bc(cfg, data, bc_dir, task=plan.spec.name, preset=sizes.bc_preset, progress=plan.progress)
    return bc_dir, bool(summary.get("existing"))


def bc_eval_stage(plan: QuickstartPlan, bc_dir: Path) -> tuple[dict[str, Any], Path, bool]:
    """Evaluate BC on the held-out states (or read that evaluation back); returns summary, dir, reused."""
    cfg = plan.eval_config
    eval_dir = default_eval_dir(bc_dir, cfg.seed, cfg.episodes)
    if (eval_dir / SUMMARY_FILE).is_file():
        return runs.read_json(eval_dir / SUMMARY_FILE), eval_dir, True
    env_kwargs = dict(read_run_info(bc_dir).get("env", {}))
    factory = functools.partial(load_bc_policy, bc_dir)
    return evaluate_to_dir(plan.spec.name, env_kwargs, cfg, factory, eval_dir), eval_dir, False


def residual_inputs(
    visible_state: str | None, base_features: bool | None, preset: QuickstartPreset, suite: str
) -> tuple[str, bool]:
    """(visible_state, base_features): the flags, else the preset's on UR5; on Adroit, the paper's.

    Adroit has no object positions, so its residual sees the robot state and the BC features. A named
    state alone brings its usual features: ``robot`` the paper's inputs, ``full`` the original's
    full-state residual (no features).
    """
    ur5 = suite == "ur5"
    visible = visible_state or (preset.visible_state if ur5 else "robot")
    if base_features is None:
        base_features = preset.base_features if ur5 and visible_state is None else visible != "full"
    return visible, base_features


def residual_stage(plan: QuickstartPlan, bc_dir: Path) -> tuple[dict[str, Any], bool]:
    """Train and evaluate the residual on the frozen BC policy; returns its summary and whether it was done.

    The BC evaluation is its frame 0: evaluating the barely-initialized residual too would cost a stage's
    worth of time and say the same.
    """
    sizes, res_dir = plan.sizes, plan.out / "residual"
    visible_state, base_features = sizes.visible_state, sizes.base_features
    cfg = dataclasses.replace(
        RESIDUAL_PRESETS[sizes.residual_preset].residual,
        frames=sizes.frames,
        eval_every=sizes.eval_every,
        eval_episodes=sizes.eval_episodes,
        eval_workers=plan.workers,
        eval_at_start=False,
        seed=plan.seed,
        visible_state=visible_state,
        base_features=base_features,
        num_envs=sizes.num_envs,
        learner=sizes.learner,
        residual_scale=sizes.residual_scale,
    )
    done_before = (res_dir / runs.SUMMARY_FILE).is_file()
    summary = train_residual(
        f"bc:{bc_dir}", plan.spec.name, res_dir, preset=sizes.residual_preset, residual=cfg, td3=_td3(sizes),
        progress=plan.progress,
    )  # fmt: skip
    runs.write_json(res_dir / runs.SUMMARY_FILE, summary)
    return summary, done_before


def final_residual_success(res_dir: Path) -> tuple[dict[str, Any], dict[int, bool], list[dict[str, Any]]]:
    """The residual run's last evaluation, its per-state successes and every evaluation."""
    evaluations = runs.read_json(res_dir / EVAL_HISTORY_FILE)["evaluations"]
    final = evaluations[-1]
    eval_dir = evaluation_dir(res_dir, final["frames"], final.get("episodes", 0))
    return final, read_per_seed_success(eval_dir), evaluations


def paired_comparison(base: dict[str, Any], residual_success: dict[int, bool]) -> PairedComparison | None:
    """The sign test of base against residual on the same states (``None`` without per-state results)."""
    base_success = {int(k): v for k, v in base.get("per_seed_success", {}).items()}
    if not base_success or not residual_success:
        return None
    return paired_sign_test(base_success, residual_success)


def _row(plan: QuickstartPlan, method: str, evaluation: dict[str, Any], wall_s: float, run: str) -> ResultRow:
    """A results row of one evaluation summary (a BC one has no frames: 0)."""
    return row_from_evaluation(
        evaluation, task=plan.spec.name, method=method, options="{}", seed=plan.seed,
        frames=evaluation.get("frames", 0), wall_s=wall_s, machine=machine_name(), run=run,
    )  # fmt: skip


def _result_rows(
    plan: QuickstartPlan,
    bc_eval: dict[str, Any],
    evaluations: list[dict[str, Any]],
    seconds: dict[str, float],
) -> list[ResultRow]:
    """The quickstart as a results table (``OUT/report/results.csv``): the BC row, then the residual's."""
    learner = plan.sizes.learner
    method = "residual" if learner == "dmpo" else f"residual-{learner}"
    bc_seconds = seconds.get("train BC", 0.0) + seconds.get("evaluate BC", 0.0)
    residual_seconds = seconds.get("train + evaluate residual", 0.0)
    rows = [_row(plan, "bc", bc_eval, bc_seconds, "../bc")]
    return rows + [_row(plan, method, e, residual_seconds, "../residual") for e in evaluations]


def report_stage(
    plan: QuickstartPlan, bc_dir: Path, bc_eval: dict[str, Any], stages: _Stages
) -> dict[str, Any]:
    """Write the rows, film base and residual side by side, write the report; returns the summary."""
    started, res_dir, sizes = time.perf_counter(), plan.out / "residual", plan.sizes
    final, residual_success, evaluations = final_residual_success(res_dir)
    paired = paired_comparison(bc_eval, residual_success)
    report_dir = plan.out / "report"
    rows = _result_rows(plan, bc_eval, evaluations, stages.seconds())
    write_rows(report_dir / RESULTS_FILE, rows)
    films = film_videos(report_dir, aggregate(rows))
    stages.done("report", started, reused=False)
    links = {
        "results table (results.csv)": report_dir / RESULTS_FILE,
        "results tables (results.md)": report_dir / RESULTS_MD,
        "residual metrics.csv": res_dir / runs.METRICS_FILE,
        "BC metrics.csv": bc_dir / runs.METRICS_FILE,
        "residual evaluations.json": res_dir / EVAL_HISTORY_FILE,
        "BC evaluation episodes.csv": Path(bc_eval.get("episodes_csv", bc_dir / "eval")),
    }
    written = write_results(
        report_dir,
        rows,
        title=f"RRLfD quickstart: {plan.spec.name}",
        videos=films,
        against_bc=False,  # its own paired paragraph says it
        extra_sections=[
            paired_paragraph(paired),
            stages_section(stages.seconds()),
            settings_section(_report_settings(plan)),
            links_section(links, report_dir),
        ],
    )
    return {
        "task": plan.spec.name,
        "bc_success": bc_eval["success_rate"],
        "bc_ci95": bc_eval["ci95"],
        "residual_success": final["success_rate"],
        "residual_ci95": final["ci95"],
        "residual_inputs": _inputs(plan),
        "learner": sizes.learner,
        "residual_preset": sizes.residual_preset,
        "frames": final["frames"],
        **({"paired": paired.as_dict()} if paired is not None else {}),
        "report": written["index_html"],
    }


def _inputs(plan: QuickstartPlan) -> str:
    residual = RESIDUAL_PRESETS[plan.sizes.residual_preset].residual
    cfg = dataclasses.replace(
        residual, visible_state=plan.sizes.visible_state, base_features=plan.sizes.base_features
    )
    return describe_inputs(cfg)


def _report_settings(plan: QuickstartPlan) -> dict[str, Any]:
    sizes, ur5 = plan.sizes, plan.spec.suite == "ur5"
    return {
        "demonstrations": f"{sizes.demos} (viewpoints: {sizes.viewpoints if ur5 else 1})",
        "image size": f"{sizes.image_size} px",
        **({"camera": sizes.camera} if ur5 else {}),
        "BC epochs": sizes.epochs,
        "residual inputs": _inputs(plan),
        "residual learner": f"{sizes.learner.upper()}, preset {sizes.residual_preset}",
        "residual scale c": sizes.residual_scale,
        **({"TD3 exploration σ": _td3(sizes).exploration_std} if sizes.learner == "td3" else {}),
        "residual frames": sizes.frames,
        "held-out episodes": sizes.eval_episodes,
        "seed": plan.seed,
    }


def _td3(sizes: QuickstartPreset) -> TD3Config:
    """TD3's settings of this quickstart: the residual preset's, with its own acting σ if it has one."""
    td3 = RESIDUAL_PRESETS[sizes.residual_preset].td3
    if sizes.exploration_std is None:
        return td3
    return dataclasses.replace(td3, exploration_std=sizes.exploration_std)


def run_quickstart(plan: QuickstartPlan) -> dict[str, Any]:
    """Run (or continue) every stage; returns the summary (without printing it)."""
    plan.out.mkdir(parents=True, exist_ok=True)
    stages, start = _Stages(plan.out), time.perf_counter()
    started = time.perf_counter()
    data, reused = collect_stage(plan)
    stages.done("collect demos", started, reused)
    started = time.perf_counter()
    bc_dir, reused = bc_stage(plan, data)
    stages.done("train BC", started, reused)
    started = time.perf_counter()
    bc_eval, _, reused = bc_eval_stage(plan, bc_dir)
    stages.done("evaluate BC", started, reused)
    started = time.perf_counter()
    _, reused = residual_stage(plan, bc_dir)
    stages.done("train + evaluate residual", started, reused)
    summary = report_stage(plan, bc_dir, bc_eval, stages)
    seconds = stages.seconds()
    summary["seconds"] = round(sum(seconds.values()), 1)
    summary["seconds_this_call"] = round(time.perf_counter() - start, 1)
    summary["stages"] = seconds
    return summary
