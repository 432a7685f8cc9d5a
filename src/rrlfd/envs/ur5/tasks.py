"""The three UR5 tasks: Pick and Bowl (MIME20) and Push (reconstructed).

docs/original.md §3.1.5-3.1.6 (Pick, Bowl) and §3.1.8 (Push).

Pick: lift a cube (edge U[0.03, 0.08] m, mass 0.1 kg) above 8 cm. The tool starts uniformly in the workspace
shrunk by 5 cm in x and y (z in [0.02, 0.3]); the cube is placed uniformly in the same xy box. Mime places the
two independently, which can start the fingers inside the cube; we redraw the cube position until its AABB,
inflated by 1 cm, clears the gripper's (``sample_without_overlap`` with the gripper as a placed box). Speed
limit 0.075 m/s. Success: cube centre z > 0.08.

Bowl: put a cube (edge U[0.04, 0.065] m, mass 0.2 kg) into a bowl (mass 1.0 kg). Mime uses a ShapeNet bowl
scaled by U[0.2, 0.26], whose normalized model is 0.669 wide and 0.323 tall; our bowl of primitives (a floor
disk and 12 wall boxes tilted 20 deg outward) has the same size: rim diameter 0.669 s and height 0.323 s for a
scale s ~ U[0.2, 0.26]. The tool starts uniformly in the workspace shrunk by 5 cm on every axis (z-min 0.03
for Bowl), and the two objects are placed in random order in the same xy box, each AABB inflated by 3 cm clear
of the others (and of the gripper). Speed limit 0.1 m/s. Success (Mime): the top of the cube is above the
bowl centre's height minus 2 cm and the cube is within 4 cm of the bowl centre in xy. As in Mime, this
already holds while the cube is carried over the bowl, before it is released.

Push (our reconstruction; the RRLfD fork is not public): push a cube into a FIXED goal region on the table, so
that the goal is learnable from the camera frames and the robot state alone.

- Cube: edge U[0.04, 0.06] m, mass 0.1 kg, lateral friction ``lateral_friction`` (default 0.5, the fork's
  ``scene.lateral_friction``), applied to the cube and the table.
- Start: cube centre uniform in x [0.425, 0.625], y [-0.20, -0.05]; tool as in Pick, clear of the cube.
- Goal region (``goal_workspace``): the box x [0.475, 0.575], y [0.10, 0.20], z [0, 0.05], drawn on the table
  as a flat red square (visible in RGB, 1 mm thin so invisible in depth); ``goal_position`` is its centre.
- Success: the cube centre lies inside the goal box (so the cube rests on the table inside the square).
- Speed limit 0.1 m/s (as Bowl; the scripted expert pushes at 0.05 m/s). Horizon 300 steps (the registry's).
- Dense reward: the fork's ``-|cube - tool| - |cube - goal centre|``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pybullet as p

from rrlfd import keys as rk
from rrlfd.envs.ur5.env import UR5Env
from rrlfd.envs.ur5.model import gripper_aabb
from rrlfd.envs.ur5.rewards import bowl_dense_reward, pick_dense_reward, push_dense_reward
from rrlfd.envs.ur5.scene import (
    BowlGeometry,
    add_bowl,
    add_box,
    add_cage,
    add_marker,
    sample_without_overlap,
)
from rrlfd.errors import ConfigError

_WORKSPACE = np.array([[0.25, -0.3, 0.02], [0.8, 0.3, 0.3]])
"""Mime's UR5 workspace box (MIME20) in the robot-base frame, metres."""
_START_MARGIN = 0.05
"""How far inside the workspace the tool and the objects start (Mime: 5 cm)."""
_CUBE_RGBA = (0.0, 0.8, 0.0, 1.0)
_BOWL_RGBA = (1.0, 1.0, 1.0, 1.0)
_GOAL_RGBA = (0.85, 0.1, 0.1, 1.0)
_GRIPPER_CLEARANCE = 0.01
_LIFT_CLEARANCE = 0.02
"""How high (m) the cube's bottom must be above the table to count as lifted (a stage, not success)."""
_MOVED = 0.01
"""How far (m) the cube must be from its start to count as moved (Push's stage)."""


class _CubeTask(UR5Env):
    """Shared by the three tasks: one cube, a start box for the tool and the objects."""

    cube_size_range: ClassVar[tuple[float, float]]
    cube_mass: ClassVar[float]

    cube: int
    cube_size: float

    @property
    def cube_position(self) -> np.ndarray:
        """[3] cube centre."""
        return self.body_position(self.cube)

    def _start_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high corners [3] of the box the tool starts in."""
        low, high = self.workspace[0].copy(), self.workspace[1].copy()
        low[:2] += _START_MARGIN
        high[:2] -= _START_MARGIN
        return low, high

    def _cube_lifted(self) -> bool:
        """The cube's bottom is more than ``_LIFT_CLEARANCE`` above the table."""
        return bool(self.body_aabb(self.cube)[0, 2] > _LIFT_CLEARANCE)

    def _place_tool(self, rng: np.random.Generator) -> np.ndarray:
        low, high = self._start_box()
        tool = rng.uniform(low, high)
        self.arm.reset(tool)
        add_cage(self.client, rng)
        return tool


