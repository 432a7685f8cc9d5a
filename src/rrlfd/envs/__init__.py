"""Task suites as Gymnasium envs: UR5 in PyBullet (Pick, Bowl, Push), Adroit in MuJoCo (Door, ...).

Importing this package registers every task (``rrlfd envs`` lists them); the simulators are imported only when
an env is built.
"""

from typing import Any

from rrlfd import keys as rk
from rrlfd.envs.registry import TASKS, TaskSpec, get_task, make_env, register_task, stage_names
from rrlfd.envs.rollout import EpisodeResult, Policy, run_episode
from rrlfd.envs.wrappers import FrameStack

_UR5_PROPRIO = (rk.GRIP_STATE, rk.GRIP_VELOCITY, rk.LINEAR_VELOCITY, rk.TOOL_POSITION)
_GYM_PREFIXES = {"ur5": "UR5", "adroit": "Adroit"}
_SUITE_FIELDS: dict[str, dict[str, Any]] = {
    "ur5": {"image_key": rk.DEPTH, "gripper_index": 0},
    "adroit": {"image_key": rk.RGB, "gripper_index": None},
}
"""The ``TaskSpec`` fields every task of a suite shares."""


def _register(
    suite: str,
    name: str,
    entry_class: str,
    proprio_keys: tuple[str, ...],
    full_state_keys: tuple[str, ...],
    action_dim: int,
    horizon: int,
    description: str,
) -> None:
    """Register ``rrlfd/{UR5|Adroit}{Name}-v0``, built by ``rrlfd.envs.{suite}.tasks:{entry_class}``."""
    register_task(
        TaskSpec(
            name=name,
            suite=suite,
            gym_id=f"rrlfd/{_GYM_PREFIXES[suite]}{name.capitalize()}-v0",
            entry_point=f"rrlfd.envs.{suite}.tasks:{entry_class}",
            proprio_keys=proprio_keys,
            full_state_keys=full_state_keys,
            action_dim=action_dim,
            max_episode_steps=horizon,
            description=description,
            **_SUITE_FIELDS[suite],
        )
    )


_UR5 = {
    # name: (entry class, full-state keys, horizon, description)
    "pick": ("PickEnv", (rk.CUBE_POSITION,), 200, "UR5 lifts a cube (edge 3-8 cm) above 8 cm"),
    "bowl": ("BowlEnv", (rk.BOWL_POSITION, rk.CUBE_POSITION), 600, "UR5 puts a cube into a bowl"),
    "push": ("PushEnv", (rk.CUBE_POSITION, rk.GOAL_POSITION), 300, "UR5 pushes a cube into a goal region"),
}
for _name, (_cls, _state_keys, _horizon, _desc) in _UR5.items():
    _register("ur5", _name, _cls, _UR5_PROPRIO, _state_keys, 4, _horizon, _desc)

_ADROIT = {
    # name: (entry class, action dim, horizon, has qvel, description)
    "door": ("DoorEnv", 28, 200, True, "Adroit hand opens a door"),
    "hammer": ("HammerEnv", 26, 200, True, "Adroit hand hammers a nail"),
    "pen": ("PenEnv", 24, 100, True, "Adroit hand turns a pen to a goal orientation"),
    "relocate": ("RelocateEnv", 30, 200, False, "Adroit hand moves a ball to a target"),
}
for _name, (_cls, _dim, _horizon, _has_qvel, _desc) in _ADROIT.items():
    _proprio = (
        (rk.QPOS, rk.QVEL, rk.PALM_POS, rk.TACTILE) if _has_qvel else (rk.QPOS, rk.PALM_POS, rk.TACTILE)
    )
    _register("adroit", _name, _cls, _proprio, (rk.FULL_STATE,), _dim, _horizon, _desc)

__all__ = [
    "TASKS",
    "EpisodeResult",
    "FrameStack",
    "Policy",
    "TaskSpec",
    "get_task",
    "stage_names",
    "make_env",
    "register_task",
    "run_episode",
]
