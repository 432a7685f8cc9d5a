"""The demonstration dataset: one HDF5 file per dataset, written episode by episode, read lazily or into RAM.

Format version 1 (``FORMAT_VERSION``). Shapes: T steps of an episode, V camera viewpoints (view 0 is the env's
default camera), S image size (frames are square), n size of an observation key, D action dims, Z simulator
state size. ``{image_key}`` is the task's image key (``depth`` for UR5, ``rgb`` for Adroit)::

    /                                   root attrs:
        format_version   int            1; a reader refuses a newer version.
        task             str            task name of the registry (``pick``, ``door``, ...).
        suite            str            ``ur5`` or ``adroit``.
        image_key        str            ``depth`` or ``rgb``.
        image_size       int            S.
        num_views        int            V.
        camera           str            description of view 0 (the env's default camera).
        expert           str            what produced the actions (``script``, ``dapg``, ``human``, ...).
        obs_keys         str (JSON)     list of the observation keys stored in every episode, image key first.
        env_config       str (JSON)     keyword arguments the env was built with.
        package_versions str (JSON)     versions of python, numpy, h5py, hdf5, rrlfd and the simulators.
        created          str            ISO 8601 UTC time the file was created.
        rrlfd_version    str            version of rrlfd that created the file.
    /data/demo_{i}                      one committed episode, i = 0, 1, 2, ... in recording order.
        obs/depth        uint8   [T, V, S, S]      depth frames (UR5), compressed (see below).
        obs/rgb          uint8   [T, V, S, S, 3]   colour frames (Adroit), compressed (see below).
        obs/{key}        float32 [T, n]            every other key of ``obs_keys`` (proprio, full state).
        actions          float32 [T, D]            action t was taken after observation t.
        rewards          float32 [T]               reward of step t.
        sim_states       float64 [T, Z]            simulator state at observation t (for re-rendering).
        attrs:
            seed         int            the seed the env was reset with.
            length       int            T.
            success      bool           the task was solved at the last step.
            success_any  bool           optional: the task was solved at some step.
            recorded_success bool       optional: the success flag of the source (ingested demos).
            source       str            optional: where the episode came from (file, dataset id, ...).
            viewpoints   str (JSON)     optional: camera parameters of each view.
            (other str/int/float/bool attributes may be added by the writer of the episode.)
    /data/_pending_demo_{i}             an episode being committed; readers ignore it, appending removes it.

Observation t is the one seen before action t (as the original); the final next-observation is not stored.
Every episode has at least one step. The other datasets are stored contiguous and uncompressed. Frames are
stored in chunks of up to 16 consecutive frames of one view, [16, 1, S, S(, 3)], with gzip level 4 (the
writer's defaults; HDF5 records the filter, so any chunking or filter h5py can read is valid).

Reading is here (``open_dataset``, ``DatasetReader``); writing is in ``rrlfd.data.hdf5_writer``
(``DatasetWriter``). Both are exported by ``rrlfd.data``.

Crash safety: the writer buffers an episode in RAM and touches the file only when the episode is committed,
by writing it under ``_pending_demo_{i}``, flushing, renaming it to ``demo_{i}`` and flushing again. A process
killed at any other time leaves a file whose committed episodes are all intact. The file uses HDF5's default
(earliest) format bounds on purpose: with ``libver="latest"`` (superblock v3) the file keeps a "file is open
for write" flag, and a killed writer leaves a file that h5py refuses to open until ``h5clear`` is run. Space
of a discarded pending episode is not reclaimed (``h5repack`` compacts a file).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, TypeVar

import h5py
import numpy as np

from rrlfd.envs import get_task
from rrlfd.errors import DataError, MissingFileError

FORMAT_VERSION = 1
"""The version this module writes and the newest it reads."""

DATA_GROUP = "data"
OBS_GROUP = "obs"
ACTIONS = "actions"
REWARDS = "rewards"
SIM_STATES = "sim_states"
EPISODE_PREFIX = "demo_"
PENDING_PREFIX = "_pending_demo_"
INITIAL_STATE_ATTR = "initial_state_dict"
"""Episode attribute (JSON: key → nested list) of an ingested Adroit demo: its ``reset`` option."""
REQUIRED_ROOT_ATTRS = (
    "format_version",
    "task",
    "suite",
    "image_key",
    "image_size",
    "num_views",
    "camera",
    "expert",
    "obs_keys",
    "env_config",
    "package_versions",
    "created",
    "rrlfd_version",
)

_EPISODE_RE = re.compile(rf"^{EPISODE_PREFIX}(\d+)$")
_JSON_ROOT_ATTRS = ("obs_keys", "env_config", "package_versions")
_ROOT_ATTR_TYPES: dict[str, Callable[[Any], Any]] = {
    "format_version": int,
    "task": str,
    "suite": str,
    "image_key": str,
    "image_size": int,
    "num_views": int,
    "camera": str,
    "expert": str,
    "obs_keys": tuple,
    "env_config": dict,
    "package_versions": dict,
    "created": str,
    "rrlfd_version": str,
}
"""The Python type of each root attribute in ``DatasetInfo`` (JSON ones after decoding)."""


@dataclass(frozen=True)
class DatasetInfo:
    """The root attributes of a dataset (see the module docstring for their meaning)."""

    format_version: int
    task: str
    suite: str
    image_key: str
    image_size: int
    num_views: int
    camera: str
    expert: str
    obs_keys: tuple[str, ...]
    env_config: dict[str, Any]
    package_versions: dict[str, str]
    created: str
    rrlfd_version: str


@dataclass(frozen=True)
class EpisodeData:
    """One episode in memory, as written by ``DatasetWriter.add_episode`` and returned by the reader.

    Args:
        obs: observation key -> array with T rows: frames uint8 [T, V, S, S(, 3)], others float32 [T, n].
        actions: [T, D] float32 actions; action t was taken after observation t.
        rewards: [T] float32 rewards.
        sim_states: [T, Z] float64 simulator states.
        seed: the env's reset seed.
        success: the task was solved at the last step.
        attrs: the optional episode attributes (``success_any``, ``recorded_success``, ``source``,
            ``viewpoints`` (any JSON-able value) and others).
    """

    obs: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    sim_states: np.ndarray
    seed: int
    success: bool
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """T, the number of steps."""
        return int(self.actions.shape[0])


def _open_h5(path: Path, mode: Literal["r", "a"]) -> h5py.File:
    """Open an existing file, turning HDF5's errors into one-line ``DataError``/``MissingFileError``."""
    if not path.exists():
        raise MissingFileError(
            f"no dataset at {path}; create one with `rrlfd collect --task TASK --out {path}` "
            "or pass the path of an existing dataset."
        )
    if not h5py.is_hdf5(path):
        raise DataError(
            f"{path} is not an HDF5 file; pass a dataset written by `rrlfd collect` or `rrlfd ingest`."
        )
    try:
        return h5py.File(path, mode)
    except OSError as err:
        reason = str(err).splitlines()[0]
        if "unable to lock file" in reason:
            raise DataError(
                f"{path} is open for writing in another process (HDF5 file lock); wait until that process "
                "closes it."
            ) from err
        raise DataError(
            f"{path} is a damaged HDF5 file (truncated or corrupt: {reason}); recreate it."
        ) from err


