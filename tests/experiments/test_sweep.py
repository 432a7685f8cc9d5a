"""The sweep runner: spec checks, the plan of cells, and real tiny sweeps (interrupted, failing, on Ray)."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rrlfd import runs
from rrlfd.cli import main
from rrlfd.errors import ConfigError, DataError
from rrlfd.experiments.archive import CELL_FILE
from rrlfd.experiments.cells import flag_args, plan_cells, plan_union, spec_rows
from rrlfd.experiments.spec import SweepSpec, select
from rrlfd.experiments.sweep import (
    TAKEN_FROM,
    Outcome,
    SweepState,
    _canonical_table,
    _check_archived_bases,
    _schedule,
    left_elsewhere,
    reuse_plan,
    run_sweep,
)
from rrlfd.experiments.sweep_status import sweep_status
from rrlfd.experiments.table import RESULTS_FILE, ResultRow, read_rows, write_rows

TINY = Path(__file__).resolve().parents[2] / "sweeps" / "tiny.yaml"


def _spec(**changes):
    data = yaml.safe_load(TINY.read_text())
    data.update(changes)
    return SweepSpec.from_dict(data)


def test_flag_args_spell_flags_as_tyro_reads_them():
    assert flag_args({"c": 0.1, "residual.eval-frames": [10, 20], "residual.base-features": False}) == [
        "--c", "0.1", "--residual.eval-frames", "10", "20", "--residual.no-base-features",
    ]  # fmt: skip
    assert flag_args({"progress": True, "bc.bf16": False}) == ["--progress", "--bc.no-bf16"]


def test_a_tasks_null_removes_a_common_flag_and_its_values_replace_the_others():
    spec = _spec(tasks=["pick", "door"], per_task={"door": {"collect": {"camera": None, "image-size": 84}}})
    common = {"episodes": 2, "image-size": 32, "viewpoints": 2}
    assert spec.collect_flags("pick") == {**common, "camera": "workspace"}
    assert spec.collect_flags("door") == {"episodes": 2, "image-size": 84, "viewpoints": 2}
    assert spec.bc_flags("door")["bc.image-size"] == 84


def test_only_keeps_the_named_tasks_and_seeds_in_the_specs_order_and_refuses_others():
    spec = _spec(tasks=["pick", "door"], per_task={"door": {"collect": {"camera": None}}})
    door = spec.only(("door",))
    assert door.tasks == ("door",) and set(door.per_task) == {"door"}
    assert {cell.task for cell in plan_cells(door, Path("out"))} == {"door"}
    assert spec.only(("door", "pick")).tasks == ("pick", "door") and spec.only(()).tasks == spec.tasks
    with pytest.raises(ConfigError, match="has no task 'push'; its tasks are: pick, door"):
        spec.only(("push",))
    seed1 = spec.only(seeds=(1,))
    assert seed1.seeds == (1,) and {cell.seed for cell in plan_cells(seed1, Path("out"))} <= {1, None}
    with pytest.raises(ConfigError, match="has no seed 7; its seeds are: 0, 1"):
        spec.only(seeds=(7,))


def test_only_keeps_the_named_methods_and_caps_their_budgets_in_the_cells_commands():
    two = {
        "residual": {"method": "residual", "budgets": [100, 200]},
        "td3": {"method": "residual", "budgets": [200]},
    }
    spec = _spec(seeds=[0], methods=two)
    td3 = spec.only(methods=("td3",))
    assert [m.name for m in td3.methods] == ["td3"]
    assert {cell.method for cell in plan_cells(td3, Path("out"))} == {"data", "bc", "td3"}
    bases = spec.only(methods=("bc",))  # the bases alone, e.g. built with other slots than the methods
    assert bases.methods == () and {cell.method for cell in plan_cells(bases, Path("out"))} == {"data", "bc"}
    capped = spec.only(methods=("residual",), max_frames=150)
    assert [m.budgets for m in capped.methods] == [(100,)]
    (train,) = next(cell for cell in plan_cells(capped, Path("out")) if cell.kind == "rl").commands
    frames, points = train.index("--frames"), train.index("--residual.eval-frames")
    assert train[frames + 1] == "100" and train[points + 1 : points + 3] == (
        "100",
        "--residual.no-eval-at-start",
    )
    with pytest.raises(ConfigError, match=r"--max-frames 150 is below every budget of 'td3' \(200\)"):
        spec.only(max_frames=150)
    with pytest.raises(ConfigError, match="has no method 'sac'; its methods are: bc, residual, td3"):
        spec.only(methods=("sac",))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"tasks": []}, "`tasks` must be a non-empty list"),
        ({"tasks": ["pick", "nope"]}, "unknown task 'nope'"),
        ({"seeds": [0, 0]}, "lists a value twice"),
        ({"colect": {}}, "unknown keys ['colect']"),
        ({"methods": {"bc": {"budgets": [1]}}}, "`bc` always runs"),
        ({"methods": {"r": {"method": "residual", "budgets": []}}}, "`budgets` must be a list"),
        ({"methods": {"r": {"method": "residual", "budgets": [5], "grid": {"c": []}}}}, "non-empty list"),
        ({"per_task": {"door": {"data": "x.h5"}}}, "not in `tasks`"),
    ],
)
def test_spec_errors_name_the_key(changes, message):
    with pytest.raises(ConfigError, match="^<spec>: .*" + message.replace("[", r"\[").replace("]", r"\]")):
        _spec(**changes)


def test_plan_is_the_grid_with_each_cell_after_what_it_needs(tmp_path):
    spec = _spec(
        methods={
            "residual": {"method": "residual", "preset": "tiny", "budgets": [200, 100]},
            "grid": {
                "method": "residual",
                "budgets": [50],
                "grid": {"c": [0.1, 1], "dmpo.policy-init-std": [0.01, 0.1, 1]},
            },
        },
        per_task={"push": {"data": str(tmp_path / "push.h5"), "bc": {"bc.epochs": 2}}},
    )  # fmt: skip
    cells = plan_cells(spec, tmp_path)
    # 1 dataset (push brings its own), 2 x 2 BC bases, 2 x 2 x (1 + 2 x 3) RL runs.
    assert [c.kind for c in cells].count("data") == 1
    assert [c.kind for c in cells].count("bc") == 4
    assert [c.kind for c in cells].count("rl") == 28
    position = {c.id: i for i, c in enumerate(cells)}
    assert all(position[need] < position[c.id] for c in cells for need in c.needs)
    grid = [c for c in cells if c.method == "grid" and c.task == "pick" and c.seed == 1]
    assert [json.loads(c.options) for c in grid][:2] == [
        {"c": 0.1, "dmpo.policy-init-std": 0.01}, {"c": 0.1, "dmpo.policy-init-std": 0.1},
    ]  # fmt: skip
    assert grid[1].id == "cells/pick/grid/c=0.1,dmpo.policy-init-std=0.1/seed1"
    command = " ".join(grid[1].commands[0])
    assert f"--base bc:{tmp_path}/cells/pick/bc/default/seed1/run" in command
    assert "--c 0.1 --dmpo.policy-init-std 0.1" in command and "--frames 50" in command
    residual = next(c for c in cells if c.method == "residual")
    assert residual.budgets == (100, 200) and "--residual.eval-frames 100 200" in " ".join(
        residual.commands[0]
    )
    push_bc = next(c for c in cells if c.kind == "bc" and c.task == "push")
    assert push_bc.needs == () and f"--data {tmp_path}/push.h5" in " ".join(push_bc.commands[0])
    assert "--bc.epochs 2" in " ".join(push_bc.commands[0])
    with pytest.raises(ConfigError, match="unknown method 'rl'"):
        plan_cells(
            dataclasses.replace(spec, methods=(dataclasses.replace(spec.methods[0], method="rl"),)), tmp_path
        )


def test_only_some_methods_trains_only_the_bases_they_run_on(tmp_path):
    spec = _spec(
        tasks=["pick"],
        seeds=[0],
        bc_grid={"bc.data.max-episodes": [1, 2]},
        methods={"tuned": {"method": "finetune-frozen", "budgets": [100], "bases": "grid"}},
    )
    grid_bases = ["cells/pick/bc/bc.data.max-episodes=1/seed0", "cells/pick/bc/bc.data.max-episodes=2/seed0"]
    tuned = [c.id for c in plan_cells(spec.only(methods=("tuned",)), tmp_path) if c.kind == "bc"]
    assert tuned == grid_bases  # not the default base, which no method of the selection needs
    every = [c.id for c in plan_cells(spec.only(methods=("tuned", "bc")), tmp_path) if c.kind == "bc"]
    assert (
        every
        == ["cells/pick/bc/default/seed0", *grid_bases]
        == [c.id for c in plan_cells(spec, tmp_path) if c.kind == "bc"]
    )


def test_a_bc_grid_adds_bases_on_the_same_demos_and_bases_all_runs_a_method_on_each(tmp_path):
    spec = _spec(
        tasks=["pick"],
        seeds=[0],
        bc_grid={"bc.data.max-episodes": [1, 2]},
        methods={
            "residual": {"method": "residual", "budgets": [100], "bases": "all", "grid": {"c": [0.1]}},
            "scratch": {"method": "scratch-state", "budgets": [100]},
            "tuned": {"method": "finetune-frozen", "budgets": [100], "bases": "grid"},
        },
    )
    cells = plan_cells(spec, tmp_path)
    bc = [c for c in cells if c.kind == "bc"]
    assert [c.id for c in bc] == [
        "cells/pick/bc/default/seed0",
        "cells/pick/bc/bc.data.max-episodes=1/seed0",
        "cells/pick/bc/bc.data.max-episodes=2/seed0",
    ]
    assert [json.loads(c.options) for c in bc] == [
        {},
        {"bc.data.max-episodes": 1},
        {"bc.data.max-episodes": 2},
    ]
    assert " ".join(bc[2].commands[0]).endswith("--bc.epochs 1 --bc.image-size 32 --bc.data.max-episodes 2")
    assert len({c.commands[0][2] for c in bc}) == 1  # one dataset
    residual = [c for c in cells if c.method == "residual"]
    assert [(json.loads(c.options), c.needs) for c in residual] == [
        ({"c": 0.1}, (bc[0].id,)),
        ({"bc.data.max-episodes": 1, "c": 0.1}, (bc[1].id,)),
        ({"bc.data.max-episodes": 2, "c": 0.1}, (bc[2].id,)),
    ]
    assert residual[2].id == "cells/pick/residual/bc.data.max-episodes=2,c=0.1/seed0"
    assert f"--base bc:{tmp_path}/{bc[2].run} " in " ".join(residual[2].commands[0])
    assert "--bc.data" not in " ".join(residual[2].commands[0])  # the base's flag is not the method's
    assert [c.needs for c in cells if c.method == "scratch"] == [(bc[0].id,)]  # bases: default
    assert [c.needs for c in cells if c.method == "tuned"] == [(bc[1].id,), (bc[2].id,)]  # the grid's alone
    task_bases = _spec(
        tasks=["pick", "push"],
        seeds=[0],
        per_task={"push": {"bc_grid": {"bc.data.max-episodes": [1]}, "bases": "grid"}},
        methods={"scratch": {"method": "scratch-state", "budgets": [100]}},
    )
    assert [c.needs for c in plan_cells(task_bases, tmp_path) if c.method == "scratch"] == [
        ("cells/pick/bc/default/seed0",),  # the method's own `bases: default`
        ("cells/push/bc/bc.data.max-episodes=1/seed0",),  # the task's `bases: grid`
    ]
    with pytest.raises(ConfigError, match="per_task.push.bases must be `default`, `all` or `grid`"):
        _spec(per_task={"push": {"bases": "none"}})
    with pytest.raises(ConfigError, match="methods.tuned runs on `bases: grid` but push has no bc_grid"):
        _spec(
            per_task={"push": {"bc_grid": None}},
            bc_grid={"bc.data.max-episodes": [1]},
            methods={"tuned": {"method": "finetune-frozen", "budgets": [5], "bases": "grid"}},
        )
    with pytest.raises(ConfigError, match="takes train-bc's `bc.\\*` flags"):
        _spec(bc_grid={"epochs": [1, 2]})
    with pytest.raises(ConfigError, match="per_task.push.bc_grid.epochs: a BC grid takes train-bc's"):
        _spec(per_task={"push": {"bc_grid": {"epochs": [1]}}})


def test_a_tasks_own_bc_grid_replaces_the_common_one_for_it_alone(tmp_path):
    fewer = {"bc_grid": {"bc.data.max-episodes": [5, 10]}}
    spec = _spec(seeds=[0], methods={}, bc_grid={"bc.data.max-episodes": [25]}, per_task={"push": fewer})
    bases = {task: [c.id for c in plan_cells(spec, tmp_path) if c.kind == "bc" and c.task == task]
             for task in ("pick", "push")}  # fmt: skip
    assert bases == {
        "pick": ["cells/pick/bc/default/seed0", "cells/pick/bc/bc.data.max-episodes=25/seed0"],
        "push": [
            "cells/push/bc/default/seed0",
            "cells/push/bc/bc.data.max-episodes=5/seed0",
            "cells/push/bc/bc.data.max-episodes=10/seed0",
        ],
    }
    alone = _spec(seeds=[0], methods={}, per_task={"push": {"bc_grid": None}}, bc_grid={"bc.epochs": [2]})
    assert [c.id for c in plan_cells(alone, tmp_path) if c.kind == "bc" and c.task == "push"] == [
        "cells/push/bc/default/seed0"  # an empty grid of its own: the default base alone
    ]
    with pytest.raises(ConfigError, match="bases must be `default`, `all` or `grid`"):
        _spec(methods={"r": {"method": "residual", "budgets": [5], "bases": "some"}})
    with pytest.raises(ConfigError, match="`bc` always runs; do not list it"):
        _spec(methods={"bc": {"method": "residual", "budgets": [5]}})


def test_ingested_demos_are_one_data_cell_that_every_seed_of_the_task_shares(tmp_path):
    source = tmp_path / "door-v0_demos.pickle"
    ingest = {"ingester": "hand-dapg", "source": str(source), "image-size": 16}
    spec = _spec(tasks=["pick", "door"], demos_per_seed=True, per_task={"door": {"ingest": ingest}})
    cells = plan_cells(spec, tmp_path)
    data = [c for c in cells if c.kind == "data"]
    assert [c.id for c in data] == ["data/pick/seed0", "data/pick/seed1", "data/door"]
    assert data[2].commands == ((
        "ingest", "hand-dapg", str(source), "--task", "door", "--out", f"{tmp_path}/data/door/demos.h5",
        "--resume", "--no-progress", "--image-size", "16",
    ),)  # fmt: skip
    door_bc = [c for c in cells if c.kind == "bc" and c.task == "door"]
    assert [c.needs for c in door_bc] == [("data/door",), ("data/door",)]
    assert "--bc.image-size 16" in " ".join(door_bc[0].commands[0])
    with pytest.raises(ConfigError, match="needs `ingester` \\(hand-dapg or minari\\) and `source`"):
        _spec(tasks=["door"], per_task={"door": {"ingest": {"source": "x.pickle"}}})


def _status(out: Path) -> dict[str, str]:
    found = {}
    for path in out.glob(f"**/{CELL_FILE}"):
        try:
            found[str(path.parent.relative_to(out))] = json.loads(path.read_text())["status"]
        except (json.JSONDecodeError, KeyError):
            pass
    return found


def _without_times(path: Path):
    return [dataclasses.replace(row, wall_s=0.0) for row in read_rows(path)]


@pytest.mark.slow
def test_tiny_sweep_killed_midway_resumes_to_the_uninterrupted_table(tmp_path):
    spec = SweepSpec.from_file(TINY)
    whole = run_sweep(spec, tmp_path / "whole", threads=1, say=lambda line: None)
    assert (whole["cells"], whole["ran"], whole["failed"], whole["skipped"]) == (10, 10, 0, 0)
    rows = read_rows(tmp_path / "whole" / RESULTS_FILE)
    # Per task and seed: the BC evaluation and the residual's at both budgets.
    assert sorted((r.task, r.method, r.seed, r.frames) for r in rows) == sorted(
        (task, method, seed, frames)
        for task in ("pick", "push")
        for seed in (0, 1)
        for method, frames in (("bc", 0), ("residual", 100), ("residual", 200))
    )
    assert all(
        r.episodes == 2 and 0 <= r.ci_low <= r.success <= r.ci_high <= 1 and r.wall_s > 0 for r in rows
    )
    assert all((tmp_path / "whole" / r.run / "config.yaml").is_file() for r in rows)

    out = tmp_path / "killed"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "rrlfd.cli", "sweep", str(TINY), "--out", str(out), "--threads", "1"]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300

    def midway() -> bool:  # 3 cells done and the next one started (between them, nothing is interrupted)
        states = list(_status(out).values())
        return states.count("done") >= 3 and "running" in states

    while not midway() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {
        cell: json.loads((out / cell / CELL_FILE).read_text())
        for cell, s in _status(out).items()
        if s == "done"
    }
    assert 3 <= len(before) < 10
    states = {s["cell"]: s["state"] for s in sweep_status(spec, out)}
    assert {c for c, s in states.items() if s == "done"} == set(before)
    assert set(states.values()) <= {"done", "interrupted", "pending"} and "interrupted" in states.values()

    again = run_sweep(spec, out, threads=1, say=lambda line: None)
    assert again["reused"] == len(before) and again["ran"] == 10 - len(before) and again["failed"] == 0
    for cell, record in before.items():  # the finished cells were not run again
        assert json.loads((out / cell / CELL_FILE).read_text())["finished"] == record["finished"]
    assert _without_times(out / RESULTS_FILE) == _without_times(tmp_path / "whole" / RESULTS_FILE)

    # A third call finds everything done and changes nothing.
    table = read_rows(out / RESULTS_FILE)
    third = run_sweep(spec, out, threads=1, say=lambda line: None)
    assert (third["reused"], third["ran"]) == (10, 0)
    assert read_rows(out / RESULTS_FILE) == table
    status = {s["cell"]: s for s in sweep_status(spec.only(max_frames=100), out)}
    assert status["cells/pick/residual/default/seed0"]["state"] == "changed"  # to run again, to 100 frames
    assert status["cells/pick/residual/default/seed0"]["progress"].startswith("100: ")
    assert status["cells/pick/bc/default/seed0"]["state"] == "done"


def test_an_interrupted_cell_starts_before_new_cells_planned_ahead_of_it(tmp_path):
    cells = plan_cells(SweepSpec.from_file(TINY), tmp_path)
    rl = [cell for cell in cells if cell.kind == "rl"]
    sweep = SweepState(cells, tmp_path, 1, lambda line: None, None)
    sweep.status = {cell.id: "done" for cell in cells if cell.kind != "rl"}
    (tmp_path / rl[-1].id).mkdir(parents=True)
    sweep.start(rl[-1])  # the last sweep died with the last cell running, ...
    now = time.time()
    record = json.loads(sweep.record_path(rl[-1]).read_text())
    sweep.record_path(rl[-1]).write_text(json.dumps({**record, "started_at": now - 600}))
    quiet_log, metrics = tmp_path / rl[-1].id / "log.txt", tmp_path / rl[-1].run / "metrics.csv"
    metrics.parent.mkdir(parents=True)
    for path, written in ((quiet_log, now - 590), (metrics, now - 100)):
        path.write_text("x")
        os.utime(path, (written, written))  # ... its log quiet since the start, its run writing till -100 s
    started = _started_order(sweep)
    assert started == [rl[-1].id] + [cell.id for cell in sorted(rl[:-1], key=lambda cell: cell.seed)]
    assert json.loads(sweep.record_path(rl[-1]).read_text())["seconds"] == pytest.approx(500, abs=2)


def _started_order(sweep):
    """The cells `_schedule` starts, in order, with every start failing (so dependents are skipped)."""
    started: list[str] = []

    class Backend:
        def submit(self, cell, log, threads):
            started.append(cell.id)
            future = cf.Future()
            future.set_result(Outcome(False, 0.0, "not run here"))
            return future

    _schedule(sweep, Backend(), slots=1)
    return started


def _sweep_of(cells, tmp_path, done=()):
    sweep = SweepState(cells, tmp_path, 1, lambda line: None, None)
    sweep.status = dict.fromkeys(done, "done")
    return sweep


def test_cells_start_seed_by_seed_across_tasks_in_the_specs_seed_order(tmp_path):
    cells = plan_cells(_spec(seeds=[1, 0]), tmp_path)  # planned task by task: pick s1, pick s0, push s1, ...
    shared = [cell.id for cell in cells if cell.kind == "data"]
    assert _started_order(_sweep_of(cells, tmp_path / "a", done=shared)) == [
        "cells/pick/bc/default/seed1", "cells/push/bc/default/seed1",
        "cells/pick/bc/default/seed0", "cells/push/bc/default/seed0",
    ]  # fmt: skip
    per_seed = plan_cells(_spec(seeds=[1, 0], demos_per_seed=True), tmp_path)
    assert _started_order(_sweep_of(per_seed, tmp_path / "b")) == [
        "data/pick/seed1",
        "data/push/seed1",
        "data/pick/seed0",
        "data/push/seed0",
    ]


@pytest.mark.slow
def test_a_failing_cell_is_recorded_its_dependents_skipped_and_the_rest_go_on(tmp_path):
    spec = _spec(
        seeds=[0],
        methods={"bad": {"method": "residual", "preset": "tiny", "budgets": [100], "options": {"c": -1}}},
        per_task={"push": {"bc": {"bc.epochs": 0}}},
    )
    lines: list[str] = []
    summary = run_sweep(spec, tmp_path, threads=1, say=lines.append)
    assert (summary["cells"], summary["ran"], summary["failed"], summary["skipped"]) == (6, 5, 2, 1)
    failures = {f["cell"]: f["error"] for f in summary["failures"]}
    assert "`residual_scale` (`--c`) must be > 0" in failures["cells/pick/bad/default/seed0"]
    assert "epochs" in failures["cells/push/bc/default/seed0"]
    assert any("cells/push/bad/default/seed0: skipped" in line for line in lines)
    assert _status(tmp_path)["cells/pick/bc/default/seed0"] == "done"
    assert [(r.task, r.method) for r in read_rows(tmp_path / RESULTS_FILE)] == [("pick", "bc")]
    # The failures are tried again, the finished cells are not.
    again = run_sweep(spec, tmp_path, threads=1, say=lambda line: None)
    assert (again["reused"], again["ran"], again["failed"]) == (3, 2, 2)
    record = json.loads((tmp_path / "cells/pick/bad/default/seed0" / CELL_FILE).read_text())
    assert record["attempts"] == 2 and "--c -1" in record["commands"][0]
    status = {s["cell"]: s for s in sweep_status(spec, tmp_path)}
    assert status["cells/pick/bad/default/seed0"]["state"] == "failed"
    assert "must be > 0" in status["cells/pick/bad/default/seed0"]["error"]


def test_a_second_sweep_into_the_same_directory_is_refused(tmp_path):
    import fcntl

    tmp_path.mkdir(exist_ok=True)
    record = tmp_path / "data/pick" / CELL_FILE
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"status": "running", "seconds": 5.0, "started_at": time.time() - 60}))
    with (tmp_path / ".sweep.lock").open("w") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ConfigError, match="another `rrlfd sweep` is running"):
            run_sweep(_spec(), tmp_path)
        (data, *_) = sweep_status(_spec(), tmp_path)
        assert (data["cell"], data["state"]) == ("data/pick", "running") and 65 <= data["seconds"] < 120
    (data, bc, *_) = sweep_status(_spec(), tmp_path)  # the sweep holding the lock is gone
    assert (data["state"], data["seconds"], bc["state"]) == ("interrupted", 5.0, "pending")


def test_status_expects_each_cell_to_take_as_long_as_the_done_cells_like_it(tmp_path, capsys):
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump({**yaml.safe_load(TINY.read_text()), "seeds": [0, 1, 2]}))
    spec, tmp_path = SweepSpec.from_file(spec_file), tmp_path / "out"
    sweep = SweepState(plan_cells(spec, tmp_path), tmp_path, 1, lambda line: None, None)

    def record(cell_id, **fields):
        cell = next(c for c in sweep.cells if c.id == cell_id)
        sweep.record_path(cell).parent.mkdir(parents=True, exist_ok=True)
        runs.write_json(sweep.record_path(cell), {"commands": sweep.stored_commands(cell), **fields})

    record("data/pick", status="done", seconds=30.0)
    for seed, seconds in ((0, 100.0), (1, 300.0)):
        record(f"cells/pick/residual/default/seed{seed}", status="done", seconds=seconds)
    record("cells/push/residual/default/seed0", status="failed", seconds=50.0, error="x")
    left = {s["cell"]: s["left_s"] for s in sweep_status(spec, tmp_path)}
    assert left["data/pick"] == 0.0 and left["cells/pick/residual/default/seed2"] == 200.0  # the median
    assert left["cells/push/residual/default/seed0"] is None  # no push residual is done: no estimate
    assert left["data/push"] is None and left["cells/pick/bc/default/seed0"] is None
    record("cells/push/residual/default/seed1", status="done", seconds=120.0)
    record("cells/push/residual/default/seed2", status="failed", seconds=500.0, error="x")
    left = {s["cell"]: s["left_s"] for s in sweep_status(spec, tmp_path)}
    assert left["cells/push/residual/default/seed0"] == 70.0  # 120 s less the 50 s its failed attempt took
    assert left["cells/push/residual/default/seed2"] == 0.0  # longer than the one done already
    assert main(["sweep", str(spec_file), "--out", str(tmp_path), "--status", "--slots", "2"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(printed[-1])
    known = 200.0 + 70.0  # pick residual seed 2 (200 left), push seed 0 (70); push seed 2 is past it
    assert any(
        line.startswith("cells/push/residual/default/seed2") and "past estimate" in line for line in printed
    )
    assert summary["left_s"] == known and summary["left_wall_s"] == known / 2
    assert summary["cells_without_estimate"] == sum(v is None for v in left.values())
    assert any(
        line.startswith("cells/pick/residual/default/seed2") and "~3.3 min to go" in line for line in printed
    )


def test_status_estimates_from_an_archive_the_cells_it_holds_from_this_machines_kind(tmp_path):
    spec, out, archive = _spec(seeds=[0, 1]), tmp_path / "out", tmp_path / "archive"
    sweep = SweepState(plan_cells(spec, out), out, 1, lambda line: None, None)
    bc0, bc1 = (next(c for c in sweep.cells if c.id == f"cells/pick/bc/default/seed{s}") for s in (0, 1))
    for cell, seconds, machine in ((bc0, 40.0, sweep.machine), (bc1, 900.0, "Xeon, 2 cores, AMX")):
        (archive / cell.id).mkdir(parents=True)
        runs.write_json(
            archive / cell.id / CELL_FILE, {"status": "done", "seconds": seconds, "machine": machine}
        )
    left = {s["cell"]: s["left_s"] for s in sweep_status(spec, out, archive)}
    assert left[bc0.id] == left[bc1.id] == 40.0  # this machine's archived time; the Xeon's is left out
    assert left["cells/pick/residual/default/seed0"] is None
    assert {s["cell"]: s["left_s"] for s in sweep_status(spec, out)}[bc0.id] is None  # without the archive


def test_status_scales_another_kinds_times_where_none_of_this_kind_predicts_a_cell(tmp_path, capsys):
    spec, out, archive = _spec(), tmp_path / "out", tmp_path / "archive"  # pick and push, seeds 0-1
    sweep = SweepState(plan_cells(spec, out), out, 1, lambda line: None, None)
    xeon = "Xeon, 2 cores, AMX"
    archived = {
        "cells/pick/residual/default/seed0": (sweep.machine, 100.0),
        "cells/pick/residual/default/seed1": (xeon, 200.0),  # cells like it on both kinds: here takes half
        "cells/push/residual/default/seed0": (xeon, 300.0),
        "cells/push/bc/default/seed0": (xeon, 50.0),  # no BC cell like another ran on both: no BC ratio
    }
    for cell_id, (machine, seconds) in archived.items():
        (archive / cell_id).mkdir(parents=True)
        record = {"status": "done", "seconds": seconds, "machine": machine}
        runs.write_json(archive / cell_id / CELL_FILE, record)
    states = {s["cell"]: s for s in sweep_status(spec, out, archive)}
    push = states["cells/push/residual/default/seed1"]
    assert (push["left_s"], push["estimated_from"]) == (150.0, xeon)
    pick = states["cells/pick/residual/default/seed1"]
    assert (pick["left_s"], pick["estimated_from"]) == (100.0, "")  # this kind's own cell like it first
    assert states["cells/push/bc/default/seed1"]["left_s"] is None
    assert main(["sweep", str(TINY), "--out", str(out), "--archive", str(archive), "--status"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert any(line.startswith(push["cell"]) and "~2.5 min to go*" in line for line in printed)
    assert any(line.startswith(f"* from the cells like it on {xeon}") for line in printed)
    assert json.loads(printed[-1])["cells_estimated_elsewhere"] == 2  # push's residual on seeds 0 and 1


def test_status_estimates_a_bc_base_and_its_residual_from_cells_of_their_demo_count(tmp_path):
    def spec_with(bc_grid):
        return _spec(
            tasks=["pick"],
            seeds=[0, 1],
            bc={"preset": "tiny", "bc.epochs": 1, "bc.data.max-episodes": 2},
            bc_grid=bc_grid,
            methods={"residual": {"method": "residual", "budgets": [100], "bases": "all"}},
        )

    def done(spec, out, cell_id, seconds):
        sweep = SweepState(plan_cells(spec, out), out, 1, lambda line: None, None)
        cell = next(c for c in sweep.cells if c.id == cell_id)
        sweep.record_path(cell).parent.mkdir(parents=True, exist_ok=True)
        record = {"commands": sweep.stored_commands(cell), "status": "done", "seconds": seconds}
        runs.write_json(sweep.record_path(cell), record)

    def left(spec, out):
        return {s["cell"]: s["left_s"] for s in sweep_status(spec, out)}

    demos, inputs = spec_with({"bc.data.max-episodes": [1, 4]}), spec_with({"bc.data.inputs": ["none"]})
    for spec, out in ((demos, tmp_path / "demos"), (inputs, tmp_path / "inputs")):
        done(spec, out, "cells/pick/bc/default/seed0", 200.0)  # 2 demos
        done(spec, out, "cells/pick/residual/default/seed0", 500.0)
    same = left(inputs, tmp_path / "inputs")  # the same demos, other inputs: the default base's times
    assert same["cells/pick/bc/bc.data.inputs=none/seed0"] == 200.0
    assert same["cells/pick/residual/bc.data.inputs=none/seed0"] == 500.0
    first = left(demos, tmp_path / "demos")
    assert first["cells/pick/bc/bc.data.max-episodes=1/seed0"] == 100.0  # one count done: in proportion
    assert first["cells/pick/bc/bc.data.max-episodes=4/seed0"] == 400.0
    assert first["cells/pick/residual/bc.data.max-episodes=1/seed0"] == 500.0  # none on 1 demo: any base's
    done(demos, tmp_path / "demos", "cells/pick/bc/bc.data.max-episodes=1/seed0", 150.0)
    done(demos, tmp_path / "demos", "cells/pick/residual/bc.data.max-episodes=1/seed0", 700.0)
    second = left(demos, tmp_path / "demos")
    assert second["cells/pick/bc/bc.data.max-episodes=4/seed0"] == 300.0  # the line through 1 and 2 demos
    assert second["cells/pick/bc/bc.data.max-episodes=1/seed1"] == 150.0  # its own count done: its time
    assert second["cells/pick/residual/bc.data.max-episodes=1/seed1"] == 700.0
    assert second["cells/pick/residual/default/seed1"] == 500.0


@pytest.mark.slow
def test_ray_backend_runs_the_cells_on_a_loopback_cluster(tmp_path):
    ray = pytest.importorskip("ray")
    spec = _spec(tasks=["pick"], seeds=[0], methods={})
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        summary = run_sweep(spec, tmp_path, backend="ray", slots=2, threads=1, say=lambda line: None)
    finally:
        ray.shutdown()
    assert (summary["ran"], summary["failed"], summary["backend"]) == (2, 0, "ray")
    assert [(r.task, r.method, r.seed) for r in read_rows(tmp_path / RESULTS_FILE)] == [("pick", "bc", 0)]


def test_demos_per_seed_give_each_seed_its_dataset_from_its_own_reset_seeds(tmp_path):
    cells = plan_cells(_spec(demos_per_seed=True, methods={}), tmp_path)
    data = [c for c in cells if c.kind == "data" and c.task == "pick"]
    assert [c.id for c in data] == ["data/pick/seed0", "data/pick/seed1"]
    assert "--seed 100000" in " ".join(data[1].commands[0])
    bc = next(c for c in cells if c.id == "cells/pick/bc/default/seed1")
    assert bc.needs == ("data/pick/seed1",) and f"{tmp_path}/data/pick/seed1/demos.h5" in bc.commands[0]


@pytest.mark.parametrize("path", sorted(TINY.parent.glob("*.yaml")), ids=lambda p: p.name)
def test_every_committed_spec_plans(path, tmp_path):
    cells = plan_cells(SweepSpec.from_file(path), tmp_path)
    assert cells and len({c.id for c in cells}) == len(cells)


def test_specs_sharing_a_directory_share_their_bases_and_agree_on_common_cells(tmp_path):
    planned = [
        {c.id: c.commands for c in plan_cells(SweepSpec.from_file(TINY.parent / f"{name}.yaml"), tmp_path)}
        for name in (
            "quickstart", "learners", "paper_grid", "baselines", "ablations",  # runs/pick
            "seven_tasks", "door", "bc_demos", "strengths", "bc_inputs", "learners_push_door",  # runs/seven
            "full_state_residual", "push_levers", "bc_select",
        )
    ]  # fmt: skip
    for first, second in itertools.combinations(planned, 2):
        common = set(first) & set(second)
        bases = [{cell for cell in plan if "/bc/default/" in cell} for plan in (first, second)]
        tasks_and_seeds = [{(c.split("/")[1], c.split("/")[-1]) for c in cells} for cells in bases]
        for task, seed in tasks_and_seeds[0] & tasks_and_seeds[1]:
            assert f"cells/{task}/bc/default/{seed}" in common
        assert all(first[cell] == second[cell] for cell in common)


def test_bowls_extra_seeds_are_the_seven_task_specs_bowl_cells_at_seeds_3_and_4(tmp_path):
    seven = yaml.safe_load((TINY.parent / "seven_tasks.yaml").read_text())
    seven.update(
        name="bowl-seeds", tasks=["bowl"], seeds=[3, 4], per_task={"bowl": seven["per_task"]["bowl"]}
    )
    extra = SweepSpec.from_file(TINY.parent / "bowl_seeds.yaml")
    assert {c.id: c.commands for c in plan_cells(extra, tmp_path)} == {
        c.id: c.commands for c in plan_cells(SweepSpec.from_dict(seven), tmp_path)
    }


def test_several_specs_plan_each_shared_cell_once_and_refuse_a_cell_planned_two_ways(tmp_path):
    first = _spec(name="first", methods={})
    second = _spec(name="second", seeds=[1], bc_grid={"bc.data.max-episodes": [1]})
    cells = plan_union([first, second], tmp_path)
    ids = [cell.id for cell in cells]
    assert len(ids) == len(set(ids)) and set(ids) == {
        cell.id for spec in (first, second) for cell in plan_cells(spec, tmp_path)
    }
    assert ids[: len(plan_cells(first, tmp_path))] == [cell.id for cell in plan_cells(first, tmp_path)]
    for position, cell in enumerate(cells):  # what a cell needs comes before it, whichever spec planned it
        assert set(cell.needs) <= set(ids[:position])
    other = _spec(name="other", bc={"preset": "tiny", "bc.epochs": 2})
    with pytest.raises(ConfigError, match="specs 'first' and 'other' plan cells/pick/bc/default/seed0 with"):
        plan_union([first, other], tmp_path)


def test_select_of_several_specs_keeps_each_ones_share_and_refuses_a_value_none_has():
    pick = _spec(name="pick-only", tasks=["pick"], methods={})
    both = _spec(name="both", seeds=[1])
    assert [spec.name for spec in select([pick, both], tasks=("push",))] == ["both"]
    kept = select([pick, both], tasks=("pick",), seeds=(0, 1))
    assert [(spec.name, spec.tasks, spec.seeds) for spec in kept] == [
        ("pick-only", ("pick",), (0, 1)), ("both", ("pick",), (1,)),
    ]  # fmt: skip
    assert [spec.name for spec in select([pick, both], methods=("residual",))] == ["both"]
    assert [spec.methods for spec in select([pick, both], methods=("bc",))] == [(), ()]
    with pytest.raises(ConfigError, match="none of the specs 'pick-only', 'both' has the task 'door'"):
        select([pick, both], tasks=("door",))
    with pytest.raises(ConfigError, match="has no task 'push'; its tasks are: pick"):
        select([pick], tasks=("push",))  # one spec: as strict as `only`


@pytest.mark.slow
def test_two_specs_sweep_into_one_directory_in_one_call_archiving_each_cell(tmp_path, capsys):
    specs = []
    for name, grid in (("bases", {}), ("fewer", {"bc.data.max-episodes": [1]})):
        data = {**yaml.safe_load(TINY.read_text()), "name": name, "tasks": ["pick"], "seeds": [0]}
        specs.append(tmp_path / f"{name}.yaml")
        specs[-1].write_text(yaml.safe_dump({**data, "methods": {}, "bc_grid": grid}))
    out = tmp_path / "out"
    archive = tmp_path / "archive"
    main(
        [
            "sweep",
            *map(str, specs),
            "--out",
            str(out),
            "--slots",
            "2",
            "--threads",
            "1",
            "--archive",
            str(archive),
        ]
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (summary["spec"], summary["cells"], summary["ran"]) == ("bases + fewer", 3, 3)
    assert summary["failed"] == 0
    runs = {row.run for row in read_rows(out / RESULTS_FILE)}
    assert runs == {"cells/pick/bc/default/seed0/run", "cells/pick/bc/bc.data.max-episodes=1/seed0/run"}
    archived, table = (sorted(read_rows(d / RESULTS_FILE), key=lambda r: r.key) for d in (archive, out))
    assert archived == table  # the archive holds them in the order the cells finished
    assert (archive / "cells/pick/bc/default/seed0" / CELL_FILE).is_file()
    assert not list(archive.rglob("*.safetensors")) and not (archive / "data").exists()
    # One of them alone: all done, and its cells are archived where they were not yet.
    late = tmp_path / "late"
    main(["sweep", str(specs[0]), "--out", str(out), "--threads", "1", "--archive", str(late)])
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (again["reused"], again["ran"]) == (2, 0)
    assert {row.run for row in read_rows(out / RESULTS_FILE)} == runs
    assert [row.run for row in read_rows(late / RESULTS_FILE)] == ["cells/pick/bc/default/seed0/run"]


@pytest.mark.slow
def test_sigterm_stops_the_sweep_and_its_running_command_promptly(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        yaml.safe_dump({**yaml.safe_load(TINY.read_text()), "tasks": ["pick"], "seeds": [0], "methods": {}})
    )
    out = tmp_path / "out"
    command = [sys.executable, "-m", "rrlfd.cli", "sweep", str(spec), "--out", str(out), "--threads", "1"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while _status(out).get("cells/pick/bc/default/seed0") != "running" and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)  # the BC command is importing or training
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    assert "interrupted" in proc.stderr.read()
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(out) not in ps  # no command of the sweep left running
    again = run_sweep(SweepSpec.from_file(spec), out, threads=1, say=lambda line: None)
    assert (again["reused"], again["ran"], again["failed"]) == (1, 1, 0)


def _row(task: str, method: str, seed: int, frames: int, run: str) -> ResultRow:
    return ResultRow(task, method, "{}", seed, frames, 0.5, 0.2, 0.8, 2, 40.0, 1.0, "here", run)


def test_results_of_one_spec_keep_its_rows_where_specs_share_a_directory(tmp_path, capsys):
    ours = [
        _row(task, "bc", seed, 0, f"cells/{task}/bc/default/seed{seed}/run")
        for task in ("pick", "push")
        for seed in (0, 1)
    ] + [
        _row("pick", "residual", 0, frames, "cells/pick/residual/default/seed0/run") for frames in (100, 200)
    ]
    theirs = [_row("pick", "td3-fast", 0, 100, "cells/pick/td3-fast/default/seed0/run")]
    assert spec_rows(SweepSpec.from_file(TINY), tmp_path, [*theirs, *ours]) == ours
    with pytest.raises(DataError, match="has no row of the cells of spec 'tiny'"):
        spec_rows(SweepSpec.from_file(TINY), tmp_path, theirs)
    other = tmp_path / "other.yaml"  # a second spec on the same BC bases, with the other method
    other.write_text(
        TINY.read_text().replace("name: tiny", "name: other").replace("  residual:", "  td3-fast:", 1)
    )
    both = spec_rows([SweepSpec.from_file(TINY), SweepSpec.from_file(other)], tmp_path, [*theirs, *ours])
    assert set(both) == {*theirs, *ours} and len(both) == len(theirs) + len(ours)
    write_rows(tmp_path / RESULTS_FILE, [*ours, *theirs])
    assert main(["results", str(tmp_path), "--spec", str(TINY), "--no-videos", "--reps", "20"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["rows"] == len(ours) and "td3-fast" not in (tmp_path / "results.md").read_text()
    assert (
        main(["results", str(tmp_path), "--spec", str(TINY), str(other), "--no-videos", "--reps", "20"]) == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["rows"] == len(ours) + len(theirs) and "td3-fast" in (tmp_path / "results.md").read_text()
    assert (
        main(["results", str(tmp_path), "--spec", str(TINY), "--seeds", "1", "--no-videos", "--reps", "20"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["rows"] == 2 and set(summary["final"]) == {"pick", "push"}  # the BC rows of seed 1
    assert main(["results", str(tmp_path), "--seeds", "7", "--no-videos"]) == 2
    assert "has no row of seeds [7]; leave out `--seeds`" in capsys.readouterr().err


def test_the_table_drops_rows_of_the_specs_runs_that_are_gone_and_keeps_other_specs_rows(tmp_path):
    kept = _row("pick", "bc", 0, 0, "cells/pick/bc/default/seed0/run")
    gone = _row("push", "bc", 0, 0, "cells/push/bc/default/seed0/run")  # moved away, to be redone
    foreign = _row("pick", "td3-fast", 0, 100, "cells/pick/td3-fast/default/seed0/run")  # another spec's
    (tmp_path / kept.run).mkdir(parents=True)
    write_rows(tmp_path / RESULTS_FILE, [gone, foreign, kept])
    _canonical_table(tmp_path / RESULTS_FILE, [kept], {kept.run, gone.run})
    assert read_rows(tmp_path / RESULTS_FILE) == [kept, foreign]


def test_a_sweep_says_when_its_done_cells_ran_on_another_machine(tmp_path):
    spec = _spec()
    said = []
    sweep = SweepState(plan_cells(spec, tmp_path), tmp_path, 1, said.append, None)
    data, bc = sweep.cells[0], sweep.cells[1]
    for cell, machine in ((data, sweep.machine), (bc, "Xeon, 2 cores, AMX")):
        sweep.record_path(cell).parent.mkdir(parents=True, exist_ok=True)
        record = {"status": "done", "commands": sweep.stored_commands(cell), "machine": machine}
        runs.write_json(sweep.record_path(cell), record)
    assert sweep.other_machines() == []  # nothing counted done yet
    sweep.status = {data.id: "done", bc.id: "done"}
    assert sweep.other_machines() == ["Xeon, 2 cores, AMX"]


def test_a_sweep_refuses_to_rebuild_a_base_the_archive_holds_from_another_machine_with_runs_on_it(tmp_path):
    spec, out, archive = _spec(tasks=["pick"], seeds=[0]), tmp_path / "out", tmp_path / "archive"
    bc, residual = "cells/pick/bc/default/seed0/run", "cells/pick/residual/default/seed0/run"
    xeon = [
        dataclasses.replace(r, machine="Xeon")
        for r in (_row("pick", "bc", 0, 0, bc), _row("pick", "residual", 0, 100, residual))
    ]
    write_rows(archive / RESULTS_FILE, xeon)
    with pytest.raises(ConfigError, match=f"{bc} ran on another machine than .* stand on it \\({residual}, "):
        run_sweep(spec.only(methods=("bc",)), out, archive=archive)  # the base alone: its residual's is gone
    assert not (out / "cells").exists() and not (out / "data").exists()  # nothing ran
    assert main(["sweep", str(TINY), "--out", str(out), "--archive", str(archive), "--tasks", "pick",
                 "--seeds", "0", "--methods", "bc"]) == 2  # fmt: skip
    cells = plan_cells(spec, out)
    _check_archived_bases(SweepState(cells, out, 1, lambda line: None, archive))  # its residual runs too
    write_rows(archive / RESULTS_FILE, xeon[:1])  # nothing archived stands on the Xeon's base
    _check_archived_bases(SweepState(plan_cells(spec.only(methods=("bc",)), out), out, 1, print, archive))


def test_a_seed_whose_bases_ran_on_another_machine_is_left_to_it_with_demos_only_it_needs(tmp_path):
    residual = {"method": "residual", "preset": "tiny", "budgets": [100], "bases": "all"}
    spec = _spec(
        tasks=["pick", "push"], bc_grid={"bc.data.max-episodes": [1]}, methods={"residual": residual}
    )
    cells = plan_cells(spec, tmp_path)
    base, five = "cells/pick/bc/default/seed{}/run", "cells/pick/bc/bc.data.max-episodes=1/seed{}/run"
    xeon = [dataclasses.replace(_row("pick", "bc", 0, 0, base.format(0)), machine="Xeon")]
    seed0 = {c.id for c in cells if c.task == "pick" and c.seed == 0}  # both bases and the runs on them
    assert len(seed0) == 4 and left_elsewhere(cells, xeon, "here", done=()) == dict.fromkeys(seed0, "Xeon")
    both = [*xeon, dataclasses.replace(xeon[0], seed=1, run=base.format(1))]
    pick = {c.id for c in cells if c.task == "pick"}
    assert set(left_elsewhere(cells, both, "here", ())) == pick  # their demos too
    mixed = [*xeon, dataclasses.replace(_row("pick", "bc", 0, 0, five.format(0)), machine="here")]
    left = left_elsewhere(cells, mixed, "here", ())  # a seed with a base here: only the Xeon's base is left
    assert set(left) == {"cells/pick/bc/default/seed0", "cells/pick/residual/default/seed0"}
    assert left_elsewhere(cells, xeon, "here", done={"cells/pick/bc/default/seed0"}) == {}  # a base done here


def _pick_seed0_args(out: Path, archive: Path) -> list[str]:
    """`rrlfd sweep` of the tiny spec's Pick seed 0 into ``out``, archiving into ``archive``."""
    return [
        "sweep",
        str(TINY),
        "--out",
        str(out),
        "--tasks",
        "pick",
        "--seeds",
        "0",
        "--archive",
        str(archive),
    ]


