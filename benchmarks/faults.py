"""Fault injection: signal rrlfd commands at seeded random times, restart them, check that nothing was lost.

    python benchmarks/faults.py [--kills 10] [--seed 0] [--out /tmp/faults] \
        [--commands collect,train-bc,train-residual,sweep] [--signal KILL|TERM|INT]

For each command, at the tiny sizes: one uninterrupted reference run (its wall time is T); then, in a fresh
directory, the same command line started again and again, each start signalled at a seeded random time in
(0.3 x the CLI's startup time, T) after it began, until ``--kills`` signals reached a live process (a start
that exits first counts as no kill), then run once more to completion. Once a start has finished the command,
a restart only checks and exits: later signals are drawn within that start's time, so that they still land
(the table counts the signals delivered before the command first finished apart). The outputs are then
compared with the reference's: committed demo episodes, checkpoints, ``metrics.csv`` cells, evaluations and
``results.csv`` rows lost, duplicated or corrupted; the counters (episodes, epochs, samples, frames, learner
steps); and the weights of every checkpoint, bit for bit (every child runs on the CPU with one thread, so an
exact resume gives the reference's weights).

``KILL`` and ``TERM`` go to the command's process (``kill -9 PID``, ``kill PID``); ``INT`` goes to its whole
process group, as Ctrl-C in a terminal does. After a caught signal the command should stop cleanly with exit
code 130; one that is still running after the grace period is killed and reported as hung. Processes of the
group still alive after the command exited are counted as orphans and killed before the next start. Each
start's output is kept under ``OUT/COMMAND/SIGNAL/logs`` as evidence.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from rrlfd.data import EpisodeData, open_dataset
from rrlfd.errors import DataError, RrlfdError
from rrlfd.experiments.table import machine_name, read_rows

COMMANDS = (
    "collect", "train-bc", "train-residual", "train-residual-4envs", "train-residual-learner-thread",
    "train-residual-ray", "sweep",
)  # fmt: skip
SIGNALS = {"KILL": signal.SIGKILL, "TERM": signal.SIGTERM, "INT": signal.SIGINT}
CHILD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
INTERRUPTED_EXIT = 130
"""The CLI's exit code after Ctrl-C or SIGTERM."""

_STARTUP_FRACTION = 0.3  # no signal before this share of the startup time: the imports write nothing
_MIN_GRACE_S = 60.0  # how long a caught signal may take to stop the command (at least; 3 T if longer)
_GRACE_T = 3.0
_FINAL_LIMIT_T = 10.0  # the last, unsignalled start may take this many T (plus the grace) before it hangs
_STARTS_PER_KILL = 5  # give up after this many starts per wanted signal (a command that no longer starts)
_ORPHAN_WAIT_S = 5.0
_POLL_S = 0.05
_UNLIMITED_S = 1e9  # reference runs: no limit
_COLLECT_EPISODES = 4
_SWEEP_EPISODES = 2
_RESIDUAL_FRAMES = 400
# Wall-time columns of metrics.csv (BC's throughput and elapsed time, the residual loop's frames per second)
# and of evaluations.json: they differ between any two runs, so they are not compared.
_TIMING_KEYS = frozenset({"charts/samples_per_s", "charts/elapsed_s", "charts/sps", "seconds"})
# Counters logged in metrics.csv beside the summary's: a resume must continue them exactly.
_COUNTER_KEYS = frozenset({"charts/samples", "charts/episodes", "charts/learner_steps"})
_SUMMARY_COUNTERS = ("epochs", "samples", "best_epoch", "frames", "episodes", "learner_steps")
_FINAL_CHECKPOINTS = ("last", "final", "latest")

SWEEP_SPEC = """\
name: faults
tasks: [pick]
seeds: [0]
eval_episodes: 1
collect: {episodes: 2, image-size: 32, viewpoints: 1}
bc: {preset: tiny, bc.epochs: 1}
methods:
  residual:
    method: residual
    preset: tiny
    budgets: [100]
"""


# -- what a finished run is checked for -------------------------------------------------------------------


