"""Forward and closed-form inverse kinematics of the UR5 model's base-to-tool chain, in NumPy.

Shapes: J arm joints (6).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from rrlfd.envs.ur5.model import A2, A3, CHAIN, D1, D4, D5, JOINT_LIMIT, NUM_ARM_JOINTS

_HALF_PI = math.pi / 2


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """[3, 3] rotation of URDF roll-pitch-yaw angles (Rz @ Ry @ Rx)."""
    return np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)


def _transform(xyz: tuple[float, ...], rpy: tuple[float, float, float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = _rpy_matrix(rpy)
    out[:3, 3] = xyz
    return out


def quaternion_matrix(quaternion: tuple[float, float, float, float]) -> np.ndarray:
    """[3, 3] rotation matrix of a PyBullet quaternion (x, y, z, w)."""
    return np.array(p.getMatrixFromQuaternion(quaternion)).reshape(3, 3)


class UR5Kinematics:
    """Forward and closed-form inverse kinematics of the base-to-tool chain (the same table as the URDF).

    Joints 2-4 rotate about parallel axes, so the chain reduces to a planar two-link arm between the shoulder
    pan and the wrist. Writing g = pi + q2 + q3 + q4 for the wrist pitch and R1 = Rz(q1):

    - the wrist-3 centre o6 lies d4 to the side of the arm plane: -sin(q1) o6_x + cos(q1) o6_y = d4;
    - the tool z axis in the arm frame is R1^T z = Ry(g) (-sin q5, cos q5, 0);
    - the wrist-1 centre, d5 below o6 along the wrist-2 axis R1 Ry(g) e_z and 0.093 back along the side, is
      reached by the planar arm (0.425, 0.39225) from the shoulder-lift joint.

    ``inverse`` solves these and keeps the branch (shoulder side, elbow, wrist) of the starting joints, as
    Mime's analytic ``ur5_kinematics`` with the configuration "right up forward".
    """

    def __init__(self) -> None:
        self._origins = np.stack([_transform(j.xyz, j.rpy) for j in CHAIN[:NUM_ARM_JOINTS]])  # [J, 4, 4]
        self._axes = np.array([j.axis for j in CHAIN[:NUM_ARM_JOINTS]], dtype=float)  # [J, 3]
        tail = np.eye(4)
        for joint in CHAIN[NUM_ARM_JOINTS:]:
            tail = tail @ _transform(joint.xyz, joint.rpy)
        self._tail = tail
        # The tool frame relative to the wrist-3 frame: R6 = R_tool @ _TOOL_TO_WRIST3.
        self._tool_to_wrist3 = tail[:3, :3].T
        self._wrist3_to_tool = tail[:3, 3].tolist()

    def forward(self, q: np.ndarray) -> np.ndarray:
        """Return the tool pose [4, 4] in the robot-base frame at joints ``q`` [J] (by chaining the table)."""
        frame = np.eye(4)
        for i, qi in enumerate(np.asarray(q, dtype=float)):
            rot = np.eye(4)
            axis = "z" if self._axes[i, 2] else "y"
            rot[:3, :3] = _rpy_matrix((0.0, 0.0, qi) if axis == "z" else (0.0, qi, 0.0))
            frame = frame @ self._origins[i] @ rot
        return frame @ self._tail

    def inverse(self, position: np.ndarray, rotation: np.ndarray, q_near: np.ndarray) -> np.ndarray | None:
        """Return the joints [J] that put the tool at a pose, on the branch of ``q_near``, or ``None``.

        Args:
            position: [3] target tool position in the robot-base frame.
            rotation: [3, 3] target tool orientation.
            q_near: [J] joints that pick the branch; each solved angle is the equivalent (mod 2 pi) nearest
                to it.

        Returns:
            [J] joints, or ``None`` if the pose is out of reach or at a wrist singularity.
        """
        r6 = (np.asarray(rotation, dtype=float) @ self._tool_to_wrist3).tolist()  # wrist-3 orientation
        off = self._wrist3_to_tool
        x = float(position[0]) - (r6[0][0] * off[0] + r6[0][1] * off[1] + r6[0][2] * off[2])
        y = float(position[1]) - (r6[1][0] * off[0] + r6[1][1] * off[1] + r6[1][2] * off[2])
        z = float(position[2]) - (r6[2][0] * off[0] + r6[2][1] * off[1] + r6[2][2] * off[2])
        radius = math.hypot(x, y)
        if radius <= abs(D4):
            return None
        q_ref = [float(v) for v in q_near]
        phi, offset = math.atan2(y, x), math.asin(D4 / radius)
        q1 = _nearest_angle(phi - offset, phi - math.pi + offset, q_ref[0])
        c1, s1 = math.cos(q1), math.sin(q1)
        # The tool z axis (the wrist-3 frame's y axis) in the arm frame: Ry(g) (-sin q5, cos q5, 0).
        zx, zy, zz = r6[0][1], r6[1][1], r6[2][1]
        ux, uy, uz = c1 * zx + s1 * zy, -s1 * zx + c1 * zy, zz
        a5 = math.acos(max(-1.0, min(1.0, uy)))
        q5 = _nearest_angle(a5, -a5, q_ref[4])
        s5, c5 = math.sin(q5), math.cos(q5)
        if abs(s5) < _SINGULAR_SIN:
            return None
        g = math.atan2(uz / s5, -ux / s5)
        cg, sg = math.cos(g), math.sin(g)
        # Wrist 3: Ry(q6) = Rz(q5)^T Ry(g)^T R1^T R6; its first row gives cos and sin of q6.
        row = (c5 * cg * c1 - s5 * s1, c5 * cg * s1 + s5 * c1, -c5 * sg)
        m00 = row[0] * r6[0][0] + row[1] * r6[1][0] + row[2] * r6[2][0]
        m02 = row[0] * r6[0][2] + row[1] * r6[1][2] + row[2] * r6[2][2]
        q6 = math.atan2(m02, m00)
        # Planar arm from the shoulder-lift joint to the wrist-1 centre, in the arm plane (x1, z1).
        px = c1 * x + s1 * y - D5 * sg
        pz = z - D1 - D5 * cg
        l1, l2 = -A2, -A3
        c3 = (px * px + pz * pz - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        if abs(c3) > 1.0:
            return None
        a3 = math.acos(c3)
        q3 = _nearest_angle(a3, -a3, q_ref[2])
        alpha = math.atan2(px, pz) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
        q2 = alpha - _HALF_PI
        q4 = g - alpha - q3 - _HALF_PI
        q = [
            ref + (angle - ref + math.pi) % _TWO_PI - math.pi
            for angle, ref in zip((q1, q2, q3, q4, q5, q6), q_ref, strict=True)
        ]
        if max(abs(v) for v in q) > JOINT_LIMIT:
            return None
        return np.array(q)


_SINGULAR_SIN = 1e-3


_TWO_PI = 2 * math.pi


def _angle_distance(a: float, b: float) -> float:
    return abs((a - b + math.pi) % _TWO_PI - math.pi)


def _nearest_angle(first: float, second: float, reference: float) -> float:
    """The one of two candidate angles closest to ``reference`` modulo 2 pi."""
    return first if _angle_distance(first, reference) <= _angle_distance(second, reference) else second
