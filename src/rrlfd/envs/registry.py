"""The task registry: every task rrlfd knows, its observation/action layout, and ``make_env``.

Tasks are registered with Gymnasium too (ids such as ``rrlfd/UR5Pick-v0``), so ``gym.make`` works as well;
``make_env`` adds the shared wrappers (frame stacking) that the policies expect.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import gymnasium as gym

from rrlfd.errors import ConfigError

Suite = Literal["ur5", "adroit"]


@dataclass(frozen=True)
class TaskSpec:
    """What the rest of the library needs to know about a task, without building its env.

    Args:
        name: the short name used on the command line (``pick``, ``door``, ...).
        suite: which simulator suite the task belongs to.
        gym_id: the Gymnasium id the task is registered under.
        entry_point: ``"module:callable"`` that builds the raw env (imported lazily).
        image_key: the observation key of the camera frames the policies use.
        proprio_keys: the proprioception keys, in the order they are concatenated (the spec's ROBOT features).
        full_state_keys: the extra keys of the "full state" setting (object positions, ...).
        action_dim: size of the flat action vector.
        gripper_index: index of the gripper command in the action (``None`` if there is no binary gripper).
        max_episode_steps: the horizon (truncation).
        description: one line for ``rrlfd envs``.
    """

    name: str
    suite: Suite
    gym_id: str
    entry_point: str
    image_key: str
    proprio_keys: tuple[str, ...]
    full_state_keys: tuple[str, ...]
    action_dim: int
    gripper_index: int | None
    max_episode_steps: int
    description: str = ""


TASKS: dict[str, TaskSpec] = {}

F = TypeVar("F", bound=Callable[..., Any])


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to ``TASKS`` and register its Gymnasium id; returns the spec."""
    if spec.name in TASKS:
        raise ValueError(f"task {spec.name!r} is already registered.")
    TASKS[spec.name] = spec
    if spec.gym_id not in gym.registry:
        gym.register(id=spec.gym_id, entry_point=spec.entry_point, max_episode_steps=spec.max_episode_steps)
    return spec


def get_task(name: str) -> TaskSpec:
    """Look up a task by its short name (or its Gymnasium id).

    Raises:
        ConfigError: for an unknown task; the message lists the known ones.
    """
    if name in TASKS:
        return TASKS[name]
    for spec in TASKS.values():
        if spec.gym_id == name:
            return spec
    raise ConfigError(f"unknown task {name!r}; choose one of: {', '.join(sorted(TASKS))}.")


def stage_names(task: str) -> tuple[str, ...]:
    """The task's stages in the order an episode reaches them (``UR5Env.stages``); () for a task without."""
    module, name = get_task(task).entry_point.split(":")
    return tuple(getattr(getattr(importlib.import_module(module), name), "stages", ()))


def make_env(task: str, *, frame_stack: int | None = None, **kwargs: Any) -> gym.Env:
    """Build the env of ``task`` with Gymnasium's standard wrappers (time limit, order and API checks).

    Args:
        task: a task name from ``TASKS`` (``pick``, ``bowl``, ``push``, ``door``, ...).
        frame_stack: if given, stack the last ``frame_stack`` camera frames (the first frame is repeated at
            the start of an episode, as in the original).
        **kwargs: passed to the task's env constructor (``image_size``, ``reward``, ...).

    Returns:
        The env.
    """
    spec = get_task(task)
    env = gym.make(spec.gym_id, **kwargs)
    if frame_stack is not None:
        from rrlfd.envs.wrappers import FrameStack

        env = FrameStack(env, num_frames=frame_stack, keys=(spec.image_key,))
    return env
