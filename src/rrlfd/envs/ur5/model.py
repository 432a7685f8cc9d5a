"""The robot model: a UR5 with a two-finger gripper, as a kinematic chain of primitive shapes and its URDF.

The arm is written by us from the UR5's published kinematics (DH: d1 = 0.089159, a2 = -0.425, a3 = -0.39225,
d4 = 0.10915, d5 = 0.09465, d6 = 0.0823) with the joint axes and frames of ROS-Industrial ``ur_description``
(its lateral offsets 0.13585, -0.1197 and 0.093 add up to d4). Every link is a cylinder or a box, so that
PyBullet's TinyRenderer draws the robot fast; ``ur5_urdf`` writes the URDF text, with no asset files. The
gripper (a palm and two prismatic fingers, 100 mm apart when open) stands in for Mime's Robotiq 3-finger hand;
the tool frame sits between the fingertips, 15 mm above their ends, with its z axis along the approach
direction. The robot's base is the origin of the robot-base (world) frame, as in Mime.

Shapes: J arm joints (6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# UR5 kinematics (metres), DH values and the ur_description frame offsets.
D1 = 0.089159
A2 = -0.425
A3 = -0.39225
D4 = 0.10915
D5 = 0.09465
D6 = 0.0823
_SHOULDER_OFFSET = 0.13585
_ELBOW_OFFSET = -0.1197
_WRIST_1_OFFSET = D4 - _SHOULDER_OFFSET - _ELBOW_OFFSET  # 0.093 in ur_description.

NUM_ARM_JOINTS = 6
ARM_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
FINGER_JOINT_NAMES = ("left_finger_joint", "right_finger_joint")
NUM_FINGERS = len(FINGER_JOINT_NAMES)
PALM_LINK = "palm"
TOOL_LINK = "tool"

INITIAL_JOINTS = np.array([-2.7569, -1.0896, -1.8057, -1.8186, 1.5689, 3.2652])
"""[J] Mime's initial arm configuration ("right up forward"), radians."""
TOOL_ORIENTATION = (1.0, 0.0, 0.0, 0.0)
"""Quaternion (x, y, z, w) of the tool: z points down, the fingers close along the world y axis."""

# Link masses (kg) of the UR5 (ur_description) and of our gripper.
_ARM_LINK_MASSES = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
_PALM_MASS = 0.6
_FINGER_MASS = 0.05
ARM_EFFORTS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
_ARM_VELOCITY_LIMIT = 3.15
JOINT_LIMIT = 2 * math.pi

FINGER_FORCE = 20.0
"""Largest force (N) of each finger's motor."""
_FINGER_FRICTION = 1.0

# Gripper geometry along the approach axis z of the palm frame (metres from the wrist flange).
_COUPLING_RADIUS = 0.035
_COUPLING_LENGTH = 0.05
_PALM_SIZE = (0.05, 0.14, 0.03)
_FINGER_SIZE = (0.025, 0.012, 0.065)
_FINGER_OPEN_GAP = 0.05
"""Distance from the centre line to each finger's inner face when fully open (100 mm between the pads)."""
FINGER_TRAVEL = 0.045
"""Finger stroke (m): fully closed, the pads are 10 mm apart."""
_FINGERTIP_Z = _COUPLING_LENGTH + _PALM_SIZE[2] + _FINGER_SIZE[2]
TOOL_OFFSET = _FINGERTIP_Z - 0.015
"""Distance (m) from the wrist flange to the tool point (15 mm above the fingertips)."""
FINGERTIP_BELOW_TOOL = _FINGERTIP_Z - TOOL_OFFSET
"""How far (m) the fingertips reach below the tool point."""
_ARM_HEIGHT_ABOVE_TOOL = 1.0
"""Height (m) of ``gripper_aabb`` above the tool: the arm is above the gripper."""


@dataclass(frozen=True)
class Joint:
    """One joint of the kinematic chain: origin in the parent frame, axis in the child frame.

    Args:
        name: joint name.
        parent: parent link.
        child: child link.
        xyz: origin position in the parent frame, metres.
        rpy: origin roll, pitch, yaw in the parent frame, radians.
        kind: ``"revolute"``, ``"prismatic"`` or ``"fixed"``.
        axis: joint axis in the child frame.
    """

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    kind: str
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