class PickEnv(_CubeTask):
    """Pick (``UR5-PickCamEnv-v0``): lift a cube above 8 cm (see the module docstring)."""

    workspace = _WORKSPACE
    max_linear_velocity = 0.075
    full_state_keys = (rk.CUBE_POSITION,)
    cube_size_range = (0.03, 0.08)
    cube_mass = 0.1
    success_height = 0.08
    """Cube-centre height (m) above which Pick succeeds."""

    def _reset_task(self, rng: np.random.Generator) -> list[int]:
        tool = self._place_tool(rng)
        self.cube_size = float(rng.uniform(*self.cube_size_range))
        low, high = self._start_box()
        half = np.full(3, self.cube_size / 2)
        centre = sample_without_overlap(rng, half, low, high, [gripper_aabb(tool)], _GRIPPER_CLEARANCE)
        self.cube = add_box(self.client, half, self.cube_mass, centre, _CUBE_RGBA)
        return [self.cube]

    def is_success(self) -> bool:
        """Cube centre above 8 cm."""
        return bool(self.cube_position[2] > self.success_height)

    stages = ("not grasped", "grasped", "success")

    def _stage(self) -> int:
        return 2 if self.is_success() else int(self.grasped)

    def _task_observation(self) -> dict[str, np.ndarray]:
        return {rk.CUBE_POSITION: self.cube_position}

    def _dense_reward(self) -> float:
        return pick_dense_reward(
            self.cube_position,
            self.tool_position,
            self.gripper.grip_state(),
            self.grasped,
            float(self.workspace[0, 2]),
            self.config.dense_reward_type,
        )


class BowlEnv(_CubeTask):
    """Bowl (``UR5-BowlCamEnv-v0``): put a cube into a bowl (see the module docstring)."""

    workspace = np.array([[0.25, -0.3, 0.03], [0.8, 0.3, 0.3]])
    max_linear_velocity = 0.1
    full_state_keys = (rk.BOWL_POSITION, rk.CUBE_POSITION)
    cube_size_range = (0.04, 0.065)
    cube_mass = 0.2
    bowl_scale_range = (0.2, 0.26)
    bowl_mass = 1.0
    bowl_model_diameter = 0.669
    """Rim diameter of Mime's normalized ShapeNet bowl, multiplied by the sampled scale."""
    bowl_model_height = 0.323
    placement_margin = 0.03
    """Mime's ``min_dist`` of ``sample_without_overlap`` for Bowl."""
    success_radius = 0.04
    success_depth = 0.02

    bowl: int
    bowl_geometry: BowlGeometry

    @property
    def bowl_position(self) -> np.ndarray:
        """[3] bowl centre (the centre of its bounding box)."""
        return self.body_position(self.bowl)

    def _start_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.workspace[0] + _START_MARGIN, self.workspace[1] - _START_MARGIN

    def _reset_task(self, rng: np.random.Generator) -> list[int]:
        tool = self._place_tool(rng)
        self.cube_size = float(rng.uniform(*self.cube_size_range))
        scale = float(rng.uniform(*self.bowl_scale_range))
        self.bowl_geometry = BowlGeometry(self.bowl_model_diameter * scale, self.bowl_model_height * scale)
        low, high = self._start_box()
        cube_half = np.full(3, self.cube_size / 2)
        radius = self.bowl_geometry.diameter / 2
        bowl_half = np.array([radius, radius, self.bowl_geometry.height / 2])
        placed = [gripper_aabb(tool)]
        centres = {}
        for name in rng.permutation(["cube", "bowl"]):
            half = cube_half if name == "cube" else bowl_half
            centres[name] = sample_without_overlap(rng, half, low, high, placed, self.placement_margin)
        self.cube = add_box(self.client, cube_half, self.cube_mass, centres["cube"], _CUBE_RGBA)
        self.bowl = add_bowl(self.client, self.bowl_geometry, self.bowl_mass, centres["bowl"], _BOWL_RGBA)
        return [self.cube, self.bowl]

    def is_success(self) -> bool:
        """Cube top above the bowl centre minus 2 cm, and cube within 4 cm of the bowl centre in xy."""
        cube_top = self.body_aabb(self.cube)[1, 2]
        bowl = self.bowl_position
        high_enough = cube_top > bowl[2] - self.success_depth
        inside = np.linalg.norm(self.cube_position[:2] - bowl[:2]) < self.success_radius
        return bool(high_enough and inside)

    stages = ("not grasped", "grasped", "lifted", "over the bowl", "success")
    """Over the bowl: the cube's centre within the rim in xy (carried or dropped there), not yet a success."""

    def _stage(self) -> int:
        if self.is_success():
            return 4
        offset = np.linalg.norm(self.cube_position[:2] - self.bowl_position[:2])
        if offset < self.bowl_geometry.diameter / 2:
            return 3
        return 2 if self.grasped and self._cube_lifted() else int(self.grasped)

    def _task_observation(self) -> dict[str, np.ndarray]:
        return {rk.BOWL_POSITION: self.bowl_position, rk.CUBE_POSITION: self.cube_position}

    def _dense_reward(self) -> float:
        return bowl_dense_reward(
            self.cube_position,
            self.tool_position,
            self.bowl_position,
            self.gripper.grip_state(),
            self.grasped,
            float(self.workspace[0, 2]),
            self.config.dense_reward_type,
        )