def _read_info(h5: h5py.File, path: Path) -> DatasetInfo:
    """Check the root of an open file and return its attributes."""
    attrs = h5.attrs
    if "format_version" not in attrs or DATA_GROUP not in h5:
        raise DataError(
            f"{path} is an HDF5 file but not an rrlfd dataset (no `format_version` attribute or "
            f"`{DATA_GROUP}` group); convert it with `rrlfd ingest`."
        )
    version = int(attrs["format_version"])
    if version > FORMAT_VERSION:
        raise DataError(
            f"{path} has format_version {version}, newer than the {FORMAT_VERSION} this rrlfd reads; "
            "upgrade rrlfd."
        )
    for name in REQUIRED_ROOT_ATTRS:
        if name not in attrs:
            raise DataError(f"{path}: the root attribute `{name}` is missing; the file is incomplete.")
    values = {name: attrs[name] for name in REQUIRED_ROOT_ATTRS}
    for name in _JSON_ROOT_ATTRS:
        values[name] = json.loads(values[name])
    return DatasetInfo(**{name: _ROOT_ATTR_TYPES[name](value) for name, value in values.items()})


def _episode_names(h5: h5py.File) -> list[str]:
    """Names of the committed episodes, in index order."""
    found = [(int(m.group(1)), name) for name in h5[DATA_GROUP] if (m := _EPISODE_RE.match(name))]
    return [name for _, name in sorted(found)]


def _check_episode_keys(h5: h5py.File, path: Path, name: str, obs_keys: Sequence[str]) -> None:
    group = h5[DATA_GROUP][name]
    paths = [f"{OBS_GROUP}/{key}" for key in obs_keys] + [ACTIONS, REWARDS, SIM_STATES]
    for rel in paths:
        if rel not in group:
            raise DataError(
                f"{path}: `{DATA_GROUP}/{name}/{rel}` is missing; the file is incomplete or damaged."
            )
    for attr in ("seed", "length", "success"):
        if attr not in group.attrs:
            raise DataError(
                f"{path}: `{DATA_GROUP}/{name}` has no `{attr}` attribute; the file is incomplete."
            )


