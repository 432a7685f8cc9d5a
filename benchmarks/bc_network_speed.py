"""Throughput of the BC network on CPU: training steps (fwd + loss + bwd + Adam) and batch-1 acting latency.

Usage: python benchmarks/bc_network_speed.py [--steps 5] [--warmup 2] [--budget 20] [--calls 50] [--threads 2]

Prints two markdown tables (the numbers in bc_network_speed.md come from this script):
1. training samples/s at batch 64 for the ResNet (3 = depth x 3 frames, 9 = RGB x 3 frames) at the crops
   60 / 78 / 224 (from 64 / 84 / 240 px images), in fp32 NCHW, fp32 channels_last, bf16 autocast +
   channels_last and bf16's roundings simulated on fp32 kernels + channels_last (`bf16sim_cl`,
   rrlfd.bc.bf16_simulation), plus the HandVil net at 128 px;
2. batch-1 inference latency (eval mode, inference_mode) in fp32 channels_last.
Each cell gives the best and the median of the timed repetitions: on a shared machine the best is the better
estimate of what the hardware does, the median of what a run sees.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from contextlib import nullcontext

import torch

from rrlfd.bc.bf16_simulation import SimulatedBf16
from rrlfd.bc.loss import bc_loss
from rrlfd.bc.network import BCNetwork

BATCH_SIZE = 64
PROPRIO_DIM = 8  # UR5 robot features
ACTION_DIM = 4  # [grip, lin(3)]
ADROIT_PROPRIO_DIM = 30
ADROIT_ACTION_DIM = 28
LEARNING_RATE = 1e-3
ADAM_EPS = 1e-7  # Keras default
MIN_TIMED_STEPS = 2
MODES = ("fp32", "fp32_cl", "bf16_cl", "bf16sim_cl")
# (encoder, in_channels, crop, image size it is cropped from)
CASES = [
    ("resnet18_narrow", 3, 60, 64),
    ("resnet18_narrow", 3, 78, 84),
    ("resnet18_narrow", 3, 224, 240),
    ("resnet18_narrow", 9, 60, 64),
    ("resnet18_narrow", 9, 78, 84),
    ("resnet18_narrow", 9, 224, 240),
    ("handvil", 9, 128, 128),
]


def make_net(encoder: str, in_channels: int, size: int) -> BCNetwork:
    if encoder == "handvil":
        return BCNetwork("handvil", in_channels, ADROIT_PROPRIO_DIM, ADROIT_ACTION_DIM, image_size=size)
    return BCNetwork("resnet18_narrow", in_channels, PROPRIO_DIM, ACTION_DIM, gripper_index=0)


def make_batch(net: BCNetwork, batch_size: int, size: int, channels_last: bool) -> dict[str, torch.Tensor]:
    image = torch.rand(batch_size, net.in_channels, size, size) * 2 - 1
    if channels_last:
        image = image.contiguous(memory_format=torch.channels_last)
    batch = {
        "image": image,
        "proprio": torch.randn(batch_size, net.proprio_dim),
        "target": torch.randn(batch_size, net.num_offsets, net.continuous_dim),
    }
    if net.gripper_index is not None:
        batch["labels"] = torch.randint(0, 2, (batch_size, net.num_offsets))
    return batch


def train_samples_per_s(
    encoder: str, in_channels: int, size: int, mode: str, steps: int, warmup: int, budget_s: float
) -> tuple[float, float]:
    torch.manual_seed(0)
    net = make_net(encoder, in_channels, size).train()
    channels_last = mode.endswith("_cl")
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE, eps=ADAM_EPS)
    batch = make_batch(net, BATCH_SIZE, size, channels_last)
    if mode.startswith("bf16sim"):
        autocast = SimulatedBf16()
    elif mode.startswith("bf16"):
        autocast = torch.autocast("cpu", dtype=torch.bfloat16)
    else:
        autocast = nullcontext()
    times: list[float] = []
    step = 0
    # Stop early once a cell has used its time budget (bf16 at 224 px takes tens of seconds per step on CPUs
    # without native bf16), but always time at least MIN_TIMED_STEPS steps.
    while len(times) < steps and (len(times) < MIN_TIMED_STEPS or sum(times) < budget_s):
        start = time.perf_counter()
        with autocast:
            output = net(batch["image"], batch["proprio"])
            loss, _ = bc_loss(output, batch["target"], batch.get("labels"))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step >= warmup:
            times.append(time.perf_counter() - start)
        step += 1
    return BATCH_SIZE / min(times), BATCH_SIZE / statistics.median(times)


def act_latency_ms(encoder: str, in_channels: int, size: int, calls: int, warmup: int) -> tuple[float, float]:
    torch.manual_seed(0)
    net = make_net(encoder, in_channels, size).eval().to(memory_format=torch.channels_last)
    batch = make_batch(net, 1, size, channels_last=True)
    times = []
    with torch.inference_mode():
        for call in range(warmup + calls):
            start = time.perf_counter()
            net.normalized_action(net(batch["image"], batch["proprio"]))
            if call >= warmup:
                times.append(time.perf_counter() - start)
    return 1000.0 * min(times), 1000.0 * statistics.median(times)


def cpu_description() -> str:
    """Model name and the bf16-related flags of the first CPU (Linux), '?' elsewhere."""
    try:
        lines = open("/proc/cpuinfo").read().splitlines()
    except OSError:
        return "?"
    model = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "?")
    flags = next((ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")), [])
    bf16 = sorted(f for f in flags if "bf16" in f or f.startswith("amx")) or ["no avx512_bf16/amx"]
    return f"{model} ({', '.join(bf16)})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5, help="timed training steps per cell")
    parser.add_argument("--warmup", type=int, default=2, help="untimed training steps first")
    parser.add_argument("--budget", type=float, default=20.0, help="seconds of timed steps per cell at most")
    parser.add_argument("--calls", type=int, default=50, help="timed batch-1 inference calls per case")
    parser.add_argument(
        "--crops", type=int, nargs="*", default=None, help="only these crop sizes (default all)"
    )
    parser.add_argument(
        "--modes", nargs="*", choices=MODES, default=list(MODES), help="training modes to time"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU: {cpu_description()}")
    print(f"load average before: {os.getloadavg()}")

    cases = [case for case in CASES if args.crops is None or case[2] in args.crops]
    print("\nTraining samples/s, best / median of the timed steps (ms per step at best):")
    print(f"\n| encoder | in_ch | image -> crop | batch | {' | '.join(args.modes)} |")
    print("|---|---|---|---|" + "---|" * len(args.modes))
    for encoder, in_channels, crop, image in cases:
        cells = []
        for mode in args.modes:
            best, median = train_samples_per_s(
                encoder, in_channels, crop, mode, args.steps, args.warmup, args.budget
            )
            cells.append(f"{best:.0f} / {median:.0f} ({1000 * BATCH_SIZE / best:.0f} ms)")
        print(
            f"| {encoder} | {in_channels} | {image} -> {crop} | {BATCH_SIZE} | {' | '.join(cells)} |",
            flush=True,
        )

    print("\n| encoder | in_ch | crop | fp32 channels_last, batch 1: ms best / median |")
    print("|---|---|---|---|")
    for encoder, in_channels, crop, _ in cases:
        best, median = act_latency_ms(encoder, in_channels, crop, args.calls, warmup=5)
        print(f"| {encoder} | {in_channels} | {crop} | {best:.2f} / {median:.2f} |", flush=True)
    print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
