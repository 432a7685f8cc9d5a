"""The UR5 tasks of Mime (Pick, Bowl) and our Push, in PyBullet, with a primitive-shape UR5 written by us.

``make_env("pick" | "bowl" | "push", image_size=..., ...)`` builds them through the registry; the options are
those of :class:`UR5EnvConfig`.
"""

from rrlfd.envs.ur5.env import UR5Env, UR5EnvConfig
from rrlfd.envs.ur5.scene import DEFAULT_VIEWPOINT, Viewpoint, depth_to_uint8, sample_viewpoints
from rrlfd.envs.ur5.tasks import BowlEnv, PickEnv, PushEnv

__all__ = [
    "DEFAULT_VIEWPOINT",
    "BowlEnv",
    "PickEnv",
    "PushEnv",
    "UR5Env",
    "UR5EnvConfig",
    "Viewpoint",
    "depth_to_uint8",
    "sample_viewpoints",
]
