"""The evaluation protocol of BC and residual runs: fixed held-out initial states, deterministic policies.

Episode ``e`` is reset with seed ``seed + e`` (5000–5099 by default, the original's held-out set), so every
evaluation of every policy sees the same 100 configurations. An episode ends where its success is decided:
UR5 envs end at success by default, and Adroit envs are built with ``end_on_success`` (DAPG's success, once
it holds, holds to the horizon; the original's ``eval_loop.py`` ends the episode there too), so the outcome
is the one of the whole horizon and the length is the step where the task was solved. Episodes run in
worker processes when more than one core is available, each process taking the next unstarted seed when it
has an env free. A process runs its episodes one at a time (``num_envs`` = 1, ``rrlfd.envs.run_episode``)
or as a batch of envs with one batched policy call per step (``rrlfd.eval.batch``). Each episode is a
function of its seed, the policy and ``num_envs``, not of the number of workers; ``num_envs`` matters only
through the float rounding of batched network calls (see ``EvalConfig``).
"""

from __future__ import annotations

import csv
import functools
import multiprocessing as mp
import pickle
import queue
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rrlfd import keys as rk
from rrlfd.envs import EpisodeResult, Policy, make_env, run_episode, stage_names
from rrlfd.envs.registry import get_task
from rrlfd.envs.rollout import HELD_OUT_EPISODES, HELD_OUT_SEED
from rrlfd.envs.vector import single_threaded_children
from rrlfd.eval.batch import PolicyBatch, SeedSource, resolve_num_envs, run_batched_episodes
from rrlfd.eval.stats import wilson_interval
from rrlfd.machine import usable_cores
from rrlfd.runs import write_json

DEFAULT_EVAL_SEED = HELD_OUT_SEED
DEFAULT_EVAL_EPISODES = HELD_OUT_EPISODES

PolicyFactory = Callable[[], Policy]
"""A picklable callable that builds the policy (called once in each worker process, and once per env there
for a policy that is not stateless)."""

_POLL_SECONDS = 10.0
"""How long the parent waits for a worker's next result before checking that the workers are alive."""


@dataclass(frozen=True)
class EvalConfig:
    """How to evaluate.

    Args:
        episodes: number of episodes (seeds ``seed`` ... ``seed + episodes - 1``).
        seed: the first seed.
        workers: worker processes; 0 picks one per available core (at most one per episode), 1 runs inline.
        num_envs: the batch: envs each evaluating process steps together, with one policy call per step
            for all of them; 0 picks ``rrlfd.eval.batch.AUTO_NUM_ENVS`` for a stateless policy
            (``stateless = True``: the BC policy, a residual on a BC base) and 1 for any other (scripted and
            Adroit experts); 1 runs the episodes one at a time; never more than ``episodes``. A process builds
            no more envs than its share of the episodes, but a stateless policy always acts on full batches
            (padded), so the episodes depend on the seeds and the batch, not on ``workers``. A batched network
            call rounds the last bits differently from a batch-1 call (other conv and matrix-multiply
            kernels), and the contact dynamics can grow that into a different trajectory: a batched and a
            one-at-a-time evaluation of a network policy agree in distribution, not always per episode.
        video_dir: write MP4s of the first ``num_videos`` episodes here (``None``: no videos).
        num_videos: how many episodes to film.
    """

    episodes: int = DEFAULT_EVAL_EPISODES
    seed: int = DEFAULT_EVAL_SEED
    workers: int = 0
    num_envs: int = 0
    video_dir: Path | None = None
    num_videos: int = 5

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"`episodes` must be at least 1; got {self.episodes}.")
        if self.workers < 0:
            raise ValueError(f"`workers` must be >= 0 (0 = one per core); got {self.workers}.")
        if self.num_envs < 0:
            raise ValueError(f"`num_envs` must be >= 0 (0 = by the policy); got {self.num_envs}.")
        if self.num_videos < 0:
            raise ValueError(f"`num_videos` must be >= 0; got {self.num_videos}.")


EPISODES_FILE = "episodes.csv"
STAGE_COLUMN = "stage"
SUMMARY_FILE = "summary.json"


