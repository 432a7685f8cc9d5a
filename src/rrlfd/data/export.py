"""Export an rrlfd HDF5 dataset to a Minari dataset (``rrlfd export --format minari``).

Minari is the only export target: LeRobot's format needs pyarrow and a video encoder, which rrlfd does not
depend on. The dataset is written with Minari's own ``create_dataset_from_buffers`` into the local Minari
folder (``$MINARI_DATASETS_PATH``, or ``datasets_path``), uncompressed (``jpeg_encoding=False``: frames stay
bit-exact), one Minari episode per rrlfd episode, in order:

* ``observations``: a dict with every stored key, T + 1 rows. Minari stores the observation after the last
  action, which rrlfd does not; it is rebuilt by restoring the last stored simulator state and stepping the
  last action in the dataset's env (``make_env(task, **env_config)``), rendering its views too. Frames are
  uint8 [T + 1, S, S(, 3)] for one view, [T + 1, V, S, S(, 3)] for several.
* ``actions`` [T, D], ``rewards`` [T] as stored; ``terminations`` all False and ``truncations`` True at the
  last step (recordings end at the horizon or the end of the script, never on a failure).
* ``infos``: ``sim_state`` [T + 1, Z] (the stored states plus the final one) and ``success`` [T + 1], the
  per-step flag (Adroit: the goal holds at that step, the meaning of Gymnasium-Robotics v1's ``success``;
  UR5: the task is solved at that step), recomputed by stepping each stored action from its stored state in a
  state-only env; ``success[0]`` is the flag after ``reset`` with the episode's seed.
* episode metadata: ``seed``, plus rrlfd's episode attributes (``success``, ``success_any``, ``source``,
  ``viewpoints`` as JSON, ...).
* dataset metadata: ``algorithm_name`` = the dataset's expert, and ``rrlfd``: its root attributes.

``rrlfd ingest minari`` reads such an export back exactly (its ``sim_state`` mode).

Shapes: T steps, V viewpoints, S image size, D action dims, Z simulator state size.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rrlfd import keys as rk
from rrlfd.data._replay import check_indices
from rrlfd.data.hdf5 import DatasetInfo, EpisodeData, open_dataset
from rrlfd.data.ingest_minari import SIM_STATE_INFO, SUCCESS_INFO, VIEWPOINTS_METADATA, minari_datasets_path
from rrlfd.data.recorder import stack_views, viewpoints_from_attr
from rrlfd.envs import get_task, make_env
from rrlfd.errors import ConfigError, DataError

ExportFormat = Literal["minari"]
_MINARI_NONE_WARNING = r"`\w+` is set to None"  # Minari's reminders about optional metadata
_ROOT_FIELDS = ("task", "suite", "image_key", "image_size", "num_views", "camera", "expert", "env_config")


@dataclass(frozen=True)
class MinariExportConfig:
    """What ``export_minari`` writes.

    Args:
        source: the rrlfd HDF5 dataset.
        dataset_id: the Minari id to create, ``(namespace/)name-v(version)`` (for example
            ``rrlfd/door/human-v0``); it must not exist yet.
        datasets_path: the local Minari folder (default: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).
        episodes: indices of the episodes to export (empty: all), in the order given.
        author: the dataset's author (Minari metadata), if any.
        description: a description (default: one naming the task, the expert and the source file).

    Raises:
        ConfigError: the id is malformed or an index is negative.
    """

    source: Path
    dataset_id: str
    datasets_path: Path | None = None
    episodes: tuple[int, ...] = ()
    author: str | None = None
    description: str | None = None

    def __post_init__(self) -> None:
        from minari.dataset.minari_dataset import parse_dataset_id

        try:
            parse_dataset_id(self.dataset_id)
        except ValueError as err:
            raise ConfigError(
                f"{self.dataset_id!r} is not a Minari dataset id; use `(namespace/)name-v(version)`, for "
                "example `rrlfd/door/human-v0`."
            ) from err
        check_indices("episodes", self.episodes)


@dataclass(frozen=True)
class ExportSummary:
    """What an export did (the fields of the command's JSON line).

    Args:
        format: the export format.
        source: the rrlfd dataset read.
        dataset_id: the Minari id written.
        path: the Minari dataset's folder.
        episodes: episodes written.
        steps: their steps (actions).
        seconds: wall-clock time.
    """

    format: str
    source: str
    dataset_id: str
    path: str
    episodes: int
    steps: int
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-able dict."""
        return dataclasses.asdict(self)


def _observation_space(env: gym.Env, info: DatasetInfo) -> spaces.Dict:
    """The Minari observation space: the env's spaces of the stored keys, frames with a view axis if V > 1."""
    boxes: dict[str, spaces.Space] = {}
    for key in info.obs_keys:
        space = env.observation_space[key]
        if key == info.image_key and info.num_views > 1:
            space = spaces.Box(0, 255, shape=(info.num_views, *space.shape), dtype=np.uint8)
        boxes[key] = space
    return spaces.Dict(boxes)


class _Resimulator:
    """A state-only and a camera env of a dataset, to recompute per-step flags and the final observation."""

    def __init__(self, info: DatasetInfo) -> None:
        self.info = info
        self.camera_env = make_env(info.task, **info.env_config)
        try:
            self.state_env = make_env(info.task, **{**info.env_config, "image_size": None})
        except BaseException:
            self.camera_env.close()
            raise

    def finish(self, episode: EpisodeData) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Return (the final observation's stored keys, success flags [T + 1], sim states [T + 1, Z])."""
        flag_key = rk.INFO_GOAL_ACHIEVED if get_task(self.info.task).suite == "adroit" else rk.INFO_SUCCESS
        _, reset_info = self.state_env.reset(seed=episode.seed)
        raw = self.state_env.unwrapped
        flags = [bool(reset_info[flag_key])]
        for state, action in zip(episode.sim_states, episode.actions, strict=True):
            raw.set_sim_state(state)
            _, _, _, _, info = raw.step(action)
            flags.append(bool(info[flag_key]))
        final_state = raw.get_sim_state()
        self.camera_env.reset(seed=episode.seed)
        camera = self.camera_env.unwrapped
        camera.set_sim_state(final_state)
        obs = camera.get_obs()
        views = episode.attrs.get("viewpoints") or []
        extra = viewpoints_from_attr(views)[1:] if self.info.num_views > 1 else []
        final = {key: np.asarray(obs[key]) for key in self.info.obs_keys if key != self.info.image_key}
        final[self.info.image_key] = stack_views(self.camera_env, obs, extra)
        return final, np.asarray(flags), np.concatenate([episode.sim_states, final_state[None]])

    def close(self) -> None:
        self.camera_env.close()
        self.state_env.close()


def _episode_buffer(
    index: int, episode: EpisodeData, info: DatasetInfo, resim: _Resimulator
) -> tuple[Any, dict[str, Any]]:
    """Build the Minari ``EpisodeBuffer`` of one episode and its metadata."""
    from minari.data_collector import EpisodeBuffer

    final, flags, states = resim.finish(episode)
    observations = {}
    for key in info.obs_keys:
        values = np.concatenate([episode.obs[key], final[key][None]])
        if key == info.image_key and info.num_views == 1:
            values = values[:, 0]  # [T + 1, S, S(, 3)], the env's own frame layout
        observations[key] = values
    length = episode.length
    buffer = EpisodeBuffer(
        id=index,
        seed=int(episode.seed),
        observations=observations,
        actions=episode.actions,
        rewards=episode.rewards.astype(np.float64).tolist(),
        terminations=[False] * length,
        truncations=[False] * (length - 1) + [True],
        infos={SIM_STATE_INFO: states, SUCCESS_INFO: flags},
    )
    metadata: dict[str, Any] = {"success": bool(episode.success)}
    for name, value in episode.attrs.items():
        metadata[name] = json.dumps(value) if name == VIEWPOINTS_METADATA else value
    return buffer, metadata


def export_minari(config: MinariExportConfig, *, progress: bool = True) -> ExportSummary:
    """Write the episodes of an rrlfd dataset as a new Minari dataset.

    Args:
        config: what to export.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The summary.

    Raises:
        MissingFileError: the source does not exist.
        DataError: the source is not an rrlfd dataset, or the Minari id exists already.
        ConfigError: an episode index is out of range.
    """
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path
    from tqdm import tqdm

    start = time.perf_counter()
    with open_dataset(config.source) as reader, minari_datasets_path(config.datasets_path):
        info = reader.info
        total = len(reader)
        indices = list(config.episodes) or list(range(total))
        if not indices or max(indices) >= total:
            raise ConfigError(
                f"{config.source} has {total} episodes; got `--episodes` {list(config.episodes)}."
            )
        target = get_dataset_path(config.dataset_id)
        if target.exists():
            raise DataError(
                f"the Minari dataset {config.dataset_id} already exists at {target}; choose another id (for "
                "example a higher version) or delete it with `minari delete`."
            )
        resim = _Resimulator(info)
        dataset = None
        steps = 0
        try:
            observation_space = _observation_space(resim.camera_env, info)
            metadatas = []
            for position, index in enumerate(
                tqdm(indices, desc=f"export {info.task}", unit="ep", disable=not progress)
            ):
                episode = reader.episode(index)
                buffer, metadata = _episode_buffer(position, episode, info, resim)
                metadatas.append(metadata)
                steps += episode.length
                if dataset is None:
                    with warnings.catch_warnings():
                        warnings.filterwarnings("ignore", message=_MINARI_NONE_WARNING, category=UserWarning)
                        dataset = minari.create_dataset_from_buffers(
                            dataset_id=config.dataset_id,
                            buffer=[buffer],
                            env=resim.camera_env,
                            eval_env=resim.camera_env.spec,
                            algorithm_name=info.expert,
                            author=config.author,
                            description=config.description or _description(info, config.source),
                            observation_space=observation_space,
                            action_space=resim.camera_env.action_space,
                            jpeg_encoding=False,
                        )
                else:
                    dataset.update_dataset_from_buffer([buffer])
            assert dataset is not None
            dataset.storage.update_episode_metadata(metadatas, range(len(metadatas)))
            dataset.storage.update_metadata({"rrlfd": _root_metadata(info, config.source)})
        finally:
            resim.close()
    return ExportSummary(
        format="minari",
        source=str(config.source),
        dataset_id=config.dataset_id,
        path=str(target),
        episodes=len(indices),
        steps=steps,
        seconds=round(time.perf_counter() - start, 3),
    )


def _description(info: DatasetInfo, source: Path) -> str:
    return (
        f"rrlfd {info.task} demonstrations ({info.expert}), {info.image_size} px, {info.num_views} view(s), "
        f"exported from {Path(source).name}."
    )


def _root_metadata(info: DatasetInfo, source: Path) -> dict[str, Any]:
    values: Mapping[str, Any] = dataclasses.asdict(info)
    out = {name: values[name] for name in _ROOT_FIELDS}
    out.update(
        source=str(Path(source).resolve()),
        format_version=info.format_version,
        obs_keys=list(info.obs_keys),
        package_versions=info.package_versions,
        rrlfd_version=info.rrlfd_version,
    )
    return out


__all__ = ["ExportFormat", "ExportSummary", "MinariExportConfig", "export_minari"]
