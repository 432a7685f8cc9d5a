"""Milliseconds per DMPO learner update at batch 256: variants of the learner measured side by side.

Networks are those of the residual presets (``fast``: policy 3×256, critic 3×256; ``paper``: critic 3×512; 51
atoms, N = 20 sampled actions); shapes are obs / action dims, by default the RRLfD UR5 residual (268-d
observation = base action 4 + BC feature 256 + robot state 8, 4-d residual action). Variants:

* ``baseline``: the learner as committed at ``--baseline-ref`` (its ``rl/dmpo`` modules loaded from git);
* ``eager``: the working tree's learner, float32;
* ``compile``: the same with ``compile=True`` (torch.compile of the target pass and the losses);
* ``bf16``: the same with ``use_bf16=True`` (bfloat16 autocast).

All variants of a shape start from the same weights and seed and see the same batch; their timed repeats are
interleaved (the order rotating) so that a disturbance on a shared machine hits them alike. After the
warm-up the script prints the largest relative difference of any metric from the first variant's. Prints a
markdown table (wall ms, process CPU ms over all threads, minor page faults per update, warm-up seconds).

    python benchmarks/dmpo_update_speed.py [--variants baseline,eager,compile] [--presets fast,paper]
        [--shapes 268x4] [--updates 5] [--repeats 7] [--threads 2] [--baseline-ref HEAD]
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import functools
import importlib
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

from rrlfd.rl.dmpo import DMPOLearner, make_dmpo_networks
from rrlfd.rl.replay import Transition
from rrlfd.rl.residual import RESIDUAL_PRESETS

VARIANTS = ("baseline", "eager", "compile", "bf16")
_REPO = Path(__file__).resolve().parents[1]
_BASELINE_PACKAGE = "_dmpo_baseline"


def make_batch(obs_dim: int, action_dim: int, batch_size: int) -> Transition:
    gen = torch.Generator().manual_seed(0)
    return Transition(
        o_tm1=torch.randn((batch_size, obs_dim), generator=gen),
        a_tm1=torch.randn((batch_size, action_dim), generator=gen),
        r_t=torch.rand((batch_size,), generator=gen),
        discount_t=torch.full((batch_size,), 0.99**5),
        o_t=torch.randn((batch_size, obs_dim), generator=gen),
    )


@functools.cache
def load_baseline(ref: str) -> tuple[ModuleType, ModuleType]:
    """Import ``rl/dmpo``'s config, losses, networks and learner as committed at ``ref``, as a package of
    their own; return its learner and networks modules."""
    folder = Path(tempfile.mkdtemp(prefix="dmpo_baseline_")) / _BASELINE_PACKAGE
    atexit.register(shutil.rmtree, folder.parent, ignore_errors=True)
    folder.mkdir()
    (folder / "__init__.py").write_text("")
    for name in ("config", "losses", "networks", "learner"):
        source = subprocess.run(
            ["git", "show", f"{ref}:src/rrlfd/rl/dmpo/{name}.py"],
            cwd=_REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        (folder / f"{name}.py").write_text(source.replace("rrlfd.rl.dmpo.", f"{_BASELINE_PACKAGE}."))
    sys.path.insert(0, str(folder.parent))
    learner = importlib.import_module(f"{_BASELINE_PACKAGE}.learner")
    return learner, importlib.import_module(f"{_BASELINE_PACKAGE}.networks")


def make_learner(variant: str, preset: str, obs_dim: int, action_dim: int, baseline_ref: str) -> Any:
    cfg = RESIDUAL_PRESETS[preset].dmpo
    torch.manual_seed(0)
    if variant == "baseline":
        learner_module, networks_module = load_baseline(baseline_ref)
        networks = networks_module.make_dmpo_networks(obs_dim, action_dim, cfg)
        return learner_module.DMPOLearner(cfg, networks)
    cfg = dataclasses.replace(cfg, compile=variant == "compile", use_bf16=variant == "bf16")
    return DMPOLearner(cfg, make_dmpo_networks(obs_dim, action_dim, cfg))


def time_repeat(learner: Any, batch: Transition, updates: int) -> tuple[float, float, float]:
    """Wall ms, process CPU ms and minor page faults per update over ``updates`` updates."""
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(updates):
        metrics = learner.update(batch)
    metrics["loss/critic"].item()  # make sure all work is done
    wall = (time.perf_counter() - start) / updates * 1e3
    cpu = (time.process_time() - start_cpu) / updates * 1e3
    return wall, cpu, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / updates


def largest_difference(metrics: dict[str, dict[str, torch.Tensor]], reference: str) -> dict[str, str]:
    """Per variant: the metric with the largest difference |x - ref| / max(|ref|, 1e-3) from the reference
    variant's (values near zero, such as a KL of 1e-8, compared absolutely)."""
    out = {}
    for variant, values in metrics.items():
        diffs = {
            name: abs(values[name].item() - ref.item()) / max(abs(ref.item()), 1e-3)
            for name, ref in metrics[reference].items()
        }
        name = max(diffs, key=diffs.__getitem__)
        out[variant] = f"{diffs[name]:.1e} ({name})"
    return out


