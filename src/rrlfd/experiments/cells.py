"""The cells of a sweep: what each run of a spec's grid is, the ``rrlfd`` commands that make it, its rows.

A cell is one run: a task's demos (``rrlfd collect`` or ``rrlfd ingest``), a BC base (``train-bc`` then
``eval`` on the held-out states) or an RL method on that base (``train-residual`` / ``train-rl``, evaluated
at its budgets). Planning is pure: it reads the spec and names paths under ``OUT``, it runs nothing
(``rrlfd.experiments.sweep`` runs the cells, ``rrlfd.experiments.sweep_status`` reports on them).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.errors import ConfigError, DataError
from rrlfd.eval.protocol import DEFAULT_EVAL_SEED, SUMMARY_FILE, default_eval_dir
from rrlfd.experiments.spec import MethodSpec, SweepSpec
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, options_json, row_from_evaluation
from rrlfd.rl.methods import METHODS
from rrlfd.rl.residual.trainer import EVAL_HISTORY_FILE

THREADS = "{threads}"
"""Stands for the cores a cell gets in its commands: how a cell runs, not what it computes."""


@dataclass(frozen=True)
class Cell:
    """One run of the grid and the commands that make it.

    Args:
        id: its path under ``OUT`` (``data/pick``, ``cells/pick/bc/default/seed0``).
        kind: ``data``, ``bc`` or ``rl``.
        commands: ``rrlfd`` argument lists, run in order.
        needs: the ids of the cells that must be done first.
        run: its run directory (or dataset directory), relative to ``OUT``.
        task: the task.
        method: the method's name (``bc``, ``residual``, ...; ``data`` for demos).
        options: the grid point, as ``options_json``.
        seed: the seed (``None`` for demos).
        budgets: the frame counts its evaluations stand for (RL cells).
        episodes: the held-out episodes of each of its evaluations.
    """

    id: str
    kind: str
    commands: tuple[tuple[str, ...], ...]
    needs: tuple[str, ...]
    run: str
    task: str
    method: str
    options: str = "{}"
    seed: int | None = None
    budgets: tuple[int, ...] = ()
    episodes: int = 0


def flag_args(flags: Mapping[str, Any]) -> list[str]:
    """Command-line arguments of a flag mapping: ``{c: 0.1}`` -> ``--c 0.1``; booleans as tyro spells them.

    ``True`` gives ``--name`` and ``False`` ``--no-name`` (``residual.base-features: false`` ->
    ``--residual.no-base-features``); a list gives one flag followed by its values.
    """
    args: list[str] = []
    for key, value in flags.items():
        if isinstance(value, bool):
            head, _, leaf = key.rpartition(".")
            args.append(f"--{key}" if value else f"--{head + '.' if head else ''}no-{leaf}")
        elif isinstance(value, (list, tuple)):
            args += [f"--{key}", *map(str, value)]
        else:
            args += [f"--{key}", str(value)]
    return args


def _variant_name(values: Mapping[str, Any]) -> str:
    return ",".join(f"{k}={v}" for k, v in values.items()) or "default"


def plan_cells(spec: SweepSpec, out: Path) -> list[Cell]:
    """Every cell of the spec, each after the cells it needs, with its commands.

    Args:
        spec: the sweep.
        out: the sweep's directory (the commands name absolute paths under it).
    """
    out = out.resolve()
    for method in spec.methods:
        if method.method not in _RL_COMMANDS:
            raise ConfigError(
                f"methods.{method.name}: unknown method {method.method!r}; "
                f"choose one of: {', '.join(_RL_COMMANDS)}."
            )
    cells: list[Cell] = []
    for task in spec.tasks:
        per_seed = spec.demos_per_seed and spec.ingest_flags(task) is None  # ingested demos serve every seed
        data_cell = None if per_seed else _data_cell(spec, task, None, out)
        cells += [data_cell] if data_cell else []
        for seed in spec.seeds:
            if per_seed:
                data_cell = _data_cell(spec, task, seed, out)
                cells += [data_cell] if data_cell else []
            data = spec.dataset(task) or out / (data_cell.run if data_cell else "") / "demos.h5"
            points = spec.bc_variants(task)
            bases = [_bc_cell(spec, task, seed, data, out, data_cell, point) for point in points]
            cells += [bases[i] for i in spec.planned_bases(task)]
            for method in spec.methods:
                on = spec.on_bases(task, method)
                for base, point in zip(bases[on], points[on], strict=True):
                    cells += [_rl_cell(spec, method, point, v, base, out) for v in method.variants()]
    return cells


def plan_union(specs: Sequence[SweepSpec], out: Path) -> list[Cell]:
    """The cells of several specs that share ``OUT``, each once, in the specs' order.

    Specs of one directory share cells (a base that two specs train is one cell); a cell two specs plan
    with different commands cannot share the directory.
    """
    cells: dict[str, Cell] = {}
    planner: dict[str, str] = {}
    for spec in specs:
        for cell in plan_cells(spec, out):
            known = cells.setdefault(cell.id, cell)
            planner.setdefault(cell.id, spec.name)
            if known.commands != cell.commands:
                raise ConfigError(
                    f"specs {planner[cell.id]!r} and {spec.name!r} plan {cell.id} with different commands; "
                    "sweep them into separate `--out` directories."
                )
    return list(cells.values())


def as_specs(spec: SweepSpec | Sequence[SweepSpec]) -> tuple[SweepSpec, ...]:
    """One spec or several, as a tuple."""
    return (spec,) if isinstance(spec, SweepSpec) else tuple(spec)


def specs_name(specs: Sequence[SweepSpec]) -> str:
    """How a summary names the specs a sweep ran: ``seven-tasks + strengths``."""
    return " + ".join(spec.name for spec in specs)


def _data_cell(spec: SweepSpec, task: str, seed: int | None, out: Path) -> Cell | None:
    if spec.dataset(task) is not None:
        return None
    run = f"data/{task}" if seed is None else f"data/{task}/seed{seed}"
    demos = str(out / run / "demos.h5")
    ingest = spec.ingest_flags(task)
    if ingest is None:
        command = ("collect", "--task", task, "--out", demos, "--resume", "--no-progress")
        command += tuple(flag_args(spec.collect_flags(task, seed)))
    else:
        ingester, source, flags = ingest
        command = ("ingest", ingester, source, "--task", task, "--out", demos, "--resume", "--no-progress")
        command += tuple(flag_args(flags))
    return Cell(
        id=run, kind="data", commands=(command,), needs=(), run=run, task=task, method="data", seed=seed
    )


def _bc_cell(
    spec: SweepSpec,
    task: str,
    seed: int,
    data: Path,
    out: Path,
    data_cell: Cell | None,
    values: Mapping[str, Any],
) -> Cell:
    """The BC base of a task and seed at a point of the spec's ``bc_grid`` (``{}``: the default base)."""
    cell_id = f"cells/{task}/bc/{_variant_name(values)}/seed{seed}"
    run = out / cell_id / "run"
    train = ("train-bc", "--data", str(data), "--out", str(run), "--task", task, "--bc.seed", str(seed),
             "--no-progress", *flag_args({**spec.bc_flags(task), **values}))  # fmt: skip
    evaluate = ("eval", "--policy", str(run), "--episodes", str(spec.eval_episodes), "--seed",
                str(DEFAULT_EVAL_SEED), "--workers", THREADS, "--no-progress")  # fmt: skip
    return Cell(
        id=cell_id, kind="bc", commands=(train, evaluate), needs=(data_cell.id,) if data_cell else (),
        run=f"{cell_id}/run", task=task, method="bc", options=options_json(values), seed=seed,
        episodes=spec.eval_episodes,
    )  # fmt: skip


