"""Names of observation, info and batch keys: the one place they are spelled out.

Every other module imports these constants instead of writing the strings. The module lives at the top of the
package (not in ``rrlfd.data``, as STYLE.md suggests) because the envs, the lowest layer, need it and must not
import the data layer.
"""

# Camera frames produced by the envs (one frame per step; stacking happens in a wrapper or the data pipeline).
DEPTH = "depth"
"""uint8 [H, W] depth image (UR5)."""
RGB = "rgb"
"""uint8 [H, W, 3] colour image (Adroit; optional for UR5)."""
IMAGE_KEYS = (DEPTH, RGB)

# UR5 proprioception (the spec's ROBOT features, in sorted order).
GRIP_STATE = "grip_state"
"""float32 [1]: finger closure, 0 open ... ~1.049 closed."""
GRIP_VELOCITY = "grip_velocity"
"""float32 [1]: +2 fully open, -2 closed, otherwise the commanded gripper velocity."""
LINEAR_VELOCITY = "linear_velocity"
"""float32 [3]: tool linear velocity, m/s."""
TOOL_POSITION = "tool_position"
"""float32 [3]: tool position in the robot-base frame, m."""

# UR5 full-state keys (object positions, for the "full state" baselines and scripted experts).
CUBE_POSITION = "cube_position"
BOWL_POSITION = "bowl_position"
GOAL_POSITION = "goal_position"

# Adroit proprioception (the spec's ROBOT features, in this order, not sorted).
QPOS = "qpos"
QVEL = "qvel"
PALM_POS = "palm_pos"
TACTILE = "tactile"
FULL_STATE = "full_state"
"""float32 [S]: the env's own state vector (Adroit: the Gymnasium-Robotics v1 observation)."""

# Info keys.
INFO_SUCCESS = "success"
"""bool: the task counts as solved (UR5: at this step; Adroit: by the DAPG rule, so far in the episode)."""
INFO_SUCCESS_ANY = "success_any"
"""bool: the goal was reached at some step so far (Adroit)."""
INFO_GOAL_ACHIEVED = "goal_achieved"
"""bool: the goal holds at this step (Adroit)."""
INFO_FAILURE = "failure"
"""str: why the episode failed ('' if it did not)."""
INFO_GRASPED = "grasped"
"""bool: the gripper holds an object (UR5: closed with the object attached by the kinematic grasp)."""
INFO_STAGE = "stage"
"""str: the furthest of the task's ordered stages reached so far in the episode (UR5: ``UR5Env.stages``)."""

# Batch keys: what the BC data pipeline yields and the BC network consumes.
BATCH_IMAGE = "observation.image"
"""float32 [B, T*C, h, w]: stacked, augmented, cropped frames scaled to [-1, 1]."""
BATCH_PROPRIO = "observation.proprio"
"""float32 [B, P]: normalized proprioception of the current step."""
BATCH_ACTION = "action"
"""float32 [B, K, Dc]: normalized continuous action targets at the K offsets (no gripper command)."""
BATCH_RAW_ACTION = "action.raw"
"""float32 [B, D]: the recorded env action of the current step, unnormalized (for diagnostics)."""
BATCH_GRIP_LABEL = "action.grip_label"
"""int64 [B, K]: 1 = close, 0 = open, per offset (tasks with a gripper)."""
