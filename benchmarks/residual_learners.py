"""The residual learners side by side: the cost of an update, and the table of the training series.

``cost``: milliseconds per learner update at batch 256 on the UR5 residual's shapes (268-d observation = base
action 4 + BC features 256 + robot state 8, 4-d residual) for the learner settings of the residual presets:
DMPO ``fast`` and ``paper`` and TD3 ``fast`` and ``td3``, and what that costs per env frame at each one's
update ratio; ``--bf16`` adds each one with ``use_bf16`` (bfloat16 autocast: for CPUs with AVX512-BF16 or
AMX). All start from the same seed and see the same batch; their timed repeats are interleaved so a
disturbance on a shared machine hits them alike.

``table``: reads the runs ``benchmarks/residual_learners.sh`` wrote (ROOT/<base>/<learner>/) and prints, per
base and learner, the success on the held-out states at each evaluation, the paired test against the base
(frame 0) and against DMPO ``fast`` at the same frames, and the training wall time.

    python benchmarks/residual_learners.py cost [--updates 20] [--repeats 7] [--threads 2] [--bf16]
    python benchmarks/residual_learners.py table ROOT
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from rrlfd.eval.stats import paired_sign_test
from rrlfd.machine import machine_name
from rrlfd.rl.learners import build_learner
from rrlfd.rl.replay import Transition
from rrlfd.rl.residual import RESIDUAL_PRESETS
from rrlfd.rl.td3.config import TD3_PRESETS

LEARNERS = {
    "dmpo fast": RESIDUAL_PRESETS["fast"].dmpo,
    "dmpo paper": RESIDUAL_PRESETS["paper"].dmpo,
    "td3 fast": RESIDUAL_PRESETS["fast"].td3,
    "td3 (2 critics, no LayerNorm)": TD3_PRESETS["td3"],
}
OBS_DIM, ACTION_DIM, BATCH = 268, 4, 256


def _batch() -> Transition:
    gen = torch.Generator().manual_seed(0)
    return Transition(
        o_tm1=torch.randn((BATCH, OBS_DIM), generator=gen),
        a_tm1=torch.randn((BATCH, ACTION_DIM), generator=gen).clamp(-1, 1),
        r_t=(torch.rand((BATCH,), generator=gen) < 0.05).float(),
        discount_t=torch.full((BATCH,), 0.99**5),
        o_t=torch.randn((BATCH, OBS_DIM), generator=gen),
    )


def cost(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    batch = _batch()
    configs = dict(LEARNERS)
    if args.bf16:
        bf16 = {f"{name}, bf16": dataclasses.replace(cfg, use_bf16=True) for name, cfg in LEARNERS.items()}
        configs.update(bf16)
    learners = {}
    for name, cfg in configs.items():
        torch.manual_seed(0)
        learners[name] = build_learner(
            cfg, OBS_DIM, ACTION_DIM, device="cpu", seed=0, action_low=-2, action_high=2
        )
        for _ in range(5):  # warm-up
            learners[name].update(batch)
    times: dict[str, list[float]] = {name: [] for name in learners}
    for repeat in range(args.repeats):
        order = list(learners)[repeat % len(learners) :] + list(learners)[: repeat % len(learners)]
        for name in order:
            start = time.perf_counter()
            for _ in range(args.updates):
                learners[name].update(batch)
            times[name].append((time.perf_counter() - start) / args.updates * 1e3)
    shapes = f"batch {BATCH}, {OBS_DIM}x{ACTION_DIM}, median of {args.repeats}"
    print(f"{machine_name()}, {args.threads} threads, {shapes}")
    print("| learner | ms / update | updates / env frame | ms / env frame |")
    print("|---|---|---|---|")
    for name, cfg in configs.items():
        ms = statistics.median(times[name])
        per_frame = 1.0 / cfg.observations_per_step
        print(f"| {name} | {ms:.1f} | {per_frame:g} | {ms * per_frame:.1f} |")


def _episodes(eval_dir: Path) -> dict[int, bool]:
    """Seed -> success of one evaluation directory's episodes."""
    with (eval_dir / "episodes.csv").open() as f:
        return {int(row["seed"]): row["success"] == "1" for row in csv.DictReader(f)}


def _paired(first: dict[int, bool] | None, second: dict[int, bool]) -> str:
    if first is None:
        return "-"
    result = paired_sign_test(first, second)
    return f"{result.gained} / {result.lost}, p = {result.p_value:.2g}"


def _base_episodes(run: Path) -> dict[int, bool] | None:
    """The base's own episodes on the held-out states: its BC run's evaluation (the quickstart writes it)."""
    base_run = Path(yaml.safe_load((run / "config.yaml").read_text())["base_run"])
    found = sorted((base_run / "eval").glob("seed*_n*"))
    return _episodes(found[0]) if found else None


def table(args: argparse.Namespace) -> None:
    root = Path(args.root)
    print((root / "machine.txt").read_text().strip() if (root / "machine.txt").is_file() else "")
    print("| base | learner | frames | success | vs base: gained / lost | vs dmpo-fast | train min |")
    print("|---|---|---|---|---|---|---|")
    for base_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        runs = {run.name: run for run in sorted(base_dir.iterdir()) if (run / "evaluations.json").is_file()}
        reference = runs.get("dmpo-fast")
        base = _base_episodes(next(iter(runs.values()))) if runs else None  # every run has the same base
        if base is not None:
            print(f"| {base_dir.name} | base | 0 | {np.mean(list(base.values())):.3f} | | | |")
        for name, run in runs.items():
            minutes = _train_minutes(run)
            for record in json.loads((run / "evaluations.json").read_text())["evaluations"]:
                ours = _episodes(run / record["eval_dir"])
                versus = "-"
                theirs = None if reference is None else reference / record["eval_dir"]
                if name != "dmpo-fast" and theirs is not None and theirs.is_dir():
                    versus = _paired(_episodes(theirs), ours)
                print(
                    f"| {base_dir.name} | {name} | {record['frames']} | {record['success_rate']:.3f} "
                    f"| {_paired(base, ours)} | {versus} | {minutes} |"
                )


def _train_minutes(run: Path) -> str:
    summary = run / "summary.json"
    if not summary.is_file():
        return "-"
    s = json.loads(summary.read_text())
    frames, rate = s.get("frames"), s.get("train_frames_per_s")  # the last call's rate, over the whole run
    return f"{frames / rate / 60:.1f}" if frames and rate else "-"


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--updates", type=int, default=20)
    c.add_argument("--repeats", type=int, default=7)
    c.add_argument("--threads", type=int, default=2)
    c.add_argument("--bf16", action="store_true", help="add each learner with bfloat16 autocast")
    t = sub.add_parser("table")
    t.add_argument("root")
    args = parser.parse_args(argv)
    {"cost": cost, "table": table}[args.command](args)


if __name__ == "__main__":
    main(sys.argv[1:])
