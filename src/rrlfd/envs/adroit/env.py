"""The shared Adroit env: a Gymnasium-Robotics ``AdroitHand*-v1`` simulation behind rrlfd's observation dict.

:class:`AdroitEnv` owns one v1 env (built directly, without its 200-step time limit or its reward) and adds
what RRLfD's ``visual-{task}-v0`` envs had (docs/original.md §3.3, §3.4):

* observations ``rgb`` uint8 [S, S, 3] from a fast offscreen renderer (:mod:`.rendering`), the ROBOT features
  ``qpos``, ``qvel``, ``palm_pos``, ``tactile`` as the task subclass lays them out, and ``full_state``, the v1
  env's own state vector (what the DAPG experts read), all float32;
* DAPG's success rule (:class:`DapgSuccessCounter`): an episode succeeds once the per-step goal has held on
  more than 25 steps (Pen 20). The sparse reward is 1.0 on every step where that holds; ``end_on_success``
  ends the episode there instead. ``reward="dense"`` adds DAPG's v0 shaped reward with its original sign
  (the v1 dense rewards of Door, Hammer and Relocate have it flipped, Gymnasium-Robotics PR #220);
* the full simulator state as one float64 vector (:meth:`AdroitEnv.get_sim_state` / ``set_sim_state``) for
  re-rendering recorded episodes, and ``reset(options={"initial_state_dict": ...})`` for hand_dapg demos.

After each step the env calls ``mj_forward``, so that every observation (sites, touch sensors, camera frame)
is a function of the current simulator state. v1 reads sites and sensors right after ``mj_step``, when
MuJoCo's derived quantities still describe the state one 2 ms substep earlier (up to 0.01 in Door's
observation). The extra forward pass does not change the dynamics (trajectories stay bit-identical), and it
is what makes ``set_sim_state(s); get_obs()`` reproduce the observation recorded at ``s`` exactly. The goal
test and the shaped reward are computed from the same current state.

The v1 env is used for its model, action scaling and state observation (``_get_obs``, ``set_env_state``,
``_state_space``: internals of the pinned gymnasium-robotics 1.4.2); its reward and ``info`` are ignored.

Shapes: S image size; the observation sizes per task are in :mod:`.tasks`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from rrlfd import keys as rk
from rrlfd.envs.adroit.rendering import FastRenderer
from rrlfd.errors import ConfigError, DataError
from rrlfd.utils import check_shape

Observation = dict[str, np.ndarray]
RewardKind = Literal["sparse", "dense"]

DEFAULT_IMAGE_SIZE = 128
"""The original's camera resolution (use 84 for fast runs, 64 in tests)."""
_DEFAULT_RENDER_SIZE = 128  # ``render()`` frame size of a state-only env
_RENDER_FPS = 100  # control step: 5 substeps of 2 ms
_GRASP_SITE = "S_grasp"
_INITIAL_STATE_OPTION = "initial_state_dict"
# The simulator state that determines the next step and the observation: everything MuJoCo integrates, the
# controls, and the constraint solver's warm start (an iterative solve started elsewhere may stop at slightly
# different contact forces, hence touch readings; it costs nv = 30-36 floats per saved state).
_SIM_STATE_SPEC = (
    mujoco.mjtState.mjSTATE_TIME
    | mujoco.mjtState.mjSTATE_QPOS
    | mujoco.mjtState.mjSTATE_QVEL
    | mujoco.mjtState.mjSTATE_ACT
    | mujoco.mjtState.mjSTATE_WARMSTART
    | mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)


