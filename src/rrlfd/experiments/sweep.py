"""Run a sweep: every cell of a spec's grid as ordinary ``rrlfd`` commands, resumably, in parallel slots.

A cell is one run: a task's demos (``rrlfd collect``), a BC base (``train-bc`` then ``eval`` on the held-out
states) or an RL method on that base (``train-residual``, evaluated at its budgets), as
``rrlfd.experiments.cells`` plans them. Its commands run as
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
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.errors import ConfigError, DataError
from rrlfd.experiments.aggregates import BC_METHOD
from rrlfd.experiments.archive import (
    CELL_FILE,
    archive_sweep,
    bases_replaced,
    copy_run,
    replaced_bases_message,
)
from rrlfd.experiments.cells import THREADS, Cell, as_specs, cell_rows, plan_union, specs_name
from rrlfd.experiments.spec import SweepSpec
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, append_rows, read_rows, write_rows
from rrlfd.machine import machine_name, usable_cores

LOG_FILE = "log.txt"
SPEC_FILE = "spec.yaml"
LOCK_FILE = ".sweep.lock"
"""Held by a running sweep (``rrlfd.experiments.sweep_status`` reads whether one is)."""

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
    elsewhere: int = 0
    """Cells left to the machine the archive's bases of them ran on (``skip_other_machines``)."""
    archived: int = 0
    """Cells taken from the archive, where it holds them done on this machine's kind (``reuse_plan``)."""
    seconds: float = 0.0
    failures: tuple[dict[str, str], ...] = ()


class SweepState:
    """The state of one call: which cells are done, which run, and their records in ``cell.json``."""

    def __init__(
        self, cells: list[Cell], out: Path, threads: int, say: Callable[[str], None], archive: Path | None
    ) -> None:
        self.out, self.threads, self.say, self.cells, self.archive = out, threads, say, cells, archive
        self.status: dict[str, str] = {}
        self.machine = machine_name()
        self.summary = SweepSummary(cells=len(self.cells))

    def record_path(self, cell: Cell) -> Path:
        """Where ``cell``'s record lies (``cell.json``)."""
        return self.out / cell.id / CELL_FILE

    def read_record(self, cell: Cell) -> dict[str, Any]:
        """``cell``'s record ({} before it first starts)."""
        path = self.record_path(cell)
        return runs.read_json(path) if path.is_file() else {}

    def stored_commands(self, cell: Cell) -> list[str]:
        """The commands as stored: paths under ``OUT`` written relative, so a moved sweep stays done."""
        prefix = str(self.out) + os.sep
        return [" ".join(command).replace(prefix, "{out}/") for command in cell.commands]

    def is_done(self, cell: Cell) -> bool:
        """Whether ``cell`` finished with the commands it has now."""
        record = self.read_record(cell)
        return record.get("status") == "done" and record.get("commands") == self.stored_commands(cell)

    def start(self, cell: Cell) -> None:
        """Record ``cell`` as running (an earlier attempt's time kept)."""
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
        """Record how ``cell`` ended, add its rows to the table (and the archive) and say it."""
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

    def other_machines(self) -> list[str]:
        """The machines other than this one that the done cells ran on."""
        ran = {self.read_record(c).get("machine") for c in self.cells if self.status.get(c.id) == "done"}
        return sorted(m for m in ran if m is not None and m != self.machine)

    def rows(self, taken: bool = True) -> Iterator[ResultRow]:
        """Every finished cell's rows, in the plan's order (what the table holds, whatever ran first).

        ``taken=False``: without the cells taken from the archive (archiving them again copies them onto
        themselves).
        """
        for cell in self.cells:
            record = self.read_record(cell)
            if record.get("status") == "done" and (taken or TAKEN_FROM not in record):
                yield from (ResultRow(**row) for row in record.get("rows", []))


def _last_write(folder: Path) -> float:
    """When a cell's commands last wrote under ``folder`` (its record aside; 0 if nothing is there)."""
    files = (path for path in folder.rglob("*") if path.is_file() and path.name != CELL_FILE)
    return max((path.stat().st_mtime for path in files), default=0.0)


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``OUT/.sweep.lock``: two sweeps writing one directory would run the same cells twice."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / LOCK_FILE).open("w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise ConfigError(
                f"another `rrlfd sweep` is running in {out}; wait for it or pass another `--out`."
            ) from err
        yield


def _schedule(sweep: SweepState, backend: Any, slots: int) -> None:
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


TAKEN_FROM = "taken_from"
"""In a cell's record: the archive it was taken from (its records, not its weights)."""


@dataclass(frozen=True)
class ReusePlan:
    """What an archive spares this machine (``reuse_plan``)."""

    take: tuple[str, ...] = ()
    """Cells to take from the archive: done there on this machine's kind, with the same commands."""
    again: tuple[str, ...] = ()
    """Cells taken from it earlier whose weights or demos a cell to run needs, or whose commands changed:
    they run again, from nothing."""
    idle: tuple[str, ...] = ()
    """Demos that only taken cells need: not collected."""


