"""Scripted experts of the UR5 tasks, after Mime's ``ScriptAgent`` and ``Script``.

docs/original.md §3.1.5-3.1.7.

A script is a sequence of primitives, each a generator of partial action updates:

- ``tool_move``: a trapezoidal velocity profile from the controller's current tool target to a goal (full
  speed after at most 1 s of linear ramp, the same ramp down at the end, sampled every 0.1 s);
- ``grip_close``: -2 for up to 2 s or until an object is grasped, then one 0;
- ``grip_open``: +2 for up to 5 s or until the gripper is fully open.

As in Mime the expert keeps a persistent action (zero velocity and zero grip at the start) and each update
changes only the components it sets, so a gripper command carries over while the arm moves. Each component is
clipped to the action space. A primitive's plan (its start point, the positions it reads) is computed when it
starts, i.e. after the previous one ended. When the script is exhausted, ``finished`` turns True and ``act``
returns zero velocity with a 0 grip command (the gripper keeps its state).

Push (our task, see ``rrlfd.envs.ur5.tasks``) has no Mime script; its expert closes the gripper into a compact
pusher, lifts, then pushes the cube in two straight, axis-aligned strokes (first along x onto the goal's x,
then along +y into the goal), re-reading the cube position before each stroke.

Shapes: T steps of a velocity profile.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import gymnasium as gym
import numpy as np

from rrlfd.envs.rollout import Observation
from rrlfd.envs.ur5.env import CONTROL_DT, UR5Env
from rrlfd.envs.ur5.robot import MAX_GRIP_VELOCITY
from rrlfd.envs.ur5.tasks import BowlEnv, PickEnv, PushEnv
from rrlfd.errors import ConfigError

Update = tuple[float | None, np.ndarray | None]
"""A partial action: (grip velocity or None, linear velocity [3] or None)."""

_ACCEL_TIME = 1.0
"""Longest ramp (s) of the trapezoidal profile (Mime's ``t_acc``)."""
_GRIP_CLOSE_TIME = 2.0
_GRIP_OPEN_TIME = 5.0

# Pick (docs/original.md §3.1.5): heights above the cube centre.
_PICK_APPROACH = 0.1
_PICK_GRASP = 0.01
_PICK_LIFT = 0.12

# Bowl (docs/original.md §3.1.6).
_BOWL_ABOVE = 0.08
"""Height above an object's AABB height to go to before grasping or releasing."""
_BOWL_REACHABLE_Z = 0.1
"""Skills 2 and 3 run only if the object's centre is lower than this."""
_BOWL_XY_TOLERANCE = 0.01
"""Skills 0 and 1 run only if the tool is this close (xy) to the nearest object."""
_BOWL_GRASP = 0.01
_BOWL_LIFT = 0.11

# Push (ours).
_PUSH_SPEED = 0.05
"""Tool speed (m/s) while in contact with the cube."""
_PUSH_SAFE_Z = 0.1
"""Tool height that clears the cube (top <= 6 cm, fingertips 15 mm below the tool)."""
_PUSH_CONTACT_Z = 0.025
"""Tool height while pushing (fingertips 10 mm above the table)."""
_PUSH_CLEARANCE = 0.02
"""Gap left between the pusher and the cube before a stroke."""
_PUSHER_HALF_X = 0.0125
"""Half-width of the closed fingers along x (the finger width)."""
_PUSHER_HALF_Y = 0.017
"""Half-width of the closed fingers along y (closed gap 10 mm plus two 12 mm fingers)."""
_PUSH_ALIGN_TOLERANCE = 0.01
"""Skip the x stroke if the cube is this close to the goal's x."""


def trapezoidal_velocities(
    displacement: np.ndarray, max_speed: float, dt: float = CONTROL_DT, accel_time: float = _ACCEL_TIME
) -> np.ndarray:
    """Velocities of Mime's trapezoidal profile that move the tool by ``displacement``.

    The cruise velocity is displacement / t_dec with t_dec = |displacement| / max_speed; it ramps up linearly
    over t_acc = min(accel_time, t_dec) and down over the last t_acc; total time t_dec + t_acc, sampled at
    t = dt, 2 dt, ... (the last sample is 0).

    Args:
        displacement: [3] metres.
        max_speed: cruise speed, m/s.
        dt: control period, s.
        accel_time: longest ramp, s.

    Returns:
        [T, 3] velocities (T = 0 for a zero displacement).
    """
    displacement = np.asarray(displacement, dtype=float)
    t_dec = float(np.linalg.norm(displacement)) / max_speed
    if t_dec == 0.0:
        return np.zeros((0, 3))
    t_acc = min(accel_time, t_dec)
    t_end = t_dec + t_acc
    times = dt * np.arange(1, math.ceil(t_end / dt - 1e-9) + 1)
    scale = np.where(
        times <= t_acc, times / t_acc, np.where(times >= t_dec, 1 - (times - t_dec) / t_acc, 1.0)
    )
    scale = np.clip(scale, 0.0, 1.0)
    return scale[:, None] * (displacement / t_dec)


def tool_move(env: UR5Env, goal: np.ndarray, max_speed: float | None = None) -> Iterator[Update]:
    """Move the tool target in a straight line to ``goal`` [3] with the trapezoidal profile."""
    speed = env.max_linear_velocity if max_speed is None else max_speed
    for velocity in trapezoidal_velocities(np.asarray(goal) - env.tool_target, speed):
        yield None, velocity


def grip_close(env: UR5Env) -> Iterator[Update]:
    """Close for up to 2 s or until an object is grasped, then send one 0 (Mime's ``grip_close``)."""
    yield -MAX_GRIP_VELOCITY, None
    for _ in range(round(_GRIP_CLOSE_TIME / CONTROL_DT)):
        if env.grasped:
            break
        yield -MAX_GRIP_VELOCITY, None
    yield 0.0, None


def grip_open(env: UR5Env) -> Iterator[Update]:
    """Open for up to 5 s or until fully open (Mime's ``grip_open``)."""
    for _ in range(round(_GRIP_OPEN_TIME / CONTROL_DT)):
        if env.gripper_opened:
            break
        yield MAX_GRIP_VELOCITY, None


def pick_script(env: PickEnv) -> Iterator[Update]:
    """Pick (docs/original.md §3.1.5): above the cube, down to 1 cm above its centre, close, up to 12 cm."""
    cube = env.cube_position
    yield from tool_move(env, cube + (0.0, 0.0, _PICK_APPROACH))
    yield from tool_move(env, cube + (0.0, 0.0, _PICK_GRASP))
    yield from grip_close(env)
    yield from tool_move(env, cube + (0.0, 0.0, _PICK_LIFT))


def _bowl_go_above(env: BowlEnv, body: int) -> Iterator[Update]:
    """Skills 3 (cube) and 2 (bowl): go above the object to its AABB height + 8 cm, then open."""
    position = env.body_position(body)
    if position[2] >= _BOWL_REACHABLE_Z:
        return
    aabb = env.body_aabb(body)
    goal = np.array([position[0], position[1], aabb[1, 2] - aabb[0, 2] + _BOWL_ABOVE])
    yield from tool_move(env, goal)
    yield from grip_open(env)


def _bowl_nearest(env: BowlEnv) -> np.ndarray | None:
    """Centre of the object nearest to the tool in xy if it is within 1 cm, else ``None``."""
    tool = env.tool_position
    centres = [env.body_position(body) for body in (env.bowl, env.cube)]  # Mime's order: bowl, cube
    distances = [np.linalg.norm(c[:2] - tool[:2]) for c in centres]
    nearest = int(np.argmin(distances))
    return centres[nearest] if distances[nearest] < _BOWL_XY_TOLERANCE else None


def _bowl_grasp(env: BowlEnv) -> Iterator[Update]:
    """Skill 0: down to 1 cm above the nearest object's centre and close."""
    centre = _bowl_nearest(env)
    if centre is None:
        return
    yield from tool_move(env, centre + (0.0, 0.0, _BOWL_GRASP))
    yield from grip_close(env)


def _bowl_lift(env: BowlEnv) -> Iterator[Update]:
    """Skill 1: 11 cm up (Mime: -0.11 along the tool z axis, which points down)."""
    if _bowl_nearest(env) is None:
        return
    yield from tool_move(env, env.tool_target + (0.0, 0.0, _BOWL_LIFT))


def bowl_script(env: BowlEnv) -> Iterator[Update]:
    """Bowl: skills 3 (go to cube), 0 (down and grasp), 1 (go up), 2 (go to bowl and open); §3.1.6."""
    yield from _bowl_go_above(env, env.cube)
    yield from _bowl_grasp(env)
    yield from _bowl_lift(env)
    yield from _bowl_go_above(env, env.bowl)


def _push_stroke(env: PushEnv, start: np.ndarray, end: np.ndarray) -> Iterator[Update]:
    """Go above ``start`` [2], down, push in a straight line to ``end`` [2], and back up."""
    yield from tool_move(env, np.array([*start, _PUSH_SAFE_Z]))
    yield from tool_move(env, np.array([*start, _PUSH_CONTACT_Z]))
    yield from tool_move(env, np.array([*end, _PUSH_CONTACT_Z]), _PUSH_SPEED)
    yield from tool_move(env, np.array([*end, _PUSH_SAFE_Z]))


def _push_x_stroke(env: PushEnv) -> Iterator[Update]:
    cube, goal = env.cube_position, env.goal_position
    offset = goal[0] - cube[0]
    if abs(offset) < _PUSH_ALIGN_TOLERANCE:
        return
    side = math.copysign(1.0, offset)
    reach = env.cube_size / 2 + _PUSHER_HALF_X
    start = np.array([cube[0] - side * (reach + _PUSH_CLEARANCE), cube[1]])
    end = np.array([goal[0] - side * reach, cube[1]])
    yield from _push_stroke(env, start, end)


def _push_y_stroke(env: PushEnv) -> Iterator[Update]:
    cube, goal = env.cube_position, env.goal_position
    reach = env.cube_size / 2 + _PUSHER_HALF_Y
    start = np.array([cube[0], cube[1] - reach - _PUSH_CLEARANCE])
    end = np.array([cube[0], goal[1] - reach])
    yield from _push_stroke(env, start, end)


def push_script(env: PushEnv) -> Iterator[Update]:
    """Push (ours): close the fingers while rising to a safe height, then an x stroke and a +y stroke."""
    lift = tool_move(env, np.array([*env.tool_target[:2], max(env.tool_target[2], _PUSH_SAFE_Z)]))
    first = next(lift, (None, np.zeros(3)))
    yield -MAX_GRIP_VELOCITY, first[1]  # the close command is held for the rest of the episode
    yield from lift
    yield from _push_x_stroke(env)
    yield from _push_y_stroke(env)


_SCRIPTS: dict[str, tuple[type[UR5Env], Callable[..., Iterator[Update]]]] = {
    "pick": (PickEnv, pick_script),
    "bowl": (BowlEnv, bowl_script),
    "push": (PushEnv, push_script),
}


class ScriptedExpert:
    """A Mime-style scripted expert; implements the ``Policy`` protocol (see the module docstring).

    Args:
        task: ``pick``, ``bowl`` or ``push``.
    """

    def __init__(self, task: str) -> None:
        if task not in _SCRIPTS:
            raise ConfigError(
                f"no scripted expert for task {task!r}; choose one of: {', '.join(sorted(_SCRIPTS))}."
            )
        self.task = task
        self._env_class, self._script = _SCRIPTS[task]
        self._env: UR5Env | None = None
        self._steps: Iterator[Update] = iter(())
        self._action = np.zeros(4)
        self._finished = True

    def reset(self, env: gym.Env) -> None:
        """Start the script of a freshly reset ``env`` (it reads the scene through ``env.unwrapped``).

        Raises:
            ConfigError: if ``env`` is not this expert's task.
        """
        raw = env.unwrapped
        if not isinstance(raw, self._env_class):
            raise ConfigError(
                f"the {self.task!r} expert needs a {self._env_class.__name__}; got {type(raw).__name__}."
            )
        self._env = raw
        self._steps = self._script(raw)
        self._action = np.zeros(4)
        self._finished = False

    @property
    def finished(self) -> bool:
        """Whether the script is exhausted (``act`` then holds still)."""
        return self._finished

    def act(self, obs: Observation) -> np.ndarray:
        """Return the next action [4] = [grip_velocity, vx, vy, vz] of the script."""
        if self._env is None:
            raise RuntimeError("call `reset(env)` before `act`.")
        update = None if self._finished else next(self._steps, None)
        if update is None:
            self._finished = True
            return np.zeros(4, dtype=np.float32)
        grip, linear = update
        if grip is not None:
            self._action[0] = grip
        if linear is not None:
            self._action[1:] = linear
        space = self._env.action_space
        return np.clip(self._action, space.low, space.high).astype(np.float32)


def make_scripted_expert(task: str) -> ScriptedExpert:
    """Build the scripted expert of a UR5 task (``pick``, ``bowl`` or ``push``).

    Raises:
        ConfigError: for a task without a script.
    """
    return ScriptedExpert(task)


__all__ = [
    "ScriptedExpert",
    "grip_close",
    "grip_open",
    "make_scripted_expert",
    "tool_move",
    "trapezoidal_velocities",
]
