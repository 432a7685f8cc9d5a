"""The checks of benchmarks/faults.py: a finished run compared with an uninterrupted reference run.

Each ``check_*`` compares one kind of output (demo episodes, ``metrics.csv`` cells, checkpoints, summaries,
evaluations, a sweep's ``results.csv`` and cells) and returns a :class:`Check` of what was lost, duplicated
or corrupted, whether the counters are exact and whether the weights are equal bit for bit.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from rrlfd.data import EpisodeData, open_dataset
from rrlfd.errors import DataError, RrlfdError
from rrlfd.experiments.table import read_rows

SWEEP_EPISODES = 2
"""Demo episodes of the fault harness's sweep spec (``faults.SWEEP_SPEC``)."""
# Wall-time columns of metrics.csv (BC's throughput and elapsed time, the residual loop's frames per second)
# and of evaluations.json: they differ between any two runs, so they are not compared.
_TIMING_KEYS = frozenset({"charts/samples_per_s", "charts/elapsed_s", "charts/sps", "seconds"})
# Counters logged in metrics.csv beside the summary's: a resume must continue them exactly.
_COUNTER_KEYS = frozenset({"charts/samples", "charts/episodes", "charts/learner_steps"})
_SUMMARY_COUNTERS = ("epochs", "samples", "best_epoch", "frames", "episodes", "learner_steps")
_FINAL_CHECKPOINTS = ("last", "final", "latest")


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
        check += check_dataset(run / demos.relative_to(ref), demos, SWEEP_EPISODES)
    for summary in sorted(ref.glob("cells/**/run/summary.json")):
        check += check_run_dir(run / summary.parent.relative_to(ref), summary.parent)
    return check