@dataclass
class Check:
    """What the comparison of a finished run with the reference found.

    Args:
        lost: items of the reference missing from the run (episodes, checkpoints, metric cells, rows).
        duplicated: items the run holds more than once.
        corrupted: items that do not load or parse, or that differ from the reference's bit for bit.
        counters_exact: every counter equals the reference's.
        weights_equal: the final weights equal the reference's (``None``: the command has none).
        complete: the run's outputs say it finished (a summary, every sweep cell done).
        notes: what differs, one line each, as evidence.
    """

    lost: int = 0
    duplicated: int = 0
    corrupted: int = 0
    counters_exact: bool = True
    weights_equal: bool | None = None
    complete: bool = True
    notes: list[str] = field(default_factory=list)

    def __add__(self, other: Check) -> Check:
        weights = [w for w in (self.weights_equal, other.weights_equal) if w is not None]
        return Check(
            lost=self.lost + other.lost,
            duplicated=self.duplicated + other.duplicated,
            corrupted=self.corrupted + other.corrupted,
            counters_exact=self.counters_exact and other.counters_exact,
            weights_equal=all(weights) if weights else None,
            complete=self.complete and other.complete,
            notes=self.notes + other.notes,
        )


def _label(path: Path) -> str:
    """The last two parts of a path: enough to say which file of which run a note is about."""
    return "/".join(path.parts[-2:])


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _same_episode(a: EpisodeData, b: EpisodeData) -> bool:
    """Whether two ``EpisodeData`` hold the same arrays bit for bit and the same attributes."""
    arrays = ("actions", "rewards", "sim_states")
    if a.obs.keys() != b.obs.keys() or (a.success, a.attrs) != (b.success, b.attrs):
        return False
    return all(_same_bits(getattr(a, n), getattr(b, n)) for n in arrays) and all(
        _same_bits(a.obs[key], b.obs[key]) for key in a.obs
    )


def check_dataset(path: Path, ref: Path, episodes: int) -> Check:
    """Compare a demo file with the reference's: episodes by seed, their arrays bit for bit."""
    with open_dataset(ref) as reader:
        by_seed = {episode.seed: episode for episode in reader.load_all()}
    try:
        with open_dataset(path) as reader:
            got = reader.load_all()
    except (RrlfdError, OSError) as err:
        return Check(lost=len(by_seed), corrupted=1, counters_exact=False, complete=False, notes=[str(err)])
    seeds = [episode.seed for episode in got]
    check = Check(lost=len(set(by_seed) - set(seeds)), duplicated=len(seeds) - len(set(seeds)))
    bad = [e.seed for e in got if e.seed in by_seed and not _same_episode(e, by_seed[e.seed])]
    check.corrupted = len(bad)
    check.counters_exact = len(got) == episodes and seeds == list(by_seed)
    check.complete = len(got) >= episodes
    if bad:
        check.notes.append(f"{_label(path)}: episodes of seeds {bad} differ from the reference's")
    if len(got) != episodes or seeds != list(by_seed):
        check.notes.append(f"{_label(path)}: seeds {seeds}, the reference's {list(by_seed)}")
    return check


def _metric_cells(path: Path) -> tuple[list[tuple[int, str, str]], int]:
    """The (step, key, value) of every filled cell of a metrics.csv, and how many rows do not parse."""
    cells, malformed = [], 0
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        step_key = (reader.fieldnames or [""])[0]
        for row in reader:
            values = {key: value for key, value in row.items() if key != step_key and value}
            try:
                if None in row or None in row.values():  # more or fewer fields than the header
                    raise ValueError(row)
                step = int(row[step_key])
                for value in values.values():
                    float(value)
            except ValueError:
                malformed += 1
                continue
            cells += [(step, key, value) for key, value in values.items()]
    return cells, malformed


def check_metrics(path: Path, ref: Path) -> Check:
    """Compare metrics.csv cells by (step, key): lost, duplicated, malformed, and values (timings aside)."""
    if not path.is_file():
        return Check(lost=1, counters_exact=False, complete=False, notes=[f"no {path}"])
    cells, malformed = _metric_cells(path)
    ref_cells, _ = _metric_cells(ref)
    counts = Counter((step, key) for step, key, _ in cells)
    got = {(step, key): value for step, key, value in cells}
    expected = {(step, key): value for step, key, value in ref_cells}
    check = Check(lost=len(expected.keys() - got.keys()), duplicated=sum(n - 1 for n in counts.values()))
    check.corrupted = malformed
    differ = sorted(
        cell
        for cell in expected.keys() & got.keys()
        if cell[1] not in _TIMING_KEYS and got[cell] != expected[cell]
    )
    check.counters_exact = not any(key in _COUNTER_KEYS for _, key in differ)
    if differ:
        step, key = differ[0]
        check.notes.append(
            f"{_label(path)}: {len(differ)} values differ from the reference's, first "
            f"{key} at step {step}: {got[differ[0]]} vs {expected[differ[0]]}"
        )
    if malformed or check.lost or check.duplicated or got.keys() - expected.keys():
        check.notes.append(
            f"{_label(path)}: {check.lost} cells lost, {check.duplicated} duplicated, "
            f"{malformed} rows malformed, {len(got.keys() - expected.keys())} cells not in the reference"
        )
    return check


