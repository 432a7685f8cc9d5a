"""Task suites as Gymnasium envs: UR5 in PyBullet (Pick, Bowl, Push), Adroit in MuJoCo (Door, ...).

Importing this package registers every task (``rrlfd envs`` lists them); the simulators are imported only when
an env is built.
"""

from rrlfd import keys as K
from rrlfd.envs.registry import TASKS, TaskSpec, get_task, make_env, register_task
from rrlfd.envs.rollout import EpisodeResult, Policy, run_episode
from rrlfd.envs.wrappers import FrameStack

_UR5_PROPRIO = (K.GRIP_STATE, K.GRIP_VELOCITY, K.LINEAR_VELOCITY, K.TOOL_POSITION)

register_task(
    TaskSpec(
        name="pick",
        suite="ur5",
        gym_id="rrlfd/UR5Pick-v0",
        entry_point="rrlfd.envs.ur5.tasks:PickEnv",
        image_key=K.DEPTH,
        proprio_keys=_UR5_PROPRIO,
        full_state_keys=(K.CUBE_POSITION,),
        action_dim=4,
        gripper_index=0,
        max_episode_steps=200,
        description="UR5 lifts a cube (edge 3-8 cm) above 8 cm",
    )
)
register_task(
    TaskSpec(
        name="bowl",
        suite="ur5",
        gym_id="rrlfd/UR5Bowl-v0",
        entry_point="rrlfd.envs.ur5.tasks:BowlEnv",
        image_key=K.DEPTH,
        proprio_keys=_UR5_PROPRIO,
        full_state_keys=(K.BOWL_POSITION, K.CUBE_POSITION),
        action_dim=4,
        gripper_index=0,
        max_episode_steps=600,
        description="UR5 puts a cube into a bowl",
    )
)
register_task(
    TaskSpec(
        name="push",
        suite="ur5",
        gym_id="rrlfd/UR5Push-v0",
        entry_point="rrlfd.envs.ur5.tasks:PushEnv",
        image_key=K.DEPTH,
        proprio_keys=_UR5_PROPRIO,
        full_state_keys=(K.CUBE_POSITION, K.GOAL_POSITION),
        action_dim=4,
        gripper_index=0,
        max_episode_steps=300,
        description="UR5 pushes a cube into a goal region",
    )
)

_ADROIT = {
    # name: (entry class, action dim, horizon, has qvel)
    "door": ("DoorEnv", 28, 200, True, "Adroit hand opens a door"),
    "hammer": ("HammerEnv", 26, 200, True, "Adroit hand hammers a nail"),
    "pen": ("PenEnv", 24, 100, True, "Adroit hand turns a pen to a goal orientation"),
    "relocate": ("RelocateEnv", 30, 200, False, "Adroit hand moves a ball to a target"),
}
for _name, (_cls, _dim, _horizon, _has_qvel, _desc) in _ADROIT.items():
    register_task(
        TaskSpec(
            name=_name,
            suite="adroit",
            gym_id=f"rrlfd/Adroit{_name.capitalize()}-v0",
            entry_point=f"rrlfd.envs.adroit.tasks:{_cls}",
            image_key=K.RGB,
            proprio_keys=(K.QPOS, K.QVEL, K.PALM_POS, K.TACTILE)
            if _has_qvel
            else (K.QPOS, K.PALM_POS, K.TACTILE),
            full_state_keys=(K.FULL_STATE,),
            action_dim=_dim,
            gripper_index=None,
            max_episode_steps=_horizon,
            description=_desc,
        )
    )

__all__ = [
    "TASKS",
    "EpisodeResult",
    "FrameStack",
    "Policy",
    "TaskSpec",
    "get_task",
    "make_env",
    "register_task",
    "run_episode",
]
