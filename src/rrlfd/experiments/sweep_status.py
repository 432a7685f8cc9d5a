"""Where a sweep's cells stand (``rrlfd sweep --status``): their state, results so far and time to go.

Reads the cells' records and run directories; never writes.
"""

from __future__ import annotations

import fcntl
import statistics
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.experiments.archive import CELL_FILE
from rrlfd.experiments.cells import Cell, as_specs, plan_union
from rrlfd.experiments.spec import SweepSpec
from rrlfd.experiments.sweep import LOCK_FILE, SweepState, left_elsewhere, reuse_plan
from rrlfd.experiments.table import RESULTS_FILE, read_rows
from rrlfd.rl.residual.trainer import EVAL_HISTORY_FILE


def _sweep_running(out: Path) -> bool:
    """Whether a sweep holds ``OUT``'s lock now."""
    lock = out / LOCK_FILE
    if not lock.is_file():
        return False
    with lock.open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


def _cell_state(sweep: SweepState, cell: Cell, record: Mapping[str, Any], live: bool) -> str:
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
    return _successes(rows)


def _successes(rows: Sequence[tuple[int, float]]) -> str:
    """Success at each budget: ``10,000: 12.5 %, 25,000: ...`` (a BC row, at no frames: ``27.0 %``)."""
    return ", ".join(f"{frames:,}: {100 * success:.1f} %" if frames else f"{100 * success:.1f} %"
                     for frames, success in rows)  # fmt: skip


def _demos(cell: Cell, cells: Mapping[str, Cell]) -> str | None:
    """The demos a BC cell trains on, as its command gives them (the last `--bc.data.max-episodes`).

    An RL cell's are its base's (``None`` without one).
    """
    if cell.kind == "rl":
        bases = [cells[need] for need in cell.needs if need in cells and cells[need].kind == "bc"]
        return _demos(bases[0], cells) if bases else None
    flags = [arg for command in cell.commands for arg in command]
    at = [i for i, arg in enumerate(flags[:-1]) if arg == "--bc.data.max-episodes"]
    return flags[at[-1] + 1] if cell.kind == "bc" and at else None


def _peer_keys(cell: Cell, cells: Mapping[str, Cell]) -> tuple[tuple[Any, ...], ...]:
    """The cells whose times predict this one's, nearest first: like it at its grid point, then at any.

    Like it: the same kind, task, method, budgets and demos (its own, or for RL its base's: a base from 5
    demos trains far faster than one from 100, and its residual's episodes run longer; BC from images only as
    fast as from images and state). Last, for RL, the same method on a base of any demos (for BC the task's
    other demo counts give ``_scaled_by_demos``).
    """
    method = (cell.kind, cell.task, cell.method, cell.budgets, cell.episodes)
    like = (*method, _demos(cell, cells))
    return ((*like, cell.options), like, method) if cell.kind == "rl" else ((*like, cell.options), like)


def _scaled_by_demos(
    cell: Cell, cells: Mapping[str, Cell], done: Mapping[tuple[Any, ...], list[float]]
) -> float | None:
    """A BC cell's seconds from the same task's bases of other demo counts, where none of its own is done.

    A line through each count's median (training grows with the demos, the evaluation does not), or where
    one count is done, its time in proportion; ``None`` where none is, or the demos are not a count.
    """
    demos = _demos(cell, cells)
    if cell.kind != "bc" or demos is None or not demos.isdigit():
        return None
    task = (cell.kind, cell.task, cell.method, cell.budgets, cell.episodes)
    points = [(int(key[-1]), statistics.median(times)) for key, times in done.items()
              if key[:-1] == task and str(key[-1]).isdigit()]  # fmt: skip
    if len(points) < 2:
        return points[0][1] * int(demos) / points[0][0] if points else None
    counts, seconds = zip(*points, strict=True)
    slope = max(0.0, statistics.linear_regression(counts, seconds).slope)
    intercept = max(0.0, statistics.fmean(seconds) - slope * statistics.fmean(counts))
    return intercept + slope * int(demos)


def archived_seconds(cells: Sequence[Cell], archive: Path | None) -> list[tuple[str, float] | None]:
    """Each cell's machine and time as ``archive`` recorded them (``rrlfd sweep --archive``).

    ``None`` where the archive holds no finished record of it.
    """
    times: list[tuple[str, float] | None] = []
    for cell in cells:
        path = None if archive is None else archive / cell.id / CELL_FILE
        record = runs.read_json(path) if path is not None and path.is_file() else {}
        done = record.get("status") == "done" and "seconds" in record and "machine" in record
        times.append((record["machine"], float(record["seconds"])) if done else None)
    return times


_Times = dict[tuple[Any, ...], list[float]]
"""Done cells' seconds by the keys of ``_peer_keys``."""


def _speed_ratio(here: _Times, there: _Times, kind: str) -> float | None:
    """How long this machine's kind takes against another's for cells of ``kind`` (``None``: unknown).

    The median, over the cells like each other that both have done (the same task, method, budgets, demos
    and options; other seeds), of their times' ratio. An AVX2 CPU trains BC in fp32 and one with native
    bf16 in bf16, so BC and RL cells get a ratio each.
    """
    ratios = [statistics.median(here[key]) / statistics.median(there[key]) for key in there
              if key in here and key[0] == kind and len(key) == _MOST_LIKE]  # fmt: skip
    return statistics.median(ratios) if ratios else None


