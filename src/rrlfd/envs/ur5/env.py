"""The UR5 table env shared by Pick, Bowl and Push: a Gymnasium 1.x env over one PyBullet client.

Each ``reset`` rebuilds the scene with ``resetSimulation`` (table, robot, cage, task objects) and draws every
random quantity from ``self.np_random``, so an episode is a pure function of the reset seed, whatever ran
before in the same instance. Each env owns its PyBullet client (``p.DIRECT``), closed by ``close``.

Step (docs/original.md §3.1.2): the action ``[grip_velocity, vx, vy, vz]`` is clipped to the action space,
then integrated over 24 physics substeps at 240 Hz (10 Hz control). Termination: success (if
``end_on_success``) or Mime's failure "joint error too large" (any |joint target - joint| > 0.1 rad), whose
message is ``info["failure"]``. The horizon (truncation) is the registry's ``TimeLimit``.

Observation (a Dict, float32 vectors): ``depth`` uint8 [S, S] (and ``rgb`` uint8 [S, S, 3] with ``rgb=True``)
unless ``image_size=None``; ``grip_state`` [1], ``grip_velocity`` [1], ``linear_velocity`` [3],
``tool_position`` [3]; and the task's full-state keys (object positions [3]).

Shapes: S image side, V views, J arm joints (6), F fingers (2).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

from rrlfd import keys as rk
from rrlfd.envs.ur5 import robot as R
from rrlfd.envs.ur5.model import NUM_ARM_JOINTS, NUM_FINGERS, ur5_urdf
from rrlfd.envs.ur5.rewards import DenseRewardType
from rrlfd.envs.ur5.scene import VIEWPOINTS, Camera, Viewpoint, add_table, sample_viewpoints
from rrlfd.errors import ConfigError

RewardKind = Literal["sparse", "dense"]
CameraName = Literal["mime", "workspace"]
SUBSTEPS = 24
"""Physics substeps per 10 Hz control step."""
CONTROL_DT = SUBSTEPS * R.SIM_DT
_SOLVER_ITERATIONS = 50
_GRAVITY = -9.8
MAX_JOINT_ERROR = 0.1
"""Mime's failure threshold (rad) on |joint target - joint|."""
FAILURE_JOINT_ERROR = "Joint error too large."
_DEFAULT_RENDER_SIZE = 240
_ACTION_DIM = 4
_GRIPPER_SCALARS = 3  # state, commanded velocity, opening speed
_BODY_STATE_DIM = 13  # position [3], quaternion [4], linear [3] and angular [3] velocity
_NOT_ATTACHED = -1


def _urdf_file() -> str:
    """Path of the robot's URDF in the temporary folder, written (atomically) if it is not there yet.

    The file name holds a hash of the text, so that all processes share one file per version of the model, and
    none is ever deleted under a running env (PyBullet reloads it at each reset).
    """
    text = ur5_urdf()
    path = Path(tempfile.gettempdir()) / f"rrlfd-ur5-{hashlib.sha1(text.encode()).hexdigest()[:12]}.urdf"
    if not path.exists():
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".urdf", delete=False) as handle:
            handle.write(text)
        os.replace(handle.name, path)
    return str(path)


