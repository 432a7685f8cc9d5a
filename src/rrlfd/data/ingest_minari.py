"""Ingest a Minari dataset already on disk (``rrlfd ingest minari``) by re-rendering it in our envs.

The dataset is read with Minari's own loader: ``minari.load_dataset(id)`` under ``MINARI_DATASETS_PATH`` (or
``datasets_path``), or ``minari.MinariDataset(path)`` for a dataset folder. Minari stores T actions and T + 1
observations and infos per episode (the first from ``reset``). Each episode is re-rendered in our env of the
task, in the first of these modes that its data allows:

1. ``sim_state``: ``infos["sim_state"]`` [T + 1, Z] holds our full simulator state (datasets written by
   ``rrlfd export``). Before each step the env is set to the recorded state (after ``reset`` with the
   episode's seed, which builds the UR5 scene), so frames and observations are exact.
2. ``state``: ``infos["state"]`` holds Gymnasium-Robotics' Adroit state dicts (``qpos``, ``qvel``, the object
   keys), as Minari's ``D4RL/{door,hammer,pen,relocate}/*-v2`` datasets store them. The env starts from the
   first dict (``reset(options={"initial_state_dict": ...})``) and before each later step its ``qpos`` and
   ``qvel`` are overwritten with the recorded ones (the controls stay those of the previous action, the
   object positions are fixed for the episode), so frames and proprioception follow the recording exactly
   rather than drifting.
3. ``replay``: open-loop replay of the actions from the recorded initial state
   (``options["initial_state_dict"]`` in the episode metadata) or else from ``reset(seed=episode seed)``.

In every mode the recorded actions are then stepped (as float32, what the dataset stores), which gives the
rewards and the replayed success (``success``/``success_any``, as in ``rrlfd.data.ingest``). The recorded
success comes from ``infos["success"]`` when present: Adroit (per-step goal flags, Gymnasium-Robotics v1
semantics) by DAPG's rule over the T steps after each action, UR5 at the last step. UR5 episodes exported by
rrlfd carry their ``viewpoints`` in the episode metadata and are re-rendered from all of them.

Shapes: T steps, Z simulator state size, V viewpoints.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.data import _replay
from rrlfd.data.ingest import dapg_success
from rrlfd.data.recorder import viewpoints_from_attr, viewpoints_to_attr
from rrlfd.envs import TaskSpec, get_task
from rrlfd.errors import ConfigError, DataError, MissingFileError

MINARI_ROOT_VARIABLE = "MINARI_DATASETS_PATH"
"""The environment variable Minari reads its local dataset folder from."""
SIM_STATE_INFO = "sim_state"
"""The info key of our full simulator state in Minari datasets written by ``rrlfd export``."""
STATE_INFO = "state"
"""The info key of Gymnasium-Robotics Adroit state dicts in Minari's D4RL Adroit datasets."""
SUCCESS_INFO = "success"
"""The info key of the per-step success flag."""
VIEWPOINTS_METADATA = "viewpoints"
"""The episode metadata key holding the JSON list of camera poses (datasets written by ``rrlfd export``)."""
_METADATA_FILE = "metadata.json"
_DATA_FOLDER = "data"

RenderMode = Literal["sim_state", "state", "replay"]


