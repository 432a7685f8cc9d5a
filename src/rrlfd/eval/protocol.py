"""The evaluation protocol of BC and residual runs: fixed held-out initial states, deterministic policies.

Episode ``e`` is reset with seed ``seed + e`` (5000–5099 by default, the original's held-out set), so every
evaluation of every policy sees the same 100 configurations. Episodes run in worker processes when more than
one core is available; results do not depend on the number of workers.
"""

from __future__ import annotations

import csv
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rrlfd.envs import EpisodeResult, Policy, make_env, run_episode
from rrlfd.envs.rollout import HELD_OUT_EPISODES, HELD_OUT_SEED
from rrlfd.eval.stats import wilson_interval
from rrlfd.runs import write_json

DEFAULT_EVAL_SEED = HELD_OUT_SEED
DEFAULT_EVAL_EPISODES = HELD_OUT_EPISODES

PolicyFactory = Callable[[], Policy]
"""A picklable callable that builds the policy (called once in each worker process)."""


@dataclass(frozen=True)
class EvalConfig:
    """How to evaluate.

    Args:
        episodes: number of episodes (seeds ``seed`` ... ``seed + episodes - 1``).
        seed: the first seed.
        workers: worker processes; 0 picks one per available core (at most one per episode), 1 runs inline.
        video_dir: write MP4s of the first ``num_videos`` episodes here (``None``: no videos).
        num_videos: how many episodes to film.
    """

    episodes: int = DEFAULT_EVAL_EPISODES
    seed: int = DEFAULT_EVAL_SEED
    workers: int = 0
    video_dir: Path | None = None
    num_videos: int = 5

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"`episodes` must be at least 1; got {self.episodes}.")
        if self.workers < 0:
            raise ValueError(f"`workers` must be >= 0 (0 = one per core); got {self.workers}.")
        if self.num_videos < 0:
            raise ValueError(f"`num_videos` must be >= 0; got {self.num_videos}.")


EPISODES_FILE = "episodes.csv"
SUMMARY_FILE = "summary.json"


def read_per_seed_success(eval_dir: Path) -> dict[int, bool]:
    """Seed -> success from an evaluation directory (``EvalResult.save``); {} if it holds none.

    Also reads the per-episode CSV itself, and ``eval_dir.csv`` beside it (residual runs before the
    one-directory layout wrote ``eval/residual_<frames>.csv``).
    """
    eval_dir = Path(eval_dir)
    candidates = (
        [eval_dir / EPISODES_FILE, eval_dir.with_suffix(".csv")] if eval_dir.suffix != ".csv" else [eval_dir]
    )
    path = next((c for c in candidates if c.is_file()), None)
    if path is None:
        return {}
    with path.open(newline="") as f:
        return {int(row["seed"]): row["success"] == "1" for row in csv.DictReader(f)}


def default_eval_dir(run_dir: Path, seed: int, episodes: int) -> Path:
    """Where a run's evaluation on seeds ``seed ... seed + episodes - 1`` is written by default."""
    return Path(run_dir) / "eval" / f"seed{seed}_n{episodes}"


