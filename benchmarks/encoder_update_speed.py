"""Time one DMPO learner step with each trainable encoder of the image baselines (benchmarks/baselines.md).

Pick's shapes: 3 stacked 64 px depth frames beside 8 robot-state columns, 4 action dims, the `fast`
preset's networks; the BC encoder is a fresh half-width ResNet-18 (what `finetune-full` copies from BC, at
the BC policy's 60 px centre crop). Prints one JSON line per (encoder, batch size).

    python benchmarks/encoder_update_speed.py [--threads 2] [--steps 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import torch

from rrlfd.rl.encoders import ObservationNet, PixelLayout, make_encoder
from rrlfd.rl.learners import build_learner
from rrlfd.rl.replay import Transition
from rrlfd.rl.residual.config import RESIDUAL_PRESETS

FRAMES, SIZE, STATE, ACTIONS = 3, 64, 8, 4


def time_update(encoder: str, batch_size: int, steps: int) -> float:
    """Seconds per learner step (after one warm-up step)."""
    margin = 4 if encoder in ("bc", "resnet18_narrow") else 0
    layout = PixelLayout(0, (FRAMES, SIZE, SIZE), "depth", margin)
    bc_encoder = make_encoder("resnet18_narrow", layout) if encoder == "bc" else None
    obs_dim = layout.size + STATE
    net = ObservationNet(layout, obs_dim, make_encoder(encoder, layout, bc_encoder), encoder)
    cfg = dataclasses.replace(RESIDUAL_PRESETS["fast"].dmpo, batch_size=batch_size)
    learner = build_learner(cfg, obs_dim, ACTIONS, device="cpu", seed=0, observation=net)
    pixels = torch.randint(0, 256, (batch_size, layout.size)).float()
    obs = torch.cat([pixels, torch.randn(batch_size, STATE)], 1)
    batch = Transition(obs, torch.randn(batch_size, ACTIONS), torch.rand(batch_size),
                       torch.full((batch_size,), 0.99), obs.clone())  # fmt: skip
    learner.update(batch)
    start = time.perf_counter()
    for _ in range(steps):
        learner.update(batch)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for encoder in ("drq", "bc"):
        for batch_size in (64, 256):
            seconds = time_update(encoder, batch_size, args.steps)
            print(json.dumps({"encoder": encoder, "batch_size": batch_size, "threads": args.threads,
                              "seconds_per_update": round(seconds, 3)}))  # fmt: skip


if __name__ == "__main__":
    main()