_HALF_PI = math.pi / 2
CHAIN = (
    Joint("shoulder_pan_joint", "base_link", "shoulder_link", (0, 0, D1), (0, 0, 0), "revolute", (0, 0, 1)),
    Joint(
        "shoulder_lift_joint",
        "shoulder_link",
        "upper_arm_link",
        (0, _SHOULDER_OFFSET, 0),
        (0, _HALF_PI, 0),
        "revolute",
        (0, 1, 0),
    ),
    Joint(
        "elbow_joint",
        "upper_arm_link",
        "forearm_link",
        (0, _ELBOW_OFFSET, -A2),
        (0, 0, 0),
        "revolute",
        (0, 1, 0),
    ),
    Joint(
        "wrist_1_joint", "forearm_link", "wrist_1_link", (0, 0, -A3), (0, _HALF_PI, 0), "revolute", (0, 1, 0)
    ),
    Joint(
        "wrist_2_joint",
        "wrist_1_link",
        "wrist_2_link",
        (0, _WRIST_1_OFFSET, 0),
        (0, 0, 0),
        "revolute",
        (0, 0, 1),
    ),
    Joint("wrist_3_joint", "wrist_2_link", "wrist_3_link", (0, 0, D5), (0, 0, 0), "revolute", (0, 1, 0)),
    Joint("ee_fixed_joint", "wrist_3_link", "ee_link", (0, D6, 0), (0, 0, _HALF_PI), "fixed"),
    # ee_link's x axis is the approach direction; the palm frame turns it into z.
    Joint("gripper_mount_joint", "ee_link", PALM_LINK, (0, 0, 0), (0, _HALF_PI, 0), "fixed"),
    Joint("tool_joint", PALM_LINK, TOOL_LINK, (0, 0, TOOL_OFFSET), (0, 0, 0), "fixed"),
)
_FINGER_Z = _COUPLING_LENGTH + _PALM_SIZE[2] + _FINGER_SIZE[2] / 2
_FINGER_Y = _FINGER_OPEN_GAP + _FINGER_SIZE[1] / 2
_FINGER_JOINTS = (
    Joint(
        FINGER_JOINT_NAMES[0],
        PALM_LINK,
        "left_finger",
        (0, _FINGER_Y, _FINGER_Z),
        (0, 0, 0),
        "prismatic",
        (0, -1, 0),
    ),
    Joint(
        FINGER_JOINT_NAMES[1],
        PALM_LINK,
        "right_finger",
        (0, -_FINGER_Y, _FINGER_Z),
        (0, 0, 0),
        "prismatic",
        (0, 1, 0),
    ),
)

# Link geometry: (shape, size, xyz, rpy) with shape "cylinder" (radius, length) or "box" (x, y, z).
_ALONG_Y = (-_HALF_PI, 0.0, 0.0)
_GEOMETRY: dict[str, tuple[tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...]] = {
    "base_link": (("cylinder", (0.075, 0.086), (0, 0, 0.043), (0, 0, 0)),),
    "shoulder_link": (
        ("cylinder", (0.06, 0.13), (0, 0, 0), (0, 0, 0)),
        ("cylinder", (0.06, 0.13), (0, 0.07, 0), _ALONG_Y),
    ),
    "upper_arm_link": (
        ("cylinder", (0.054, 0.425), (0, 0, 0.2125), (0, 0, 0)),
        ("cylinder", (0.05, 0.12), (0, -0.06, 0.425), _ALONG_Y),
    ),
    "forearm_link": (("cylinder", (0.04, 0.39225), (0, 0, 0.196), (0, 0, 0)),),
    "wrist_1_link": (("cylinder", (0.045, 0.12), (0, 0.08, 0), _ALONG_Y),),
    "wrist_2_link": (("cylinder", (0.045, 0.12), (0, 0, 0.06), (0, 0, 0)),),
    "wrist_3_link": (("cylinder", (0.045, 0.07), (0, 0.045, 0), _ALONG_Y),),
    PALM_LINK: (
        ("cylinder", (_COUPLING_RADIUS, _COUPLING_LENGTH), (0, 0, _COUPLING_LENGTH / 2), (0, 0, 0)),
        ("box", _PALM_SIZE, (0, 0, _COUPLING_LENGTH + _PALM_SIZE[2] / 2), (0, 0, 0)),
    ),
    "left_finger": (("box", _FINGER_SIZE, (0, 0, 0), (0, 0, 0)),),
    "right_finger": (("box", _FINGER_SIZE, (0, 0, 0), (0, 0, 0)),),
}
_MASSES = dict(zip(("base_link", *[j.child for j in CHAIN[:6]]), _ARM_LINK_MASSES, strict=True))
_MASSES.update({PALM_LINK: _PALM_MASS, "left_finger": _FINGER_MASS, "right_finger": _FINGER_MASS})
_MIN_MASS = 1e-3
_ARM_RGBA = "0.7 0.72 0.75 1"
_GRIPPER_RGBA = "0.2 0.2 0.22 1"


