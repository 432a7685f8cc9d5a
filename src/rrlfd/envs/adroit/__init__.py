"""The Adroit ShadowHand tasks (Door, Hammer, Pen, Relocate) on Gymnasium-Robotics' MuJoCo ``v1`` envs.

Importing this package first chooses MuJoCo's headless OpenGL backend (``MUJOCO_GL``, see :mod:`.rendering`),
which must happen before mujoco is imported.
"""

from rrlfd.envs.adroit.rendering import GL_BACKEND, RenderBackendError  # isort: skip  (sets MUJOCO_GL first)
from rrlfd.envs.adroit.env import AdroitEnv, AdroitEnvConfig, DapgSuccessCounter
from rrlfd.envs.adroit.tasks import FULL_STATE_DIMS, DoorEnv, HammerEnv, PenEnv, RelocateEnv

__all__ = [
    "FULL_STATE_DIMS",
    "GL_BACKEND",
    "AdroitEnv",
    "AdroitEnvConfig",
    "DapgSuccessCounter",
    "DoorEnv",
    "HammerEnv",
    "PenEnv",
    "RelocateEnv",
    "RenderBackendError",
]
