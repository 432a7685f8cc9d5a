"""Write demonstration datasets in the HDF5 format of ``rrlfd.data.hdf5``, one whole episode at a time.

The writer buffers an episode in RAM and touches the file only to commit it (see the crash-safety paragraph
of ``rrlfd.data.hdf5``).

Shapes: T steps, V viewpoints, S image size, D action dims, Z simulator state size.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

import rrlfd
from rrlfd import keys as rk
from rrlfd.data.hdf5 import (
    _EPISODE_RE,
    ACTIONS,
    DATA_GROUP,
    EPISODE_PREFIX,
    FORMAT_VERSION,
    OBS_GROUP,
    PENDING_PREFIX,
    REWARDS,
    SIM_STATES,
    DatasetInfo,
    EpisodeData,
    _ClosesOnExit,
    _episode_names,
    _open_h5,
    _read_info,
)
from rrlfd.envs import TaskSpec, get_task
from rrlfd.errors import DataError

Compression = Literal["gzip", "lzf", "none"]
GZIP_LEVEL = 4
"""Level of the gzip filter (h5py's default)."""
FRAMES_PER_CHUNK = 16
"""Default number of frames in one HDF5 chunk of a frame dataset."""
_RGB_CHANNELS = 3
_VERSIONED_PACKAGES = ("numpy", "h5py", "torch", "gymnasium", "pybullet", "mujoco", "gymnasium-robotics")


def package_versions() -> dict[str, str]:
    """Return the versions of the packages that shape a dataset's contents (missing ones are left out)."""
    versions = {
        "python": platform.python_version(),
        "hdf5": h5py.version.hdf5_version,
        "rrlfd": rrlfd.__version__,
    }
    for name in _VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


class DatasetWriter(_ClosesOnExit):
    """Write a dataset episode by episode; each episode is committed whole or not at all.

    Stream steps with ``begin_episode``, ``add_step`` ... and ``end_episode``, or write a whole episode with
    ``add_episode``. Every input is checked before it is buffered, so bad input raises ``ValueError`` and
    leaves the file as it was. The layout (which keys, their sizes, the action and state sizes) is fixed by
    the first episode (or by the episodes already in the file when appending).

    Args:
        path: the dataset file.
        task: the task name (the registry gives the suite, image key and default observation keys).
        image_size: S, the size of the square frames.
        num_views: V, the number of camera viewpoints per step.
        camera: description of view 0.
        expert: what produces the actions.
        env_config: keyword arguments the env was built with (stored as JSON).
        obs_keys: the observation keys to store (default: the task's image key, proprioception and
            full-state keys); other keys of a step's observation are not stored.
        mode: ``"x"`` creates a new file (error if it exists), ``"w"`` overwrites, ``"a"`` appends to an
            existing dataset of the same task, image size, views and keys (or creates it); an appended
            file keeps its root attributes (``camera``, ``expert``, ``env_config`` are not changed).
        compression: filter of the frame datasets; gzip (level 4) gave the smallest files and the fastest
            reads in ``benchmarks/bc_loader_speed.md``.
        frames_per_chunk: frames per HDF5 chunk of the frame datasets (16: a chunk spans consecutive frames,
            so gzip also removes redundancy between them; 1 makes reading single frames cheapest).

    Raises:
        DataError: if ``mode="x"`` and the file exists, or an appended file does not match.
    """

    def __init__(
        self,
        path: Path | str,
        task: str,
        image_size: int,
        *,
        num_views: int = 1,
        camera: str = "default",
        expert: str = "",
        env_config: Mapping[str, Any] | None = None,
        obs_keys: Sequence[str] | None = None,
        mode: Literal["x", "w", "a"] = "x",
        compression: Compression = "gzip",
        frames_per_chunk: int = FRAMES_PER_CHUNK,
    ) -> None:
        if mode not in ("x", "w", "a"):
            raise ValueError(f"`mode` must be 'x', 'w' or 'a'; got {mode!r}.")
        self.path = Path(path)
        self.spec: TaskSpec = get_task(task)
        if min(image_size, num_views, frames_per_chunk) < 1:
            raise ValueError(
                f"`image_size`, `num_views` and `frames_per_chunk` must be positive; got {image_size}, "
                f"{num_views}, {frames_per_chunk}."
            )
        keys = (
            (self.spec.image_key, *self.spec.proprio_keys, *self.spec.full_state_keys)
            if obs_keys is None
            else tuple(obs_keys)
        )
        if not keys or keys[0] != self.spec.image_key or len(set(keys)) != len(keys):
            raise ValueError(
                f"`obs_keys` must start with the image key {self.spec.image_key!r} and have no repeats; "
                f"got {keys}."
            )
        self.image_size, self.num_views, self.obs_keys = image_size, num_views, keys
        if compression not in ("gzip", "lzf", "none"):
            raise ValueError(f"`compression` must be 'gzip', 'lzf' or 'none'; got {compression!r}.")
        self._filter = {"compression": None if compression == "none" else compression}
        if compression == "gzip":
            self._filter["compression_opts"] = GZIP_LEVEL
        self._frames_per_chunk = frames_per_chunk
        frame = (image_size, image_size) + ((_RGB_CHANNELS,) if self.spec.image_key == rk.RGB else ())
        self._frame_shape: tuple[int, ...] = (num_views, *frame)
        # Step layout: key -> shape of one step; fixed by the first step or the existing episodes.
        self._layout: dict[str, tuple[int, ...]] | None = None
        self._steps: list[tuple[dict[str, np.ndarray], np.ndarray, float, np.ndarray]] | None = None
        if mode == "a" and self.path.exists():
            self._h5 = _open_h5(self.path, "a")
            try:
                self._check_append(_read_info(self._h5, self.path))
            except BaseException:
                self._h5.close()
                raise
            for name in list(self._h5[DATA_GROUP]):
                if not _EPISODE_RE.match(name):
                    del self._h5[DATA_GROUP][name]  # an episode a killed writer did not commit
            self._h5.flush()
            names = _episode_names(self._h5)
            self._next_index = int(names[-1][len(EPISODE_PREFIX) :]) + 1 if names else 0
            if names:
                self._layout = self._stored_layout(names[-1])
        else:
            if mode == "x" and self.path.exists():
                raise DataError(
                    f"{self.path} already exists; pass mode='a' to add to it or mode='w' to overwrite it."
                )
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                self._h5 = h5py.File(self.path, "w")  # default libver on purpose (see rrlfd.data.hdf5)
            except OSError as err:
                raise DataError(f"cannot create {self.path}: {str(err).splitlines()[0]}.") from err
            self._write_root_attrs(camera, expert, dict(env_config or {}))
            self._next_index = 0

    def _write_root_attrs(self, camera: str, expert: str, env_config: dict[str, Any]) -> None:
        attrs = self._h5.attrs
        attrs["format_version"] = FORMAT_VERSION
        attrs["task"] = self.spec.name
        attrs["suite"] = self.spec.suite
        attrs["image_key"] = self.spec.image_key
        attrs["image_size"] = self.image_size
        attrs["num_views"] = self.num_views
        attrs["camera"] = camera
        attrs["expert"] = expert
        attrs["obs_keys"] = json.dumps(list(self.obs_keys))
        attrs["env_config"] = json.dumps(env_config, sort_keys=True, default=str)
        attrs["package_versions"] = json.dumps(package_versions(), sort_keys=True)
        attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        attrs["rrlfd_version"] = rrlfd.__version__
        self._h5.create_group(DATA_GROUP)
        self._h5.flush()

    def _check_append(self, info: DatasetInfo) -> None:
        ours = (self.spec.name, self.image_size, self.num_views, self.obs_keys)
        theirs = (info.task, info.image_size, info.num_views, info.obs_keys)
        for what, mine, stored in zip(
            ("task", "image size", "number of views", "list of observation keys"), ours, theirs, strict=True
        ):
            if mine != stored:
                raise DataError(
                    f"cannot append to {self.path}: its {what} is {stored!r}, not {mine!r}; write to a new "
                    "file or match the existing dataset."
                )

    def _stored_layout(self, name: str) -> dict[str, tuple[int, ...]]:
        group = self._h5[DATA_GROUP][name]
        layout = {key: tuple(group[OBS_GROUP][key].shape[1:]) for key in self.obs_keys}
        layout[ACTIONS] = tuple(group[ACTIONS].shape[1:])
        layout[SIM_STATES] = tuple(group[SIM_STATES].shape[1:])
        return layout

    @property
    def num_episodes(self) -> int:
        """The number of committed episodes in the file."""
        return len(_episode_names(self._h5))

    # Streaming.

    def begin_episode(self) -> None:
        """Start buffering a new episode (an uncommitted one is discarded)."""
        self._steps = []

    def add_step(
        self, obs: Mapping[str, np.ndarray], action: np.ndarray, reward: float, sim_state: np.ndarray
    ) -> None:
        """Buffer one step: the observation seen before ``action``, the reward it earned and the sim state.

        Args:
            obs: observation dict; the image is uint8 [V, S, S(, 3)] (or [S, S(, 3)] when V = 1), the other
                stored keys are 1-D float arrays.
            action: [D] the action taken.
            reward: the reward of the step.
            sim_state: [Z] the simulator state at ``obs``.

        Raises:
            RuntimeError: if no episode was begun.
            ValueError: if a key is missing or an array has the wrong shape, dtype or non-finite values.
        """
        if self._steps is None:
            raise RuntimeError("call `begin_episode()` before `add_step()`.")
        step_obs: dict[str, np.ndarray] = {}
        for key in self.obs_keys:
            if key not in obs:
                raise ValueError(f"observation has no key {key!r}; it has {sorted(obs)}.")
            step_obs[key] = self._check_obs(key, np.asarray(obs[key]))
        action_arr = self._check_vector(ACTIONS, action, np.float32)
        state_arr = self._check_vector(SIM_STATES, sim_state, np.float64)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite; got {reward}.")
        self._steps.append((step_obs, action_arr, float(reward), state_arr))

    def end_episode(self, *, seed: int, success: bool, **attrs: Any) -> int:
        """Commit the buffered episode to the file and return its index.

        Args:
            seed: the env's reset seed.
            success: the task was solved at the last step.
            **attrs: optional attributes (``success_any``, ``recorded_success``, ``source``, ``viewpoints``,
                others of type str/int/float/bool).

        Raises:
            RuntimeError: if no episode was begun.
            ValueError: if the episode has no steps or an attribute has a bad type.
        """
        if self._steps is None:
            raise RuntimeError("call `begin_episode()` and `add_step()` before `end_episode()`.")
        steps = self._steps
        if not steps:
            raise ValueError("cannot commit an episode with no steps; call `add_step()` first.")
        self._check_attrs(attrs)
        obs = {key: np.stack([s[0][key] for s in steps]) for key in self.obs_keys}
        episode = EpisodeData(
            obs=obs,
            actions=np.stack([s[1] for s in steps]),
            rewards=np.asarray([s[2] for s in steps], dtype=np.float32),
            sim_states=np.stack([s[3] for s in steps]),
            seed=seed,
            success=success,
            attrs=attrs,
        )
        index = self._commit(episode)
        self._steps = None
        return index

    def discard_episode(self) -> None:
        """Drop the buffered episode without writing it."""
        self._steps = None

    def add_episode(self, episode: EpisodeData) -> int:
        """Check and commit a whole episode and return its index (bad input: ``ValueError``, no write).

        Frames may be [T, V, S, S(, 3)], or [T, S, S(, 3)] when V = 1.

        Raises:
            RuntimeError: if an episode is being streamed.
            ValueError: as ``add_step`` and ``end_episode``, or if the arrays have different numbers of rows.
        """
        if self._steps is not None:
            raise RuntimeError(
                "an episode is being streamed; call `end_episode()` or `discard_episode()` first."
            )
        length = episode.length
        rows = {name: len(values) for name, values in episode.obs.items()}
        rows.update({REWARDS: len(episode.rewards), SIM_STATES: len(episode.sim_states)})
        if any(count != length for count in rows.values()):
            raise ValueError(f"every array needs one row per action ({length}); got rows {rows}.")
        self.begin_episode()
        try:
            for t in range(length):
                step_obs = {key: values[t] for key, values in episode.obs.items()}
                self.add_step(step_obs, episode.actions[t], float(episode.rewards[t]), episode.sim_states[t])
            return self.end_episode(seed=episode.seed, success=episode.success, **episode.attrs)
        finally:
            self._steps = None

    # Checks.

    def _check_obs(self, key: str, value: np.ndarray) -> np.ndarray:
        if key == self.spec.image_key:
            if self.num_views == 1 and value.shape == self._frame_shape[1:]:
                value = value[None]
            if value.shape != self._frame_shape or value.dtype != np.uint8:
                want = list(self._frame_shape)
                raise ValueError(
                    f"frames {key!r}: expected uint8 {want}, got {value.dtype} {list(value.shape)}."
                )
            return value.copy()  # the env may reuse its frame buffer
        return self._check_vector(key, value, np.float32)

    def _expected_shape(self, name: str) -> tuple[int, ...] | None:
        """The shape of one step of ``name``: from the dataset's layout, else the episode's first step."""
        if self._layout is not None:
            return self._layout[name]
        if not self._steps:
            return None
        step_obs, action, _, sim_state = self._steps[0]
        return {
            **{key: value.shape for key, value in step_obs.items()},
            ACTIONS: action.shape,
            SIM_STATES: sim_state.shape,
        }[name]

    def _check_vector(self, name: str, value: Any, dtype: type[np.floating]) -> np.ndarray:
        arr = np.asarray(value)
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name}: expected a 1-D numeric array, got {arr.dtype} {list(arr.shape)}.")
        if name == ACTIONS and arr.shape[0] != self.spec.action_dim:
            raise ValueError(f"{name}: expected shape [{self.spec.action_dim}], got {list(arr.shape)}.")
        expected = self._expected_shape(name)
        if expected is not None and arr.shape != expected:
            raise ValueError(f"{name}: expected shape {list(expected)}, got {list(arr.shape)}.")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name}: values must be finite; got {arr}.")
        return arr.astype(dtype)

    @staticmethod
    def _check_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
        checked: dict[str, Any] = {}
        for name, value in attrs.items():
            if name in ("seed", "length", "success"):
                raise ValueError(
                    f"attribute {name!r} is set by the writer; pass it as an argument, not in attrs."
                )
            if name == "viewpoints":
                try:
                    checked[name] = json.dumps(value, sort_keys=True)
                except TypeError as err:
                    raise ValueError(f"attribute 'viewpoints' must be JSON-serializable; {err}.") from err
            elif name in ("success_any", "recorded_success"):
                checked[name] = bool(value)
            elif isinstance(value, (str, bool, int, float, np.generic)):
                checked[name] = value
            else:
                raise ValueError(
                    f"attribute {name!r} must be a str, int, float or bool; got {type(value).__name__}."
                )
        return checked

    # Writing.

    def _commit(self, episode: EpisodeData) -> int:
        attrs = self._check_attrs(episode.attrs)
        index = self._next_index
        data = self._h5[DATA_GROUP]
        pending = f"{PENDING_PREFIX}{index}"
        try:
            group = data.create_group(pending)
            obs_group = group.create_group(OBS_GROUP)
            for key, values in episode.obs.items():
                if key == self.spec.image_key:
                    chunks = (min(self._frames_per_chunk, len(values)), 1, *values.shape[2:])
                    obs_group.create_dataset(key, data=values, chunks=chunks, **self._filter)
                else:
                    obs_group.create_dataset(key, data=values)
            group.create_dataset(ACTIONS, data=episode.actions)
            group.create_dataset(REWARDS, data=episode.rewards)
            group.create_dataset(SIM_STATES, data=episode.sim_states)
            group.attrs["seed"] = int(episode.seed)
            group.attrs["length"] = episode.length
            group.attrs["success"] = bool(episode.success)
            for name, value in attrs.items():
                group.attrs[name] = value
            self._h5.flush()
            data.move(pending, f"{EPISODE_PREFIX}{index}")
            self._h5.flush()
        except BaseException:
            if pending in data:
                del data[pending]
            raise
        if self._layout is None:
            self._layout = {key: values.shape[1:] for key, values in episode.obs.items()}
            self._layout.update(
                {ACTIONS: episode.actions.shape[1:], SIM_STATES: episode.sim_states.shape[1:]}
            )
        self._next_index += 1
        return index

    def close(self) -> None:
        """Close the file (a buffered, uncommitted episode is dropped)."""
        self._steps = None
        if self._h5.id.valid:
            self._h5.close()