def _inertia(mass: float, shapes: tuple) -> tuple[float, float, float]:
    """Diagonal inertia of a link, approximated by the bounding box of its shapes."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for shape, size, xyz, _ in shapes:
        half = np.array([size[0], size[0], size[1] / 2]) if shape == "cylinder" else np.array(size) / 2
        lo, hi = np.minimum(lo, np.array(xyz) - half.max()), np.maximum(hi, np.array(xyz) + half.max())
    ext = hi - lo
    return tuple(mass / 12 * (ext[j] ** 2 + ext[k] ** 2) for j, k in ((1, 2), (0, 2), (0, 1)))


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.12g}" for v in values)


def _geometry_xml(shape: str, size: tuple[float, ...]) -> str:
    if shape == "cylinder":
        return f'<cylinder radius="{size[0]:.12g}" length="{size[1]:.12g}"/>'
    return f'<box size="{_fmt(size)}"/>'


def _link_xml(name: str) -> str:
    shapes = _GEOMETRY.get(name, ())
    mass = _MASSES.get(name, _MIN_MASS)
    ixx, iyy, izz = _inertia(mass, shapes) if shapes else (1e-6, 1e-6, 1e-6)
    rgba = _GRIPPER_RGBA if name in (PALM_LINK, "left_finger", "right_finger") else _ARM_RGBA
    parts = [f'  <link name="{name}">']
    parts.append(
        f'    <inertial><origin xyz="0 0 0"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>'
    )
    for shape, size, xyz, rpy in shapes:
        origin = f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
        geom = _geometry_xml(shape, size)
        parts.append(
            f'    <visual>{origin}<geometry>{geom}</geometry><material name="m_{name}">'
            f'<color rgba="{rgba}"/></material></visual>'
        )
        parts.append(f"    <collision>{origin}<geometry>{geom}</geometry></collision>")
    if name in ("left_finger", "right_finger"):
        parts.append(f'    <contact><lateral_friction value="{_FINGER_FRICTION}"/></contact>')
    parts.append("  </link>")
    return "\n".join(parts)


def _joint_xml(joint: Joint, index: int) -> str:
    parts = [f'  <joint name="{joint.name}" type="{joint.kind}">']
    parts.append(f'    <parent link="{joint.parent}"/><child link="{joint.child}"/>')
    parts.append(f'    <origin xyz="{_fmt(joint.xyz)}" rpy="{_fmt(joint.rpy)}"/>')
    if joint.kind == "revolute":
        parts.append(f'    <axis xyz="{_fmt(joint.axis)}"/>')
        parts.append(
            f'    <limit lower="{-JOINT_LIMIT:.6g}" upper="{JOINT_LIMIT:.6g}" '
            f'effort="{ARM_EFFORTS[index]}" velocity="{_ARM_VELOCITY_LIMIT}"/>'
        )
    elif joint.kind == "prismatic":
        parts.append(f'    <axis xyz="{_fmt(joint.axis)}"/>')
        parts.append(f'    <limit lower="0" upper="{FINGER_TRAVEL}" effort="{FINGER_FORCE}" velocity="1"/>')
    parts.append("  </joint>")
    return "\n".join(parts)


def ur5_urdf() -> str:
    """Return the URDF text of the UR5 with its two-finger gripper (primitive shapes only, no assets)."""
    joints = (*CHAIN, *_FINGER_JOINTS)
    links = ["base_link", *[j.child for j in joints]]
    body = [_link_xml(name) for name in links]
    body += [_joint_xml(j, i) for i, j in enumerate(joints)]
    return '<?xml version="1.0"?>\n<robot name="rrlfd_ur5">\n' + "\n".join(body) + "\n</robot>\n"


def gripper_aabb(tool_position: np.ndarray) -> np.ndarray:
    """[2, 3] a box around the gripper (and the arm above it) with the tool at ``tool_position``."""
    half = np.array([_PALM_SIZE[0] / 2, _PALM_SIZE[1] / 2, 0.0])
    low = np.asarray(tool_position) - half - (0.0, 0.0, FINGERTIP_BELOW_TOOL)
    high = np.asarray(tool_position) + half + (0.0, 0.0, _ARM_HEIGHT_ABOVE_TOOL)
    return np.stack([low, high])
