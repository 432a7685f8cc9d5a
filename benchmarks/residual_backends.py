"""Training frames/s of the in-process actor against Ray actors here (same base, frames and learner).

    python benchmarks/residual_backends.py --base RUN_DIR [--frames 4000] [--out /tmp/rrlfd_backends]

Each row is one short `train_residual` run (the `fast` preset, evaluations off but one 1-episode evaluation at
the end); frames/s counts training only. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from rrlfd.experiments.pipeline import train_residual

CONFIGS = [
    ("local, 8 envs (worker processes)", {"num_envs": 8}),
    ("Ray, 2 actors x 4 envs (inline in each actor)", {"backend": "ray", "actors": 2, "num_envs": 4,
                                                       "env_runner": "inline"}),
    ("Ray, 2 actors x 4 envs, learner thread", {"backend": "ray", "actors": 2, "num_envs": 4,
                                                "env_runner": "inline", "learner_thread": True}),
]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True)
    parser.add_argument("--frames", type=int, default=4000)
    parser.add_argument("--out", type=Path, default=Path("/tmp/rrlfd_backends"))
    args = parser.parse_args()
    print("| backend | training frames/s | learner steps | wall s (with start-up) |")
    print("|---|---|---|---|")
    for name, settings in CONFIGS:
        out = args.out / name.split(",")[0].lower().replace(" ", "_") / str(len(name))
        shutil.rmtree(out, ignore_errors=True)
        start = time.perf_counter()
        summary = train_residual(
            args.base, None, out, preset="fast", progress=False, frames=args.frames, eval_at_start=False,
            eval_every=10**9, eval_episodes=1, eval_workers=1, checkpoint_every=10**9, **settings,
        )  # fmt: skip
        wall = time.perf_counter() - start
        print(
            f"| {name} | {summary['train_frames_per_s']} | {summary['learner_steps']} | {wall:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