def _check_request(info: DatasetInfo, path: Path, task: str | None, image_size: int | None) -> None:
    if task is not None and get_task(task).name != info.task:
        raise DataError(
            f"{path} holds demonstrations of task {info.task!r}, not {task!r}; pass a dataset of {task!r} "
            f"or use `--task {info.task}`."
        )
    if image_size is not None and image_size != info.image_size:
        raise DataError(
            f"{path} has {info.image_size} px frames, not the {image_size} px asked for; collect a dataset "
            f"at {image_size} px or use image size {info.image_size}."
        )


_Self = TypeVar("_Self", bound="_ClosesOnExit")


class _ClosesOnExit:
    """A context manager that calls ``close()`` on exit (the base of the dataset reader and writer)."""

    def close(self) -> None:
        """Release what the object holds."""
        raise NotImplementedError

    def __enter__(self: _Self) -> _Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class DatasetReader(_ClosesOnExit):
    """Read a dataset lazily: episodes are loaded from the file only when asked for.

    Use ``open_dataset`` to build one. Episode ``i`` of the reader is the i-th committed episode.

    Args:
        path: the dataset file.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._h5 = _open_h5(self.path, "r")
        try:
            self.info = _read_info(self._h5, self.path)
            self._names = _episode_names(self._h5)
            for name in self._names:
                _check_episode_keys(self._h5, self.path, name, self.info.obs_keys)
        except BaseException:
            self._h5.close()
            raise

    def __len__(self) -> int:
        return len(self._names)

    @property
    def num_episodes(self) -> int:
        """The number of committed episodes."""
        return len(self._names)

    @property
    def episode_lengths(self) -> tuple[int, ...]:
        """T of every episode, in order (read from the attributes, no arrays are loaded)."""
        return tuple(int(self._group(i).attrs["length"]) for i in range(len(self)))

    def _group(self, index: int) -> h5py.Group:
        if not 0 <= index < len(self._names):
            raise IndexError(f"episode {index} out of range; {self.path} has {len(self._names)} episodes.")
        return self._h5[DATA_GROUP][self._names[index]]

    def episode_attrs(self, index: int) -> dict[str, Any]:
        """Return the attributes of episode ``index`` (``viewpoints`` decoded from JSON), not its arrays."""
        attrs: dict[str, Any] = {}
        for name, value in self._group(index).attrs.items():
            if name == "viewpoints":
                attrs[name] = json.loads(value)
            elif isinstance(value, np.generic):
                attrs[name] = value.item()
            else:
                attrs[name] = value
        return attrs

    def episode(self, index: int, obs_keys: Sequence[str] | None = None) -> EpisodeData:
        """Load episode ``index`` into memory.

        Args:
            index: position of the episode, 0 ... ``len(self) - 1``.
            obs_keys: the observation keys to load (default: all of ``info.obs_keys``).

        Returns:
            The episode.

        Raises:
            DataError: if a key is not in the dataset or the stored data cannot be decoded.
        """
        group = self._group(index)
        keys = self.info.obs_keys if obs_keys is None else tuple(obs_keys)
        for key in keys:
            if key not in self.info.obs_keys:
                raise DataError(
                    f"{self.path} has no observation key `{key}`; it stores {', '.join(self.info.obs_keys)}."
                )
        try:
            obs = {key: group[OBS_GROUP][key][()] for key in keys}
            actions, rewards, sim_states = group[ACTIONS][()], group[REWARDS][()], group[SIM_STATES][()]
        except OSError as err:
            raise DataError(
                f"{self.path}: `{group.name}` cannot be read ({str(err).splitlines()[0]}); the file is "
                "damaged."
            ) from err
        attrs = self.episode_attrs(index)
        seed, success = int(attrs.pop("seed")), bool(attrs.pop("success"))
        attrs.pop("length")
        return EpisodeData(obs, actions, rewards, sim_states, seed=seed, success=success, attrs=attrs)

    def __iter__(self) -> Iterator[EpisodeData]:
        for index in range(len(self)):
            yield self.episode(index)

    def load_all(self, obs_keys: Sequence[str] | None = None) -> list[EpisodeData]:
        """Load every episode into memory (``obs_keys`` as in ``episode``)."""
        return [self.episode(index, obs_keys) for index in range(len(self))]

    def close(self) -> None:
        """Close the file."""
        self._h5.close()


def open_dataset(
    path: Path | str, *, task: str | None = None, image_size: int | None = None
) -> DatasetReader:
    """Open a dataset for reading and check that it is what the caller expects.

    Args:
        path: the dataset file.
        task: if given, the task the dataset must hold (a registry name).
        image_size: if given, the frame size the dataset must have.

    Returns:
        A lazy reader (use it as a context manager, or call ``close``).

    Raises:
        MissingFileError: if there is no file at ``path``.
        DataError: if the file is not HDF5, is damaged, is not an rrlfd dataset, is of a newer format
            version, misses a key, or does not match ``task`` / ``image_size``.
    """
    reader = DatasetReader(path)
    try:
        _check_request(reader.info, reader.path, task, image_size)
    except BaseException:
        reader.close()
        raise
    return reader