def read_episode_rows(eval_dir: Path) -> list[dict[str, str]]:
    """The per-episode rows of an evaluation directory (``EvalResult.save``); [] if it holds none.

    Also reads the per-episode CSV itself, and ``eval_dir.csv`` beside it (residual runs before the
    one-directory layout wrote ``eval/residual_<frames>.csv``).
    """
    eval_dir = Path(eval_dir)
    candidates = (
        [eval_dir / EPISODES_FILE, eval_dir.with_suffix(".csv")] if eval_dir.suffix != ".csv" else [eval_dir]
    )
    path = next((c for c in candidates if c.is_file()), None)
    if path is None:
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def read_per_seed_success(eval_dir: Path) -> dict[int, bool]:
    """Seed -> success from an evaluation directory (``read_episode_rows``); {} if it holds none."""
    return {int(row["seed"]): row["success"] == "1" for row in read_episode_rows(eval_dir)}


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
            **({"stages": self.stage_counts()} if stage_names(self.task) else {}),
        }

    def stage_counts(self) -> dict[str, int]:
        """Stage -> the episodes whose furthest stage it is, in the task's order (``rk.INFO_STAGE``)."""
        reached = [e.info.get(rk.INFO_STAGE) for e in self.episodes]
        return {stage: reached.count(stage) for stage in stage_names(self.task)}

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
        """Write one row per episode (seed, success, length, return, seconds, failure, stage).

        ``stage``: the furthest of the task's stages the episode reached (``rrlfd.keys.INFO_STAGE``; '' for a
        task without stages).
        """
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(
                ["seed", "success", "length", "return", "seconds", "terminated", "failure", STAGE_COLUMN]
            )
            for e in self.episodes:
                failure, stage = e.info.get(rk.INFO_FAILURE, ""), e.info.get(rk.INFO_STAGE, "")
                row = [e.seed, int(e.success), e.length, f"{e.total_reward:.6g}", f"{e.seconds:.3f}"]
                writer.writerow([*row, int(e.terminated), failure, stage])
        return path


@dataclass(frozen=True)
class _WorkerSpec:
    task: str
    env_kwargs: dict[str, Any]
    policy_factory: PolicyFactory
    seeds: tuple[int, ...]
    num_envs: int
    max_envs: int
    video_dir: Path | None
    video_seeds: frozenset[int]