@dataclass(frozen=True)
class AdroitEnvConfig:
    """Options of the Adroit envs (the keyword arguments of ``make_env("door", ...)``).

    Args:
        image_size: camera resolution S (``rgb`` is [S, S, 3]); ``None`` builds a state-only env that never
            renders observations.
        camera: camera name; ``None`` takes the task's default (``vil_camera``, Pen ``fixed``).
        reward: ``sparse`` pays 1.0 on each step where DAPG success holds; ``dense`` adds
            ``dense_reward_multiplier`` times DAPG's shaped reward.
        dense_reward_multiplier: weight of the shaped reward with ``reward="dense"``.
        end_on_success: terminate the episode on the step where DAPG success first holds.
        render_size: frame size of ``render()`` with ``render_mode="rgb_array"``; ``None``: ``image_size``
            (128 for a state-only env).
    """

    image_size: int | None = DEFAULT_IMAGE_SIZE
    camera: str | None = None
    reward: RewardKind = "sparse"
    dense_reward_multiplier: float = 1.0
    end_on_success: bool = False
    render_size: int | None = None

    def __post_init__(self) -> None:
        for name in ("image_size", "render_size"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"`{name}` must be a positive number of pixels or None; got {value!r}.")
        if self.reward not in ("sparse", "dense"):
            raise ConfigError(f"`reward` must be 'sparse' or 'dense'; got {self.reward!r}.")
        if not math.isfinite(self.dense_reward_multiplier):
            raise ConfigError(
                f"`dense_reward_multiplier` must be a finite number; got {self.dense_reward_multiplier!r}."
            )


class DapgSuccessCounter:
    """DAPG's ``evaluate_success`` rule, kept step by step.

    An episode counts as solved once the goal has been achieved on more than ``threshold`` steps (not
    necessarily consecutive): 25 for Door, Hammer and Relocate, 20 for Pen (D4RL ``*_v0.py``).

    Args:
        threshold: the number of goal steps that must be exceeded.
    """

    def __init__(self, threshold: int) -> None:
        if threshold < 0:
            raise ValueError(f"`threshold` must be non-negative; got {threshold}.")
        self.threshold = threshold
        self.num_goal_steps = 0

    def reset(self) -> None:
        """Start a new episode."""
        self.num_goal_steps = 0

    def update(self, goal_achieved: bool) -> bool:
        """Count one step and return whether the episode has succeeded so far."""
        self.num_goal_steps += int(bool(goal_achieved))
        return self.success

    @property
    def success(self) -> bool:
        """The goal has held on more than ``threshold`` steps."""
        return self.num_goal_steps > self.threshold

    @property
    def success_any(self) -> bool:
        """The goal has held on at least one step."""
        return self.num_goal_steps > 0


@dataclass(frozen=True)
class ProprioLayout:
    """How a task cuts its ROBOT features out of the simulator (docs/original.md §3.3 table).

    Args:
        num_object_dofs: trailing qpos/qvel entries that belong to the object, not the robot.
        has_qvel: whether the task observes ``qvel`` (Relocate does not).
        qvel_clip: clip ``qvel`` to [-c, c] (Hammer: 1), or ``None``.
        tactile: the slice of ``sensordata`` observed as ``tactile``.
        tactile_clip: clip ``tactile`` to [-c, c] (Door, Hammer: 5), or ``None``.
    """

    num_object_dofs: int
    has_qvel: bool
    qvel_clip: float | None
    tactile: slice
    tactile_clip: float | None


@dataclass(frozen=True)
class SceneParam:
    """A row of a model array that ``reset`` randomizes (so it belongs to the saved simulator state).

    Args:
        field: the ``MjModel`` attribute (``body_pos``, ``body_quat``, ``site_pos``).
        index: the body or site id.
    """

    field: Literal["body_pos", "body_quat", "site_pos"]
    index: int


