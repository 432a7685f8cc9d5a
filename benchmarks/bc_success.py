"""BC success against the number of demos: collect once, train the `cpu` preset on N demos, evaluate.

For each task, collects max(`--demos`) scripted demos (5 random viewpoints each, cached in `--cache`),
then for each N in `--demos` trains BC on the first N episodes and evaluates the best checkpoint on the 100
held-out states (seeds 5000-5099). Prints one JSON line per run and a Markdown table at the end; the results
we measured are in `bc_success.md`.

    python benchmarks/bc_success.py --tasks pick push --demos 10 30 100 --image-size 64 --camera workspace
    python benchmarks/bc_success.py --tasks pick --demos 30 --epochs 12   # fewer epochs for a quick look

Each run trains with one torch thread per process when `--threads 1` (to run two benchmarks side by side on
a 2-core machine). The effect of bf16 on success: the same runs with `--bf16` and without, on hardware that
computes bf16 natively (a GPU with `--device cuda`, or a CPU with AMX / AVX512-BF16):

    python benchmarks/bc_success.py --tasks push --demos 100 --image-size 84 --camera workspace --epochs 12 \
        --device cuda --bf16 --no-bf16

or, on any CPU at about fp32 speed, with bf16's roundings simulated on fp32 kernels (`--bf16-simulated`,
`rrlfd.bc.bf16_simulation`):

    python benchmarks/bc_success.py --tasks pick --demos 100 --image-size 64 --camera workspace --epochs 12 \
        --bf16-simulated --no-bf16
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time
from pathlib import Path

import torch

from rrlfd.bc import BC_PRESETS, train_bc
from rrlfd.bc.policy import load_bc_policy
from rrlfd.data.collect import CollectConfig, collect_demos
from rrlfd.eval.protocol import EvalConfig, evaluate_policy
from rrlfd.policies import read_run_info


def demos_file(cache: Path, task: str, size: int, camera: str, episodes: int) -> Path:
    path = cache / f"{task}_{camera}_{size}px_{episodes}demos.h5"
    if not path.exists():
        cfg = CollectConfig(
            task=task, episodes=episodes, out=path, image_size=size, camera=camera, viewpoints=5, seed=0
        )
        collect_demos(cfg, progress=False)
    return path


def run_one(
    data: Path, out: Path, task: str, demos: int, epochs: int | None, precision: str, device: str,
    eval_cfg: EvalConfig,
) -> dict:  # fmt: skip
    cpu = BC_PRESETS["cpu"]
    cfg = dataclasses.replace(
        cpu,
        data=dataclasses.replace(cpu.data, max_episodes=demos),
        epochs=epochs or cpu.epochs,
        bf16=precision == "bf16",
        bf16_simulated=precision == "bf16_simulated",
    )
    started = time.perf_counter()
    summary = train_bc(cfg, data, out, task=task, preset="cpu", device=device, progress=False)
    train_s = time.perf_counter() - started
    env_kwargs = dict(read_run_info(out).get("env", {}))
    started = time.perf_counter()
    result = evaluate_policy(task, env_kwargs, functools.partial(load_bc_policy, out), eval_cfg)
    result.write_csv(out / "eval_episodes.csv")
    row = {
        "task": task,
        "demos": demos,
        "epochs": cfg.epochs,
        "precision": precision,
        "train_s": round(train_s, 1),
        "best_epoch": summary.get("best_epoch"),
        "best_val_loss": summary.get("best_val_loss"),
        **result.summary(),
        "eval_s": round(time.perf_counter() - started, 1),
    }
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["pick", "push"])
    parser.add_argument("--demos", nargs="+", type=int, default=[10, 30, 100])
    parser.add_argument("--image-size", type=int, default=84)
    parser.add_argument("--camera", default="mime", choices=["mime", "workspace"])
    parser.add_argument("--epochs", type=int, default=None, help="default: the cpu preset's")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--eval-workers", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100, help="held-out episodes per run")
    parser.add_argument("--device", default="cpu", help="where BC trains (acting stays on the CPU)")
    parser.add_argument(
        "--bf16", dest="precisions", action="append_const", const="bf16", help="train under bf16 autocast"
    )
    parser.add_argument(
        "--bf16-simulated",
        dest="precisions",
        action="append_const",
        const="bf16_simulated",
        help="train with bf16's roundings on fp32 kernels (rrlfd.bc.bf16_simulation)",
    )
    parser.add_argument(
        "--no-bf16",
        dest="precisions",
        action="append_const",
        const="fp32",
        help="train in fp32 (with --bf16 or --bf16-simulated: one run of each)",
    )
    parser.add_argument("--cache", type=Path, default=Path("runs/bench_bc_success"))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    args.cache.mkdir(parents=True, exist_ok=True)
    # Neither flag: the cpu preset's choice for this CPU (bf16 only where it is native).
    precisions = args.precisions or ["bf16" if BC_PRESETS["cpu"].bf16 else "fp32"]
    eval_cfg = EvalConfig(episodes=args.eval_episodes, workers=args.eval_workers)
    rows = []
    for task in args.tasks:
        data = demos_file(args.cache, task, args.image_size, args.camera, max(args.demos))
        for n in args.demos:
            name = f"{task}_{args.camera}_{args.image_size}px_n{n}_e{args.epochs or 'cpu'}"
            for precision in precisions:
                out = args.cache / (name + ("" if precision == "fp32" else f"_{precision}"))
                rows.append(run_one(data, out, task, n, args.epochs, precision, args.device, eval_cfg))
    print("\n| task | demos | epochs | precision | train time | success (95 % CI) | mean success length |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        lo, hi = r["ci95"]
        print(
            f"| {r['task']} | {r['demos']} | {r['epochs']} | {r['precision']} | "
            f"{r['train_s'] / 60:.1f} min | "
            f"{100 * r['success_rate']:.0f} % ({100 * lo:.0f}–{100 * hi:.0f} %) | "
            f"{r['mean_success_length']} |"
        )


if __name__ == "__main__":
    main()
