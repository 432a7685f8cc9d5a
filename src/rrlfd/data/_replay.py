"""What the two ingesters share: replaying recorded actions in our envs and writing the replays to a dataset.

``rrlfd.data.ingest`` (hand_dapg pickles) and ``rrlfd.data.ingest_minari`` (Minari datasets) each open and
check their source, then hand ``write_replays`` a function that replays one source episode; this module
builds the env and the writer, keeps the counts and returns the ``IngestSummary``.

Shapes: T steps, D action dims, F ``full_state`` size.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.data.hdf5 import INITIAL_STATE_ATTR, EpisodeData, open_dataset
from rrlfd.data.hdf5_writer import DatasetWriter
from rrlfd.data.recorder import describe_camera, eval_env_config, stack_views, task_of
from rrlfd.envs import TaskSpec, get_task, make_env
from rrlfd.errors import ConfigError, DataError
from rrlfd.utils import atomic_write


@dataclass(frozen=True)
class IngestOptions:
    """The options every ingester takes (each ingester's options class documents them for its source).

    Args:
        source: what to read.
        task: the task of the data (registry name).
        out: the HDF5 dataset to create (it must not exist).
        image_size: S, the camera resolution (``None``: the env's default).
        camera: the camera name (``None``: the task's default).
        only_successful: keep only the episodes whose replay succeeds (default: keep all).
        resume: if ``out`` already holds this ingestion (a rerun), report it instead of refusing it.
    """

    source: Path | str
    task: str
    out: Path
    image_size: int | None = None
    camera: str | None = None
    only_successful: bool = False
    resume: bool = False


def check_indices(name: str, indices: Sequence[Any]) -> None:
    """Check that the option ``name`` holds distinct non-negative integer indices.

    Raises:
        ConfigError: it does not.
    """
    bad = [i for i in indices if isinstance(i, bool) or not isinstance(i, int) or i < 0]
    if bad or len(set(indices)) != len(indices):
        raise ConfigError(f"`{name}` must be distinct non-negative indices; got {list(indices)}.")


def check_image_size(image_size: Any) -> None:
    """Check an optional ``image_size`` option (``None`` or a positive integer).

    Raises:
        ConfigError: it is neither.
    """
    if image_size is not None and (
        isinstance(image_size, bool) or not isinstance(image_size, int) or image_size < 1
    ):
        raise ConfigError(f"`image_size` must be a positive integer; got {image_size!r}.")


def check_new_output(out: Path) -> None:
    """Refuse an existing output dataset.

    Raises:
        DataError: ``out`` exists.
    """
    if Path(out).exists():
        raise DataError(
            f"{out} already exists; choose another `--out` or delete it first (existing data is never "
            "overwritten)."
        )


@dataclass(frozen=True)
class Replay:
    """An episode replayed in an env, with what the env said about it.

    Args:
        episode: the recorded data (observations before each action, actions, rewards, sim states).
        success: ``info["success"]`` after the last action (Adroit: DAPG's rule; UR5: at that step).
        success_any: the goal held after some action.
        full_states: [T, F] the replayed ``full_state`` observations (Adroit), else ``None``.
    """

    episode: EpisodeData
    success: bool
    success_any: bool
    full_states: np.ndarray | None


StateCorrection = Callable[[gym.Env, int], bool]
"""``correct(raw_env, t)`` may overwrite the simulator state before step t is recorded; True if it did."""


def replay_actions(
    env: gym.Env,
    actions: np.ndarray,
    *,
    seed: int,
    options: Mapping[str, Any] | None = None,
    extra_views: Sequence[Any] = (),
    correct: StateCorrection | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Replay:
    """Replay ``actions`` from ``env.reset(seed=seed, options=options)``, all of them (no time limit).

    Args:
        env: an env built by ``make_env`` (the unwrapped env is stepped, so the horizon does not apply).
        actions: [T, D] the actions; they are cast to float32 first (what the dataset stores).
        seed: the reset seed (stored as the episode's seed).
        options: reset options (``{"initial_state_dict": ...}`` for Adroit).
        extra_views: UR5 viewpoints of views 1 ... V - 1 to render at every step.
        correct: optional state correction applied before each step is recorded (state-based re-rendering).
        attrs: episode attributes to store (``success`` and ``success_any`` are set from the replay, and
            ``initial_state_dict`` from ``options``, so that the episode can be replayed again).

    Returns:
        The replay.
    """
    spec = get_task(task_of(env))
    raw = env.unwrapped
    actions = np.asarray(actions, dtype=np.float32)
    obs, info = env.reset(seed=seed, options=dict(options) if options is not None else None)
    keys = (spec.image_key, *spec.proprio_keys, *spec.full_state_keys)
    columns: dict[str, list[np.ndarray]] = {key: [] for key in keys}
    rewards, states = [], []
    success_any = False
    for t, action in enumerate(actions):
        if correct is not None and correct(raw, t):
            obs = raw.get_obs()
        states.append(raw.get_sim_state())
        columns[spec.image_key].append(stack_views(env, obs, extra_views))
        for key in keys[1:]:
            columns[key].append(np.array(obs[key], dtype=np.float32))
        obs, reward, _, _, info = raw.step(action)
        rewards.append(float(reward))
        success_any = success_any or bool(info.get(rk.INFO_GOAL_ACHIEVED, info[rk.INFO_SUCCESS]))
    success = bool(info[rk.INFO_SUCCESS])
    stored = {key: np.stack(values) for key, values in columns.items()}
    episode = EpisodeData(
        obs=stored,
        actions=actions,
        rewards=np.asarray(rewards, dtype=np.float32),
        sim_states=np.stack(states),
        seed=seed,
        success=success,
        attrs={**dict(attrs or {}), **_initial_state_attr(options), "success_any": success_any},
    )
    return Replay(episode, success, success_any, stored.get(rk.FULL_STATE))


def _initial_state_attr(options: Mapping[str, Any] | None) -> dict[str, str]:
    """``{INITIAL_STATE_ATTR: JSON}`` of the reset options' initial state ({} without one)."""
    state = (options or {}).get("initial_state_dict")
    if state is None:
        return {}
    return {INITIAL_STATE_ATTR: json.dumps({key: np.asarray(v).tolist() for key, v in state.items()})}


def note_obs_error(replay: Replay, recorded: np.ndarray | None) -> None:
    """Store how far the replayed ``full_state`` strays from the recorded observations [T, F], if comparable.

    Sets the episode attributes ``replay_initial_obs_error`` (first step) and ``replay_max_obs_error`` (whole
    episode), the largest absolute differences; nothing when either side is missing or the shapes differ.
    """
    if replay.full_states is None or recorded is None or replay.full_states.shape != recorded.shape:
        return
    error = np.abs(replay.full_states - recorded)
    replay.episode.attrs.update(
        replay_initial_obs_error=float(error[0].max()), replay_max_obs_error=float(error.max())
    )


@dataclass(frozen=True)
class IngestSummary:
    """What an ingestion did (the fields of the command's JSON line).

    Args:
        task: the task.
        file: the dataset written.
        source: what was read.
        demos: demos read from the source.
        episodes: episodes stored.
        steps: their steps.
        replay_success: demos whose replay succeeded (DAPG rule at the last step).
        replay_success_any: demos whose replay reached the goal at some step.
        recorded_success: demos successful as recorded, or ``None`` if the source does not tell.
        recorded_success_any: demos that reached the goal at some recorded step, or ``None``.
        seconds: wall-clock time.
    """

    task: str
    file: str
    source: str
    demos: int
    episodes: int
    steps: int
    replay_success: int
    replay_success_any: int
    recorded_success: int | None
    recorded_success_any: int | None
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-able dict."""
        return dataclasses.asdict(self)


Recorded = tuple[bool, bool]
"""The recorded (success, success_any) of a source episode."""
ReplayOne = Callable[[gym.Env, int], "tuple[Replay, Recorded | None] | None"]
"""``replay_one(env, index)``: the replay of source episode ``index`` and its recorded success (``None`` when
the source does not tell), or ``None`` to skip the episode."""


@dataclass
class _Tally:
    """The running counts of an ingestion."""

    replay: int = 0
    replay_any: int = 0
    recorded: int = 0
    recorded_any: int = 0
    recorded_known: bool = True
    episodes: int = 0
    steps: int = 0

    def count(self, replay: Replay, recorded: Recorded | None) -> None:
        """Count a replayed source episode."""
        if recorded is None:
            self.recorded_known = False
        else:
            self.recorded += recorded[0]
            self.recorded_any += recorded[1]
        self.replay += replay.success
        self.replay_any += replay.success_any

    def stored(self, replay: Replay) -> None:
        """Count a stored episode."""
        self.episodes += 1
        self.steps += replay.episode.length


def _env_kwargs(options: IngestOptions) -> dict[str, Any]:
    """The ``make_env`` keyword arguments the options set (the env's defaults for the others)."""
    kwargs: dict[str, Any] = {}
    if options.image_size is not None:
        kwargs["image_size"] = options.image_size
    if options.camera is not None:
        kwargs["camera"] = options.camera
    return kwargs


def write_replays(
    options: IngestOptions,
    spec: TaskSpec,
    indices: Sequence[int],
    replay_one: ReplayOne,
    *,
    expert: str,
    desc: str,
    unit: str,
    start: float,
    num_views: int = 1,
    progress: bool = True,
) -> IngestSummary:
    """Replay the source episodes ``indices`` in a new env of the task and write them to ``options.out``.

    Args:
        options: the ingestion's options (output, image size, camera, ``only_successful``).
        spec: the task.
        indices: the source episodes, in the order to store them.
        replay_one: replays one source episode (see ``ReplayOne``).
        expert: the dataset's ``expert`` root attribute.
        desc: the progress bar's label.
        unit: the progress bar's unit.
        start: ``time.perf_counter()`` when the ingestion began (for the summary's ``seconds``).
        num_views: V, the views per step.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The summary.
    """
    from tqdm import tqdm

    env = make_env(spec.name, **_env_kwargs(options))
    tally = _Tally()

    def write(path: Path) -> None:
        camera, _ = describe_camera(env)
        writer = DatasetWriter(
            path,
            spec.name,
            int(env.unwrapped.config.image_size),
            num_views=num_views,
            camera=camera,
            expert=expert,
            env_config=eval_env_config(env),
        )
        with writer:
            for index in tqdm(indices, desc=desc, unit=unit, disable=not progress):
                outcome = replay_one(env, index)
                if outcome is None:
                    continue
                replay, recorded = outcome
                tally.count(replay, recorded)
                if replay.success or not options.only_successful:
                    writer.add_episode(replay.episode)
                    tally.stored(replay)

    try:
        # The dataset appears whole or not at all: a killed ingestion leaves no `out` to refuse on a rerun.
        atomic_write(options.out, write)
    finally:
        env.close()
    return _summary(options, spec, len(indices), tally, start)


def finished_ingestion(options: IngestOptions, spec: TaskSpec, source_name: str, demos: int) -> IngestSummary:
    """The summary of ``options.out`` when it already holds this ingestion (``--resume`` on a rerun).

    An ingestion writes its dataset at once when it ends, so an existing ``out`` is a finished one; it must be
    of the task, image size and camera asked for, with episodes from ``source_name`` only.

    Raises:
        DataError: ``out`` holds something else.
    """
    start = time.perf_counter()
    with open_dataset(options.out, task=spec.name, image_size=options.image_size) as reader:
        attrs = [reader.episode_attrs(i) for i in range(reader.num_episodes)]
        steps, camera = sum(reader.episode_lengths), reader.info.env_config.get("camera")
    foreign = [a.get("source") for a in attrs if not str(a.get("source", "")).startswith(f"{source_name}#")]
    if foreign or len(attrs) > demos or (options.camera is not None and camera != options.camera):
        raise DataError(
            f"{options.out} holds another ingestion (not {demos} demos of {source_name} with camera "
            f"{options.camera or camera!r}); pass a new `--out`."
        )
    recorded = [a["recorded_success"] for a in attrs if "recorded_success" in a]
    recorded_any = [a["recorded_success_any"] for a in attrs if "recorded_success_any" in a]
    return IngestSummary(
        task=spec.name, file=str(options.out), source=str(options.source), demos=demos, episodes=len(attrs),
        steps=steps, replay_success=sum(bool(a["success"]) for a in attrs),
        replay_success_any=sum(bool(a.get("success_any")) for a in attrs),
        recorded_success=sum(map(bool, recorded)) if recorded else None,
        recorded_success_any=sum(map(bool, recorded_any)) if recorded_any else None,
        seconds=round(time.perf_counter() - start, 3),
    )  # fmt: skip


def _summary(
    options: IngestOptions, spec: TaskSpec, demos: int, tally: _Tally, start: float
) -> IngestSummary:
    """The summary of a finished ingestion."""
    known = tally.recorded_known
    return IngestSummary(
        task=spec.name,
        file=str(options.out),
        source=str(options.source),
        demos=demos,
        episodes=tally.episodes,
        steps=tally.steps,
        replay_success=tally.replay,
        replay_success_any=tally.replay_any,
        recorded_success=tally.recorded if known else None,
        recorded_success_any=tally.recorded_any if known else None,
        seconds=round(time.perf_counter() - start, 3),
    )