@dataclass(frozen=True)
class UR5EnvConfig:
    """Options of the UR5 envs (the keyword arguments of ``make_env("pick", ...)``).

    Args:
        image_size: side S of the square camera images (the paper: 240; 64 or 84 for fast runs); ``None``
            builds a state-only env that never renders observations.
        rgb: also observe the RGB image ``rgb`` [S, S, 3].
        reward: ``"sparse"`` pays 1.0 on success steps; ``"dense"`` adds ``dense_reward_multiplier`` times the
            spec's shaped term (``rrlfd.envs.ur5.rewards``).
        dense_reward_type: the spec's dense variant, 1 or 2.
        dense_reward_multiplier: weight of the dense term (the success bonus stays 1).
        end_on_success: terminate at the first success step (demo recording sets it False, as the original's
            ``stop_early=False``).
        random_viewpoint: draw the camera pose per episode from the reset seed (target +-0.05 m, distance
            +-0.05 m, yaw +-20 deg, pitch +-6 deg).
        ik_substeps: physics substeps per IK solve, a divisor of 24 (24: once per control step).
        render_size: frame size of ``render()``; ``None``: ``image_size`` (240 for a state-only env).
        camera: the fixed camera: ``"mime"`` (docs/original.md §3.1.4: look-at origin, 1.62 m, yaw 90, pitch
        -28) or
            ``"workspace"`` (closer, framing the workspace; for low resolutions, see ``WORKSPACE_VIEWPOINT``).
    """

    image_size: int | None = 240
    rgb: bool = False
    reward: RewardKind = "sparse"
    dense_reward_type: DenseRewardType = 1
    dense_reward_multiplier: float = 1.0
    end_on_success: bool = True
    random_viewpoint: bool = False
    ik_substeps: int = SUBSTEPS
    render_size: int | None = None
    camera: CameraName = "mime"

    def __post_init__(self) -> None:
        for name in ("image_size", "render_size"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"`{name}` must be a positive number of pixels or None; got {value!r}.")
        if self.rgb and self.image_size is None:
            raise ConfigError("`rgb=True` needs a camera; pass an `image_size` (for example 84).")
        if self.camera not in VIEWPOINTS:
            raise ConfigError(f"`camera` must be one of {sorted(VIEWPOINTS)}; got {self.camera!r}.")
        if self.reward not in ("sparse", "dense"):
            raise ConfigError(f"`reward` must be 'sparse' or 'dense'; got {self.reward!r}.")
        if self.dense_reward_type not in (1, 2):
            raise ConfigError(f"`dense_reward_type` must be 1 or 2; got {self.dense_reward_type!r}.")
        if not math.isfinite(self.dense_reward_multiplier):
            raise ConfigError(
                f"`dense_reward_multiplier` must be a finite number; got {self.dense_reward_multiplier!r}."
            )
        if (
            isinstance(self.ik_substeps, bool)
            or not isinstance(self.ik_substeps, int)
            or self.ik_substeps < 1
            or SUBSTEPS % self.ik_substeps
        ):
            raise ConfigError(
                f"`ik_substeps` must divide {SUBSTEPS} (1, 2, 3, 4, 6, 8, 12 or 24); "
                f"got {self.ik_substeps!r}."
            )


