"""Dense rewards of the UR5 tasks (RRLfD's ``MimeRewardWrapper``, docs/original.md §3.4).

The env pays ``multiplier * dense + float(success)`` with ``reward="dense"``; these functions give ``dense``.
Positions are [3] arrays in the robot-base frame, metres; ``g = grip_state / 1.0490667`` is the finger
closure in [0, 1].

- Pick, type 1: ``-|cube - tool|``.
- Pick, type 2: ``-d - (1 - g) + (z_tool - z_table)`` while the cube is grasped, ``-d - (1 - g)`` while the
  cube is within 2 cm of the tool on every axis, ``-d`` otherwise (d = ``|cube - tool|``).
  In the original code an ``if`` where an ``elif`` was meant lets the generic ``distance_to_goal`` branch
  overwrite this value with ``-d``, so Pick type 2 trains on type 1 there (docs/original.md, pitfall 6). We
  implement type 2 as intended; pass ``dense_reward_type=1`` to reproduce what the original actually
  optimized.
- Bowl, type 1: ``-|cube - tool| - |cube - bowl|``.
- Bowl, type 2: Pick type 2, minus ``|cube - bowl|`` in the grasped branch.
- Push (both types): ``-|cube - tool| - |cube - goal centre|``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from rrlfd.envs.ur5.robot import GRIP_STATE_CLOSED

DenseRewardType = Literal[1, 2]
NEAR_CUBE_DISTANCE = 0.02
"""Per-axis tool-to-cube distance (m) under which type 2 adds the gripper-closure term."""


def _approach_grasp_lift(
    cube: np.ndarray, tool: np.ndarray, grip_state: float, grasped: bool, table_z: float
) -> tuple[float, bool]:
    """Type-2 shaping: the value and whether the grasped branch was taken."""
    offset = np.asarray(cube) - np.asarray(tool)
    distance = float(np.linalg.norm(offset))
    closure = grip_state / GRIP_STATE_CLOSED
    if grasped:
        return -distance - (1.0 - closure) + (float(tool[2]) - table_z), True
    if np.all(np.abs(offset) < NEAR_CUBE_DISTANCE):
        return -distance - (1.0 - closure), False
    return -distance, False


def pick_dense_reward(
    cube: np.ndarray,
    tool: np.ndarray,
    grip_state: float,
    grasped: bool,
    table_z: float,
    reward_type: DenseRewardType,
) -> float:
    """Dense Pick reward.

    Args:
        cube: [3] cube centre.
        tool: [3] tool position.
        grip_state: observed finger closure in [0, 1.049].
        grasped: whether the cube is attached to the gripper.
        table_z: the workspace's lower z bound (the spec's ``z_table = workspace[0][2]``).
        reward_type: 1 or 2 (see the module docstring).

    Returns:
        The dense term (the env adds ``float(success)``).
    """
    if reward_type == 1:
        return -float(np.linalg.norm(np.asarray(cube) - np.asarray(tool)))
    return _approach_grasp_lift(cube, tool, grip_state, grasped, table_z)[0]


def bowl_dense_reward(
    cube: np.ndarray,
    tool: np.ndarray,
    bowl: np.ndarray,
    grip_state: float,
    grasped: bool,
    table_z: float,
    reward_type: DenseRewardType,
) -> float:
    """Dense Bowl reward.

    Type 1 is Pick's type 1 minus ``|cube - bowl|``; type 2 is Pick's type 2, minus it in the grasped branch.

    Args:
        cube: [3] cube centre.
        tool: [3] tool position.
        bowl: [3] bowl centre.
        grip_state: observed finger closure in [0, 1.049].
        grasped: whether the cube is attached to the gripper.
        table_z: the workspace's lower z bound.
        reward_type: 1 or 2 (see the module docstring).

    Returns:
        The dense term.
    """
    to_bowl = float(np.linalg.norm(np.asarray(cube) - np.asarray(bowl)))
    if reward_type == 1:
        return -float(np.linalg.norm(np.asarray(cube) - np.asarray(tool))) - to_bowl
    value, grasped_branch = _approach_grasp_lift(cube, tool, grip_state, grasped, table_z)
    return value - to_bowl if grasped_branch else value


def push_dense_reward(cube: np.ndarray, tool: np.ndarray, goal: np.ndarray) -> float:
    """Dense Push reward: ``-|cube - tool| - |cube - goal|`` (the same for both types).

    Args:
        cube: [3] cube centre.
        tool: [3] tool position.
        goal: [3] centre of the goal region.

    Returns:
        The dense term.
    """
    cube = np.asarray(cube)
    return -float(np.linalg.norm(cube - np.asarray(tool))) - float(np.linalg.norm(cube - np.asarray(goal)))
