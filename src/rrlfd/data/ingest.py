"""Ingest the hand_dapg human demos (``rrlfd ingest hand-dapg``) by replaying them in our Adroit envs.

The hand_dapg format (``dapg/demonstrations/{task}-v0_demos.pickle``, Rajeswaran et al. 2018) is a pickled
list of dicts, one per demo: ``observations`` [T, O] (the D4RL v0 state vector), ``actions`` [T, D],
``rewards`` [T] (the v0 shaped reward) and ``init_state_dict`` (``qpos``, ``qvel`` and the task's object
keys, e.g. Door's ``door_body_pos``). The file is read with :class:`HandDapgUnpickler`, which resolves only
the globals numpy needs to rebuild arrays; any other global (which could run code) is refused with a
``DataError``.

Each demo is replayed as RRLfD's ``render_adroit_demos.py`` did (docs/original.md §1.3): the env is
reset (seed = the demo's index in the file; the state then comes entirely from ``init_state_dict``), and the
recorded actions are applied open loop, **all of them**: the demos are 223-300 steps long while the env's
horizon is 200 (Pen 100), so the replay steps the unwrapped env, past the time limit. Stored per step: the
replayed observation seen before the action (frames rendered by our env), the recorded action (as float32,
which is also what is replayed, so the file reproduces the replay exactly; hand_dapg actions reach about
+-1.37, the env clips them to [-1, 1]), the replayed env's reward (sparse: 1 while DAPG success holds) and the
simulator state.

Every episode stores its replayed success (``success``: DAPG's rule at the last step, ``success_any``: the
goal at some step) and its recorded success (``recorded_success``, ``recorded_success_any``), computed from
the recorded observations or rewards with the v0 layout (D4RL ``{task}_v0.py``), counted over the recorded
steps with the same DAPG threshold (more than 25 goal steps, Pen 20):

| task | goal at a recorded step | from |
|---|---|---|
| door | hinge angle ``obs[28]`` >= 1.35 rad | observations |
| hammer | reward > 50 (see below) | rewards |
| pen | ``|obs[39:42]|`` < 0.075 and ``obs[33:36] . obs[36:39]`` > 0.95 | observations |
| relocate | ``|obs[36:39]|`` < 0.1 | observations |

(Pen: ``obs[39:42]`` is the pen's position minus the goal's, ``obs[33:36]`` and ``obs[36:39]`` the pen's and
the goal's unit directions. Relocate: ``obs[36:39]`` is the ball's position minus the target's. Hammer's v0
observation holds the nail but not its goal, so the rule reads the reward: v0 adds 75 exactly when the nail is
within 1 cm of its goal, and its other terms sum to at most 2 + 25 = 27; on DAPG expert rollouts the goal
steps score at least 101 and the others at most 2.)

Observation t is the state before action t, so the recorded count covers the initial state and the states
after actions 0 ... T-2 (the state after the last action is not recorded); the hammer count covers the
rewards of all T steps. The replayed counts cover the states after each of the T actions. The v1 state
observation (our ``full_state``) has the v0 layout, which ``tests/data/test_ingest.py`` checks against the
env's own goal test on expert rollouts of every task. ``replay_initial_obs_error`` and
``replay_max_obs_error`` record the largest absolute difference between the replayed ``full_state`` and the
recorded observation (first step, whole episode): the demos start from hand poses that ``init_state_dict``
does not hold, and open-loop replay under today's MuJoCo (not the recording's mujoco_py) drifts.

Shapes: T steps, O recorded observation size, D action dims, S image size, Z simulator state size.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd.data._replay import (
    IngestOptions,
    IngestSummary,
    Recorded,
    Replay,
    StateCorrection,
    check_image_size,
    check_indices,
    check_new_output,
    finished_ingestion,
    note_obs_error,
    replay_actions,
    write_replays,
)
from rrlfd.envs import TaskSpec, get_task
from rrlfd.errors import ConfigError, DataError
from rrlfd.safe_pickle import SafeUnpickler

HUMAN_EXPERT = "human"
"""The ``expert`` root attribute of datasets ingested from the hand_dapg human demos."""

# The D4RL v0 observation layout (door_v0.py, pen_v0.py, relocate_v0.py) and goal thresholds.
_DOOR_HINGE_INDEX = 28
_DOOR_OPEN_ANGLE = 1.35
_PEN_DIRECTION = slice(33, 36)
_PEN_GOAL_DIRECTION = slice(36, 39)
_PEN_TO_GOAL = slice(39, 42)
_PEN_GOAL_DISTANCE = 0.075
_PEN_GOAL_SIMILARITY = 0.95
_BALL_TO_TARGET = slice(36, 39)
_BALL_GOAL_DISTANCE = 0.1
# hammer_v0.py: +75 when the nail is within 1 cm of the goal; without it the reward is at most 2 + 25 = 27.
_HAMMER_GOAL_REWARD = 50.0

_ARRAY_GLOBALS: dict[tuple[str, str], tuple[str, str]] = {
    ("numpy", "ndarray"): ("numpy", "ndarray"),
    ("numpy", "dtype"): ("numpy", "dtype"),
    ("_codecs", "encode"): ("_codecs", "encode"),  # protocol-2 pickles build array bytes with it
    **{
        (f"numpy.{core}.{module}", name): (f"numpy._core.{module}", name)
        for core in ("core", "_core")
        for module, name in (
            ("multiarray", "_reconstruct"),
            ("multiarray", "scalar"),
            ("numeric", "_frombuffer"),
        )
    },
}
"""Globals a pickle of numpy arrays may name (old ``numpy.core`` paths map to ``numpy._core``)."""


class HandDapgUnpickler(SafeUnpickler):
    """A ``SafeUnpickler`` that resolves only the globals that rebuild numpy arrays and scalars."""

    kind = "hand_dapg demo"
    missing = "no hand_dapg demo file at {path}; check the path."
    read_errors = (IndexError,)

    def find_class(self, module: str, name: str) -> Any:
        """Return ``module.name`` if it is a numpy array-reconstruction global, or refuse it."""
        target = _ARRAY_GLOBALS.get((module, name))
        if target is None:
            raise DataError(
                f"refusing to unpickle the global {module}.{name}: a hand_dapg demo file holds only numpy "
                "arrays, so this file is not one (only load pickles you trust)."
            )
        return getattr(importlib.import_module(target[0]), target[1])


@dataclass(frozen=True)
class HandDapgDemo:
    """One recorded demo of a hand_dapg file.

    Args:
        observations: [T, O] the recorded (v0) state observations.
        actions: [T, D] the recorded actions.
        rewards: [T] the recorded v0 rewards, or ``None`` if the file has none.
        init_state_dict: the initial simulator state (``qpos``, ``qvel`` and the task's object keys).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray | None
    init_state_dict: dict[str, np.ndarray]

    @property
    def length(self) -> int:
        """T, the number of recorded steps."""
        return int(self.actions.shape[0])


def load_hand_dapg_demos(path: Path | str) -> list[HandDapgDemo]:
    """Read a hand_dapg demo pickle safely.

    Args:
        path: the ``{task}-v0_demos.pickle`` file.

    Returns:
        The demos, in file order.

    Raises:
        MissingFileError: the file does not exist.
        DataError: the file is not such a pickle, names a forbidden global, or a demo is malformed.
    """
    path = Path(path)
    raw = HandDapgUnpickler.load_file(path)
    if not isinstance(raw, (list, tuple)) or not raw:
        raise DataError(
            f"{path} holds a {type(raw).__name__}, not a non-empty list of demo dicts; is it a hand_dapg "
            "`*_demos.pickle` file?"
        )
    return [_parse_demo(entry, path, index) for index, entry in enumerate(raw)]


def _parse_demo(entry: Any, path: Path, index: int) -> HandDapgDemo:
    where = f"{path} demo {index}"
    if not isinstance(entry, Mapping):
        raise DataError(f"{where} is a {type(entry).__name__}, not a dict; is this a hand_dapg demo file?")
    missing = [key for key in ("observations", "actions", "init_state_dict") if key not in entry]
    if missing:
        raise DataError(
            f"{where} lacks {', '.join(missing)}; hand_dapg demos have observations, actions, "
            "rewards and init_state_dict."
        )
    try:
        observations = np.asarray(entry["observations"], dtype=np.float64)
        actions = np.asarray(entry["actions"], dtype=np.float64)
        rewards = None if entry.get("rewards") is None else np.asarray(entry["rewards"], dtype=np.float64)
        state = {
            str(key): np.asarray(value, dtype=np.float64) for key, value in entry["init_state_dict"].items()
        }
    except (TypeError, ValueError, AttributeError) as err:
        raise DataError(f"{where} has non-numeric arrays ({err}).") from err
    length = actions.shape[0] if actions.ndim == 2 else -1
    if length < 1 or observations.ndim != 2 or observations.shape[0] != length:
        raise DataError(
            f"{where}: expected observations [T, O] and actions [T, D] with T >= 1; got "
            f"{list(observations.shape)} and {list(actions.shape)}."
        )
    if rewards is not None and rewards.shape != (length,):
        raise DataError(f"{where}: expected rewards [{length}]; got {list(rewards.shape)}.")
    if not (np.isfinite(actions).all() and np.isfinite(observations).all()):
        raise DataError(f"{where} has non-finite observations or actions.")
    return HandDapgDemo(observations, actions, rewards, state)


def success_threshold(task: str) -> int:
    """DAPG's success threshold of an Adroit task: the goal must hold on more than this many steps."""
    spec = _adroit(task)
    module, name = spec.entry_point.split(":")
    return int(getattr(importlib.import_module(module), name).success_threshold)


def recorded_goal_flags(task: str, observations: np.ndarray, rewards: np.ndarray | None) -> np.ndarray | None:
    """Whether the goal held at each recorded step of a v0 demo (the rules of the module docstring).

    Args:
        task: an Adroit task.
        observations: [T, O] recorded v0 observations.
        rewards: [T] recorded v0 rewards, or ``None``.

    Returns:
        [T] bool, or ``None`` when the rule needs rewards and there are none.

    Raises:
        DataError: the observations are too short for the task's v0 layout.
    """
    name = _adroit(task).name
    needed = {"door": _DOOR_HINGE_INDEX + 1, "pen": _PEN_TO_GOAL.stop, "relocate": _BALL_TO_TARGET.stop}
    if name in needed and observations.shape[1] < needed[name]:
        raise DataError(
            f"{name} observations have {observations.shape[1]} values; the v0 layout needs at least "
            f"{needed[name]} to tell success."
        )
    if name == "door":
        return observations[:, _DOOR_HINGE_INDEX] >= _DOOR_OPEN_ANGLE
    if name == "pen":
        distance = np.linalg.norm(observations[:, _PEN_TO_GOAL], axis=1)
        similarity = np.sum(observations[:, _PEN_DIRECTION] * observations[:, _PEN_GOAL_DIRECTION], axis=1)
        return (distance < _PEN_GOAL_DISTANCE) & (similarity > _PEN_GOAL_SIMILARITY)
    if name == "relocate":
        return np.linalg.norm(observations[:, _BALL_TO_TARGET], axis=1) < _BALL_GOAL_DISTANCE
    return None if rewards is None else rewards > _HAMMER_GOAL_REWARD


def dapg_success(task: str, goal_flags: np.ndarray) -> tuple[bool, bool]:
    """DAPG's rule on goal flags [T]: (goal on more than the threshold of steps, goal at some step)."""
    count = int(np.count_nonzero(goal_flags))
    return count > success_threshold(task), count > 0


@dataclass(frozen=True)
class HandDapgIngestOptions(IngestOptions):
    """The options of ``ingest_hand_dapg`` as given, which are the flags of ``rrlfd ingest hand-dapg``.

    ``HandDapgIngestConfig`` checks them.

    Args:
        source: The hand_dapg `{task}-v0_demos.pickle` file.
        task: The Adroit task of the demos (door, hammer, pen, relocate).
        out: The HDF5 dataset to create (it must not exist).
        image_size: Camera resolution (default: the env's, 128).
        camera: Camera name (default: the task's, `vil_camera`; Pen `fixed`).
        only_successful: Keep only the demos whose replay succeeds by DAPG's rule (default: keep all, as the
            paper's BC did).
        demos: Indices of the demos to ingest (default: all).
        resume: If OUT already holds this ingestion, report it and stop (a rerun, as `rrlfd sweep` does).
    """

    demos: tuple[int, ...] = ()


@dataclass(frozen=True)
class HandDapgIngestConfig(HandDapgIngestOptions):
    """What ``ingest_hand_dapg`` converts: the options, checked (the task must be an Adroit task).

    Raises:
        ConfigError: an option is invalid.
    """

    def __post_init__(self) -> None:
        _adroit(self.task)
        check_image_size(self.image_size)
        check_indices("demos", self.demos)


def ingest_hand_dapg(config: HandDapgIngestConfig, *, progress: bool = True) -> IngestSummary:
    """Replay hand_dapg demos in our env, render them and write them to a new dataset.

    Args:
        config: what to convert.
        progress: show a tqdm progress bar on stderr.

    Returns:
        The summary (``demos``: the demos replayed; ``episodes``: those stored).

    Raises:
        MissingFileError: the source does not exist.
        DataError: the source is not a hand_dapg pickle, does not fit the task, or ``out`` exists.
        ConfigError: a demo index is out of range.
    """
    start = time.perf_counter()
    spec = _adroit(config.task)
    resuming = config.resume and Path(config.out).exists()
    if not resuming:
        check_new_output(config.out)
    demos = load_hand_dapg_demos(config.source)
    indices = _demo_indices(config, spec, demos)
    source_name = Path(config.source).name
    if resuming:
        return finished_ingestion(config, spec, source_name, len(indices))

    def replay_one(env: gym.Env, index: int) -> tuple[Replay, Recorded | None]:
        return _replay_demo(env, spec, demos[index], index, source_name)

    return write_replays(
        config,
        spec,
        indices,
        replay_one,
        expert=HUMAN_EXPERT,
        desc=f"ingest {spec.name}",
        unit="demo",
        start=start,
        progress=progress,
    )


def _demo_indices(config: HandDapgIngestConfig, spec: TaskSpec, demos: Sequence[HandDapgDemo]) -> list[int]:
    """The demos to ingest, checked against the file (indices in range, actions of the task's size)."""
    indices = list(config.demos) or list(range(len(demos)))
    if max(indices) >= len(demos):
        raise ConfigError(
            f"{config.source} has {len(demos)} demos (indices 0-{len(demos) - 1}); got `--demos` "
            f"{list(config.demos)}."
        )
    for index in indices:
        if demos[index].actions.shape[1] != spec.action_dim:
            raise DataError(
                f"{config.source} demo {index} has {demos[index].actions.shape[1]}-d actions, but "
                f"{spec.name} has {spec.action_dim}; is it a demo file of another task?"
            )
    return indices


def _replay_demo(
    env: gym.Env, spec: TaskSpec, demo: HandDapgDemo, index: int, source_name: str
) -> tuple[Replay, Recorded | None]:
    """Replay demo ``index`` from its initial state, with its recorded success and the replay's drift."""
    flags = recorded_goal_flags(spec.name, demo.observations, demo.rewards)
    recorded = None if flags is None else dapg_success(spec.name, flags)
    attrs: dict[str, Any] = {"source": f"{source_name}#{index}"}
    if recorded is not None:
        attrs.update(recorded_success=recorded[0], recorded_success_any=recorded[1])
    replay = replay_actions(
        env,
        demo.actions,
        seed=index,
        options={"initial_state_dict": demo.init_state_dict},
        attrs=attrs,
    )
    note_obs_error(replay, demo.observations)
    return replay, recorded


def _adroit(task: str) -> TaskSpec:
    spec = get_task(task)
    if spec.suite != "adroit":
        raise ConfigError(
            f"hand_dapg demos are Adroit demos; got task {spec.name!r}, pass door, hammer, pen or relocate."
        )
    return spec


__all__ = [
    "HUMAN_EXPERT",
    "HandDapgDemo",
    "HandDapgIngestConfig",
    "HandDapgIngestOptions",
    "HandDapgUnpickler",
    "IngestSummary",
    "Replay",
    "StateCorrection",
    "check_new_output",
    "dapg_success",
    "ingest_hand_dapg",
    "load_hand_dapg_demos",
    "recorded_goal_flags",
    "replay_actions",
    "success_threshold",
]
