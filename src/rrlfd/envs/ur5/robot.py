"""The robot in a PyBullet scene: loading it, tool-velocity control of the arm, the gripper's kinematic grasp.

Control follows Mime's ``ArmPositionController`` (docs/original.md §3.1.2): the commanded tool linear velocity
is integrated into a tool target at 240 Hz, the target is tracked by inverse kinematics with the tool
orientation fixed, and targets outside the workspace box, IK failures and joint jumps above 0.2 rad are
rejected (the robot holds). We solve IK once per ``ik_substeps`` physics substeps (default: once per 10 Hz
control step) and drive the joints at the constant velocities that reach the IK solution at the end of those
substeps (Mime sets a position target at every substep); ``benchmarks/ur5_env_speed.md`` measures the tracking
error against IK at every substep.

The gripper follows Mime's ``RobotiqGripperController``: a positive command opens, a negative one closes, 0
changes nothing; closing advances each finger until it touches something or reaches its limit; when closing
completes (or a 0 command arrives while closing), an object that both fingers touch is attached to the palm
with a fixed constraint (the kinematic grasp); opening releases it at once.

Shapes: J arm joints (6), F fingers (2).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pybullet as p

from rrlfd.envs.ur5.kinematics import UR5Kinematics, quaternion_matrix
from rrlfd.envs.ur5.model import (
    ARM_EFFORTS,
    ARM_JOINT_NAMES,
    FINGER_FORCE,
    FINGER_JOINT_NAMES,
    FINGER_TRAVEL,
    INITIAL_JOINTS,
    NUM_ARM_JOINTS,
    NUM_FINGERS,
    PALM_LINK,
    TOOL_LINK,
    TOOL_ORIENTATION,
)

# Control.
SIM_DT = 1.0 / 240.0
MAX_JOINT_JUMP = 0.2
"""Largest joint change (rad) accepted from one IK solution (Mime: 'IK solution discontinuity')."""

# Gripper control.
GRIP_STATE_CLOSED = 1.0490666666666801
"""grip_state when the fingers are fully closed (the RRLfD fork's constant; 0 is fully open)."""
MAX_GRIP_VELOCITY = 2.0
_FINGER_SPEED_PER_UNIT = 0.03
"""Finger speed (m/s) per unit of grip command: full closure takes 0.75 s at the maximum command 2."""
_FINGER_POSITION_GAIN = 0.2
_BLOCKING_FORCE = 0.5
"""Normal force (N) from a non-robot body that stops a finger (Mime: a blocking moment on each phalanx)."""


class GripState(enum.IntEnum):
    """The gripper's state machine, as Mime's ``GraspState``."""

    OPENED = 0
    CLOSED = 1
    OPENING = 2
    CLOSING = 3


@dataclass(frozen=True)
class RobotIds:
    """PyBullet indices of the robot's body, joints and links."""

    body: int
    arm_joints: tuple[int, ...]
    finger_joints: tuple[int, ...]
    palm_link: int
    tool_link: int


def load_robot(urdf_path: str, client: int) -> RobotIds:
    """Load the robot URDF at the origin (fixed base) and find its joint and link indices.

    Args:
        urdf_path: a file holding ``ur5_urdf()``.
        client: the PyBullet physics client.

    Returns:
        The indices.
    """
    body = p.loadURDF(
        urdf_path,
        useFixedBase=True,
        flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES,
        physicsClientId=client,
    )
    names: dict[str, int] = {}
    links: dict[str, int] = {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        names[info[1].decode()] = j
        links[info[12].decode()] = j
    return RobotIds(
        body=body,
        arm_joints=tuple(names[n] for n in ARM_JOINT_NAMES),
        finger_joints=tuple(names[n] for n in FINGER_JOINT_NAMES),
        palm_link=links[PALM_LINK],
        tool_link=links[TOOL_LINK],
    )


class ArmController:
    """Tool-velocity control of the arm through IK, as Mime's ``ArmPositionController``.

    docs/original.md §3.1.2.

    Every ``ik_substeps`` physics substeps (a chunk) the tool target advances by ``velocity * dt`` per substep
    (stopping at the workspace boundary), IK gives the joints of the new target, and each joint motor is
    driven at the constant velocity that reaches them at the end of the chunk (measured from the current
    joints, so the tracking error is corrected at every chunk). Rejected targets leave the target unchanged
    and the arm holds.

    Args:
        ids: the robot's indices.
        client: the PyBullet physics client.
        workspace: [2, 3] low and high corners of the box the tool target must stay in.
        ik_substeps: physics substeps per IK solve.
    """

    def __init__(self, ids: RobotIds, client: int, workspace: np.ndarray, ik_substeps: int) -> None:
        self._ids = ids
        self._client = client
        self._workspace = np.asarray(workspace, dtype=float)
        self.ik_substeps = ik_substeps
        self.kinematics = UR5Kinematics()
        self.rotation = quaternion_matrix(TOOL_ORIENTATION)
        self.tool_target = np.zeros(3)
        self.joint_target = INITIAL_JOINTS.copy()
        self._velocity = np.zeros(3)
        self._substep = ik_substeps
        self._motion_substeps = 0
        self.num_rejected = 0

    def reset(self, tool_position: np.ndarray) -> None:
        """Put the arm at Mime's initial joints, then move the tool to ``tool_position`` (pointing down).

        Raises:
            RuntimeError: if IK finds no configuration (cannot happen inside the workspace).
        """
        q = self.kinematics.inverse(np.asarray(tool_position, dtype=float), self.rotation, INITIAL_JOINTS)
        if q is None:
            raise RuntimeError(f"no IK solution for the start position {tool_position}.")
        self.set_joints(q, np.zeros(NUM_ARM_JOINTS))
        self.restore(tool_position, q)
        self.num_rejected = 0

    def restore(self, tool_target: np.ndarray, joint_target: np.ndarray) -> None:
        """Set the controller's targets (``reset``, ``set_sim_state``) and hold the arm there."""
        self.tool_target = np.array(tool_target, dtype=float)
        self.joint_target = np.array(joint_target, dtype=float)
        self._velocity = np.zeros(3)
        self._substep = self.ik_substeps
        self._motion_substeps = 0
        self._drive(np.zeros(NUM_ARM_JOINTS))

    def set_joints(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Teleport the arm joints to ``q`` [J] with velocities ``dq`` [J]."""
        for joint, qi, dqi in zip(self._ids.arm_joints, q, dq, strict=True):
            p.resetJointState(self._ids.body, joint, float(qi), float(dqi), physicsClientId=self._client)

    def joint_positions(self) -> np.ndarray:
        """[J] measured arm joint positions."""
        states = p.getJointStates(self._ids.body, self._ids.arm_joints, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        """[J] measured arm joint velocities."""
        states = p.getJointStates(self._ids.body, self._ids.arm_joints, physicsClientId=self._client)
        return np.array([s[1] for s in states])

    def joint_error(self) -> np.ndarray:
        """[J] joint target minus measured position (Mime fails the episode when any exceeds 0.1 rad)."""
        return self.joint_target - self.joint_positions()

    def command(self, linear_velocity: np.ndarray) -> None:
        """Set the tool linear velocity [3] (m/s) for the next control step."""
        self._velocity = np.asarray(linear_velocity, dtype=float)

    def substep(self) -> None:
        """Call before each physics substep: plans a chunk at its start, stops the motion at its end."""
        if self._substep == self.ik_substeps:
            self._plan_chunk()
        self._substep += 1
        if self._substep == self._motion_substeps and self._motion_substeps < self.ik_substeps:
            self._drive(np.zeros(NUM_ARM_JOINTS))  # The target stopped at the workspace boundary.

    def _plan_chunk(self) -> None:
        """Advance the tool target over the next chunk (as far as the workspace allows) and solve IK."""
        self._substep = 0
        q_now = self.joint_positions()
        self._motion_substeps = self.ik_substeps
        if self._velocity.any():
            offsets = np.arange(1, self.ik_substeps + 1)[:, None] * (self._velocity * SIM_DT)  # [M, 3]
            points = self.tool_target + offsets
            inside = np.all((points >= self._workspace[0]) & (points <= self._workspace[1]), axis=1)
            num_inside = len(inside) if inside.all() else int(np.argmin(inside))
            q_new = None
            if num_inside:
                q_new = self.kinematics.inverse(points[num_inside - 1], self.rotation, q_now)
            if q_new is not None and np.abs(q_new - q_now).max() <= MAX_JOINT_JUMP:
                self.tool_target = points[num_inside - 1]
                self.joint_target = q_new
                self._motion_substeps = num_inside
            else:
                self.num_rejected += 1
        self._drive((self.joint_target - q_now) / (self._motion_substeps * SIM_DT))

    def _drive(self, joint_velocity: np.ndarray) -> None:
        p.setJointMotorControlArray(
            self._ids.body,
            self._ids.arm_joints,
            p.VELOCITY_CONTROL,
            targetVelocities=joint_velocity.tolist(),
            forces=ARM_EFFORTS,
            physicsClientId=self._client,
        )


class Gripper:
    """The two-finger gripper's controller with Mime's kinematic grasp (see the module docstring).

    Args:
        ids: the robot's indices.
        client: the PyBullet physics client.
    """

    def __init__(self, ids: RobotIds, client: int) -> None:
        self._ids = ids
        self._client = client
        self.state = GripState.OPENED
        self.velocity = 0.0
        self._opening_speed = MAX_GRIP_VELOCITY
        self.finger_target = np.zeros(NUM_FINGERS)
        self.blocked = np.zeros(NUM_FINGERS, dtype=bool)
        self.graspable: tuple[int, ...] = ()
        self.attached: int | None = None
        self.attach_pose: tuple[np.ndarray, np.ndarray] = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        self._constraint: int | None = None

    def reset(self, graspable: tuple[int, ...]) -> None:
        """Open the fingers fully, with nothing attached; ``graspable`` lists the bodies it may grasp."""
        self.graspable = graspable
        self.state = GripState.OPENED
        self.velocity = 0.0
        self._opening_speed = MAX_GRIP_VELOCITY
        self.finger_target = np.zeros(NUM_FINGERS)
        self.blocked = np.zeros(NUM_FINGERS, dtype=bool)
        self.attached = None
        self._constraint = None
        for joint in self._ids.finger_joints:
            p.resetJointState(self._ids.body, joint, 0.0, 0.0, physicsClientId=self._client)
        self._apply()

    @property
    def observed_velocity(self) -> float:
        """Mime's ``controller.state``: +2 fully open, -2 closed, otherwise the commanded velocity."""
        if self.state == GripState.OPENED:
            return MAX_GRIP_VELOCITY
        if self.state == GripState.CLOSED:
            return -MAX_GRIP_VELOCITY
        return self.velocity

    @property
    def grasped(self) -> bool:
        """Closed with an object attached (Mime's ``grasped()``)."""
        return self.state == GripState.CLOSED and self.attached is not None

    @property
    def opened(self) -> bool:
        """Fully open (Mime's ``opened()``)."""
        return self.state == GripState.OPENED

    def finger_positions(self) -> np.ndarray:
        """[F] measured finger closures (m, 0 = open)."""
        states = p.getJointStates(self._ids.body, self._ids.finger_joints, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def grip_state(self) -> float:
        """Finger closure in [0, 1.049]: 0 fully open, ``GRIP_STATE_CLOSED`` fully closed."""
        closure = float(np.clip(self.finger_positions().mean() / FINGER_TRAVEL, 0.0, 1.0))
        return closure * GRIP_STATE_CLOSED

    def command(self, velocity: float) -> None:
        """Set the grip velocity: > 0 opens, < 0 closes, 0 leaves the state as it is."""
        if velocity > 0 and self.state != GripState.OPENED:
            self.state = GripState.OPENING
            self._opening_speed = velocity
        elif velocity < 0 and self.state != GripState.CLOSED:
            self.state = GripState.CLOSING
        self.velocity = float(velocity)

    def substep(self) -> None:
        """Advance the fingers by one physics substep."""
        if self.state == GripState.OPENING:
            self.detach()
            self.finger_target = np.maximum(self.finger_target - self._step(self._opening_speed), 0.0)
            self.blocked[:] = False
            if not self.finger_target.any():
                self.state = GripState.OPENED
            self._apply()
        elif self.state == GripState.CLOSING:
            contacts = [self._finger_contacts(i) for i in range(NUM_FINGERS)]
            self.blocked = np.array([bool(c) for c in contacts])
            movable = ~self.blocked & (self.finger_target < FINGER_TRAVEL)
            if self.velocity < 0 and movable.any():
                step = np.where(movable, self._step(-self.velocity), 0.0)
                self.finger_target = np.minimum(self.finger_target + step, FINGER_TRAVEL)
                self._apply()
            else:
                shared = set(self.graspable).intersection(*contacts)
                if shared:
                    self.attach(min(shared))
                self.state = GripState.CLOSED

    def attach(self, body: int, pose: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Fix ``body`` to the palm at its current relative pose (or at ``pose``, palm frame)."""
        if pose is None:
            palm = p.getLinkState(self._ids.body, self._ids.palm_link, physicsClientId=self._client)
            obj = p.getBasePositionAndOrientation(body, physicsClientId=self._client)
            inv_pos, inv_orn = p.invertTransform(palm[4], palm[5])
            rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, obj[0], obj[1])
            pose = (np.array(rel_pos), np.array(rel_orn))
        self.attached = body
        self.attach_pose = pose
        self._constraint = p.createConstraint(
            self._ids.body,
            self._ids.palm_link,
            body,
            -1,
            p.JOINT_FIXED,
            (0, 0, 0),
            [float(x) for x in pose[0]],
            (0, 0, 0),
            [float(x) for x in pose[1]],
            physicsClientId=self._client,
        )
        self._set_finger_collisions(body, enable=False)

    def detach(self) -> None:
        """Release the attached body, if any."""
        if self._constraint is not None:
            p.removeConstraint(self._constraint, physicsClientId=self._client)
            self._constraint = None
        if self.attached is not None:
            self._set_finger_collisions(self.attached, enable=True)
            self.attached = None

    def restore(
        self,
        state: GripState,
        velocity: float,
        opening_speed: float,
        finger_target: np.ndarray,
        blocked: np.ndarray,
    ) -> None:
        """Set the controller's internal state (for ``set_sim_state``); the attachment is restored apart."""
        self.state = GripState(state)
        self.velocity = float(velocity)
        self._opening_speed = float(opening_speed)
        self.finger_target = np.array(finger_target, dtype=float)
        self.blocked = np.array(blocked, dtype=bool)
        self._apply()

    @property
    def opening_speed(self) -> float:
        """The speed the fingers open at (the last positive command)."""
        return self._opening_speed

    def _step(self, speed: float) -> float:
        return speed * _FINGER_SPEED_PER_UNIT * SIM_DT

    def _finger_contacts(self, finger: int) -> tuple[int, ...]:
        """Bodies (not the robot) pressing on a finger with at least the blocking force."""
        points = p.getContactPoints(
            bodyA=self._ids.body, linkIndexA=self._ids.finger_joints[finger], physicsClientId=self._client
        )
        return tuple(sorted({pt[2] for pt in points if pt[2] != self._ids.body and pt[9] > _BLOCKING_FORCE}))

    def _set_finger_collisions(self, body: int, enable: bool) -> None:
        for joint in self._ids.finger_joints:
            p.setCollisionFilterPair(
                self._ids.body, body, joint, -1, int(enable), physicsClientId=self._client
            )

    def _apply(self) -> None:
        p.setJointMotorControlArray(
            self._ids.body,
            self._ids.finger_joints,
            p.POSITION_CONTROL,
            targetPositions=[float(x) for x in self.finger_target],
            forces=[FINGER_FORCE] * NUM_FINGERS,
            positionGains=[_FINGER_POSITION_GAIN] * NUM_FINGERS,
            physicsClientId=self._client,
        )