def _load_weights(path: Path) -> dict[str, torch.Tensor] | None:
    try:
        return load_file(path)
    except (SafetensorError, OSError, RuntimeError):
        return None


def check_checkpoints(run: Path, ref: Path) -> Check:
    """Compare every ``checkpoints/*.safetensors`` with the reference's; the final ones decide the weights."""
    check, differ, finals_equal = Check(), [], []
    for ref_file in sorted((ref / "checkpoints").glob("*.safetensors")):
        if not (run / "checkpoints" / ref_file.name).is_file():
            check.lost += 1
            continue
        weights = _load_weights(run / "checkpoints" / ref_file.name)
        if weights is None:
            check.corrupted += 1
            continue
        expected = _load_weights(ref_file)
        same = weights.keys() == expected.keys() and all(
            torch.equal(weights[k], expected[k]) for k in weights
        )
        if not same:
            differ.append(ref_file.stem)
        if ref_file.stem in _FINAL_CHECKPOINTS:
            finals_equal.append(same)
    check.weights_equal = all(finals_equal) if finals_equal else None
    extra = {p.name for p in (run / "checkpoints").glob("*.safetensors")} - {
        p.name for p in (ref / "checkpoints").glob("*.safetensors")
    }
    if differ:
        check.notes.append(f"{_label(run)}: weights differ from the reference's in {', '.join(differ)}")
    if extra or check.lost or check.corrupted:
        check.notes.append(
            f"{_label(run)}/checkpoints: {check.lost} lost, {check.corrupted} do not load, "
            f"extra: {sorted(extra)}"
        )
    return check


def check_summary(run: Path, ref: Path, expected: Mapping[str, int]) -> Check:
    """Compare the counters of ``summary.json`` with the reference's (and with ``expected`` values)."""
    path = run / "summary.json"
    if not path.is_file():
        return Check(counters_exact=False, complete=False, notes=[f"no {path}"])
    got, want = json.loads(path.read_text()), json.loads((ref / "summary.json").read_text())
    want = {key: want[key] for key in _SUMMARY_COUNTERS if key in want} | dict(expected)
    differ = {key: (got.get(key), value) for key, value in want.items() if got.get(key) != value}
    notes = [f"{_label(run)}/summary.json: (run, expected) {differ}"] if differ else []
    return Check(counters_exact=not differ, notes=notes)


def check_evaluations(run: Path, ref: Path) -> Check:
    """Compare ``evaluations.json``: frames unique and the reference's, results equal (timings aside)."""
    path = run / "evaluations.json"
    if not path.is_file():
        return Check(lost=1, complete=False, notes=[f"no {path}"])
    got = json.loads(path.read_text())["evaluations"]
    want = json.loads((ref / "evaluations.json").read_text())["evaluations"]
    frames, want_frames = [e["frames"] for e in got], [e["frames"] for e in want]
    check = Check(lost=len(set(want_frames) - set(frames)), duplicated=len(frames) - len(set(frames)))
    check.counters_exact = frames == want_frames
    strip = [{k: v for k, v in e.items() if k not in _TIMING_KEYS} for e in (*got, *want)]
    if strip[: len(got)] != strip[len(got) :]:
        check.notes.append(
            f"{_label(run)}/evaluations.json: frames {frames} (reference {want_frames}) or results differ"
        )
    return check


def check_run_dir(run: Path, ref: Path, expected: Mapping[str, int] | None = None) -> Check:
    """Everything of a BC or residual run directory: summary counters, metrics, evaluations, checkpoints."""
    check = check_summary(run, ref, expected or {}) + check_metrics(run / "metrics.csv", ref / "metrics.csv")
    if (ref / "evaluations.json").is_file():
        check += check_evaluations(run, ref)
    return check + check_checkpoints(run, ref)


