"""Record expert demonstrations into an HDF5 dataset (``rrlfd collect``), as the original's ``collect_demos``.

What one attempt records (docs/original.md §1.2, §1.3 and pitfall 7):

* UR5 (scripted expert): the env is built with ``end_on_success=False`` and the episode goes on after success
  until the script is exhausted (the expert's ``finished``; the step on which it finishes is not recorded, as
  the original stops when ``get_action()`` returns None) or the horizon. The episode is kept if
  ``info["success"]`` holds at its last step.
* Adroit (a state-based expert policy, ``--expert``): the episode runs to the time limit and is kept if it
  succeeded by the DAPG rule (``info["success"]`` at the last step: the goal held on more than 25 steps, Pen
  20).
* Each step stores the observation seen before the action, the action, the reward it earned and the simulator
  state at the observation (``get_sim_state`` before ``step``).
* Views: view 0 is the env's default camera (the frame of the observation). UR5 episodes add V - 1 random
  viewpoints (``sample_viewpoints``) drawn once per episode from a generator seeded by the episode seed
  (salted, so that it is independent of the scene's random stream), rendered at every step with
  ``render_views``. Each episode's ``viewpoints`` attribute lists the V camera poses. Adroit records one
  view.

Seeds K, K+1, ... are tried in order until N episodes are kept, failed ones are skipped (and counted), and the
collection gives up after a cap of attempts. With several worker processes (spawn context; each builds its env
and expert once) attempts run ahead in a bounded window, but their results are consumed in seed order, so the
kept episodes are the same for any number of workers; only the main process writes the file, one committed
episode at a time (a crash keeps every episode written so far).

Shapes: T steps, V viewpoints, S image size, D action dims, Z simulator state size.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from rrlfd.data.hdf5 import open_dataset
from rrlfd.data.hdf5_writer import DatasetWriter
from rrlfd.data.recorder import Attempt, EpisodeRecorder
from rrlfd.envs import TaskSpec, get_task
from rrlfd.errors import ConfigError, DataError, RrlfdError

DEFAULT_UR5_VIEWS = 5
"""Views per UR5 demo (the paper records each demo from 5 viewpoints)."""
ATTEMPTS_PER_EPISODE = 10
"""The default cap of attempts is this many per requested episode (plus ``_EXTRA_ATTEMPTS``)."""
SCRIPTED_EXPERT = "scripted"
"""The ``expert`` root attribute of datasets recorded with a UR5 scripted expert."""
_EXTRA_ATTEMPTS = 10
"""Mixed into the episode seed for the viewpoint generator (the env's own stream is seeded by the seed)."""
_WINDOW_PER_WORKER = 2
"""Attempts in flight per worker process."""
_WORKER_EXIT_PRIORITY = 10
"""``multiprocessing`` runs finalizers with a priority at worker exit, before ``atexit`` handlers."""


class CollectionError(RrlfdError):
    """Demo collection could not record the requested number of successful episodes."""


@dataclass(frozen=True)
class CollectOptions:
    """The options of ``collect_demos`` as given, which are the flags of ``rrlfd collect``.

    ``CollectConfig`` checks them; ``None`` takes the default named in each description.

    Args:
        task: Task name (see `rrlfd envs`).
        episodes: Number of successful episodes to record.
        out: The HDF5 dataset to write (an existing file needs `--append`).
        image_size: Camera resolution (default: the env's, UR5 240 and Adroit 128; the dataset's with
            `--append`).
        viewpoints: Camera views per step: view 0 is the default camera, the others random per episode
            (default 5 for UR5; Adroit records 1).
        seed: First reset seed (default 0, or after the dataset's largest seed with `--append`).
        workers: Worker processes rolling out episodes (the kept episodes do not depend on it).
        expert: Expert policy file for Adroit tasks (a DAPG pickle or an rrlfd state policy).
        append: Add the episodes to an existing dataset of the same task, image size, views, expert and
            camera.
        resume: Continue an interrupted collection into the same `--out`: keep its episodes and record from
            after its last seed until it holds `--episodes` (nothing when it does).
        max_attempts: Give up after this many attempts (default: 10 per requested episode, plus 10).
        max_episode_steps: Override the task's horizon while recording (default: the registry's).
        camera: Camera: UR5 `mime` (the paper's) or `workspace` (closer, for low resolutions); Adroit a
            camera name (default: the task's, or the dataset's with `--append`).
    """

    task: str
    episodes: int
    out: Path
    image_size: int | None = None
    viewpoints: int | None = None
    seed: int | None = None
    workers: int = 1
    expert: Path | None = None
    append: bool = False
    resume: bool = False
    max_attempts: int | None = None
    max_episode_steps: int | None = None
    camera: str | None = None


@dataclass(frozen=True)
class CollectConfig(CollectOptions):
    """What ``collect_demos`` records: the options, checked against each other and the task.

    Raises:
        ConfigError: an option is invalid or does not fit the task.
    """

    def __post_init__(self) -> None:
        spec = get_task(self.task)
        for name in ("episodes", "workers"):
            _check_positive(name, getattr(self, name))
        for name in ("image_size", "viewpoints", "max_attempts", "max_episode_steps"):
            if getattr(self, name) is not None:
                _check_positive(name, getattr(self, name))
        if self.seed is not None and (not _is_int(self.seed) or self.seed < 0):
            raise ConfigError(f"`seed` must be a non-negative integer; got {self.seed!r}.")
        if spec.suite == "adroit" and self.viewpoints is not None and self.viewpoints > 1:
            raise ConfigError(
                f"task {spec.name!r} records one camera view per step; got `--viewpoints {self.viewpoints}`, "
                "drop it or pass 1 (multi-view recording is for the UR5 tasks)."
            )
        if spec.suite == "ur5" and self.expert is not None:
            raise ConfigError(f"task {spec.name!r} uses its scripted expert; drop `--expert {self.expert}`.")
        if spec.suite == "adroit" and self.expert is None:
            raise ConfigError(
                f"task {spec.name!r} needs a state-based expert policy; pass `--expert PATH` (for example a "
                f"DAPG `{spec.name}-v0.pickle`, or a state policy trained by rrlfd)."
            )
        if self.max_attempts is not None and self.max_attempts < self.episodes:
            raise ConfigError(
                f"`max_attempts` ({self.max_attempts}) must be at least `episodes` ({self.episodes})."
            )

    @property
    def spec(self) -> TaskSpec:
        """The task's registry entry."""
        return get_task(self.task)

    @property
    def attempt_cap(self) -> int:
        """The number of attempts after which the collection gives up."""
        if self.max_attempts is not None:
            return self.max_attempts
        return ATTEMPTS_PER_EPISODE * self.episodes + _EXTRA_ATTEMPTS

    @property
    def expert_name(self) -> str:
        """The ``expert`` root attribute: ``scripted`` or the expert file's absolute path."""
        return SCRIPTED_EXPERT if self.expert is None else str(Path(self.expert).resolve())


@dataclass(frozen=True)
class CollectSummary:
    """What a collection did (the fields of the command's JSON line).

    Args:
        task: the task.
        file: the dataset.
        episodes: episodes written by this call.
        steps: their steps.
        skipped: failed attempts skipped before the last kept episode.
        attempts: attempts up to and including the last kept episode.
        first_seed: the first seed tried.
        last_seed: the seed of the last kept episode.
        image_size: S.
        num_views: V.
        total_episodes: episodes in the file afterwards.
        seconds: wall-clock time.
    """

    task: str
    file: str
    episodes: int
    steps: int
    skipped: int
    attempts: int
    first_seed: int
    last_seed: int
    image_size: int
    num_views: int
    total_episodes: int
    seconds: float

    @property
    def success_rate(self) -> float:
        """Kept episodes over attempts."""
        return self.episodes / self.attempts if self.attempts else 0.0

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-able dict (with ``success_rate``)."""
        return {**dataclasses.asdict(self), "success_rate": round(self.success_rate, 4)}


# ----------------------------------------------------------------------------------------------------------
# Helpers shared with ingestion and export (viewpoints, multi-view frames, the env of a dataset).


_WORKER_RECORDER: EpisodeRecorder | None = None


def _init_worker(task: str, kwargs: dict[str, Any]) -> None:
    """Build the worker's recorder once (the spawned process imports everything afresh)."""
    from multiprocessing import util

    import torch

    global _WORKER_RECORDER
    torch.set_num_threads(1)  # one core per worker; the expert networks are tiny
    _WORKER_RECORDER = EpisodeRecorder(task, **kwargs)
    # Close the env when the worker exits, before the interpreter tears down OpenGL (EGL) and PyBullet.
    util.Finalize(_WORKER_RECORDER, _WORKER_RECORDER.close, exitpriority=_WORKER_EXIT_PRIORITY)


def _record_in_worker(seed: int) -> Attempt:
    assert _WORKER_RECORDER is not None, "the worker initializer did not run"
    return _WORKER_RECORDER.record(seed)


def _attempts_in_order(
    config: CollectConfig, recorder_kwargs: dict[str, Any], recorder: EpisodeRecorder | None, first_seed: int
) -> Iterator[Attempt]:
    """Yield the attempts of seeds ``first_seed``, ``first_seed + 1``, ... in seed order, up to the cap."""
    seeds = range(first_seed, first_seed + config.attempt_cap)
    if recorder is not None:
        for seed in seeds:
            yield recorder.record(seed)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(
        max_workers=config.workers,
        mp_context=context,
        initializer=_init_worker,
        initargs=(config.spec.name, recorder_kwargs),
    )
    pending: deque[Future[Attempt]] = deque()
    todo = iter(seeds)
    try:
        for seed in todo:
            pending.append(executor.submit(_record_in_worker, seed))
            if len(pending) >= _WINDOW_PER_WORKER * config.workers:
                break
        while pending:
            attempt = pending.popleft().result()
            next_seed = next(todo, None)
            if next_seed is not None:
                pending.append(executor.submit(_record_in_worker, next_seed))
            yield attempt
    finally:
        executor.shutdown(wait=True, cancel_futures=True)


@dataclass(frozen=True)
class _Existing:
    """What the dataset to append to fixes (all ``None`` when there is none)."""

    image_size: int | None = None
    num_views: int | None = None
    next_seed: int | None = None
    expert: str | None = None
    env_config: dict[str, Any] | None = None


@dataclass
class _Tally:
    """The running counts of a collection."""

    last_seed: int
    kept: int = 0
    steps: int = 0
    attempts: int = 0
    total: int = 0


def _existing(config: CollectConfig) -> _Existing:
    """What the dataset to append to fixes; the next seed follows its largest one."""
    if not (config.append and Path(config.out).exists()):
        return _Existing()
    with open_dataset(config.out, task=config.spec.name) as reader:
        info = reader.info
        seeds = [int(reader.episode_attrs(i)["seed"]) for i in range(len(reader))]
    next_seed = max(seeds) + 1 if seeds else 0
    if config.seed is not None and seeds and config.seed <= max(seeds):
        raise ConfigError(
            f"{config.out} already holds seeds up to {max(seeds)}; start after them with "
            f"`--seed {next_seed}` (or leave `--seed` out), so that no demo is recorded twice."
        )
    return _Existing(info.image_size, info.num_views, next_seed, info.expert, info.env_config)


def _recorder_kwargs(config: CollectConfig, existing: _Existing) -> dict[str, Any]:
    """The ``EpisodeRecorder`` arguments: the options, else the existing dataset's, else the defaults."""
    default_views = DEFAULT_UR5_VIEWS if config.spec.suite == "ur5" else 1
    return {
        "image_size": config.image_size if config.image_size is not None else existing.image_size,
        "num_views": config.viewpoints or existing.num_views or default_views,
        "expert": config.expert,
        "max_episode_steps": config.max_episode_steps,
        "camera": config.camera if config.camera is not None else (existing.env_config or {}).get("camera"),
    }


def _check_appendable(config: CollectConfig, existing: _Existing, recorder: EpisodeRecorder) -> None:
    """Refuse to append to a dataset recorded with another expert or env config.

    Raises:
        DataError: the dataset's expert or env config differs.
    """
    if existing.expert is not None and existing.expert != config.expert_name:
        problem = (
            f"it was recorded with expert {existing.expert!r}, not {config.expert_name!r}; write to a new "
            "file or use the same expert"
        )
    elif existing.env_config is not None and existing.env_config != recorder.env_config:
        problem = (
            f"its env_config is {existing.env_config}, not {recorder.env_config}; write to a new file or "
            "match its image size and camera"
        )
    else:
        return
    raise DataError(f"cannot append to {Path(config.out)}: {problem}.")


def _open_writer(config: CollectConfig, recorder: EpisodeRecorder) -> DatasetWriter:
    """The writer of ``config.out``: a new file, or the existing one with ``append``."""
    return DatasetWriter(
        Path(config.out),
        config.spec.name,
        recorder.image_size,
        num_views=recorder.num_views,
        camera=recorder.camera,
        expert=config.expert_name,
        env_config=recorder.env_config,
        mode="a" if config.append else "x",
    )


def _write_attempts(
    config: CollectConfig, writer: DatasetWriter, attempts: Iterator[Attempt], first_seed: int, progress: bool
) -> _Tally:
    """Write the successful attempts until ``config.episodes`` are kept or the attempts run out."""
    from tqdm import tqdm

    tally = _Tally(last_seed=first_seed)
    bar = tqdm(total=config.episodes, desc=f"collect {config.spec.name}", unit="ep", disable=not progress)
    try:
        with writer, contextlib.closing(attempts):
            for attempt in attempts:
                tally.attempts += 1
                if attempt.success:
                    assert attempt.episode is not None
                    writer.add_episode(attempt.episode)
                    tally.kept += 1
                    tally.steps += attempt.length
                    tally.last_seed = attempt.seed
                    bar.update(1)
                bar.set_postfix(skipped=tally.attempts - tally.kept)
                if tally.kept == config.episodes:
                    break
            tally.total = writer.num_episodes
    finally:
        bar.close()
    return tally


def _give_up(config: CollectConfig, tally: _Tally, first_seed: int, created_here: bool) -> NoReturn:
    """Raise the ``CollectionError`` of a collection short of episodes (removing a file it left empty)."""
    out = Path(config.out)
    if not created_here or tally.kept:
        where = f"the {tally.kept} kept are in {out}"
    else:
        out.unlink()  # this call created the file and wrote nothing into it
        where = "nothing was written"
    raise CollectionError(
        f"only {tally.kept} of {config.episodes} {config.spec.name} episodes succeeded in {tally.attempts} "
        f"attempts (seeds {first_seed}-{first_seed + tally.attempts - 1}); {where}; raise `--max-attempts` "
        "or check the expert."
    )


def _resumed(config: CollectConfig) -> CollectConfig | None:
    """What is left of an interrupted collection: the missing episodes, appended (``None``: nothing)."""
    with open_dataset(config.out, task=config.spec.name) as reader:
        have = len(reader)
    if have >= config.episodes:
        return None
    # With episodes kept, the next seed follows the largest (``_existing``); without, the collection's own.
    seed = config.seed if have == 0 else None
    return dataclasses.replace(config, episodes=config.episodes - have, append=True, resume=False, seed=seed)


def _already_complete(config: CollectConfig, start: float) -> CollectSummary:
    """The summary of a resumed collection that had every episode: nothing recorded."""
    with open_dataset(config.out, task=config.spec.name) as reader:
        info, have = reader.info, len(reader)
        last_seed = int(reader.episode_attrs(have - 1)["seed"])
    return CollectSummary(
        task=config.spec.name, file=str(config.out), episodes=0, steps=0, skipped=0, attempts=0,
        first_seed=last_seed + 1, last_seed=last_seed, image_size=info.image_size, num_views=info.num_views,
        total_episodes=have, seconds=round(time.perf_counter() - start, 3),
    )  # fmt: skip


def collect_demos(config: CollectConfig, *, progress: bool = True) -> CollectSummary:
    """Record ``config.episodes`` successful expert episodes into ``config.out``.

    Args:
        config: what to record.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The summary (episodes, steps, skipped failures, ...).

    Raises:
        DataError: ``out`` exists and ``append`` is not set, or the dataset to append to does not match.
        ConfigError, MissingFileError: the expert cannot be loaded.
        CollectionError: fewer than ``episodes`` successes within the cap of attempts (the episodes kept
            until then are in the file).
    """
    start = time.perf_counter()
    out = Path(config.out)
    if config.resume and out.exists():
        resumed = _resumed(config)
        if resumed is None:
            return _already_complete(config, start)
        config = resumed
    if out.exists() and not config.append:
        raise DataError(
            f"{out} already exists; pass `--append` to add episodes to it or choose another `--out` "
            "(existing data is never overwritten)."
        )
    created_here = not out.exists()
    existing = _existing(config)
    recorder_kwargs = _recorder_kwargs(config, existing)
    first_seed = config.seed if config.seed is not None else (existing.next_seed or 0)
    # The main process builds a recorder either way: it records when there is one worker, and it checks the
    # expert and resolves the env's defaults (image size, camera) for the file's attributes.
    recorder = EpisodeRecorder(config.spec.name, **recorder_kwargs)
    try:
        _check_appendable(config, existing, recorder)
        writer = _open_writer(config, recorder)
        if config.workers > 1:
            recorder.close()
        in_process = None if config.workers > 1 else recorder
        attempts = _attempts_in_order(config, recorder_kwargs, in_process, first_seed)
        tally = _write_attempts(config, writer, attempts, first_seed, progress)
    finally:
        recorder.close()
    if tally.kept < config.episodes:
        _give_up(config, tally, first_seed, created_here)
    return CollectSummary(
        task=config.spec.name,
        file=str(out),
        episodes=tally.kept,
        steps=tally.steps,
        skipped=tally.attempts - tally.kept,
        attempts=tally.attempts,
        first_seed=first_seed,
        last_seed=tally.last_seed,
        image_size=recorder.image_size,
        num_views=recorder.num_views,
        total_episodes=tally.total,
        seconds=round(time.perf_counter() - start, 3),
    )


def _check_positive(name: str, value: Any) -> None:
    if not _is_int(value) or value < 1:
        raise ConfigError(f"`{name}` must be a positive integer; got {value!r}.")


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


__all__ = [
    "ATTEMPTS_PER_EPISODE",
    "DEFAULT_UR5_VIEWS",
    "SCRIPTED_EXPERT",
    "CollectConfig",
    "CollectOptions",
    "CollectSummary",
    "CollectionError",
    "collect_demos",
]
