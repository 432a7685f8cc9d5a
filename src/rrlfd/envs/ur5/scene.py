"""The table scene around the robot: table, cage walls, objects, the camera and its depth conversion.

Camera (docs/original.md §3.1.4, MIME20): looks at the robot base (0, 0, 0) from 1.62 m, yaw 90 deg, pitch -28
deg, vertical FOV 60 deg, near 0.5, far 2.0, TinyRenderer with light direction (2, 0, 1) and no shadows. From
there the eye is at (1.43, 0, 0.76), looking back over the workspace (x 0.25-0.8 m) at the robot, so the
literal values frame the workspace of our robot, which stands at the origin as Mime's does: they are used
unchanged.

Cage (docs/original.md §3.1.3): Mime loads four inward-facing one-sided wall planes at +-scale from the cage
origin, with scale U[0.45, 0.7] and origin U[0, 0.05]^3 + (0, 0, 0.2). We build the same walls as one-sided
quads, which TinyRenderer culls when seen from behind, as it culls Mime's planes: the eye is outside the cage
(at least 1.25 m from the origin horizontally, the cage at most 0.75 m), so the wall between the camera and
the robot is never drawn, and the other three make the background. Mime's planes are 30 m wide; our quads
cover what any of our viewpoints can see (up to 1.5 m high, the side walls up to x = 1.2 m), as does the floor
quad drawn over the infinite collision plane. Big shapes are what TinyRenderer spends its time on, so this
matters for speed. The cage's z offset moves nothing visible (as in Mime, whose walls extend far above and
below the table).

Depth (docs/original.md §3.1.4): metric = far*near / (far - (far - near)*z_buffer), pixels at or nearer
than ``near`` are set to ``far``, and the uint8 value is 255*(metric - near)/(far - near).

Shapes: V views, S image side (pixels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from rrlfd.errors import ConfigError

# Camera (docs/original.md §3.1.4).
DEFAULT_FOV = 60.0
DEFAULT_NEAR = 0.5
DEFAULT_FAR = 2.0
_LIGHT_DIRECTION = (2.0, 0.0, 1.0)
_UP_AXIS_Z = 2
_DEPTH_MAX = 255.0

# Random-viewpoint ranges (docs/original.md §3.1.4): a uniform offset within +- each value.
VIEW_TARGET_RANGE = 0.05
VIEW_DISTANCE_RANGE = 0.05
VIEW_YAW_RANGE = 20.0
VIEW_PITCH_RANGE = 6.0

# Cage (docs/original.md §3.1.3).
CAGE_SCALE_RANGE = (0.45, 0.7)
CAGE_OFFSET_MAX = 0.05
CAGE_HEIGHT_OFFSET = 0.2
_CAGE_RGBA = (210 / 255, 213 / 255, 216 / 255, 1.0)
# Mime's walls are 30 m planes (times the scale); we draw the part any of our viewpoints can see.
_WALL_TOP = 1.5
_SIDE_WALL_NEAR_EDGE = ((1.2, 0.0), (0.95, 0.6), (0.55, 1.2), (0.3, _WALL_TOP))
"""(x, z) corners of the side walls' edge towards the camera: at least 15 cm in front of the eye of every
viewpoint in the random ranges (TinyRenderer does not clip geometry behind the eye)."""

# Table (the collision plane is infinite; the floor quad covers what the cameras see).
_FLOOR_EXTENT = ((-1.0, -1.0), (1.25, 1.0))
"""xy corners of the floor quad: every viewpoint's image bottom hits the table before x = 1.21."""
_TABLE_RGBA = (0.55, 0.5, 0.45, 1.0)
_BOX_LINEAR_DAMPING = 0.04
_MAX_SHAPES_PER_BODY = 16
"""PyBullet's ``createVisualShapeArray`` crashes with more shapes than this."""