@contextlib.contextmanager
def minari_datasets_path(path: Path | None) -> Iterator[None]:
    """Point Minari at ``path`` for local datasets while the context lasts.

    ``None`` keeps ``$MINARI_DATASETS_PATH`` (made absolute: Minari 0.5.4 joins a relative one twice) or
    Minari's default folder.
    """
    old = os.environ.get(MINARI_ROOT_VARIABLE)
    if path is None:
        if old is None:
            yield
            return
        path = Path(old)
    os.environ[MINARI_ROOT_VARIABLE] = str(Path(path).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(MINARI_ROOT_VARIABLE, None)
        else:
            os.environ[MINARI_ROOT_VARIABLE] = old


def load_minari_dataset(source: str | Path, datasets_path: Path | None = None) -> Any:
    """Open a Minari dataset with Minari's loader.

    Args:
        source: a dataset id (``D4RL/door/human-v2``) in the local Minari folder, or the path of a dataset
            folder (the one holding ``data/``, or ``data/`` itself).
        datasets_path: the local Minari folder (default: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).

    Returns:
        The ``minari.MinariDataset``.

    Raises:
        MissingFileError: no such dataset.
        DataError: the folder is not a Minari dataset, or Minari cannot read it.
    """
    import minari

    path = Path(source)
    try:
        if path.exists():
            data = path / _DATA_FOLDER if (path / _DATA_FOLDER).is_dir() else path
            if not (data / _METADATA_FILE).is_file():
                raise DataError(
                    f"{path} is not a Minari dataset folder (no {_METADATA_FILE} in it or in "
                    f"{_DATA_FOLDER}/); pass a dataset folder or a dataset id."
                )
            return minari.MinariDataset(data)
        with minari_datasets_path(datasets_path):
            return minari.load_dataset(str(source))
    except FileNotFoundError as err:
        root = datasets_path or os.environ.get(MINARI_ROOT_VARIABLE, "~/.minari/datasets")
        raise MissingFileError(
            f"no Minari dataset {str(source)!r} in {root} and no such path; download it with "
            f"`minari download {source}`, set `--datasets-path`, or pass the dataset's folder."
        ) from err
    except (ValueError, KeyError, OSError) as err:
        raise DataError(f"Minari cannot read {source} ({type(err).__name__}: {err}).") from err


@dataclass(frozen=True)
class MinariIngestOptions(_replay.IngestOptions):
    """The options of ``ingest_minari`` as given, which are the flags of ``rrlfd ingest minari``.

    ``MinariIngestConfig`` checks them.

    Args:
        source: A Minari dataset id in the local Minari folder (such as `D4RL/door/human-v2`), or a dataset
            folder.
        task: The task of the data (see `rrlfd envs`).
        out: The HDF5 dataset to create (it must not exist).
        image_size: Camera resolution (default: the env's, 240 for UR5 and 128 for Adroit).
        camera: Camera name of an Adroit task (default: the task's).
        only_successful: Keep only the episodes whose re-rendering succeeds (default: keep all).
        episodes: Indices of the episodes to ingest (default: all).
        datasets_path: The local Minari folder of dataset ids (default: `$MINARI_DATASETS_PATH` or
            `~/.minari/datasets`).
        resume: If OUT already holds this ingestion, report it and stop (a rerun, as `rrlfd sweep` does).
    """

    episodes: tuple[int, ...] = ()
    datasets_path: Path | None = None


@dataclass(frozen=True)
class MinariIngestConfig(MinariIngestOptions):
    """What ``ingest_minari`` converts: the options, checked.

    Raises:
        ConfigError: an option is invalid.
    """

    def __post_init__(self) -> None:
        spec = get_task(self.task)
        _replay.check_image_size(self.image_size)
        if self.camera is not None and spec.suite != "adroit":
            raise ConfigError(
                f"task {spec.name!r} has a fixed default camera; drop `--camera {self.camera}`."
            )
        _replay.check_indices("episodes", self.episodes)


def render_mode(infos: Mapping[str, Any] | None, sim_state_size: int | None, length: int) -> RenderMode:
    """Choose how an episode is re-rendered from what its infos hold (see the module docstring).

    Args:
        infos: the episode's infos.
        sim_state_size: Z of the env (``None`` when it depends on the scene, UR5: checked when restoring).
        length: T.
    """
    infos = infos or {}
    states = infos.get(SIM_STATE_INFO)
    if (
        isinstance(states, np.ndarray)
        and states.ndim == 2
        and len(states) == length + 1
        and (sim_state_size is None or states.shape[1] == sim_state_size)
    ):
        return "sim_state"
    state = infos.get(STATE_INFO)
    if isinstance(state, Mapping) and all(
        isinstance(state.get(key), np.ndarray) and len(state[key]) == length + 1 for key in (rk.QPOS, rk.QVEL)
    ):
        return "state"
    return "replay"


def _correction(mode: RenderMode, infos: Mapping[str, Any]) -> _replay.StateCorrection | None:
    """The per-step state correction of ``mode``."""
    if mode == "sim_state":
        states = infos[SIM_STATE_INFO]

        def set_sim_state(raw: gym.Env, t: int) -> bool:
            try:
                raw.set_sim_state(states[t])
            except ValueError as err:  # UR5: a state of another scene
                raise DataError(f"the recorded `{SIM_STATE_INFO}` does not fit the env: {err}") from err
            return True

        return set_sim_state
    if mode == "state":
        import mujoco

        qpos, qvel = infos[STATE_INFO][rk.QPOS], infos[STATE_INFO][rk.QVEL]

        def set_joints(raw: gym.Env, t: int) -> bool:
            if t == 0:
                return False  # the reset started from the first state dict
            raw.data.qpos[:] = qpos[t]
            raw.data.qvel[:] = qvel[t]
            mujoco.mj_forward(raw.model, raw.data)
            return True

        return set_joints
    return None


def _recorded_success(
    spec: TaskSpec, infos: Mapping[str, Any] | None, length: int
) -> _replay.Recorded | None:
    """The recorded (success, success_any) from the per-step ``success`` infos [T + 1], if there are any."""
    flags = (infos or {}).get(SUCCESS_INFO)
    if not isinstance(flags, np.ndarray) or flags.shape != (length + 1,):
        return None
    after_actions = flags[1:].astype(bool)
    if spec.suite == "adroit":
        return dapg_success(spec.name, after_actions)
    return bool(after_actions[-1]), bool(after_actions.any())


def _recorded_full_states(observations: Any, length: int) -> np.ndarray | None:
    """The recorded ``full_state`` before each of the ``length`` actions [T, F], if the episode has it."""
    if isinstance(observations, Mapping):
        observations = observations.get(rk.FULL_STATE)
    if isinstance(observations, np.ndarray) and observations.ndim == 2 and len(observations) == length + 1:
        return observations[:length].astype(np.float64)
    return None


def ingest_minari(config: MinariIngestConfig, *, progress: bool = True) -> _replay.IngestSummary:
    """Re-render the episodes of a Minari dataset in our env and write them to a new dataset.

    Args:
        config: what to convert.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The summary (``demos`` counts the episodes read).

    Raises:
        MissingFileError: no such dataset.
        DataError: the dataset does not fit the task (action size, views), or ``out`` exists.
        ConfigError: an episode index is out of range.
    """
    start = time.perf_counter()
    spec = get_task(config.task)
    resuming = config.resume and Path(config.out).exists()
    if not resuming:
        _replay.check_new_output(config.out)
    dataset = load_minari_dataset(config.source, config.datasets_path)
    indices = _episode_indices(config, spec, dataset)
    if resuming:
        return _replay.finished_ingestion(config, spec, f"minari:{dataset.id}", len(indices))
    metadata = dict(zip(indices, dataset.storage.get_episode_metadata(indices), strict=True))
    views = {index: _viewpoints(spec, metadata[index], dataset.id, index) for index in indices}

    def replay_one(env: gym.Env, index: int) -> tuple[_replay.Replay, _replay.Recorded | None] | None:
        episode = dataset[index]
        if len(episode) < 1:
            return None
        return _ingest_episode(env, spec, episode, metadata[index], views[index], index, dataset.id)

    return _replay.write_replays(
        config,
        spec,
        indices,
        replay_one,
        expert=f"minari:{dataset.id}",
        desc=f"ingest {dataset.id}",
        unit="ep",
        start=start,
        num_views=_num_views(views, dataset.id),
        progress=progress,
    )


def _episode_indices(config: MinariIngestConfig, spec: TaskSpec, dataset: Any) -> list[int]:
    """The episodes to ingest, checked against the dataset (its action size, indices in range)."""
    action_shape = getattr(dataset.action_space, "shape", None)
    if action_shape != (spec.action_dim,):
        raise DataError(
            f"Minari dataset {dataset.id} has actions of shape {action_shape}, but {spec.name} has "
            f"[{spec.action_dim}]; is it a dataset of another task?"
        )
    total = len(dataset)
    if total == 0:
        raise DataError(f"Minari dataset {dataset.id} has no episodes; there is nothing to ingest.")
    indices = list(config.episodes) or list(range(total))
    if not indices or max(indices) >= total:
        raise ConfigError(
            f"Minari dataset {dataset.id} has {total} episodes; got `--episodes` {list(config.episodes)}."
        )
    return indices


def _num_views(views: Mapping[int, list[Any]], dataset_id: str) -> int:
    """V, the views per step of the episodes to ingest (they must all have the same)."""
    num_views = {len(v) + 1 for v in views.values()}
    if len(num_views) != 1:
        raise DataError(f"Minari dataset {dataset_id} mixes episodes with {sorted(num_views)} camera views.")
    return num_views.pop()


def _viewpoints(spec: TaskSpec, metadata: Mapping[str, Any], dataset_id: str, index: int) -> list[Any]:
    """The viewpoints of views 1 ... V - 1 stored in an episode's metadata (none: one view)."""
    raw = metadata.get(VIEWPOINTS_METADATA)
    if raw is None:
        return []
    if spec.suite != "ur5":
        return []  # Adroit records one view
    try:
        entries = json.loads(raw if isinstance(raw, str) else bytes(raw).decode())
    except (json.JSONDecodeError, TypeError, UnicodeDecodeError) as err:
        raise DataError(
            f"Minari dataset {dataset_id} episode {index}: unreadable viewpoints ({err})."
        ) from err
    return viewpoints_from_attr(entries)[1:]


def _ingest_episode(
    env: gym.Env,
    spec: TaskSpec,
    episode: Any,
    metadata: Mapping[str, Any],
    extra_views: list[Any],
    index: int,
    dataset_id: str,
) -> tuple[_replay.Replay, _replay.Recorded | None]:
    """Re-render one Minari episode; returns the replay and the recorded (success, success_any) or None."""
    length = len(episode)
    raw = env.unwrapped
    infos = episode.infos or {}
    mode = render_mode(infos, getattr(raw, "sim_state_size", None), length)
    seed = int(metadata["seed"]) if metadata.get("seed") is not None else index
    options: dict[str, Any] | None = None
    if mode == "state":
        state = infos[STATE_INFO]
        options = {"initial_state_dict": {key: np.asarray(value[0]) for key, value in state.items()}}
    elif mode == "replay" and isinstance(metadata.get("options"), Mapping):
        initial = metadata["options"].get("initial_state_dict")
        if isinstance(initial, Mapping):
            options = {"initial_state_dict": {key: np.asarray(value) for key, value in initial.items()}}
    recorded = _recorded_success(spec, infos, length)
    attrs: dict[str, Any] = {"source": f"minari:{dataset_id}#{index}", "render_mode": mode}
    if recorded is not None:
        attrs.update(recorded_success=recorded[0], recorded_success_any=recorded[1])
    if extra_views:
        attrs["viewpoints"] = viewpoints_to_attr([raw.default_viewpoint, *extra_views])
    actions = np.asarray(episode.actions)
    if actions.shape != (length, spec.action_dim):
        raise DataError(
            f"Minari dataset {dataset_id} episode {index}: actions of shape {list(actions.shape)}, expected "
            f"[{length}, {spec.action_dim}]."
        )
    replay = _replay.replay_actions(
        env,
        actions,
        seed=seed,
        options=options,
        extra_views=extra_views,
        correct=_correction(mode, infos),
        attrs=attrs,
    )
    _replay.note_obs_error(replay, _recorded_full_states(episode.observations, length))
    return replay, recorded


__all__ = [
    "MINARI_ROOT_VARIABLE",
    "SIM_STATE_INFO",
    "STATE_INFO",
    "SUCCESS_INFO",
    "VIEWPOINTS_METADATA",
    "MinariIngestConfig",
    "MinariIngestOptions",
    "RenderMode",
    "ingest_minari",
    "load_minari_dataset",
    "minari_datasets_path",
    "render_mode",
]