def eval_env_kwargs(task: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env settings an evaluation builds ``task``'s envs with: ``env_kwargs``, Adroit's ending at success.

    An ``end_on_success`` given in ``env_kwargs`` stays (``False``: every episode runs the whole horizon).
    """
    kwargs = dict(env_kwargs)
    if get_task(task).suite == "adroit":
        kwargs.setdefault("end_on_success", True)
    return kwargs


def _finish(result: EpisodeResult, spec: _WorkerSpec) -> tuple[EpisodeResult, Path | None]:
    """Write the episode's video if it was filmed, and drop its frames (not shipped through a pipe)."""
    video = None
    if result.frames and spec.video_dir is not None:
        from rrlfd.eval.video import write_video

        tag = "success" if result.success else "failure"
        video = write_video(spec.video_dir / f"seed{result.seed}_{tag}.mp4", result.frames)
    result.frames = []
    return result, video


def _episodes(spec: _WorkerSpec, next_seed: SeedSource) -> Iterator[tuple[EpisodeResult, Path | None]]:
    """Run this process's episodes, taking seeds from ``next_seed`` until they run out.

    One episode after the other (``run_episode``) when the batch is one env; else a batch of envs, as many as
    the process's share of the episodes needs, acting in batches of the full size (``PolicyBatch``), so that
    the episodes do not depend on the number of workers.
    """
    env_kwargs = dict(spec.env_kwargs)
    if spec.video_seeds:
        env_kwargs.setdefault("render_mode", "rgb_array")
    policy = spec.policy_factory()
    batch_size = resolve_num_envs(spec.num_envs, policy, len(spec.seeds))
    envs = [make_env(spec.task, **env_kwargs) for _ in range(min(batch_size, spec.max_envs))]
    try:
        if batch_size == 1:
            while (seed := next_seed()) is not None:
                film = seed in spec.video_seeds
                yield _finish(run_episode(envs[0], policy, seed, record_frames=film), spec)
            return
        policies = PolicyBatch(policy, spec.policy_factory, len(envs), batch_size)
        for result in run_batched_episodes(envs, policies, next_seed, spec.video_seeds.__contains__):
            yield _finish(result, spec)
    finally:
        for env in envs:
            env.close()


def _shared_seeds(seeds: tuple[int, ...], counter: Any) -> SeedSource:
    """Return a source of the seeds no process has taken yet (``counter``: a shared ``mp.Value``)."""

    def next_seed() -> int | None:
        with counter.get_lock():
            index = counter.value
            counter.value = min(index + 1, len(seeds))
        return seeds[index] if index < len(seeds) else None

    return next_seed


def _worker_main(spec: _WorkerSpec, counter: Any, results: Any) -> None:
    """An evaluating process: run episodes while seeds are left, sending each result to ``results``."""
    import torch

    torch.set_num_threads(1)
    try:
        for item in _episodes(spec, _shared_seeds(spec.seeds, counter)):
            results.put(("episode", item))
        results.put(("done", None))
    except BaseException as error:  # noqa: BLE001 - the parent re-raises it with the worker's traceback
        try:
            pickle.dumps(error)  # the queue would drop an error it cannot pickle
        except Exception:  # noqa: BLE001
            error = RuntimeError(str(error))
        results.put(("error", (error, traceback.format_exc())))


def _run_workers(spec: _WorkerSpec, workers: int) -> Iterator[tuple[EpisodeResult, Path | None]]:
    """Run the episodes in ``workers`` spawned processes and yield them as they finish."""
    # spawn, not fork: the parent may hold torch/OpenMP threads and a simulator connection.
    ctx = mp.get_context("spawn")
    counter, results = ctx.Value("i", 0), ctx.Queue()
    with single_threaded_children():
        args = (spec, counter, results)
        procs = [ctx.Process(target=_worker_main, args=args, daemon=True) for _ in range(workers)]
        for proc in procs:
            proc.start()
    done = 0
    try:
        while done < workers:
            try:
                kind, payload = results.get(timeout=_POLL_SECONDS)
            except queue.Empty:
                exits = [proc.exitcode for proc in procs]
                if all(code is not None for code in exits) or any(code not in (None, 0) for code in exits):
                    raise RuntimeError("an evaluation worker died; see its output above.") from None
                continue
            if kind == "error":
                error, trace = payload
                raise error from RuntimeError(f"in an evaluation worker:\n{trace}")
            if kind == "done":
                done += 1
            else:
                yield payload
    finally:
        for proc in procs:
            if done < workers:  # a worker failed or the caller stopped early: stop the others
                proc.terminate()
            proc.join()


def _num_workers(requested: int, episodes: int) -> int:
    if requested > 0:
        return min(requested, episodes)
    return max(1, min(usable_cores(), episodes))


def iter_episodes(
    task: str,
    env_kwargs: dict[str, Any],
    policy_factory: PolicyFactory,
    cfg: EvalConfig,
) -> Iterator[tuple[EpisodeResult, Path | None]]:
    """Run the evaluation episodes and yield ``(result, video_path)`` as they finish (in any order)."""
    seeds = tuple(cfg.seed + e for e in range(cfg.episodes))
    video_seeds = frozenset(seeds[: cfg.num_videos]) if cfg.video_dir is not None else frozenset()
    workers = _num_workers(cfg.workers, cfg.episodes)
    max_envs = -(-cfg.episodes // workers)  # no process builds more envs than its share of the episodes
    kwargs = eval_env_kwargs(task, env_kwargs)
    spec = _WorkerSpec(
        task, kwargs, policy_factory, seeds, cfg.num_envs, max_envs, cfg.video_dir, video_seeds
    )
    if workers == 1:
        yield from _episodes(spec, functools.partial(next, iter(seeds), None))
    else:
        yield from _run_workers(spec, workers)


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