@dataclass(frozen=True)
class Viewpoint:
    """A camera pose given as PyBullet's yaw/pitch/distance orbit around a target.

    Args:
        target: (x, y, z) look-at point in the robot-base frame, metres.
        distance: eye-to-target distance, metres.
        yaw: degrees about the vertical axis.
        pitch: degrees up (positive) or down (negative).
        fov: vertical field of view, degrees.
        near: near clipping plane, metres.
        far: far clipping plane, metres.
    """

    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: float = 1.62
    yaw: float = 90.0
    pitch: float = -28.0
    fov: float = DEFAULT_FOV
    near: float = DEFAULT_NEAR
    far: float = DEFAULT_FAR

    def __post_init__(self) -> None:
        if len(self.target) != 3:
            raise ConfigError(f"`target` must have 3 coordinates; got {self.target!r}.")
        if self.distance <= 0:
            raise ConfigError(f"`distance` must be positive; got {self.distance}.")
        if not 0 < self.near < self.far:
            raise ConfigError(f"need 0 < `near` < `far`; got near={self.near}, far={self.far}.")
        if not 0 < self.fov < 180:
            raise ConfigError(f"`fov` must be in (0, 180) degrees; got {self.fov}.")

    def view_matrix(self) -> tuple[float, ...]:
        """The 16 entries of PyBullet's view matrix."""
        return p.computeViewMatrixFromYawPitchRoll(
            [float(x) for x in self.target], self.distance, self.yaw, self.pitch, 0.0, _UP_AXIS_Z
        )

    def projection_matrix(self) -> tuple[float, ...]:
        """The 16 entries of PyBullet's projection matrix (square image)."""
        return p.computeProjectionMatrixFOV(self.fov, 1.0, self.near, self.far)


DEFAULT_VIEWPOINT = Viewpoint()
"""The fixed camera of Mime's ``...CamEnv`` (docs/original.md §3.1.4)."""

WORKSPACE_VIEWPOINT = Viewpoint(
    target=(0.525, 0.0, 0.05), distance=0.9, yaw=90.0, pitch=-45.0, near=0.3, far=1.5
)
"""A closer camera for low resolutions (``camera="workspace"``): it frames the tool workspace instead of the
robot base, so that a 3-8 cm cube spans about twice as many pixels as from Mime's camera, and its depth range
(0.3-1.5 m) gives finer depth steps. At the paper's 240 px Mime's camera is fine; at 64-84 px the cube covers
2-4 pixels there, which makes BC from few demos hard (``benchmarks/bc_success.md``)."""

VIEWPOINTS = {"mime": DEFAULT_VIEWPOINT, "workspace": WORKSPACE_VIEWPOINT}
"""The named fixed cameras (``camera=`` of the UR5 envs)."""


def sample_viewpoints(
    rng: np.random.Generator, n: int, base: Viewpoint = DEFAULT_VIEWPOINT
) -> list[Viewpoint]:
    """Draw ``n`` random perturbations of ``base`` within the spec's ranges (Mime's ``RandCam`` envs).

    Args:
        rng: the generator to draw from.
        n: how many viewpoints.
        base: the viewpoint to perturb.

    Returns:
        ``n`` viewpoints: target +-0.05 m per axis, distance +-0.05 m, yaw +-20 deg, pitch +-6 deg.
    """
    if n < 0:
        raise ValueError(f"`n` must be non-negative; got {n}.")
    views = []
    for _ in range(n):
        offset = rng.uniform(-VIEW_TARGET_RANGE, VIEW_TARGET_RANGE, size=3)
        views.append(
            replace(
                base,
                target=tuple(float(t) for t in np.add(base.target, offset)),
                distance=base.distance + float(rng.uniform(-VIEW_DISTANCE_RANGE, VIEW_DISTANCE_RANGE)),
                yaw=base.yaw + float(rng.uniform(-VIEW_YAW_RANGE, VIEW_YAW_RANGE)),
                pitch=base.pitch + float(rng.uniform(-VIEW_PITCH_RANGE, VIEW_PITCH_RANGE)),
            )
        )
    return views


