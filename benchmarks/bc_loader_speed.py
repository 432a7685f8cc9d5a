"""Speed of the demonstration data path: HDF5 frame compression, loading into RAM, and the BC DataLoader.

Usage: python benchmarks/bc_loader_speed.py [--steps 200] [--episodes 30] [--batches 30] [--repeats 5]
       [--parts compression loader]

Frames come from the real envs (UR5 Pick depth in PyBullet, Adroit Door RGB in MuJoCo) driven by random
actions for ``--steps`` steps. Prints three markdown tables (the numbers in bc_loader_speed.md come from it):

1. frame compression: stored size and write / read throughput (raw MB/s, best of ``--repeats``; reads come
   from the page cache, so they measure decompression) for none, lzf, gzip 1 and gzip 4 with chunks of 1
   or 16 frames, at 64 / 84 / 240 px depth and 64 / 84 / 128 px RGB;
2. writing (``DatasetWriter`` defaults) and loading into RAM (``make_bc_dataloaders``: read, decompress,
   normalize, targets) a dataset of ``--episodes`` episodes;
3. DataLoader throughput of the training loader alone (batch 64, augmentation on) in samples/s with 0, 1
   and 2 worker processes, at 64 and 84 px, depth and RGB.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import h5py
import numpy as np

from rrlfd.data import BCDataConfig, DatasetWriter, EpisodeData, make_bc_dataloaders
from rrlfd.envs import get_task, make_env

BATCH_SIZE = 64
MEGABYTE = 1e6
# (name, HDF5 filter, level, frames per chunk)
COMPRESSIONS = [
    ("none", None, None, 1),
    ("lzf", "lzf", None, 1),
    ("gzip 1", "gzip", 1, 1),
    ("gzip 4", "gzip", 4, 1),
    ("lzf", "lzf", None, 16),
    ("gzip 1", "gzip", 1, 16),
    ("gzip 4", "gzip", 4, 16),
]
COMPRESSION_CASES = [("pick", 64), ("pick", 84), ("pick", 240), ("door", 64), ("door", 84), ("door", 128)]
LOADER_CASES = [("pick", 64), ("pick", 84), ("door", 64), ("door", 84)]
WORKERS = (0, 1, 2)
WARMUP_BATCHES = 2


def rollout(task: str, image_size: int, steps: int, seed: int = 0) -> EpisodeData:
    """Record one episode of random actions (the env is reset when it ends early)."""
    spec = get_task(task)
    env = make_env(task, image_size=image_size)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    keys = (spec.image_key, *spec.proprio_keys, *spec.full_state_keys)
    record: dict[str, list[np.ndarray]] = {key: [] for key in keys}
    actions, states = [], []
    for _ in range(steps):
        action = env.action_space.sample()
        for key in keys:
            record[key].append(obs[key])
        actions.append(action)
        states.append(env.unwrapped.get_sim_state())
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    frames = np.stack(record.pop(spec.image_key))[:, None]  # [T, 1, S, S(, 3)]
    obs_arrays = {spec.image_key: frames, **{k: np.stack(v).astype(np.float32) for k, v in record.items()}}
    return EpisodeData(
        obs=obs_arrays,
        actions=np.stack(actions).astype(np.float32),
        rewards=np.zeros(steps, np.float32),
        sim_states=np.stack(states).astype(np.float64),
        seed=seed,
        success=False,
    )


def best_time(fn: Callable[[], None], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def compression_rows(
    frames: np.ndarray, folder: Path, repeats: int
) -> list[tuple[str, int, float, float, float]]:
    """(filter, frames per chunk, stored / raw size, write MB/s, read MB/s) for one episode's frames."""
    raw = frames.nbytes / MEGABYTE
    path = folder / "frames.h5"
    rows = []
    for name, compression, level, frames_per_chunk in COMPRESSIONS:
        chunks = (frames_per_chunk, 1, *frames.shape[2:])

        def write(
            compression: str | None = compression, level: int | None = level, chunks: tuple = chunks
        ) -> None:
            with h5py.File(path, "w") as h5:
                h5.create_dataset(
                    "frames", data=frames, chunks=chunks, compression=compression, compression_opts=level
                )

        def read() -> None:
            with h5py.File(path, "r") as h5:
                h5["frames"][()]

        write_s = best_time(write, repeats)
        read_s = best_time(read, repeats)
        with h5py.File(path, "r") as h5:
            stored = h5["frames"].id.get_storage_size() / MEGABYTE
        rows.append((name, frames_per_chunk, stored / raw, raw / write_s, raw / read_s))
    return rows


