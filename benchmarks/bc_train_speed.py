"""BC training speed of the `cpu` preset on real Pick demos: s per epoch by image size, precision, workers.

Collects `--demos` scripted Pick demos per image size (cached in `--cache`), then runs `train_bc` with the cpu
preset for `--epochs` epochs in each setting and reads the per-epoch figures from the run's metrics.csv.
Epoch 1 includes one-time warm-up (oneDNN kernel selection), so the table reports the later epochs. Settings
that are too slow to run whole epochs (`--cap` batches per epoch) report the training rate and an estimate.

    python benchmarks/bc_train_speed.py                     # 30 demos, 64 and 84 px, 3 epochs per setting
    python benchmarks/bc_train_speed.py --sizes 64 --full   # also one full cpu-preset run at 64 px
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import shutil
import time
import warnings
from pathlib import Path

import torch

from rrlfd.bc import BC_PRESETS, train_bc
from rrlfd.bc.config import cpu_has_native_bf16
from rrlfd.data import open_dataset
from rrlfd.data.collect import CollectConfig, collect_demos

MODES = {"fp32": (False, False), "fp32 + CL": (False, True), "bf16 + CL": (True, True)}


def dataset(cache: Path, size: int, demos: int, viewpoints: int) -> Path:
    path = cache / f"pick_{size}px_{demos}demos_{viewpoints}views.h5"
    if not path.exists():
        start = time.perf_counter()
        cfg = CollectConfig(task="pick", episodes=demos, out=path, image_size=size, viewpoints=viewpoints)
        collect_demos(cfg, progress=False)
        print(f"collected {path.name} in {time.perf_counter() - start:.0f} s", flush=True)
    return path


def measure(data: Path, out: Path, epochs: int, mode: str, workers: int, cap: int | None) -> dict[str, float]:
    bf16, channels_last = MODES[mode]
    cpu = BC_PRESETS["cpu"]
    cfg = dataclasses.replace(
        cpu, epochs=epochs, bf16=bf16, channels_last=channels_last, max_batches_per_epoch=cap
    )
    shutil.rmtree(out, ignore_errors=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the emulated-bf16 warning: measuring it is the point
        summary = train_bc(cfg, data, out, workers=workers, progress=False)
    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    elapsed = [float(r["charts/elapsed_s"]) for r in rows]
    later = [elapsed[e] - elapsed[e - 1] for e in range(2, len(rows))]  # epochs 2..E: train + validation
    sps = sum(float(r["charts/samples_per_s"]) for r in rows[2:]) / (len(rows) - 2)
    return {"epoch_s": sum(later) / len(later), "train_samples_per_s": sps, "samples": summary["samples"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=int, default=30)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 84])
    parser.add_argument("--viewpoints", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--cap", type=int, default=8, help="batches per epoch of the emulated-bf16 setting")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/rrlfd_bench"))
    parser.add_argument("--full", action="store_true", help="also one full cpu-preset run per size")
    args = parser.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    native = cpu_has_native_bf16()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, native bf16: {native}")
    for size in args.sizes:
        data = dataset(args.cache, size, args.demos, args.viewpoints)
        with open_dataset(data) as reader:
            steps = sum(reader.episode_lengths)
        print(f"\n{data.name}: {steps} steps")
        print("| size | precision | workers | s/epoch (train + val) | train samples/s |")
        print("|---|---|---|---|---|")
        for mode in MODES:
            for workers in args.workers:
                cap = args.cap if mode.startswith("bf16") and not native else None
                m = measure(data, args.cache / "run", args.epochs, mode, workers, cap)
                if cap is None:
                    epoch = f"{m['epoch_s']:.1f}"
                else:  # extrapolate the capped epoch to the whole training split
                    full_train = round(steps * 0.9)
                    epoch = f"≈{full_train / m['train_samples_per_s']:.0f} (est., {cap} batches run)"
                print(
                    f"| {size} | {mode} | {workers} | {epoch} | {m['train_samples_per_s']:.0f} |", flush=True
                )
        if args.full:
            out = args.cache / f"full_{size}"
            shutil.rmtree(out, ignore_errors=True)
            start = time.perf_counter()
            summary = train_bc(BC_PRESETS["cpu"], data, out, workers=min(args.workers), progress=False)
            print(f"full cpu preset at {size} px: {time.perf_counter() - start:.0f} s wall, {summary}")


if __name__ == "__main__":
    main()
