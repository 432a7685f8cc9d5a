"""Run a sweep: every cell of a spec's grid as ordinary ``rrlfd`` commands, resumably, in parallel slots.

A cell is one run: a task's demos (``rrlfd collect``), a BC base (``train-bc`` then ``eval`` on the held-out
states) or an RL method on that base (``train-residual``, evaluated at its budgets). Its commands run as
child processes, so a cell that crashes takes nothing else down, and each writes a run directory that
``rrlfd eval`` and ``rrlfd results`` read like any other. The layout of ``OUT``::

    spec.yaml                       the spec (or specs) of the last sweep into OUT
    results.csv                     one row per run and evaluation (``rrlfd.experiments.table``)
    data/TASK/                      a task's demos (demos.h5)
    cells/TASK/METHOD/VARIANT/seedS/run/        the run directory
    cells/TASK/METHOD/VARIANT/seedS/cell.json   status, error, wall time, machine, the commands, its rows
    cells/TASK/METHOD/VARIANT/seedS/log.txt     the commands' output

A finished cell (``cell.json`` says done, with the same commands) is skipped; an interrupted one runs its
commands again before new cells start, and each resumes its run directory; a failed one is recorded with
its error, the cells that need it are skipped, and the rest go on. Cells run in ``slots`` at once, each
child with ``cores / slots`` threads, here or as Ray tasks on a cluster (``backend="ray"``, a disk every
node sees).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import dataclasses
import fcntl
import functools
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.errors import ConfigError, DataError
from rrlfd.eval.protocol import DEFAULT_EVAL_SEED, SUMMARY_FILE, default_eval_dir
from rrlfd.experiments.archive import CELL_FILE, archive_sweep
from rrlfd.experiments.spec import MethodSpec, SweepSpec
from rrlfd.experiments.table import (
    RESULTS_FILE,
    ResultRow,
    append_rows,
    machine_name,
    options_json,
    read_rows,
    row_from_evaluation,
    write_rows,
)
from rrlfd.rl.methods import METHODS
from rrlfd.rl.residual.trainer import EVAL_HISTORY_FILE

LOG_FILE = "log.txt"
SPEC_FILE = "spec.yaml"
_LOCK_FILE = ".sweep.lock"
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
            cells += bases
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


def _specs(spec: SweepSpec | Sequence[SweepSpec]) -> tuple[SweepSpec, ...]:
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


def spec_rows(spec: SweepSpec, out: Path, rows: Sequence[ResultRow]) -> list[ResultRow]:
    """The rows of ``spec``'s cells (its BC bases and methods) among those of a directory specs share.

    Raises:
        DataError: no row is one of the spec's cells.
    """
    planned = {cell.run for cell in plan_cells(spec, out) if cell.kind != "data"}
    kept = [row for row in rows if row.run in planned]
    if not kept:
        raise DataError(
            f"{out / RESULTS_FILE} has no row of the cells of spec {spec.name!r}; run `rrlfd sweep SPEC "
            f"--out {out}` first, or leave out `--spec`."
        )
    return kept


def _budget(frames: int, budgets: tuple[int, ...]) -> int:
    """The budget an evaluation stands for: the largest at or below its frames (a vector step overshoots)."""
    return max((b for b in budgets if b <= frames), default=frames)


# -- running the cells --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """What running a cell's commands gave."""

    ok: bool
    seconds: float
    error: str = ""