def depth_to_uint8(z_buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Convert an OpenGL depth buffer to Mime's uint8 depth (docs/original.md §3.1.4).

    Args:
        z_buffer: [S, S] non-linear depth buffer in [0, 1] from ``getCameraImage``.
        near: near plane, metres.
        far: far plane, metres.

    Returns:
        [S, S] uint8: 0 at ``near`` ... 255 at ``far``.
    """
    metric = far * near / (far - (far - near) * z_buffer)
    metric = np.where(metric <= near, far, metric)
    scaled = _DEPTH_MAX * (metric - near) / (far - near)
    return np.clip(scaled, 0.0, _DEPTH_MAX).astype(np.uint8)


class Camera:
    """Renders RGB and uint8 depth images with TinyRenderer, caching the matrices of each viewpoint.

    Args:
        client: the PyBullet physics client.
        size: image side S in pixels.
    """

    def __init__(self, client: int, size: int) -> None:
        self._client = client
        self.size = size
        self._matrices: dict[Viewpoint, tuple[tuple[float, ...], tuple[float, ...]]] = {}

    def render(self, viewpoint: Viewpoint) -> tuple[np.ndarray, np.ndarray]:
        """Render the scene from ``viewpoint``.

        Returns:
            rgb [S, S, 3] uint8 and depth [S, S] uint8.
        """
        if viewpoint not in self._matrices:
            self._matrices[viewpoint] = (viewpoint.view_matrix(), viewpoint.projection_matrix())
        view, projection = self._matrices[viewpoint]
        _, _, rgba, z_buffer, _ = p.getCameraImage(
            self.size,
            self.size,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=p.ER_TINY_RENDERER,
            lightDirection=_LIGHT_DIRECTION,
            shadow=0,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self._client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.size, self.size, 4)[..., :3].copy()
        z = np.asarray(z_buffer, dtype=np.float64).reshape(self.size, self.size)
        return rgb, depth_to_uint8(z, viewpoint.near, viewpoint.far)


def _polygon_visual(client: int, corners: Sequence[Sequence[float]], rgba: Sequence[float]) -> int:
    """A one-sided flat convex polygon; it faces the side from which its corners run counter-clockwise."""
    fan = [index for k in range(1, len(corners) - 1) for index in (0, k, k + 1)]
    return p.createVisualShape(
        p.GEOM_MESH,
        vertices=[list(map(float, c)) for c in corners],
        indices=fan,
        rgbaColor=rgba,
        physicsClientId=client,
    )


def add_table(client: int) -> int:
    """Add the table: an infinite collision plane at z = 0, drawn as a floor quad; returns its body id.

    (A body without a visual shape would be drawn from its collision plane, with PyBullet's checker texture.)
    """
    collision = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    (x0, y0), (x1, y1) = _FLOOR_EXTENT
    visual = _polygon_visual(
        client, [(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)], _TABLE_RGBA
    )
    return p.createMultiBody(0, collision, visual, physicsClientId=client)


def add_cage(client: int, rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """Add the randomized visual-only cage walls (docs/original.md §3.1.3), one-sided and facing inwards.

    Returns:
        The scale drawn from U[0.45, 0.7] and the cage origin [3].
    """
    scale = float(rng.uniform(*CAGE_SCALE_RANGE))
    origin = rng.uniform(0.0, CAGE_OFFSET_MAX, size=3) + (0.0, 0.0, CAGE_HEIGHT_OFFSET)
    back = origin[0] - scale
    right, left = origin[1] - scale, origin[1] + scale
    top = _WALL_TOP
    edge = _SIDE_WALL_NEAR_EDGE  # (x, z) from the floor up
    walls = (  # corners counter-clockwise as seen from inside the cage
        [(back, right, 0.0), (back, left, 0.0), (back, left, top), (back, right, top)],  # x = back, faces +x
        [(edge[0][0], right, 0.0), (back, right, 0.0), (back, right, top)]
        + [(x, right, z) for x, z in reversed(edge[1:])],  # y = right, faces +y
        [(back, left, 0.0)] + [(x, left, z) for x, z in edge] + [(back, left, top)],  # y = left, faces -y
    )
    # Mime's fourth wall, between the camera and the robot, is seen from behind by every viewpoint and culled.
    for corners in walls:
        p.createMultiBody(0, -1, _polygon_visual(client, corners, _CAGE_RGBA), physicsClientId=client)
    return scale, origin


def add_box(
    client: int,
    half_extents: Sequence[float],
    mass: float,
    position: Sequence[float],
    rgba: Sequence[float],
) -> int:
    """Add a dynamic box; returns its body id."""
    collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=client)
    body = p.createMultiBody(mass, collision, visual, basePosition=position, physicsClientId=client)
    p.changeDynamics(body, -1, linearDamping=_BOX_LINEAR_DAMPING, physicsClientId=client)
    return body


def add_marker(
    client: int, half_extents: Sequence[float], position: Sequence[float], rgba: Sequence[float]
) -> int:
    """Add a visual-only box (no collision), for example a goal region drawn on the table."""
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=client)
    return p.createMultiBody(0, -1, visual, basePosition=position, physicsClientId=client)


@dataclass(frozen=True)
class BowlGeometry:
    """A bowl built from primitives: a floor disk and a ring of outward-tilted wall boxes.

    Args:
        diameter: outer diameter at the rim, metres.
        height: total height, metres.
        wall_thickness: thickness of the floor and the walls, metres.
        tilt: outward tilt of the walls from vertical, radians.
        num_walls: number of wall boxes in the ring.
    """

    diameter: float
    height: float
    wall_thickness: float = 0.008
    tilt: float = 0.35
    num_walls: int = 12

    def __post_init__(self) -> None:
        if not 3 <= self.num_walls <= _MAX_SHAPES_PER_BODY - 1:
            raise ConfigError(
                f"`num_walls` must be in [3, {_MAX_SHAPES_PER_BODY - 1}]; got {self.num_walls}."
            )
        if self.floor_radius <= 0:
            raise ConfigError(
                f"the walls' tilt leaves no floor: diameter={self.diameter}, height={self.height}, "
                f"tilt={self.tilt}."
            )

    @property
    def floor_radius(self) -> float:
        """Radius of the floor disk."""
        return self.diameter / 2 - self.height * np.tan(self.tilt)


def add_bowl(
    client: int, geometry: BowlGeometry, mass: float, position: Sequence[float], rgba: Sequence[float]
) -> int:
    """Add a bowl whose origin is the centre of its bounding box; returns its body id."""
    half_h = geometry.height / 2
    thick = geometry.wall_thickness
    shapes: list[tuple[int, dict, tuple[float, ...], tuple[float, ...]]] = []
    shapes.append(
        (
            p.GEOM_CYLINDER,
            {"radius": geometry.floor_radius, "length": thick},
            (0, 0, -half_h + thick / 2),
            (0, 0, 0, 1),
        )
    )
    # The walls stand on the floor disk (only the disk touches the table: fewer contacts to solve).
    wall_height = geometry.height - thick
    slant = wall_height / np.cos(geometry.tilt)
    mid_radius = geometry.floor_radius + wall_height * np.tan(geometry.tilt) / 2
    mid_z = thick / 2
    chord = 2 * np.pi * (mid_radius + thick) / geometry.num_walls
    for k in range(geometry.num_walls):
        angle = 2 * np.pi * k / geometry.num_walls
        centre = (mid_radius * np.cos(angle), mid_radius * np.sin(angle), mid_z)
        orientation = p.getQuaternionFromEuler((0.0, geometry.tilt, angle))
        shapes.append((p.GEOM_BOX, {"halfExtents": (thick / 2, chord / 2, slant / 2)}, centre, orientation))
    geometry_arrays = {
        "shapeTypes": [s[0] for s in shapes],
        "radii": [s[1].get("radius", 0.0) for s in shapes],
        "halfExtents": [s[1].get("halfExtents", (0, 0, 0)) for s in shapes],
        "lengths": [s[1].get("length", 0.0) for s in shapes],
        "physicsClientId": client,
    }
    positions, orientations = [s[2] for s in shapes], [s[3] for s in shapes]
    collision = p.createCollisionShapeArray(
        **geometry_arrays, collisionFramePositions=positions, collisionFrameOrientations=orientations
    )
    visual = p.createVisualShapeArray(
        **geometry_arrays,
        visualFramePositions=positions,
        visualFrameOrientations=orientations,
        rgbaColors=[rgba] * len(shapes),
    )
    return p.createMultiBody(mass, collision, visual, basePosition=position, physicsClientId=client)


def aabbs_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two axis-aligned boxes [2, 3] (low, high corners) overlap."""
    return bool(np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]))