def test_skip_other_machines_runs_none_of_another_machines_cells_and_says_so(tmp_path, capsys):
    spec, out, archive = _spec(tasks=["pick"], seeds=[0]), tmp_path / "out", tmp_path / "archive"
    bc, residual = "cells/pick/bc/default/seed0/run", "cells/pick/residual/default/seed0/run"
    write_rows(archive / RESULTS_FILE, [
        dataclasses.replace(r, machine="Xeon, 2 cores, AMX")
        for r in (_row("pick", "bc", 0, 0, bc), _row("pick", "residual", 0, 100, residual))
    ])  # fmt: skip
    said = []
    summary = run_sweep(
        spec.only(methods=("bc",)), out, archive=archive, skip_other_machines=True, say=said.append
    )
    assert (summary["elsewhere"], summary["ran"], summary["failed"]) == (2, 0, 0)  # the base and its demos
    assert said[0].startswith("2 cells left to Xeon, 2 cores, AMX, where the archive's bases of them ran")
    assert not (out / "cells").exists() and not (out / "data").exists()
    args = _pick_seed0_args(out, archive)
    assert main([*args, "--status", "--skip-other-machines"]) == 0
    printed = capsys.readouterr().out
    assert "cells/pick/residual/default/seed0  elsewhere" in printed and "Xeon, 2 cores, AMX" in printed
    assert json.loads(printed.splitlines()[-1])["elsewhere"] == 3
    assert main([*args, "--dry-run", "--skip-other-machines"]) == 0  # the plan without the Xeon's cells
    printed = capsys.readouterr().out
    assert "cells/pick/" not in printed and "data/pick/seed0" not in printed
    summary = {"spec": "tiny", "cells": 0, "dry_run": True, "elsewhere": 3}
    assert json.loads(printed.splitlines()[-1]) == summary
    assert main([*args, "--dry-run"]) == 0 and "cells/pick/residual/default/seed0" in capsys.readouterr().out
    assert main([*args[:-2], "--skip-other-machines"]) == 2
    assert (
        "`--skip-other-machines` reads the archive's machines: give `--archive DIR` too."
        in capsys.readouterr().err
    )