def check_results(run: Path, ref: Path) -> Check:
    """Compare a sweep's ``results.csv`` with the reference's (``wall_s`` aside) and its cells' status."""
    want = {row.key: row.__dict__ | {"wall_s": None} for row in read_rows(ref / "results.csv")}
    try:
        rows = read_rows(run / "results.csv")
    except DataError as err:
        return Check(lost=len(want), corrupted=1, complete=False, notes=[str(err)])
    got = {row.key: row.__dict__ | {"wall_s": None} for row in rows}
    check = Check(lost=len(want.keys() - got.keys()), duplicated=len(rows) - len(got))
    differ = [key for key in want.keys() & got.keys() if got[key] != want[key]]
    if differ or got.keys() - want.keys():
        check.notes.append(
            f"results.csv: rows differ {differ}, not in the reference {sorted(got.keys() - want.keys())}"
        )
    undone = []
    for record in sorted(ref.rglob("cell.json")):
        path = run / record.relative_to(ref)
        if not path.is_file() or json.loads(path.read_text()).get("status") != "done":
            undone.append(str(record.parent.relative_to(ref)))
    if undone:
        check.complete = False
        check.notes.append(f"cells not done: {undone}")
    return check


def check_leftovers(work: Path) -> Check:
    """Note the temporary files (``.NAME.tmp-PID``) a killed atomic write left behind; they hold no state."""
    leftovers = sorted(str(p.relative_to(work)) for p in work.rglob(".*.tmp-*"))
    return Check(notes=[f"{len(leftovers)} temporary files left behind: {leftovers}"] if leftovers else [])


def check_sweep(run: Path, ref: Path) -> Check:
    """A sweep: its table and cells, then every dataset and run directory it holds."""
    check = check_results(run, ref)
    for demos in sorted(ref.glob("data/*/demos.h5")):
        check += check_dataset(run / demos.relative_to(ref), demos, _SWEEP_EPISODES)
    for summary in sorted(ref.glob("cells/**/run/summary.json")):
        check += check_run_dir(run / summary.parent.relative_to(ref), summary.parent)
    return check


# -- the commands -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """A command under test.

    Args:
        name: the subcommand.
        argv: the ``rrlfd`` arguments of a run writing into a work directory.
        check: compares a finished work directory with the reference's: ``check(work, ref_work)``.
    """

    name: str
    argv: Callable[[Path], list[str]]
    check: Callable[[Path, Path], Check]


def _collect_argv(work: Path) -> list[str]:
    return [
        "collect", "--task", "pick", "--episodes", str(_COLLECT_EPISODES), "--image-size", "32",
        "--viewpoints", "1", "--out", str(work / "demos.h5"), "--resume", "--no-progress",
    ]  # fmt: skip


def _bc_argv(data: Path, work: Path) -> list[str]:
    return [
        "train-bc", "--data", str(data), "--out", str(work / "bc"), "--preset", "tiny", "--epochs", "6",
        "--image-size", "32", "--no-progress",
    ]  # fmt: skip


def _residual_argv(work: Path, *loop: str) -> list[str]:
    return [
        "train-residual", "--base", "scripted", "--task", "pick", "--out", str(work / "res"),
        "--preset", "tiny", "--frames", str(_RESIDUAL_FRAMES), "--residual.eval-every", "200",
        "--residual.checkpoint-every", "100", "--residual.eval-workers", "1", "--no-progress", *loop,
    ]  # fmt: skip


def _sweep_argv(spec: Path, work: Path) -> list[str]:
    return ["sweep", str(spec), "--out", str(work), "--threads", "1"]


def make_cases(out: Path) -> dict[str, Case]:
    """The four commands; train-bc reads ``OUT/data/demos.h5`` and the sweep ``OUT/sweep.yaml``."""
    data, spec = out / "data" / "demos.h5", out / "sweep.yaml"
    return {
        "collect": Case(
            "collect",
            _collect_argv,
            lambda w, r: check_dataset(w / "demos.h5", r / "demos.h5", _COLLECT_EPISODES),
        ),
        "train-bc": Case(
            "train-bc", functools.partial(_bc_argv, data), lambda w, r: check_run_dir(w / "bc", r / "bc")
        ),
        "train-residual": Case(
            "train-residual",
            _residual_argv,
            lambda w, r: check_run_dir(w / "res", r / "res", {"frames": _RESIDUAL_FRAMES}),
        ),
        # The fast loop's vector actor: its running episodes end as truncations on resume (by design), so
        # its weights need not equal the reference's; nothing written may be lost.
        "train-residual-4envs": Case(
            "train-residual-4envs",
            lambda w: _residual_argv(w, "--num-envs", "4"),
            lambda w, r: check_run_dir(w / "res", r / "res", {"frames": _RESIDUAL_FRAMES}),
        ),
        "train-residual-learner-thread": Case(
            "train-residual-learner-thread",
            lambda w: _residual_argv(w, "--residual.learner-thread"),
            lambda w, r: check_run_dir(w / "res", r / "res", {"frames": _RESIDUAL_FRAMES}),
        ),
        "train-residual-ray": Case(
            "train-residual-ray",
            lambda w: _residual_argv(w, "--backend", "ray", "--actors", "2"),
            lambda w, r: check_run_dir(w / "res", r / "res", {"frames": _RESIDUAL_FRAMES}),
        ),
        "sweep": Case("sweep", functools.partial(_sweep_argv, spec), check_sweep),
    }


def prepare_inputs(out: Path) -> None:
    """Write what the commands read: a dataset for train-bc (collected once, uninterrupted) and the spec."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.yaml").write_text(SWEEP_SPEC)
    if not (out / "data" / "demos.h5").is_file():
        shutil.rmtree(out / "data", ignore_errors=True)
        start = start_once(_collect_argv(out / "data"), out / "data.log", _UNLIMITED_S)
        if start.code != 0:
            raise RuntimeError(f"collecting the demos for train-bc failed: {_tail(out / 'data.log')}")