class PushEnv(_CubeTask):
    """Push (reconstructed): push a cube into a fixed goal region (see the module docstring).

    Args:
        lateral_friction: friction coefficient of the cube and the table (the fork's default 0.5).
        **kwargs: the ``UR5Env`` options.
    """

    workspace = _WORKSPACE
    max_linear_velocity = 0.1
    full_state_keys = (rk.CUBE_POSITION, rk.GOAL_POSITION)
    cube_size_range = (0.04, 0.06)
    cube_mass = 0.1
    cube_start_box = np.array([[0.425, -0.20], [0.625, -0.05]])
    """xy corners of the region the cube centre starts in."""
    goal_workspace = np.array([[0.475, 0.10, 0.0], [0.575, 0.20, 0.05]])
    """The goal box; the cube centre must lie inside it."""
    _GOAL_MARKER_HALF_THICKNESS = 0.0005

    cube_start: np.ndarray
    """[3] where the cube started this episode."""

    def __init__(self, lateral_friction: float = 0.5, **kwargs: Any) -> None:
        if not lateral_friction > 0:
            raise ConfigError(f"`lateral_friction` must be positive; got {lateral_friction}.")
        self.lateral_friction = float(lateral_friction)
        super().__init__(**kwargs)

    @property
    def goal_position(self) -> np.ndarray:
        """[3] centre of the goal region."""
        return self.goal_workspace.mean(axis=0)

    def _reset_task(self, rng: np.random.Generator) -> list[int]:
        tool = self._place_tool(rng)
        self.cube_size = float(rng.uniform(*self.cube_size_range))
        half = np.full(3, self.cube_size / 2)
        low, high = self.cube_start_box
        centre = sample_without_overlap(rng, half, low, high, [gripper_aabb(tool)], _GRIPPER_CLEARANCE)
        self.cube = add_box(self.client, half, self.cube_mass, centre, _CUBE_RGBA)
        self.cube_start = self.cube_position
        for body in (self.cube, self.table):
            p.changeDynamics(body, -1, lateralFriction=self.lateral_friction, physicsClientId=self.client)
        goal_half = (*(np.ptp(self.goal_workspace[:, :2], axis=0) / 2), self._GOAL_MARKER_HALF_THICKNESS)
        goal_centre = (*self.goal_position[:2], self._GOAL_MARKER_HALF_THICKNESS)
        add_marker(self.client, goal_half, goal_centre, _GOAL_RGBA)
        return [self.cube]

    def is_success(self) -> bool:
        """The cube centre lies inside ``goal_workspace``."""
        cube = self.cube_position
        return bool(np.all(cube >= self.goal_workspace[0]) and np.all(cube <= self.goal_workspace[1]))

    stages = ("not moved", "moved", "halfway", "success")
    """Moved: the cube over 1 cm from its start; halfway: at most half its start's distance to the goal."""

    def _stage(self) -> int:
        if self.is_success():
            return 3
        cube, goal = self.cube_position[:2], self.goal_position[:2]
        if np.linalg.norm(cube - goal) <= np.linalg.norm(self.cube_start[:2] - goal) / 2:
            return 2
        return int(np.linalg.norm(cube - self.cube_start[:2]) > _MOVED)

    def _task_observation(self) -> dict[str, np.ndarray]:
        return {rk.CUBE_POSITION: self.cube_position, rk.GOAL_POSITION: self.goal_position}

    def _dense_reward(self) -> float:
        return push_dense_reward(self.cube_position, self.tool_position, self.goal_position)


__all__ = ["BowlEnv", "PickEnv", "PushEnv"]