def _archived_record(sweep: SweepState, cell: Cell) -> dict[str, Any]:
    """``cell``'s archived record where the archive holds it done here, with the same commands, else {}."""
    path = sweep.archive / cell.id / CELL_FILE if sweep.archive is not None else None
    if path is None or not path.is_file() or not (sweep.archive / cell.run).is_dir():
        return {}
    record = runs.read_json(path)
    same = record.get("machine") == sweep.machine and record.get("commands") == sweep.stored_commands(cell)
    return record if record.get("status") == "done" and same else {}


def reuse_plan(sweep: SweepState) -> ReusePlan:
    """The cells to take from ``sweep``'s archive instead of running them, and what must run for the rest.

    An archived cell from this machine's kind with the same commands gives the rows it would give again
    (same seeds, same kernels), so it is taken as it stands if it never started here; but the archive keeps
    no weights or demos, so a cell that one to run needs (a base under a new residual) runs, and so on down
    what it needs.
    """
    if sweep.archive is None:
        return ReusePlan()
    pending = [cell for cell in sweep.cells if sweep.status.get(cell.id) != "done"]
    # Only cells never started here: an interrupted or changed run keeps its own directory.
    takeable = {cell.id for cell in pending if cell.kind != "data" and not sweep.record_path(cell).exists()
                and _archived_record(sweep, cell)}  # fmt: skip
    taken = {cell.id for cell in sweep.cells if TAKEN_FROM in sweep.read_record(cell)}
    # Taken with other commands (a larger budget): its run starts from nothing, as nothing here resumes it.
    changed = {cell.id for cell in pending if cell.id in taken}
    by_id = {cell.id: cell for cell in sweep.cells}
    reach = [cell.id for cell in pending if cell.kind != "data" and cell.id not in takeable]
    needed: set[str] = set()
    while reach:
        for need in by_id[reach.pop()].needs:
            if need in by_id and need not in needed:
                needed.add(need)
                reach.append(need)
    wanted = {need for cell in sweep.cells for need in cell.needs}
    return ReusePlan(
        take=tuple(c.id for c in pending if c.id in takeable - needed),
        again=tuple(c.id for c in sweep.cells if c.id in (taken & needed) | changed),
        idle=tuple(c.id for c in pending if c.kind == "data" and c.id in wanted - needed),
    )


def _take_from_archive(sweep: SweepState) -> None:
    """Carry out ``reuse_plan``: copy in the cells to take, clear those to run again, drop idle demos."""
    plan = reuse_plan(sweep)
    by_id = {cell.id: cell for cell in sweep.cells}
    for cell_id in plan.again:
        shutil.rmtree(sweep.out / cell_id)
        if sweep.status.pop(cell_id, None) == "done":
            sweep.summary.reused -= 1
    for cell_id in plan.take:
        cell = by_id[cell_id]
        record = _archived_record(sweep, cell)
        copy_run(sweep.archive / cell.run, sweep.out / cell.run)
        runs.write_json(sweep.record_path(cell), {**record, TAKEN_FROM: str(sweep.archive)})
        sweep.status[cell_id] = "done"
    sweep.cells = [cell for cell in sweep.cells if cell.id not in plan.idle]
    sweep.summary.archived = len(plan.take)
    if plan.take or plan.again:
        sweep.say(
            f"{len(plan.take)} cells taken from {sweep.archive}, where they ran on this machine's kind; "
            f"{len(plan.again)} taken earlier run again (cells to run need their weights, or their commands "
            "changed)"
        )


SKIP_NEEDS_ARCHIVE = "`--skip-other-machines` reads the archive's machines: give `--archive DIR` too."