def write_dataset(path: Path, task: str, episode: EpisodeData, count: int) -> float:
    """Write ``count`` copies of ``episode`` with the default writer; returns seconds per episode."""
    start = time.perf_counter()
    with DatasetWriter(path, task, episode.obs[get_task(task).image_key].shape[2], mode="w") as writer:
        for _ in range(count):
            writer.add_episode(episode)
    return (time.perf_counter() - start) / count


def loader_speed(path: Path, task: str, num_workers: int, batches: int) -> float:
    train, *_ = make_bc_dataloaders(path, task, BCDataConfig(), BATCH_SIZE, num_workers=num_workers, seed=0)

    def batches_forever() -> Iterator[dict]:
        while True:
            yield from train

    stream = batches_forever()
    for _ in range(WARMUP_BATCHES):
        next(stream)
    start = time.perf_counter()
    samples = sum(len(next(stream)["action"]) for _ in range(batches))
    return samples / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="steps per recorded episode")
    parser.add_argument("--episodes", type=int, default=30, help="episodes in the loader's dataset")
    parser.add_argument("--batches", type=int, default=30, help="timed batches per loader measurement")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of each compression timing")
    parser.add_argument(
        "--parts", nargs="+", choices=["compression", "loader"], default=["compression", "loader"]
    )
    args = parser.parse_args()

    cases = (COMPRESSION_CASES if "compression" in args.parts else []) + (
        LOADER_CASES if "loader" in args.parts else []
    )
    episodes = {}
    for task, size in dict.fromkeys(cases):
        start = time.perf_counter()
        episodes[task, size] = rollout(task, size, args.steps)
        print(
            f"recorded {task} {size} px: {args.steps} steps in {time.perf_counter() - start:.1f} s",
            flush=True,
        )

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if "compression" in args.parts:
            print("\n| frames | raw MB/episode | filter | frames/chunk | stored | write MB/s | read MB/s |")
            print("|---|---|---|---|---|---|---|")
            for task, size in COMPRESSION_CASES:
                frames = episodes[task, size].obs[get_task(task).image_key]
                kind = "depth" if task == "pick" else "RGB"
                for name, per_chunk, ratio, write_mb_s, read_mb_s in compression_rows(
                    frames, folder, args.repeats
                ):
                    cells = f"{name} | {per_chunk} | {100 * ratio:.0f} % | {write_mb_s:.0f} | {read_mb_s:.0f}"
                    print(f"| {kind} {size} px | {frames.nbytes / MEGABYTE:.2f} | {cells} |", flush=True)
        if "loader" not in args.parts:
            return

        print(f"\n| dataset ({args.episodes} × {args.steps} steps) | file MB | write s/episode | load s |")
        print("|---|---|---|---|")
        paths = {}
        for task, size in LOADER_CASES:
            path = folder / f"{task}_{size}.h5"
            per_episode = write_dataset(path, task, episodes[task, size], args.episodes)
            start = time.perf_counter()
            make_bc_dataloaders(path, task, BCDataConfig(), BATCH_SIZE)
            load_s = time.perf_counter() - start
            paths[task, size] = path
            size_mb = path.stat().st_size / MEGABYTE
            print(f"| {task} {size} px | {size_mb:.1f} | {per_episode:.3f} | {load_s:.2f} |", flush=True)

        print("\n| loader (batch 64, augmented) | " + " | ".join(f"{w} workers" for w in WORKERS) + " |")
        print("|---|" + "---|" * len(WORKERS))
        for task, size in LOADER_CASES:
            speeds = [loader_speed(paths[task, size], task, w, args.batches) for w in WORKERS]
            kind = "depth ×3" if task == "pick" else "RGB ×3"
            print(f"| {kind}, {size} px | " + " | ".join(f"{s:.0f}" for s in speeds) + " |", flush=True)


if __name__ == "__main__":
    main()