def _die_with_parent() -> None:
    """In the child: be killed when the runner's thread dies (Linux), so a killed sweep leaves no orphans."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _last_error(log: Path) -> str:
    """The command's own one-line error (``error: ...``), else the log's last line (a traceback's)."""
    lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    return (errors or lines or ["(no output)"])[-1]


def execute_cell(commands: tuple[tuple[str, ...], ...], log: Path, threads: int) -> Outcome:
    """Run a cell's commands in order as child processes, their output appended to ``log``."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    env.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    log.parent.mkdir(parents=True, exist_ok=True)
    for command in commands:
        command = tuple(arg.replace(THREADS, str(threads)) for arg in command)
        with log.open("a") as f:
            f.write(f"$ rrlfd {' '.join(command)}\n")
            f.flush()
            proc = subprocess.Popen(
                [sys.executable, "-m", "rrlfd.cli", *command], stdout=f, stderr=subprocess.STDOUT, env=env,
                preexec_fn=_die_with_parent,
            )  # fmt: skip
            _LIVE.add(proc)
            try:
                code = proc.wait()
            finally:
                _LIVE.discard(proc)
        if code != 0:
            return Outcome(False, time.perf_counter() - started, f"exit {code}: {_last_error(log)}")
    return Outcome(True, time.perf_counter() - started)


_LIVE: set[subprocess.Popen] = set()
"""The commands running in this process's cells (a stopped sweep stops them)."""


class _LocalBackend:
    """Cells in threads of this process, each waiting on its child processes."""

    def __init__(self, slots: int) -> None:
        self.pool = cf.ThreadPoolExecutor(max_workers=slots, thread_name_prefix="cell")

    def submit(self, cell: Cell, log: Path, threads: int) -> cf.Future:
        return self.pool.submit(execute_cell, cell.commands, log, threads)

    def close(self, stop: bool = False) -> None:
        if stop:  # Ctrl-C or SIGTERM: each command saves what it can and stops (its cell resumes next time)
            for proc in list(_LIVE):
                proc.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


class _RayBackend:
    """Cells as Ray tasks of ``threads`` CPUs each, on ``RAY_ADDRESS``'s cluster (else a local one)."""

    def __init__(self, slots: int) -> None:
        try:
            import ray
        except ImportError as error:
            raise ConfigError(
                "`--backend ray` needs Ray: `pip install 'rrlfd[ray]'` (or `--backend local`)."
            ) from error
        if not ray.is_initialized():
            ray.init(log_to_driver=False)
        self.ray = ray

    def submit(self, cell: Cell, log: Path, threads: int) -> cf.Future:
        task = self.ray.remote(num_cpus=threads)(execute_cell)
        return task.remote(cell.commands, log, threads).future()

    def close(self, stop: bool = False) -> None:
        pass


BACKENDS = {"local": _LocalBackend, "ray": _RayBackend}


# -- the sweep ----------------------------------------------------------------------------------------


@dataclass
class SweepSummary:
    """How a sweep went: counts of cells by what happened to them this call, the failures, the time."""

    cells: int = 0
    ran: int = 0
    reused: int = 0
    failed: int = 0
    skipped: int = 0
    seconds: float = 0.0
    failures: tuple[dict[str, str], ...] = ()


class _Sweep:
    """The state of one call: which cells are done, which run, and their records in ``cell.json``."""

    def __init__(
        self, cells: list[Cell], out: Path, threads: int, say: Callable[[str], None], archive: Path | None
    ) -> None:
        self.out, self.threads, self.say, self.cells, self.archive = out, threads, say, cells, archive
        self.status: dict[str, str] = {}
        self.machine = machine_name()
        self.summary = SweepSummary(cells=len(self.cells))

    def record_path(self, cell: Cell) -> Path:
        return self.out / cell.id / CELL_FILE

    def read_record(self, cell: Cell) -> dict[str, Any]:
        path = self.record_path(cell)
        return runs.read_json(path) if path.is_file() else {}

    def stored_commands(self, cell: Cell) -> list[str]:
        """The commands as stored: paths under ``OUT`` written relative, so a moved sweep stays done."""
        prefix = str(self.out) + os.sep
        return [" ".join(command).replace(prefix, "{out}/") for command in cell.commands]

    def is_done(self, cell: Cell) -> bool:
        record = self.read_record(cell)
        return record.get("status") == "done" and record.get("commands") == self.stored_commands(cell)

    def start(self, cell: Cell) -> None:
        record = self.read_record(cell)
        seconds = record.get("seconds", 0.0)
        if record.get("status") == "running" and "started_at" in record:
            # The last attempt died with its sweep: it ran until the last file it wrote (its log is buffered).
            seconds += max(0.0, _last_write(self.out / cell.id) - record["started_at"])
        runs.write_json(self.record_path(cell), {
            **record, "status": "running", "attempts": record.get("attempts", 0) + 1,
            "commands": self.stored_commands(cell), "seconds": round(seconds, 1), "started_at": time.time(),
        })  # fmt: skip

    def finish(self, cell: Cell, outcome: Outcome) -> None:
        record = self.read_record(cell)
        seconds = record.get("seconds", 0.0) + outcome.seconds
        status, error, rows = "done" if outcome.ok else "failed", outcome.error, []
        if outcome.ok:
            try:
                rows = cell_rows(cell, self.out, seconds, self.machine)
            except Exception as err:  # the command succeeded but left no evaluation: this cell failed
                status, error = "failed", f"no results in {cell.run}: {err}"
        runs.write_json(self.record_path(cell), {
            **record, "status": status, "error": error, "seconds": round(seconds, 1), "machine": self.machine,
            "log": LOG_FILE, "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
            "rows": [row.__dict__ for row in rows],
        })  # fmt: skip
        append_rows(self.out / RESULTS_FILE, rows)
        self.archive_rows(rows)
        self.status[cell.id] = status
        self.summary.ran += 1
        if status == "failed":
            self.summary.failed += 1
            self.summary.failures += ({"cell": cell.id, "error": error, "log": f"{cell.id}/{LOG_FILE}"},)
        self.say(f"{cell.id}: {status} in {outcome.seconds:.1f} s" + (f" ({error})" if error else ""))

    def archive_rows(self, rows: Sequence[ResultRow]) -> None:
        """Copy the runs of ``rows`` into the archive, if any; a failure is said, and the sweep goes on."""
        if self.archive is None or not rows:
            return
        try:
            archive_sweep(self.out, self.archive, rows)
        except (OSError, DataError) as err:
            self.say(f"{self.archive}: not updated ({err}); `rrlfd archive {self.out} --to DIR` later")

    def rows(self) -> Iterator[ResultRow]:
        """Every finished cell's rows, in the plan's order (what the table holds, whatever ran first)."""
        for cell in self.cells:
            record = self.read_record(cell)
            if record.get("status") == "done":
                yield from (ResultRow(**row) for row in record.get("rows", []))


def _last_write(folder: Path) -> float:
    """When a cell's commands last wrote under ``folder`` (its record aside; 0 if nothing is there)."""
    files = (path for path in folder.rglob("*") if path.is_file() and path.name != CELL_FILE)
    return max((path.stat().st_mtime for path in files), default=0.0)


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``OUT/.sweep.lock``: two sweeps writing one directory would run the same cells twice."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / _LOCK_FILE).open("w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise ConfigError(
                f"another `rrlfd sweep` is running in {out}; wait for it or pass another `--out`."
            ) from err
        yield


def _schedule(sweep: _Sweep, backend: Any, slots: int) -> None:
    """Start every cell whose needs are done, ``slots`` at a time, until none is left to start."""
    pending = [cell for cell in sweep.cells if sweep.status.get(cell.id) != "done"]
    seed_rank = {seed: i for i, seed in enumerate(dict.fromkeys(cell.seed for cell in sweep.cells))}
    # Interrupted cells first (their runs resume with work done), then seed by seed in the spec's order, so a
    # sweep stopped early leaves every task at its first seeds rather than some tasks at every seed.
    pending.sort(key=lambda cell: (sweep.read_record(cell).get("status") != "running", seed_rank[cell.seed]))
    running: dict[cf.Future, Cell] = {}
    while pending or running:
        for cell in list(pending):
            blocked = [need for need in cell.needs if sweep.status.get(need) in ("failed", "skipped")]
            if blocked:
                pending.remove(cell)
                sweep.status[cell.id] = "skipped"
                sweep.summary.skipped += 1
                sweep.say(f"{cell.id}: skipped ({blocked[0]} did not finish)")
            elif len(running) < slots and all(sweep.status.get(need) == "done" for need in cell.needs):
                pending.remove(cell)
                sweep.start(cell)
                running[backend.submit(cell, sweep.out / cell.id / LOG_FILE, sweep.threads)] = cell
        if not running:
            break
        finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
        for future in finished:
            cell = running.pop(future)
            try:
                outcome = future.result()
            except Exception as err:  # the backend lost the cell (a Ray node died): the cell failed
                outcome = Outcome(False, 0.0, f"{type(err).__name__}: {err}")
            sweep.finish(cell, outcome)


def cell_threads(threads: int, slots: int) -> int:
    """The cores each cell gets: ``threads``, or this machine's divided among the slots (0)."""
    return threads or max(1, len(os.sched_getaffinity(0)) // slots)


def run_sweep(
    spec: SweepSpec | Sequence[SweepSpec],
    out: Path,
    *,
    slots: int = 1,
    backend: str = "local",
    threads: int = 0,
    archive: Path | None = None,
    say: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
) -> dict[str, Any]:
    """Run (or continue) every cell of ``spec`` into ``out``; returns the summary.

    Args:
        spec: the grid, or several grids sharing ``out`` (their cells run once each, in one set of slots).
        out: the sweep's directory.
        slots: cells at once.
        backend: ``local`` (child processes here) or ``ray`` (Ray tasks, ``RAY_ADDRESS``'s cluster).
        threads: cores per cell (0: this machine's cores divided among the slots).
        archive: a directory each finished cell's records are archived into (``archive_sweep``) as it ends.
        say: where each cell's one-line outcome goes.

    Returns:
        Counts of cells (ran, reused, failed, skipped), the failures, the seconds, the table's path.
    """
    if slots < 1:
        raise ConfigError(f"`--slots` must be at least 1; got {slots}.")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}.")
    out = out.resolve()
    threads = cell_threads(threads, slots)
    started = time.perf_counter()
    specs = _specs(spec)
    cells = plan_union(specs, out)  # before the lock: specs that cannot share OUT leave it untouched
    with _exclusive(out):
        written = [dataclasses.asdict(one) for one in specs]
        runs.write_yaml(out / SPEC_FILE, written[0] if len(written) == 1 else {"specs": written})
        sweep = _Sweep(cells, out, threads, say, archive)
        for cell in sweep.cells:
            if sweep.is_done(cell):
                sweep.status[cell.id] = "done"
                sweep.summary.reused += 1
        # A cell that finished just before an interruption may not have reached the table yet.
        append_rows(out / RESULTS_FILE, sweep.rows())
        sweep.archive_rows(list(sweep.rows()))
        runner = BACKENDS[backend](slots)
        try:
            _schedule(sweep, runner, slots)
        except BaseException:
            runner.close(stop=True)
            raise
        runner.close()
        table = _canonical_table(out / RESULTS_FILE, list(sweep.rows()), {cell.run for cell in sweep.cells})
    sweep.summary.seconds = round(time.perf_counter() - started, 1)
    return {"spec": specs_name(specs), "out": str(out), **dataclasses.asdict(sweep.summary), "slots": slots,
            "backend": backend, "threads": threads, "results": str(table)}  # fmt: skip


def _sweep_running(out: Path) -> bool:
    """Whether a sweep holds ``OUT``'s lock now."""
    lock = out / _LOCK_FILE
    if not lock.is_file():
        return False
    with lock.open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


def _cell_state(sweep: _Sweep, cell: Cell, record: Mapping[str, Any], live: bool) -> str:
    status = record.get("status")
    if status == "done" and not sweep.is_done(cell):
        return "changed"  # done with other commands: the next sweep runs it again (a run resumes)
    if status == "running":
        return "running" if live else "interrupted"
    return status or "pending"


def _progress(out: Path, cell: Cell, record: Mapping[str, Any]) -> str:
    """The cell's latest results: its rows, else (an RL cell under way) its evaluations so far."""
    rows = [(row["frames"], row["success"]) for row in record.get("rows", [])]
    history = out / cell.run / EVAL_HISTORY_FILE
    if not rows and cell.kind == "rl" and history.is_file():
        rows = [(e["frames"], e["success_rate"]) for e in runs.read_json(history)["evaluations"]]
    return ", ".join(f"{frames:,}: {100 * success:.1f} %" if frames else f"{100 * success:.1f} %"
                     for frames, success in rows)  # fmt: skip


def _peer_keys(cell: Cell) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """The cells whose times predict this one's: like it, at its grid point first, then at any.

    Like it: the same kind, task, method and budgets (a BC base from 5 demos trains far faster than one
    from 100, so the grid point comes first).
    """
    like = (cell.kind, cell.task, cell.method, cell.budgets, cell.episodes)
    return (*like, cell.options), like


def _seconds_left(cells: Sequence[Cell], states: Sequence[dict[str, Any]]) -> list[float | None]:
    """Each cell's expected seconds to go (``None`` where no cell like it is done yet).

    0 when done, else the median time of the done cells like it (``_peer_keys``) less its time so far.
    """
    done: dict[tuple[Any, ...], list[float]] = {}
    for cell, state in zip(cells, states, strict=True):
        if state["state"] == "done":
            for key in _peer_keys(cell):
                done.setdefault(key, []).append(state["seconds"])
    left: list[float | None] = []
    for cell, state in zip(cells, states, strict=True):
        times = next((done[key] for key in _peer_keys(cell) if key in done), None)
        if state["state"] == "done":
            left.append(0.0)
        else:
            left.append(None if times is None else max(0.0, statistics.median(times) - state["seconds"]))
    return left


def sweep_status(spec: SweepSpec | Sequence[SweepSpec], out: Path) -> list[dict[str, Any]]:
    """Every cell of ``spec`` (or specs) in ``out`` as it stands, in the plan's order (reads, never writes).

    Each: ``cell``, ``state`` (``done``, ``changed``: done with other commands, ``running``,
    ``interrupted``: its sweep stopped, ``failed``, ``pending``), ``seconds`` so far, ``left_s`` (expected
    seconds to go, from the done cells like it; ``None`` where none is done), ``attempts``, its results so
    far (``progress``: success at each budget) and its error.
    """
    out = out.resolve()
    sweep = _Sweep(plan_union(_specs(spec), out), out, threads=1, say=lambda line: None, archive=None)
    live = _sweep_running(out)
    states = []
    for cell in sweep.cells:
        record = sweep.read_record(cell)
        state, seconds = _cell_state(sweep, cell, record, live), record.get("seconds", 0.0)
        if state == "running" and "started_at" in record:
            seconds += max(0.0, time.time() - record["started_at"])
        states.append({
            "cell": cell.id, "state": state, "seconds": round(seconds, 1),
            "attempts": record.get("attempts", 0), "progress": _progress(out, cell, record),
            "error": record.get("error", ""),
        })  # fmt: skip
    for state, left in zip(states, _seconds_left(sweep.cells, states), strict=True):
        state["left_s"] = None if left is None else round(left, 1)
    return states


def _canonical_table(path: Path, rows: list[ResultRow], planned: set[str]) -> Path:
    """Rewrite the table as this spec's rows in plan order, then the rows of other specs' cells it held.

    A held row of one of this spec's runs (``planned``) whose run directory is gone (deleted or moved
    away to be redone) is stale and goes; the rows of runs still there stay until their cell replaces them.
    """
    keys = {row.key for row in rows}
    held = read_rows(path) if path.is_file() else []
    gone = {row.run for row in held if row.run in planned and not (path.parent / row.run).is_dir()}
    others = [row for row in held if row.key not in keys and row.run not in gone]
    return write_rows(path, rows + others)