def cell_threads(threads: int, slots: int) -> int:
    """The cores each cell gets: ``threads``, or this machine's divided among the slots (0)."""
    return threads or max(1, usable_cores() // slots)


def run_sweep(
    spec: SweepSpec | Sequence[SweepSpec],
    out: Path,
    *,
    slots: int = 1,
    backend: str = "local",
    threads: int = 0,
    archive: Path | None = None,
    skip_other_machines: bool = False,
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
        skip_other_machines: leave to their machine the cells that ``archive``'s bases from another one
            make that machine's (``left_elsewhere``), instead of refusing to replace them; run the rest.
        say: where each cell's one-line outcome goes.

    Returns:
        Counts of cells (ran, reused, failed, skipped), the failures, the seconds, the table's path.
    """
    if slots < 1:
        raise ConfigError(f"`--slots` must be at least 1; got {slots}.")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}.")
    if skip_other_machines and archive is None:
        raise ConfigError(SKIP_NEEDS_ARCHIVE)
    out = out.resolve()
    threads = cell_threads(threads, slots)
    started = time.perf_counter()
    specs = as_specs(spec)
    cells = plan_union(specs, out)  # before the lock: specs that cannot share OUT leave it untouched
    with _exclusive(out):
        written = [dataclasses.asdict(one) for one in specs]
        runs.write_yaml(out / SPEC_FILE, written[0] if len(written) == 1 else {"specs": written})
        sweep = SweepState(cells, out, threads, say, archive)
        for cell in sweep.cells:
            if sweep.is_done(cell):
                sweep.status[cell.id] = "done"
                sweep.summary.reused += 1
        if skip_other_machines:
            _leave_elsewhere(sweep)
        _take_from_archive(sweep)
        _check_archived_bases(sweep)
        if others := sweep.other_machines():
            say(
                f"{out}: its done cells ran on {'; '.join(others)}; this machine is {sweep.machine}, so the "
                "bases and times of the cells run now differ (`rrlfd results --machine` keeps one machine's)"
            )
        # A cell that finished just before an interruption may not have reached the table yet.
        append_rows(out / RESULTS_FILE, sweep.rows())
        sweep.archive_rows(list(sweep.rows(taken=False)))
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


def left_elsewhere(
    cells: Sequence[Cell], held: Sequence[ResultRow], machine: str, done: Collection[str]
) -> dict[str, str]:
    """The cells not ``done`` here that are another machine's to run, by ``held`` (an archive's rows).

    Another CPU trains another base from the same seed, so a BC base archived from another machine stays
    that machine's, with every cell that needs it; and a task's seed whose bases all ran on another machine
    (none archived from this one or done here) stays that machine's whole, its other bases too, so that they
    compare within one machine. The demos that only such cells need go with them.

    Returns:
        cell id -> the machine it is left to.
    """
    bases = {row.run: row for row in held if row.method == BC_METHOD}
    here = {(row.task, row.seed) for row in bases.values() if row.machine == machine}
    here |= {(cell.task, cell.seed) for cell in cells if cell.kind == "bc" and cell.id in done}
    runs_there = {run: row.machine for run, row in bases.items() if row.machine != machine}
    seeds_there = {(r.task, r.seed): r.machine for r in bases.values() if (r.task, r.seed) not in here}
    left = {}
    for cell in cells:
        there = runs_there.get(cell.run) if cell.kind == "bc" else None
        there = there or (seeds_there.get((cell.task, cell.seed)) if cell.kind != "data" else None)
        if there and cell.id not in done:
            left[cell.id] = there
    users: dict[str, list[Cell]] = {}
    for cell in cells:
        for need in cell.needs:
            users.setdefault(need, []).append(cell)
    reach = list(left)
    while reach:  # the cells on a base left, and the cells on those
        there = left[cell_id := reach.pop()]
        for user in users.get(cell_id, ()):
            if user.id not in left and user.id not in done:
                left[user.id] = there
                reach.append(user.id)
    kept_needs = {need for cell in cells if cell.id not in left for need in cell.needs}
    for cell in cells:
        needed_by = [left[user.id] for user in users.get(cell.id, ()) if user.id in left]
        if cell.kind == "data" and needed_by and cell.id not in kept_needs and cell.id not in done:
            left[cell.id] = needed_by[0]
    return left


def _leave_elsewhere(sweep: SweepState) -> None:
    """Take the cells that are another machine's (``left_elsewhere``) out of this sweep, and say so."""
    held = read_rows(sweep.archive / RESULTS_FILE) if (sweep.archive / RESULTS_FILE).is_file() else []
    done = {cell_id for cell_id, state in sweep.status.items() if state == "done"}
    left = left_elsewhere(sweep.cells, held, sweep.machine, done)
    if left:
        sweep.cells = [cell for cell in sweep.cells if cell.id not in left]
        sweep.summary.elsewhere = len(left)
        machines = "; ".join(sorted(set(left.values())))
        first = next(iter(left))
        sweep.say(
            f"{len(left)} cells left to {machines}, where the archive's bases of them ran ({first}, ...)"
        )


def _check_archived_bases(sweep: SweepState) -> None:
    """Refuse, before any cell runs, to replace an archived base that other archived runs stand on.

    Raises:
        ConfigError: a cell to run here is a BC base that the archive holds from another machine with runs
            of other methods on it that this sweep does not run again (``archive.bases_replaced``).
    """
    if sweep.archive is None or not (sweep.archive / RESULTS_FILE).is_file():
        return
    to_run = {cell.run: sweep.machine for cell in sweep.cells if sweep.status.get(cell.id) != "done"}
    if replaced := bases_replaced(read_rows(sweep.archive / RESULTS_FILE), to_run):
        message = replaced_bases_message(sweep.archive, replaced, sweep.machine)
        raise ConfigError(f"{message[:-1]}; or leave them to that machine: `--skip-other-machines`.")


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