class AdroitEnv(gym.Env[Observation, np.ndarray]):
    """Base class of the Adroit tasks (Rajeswaran et al. 2018, as used by Alakuijala et al. 2021).

    Subclasses set the class attributes and implement :meth:`_goal_achieved`, :meth:`_shaped_reward` and
    :meth:`_scene_params`.

    Args:
        image_size: see :class:`AdroitEnvConfig` (as are ``camera`` ... ``render_size``).
        camera: camera name, or ``None`` for the task's default.
        reward: ``"sparse"`` or ``"dense"``.
        dense_reward_multiplier: weight of the shaped reward.
        end_on_success: terminate when DAPG success first holds.
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: ``render()`` frame size.

    Raises:
        ConfigError: an option is invalid or names an unknown camera.
        RenderBackendError: images are asked for but no OpenGL backend works.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": _RENDER_FPS}

    task: ClassVar[str]
    """The rrlfd task name."""
    default_camera: ClassVar[str] = "vil_camera"
    """The camera used when ``camera=None``."""
    success_threshold: ClassVar[int] = 25
    """DAPG success needs the goal on more than this many steps."""
    full_state_dim: ClassVar[int]
    """Size of ``full_state`` (the v1 observation)."""
    proprio_layout: ClassVar[ProprioLayout]
    """Where the ROBOT features come from."""
    _v1_class: ClassVar[type[MujocoEnv]]

    def __init__(
        self,
        image_size: int | None = DEFAULT_IMAGE_SIZE,
        camera: str | None = None,
        reward: RewardKind = "sparse",
        dense_reward_multiplier: float = 1.0,
        end_on_success: bool = False,
        render_mode: str | None = None,
        render_size: int | None = None,
    ) -> None:
        self.config = AdroitEnvConfig(
            image_size=image_size,
            camera=camera,
            reward=reward,
            dense_reward_multiplier=dense_reward_multiplier,
            end_on_success=end_on_success,
            render_size=render_size,
        )
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"`render_mode` must be None or 'rgb_array'; got {render_mode!r}.")
        self.render_mode = render_mode
        self.camera = camera if camera is not None else self.default_camera
        self._sim = self._v1_class(reward_type="sparse")
        self.model: mujoco.MjModel = self._sim.model
        self.data: mujoco.MjData = self._sim.data
        cameras = [self.model.camera(i).name for i in range(self.model.ncam)]
        if self.camera not in cameras:
            raise ConfigError(f"unknown camera {self.camera!r}; this model has: {', '.join(cameras)}.")
        self._grasp_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, _GRASP_SITE)
        self._scene = self._scene_params()
        self._default_scene = self._read_scene()
        self._success = DapgSuccessCounter(self.success_threshold)
        self.action_space = spaces.Box(-1.0, 1.0, shape=self._sim.action_space.shape, dtype=np.float32)
        self.observation_space = self._make_observation_space()

        self._camera_renderer: FastRenderer | None = None
        self._video_renderer: FastRenderer | None = None
        self._last_frame: np.ndarray | None = None  # the latest observation frame, reused by render()
        try:
            if self.config.image_size is not None:
                self._camera_renderer = FastRenderer(self.model, self.config.image_size, self.camera)
            if render_mode == "rgb_array" and self._render_size != self.config.image_size:
                self._video_renderer = FastRenderer(self.model, self._render_size, self.camera)
        except BaseException:
            self.close()
            raise

    # Task-specific parts.

    def _goal_achieved(self) -> bool:
        """Whether the task's goal holds at the current state (D4RL's per-step ``goal_achieved``)."""
        raise NotImplementedError

    def _shaped_reward(self) -> float:
        """DAPG's v0 shaped reward at the current state, with its bonuses."""
        raise NotImplementedError

    def _scene_params(self) -> tuple[SceneParam, ...]:
        """The model rows that the v1 ``reset_model`` randomizes."""
        raise NotImplementedError

    def _on_sim_state_set(self) -> None:
        """Recompute cached quantities after the state was overwritten (Pen: its lengths)."""

    # Gymnasium API.

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict]:
        """Start an episode; the initial state is a pure function of ``seed``.

        Args:
            seed: the reset seed (``None`` continues the env's random stream).
            options: ``{"initial_state_dict": {...}}`` starts from a hand_dapg / v1 state dict (``qpos``,
                ``qvel`` and the task's object keys; extra keys such as ``target_pos`` or ``hand_qpos`` are
                ignored, which works around v1's ``set_env_state`` rejecting its own ``get_env_state``).

        Returns:
            (observation, info with ``success``, ``success_any`` and ``goal_achieved``).

        Raises:
            DataError: the initial state dict lacks a key or has a wrong size.
        """
        super().reset(seed=seed)
        # v1 re-randomizes only some coordinates of these rows; restore the rest so that resets do not depend
        # on states set earlier (demo replays, set_sim_state).
        self._write_scene(self._default_scene)
        self._sim.reset(seed=seed)
        if options is not None and _INITIAL_STATE_OPTION in options:
            self._sim.set_env_state(self._v1_state_dict(options[_INITIAL_STATE_OPTION]))
            self._on_sim_state_set()
        self._success.reset()
        return self._observe(), self._info(self._goal_achieved())

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict]:
        """Apply ``action`` [D] for one 10 ms step (v1 clips it to [-1, 1] and scales it to the actuators).

        Returns:
            (observation, reward, terminated, truncated, info). ``truncated`` is always False here: the time
            limit comes from the registry's ``TimeLimit`` wrapper (``make_env``).
        """
        action = np.asarray(action, dtype=np.float64)
        check_shape(action, self.action_space.shape, "action")
        self._sim.step(action)
        mujoco.mj_forward(self.model, self.data)
        goal = self._goal_achieved()
        success = self._success.update(goal)
        reward = float(success)
        if self.config.reward == "dense":
            reward += self.config.dense_reward_multiplier * self._shaped_reward()
        terminated = self.config.end_on_success and success
        return self._observe(), reward, terminated, False, self._info(goal)

    def render(self) -> np.ndarray | None:
        """Return the camera frame uint8 [R, R, 3] (R = ``render_size``) with ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            gym.logger.warn(f"render() does nothing with render_mode={self.render_mode!r}; pass 'rgb_array'.")
            return None
        if self._video_renderer is not None:
            return self._video_renderer.render(self.data)
        if self._last_frame is None:
            assert self._camera_renderer is not None  # render size == image size, so it exists
            self._last_frame = self._camera_renderer.render(self.data)
        return self._last_frame.copy()

    def close(self) -> None:
        """Release the renderers and the simulation (safe to call twice)."""
        for renderer in (self._camera_renderer, self._video_renderer):
            if renderer is not None:
                renderer.close()
        self._camera_renderer = self._video_renderer = None
        self._last_frame = None
        self._sim.close()

    # Simulator state.

    @property
    def sim_state_size(self) -> int:
        """Length of the vector of :meth:`get_sim_state`."""
        return sum(getattr(self.model, p.field).shape[1] for p in self._scene) + mujoco.mj_stateSize(
            self.model, _SIM_STATE_SPEC
        )

    def get_sim_state(self) -> np.ndarray:
        """Return the full simulator state as float64 [sim_state_size].

        Layout: the randomized scene rows (:meth:`_scene_params`), then MuJoCo's state for
        ``mjSTATE_TIME | QPOS | QVEL | ACT | WARMSTART | CTRL | MOCAP_POS | MOCAP_QUAT``. The DAPG success
        counter is episode bookkeeping, not simulator state, and is not included.
        """
        physics = np.empty(mujoco.mj_stateSize(self.model, _SIM_STATE_SPEC), dtype=np.float64)
        mujoco.mj_getState(self.model, self.data, physics, _SIM_STATE_SPEC)
        return np.concatenate([self._read_scene(), physics])

    def set_sim_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_sim_state` (of an env of the same task); then call :meth:`get_obs`.

        Raises:
            DataError: ``state`` is not a 1-D vector of ``sim_state_size`` values.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.sim_state_size,):
            raise DataError(
                f"{self.task} sim state must be a vector of {self.sim_state_size} values; got shape "
                f"{list(state.shape)}; record it with `get_sim_state()` of a {self.task} env."
            )
        num_scene = state.size - mujoco.mj_stateSize(self.model, _SIM_STATE_SPEC)
        self._write_scene(state[:num_scene])
        mujoco.mj_setState(self.model, self.data, state[num_scene:], _SIM_STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self._on_sim_state_set()
        self._last_frame = None

    def get_obs(self) -> Observation:
        """Return the observation at the current simulator state (re-rendering the camera frame)."""
        return self._observe()

    # Internals.

    @property
    def _render_size(self) -> int:
        if self.config.render_size is not None:
            return self.config.render_size
        return self.config.image_size if self.config.image_size is not None else _DEFAULT_RENDER_SIZE

    def _make_observation_space(self) -> spaces.Dict:
        layout = self.proprio_layout
        nq = self.model.nq - layout.num_object_dofs
        boxes: dict[str, spaces.Space] = {}
        if self.config.image_size is not None:
            size = self.config.image_size
            boxes[rk.RGB] = spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8)
        boxes[rk.QPOS] = _float_box(nq)
        if layout.has_qvel:
            boxes[rk.QVEL] = _float_box(self.model.nv - layout.num_object_dofs, layout.qvel_clip)
        boxes[rk.PALM_POS] = _float_box(3)
        num_tactile = len(range(self.model.nsensordata)[layout.tactile])
        boxes[rk.TACTILE] = _float_box(num_tactile, layout.tactile_clip)
        boxes[rk.FULL_STATE] = _float_box(self.full_state_dim)
        return spaces.Dict(boxes)

    def _observe(self) -> Observation:
        layout = self.proprio_layout
        data = self.data
        robot_q = slice(0, self.model.nq - layout.num_object_dofs)
        obs: Observation = {}
        if self._camera_renderer is not None:
            self._last_frame = self._camera_renderer.render(data)
            obs[rk.RGB] = self._last_frame.copy()
        obs[rk.QPOS] = data.qpos[robot_q].astype(np.float32)
        if layout.has_qvel:
            qvel = data.qvel[: self.model.nv - layout.num_object_dofs]
            obs[rk.QVEL] = _clip(qvel, layout.qvel_clip).astype(np.float32)
        obs[rk.PALM_POS] = data.site_xpos[self._grasp_site].astype(np.float32)
        obs[rk.TACTILE] = _clip(data.sensordata[layout.tactile], layout.tactile_clip).astype(np.float32)
        obs[rk.FULL_STATE] = self._sim._get_obs().astype(np.float32)
        return obs

    def _info(self, goal_achieved: bool) -> dict[str, bool]:
        return {
            rk.INFO_SUCCESS: self._success.success,
            rk.INFO_SUCCESS_ANY: self._success.success_any,
            rk.INFO_GOAL_ACHIEVED: bool(goal_achieved),
        }

    def _read_scene(self) -> np.ndarray:
        return np.concatenate([getattr(self.model, p.field)[p.index] for p in self._scene]).astype(np.float64)

    def _write_scene(self, values: np.ndarray) -> None:
        start = 0
        for p in self._scene:
            row = getattr(self.model, p.field)[p.index]
            row[:] = values[start : start + row.size]
            start += row.size

    def _v1_state_dict(self, state_dict: Mapping[str, Any]) -> dict[str, np.ndarray]:
        state_space = self._sim._state_space
        missing = sorted(set(state_space.spaces) - set(state_dict))
        if missing:
            raise DataError(
                f"the {self.task} initial_state_dict lacks {', '.join(missing)}; it needs the keys "
                f"{', '.join(state_space.spaces)} (as in the hand_dapg demos)."
            )
        out = {}
        for key, box in state_space.spaces.items():
            value = np.asarray(state_dict[key], dtype=np.float64)
            if value.shape != box.shape:
                raise DataError(
                    f"initial_state_dict[{key!r}] must have shape {list(box.shape)} for {self.task}; "
                    f"got {list(value.shape)}."
                )
            out[key] = value
        return out


def _float_box(size: int, clip: float | None = None) -> spaces.Box:
    bound = np.inf if clip is None else clip
    return spaces.Box(-bound, bound, shape=(size,), dtype=np.float32)


def _clip(values: np.ndarray, clip: float | None) -> np.ndarray:
    return values if clip is None else np.clip(values, -clip, clip)