@dataclass
class EvalResult:
    """Outcome of an evaluation.

    Args:
        task: the task.
        episodes: per-episode results, sorted by seed.
        seconds: wall-clock time.
        videos: the MP4 files written.
    """

    task: str
    episodes: list[EpisodeResult]
    seconds: float
    videos: list[Path] = field(default_factory=list)

    @property
    def num_successes(self) -> int:
        """Number of successful episodes."""
        return sum(e.success for e in self.episodes)

    @property
    def success_rate(self) -> float:
        """Fraction of successful episodes."""
        return self.num_successes / len(self.episodes)

    @property
    def ci95(self) -> tuple[float, float]:
        """Wilson 95 % interval of the success rate."""
        return wilson_interval(self.num_successes, len(self.episodes))

    @property
    def mean_success_length(self) -> float | None:
        """Mean length of the successful episodes (``None`` if there were none)."""
        lengths = [e.length for e in self.episodes if e.success]
        return float(np.mean(lengths)) if lengths else None

    def summary(self) -> dict[str, Any]:
        """The key figures, as printed in the JSON line."""
        total_steps = sum(e.length for e in self.episodes)
        return {
            "task": self.task,
            "episodes": len(self.episodes),
            "success_rate": self.success_rate,
            "ci95": list(self.ci95),
            "mean_success_length": self.mean_success_length,
            "mean_length": float(np.mean([e.length for e in self.episodes])),
            "seconds": round(self.seconds, 2),
            "steps_per_s": round(total_steps / self.seconds, 1) if self.seconds > 0 else None,
        }

    def save(self, out_dir: Path) -> dict[str, Any]:
        """Write ``episodes.csv`` and ``summary.json`` into ``out_dir``; returns the summary written.

        The one layout of every evaluation: ``rrlfd eval``, the quickstart and the residual trainer's
        periodic evaluations all write it (``read_per_seed_success`` reads it back).
        """
        out_dir = Path(out_dir)
        episodes_csv = self.write_csv(out_dir / EPISODES_FILE)
        summary = {
            **self.summary(),
            "episodes_csv": str(episodes_csv),
            "videos": [str(v) for v in self.videos],
            "per_seed_success": {str(e.seed): e.success for e in self.episodes},
        }
        write_json(out_dir / SUMMARY_FILE, summary)
        return summary

    def write_csv(self, path: Path) -> Path:
        """Write one row per episode (seed, success, length, return, seconds, failure)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["seed", "success", "length", "return", "seconds", "terminated", "failure"])
            for e in self.episodes:
                failure = e.info.get("failure", "")
                row = [e.seed, int(e.success), e.length, f"{e.total_reward:.6g}", f"{e.seconds:.3f}"]
                writer.writerow([*row, int(e.terminated), failure])
        return path


@dataclass(frozen=True)
class _WorkerSpec:
    task: str
    env_kwargs: dict[str, Any]
    policy_factory: PolicyFactory
    video_dir: Path | None
    video_seeds: frozenset[int]


_worker: dict[str, Any] = {}


def _init_worker(spec: _WorkerSpec, single_thread: bool) -> None:
    if single_thread:
        import torch

        torch.set_num_threads(1)
    env_kwargs = dict(spec.env_kwargs)
    if spec.video_seeds:
        env_kwargs.setdefault("render_mode", "rgb_array")
    _worker["env"] = make_env(spec.task, **env_kwargs)
    _worker["policy"] = spec.policy_factory()
    _worker["spec"] = spec


def _run_seed(seed: int) -> tuple[EpisodeResult, Path | None]:
    spec: _WorkerSpec = _worker["spec"]
    film = seed in spec.video_seeds
    result = run_episode(_worker["env"], _worker["policy"], seed, record_frames=film)
    video = None
    if film and spec.video_dir is not None:
        from rrlfd.eval.video import write_video

        tag = "success" if result.success else "failure"
        video = write_video(spec.video_dir / f"seed{seed}_{tag}.mp4", result.frames)
    result.frames = []  # do not ship frames back through the pipe
    return result, video


def _close_worker() -> None:
    env = _worker.pop("env", None)
    if env is not None:
        env.close()


def _num_workers(requested: int, episodes: int) -> int:
    if requested > 0:
        return min(requested, episodes)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, episodes))


def iter_episodes(
    task: str,
    env_kwargs: dict[str, Any],
    policy_factory: PolicyFactory,
    cfg: EvalConfig,
) -> Iterator[tuple[EpisodeResult, Path | None]]:
    """Run the evaluation episodes and yield ``(result, video_path)`` as they finish (in any order)."""
    seeds = [cfg.seed + e for e in range(cfg.episodes)]
    video_seeds = frozenset(seeds[: cfg.num_videos]) if cfg.video_dir is not None else frozenset()
    spec = _WorkerSpec(task, dict(env_kwargs), policy_factory, cfg.video_dir, video_seeds)
    workers = _num_workers(cfg.workers, cfg.episodes)
    if workers == 1:
        _init_worker(spec, single_thread=False)
        try:
            for seed in seeds:
                yield _run_seed(seed)
        finally:
            _close_worker()
        return
    # spawn, not fork: the parent may hold torch/OpenMP threads and a simulator connection.
    ctx = mp.get_context("spawn")
    env_vars = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    saved = {k: os.environ.get(k) for k in env_vars}
    os.environ.update(env_vars)  # inherited by the spawned workers only for the duration of the start
    try:
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=(spec, True))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    with pool:
        yield from pool.imap_unordered(_run_seed, seeds)
        pool.close()
        pool.join()


def evaluate_policy(
    task: str,
    env_kwargs: dict[str, Any],
    policy_factory: PolicyFactory,
    cfg: EvalConfig,
    progress: Callable[[EpisodeResult], None] | None = None,
) -> EvalResult:
    """Evaluate a policy on the fixed held-out initial states.

    Args:
        task: the task name.
        env_kwargs: passed to ``make_env`` (image size, frame stacking, ... as the policy was trained with).
        policy_factory: builds the (deterministic) policy; must be picklable when ``workers`` > 1.
        cfg: seeds, number of episodes, workers, videos.
        progress: called after each finished episode (for a progress bar).

    Returns:
        The results, sorted by seed.
    """
    start = time.perf_counter()
    results, videos = [], []
    for result, video in iter_episodes(task, env_kwargs, policy_factory, cfg):
        results.append(result)
        if video is not None:
            videos.append(video)
        if progress is not None:
            progress(result)
    results.sort(key=lambda r: r.seed)
    return EvalResult(task=task, episodes=results, seconds=time.perf_counter() - start, videos=sorted(videos))


def evaluate_to_dir(
    task: str, env_kwargs: dict[str, Any], cfg: EvalConfig, policy_factory: PolicyFactory, out_dir: Path
) -> dict[str, Any]:
    """Evaluate a policy and save the result into ``out_dir``; returns the saved summary.

    Bound to a task and its settings with ``functools.partial``, it is the evaluation callable the trainers
    take (``rrlfd.rl.residual.Evaluator``).
    """
    return evaluate_policy(task, env_kwargs, policy_factory, cfg).save(out_dir)