# -- starting and signalling -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Start:
    """How one start of a command ended.

    Args:
        code: its exit code (negative: killed by that signal).
        signalled: the signal reached the live process.
        seconds: wall time from the start to the exit.
        stop_s: wall time from the signal to the exit (``None``: not signalled).
        hung: it did not exit within the grace period (or the limit) and was killed.
        wrote_after_signal: a file of the work directory changed after the signal.
        orphans: the command lines of the processes of its group still alive after it exited (then
            killed).
    """

    code: int
    signalled: bool
    seconds: float
    stop_s: float | None = None
    hung: bool = False
    wrote_after_signal: bool = False
    orphans: tuple[str, ...] = ()


def _group_members(pgid: int) -> list[int]:
    """The processes of a process group, from /proc (field 5 of ``stat`` is the group id)."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(stat.parent.name))
    return members


def _wait_group(pgid: int, seconds: float) -> list[int]:
    """Wait up to ``seconds`` for a process group to empty; the members still alive."""
    deadline = time.monotonic() + seconds
    while (members := _group_members(pgid)) and time.monotonic() < deadline:
        time.sleep(_POLL_S)
    return members


def _command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:200]
    except OSError:
        return f"pid {pid} (gone)"


def _end_orphans(pgid: int) -> tuple[str, ...]:
    """The processes the command's group left behind, killed (they would race the restart).

    Children that are dying with their parent (``PR_SET_PDEATHSIG``) get ``_ORPHAN_WAIT_S`` to go first.
    """
    orphans = tuple(_command_line(pid) for pid in _wait_group(pgid, _ORPHAN_WAIT_S))
    if orphans:
        os.killpg(pgid, signal.SIGKILL)
        _wait_group(pgid, _ORPHAN_WAIT_S)
    return orphans


def _newest_mtime(root: Path) -> float:
    times = [p.stat().st_mtime for p in root.rglob("*") if p.is_file()] if root.exists() else []
    return max(times, default=0.0)


def _deliver(proc: subprocess.Popen, signum: int) -> bool:
    """Send the signal if the process is still running; True if it was sent."""
    if proc.poll() is not None:
        return False
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signum)  # Ctrl-C reaches the whole foreground group
    else:
        proc.send_signal(signum)
    return True


def start_once(
    argv: list[str],
    log: Path,
    grace: float,
    *,
    delay: float | None = None,
    signum: int = signal.SIGKILL,
    watch: Path | None = None,
) -> Start:
    """Start ``rrlfd ARGV`` in its own session, output into ``log``; signal it ``delay`` s after the start.

    Args:
        argv: the ``rrlfd`` arguments.
        log: where its stdout and stderr go.
        grace: seconds it may run unsignalled (``delay=None``), or after the signal, before it is killed as
            hung.
        delay: when to signal it, in seconds after the start (``None``: never).
        signum: the signal.
        watch: the directory whose files a clean stop may write after the signal.

    Returns:
        How it ended.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as out:
        started = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "rrlfd.cli", *argv], stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, **CHILD_ENV}, start_new_session=True,
        )  # fmt: skip
        code = _wait(proc, grace if delay is None else delay)
        signalled_at = wall_at = None
        if code is None and delay is not None and _deliver(proc, signum):
            signalled_at, wall_at = time.perf_counter(), time.time()
            code = _wait(proc, grace)
        hung = code is None
        if hung:
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait()
        ended = time.perf_counter()
    orphans = _end_orphans(proc.pid)
    return Start(
        code=code,
        signalled=signalled_at is not None,
        seconds=ended - started,
        stop_s=None if signalled_at is None else ended - signalled_at,
        hung=hung,
        wrote_after_signal=wall_at is not None and watch is not None and _newest_mtime(watch) > wall_at,
        orphans=orphans,
    )