def measure_shape(args: argparse.Namespace, preset: str, obs_dim: int, action_dim: int) -> list[str]:
    """Table rows of one preset and shape, the variants' repeats interleaved."""
    batch = make_batch(obs_dim, action_dim, RESIDUAL_PRESETS[preset].dmpo.batch_size)
    learners, warmup, metrics = {}, {}, {}
    for variant in args.variants:
        learners[variant] = make_learner(variant, preset, obs_dim, action_dim, args.baseline_ref)
        start = time.perf_counter()
        for _ in range(3):  # warm-up: allocator, oneDNN kernel selection, compilation
            metrics[variant] = learners[variant].update(batch)
        warmup[variant] = time.perf_counter() - start
    differences = largest_difference(metrics, args.variants[0])
    results: dict[str, list[tuple[float, float, float]]] = {variant: [] for variant in args.variants}
    for repeat in range(args.repeats):
        order = args.variants[repeat % len(args.variants) :] + args.variants[: repeat % len(args.variants)]
        for variant in order:
            results[variant].append(time_repeat(learners[variant], batch, args.updates))
    reference = statistics.median(wall for wall, _, _ in results[args.variants[0]])
    rows = []
    for variant in args.variants:
        walls = [wall for wall, _, _ in results[variant]]
        median = statistics.median(walls)
        cpu = statistics.median(cpu for _, cpu, _ in results[variant])
        faults = statistics.median(faults for _, _, faults in results[variant])
        cells = [
            preset,
            f"{obs_dim} / {action_dim}",
            variant,
            f"**{median:.1f}**",
            ", ".join(f"{wall:.1f}" for wall in walls),
            f"{cpu:.1f}",
            f"{faults:.0f}",
            f"{warmup[variant]:.1f}",
            f"{reference / median:.2f}×",
            differences[variant],
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="baseline,eager", help=f"comma-separated, from {VARIANTS}")
    parser.add_argument("--presets", default="fast,paper", help="residual presets whose DMPO networks to use")
    parser.add_argument("--shapes", default="268x4", help="OBSxACTION dims, e.g. 268x4,300x30")
    parser.add_argument("--updates", type=int, default=5, help="updates per timed repeat")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats per variant (median reported)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="torch intra-op threads")
    parser.add_argument("--baseline-ref", default="HEAD", help="git revision of the `baseline` variant")
    args = parser.parse_args()
    args.variants = args.variants.split(",")
    unknown = set(args.variants) - set(VARIANTS)
    if unknown:
        parser.error(f"unknown variants {sorted(unknown)}; choose from {VARIANTS}")
    return args


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} threads, CPU capability "
        f"{torch.backends.cpu.get_cpu_capability()}, {platform.processor() or platform.machine()}, "
        f"{args.updates} updates × {args.repeats} repeats per variant, load average {_load()}"
    )
    print(
        "| preset | obs / act | variant | wall ms per update (median) | repeats (wall ms) | CPU ms "
        f"({args.threads} threads) | page faults per update | 3 warm-up updates (s) | "
        f"speed-up vs {args.variants[0]} | largest metric difference |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets.split(","):
        for shape in args.shapes.split(","):
            obs_dim, action_dim = (int(x) for x in shape.split("x"))
            for row in measure_shape(args, preset, obs_dim, action_dim):
                print(row, flush=True)
    print(f"load average at the end: {_load()}")


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


if __name__ == "__main__":
    main()
