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
import functools
import importlib.util
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType

from rrlfd.machine import machine_name


def _load_sibling(name: str) -> ModuleType:
    """A module beside this script, also when the script is loaded by its path (tests/test_faults.py)."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


_checks = _load_sibling("fault_checks")
Check, SWEEP_EPISODES = _checks.Check, _checks.SWEEP_EPISODES
check_dataset, check_run_dir, check_sweep = _checks.check_dataset, _checks.check_run_dir, _checks.check_sweep
check_leftovers = _checks.check_leftovers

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
_RESIDUAL_FRAMES = 400

SWEEP_SPEC = """\
name: faults
tasks: [pick]
seeds: [0]
eval_episodes: 1
collect: {episodes: %d, image-size: 32, viewpoints: 1}
bc: {preset: tiny, bc.epochs: 1}
methods:
  residual:
    method: residual
    preset: tiny
    budgets: [100]
"""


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
    (out / "sweep.yaml").write_text(SWEEP_SPEC % SWEEP_EPISODES)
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