def _rl_cell(
    spec: SweepSpec,
    method: MethodSpec,
    base_values: Mapping[str, Any],
    values: Mapping[str, Any],
    bc: Cell,
    out: Path,
) -> Cell:
    """A method's run at one grid point on one BC base; the base's grid point is part of its options."""
    assert bc.seed is not None
    cell_id = f"cells/{bc.task}/{method.name}/{_variant_name({**base_values, **values})}/seed{bc.seed}"
    command = _RL_COMMANDS[method.method](
        base_run=out / bc.run, run=out / cell_id / "run", seed=bc.seed, method=method,
        episodes=spec.eval_episodes,
    )  # fmt: skip
    command += tuple(flag_args({**method.options, **values}))
    return Cell(
        id=cell_id, kind="rl", commands=(command,), needs=(bc.id,), run=f"{cell_id}/run", task=bc.task,
        method=method.name, options=options_json({**base_values, **values}), seed=bc.seed,
        budgets=method.budgets,
        episodes=spec.eval_episodes,
    )  # fmt: skip


def _residual_command(
    *, base_run: Path, run: Path, seed: int, method: MethodSpec, episodes: int
) -> tuple[str, ...]:
    preset = ("--preset", method.preset) if method.preset else ()
    return (
        "train-residual", "--base", f"bc:{base_run}", "--out", str(run), *preset, "--seed", str(seed),
        "--frames", str(max(method.budgets)), "--residual.eval-frames", *map(str, method.budgets),
        "--residual.no-eval-at-start", "--residual.eval-episodes", str(episodes),
        "--residual.eval-seed", str(DEFAULT_EVAL_SEED), "--residual.eval-workers", THREADS,
        "--no-progress",
    )  # fmt: skip