_MAX_PLACEMENT_TRIALS = 10_000


def sample_without_overlap(
    rng: np.random.Generator,
    half_extents: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    placed: list[np.ndarray],
    margin: float,
) -> np.ndarray:
    """Draw an xy position in a box for an object resting on the table, away from placed boxes (Mime).

    As Mime's ``sample_without_overlap``: the object's AABB, inflated by ``margin`` on every side, must not
    overlap any box in ``placed`` (which hold inflated AABBs too); the accepted inflated AABB is appended.

    Args:
        rng: the generator.
        half_extents: [3] half-size of the object's AABB; it rests at z = half_extents[2].
        low: [2+] lower xy corner of the sampling box.
        high: [2+] upper xy corner.
        placed: inflated AABBs [2, 3] already in the scene; updated in place.
        margin: clearance on every side, metres.

    Returns:
        [3] the object's centre.

    Raises:
        RuntimeError: if no free place is found (the boxes cannot fit).
    """
    half = np.asarray(half_extents, dtype=float)
    for _ in range(_MAX_PLACEMENT_TRIALS):
        centre = np.array([*rng.uniform(low[:2], high[:2]), half[2]])
        aabb = np.stack([centre - half - margin, centre + half + margin])
        if not any(aabbs_overlap(aabb, other) for other in placed):
            placed.append(aabb)
            return centre
    raise RuntimeError(
        f"no free place for an object of half-size {half} after {_MAX_PLACEMENT_TRIALS} tries."
    )
