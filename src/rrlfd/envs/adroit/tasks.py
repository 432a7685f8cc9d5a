"""The four Adroit tasks: Door, Hammer, Pen and Relocate (the ``rrlfd/Adroit*-v0`` entry points).

Observation sizes (float32 unless noted; the ROBOT dims match docs/original.md §3.3):

| task | qpos | qvel | palm_pos | tactile | robot | full_state | action | steps | camera |
|---|---|---|---|---|---|---|---|---|---|
| door | [:-2] 28 | [:-2] 28 | S_grasp 3 | sensordata[:41], ±5 | 100 | 39 | 28 | 200 | vil_camera |
| hammer | [:-6] 27 | [:-6] 27, ±1 | S_grasp 3 | sensordata[:41], ±5 | 98 | 46 | 26 | 200 | vil_camera |
| pen | [:-6] 24 | [:-6] 24 | S_grasp 3 | sensordata[20:41] 21 | 72 | 45 | 24 | 100 | fixed |
| relocate | [:-6] 30 | none | S_grasp 3 | sensordata[20:41] 21 | 54 | 39 | 30 | 200 | vil_camera |

(``±c``: clipped to [-c, c]; "robot" is the ROBOT feature size, qpos + qvel + palm_pos + tactile.)

``rgb`` is uint8 [S, S, 3]. In the v1 models ``sensordata[:20]`` are actuator forces and ``[20:41]`` the 21
touch sensors (Door, Pen, Relocate); Hammer's model puts its nail touch sensor first, so its first 41 values
are the nail sensor, 20 actuator forces and 20 touch sensors (the original took the same first 41).

Cameras: ``vil_camera`` (the original's) frames the whole table from (0, -1.2, 1.2). Pen's pen and goal pen
are a few pixels long there, so Pen defaults to ``fixed``, at (0, -0.7, 0.7), which shows the hand, the pen
and the goal pen large (``view_2``, in front of the hand, shows both pens smaller against a black
background; ``view_1``, ``view_4`` look from the side, ``view_3``, ``view_5`` from below the table).

Horizons are DAPG's (Pen 100 steps, not v1's 200); the registry's ``TimeLimit`` applies them. Pen never
terminates when the pen drops (as in v1; D4RL v0 ended the episode there).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from rrlfd.envs.adroit import _v1
from rrlfd.envs.adroit.env import AdroitEnv, ProprioLayout, SceneParam

FULL_STATE_DIMS = {"door": 39, "hammer": 46, "pen": 45, "relocate": 39}
"""Size of ``full_state`` (the v1 state observation the DAPG experts read) per task."""

_TOUCH_SENSORS = slice(20, 41)
_FIRST_41_SENSORS = slice(0, 41)
_TACTILE_CLIP = 5.0
_HAMMER_QVEL_CLIP = 1.0

# Door (D4RL door_v0.py): the hinge angle that counts as open, and the shaped reward's terms.
_DOOR_OPEN_ANGLE = 1.35
_DOOR_TARGET_ANGLE = 1.57
_DOOR_HANDLE_WEIGHT = 0.1
_DOOR_ANGLE_WEIGHT = 0.1
_DOOR_VELOCITY_WEIGHT = 1e-5
_DOOR_BONUSES = ((0.2, 2.0), (1.0, 8.0), (_DOOR_OPEN_ANGLE, 10.0))  # (hinge angle exceeded, bonus)

# Hammer (D4RL hammer_v0.py).
_NAIL_GOAL_DISTANCE = 0.01
_HAMMER_GRASP_WEIGHT = 0.1
_HAMMER_NAIL_WEIGHT = 10.0
_HAMMER_VELOCITY_WEIGHT = 1e-2
_HAMMER_LIFT_HEIGHT = 0.04
_HAMMER_LIFT_BONUS = 2.0
_HAMMER_NAIL_BONUSES = ((0.02, 25.0), (_NAIL_GOAL_DISTANCE, 75.0))  # (nail-to-goal distance below, bonus)

# Pen (D4RL pen_v0.py).
_PEN_GOAL_DISTANCE = 0.075
_PEN_GOAL_SIMILARITY = 0.95
_PEN_CLOSE_SIMILARITY = 0.9
_PEN_CLOSE_BONUS = 10.0
_PEN_GOAL_BONUS = 50.0
_PEN_DROP_HEIGHT = 0.075
_PEN_DROP_PENALTY = 5.0
_PEN_SUCCESS_STEPS = 20

# Relocate (D4RL relocate_v0.py).
_BALL_GOAL_DISTANCE = 0.1
_BALL_CLOSE_DISTANCE = 0.05
_RELOCATE_GRASP_WEIGHT = 0.1
_RELOCATE_LIFT_HEIGHT = 0.04
_RELOCATE_LIFT_BONUS = 1.0
_RELOCATE_TARGET_WEIGHT = 0.5
_RELOCATE_GOAL_BONUS = 10.0
_RELOCATE_CLOSE_BONUS = 20.0


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b))


def _clipped_41_sensors_layout(num_object_dofs: int, qvel_clip: float | None = None) -> ProprioLayout:
    """The Door and Hammer layout: qpos and qvel, and the first 41 sensor values clipped to [-5, 5]."""
    return ProprioLayout(
        num_object_dofs=num_object_dofs,
        has_qvel=True,
        qvel_clip=qvel_clip,
        tactile=_FIRST_41_SENSORS,
        tactile_clip=_TACTILE_CLIP,
    )


class DoorEnv(AdroitEnv):
    """Undo the latch and swing the door open (goal: hinge at least 1.35 rad)."""

    task: ClassVar[str] = "door"
    full_state_dim: ClassVar[int] = FULL_STATE_DIMS["door"]
    proprio_layout: ClassVar[ProprioLayout] = _clipped_41_sensors_layout(num_object_dofs=2)
    _v1_class: ClassVar[type[MujocoEnv]] = _v1.AdroitHandDoorEnv

    def _hinge_angle(self) -> float:
        return float(self.data.qpos[self._sim.door_hinge_addrs])

    def _goal_achieved(self) -> bool:
        return self._hinge_angle() >= _DOOR_OPEN_ANGLE

    def _shaped_reward(self) -> float:
        sim, angle = self._sim, self._hinge_angle()
        handle = self.data.site_xpos[sim.handle_site_id]
        palm = self.data.site_xpos[sim.grasp_site_id]
        reward = -_DOOR_HANDLE_WEIGHT * _distance(palm, handle)
        reward -= _DOOR_ANGLE_WEIGHT * (angle - _DOOR_TARGET_ANGLE) ** 2
        reward -= _DOOR_VELOCITY_WEIGHT * float(np.sum(self.data.qvel**2))
        return reward + sum(bonus for threshold, bonus in _DOOR_BONUSES if angle > threshold)

    def _scene_params(self) -> tuple[SceneParam, ...]:
        return (SceneParam("body_pos", self._sim.door_body_id),)


class HammerEnv(AdroitEnv):
    """Pick up the hammer and drive the nail into the board (goal: nail within 1 cm of its goal)."""

    task: ClassVar[str] = "hammer"
    full_state_dim: ClassVar[int] = FULL_STATE_DIMS["hammer"]
    proprio_layout: ClassVar[ProprioLayout] = _clipped_41_sensors_layout(
        num_object_dofs=6, qvel_clip=_HAMMER_QVEL_CLIP
    )
    _v1_class: ClassVar[type[MujocoEnv]] = _v1.AdroitHandHammerEnv

    def _nail_to_goal(self) -> float:
        sim = self._sim
        return _distance(self.data.site_xpos[sim.target_obj_site_id], self.data.site_xpos[sim.goal_site_id])

    def _goal_achieved(self) -> bool:
        return self._nail_to_goal() < _NAIL_GOAL_DISTANCE

    def _shaped_reward(self) -> float:
        sim, data = self._sim, self.data
        hammer = data.xpos[sim.obj_body_id]
        head = data.site_xpos[sim.tool_site_id]
        nail = data.site_xpos[sim.target_obj_site_id]
        nail_to_goal = self._nail_to_goal()
        reward = -_HAMMER_GRASP_WEIGHT * _distance(data.site_xpos[sim.S_grasp_site_id], hammer)
        reward -= _distance(head, nail)
        reward -= _HAMMER_NAIL_WEIGHT * nail_to_goal
        reward -= _HAMMER_VELOCITY_WEIGHT * float(np.linalg.norm(data.qvel))
        if hammer[2] > _HAMMER_LIFT_HEIGHT and head[2] > _HAMMER_LIFT_HEIGHT:
            reward += _HAMMER_LIFT_BONUS
        return reward + sum(bonus for threshold, bonus in _HAMMER_NAIL_BONUSES if nail_to_goal < threshold)

    def _scene_params(self) -> tuple[SceneParam, ...]:
        return (SceneParam("body_pos", self._sim.target_body_id),)


class PenEnv(AdroitEnv):
    """Turn the pen in the hand to the goal orientation (goal: within 7.5 cm, direction cosine above 0.95)."""

    task: ClassVar[str] = "pen"
    default_camera: ClassVar[str] = "fixed"
    success_threshold: ClassVar[int] = _PEN_SUCCESS_STEPS
    full_state_dim: ClassVar[int] = FULL_STATE_DIMS["pen"]
    proprio_layout: ClassVar[ProprioLayout] = ProprioLayout(
        num_object_dofs=6, has_qvel=True, qvel_clip=None, tactile=_TOUCH_SENSORS, tactile_clip=None
    )
    _v1_class: ClassVar[type[MujocoEnv]] = _v1.AdroitHandPenEnv

    def _distance_and_similarity(self) -> tuple[float, float]:
        sim, sites = self._sim, self.data.site_xpos
        pen_direction = (sites[sim.obj_t_site_id] - sites[sim.obj_b_site_id]) / sim.pen_length
        goal_direction = (sites[sim.tar_t_site_id] - sites[sim.tar_b_site_id]) / sim.tar_length
        distance = _distance(self.data.xpos[sim.obj_body_id], sites[sim.eps_ball_site_id])
        return distance, float(np.dot(pen_direction, goal_direction))

    def _goal_achieved(self) -> bool:
        distance, similarity = self._distance_and_similarity()
        return distance < _PEN_GOAL_DISTANCE and similarity > _PEN_GOAL_SIMILARITY

    def _shaped_reward(self) -> float:
        distance, similarity = self._distance_and_similarity()
        reward = -distance + similarity
        if distance < _PEN_GOAL_DISTANCE and similarity > _PEN_CLOSE_SIMILARITY:
            reward += _PEN_CLOSE_BONUS
        if distance < _PEN_GOAL_DISTANCE and similarity > _PEN_GOAL_SIMILARITY:
            reward += _PEN_GOAL_BONUS
        if self.data.xpos[self._sim.obj_body_id][2] < _PEN_DROP_HEIGHT:
            reward -= _PEN_DROP_PENALTY
        return reward

    def _scene_params(self) -> tuple[SceneParam, ...]:
        return (SceneParam("body_quat", self._sim.target_obj_body_id),)

    def _on_sim_state_set(self) -> None:
        # v1 measures the (rigid) pens' lengths in reset_model; an env restored before a reset needs them too.
        sim, sites = self._sim, self.data.site_xpos
        sim.pen_length = np.linalg.norm(sites[sim.obj_t_site_id] - sites[sim.obj_b_site_id])
        sim.tar_length = np.linalg.norm(sites[sim.tar_t_site_id] - sites[sim.tar_b_site_id])


class RelocateEnv(AdroitEnv):
    """Pick up the ball and move it to the target (goal: ball within 10 cm of the target)."""

    task: ClassVar[str] = "relocate"
    full_state_dim: ClassVar[int] = FULL_STATE_DIMS["relocate"]
    proprio_layout: ClassVar[ProprioLayout] = ProprioLayout(
        num_object_dofs=6, has_qvel=False, qvel_clip=None, tactile=_TOUCH_SENSORS, tactile_clip=None
    )
    _v1_class: ClassVar[type[MujocoEnv]] = _v1.AdroitHandRelocateEnv

    def _ball_and_target(self) -> tuple[np.ndarray, np.ndarray]:
        sim = self._sim
        return self.data.xpos[sim.obj_body_id], self.data.site_xpos[sim.target_obj_site_id]

    def _goal_achieved(self) -> bool:
        return _distance(*self._ball_and_target()) < _BALL_GOAL_DISTANCE

    def _shaped_reward(self) -> float:
        ball, target = self._ball_and_target()
        palm = self.data.site_xpos[self._sim.S_grasp_site_id]
        ball_to_target = _distance(ball, target)
        reward = -_RELOCATE_GRASP_WEIGHT * _distance(palm, ball)
        if ball[2] > _RELOCATE_LIFT_HEIGHT:
            reward += _RELOCATE_LIFT_BONUS
            reward -= _RELOCATE_TARGET_WEIGHT * (_distance(palm, target) + ball_to_target)
        if ball_to_target < _BALL_GOAL_DISTANCE:
            reward += _RELOCATE_GOAL_BONUS
        if ball_to_target < _BALL_CLOSE_DISTANCE:
            reward += _RELOCATE_CLOSE_BONUS
        return reward

    def _scene_params(self) -> tuple[SceneParam, ...]:
        sim = self._sim
        return (SceneParam("body_pos", sim.obj_body_id), SceneParam("site_pos", sim.target_obj_site_id))


__all__ = ["FULL_STATE_DIMS", "DoorEnv", "HammerEnv", "PenEnv", "RelocateEnv"]