def _wait(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout=max(timeout, 0.0))
    except subprocess.TimeoutExpired:
        return None


def _tail(log: Path) -> str:
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1] if lines else "(no output)"


def startup_seconds(name: str) -> float:
    """Wall time of ``rrlfd NAME --help``: the CLI's start before any command runs."""
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "rrlfd.cli", name, "--help"], env={**os.environ, **CHILD_ENV},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True,
    )  # fmt: skip
    return time.perf_counter() - started


# -- one command under faults ------------------------------------------------------------------------------


@dataclass
class Outcome:
    """One command under one signal: the starts, the final run and what the check found."""

    name: str
    signal_name: str
    reference_s: float
    starts: list[Start]
    final: Start
    check: Check
    logs: Path

    @property
    def kills(self) -> int:
        """Signals that reached a live process."""
        return sum(start.signalled for start in self.starts)

    @property
    def kills_before_done(self) -> int:
        """Signals delivered before the first start that exited 0 unsignalled (later: a finished run)."""
        done = next(
            (i for i, s in enumerate(self.starts) if s.code == 0 and not s.signalled), len(self.starts)
        )
        return sum(start.signalled for start in self.starts[:done])

    @property
    def completed(self) -> bool:
        """The final start exited 0 and the outputs say the run finished."""
        return self.final.code == 0 and self.check.complete

    def failures(self) -> list[str]:
        """The starts that failed without a signal: how many, their exit code and last line, the first one."""
        seen: dict[tuple[int, str], list[int]] = {}
        for index, start in enumerate(self.starts):
            if not start.signalled and start.code != 0:
                seen.setdefault((start.code, _tail(self.logs / f"start{index:02d}.log")), []).append(index)
        return [
            f"{len(indices)} starts (first: start{indices[0]:02d}.log) exited {code} unsignalled: {line}"
            for (code, line), indices in seen.items()
        ]


def run_case(case: Case, out: Path, kills: int, signal_name: str, seed: int) -> Outcome:
    """Run ``case`` once for reference, then signalled and restarted ``kills`` times, then to the end."""
    base = out / case.name / signal_name
    shutil.rmtree(base, ignore_errors=True)
    ref, work, logs = base / "ref", base / "run", base / "logs"
    reference = start_once(case.argv(ref), logs / "reference.log", _UNLIMITED_S)
    if reference.code != 0:
        raise RuntimeError(f"the reference run of {case.name} failed: {_tail(logs / 'reference.log')}")
    low = _STARTUP_FRACTION * startup_seconds(case.argv(base)[0])
    grace = max(_MIN_GRACE_S, _GRACE_T * reference.seconds)
    rng = random.Random(f"{seed}/{case.name}/{signal_name}")
    starts: list[Start] = []
    high = max(reference.seconds, low)
    while sum(s.signalled for s in starts) < kills and len(starts) < kills * _STARTS_PER_KILL:
        log = logs / f"start{len(starts):02d}.log"
        delay = rng.uniform(low, high)
        starts.append(
            start_once(case.argv(work), log, grace, delay=delay, signum=SIGNALS[signal_name], watch=work)
        )
        if starts[-1].code == 0 and not starts[-1].signalled:
            # Finished: a restart now only checks and exits, far sooner than T; signal within its time.
            high = max(min(high, starts[-1].seconds), low)
    final_limit = _FINAL_LIMIT_T * reference.seconds + grace
    final = start_once(case.argv(work), logs / "final.log", final_limit)
    check = case.check(work, ref) + check_leftovers(work)
    return Outcome(case.name, signal_name, reference.seconds, starts, final, check, logs)


