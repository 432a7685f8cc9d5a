"""One expert episode per seed, recorded with every view (what ``rrlfd collect`` keeps or skips).

:class:`EpisodeRecorder` builds an env and its expert once and records the episode of a seed as the module
``rrlfd.data.collect`` describes (UR5 episodes go on after success until the script ends; Adroit runs to the
time limit; each step stores the observation before the action, the action, its reward and the simulator
state). The view helpers stack, describe and store the cameras of a recording; the ingesters and the Minari
export use them too.

Shapes: T steps, V viewpoints, S image size, D action dims, Z simulator state size.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rrlfd import keys as rk
from rrlfd.data.hdf5 import EpisodeData
from rrlfd.envs import get_task, make_env
from rrlfd.errors import ConfigError, DataError

_VIEWPOINT_SALT = 0x5EED_7135


@dataclass(frozen=True)
class Attempt:
    """The outcome of recording one seed.

    Args:
        seed: the reset seed.
        success: whether the episode is kept (successful at its last step).
        length: T, the number of recorded steps.
        episode: the recorded episode if it is kept, else ``None`` (failed episodes are not shipped back).
        reason: why a failed episode failed.
    """

    seed: int
    success: bool
    length: int
    episode: EpisodeData | None
    reason: str = ""


def viewpoints_to_attr(viewpoints: Sequence[Any]) -> list[dict[str, Any]]:
    """Turn UR5 ``Viewpoint`` objects (or camera names) into the JSON-able ``viewpoints`` attribute."""
    out: list[dict[str, Any]] = []
    for view in viewpoints:
        if isinstance(view, str):
            out.append({"camera": view})
        else:
            out.append({name: _jsonable(value) for name, value in dataclasses.asdict(view).items()})
    return out


def viewpoints_from_attr(attr: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Rebuild the UR5 ``Viewpoint`` objects of a ``viewpoints`` episode attribute.

    Raises:
        DataError: an entry is not a UR5 camera pose.
    """
    from rrlfd.envs.ur5 import Viewpoint

    views = []
    for entry in attr:
        try:
            values = dict(entry)
            values["target"] = tuple(float(v) for v in values["target"])
            views.append(Viewpoint(**values))
        except (KeyError, TypeError, ValueError) as err:
            raise DataError(f"the viewpoint {dict(entry)!r} is not a UR5 camera pose ({err}).") from err
    return views


def stack_views(env: gym.Env, obs: Mapping[str, np.ndarray], extra_views: Sequence[Any]) -> np.ndarray:
    """The frames of one step from every view: view 0 from ``obs``, the others rendered now.

    Args:
        env: the env, at the state of ``obs``.
        obs: the observation; its image is view 0.
        extra_views: the viewpoints of views 1 ... V - 1 (UR5 ``Viewpoint`` objects; empty for one view).

    Returns:
        uint8 [V, S, S] (depth) or [V, S, S, 3] (colour).
    """
    key = get_task(task_of(env)).image_key
    first = np.asarray(obs[key])[None]
    if not extra_views:
        return first.copy()
    others = env.unwrapped.render_views(list(extra_views), key)
    return np.concatenate([first, others])


def describe_camera(env: gym.Env) -> tuple[str, list[Any]]:
    """Return the ``camera`` root attribute of ``env`` and its view 0 (a ``Viewpoint`` or a camera name)."""
    raw = env.unwrapped
    if hasattr(raw, "default_viewpoint"):
        view = raw.default_viewpoint
        return json.dumps(viewpoints_to_attr([view])[0], sort_keys=True), [view]
    return str(raw.camera), [str(raw.camera)]


def eval_env_config(env: gym.Env) -> dict[str, Any]:
    """The ``make_env`` keyword arguments a policy trained on data from ``env`` must be evaluated with.

    The camera resolution and the camera (Adroit: its name; UR5: ``mime`` or ``workspace``); recording-only
    settings (``end_on_success=False``, the horizon) are left out.
    """
    raw = env.unwrapped
    config: dict[str, Any] = {"image_size": int(raw.config.image_size)}
    if get_task(task_of(env)).suite == "adroit":
        config["camera"] = str(raw.camera)
    else:
        config["camera"] = str(raw.config.camera)
    return config


def task_of(env: gym.Env) -> str:
    """The registry name of the task of an env built by ``make_env``."""
    if env.spec is None:
        raise ValueError("the env has no spec; build it with `rrlfd.envs.make_env`.")
    return get_task(env.spec.id).name


# -- recording -------------------------------------------------------------------------------------------