_MOST_LIKE = 7
"""The length of ``_peer_keys``' first key: kind, task, method, budgets, episodes, demos and options."""


def _from_other_machines(
    cell: Cell, cells: Mapping[str, Cell], here: _Times, elsewhere: Mapping[str, _Times]
) -> tuple[float, str] | None:
    """A cell's seconds from another machine kind's cells like it, times that kind's ``_speed_ratio``.

    For a cell that no cell like it done on this machine's kind predicts: rough (the ratio varies from task
    to task), and marked as such where it is printed.
    """
    for key in _peer_keys(cell, cells):
        for machine, there in elsewhere.items():
            ratio = _speed_ratio(here, there, cell.kind) if key in there else None
            if ratio is not None:
                return statistics.median(there[key]) * ratio, machine
    return None


def _seconds_left(
    cells: Sequence[Cell],
    states: Sequence[dict[str, Any]],
    machine: str,
    archived: Sequence[tuple[str, float] | None] = (),
) -> list[tuple[float | None, str]]:
    """Each cell's expected seconds to go (``None``: no cell like it is done), and whose cells gave it.

    The seconds: 0 when done, else the median time of the done cells like it (``_peer_keys``; a BC base of
    a demo count none has reached: ``_scaled_by_demos``) less its time so far; the cells done here count,
    and where a cell is not, its ``archived`` time from this ``machine``'s kind; where none of those
    predicts it, another kind's, scaled (``_from_other_machines``), whose name is the pair's second (else
    ``""``).
    """
    by_id = {cell.id: cell for cell in cells}
    here: _Times = {}
    elsewhere: dict[str, _Times] = {}
    archived = list(archived) or [None] * len(cells)
    for cell, state, before in zip(cells, states, archived, strict=True):
        ran = (machine, state["seconds"]) if state["state"] == "done" else before
        times = None if ran is None else here if ran[0] == machine else elsewhere.setdefault(ran[0], {})
        for key in _peer_keys(cell, by_id) if ran is not None else ():
            times.setdefault(key, []).append(ran[1])
    left: list[tuple[float | None, str]] = []
    for cell, state in zip(cells, states, strict=True):
        times = next((here[key] for key in _peer_keys(cell, by_id) if key in here), None)
        expected = _scaled_by_demos(cell, by_id, here) if times is None else statistics.median(times)
        scaled = None if expected is not None else _from_other_machines(cell, by_id, here, elsewhere)
        expected, source = scaled if scaled is not None else (expected, "")
        if state["state"] == "done":
            left.append((0.0, ""))
        else:
            left.append((None if expected is None else max(0.0, expected - state["seconds"]), source))
    return left


def sweep_status(
    spec: SweepSpec | Sequence[SweepSpec],
    out: Path,
    archive: Path | None = None,
    skip_other_machines: bool = False,
) -> list[dict[str, Any]]:
    """Every cell of ``spec`` (or specs) in ``out`` as it stands, in the plan's order (reads, never writes).

    Each: ``cell``, ``state`` (``done``, ``changed``: done with other commands, ``running``,
    ``interrupted``: its sweep stopped, ``failed``, ``pending``; with ``skip_other_machines``,
    ``elsewhere``: another machine's, named in ``progress``, ``sweep.left_elsewhere``; with ``archive``,
    ``archived``: to be taken from it, ``again``: taken from it, to run again, ``sweep.reuse_plan``),
    ``seconds`` so far, ``left_s`` (expected seconds to go, from the done cells like it, here or in
    ``archive`` from this machine's kind, else another kind's scaled, named in ``estimated_from``; ``None``
    where none is done), ``attempts``, its results so far
    (``progress``: success at each budget) and its error.
    """
    out = out.resolve()
    sweep = SweepState(plan_union(as_specs(spec), out), out, threads=1, say=lambda line: None, archive=None)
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
    done = {state["cell"] for state in states if state["state"] == "done"}
    left = {}
    if skip_other_machines and archive is not None and (archive / RESULTS_FILE).is_file():
        left = left_elsewhere(sweep.cells, read_rows(archive / RESULTS_FILE), sweep.machine, done)
    cells = sweep.cells
    sweep.cells, sweep.archive = [cell for cell in cells if cell.id not in left], archive
    sweep.status = dict.fromkeys(done, "done")
    plan = reuse_plan(sweep)
    for state in states:  # before the estimates: a cell to run again starts from nothing
        if state["cell"] in plan.again:
            state.update(state="again", seconds=0.0)
    archived = archived_seconds(cells, archive)
    estimates = _seconds_left(cells, states, sweep.machine, archived)
    for state, (seconds, source) in zip(states, estimates, strict=True):
        state["left_s"] = None if seconds is None else round(seconds, 1)
        state["estimated_from"] = source
    for state in states:
        if state["cell"] in left:
            state.update(state="elsewhere", progress=left[state["cell"]], left_s=None, estimated_from="")
        elif state["cell"] in plan.take or state["cell"] in plan.idle:
            record = {} if state["cell"] in plan.idle else runs.read_json(archive / state["cell"] / CELL_FILE)
            rows = [(row["frames"], row["success"]) for row in record.get("rows", [])]
            state.update(state="archived", progress=_successes(rows) or "demos only archived cells need",
                         left_s=0.0)  # fmt: skip
    return states