# -- the report ---------------------------------------------------------------------------------------------


def _yes(flag: bool | None) -> str:
    return "n.a." if flag is None else ("yes" if flag else "no")


def _exits(starts: list[Start]) -> str:
    counts = Counter(start.code for start in starts if start.signalled)
    return ", ".join(f"{code}×{n}" for code, n in sorted(counts.items())) or "-"


def table(outcomes: list[Outcome]) -> str:
    """The markdown table of the outcomes, one row per command and signal."""
    lines = [
        "| command | signal | kills delivered (before done) | restarts | completed | lost | duplicated | "
        "corrupted | counters exact | final weights equal | exit codes of signalled starts | max stop s | "
        "reference s | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        c = o.check
        stops = [s.stop_s for s in o.starts if s.stop_s is not None]
        wall = sum(s.seconds for s in o.starts) + o.final.seconds
        lines.append(
            f"| {o.name} | {o.signal_name} | {o.kills} ({o.kills_before_done}) | {len(o.starts)} | "
            f"{_yes(o.completed)} | {c.lost} | {c.duplicated} | {c.corrupted} | {_yes(c.counters_exact)} | "
            f"{_yes(c.weights_equal)} | {_exits(o.starts)} | {max(stops, default=0.0):.1f} | "
            f"{o.reference_s:.1f} | {wall:.0f} |"
        )
    return "\n".join(lines)


def findings(outcomes: list[Outcome]) -> list[str]:
    """One line per problem or notable event, with where its evidence is."""
    lines = []
    for o in outcomes:
        where = f"{o.name} ({o.signal_name})"
        lines += [f"{where}: {note}" for note in o.check.notes]
        lines += [f"{where}: {line}" for line in o.failures()]
        if o.final.code != 0:
            lines.append(f"{where}: the final run exited {o.final.code}: {_tail(o.logs / 'final.log')}")
        hung = sum(s.hung for s in o.starts) + o.final.hung
        orphans = [line for s in (*o.starts, o.final) for line in s.orphans]
        if hung or orphans:
            lines.append(
                f"{where}: {hung} starts hung (killed), {len(orphans)} orphan processes left (killed)"
            )
        lines += [f"{where}: orphan `{line}`" for line in sorted(set(orphans))]
        if o.signal_name != "KILL":
            wrote = sum(s.wrote_after_signal for s in o.starts)
            lines.append(f"{where}: files written after the signal in {wrote} of {o.kills} stops")
            other = [s.code for s in o.starts if s.signalled and s.code != INTERRUPTED_EXIT]
            if other:
                lines.append(f"{where}: signalled starts that did not exit {INTERRUPTED_EXIT}: codes {other}")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=10, help="signals delivered per command")
    parser.add_argument("--seed", type=int, default=0, help="seed of the signal times")
    parser.add_argument("--out", type=Path, default=Path("/tmp/faults"), help="work directory")
    parser.add_argument("--commands", default=",".join(COMMANDS), help="comma-separated subcommands")
    parser.add_argument("--signal", choices=sorted(SIGNALS), default="KILL", help="the signal to deliver")
    args = parser.parse_args(argv)
    names = [name.strip() for name in args.commands.split(",") if name.strip()]
    unknown = sorted(set(names) - set(COMMANDS))
    if unknown:
        parser.error(f"unknown commands {unknown}; choose from {', '.join(COMMANDS)}")
    out = args.out.resolve()
    prepare_inputs(out)
    cases = make_cases(out)
    outcomes = []
    for name in names:
        outcomes.append(run_case(cases[name], out, args.kills, args.signal, args.seed))
        print(f"{name}: done", file=sys.stderr, flush=True)
    details = [asdict(outcome) for outcome in outcomes]
    (out / f"outcomes-{args.signal}.json").write_text(json.dumps(details, indent=1, default=str))
    command = " ".join(sys.argv[1:] if argv is None else argv)
    print(f"Machine: {machine_name()}. `python benchmarks/faults.py {command}`\n")
    print(table(outcomes))
    print("\n" + "\n".join(f"- {line}" for line in findings(outcomes) or ["no problems found"]))


if __name__ == "__main__":
    main()