class EpisodeRecorder:
    """An env and its expert, built once, that record one episode per seed (see the module docstring).

    Args:
        task: the task.
        image_size: S (``None``: the env's default).
        num_views: V (UR5 only; Adroit needs 1).
        expert: the expert policy file (Adroit), ``None`` for a UR5 scripted expert.
        max_episode_steps: override of the horizon (``None``: the registry's).
        camera: the env's camera (``None``: the task's default).

    Raises:
        ConfigError, DataError, MissingFileError: the expert cannot be loaded for the task.
    """

    def __init__(
        self,
        task: str,
        *,
        image_size: int | None,
        num_views: int,
        expert: Path | None,
        max_episode_steps: int | None = None,
        camera: str | None = None,
    ) -> None:
        from rrlfd.experts import make_expert

        self.spec = get_task(task)
        if num_views > 1 and self.spec.suite != "ur5":
            raise ConfigError(f"task {self.spec.name!r} records one view; got {num_views} views.")
        self.num_views = num_views
        self.expert = make_expert(self.spec.name, expert)
        kwargs: dict[str, Any] = {} if image_size is None else {"image_size": image_size}
        if self.spec.suite == "ur5":
            # Recording goes on until the script ends (docs/original.md, pitfall 7).
            kwargs["end_on_success"] = False
        if max_episode_steps is not None:
            kwargs["max_episode_steps"] = max_episode_steps
        if camera is not None:
            kwargs["camera"] = camera
        self.env = make_env(self.spec.name, **kwargs)
        self.horizon = max_episode_steps or self.spec.max_episode_steps
        self.env_config = eval_env_config(self.env)
        self.image_size = int(self.env_config["image_size"])
        self.camera, self._view0 = describe_camera(self.env)

    def draw_viewpoints(self, seed: int) -> list[Any]:
        """The V viewpoints of the episode of ``seed``: the default camera, then V - 1 random ones."""
        if self.num_views == 1:
            return list(self._view0)
        rng = np.random.default_rng([seed, _VIEWPOINT_SALT])
        return list(self._view0) + self.env.unwrapped.sample_viewpoints(rng, self.num_views - 1)

    def record(self, seed: int) -> Attempt:
        """Roll out the expert from ``env.reset(seed=seed)`` and return the attempt (the episode if kept)."""
        env, expert, raw = self.env, self.expert, self.env.unwrapped
        obs, info = env.reset(seed=seed)
        expert.reset(env)
        viewpoints = self.draw_viewpoints(seed)
        keys = (self.spec.image_key, *self.spec.proprio_keys, *self.spec.full_state_keys)
        columns: dict[str, list[np.ndarray]] = {key: [] for key in keys}
        actions: list[np.ndarray] = []
        rewards: list[float] = []
        states: list[np.ndarray] = []
        success_any = False
        terminated = truncated = False
        while not (terminated or truncated):
            action = expert.act(obs)
            if getattr(expert, "finished", False):
                break  # the script is exhausted: the original stops here without recording
            states.append(raw.get_sim_state())
            columns[self.spec.image_key].append(stack_views(env, obs, viewpoints[1:]))
            for key in keys[1:]:
                columns[key].append(np.array(obs[key], dtype=np.float32))
            actions.append(np.asarray(action, dtype=np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(float(reward))
            success_any = success_any or bool(info.get(rk.INFO_SUCCESS_ANY, info[rk.INFO_SUCCESS]))
        length = len(actions)
        success = length > 0 and bool(info[rk.INFO_SUCCESS])
        if not success:
            failure = str(info.get(rk.INFO_FAILURE, "") or "")
            reason = failure or ("no steps" if length == 0 else "not successful at the last step")
            return Attempt(seed=seed, success=False, length=length, episode=None, reason=reason)
        episode = EpisodeData(
            obs={key: np.stack(values) for key, values in columns.items()},
            actions=np.stack(actions),
            rewards=np.asarray(rewards, dtype=np.float32),
            sim_states=np.stack(states),
            seed=seed,
            success=True,
            attrs={
                "success_any": success_any,
                "viewpoints": viewpoints_to_attr(viewpoints),
                "horizon": int(self.horizon),
                "source": "collect",
            },
        )
        return Attempt(seed=seed, success=True, length=length, episode=episode)

    def close(self) -> None:
        """Close the env."""
        self.env.close()


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"viewpoint value {value} is not finite.")
    return value


__all__ = [
    "Attempt",
    "EpisodeRecorder",
    "describe_camera",
    "eval_env_config",
    "stack_views",
    "task_of",
    "viewpoints_from_attr",
    "viewpoints_to_attr",
]