def _train_rl_command(
    name: str, *, base_run: Path, run: Path, seed: int, method: MethodSpec, episodes: int
) -> tuple[str, ...]:
    """``rrlfd train-rl --method NAME`` on the cell's BC run (from scratch: only its task and camera)."""
    residual = _residual_command(base_run=base_run, run=run, seed=seed, method=method, episodes=episodes)
    return ("train-rl", "--method", name, "--bc", str(base_run), *residual[3:])


_RL_COMMANDS: dict[str, Callable[..., tuple[str, ...]]] = {
    "residual": _residual_command,
    **{name: functools.partial(_train_rl_command, name) for name in METHODS if name != "residual"},
}
"""Method -> its command on the cell's BC run (the residual's stays ``train-residual``, as cells recorded)."""


def cell_rows(cell: Cell, out: Path, wall_s: float, machine: str) -> list[ResultRow]:
    """The results rows of a finished cell, read from its run directory (none for a dataset)."""
    run = out / cell.run
    if cell.kind == "data":
        return []
    if cell.kind == "bc":
        summary = runs.read_json(default_eval_dir(run, DEFAULT_EVAL_SEED, cell.episodes) / SUMMARY_FILE)
        evaluations = [{**summary, "frames": 0}]
    else:
        evaluations = runs.read_json(run / EVAL_HISTORY_FILE)["evaluations"]
    assert cell.seed is not None
    return [
        row_from_evaluation(
            e,
            task=cell.task,
            method=cell.method,
            options=cell.options,
            seed=cell.seed,
            frames=_budget(e["frames"], cell.budgets),
            wall_s=round(wall_s, 1),
            machine=machine,
            run=cell.run,
        )  # fmt: skip
        for e in evaluations
    ]


def spec_rows(spec: SweepSpec | Sequence[SweepSpec], out: Path, rows: Sequence[ResultRow]) -> list[ResultRow]:
    """The rows of ``spec``'s cells, or several specs' (their BC bases and methods), among a directory's.

    Raises:
        DataError: no row is one of the specs' cells.
        ConfigError: two of the specs plan one cell with different commands.
    """
    specs = as_specs(spec)
    planned = {cell.run for cell in plan_union(specs, out) if cell.kind != "data"}
    kept = [row for row in rows if row.run in planned]
    if not kept:
        raise DataError(
            f"{out / RESULTS_FILE} has no row of the cells of spec {specs_name(specs)!r}; run `rrlfd sweep "
            f"SPEC --out {out}` first, or leave out `--spec`."
        )
    return kept


def _budget(frames: int, budgets: tuple[int, ...]) -> int:
    """The budget an evaluation stands for: the largest at or below its frames (a vector step overshoots)."""
    return max((b for b in budgets if b <= frames), default=frames)