class UR5Env(gym.Env):
    """A UR5 table task of Mime (Kalevatykh et al.), as used by RRLfD (Alakuijala et al., 2021).

    Subclasses set the class attributes and implement ``_reset_task``, ``_task_observation``, ``is_success``
    and ``_dense_reward``.

    Args:
        image_size: see ``UR5EnvConfig`` (as are ``rgb`` ... ``render_size``).
        rgb: also observe ``rgb``.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` then returns a frame of the default camera).
        reward: ``"sparse"`` or ``"dense"``.
        dense_reward_type: 1 or 2.
        dense_reward_multiplier: weight of the dense term.
        end_on_success: terminate at the first success step.
        random_viewpoint: a random camera pose per episode.
        ik_substeps: physics substeps per IK solve.
        render_size: ``render()`` frame size.

    Raises:
        ConfigError: an option is invalid.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": round(1 / CONTROL_DT)}

    workspace: ClassVar[np.ndarray]
    """[2, 3] low and high corners of the tool-target box."""
    max_linear_velocity: ClassVar[float]
    """Tool speed limit per axis, m/s."""

    def __init__(
        self,
        image_size: int | None = 240,
        rgb: bool = False,
        render_mode: str | None = None,
        reward: RewardKind = "sparse",
        dense_reward_type: DenseRewardType = 1,
        dense_reward_multiplier: float = 1.0,
        end_on_success: bool = True,
        random_viewpoint: bool = False,
        ik_substeps: int = SUBSTEPS,
        render_size: int | None = None,
        camera: CameraName = "mime",
    ) -> None:
        self.config = UR5EnvConfig(
            image_size=image_size,
            rgb=rgb,
            reward=reward,
            dense_reward_type=dense_reward_type,
            dense_reward_multiplier=dense_reward_multiplier,
            end_on_success=end_on_success,
            random_viewpoint=random_viewpoint,
            ik_substeps=ik_substeps,
            render_size=render_size,
            camera=camera,
        )
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"`render_mode` must be None or 'rgb_array'; got {render_mode!r}.")
        self.render_mode = render_mode

        low = np.array([-R.MAX_GRIP_VELOCITY, *([-self.max_linear_velocity] * 3)], dtype=np.float32)
        self.action_space = spaces.Box(low=low, high=-low, dtype=np.float32)
        self.observation_space = spaces.Dict(self._observation_spaces())

        self._urdf_path = _urdf_file()
        self._client: int | None = p.connect(p.DIRECT)
        self._camera = Camera(self._client, image_size) if image_size is not None else None
        self._render_camera: Camera | None = None
        self.viewpoint = self.default_viewpoint
        """The camera of the current episode (random per episode with ``random_viewpoint``)."""
        self.table = -1
        """PyBullet body id of the table (valid after ``reset``)."""
        self._objects: list[int] = []
        self._ids: R.RobotIds | None = None
        self._arm: R.ArmController | None = None
        self._gripper: R.Gripper | None = None
        self._furthest_stage = 0

    # ----------------------------------------------------------------------------------------------------
    # Gymnasium API.

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Rebuild the scene with fresh random objects, tool start and cage (a pure function of ``seed``)."""
        super().reset(seed=seed)
        client = self._require_client()
        p.resetSimulation(physicsClientId=client)
        p.setPhysicsEngineParameter(
            numSolverIterations=_SOLVER_ITERATIONS, fixedTimeStep=R.SIM_DT, physicsClientId=client
        )
        p.setGravity(0, 0, _GRAVITY, physicsClientId=client)
        self.table = add_table(client)
        self._ids = R.load_robot(self._urdf_path, client)
        self._arm = R.ArmController(self._ids, client, self.workspace, self.config.ik_substeps)
        self._gripper = R.Gripper(self._ids, client)
        self._objects = self._reset_task(self.np_random)
        self._gripper.reset(graspable=tuple(self._objects))
        self._furthest_stage = self._stage()
        if self.config.random_viewpoint:
            self.viewpoint = self.sample_viewpoints(self.np_random, 1)[0]
        else:
            self.viewpoint = self.default_viewpoint
        return self.get_obs(), self._info(success=self.is_success(), failure="")

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Apply ``[grip_velocity, vx, vy, vz]`` (clipped to the action space) for one 0.1 s control step.

        Raises:
            ValueError: if the action does not have shape [4] or is not finite.
        """
        arm, gripper = self._require_scene()
        command = self._check_action(action)
        gripper.command(float(command[0]))
        arm.command(command[1:])
        client = self._require_client()
        for _ in range(SUBSTEPS):
            arm.substep()
            gripper.substep()
            p.stepSimulation(physicsClientId=client)
        obs = self.get_obs()
        success = self.is_success()
        failure = FAILURE_JOINT_ERROR if np.abs(arm.joint_error()).max() > MAX_JOINT_ERROR else ""
        reward = float(success)
        if self.config.reward == "dense":
            reward += self.config.dense_reward_multiplier * self._dense_reward()
        terminated = bool(failure) or (success and self.config.end_on_success)
        self._furthest_stage = max(self._furthest_stage, self._stage())
        return obs, reward, terminated, False, self._info(success=success, failure=failure)

    def render(self) -> np.ndarray | None:
        """Return an RGB frame [S, S, 3] of the default camera with ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._render_camera is None:
            self._render_camera = Camera(
                self._require_client(),
                self.config.render_size or self.config.image_size or _DEFAULT_RENDER_SIZE,
            )
        return self._render_camera.render(self.default_viewpoint)[0]

    def close(self) -> None:
        """Disconnect the PyBullet client (safe to call twice)."""
        if self._client is not None:
            p.disconnect(physicsClientId=self._client)
            self._client = None

    # ----------------------------------------------------------------------------------------------------
    # Observations, state, rendering.

    def get_obs(self) -> dict[str, np.ndarray]:
        """Return the observation of the current simulator state (fresh arrays)."""
        arm, gripper = self._require_scene()
        obs: dict[str, np.ndarray] = {}
        if self._camera is not None:
            rgb, depth = self._camera.render(self.viewpoint)
            obs[rk.DEPTH] = depth
            if self.config.rgb:
                obs[rk.RGB] = rgb
        obs[rk.GRIP_STATE] = np.array([gripper.grip_state()], dtype=np.float32)
        obs[rk.GRIP_VELOCITY] = np.array([gripper.observed_velocity], dtype=np.float32)
        position, velocity = self._tool_state()
        obs[rk.LINEAR_VELOCITY] = velocity.astype(np.float32)
        obs[rk.TOOL_POSITION] = position.astype(np.float32)
        for key, value in self._task_observation().items():
            obs[key] = np.asarray(value, dtype=np.float32)
        return obs

    @property
    def default_viewpoint(self) -> Viewpoint:
        """The fixed camera (the spec's by default: look-at origin, 1.62 m, yaw 90, pitch -28)."""
        return VIEWPOINTS[self.config.camera]

    def sample_viewpoints(self, rng: np.random.Generator, n: int) -> list[Viewpoint]:
        """Draw ``n`` random perturbations of the default camera within the spec's ranges."""
        return sample_viewpoints(rng, n, self.default_viewpoint)

    def render_views(self, viewpoints: Sequence[Viewpoint], key: str = rk.DEPTH) -> np.ndarray:
        """Render the current state from several cameras, in the format of observation ``key``.

        Args:
            viewpoints: the V cameras.
            key: ``rk.DEPTH`` for uint8 [V, S, S] depth or ``rk.RGB`` for uint8 [V, S, S, 3] colour (pass the
                task's ``TaskSpec.image_key``).

        Returns:
            The V images stacked on a new leading axis.

        Raises:
            ValueError: for a state-only env (``image_size=None``) or an unknown ``key``.
        """
        if self._camera is None:
            raise ValueError(
                "this env was built with `image_size=None` and has no camera; pass an `image_size`."
            )
        if key not in (rk.DEPTH, rk.RGB):
            raise ValueError(f"`key` must be {rk.DEPTH!r} or {rk.RGB!r}; got {key!r}.")
        index = 1 if key == rk.DEPTH else 0
        images = [self._camera.render(view)[index] for view in viewpoints]
        shape = (0, self._camera.size, self._camera.size) + ((3,) if key == rk.RGB else ())
        return np.stack(images) if images else np.zeros(shape, dtype=np.uint8)

    def get_sim_state(self) -> np.ndarray:
        """Return the simulator state [N] float64 (robot, controllers, grasp, objects) of the current step.

        ``set_sim_state`` of this vector, after ``reset`` with the episode's seed, followed by ``get_obs``,
        reproduces the observation of this step.
        """
        arm, gripper = self._require_scene()
        client = self._require_client()
        ids = self._ids
        assert ids is not None
        fingers = p.getJointStates(ids.body, ids.finger_joints, physicsClientId=client)
        attached = self._objects.index(gripper.attached) if gripper.attached is not None else _NOT_ATTACHED
        parts = [
            arm.joint_positions(),
            arm.joint_velocities(),
            [s[0] for s in fingers],
            [s[1] for s in fingers],
            arm.tool_target,
            arm.joint_target,
            [float(gripper.state), gripper.velocity, gripper.opening_speed],
            gripper.finger_target,
            gripper.blocked.astype(float),
            [attached],
            gripper.attach_pose[0],
            gripper.attach_pose[1],
        ]
        for body in self._objects:
            position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=client)
            linear, angular = p.getBaseVelocity(body, physicsClientId=client)
            parts += [position, orientation, linear, angular]
        return np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in parts])

    def set_sim_state(self, state: np.ndarray) -> None:
        """Restore a vector from ``get_sim_state`` (of this episode: the scene's objects must match).

        Raises:
            ValueError: if ``state`` has the wrong size.
        """
        arm, gripper = self._require_scene()
        client = self._require_client()
        ids = self._ids
        assert ids is not None
        state = np.asarray(state, dtype=np.float64)
        sizes = self._sim_state_sizes()
        expected = sum(sizes)
        if state.shape != (expected,):
            raise ValueError(
                f"sim state: expected shape [{expected}] for this scene, got {list(state.shape)}; "
                "reset the env with the episode's seed first."
            )
        chunks = np.split(state, np.cumsum(sizes)[:-1])
        q, dq, finger_q, finger_dq, tool_target, joint_target, grip, finger_target, blocked, attached = (
            chunks[:10]
        )
        attach_pos, attach_orn = chunks[10], chunks[11]
        arm.set_joints(q, dq)
        for joint, qi, dqi in zip(ids.finger_joints, finger_q, finger_dq, strict=True):
            p.resetJointState(ids.body, joint, float(qi), float(dqi), physicsClientId=client)
        arm.restore(tool_target, joint_target)
        gripper.detach()
        gripper.restore(R.GripState(int(grip[0])), grip[1], grip[2], finger_target, blocked > 0.5)
        for body, body_state in zip(self._objects, chunks[12:], strict=True):
            p.resetBasePositionAndOrientation(body, body_state[:3], body_state[3:7], physicsClientId=client)
            p.resetBaseVelocity(body, body_state[7:10], body_state[10:13], physicsClientId=client)
        if int(attached[0]) != _NOT_ATTACHED:
            gripper.attach(self._objects[int(attached[0])], (attach_pos, attach_orn))
        self._furthest_stage = self._stage()  # the episode's progress counts from the restored state

    # ----------------------------------------------------------------------------------------------------
    # What the experts and the tasks read.

    @property
    def tool_target(self) -> np.ndarray:
        """[3] the arm controller's current tool target (Mime's ``controller.tool_target``)."""
        return self._require_scene()[0].tool_target.copy()

    @property
    def tool_position(self) -> np.ndarray:
        """[3] the measured tool position."""
        return self._tool_state()[0]

    @property
    def grasped(self) -> bool:
        """Whether the gripper is closed with an object attached."""
        return self._require_scene()[1].grasped

    @property
    def gripper_opened(self) -> bool:
        """Whether the gripper is fully open."""
        return self._require_scene()[1].opened

    @property
    def gripper(self) -> R.Gripper:
        """The gripper controller (tests and experts read its state)."""
        return self._require_scene()[1]

    @property
    def arm(self) -> R.ArmController:
        """The arm controller."""
        return self._require_scene()[0]

    @property
    def client(self) -> int:
        """The PyBullet physics client id of this env."""
        return self._require_client()

    def body_position(self, body: int) -> np.ndarray:
        """[3] position of a body's base."""
        return np.array(p.getBasePositionAndOrientation(body, physicsClientId=self._require_client())[0])

    def body_aabb(self, body: int) -> np.ndarray:
        """[2, 3] axis-aligned bounding box (low, high) of a body's base."""
        return np.array(p.getAABB(body, physicsClientId=self._require_client()))

    def is_success(self) -> bool:
        """Whether the task is solved at this step."""
        raise NotImplementedError

    # ----------------------------------------------------------------------------------------------------
    # Subclass hooks.

    def _reset_task(self, rng: np.random.Generator) -> list[int]:
        """Place the tool (``self.arm.reset``), the cage and the objects; return the dynamic bodies."""
        raise NotImplementedError

    def _task_observation(self) -> dict[str, np.ndarray]:
        """The task's full-state observation keys."""
        raise NotImplementedError

    def _dense_reward(self) -> float:
        """The dense reward term of the current state."""
        raise NotImplementedError

    stages: ClassVar[tuple[str, ...]] = ("not solved", "success")
    """The task's stages in the order an episode goes through them, the last one success: ``info["stage"]``
    names the furthest reached so far, so a failed evaluation episode says where it stopped."""

    def _stage(self) -> int:
        """The index in ``stages`` of the scene's current state."""
        return len(self.stages) - 1 if self.is_success() else 0

    full_state_keys: ClassVar[tuple[str, ...]] = ()

    # ----------------------------------------------------------------------------------------------------
    # Helpers.

    def _observation_spaces(self) -> dict[str, spaces.Space]:
        vector = {"low": -np.inf, "high": np.inf, "dtype": np.float32}
        out: dict[str, spaces.Space] = {}
        if self.config.image_size is not None:
            size = self.config.image_size
            out[rk.DEPTH] = spaces.Box(0, 255, shape=(size, size), dtype=np.uint8)
            if self.config.rgb:
                out[rk.RGB] = spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8)
        out[rk.GRIP_STATE] = spaces.Box(0.0, R.GRIP_STATE_CLOSED, shape=(1,), dtype=np.float32)
        out[rk.GRIP_VELOCITY] = spaces.Box(
            -R.MAX_GRIP_VELOCITY, R.MAX_GRIP_VELOCITY, shape=(1,), dtype=np.float32
        )
        out[rk.LINEAR_VELOCITY] = spaces.Box(shape=(3,), **vector)
        out[rk.TOOL_POSITION] = spaces.Box(shape=(3,), **vector)
        for key in self.full_state_keys:
            out[key] = spaces.Box(shape=(3,), **vector)
        return out

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        array = np.asarray(action, dtype=np.float64)
        if array.shape != (_ACTION_DIM,):
            raise ValueError(
                f"action: expected shape [{_ACTION_DIM}] = [grip_velocity, vx, vy, vz], "
                f"got {list(array.shape)}."
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"action must be finite; got {array.tolist()}.")
        return np.clip(array, self.action_space.low, self.action_space.high)

    def _tool_state(self) -> tuple[np.ndarray, np.ndarray]:
        ids = self._ids
        if ids is None:
            raise RuntimeError("call `reset()` before using the env.")
        state = p.getLinkState(
            ids.body,
            ids.tool_link,
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=self._client,
        )
        return np.array(state[4]), np.array(state[6])

    def _info(self, success: bool, failure: str) -> dict[str, Any]:
        grasped = self._require_scene()[1].grasped
        return {
            rk.INFO_SUCCESS: bool(success),
            rk.INFO_GRASPED: grasped,
            rk.INFO_FAILURE: failure,
            rk.INFO_STAGE: self.stages[self._furthest_stage],
        }

    def _sim_state_sizes(self) -> list[int]:
        """Sizes of the parts of ``get_sim_state``, in order."""
        j, f = NUM_ARM_JOINTS, NUM_FINGERS
        robot = [j, j, f, f, 3, j, _GRIPPER_SCALARS, f, f, 1, 3, 4]
        return robot + [_BODY_STATE_DIM] * len(self._objects)

    def _require_client(self) -> int:
        if self._client is None:
            raise RuntimeError("this env is closed.")
        return self._client

    def _require_scene(self) -> tuple[R.ArmController, R.Gripper]:
        if self._arm is None or self._gripper is None:
            raise RuntimeError("call `reset()` before using the env.")
        return self._arm, self._gripper