def test_a_new_directory_takes_this_machines_archived_cells_and_reruns_a_base_only_where_needed(
    tmp_path, capsys
):
    spec, archive, quiet = _spec(tasks=["pick"], seeds=[0]), tmp_path / "archive", lambda line: None
    bc, residual = "cells/pick/bc/default/seed0", "cells/pick/residual/default/seed0"
    first = run_sweep(spec, tmp_path / "first", threads=1, archive=archive, say=quiet)
    assert (first["ran"], first["archived"]) == (3, 0)
    archived_record = (archive / bc / CELL_FILE).read_text()
    # A lost disk: a new directory takes both runs from the archive, and collects no demos for them.
    out, said = tmp_path / "out", []
    states = {s["cell"]: s["state"] for s in sweep_status(spec, out, archive)}
    assert states == {"data/pick": "archived", bc: "archived", residual: "archived"}
    args = _pick_seed0_args(out, archive)
    assert main([*args, "--dry-run"]) == 0  # nothing to run
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary == {"spec": "tiny", "cells": 0, "dry_run": True, "archived": 3}
    second = run_sweep(spec, out, threads=1, archive=archive, say=said.append)
    assert (second["ran"], second["archived"], second["reused"]) == (0, 2, 0)
    assert said[0].startswith(f"2 cells taken from {archive}") and not (out / "data").exists()
    assert _without_times(out / RESULTS_FILE) == _without_times(tmp_path / "first" / RESULTS_FILE)
    assert (archive / bc / CELL_FILE).read_text() == archived_record  # not archived onto itself
    # Another machine's kind, or other commands: not taken.
    other = SweepState(plan_cells(spec, tmp_path / "x"), tmp_path / "x", 1, quiet, archive)
    other.machine = "Xeon, 2 cores, AMX"
    assert reuse_plan(other).take == ()
    longer = _spec(tasks=["pick"], seeds=[0], eval_episodes=3)
    assert (
        reuse_plan(SweepState(plan_cells(longer, tmp_path / "y"), tmp_path / "y", 1, quiet, archive)).take
        == ()
    )
    # The residual to redo (gone here and from the archive): its base runs again for its weights, demos too.
    shutil.rmtree(archive / residual)
    shutil.rmtree(out / residual)
    assert {s["cell"]: s["state"] for s in sweep_status(spec, out, archive)}[bc] == "again"
    third = run_sweep(spec, out, threads=1, archive=archive, say=quiet)
    assert (third["ran"], third["failed"], third["reused"]) == (3, 0, 0)
    assert TAKEN_FROM not in json.loads((out / bc / CELL_FILE).read_text())
    assert _without_times(out / RESULTS_FILE) == _without_times(tmp_path / "first" / RESULTS_FILE)
    # Taken, then asked with other commands (a smaller budget): nothing here resumes it, so it runs from
    # nothing, and its base with it.
    run_sweep(spec, tmp_path / "later", threads=1, archive=archive, say=quiet)
    capped = spec.only(max_frames=100)
    states = {s["cell"]: s["state"] for s in sweep_status(capped, tmp_path / "later", archive)}
    assert (states[bc], states[residual]) == ("again", "again")
    fourth = run_sweep(capped, tmp_path / "later", threads=1, archive=archive, say=quiet)
    assert (fourth["ran"], fourth["failed"], fourth["archived"]) == (3, 0, 0)
