"""Geometric collision checks of the arm, the gripper and the held block against the support
plane and the known blocks — without the simulator.

The planner sees only the request's estimated poses: the target and base blocks (their
collision primitives from the block catalogue, cylinders as their bounding boxes) and the
support plane they stand on. Shapes are oriented boxes (``Box``: centre, rotation, half
extents, metres, world frame) and spheres for the arm links; box-box tests use the separating
axis theorem with an inflation margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.blocks.catalog import BlockSpec
from cell.core.robot import description as desc
from cell.core.robot import gripper as g
from cell.plugins.motion.pinocchio.model import RobotModel


@dataclass(frozen=True)
class Box:
    """An oriented box: ``T`` its pose (4×4, world, m), ``half`` its half extents (3,) m."""

    T: np.ndarray
    half: np.ndarray
    name: str = ""
    round: bool = False
    """A cylinder about the box's z axis (x = y half extents = radius): overlap tests use the
    octagon that is the intersection of the box and its copy turned 45° about z."""

    def turned45(self) -> "Box":
        """The box turned 45° about its own z axis."""
        c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T = self.T.copy()
        T[:3, :3] = self.T[:3, :3] @ Rz
        return Box(T, self.half, self.name, False)


@dataclass(frozen=True)
class Plane:
    """The support plane: a ``point`` on it and its unit upward ``normal`` (world, m)."""

    point: np.ndarray
    normal: np.ndarray

    def height(self, p: np.ndarray) -> np.ndarray:
        """Signed height (m) of point(s) ``p`` (…×3) above the plane."""
        return (np.asarray(p) - self.point) @ self.normal


def box_plane_distance(box: Box, plane: Plane) -> float:
    """Signed distance (m) of the lowest point of ``box`` above ``plane`` (< 0: penetration)."""
    R = box.T[:3, :3]
    return float(plane.height(box.T[:3, 3]) - np.sum(np.abs(R.T @ plane.normal) * box.half))


def boxes_overlap(a: Box, b: Box, margin: float = 0.0) -> bool:
    """True when boxes ``a`` and ``b``, each inflated by ``margin`` (m), intersect (separating
    axis theorem over the 15 candidate axes, vectorised, with a bounding-sphere early out).
    A ``round`` box counts as its octagon (see :class:`Box`)."""
    if a.round:
        return _sat(a, b, margin) and boxes_overlap(a.turned45(), b, margin)
    if b.round:
        return _sat(a, b, margin) and _sat(a, b.turned45(), margin)
    return _sat(a, b, margin)


def _sat(a: Box, b: Box, margin: float) -> bool:
    ha, hb = a.half + margin, b.half + margin
    d = b.T[:3, 3] - a.T[:3, 3]
    if float(d @ d) > (float(np.sqrt(ha @ ha)) + float(np.sqrt(hb @ hb))) ** 2:
        return False
    Ra, Rb = a.T[:3, :3], b.T[:3, :3]
    cr = np.cross(Ra.T[:, None, :], Rb.T[None, :, :]).reshape(9, 3)
    n = np.linalg.norm(cr, axis=1)
    axes = np.vstack([Ra.T, Rb.T, cr[n > 1e-9] / n[n > 1e-9, None]])
    ra = np.abs(axes @ Ra) @ ha
    rb = np.abs(axes @ Rb) @ hb
    return not bool(np.any(np.abs(axes @ d) > ra + rb))


def sphere_box_distance(c: np.ndarray, r: float, box: Box) -> float:
    """Distance (m) from a sphere (centre ``c``, radius ``r``) to ``box`` (< 0: overlap)."""
    p = box.T[:3, :3].T @ (np.asarray(c) - box.T[:3, 3])
    q = np.abs(p) - box.half
    outside = np.linalg.norm(np.maximum(q, 0.0))
    inside = min(float(np.max(q)), 0.0)
    return float(outside + inside - r)


def block_boxes(spec: BlockSpec, T_world_block: np.ndarray, name: str = "block") -> list[Box]:
    """The collision boxes of a block (catalogue primitives; a cylinder as its bounding box) at
    ``T_world_block`` (4×4, m)."""
    out = []
    for k, prim in enumerate(spec.primitives):
        T = T_world_block @ prim.T_block_prim
        if hasattr(prim, "size"):
            half = np.asarray(prim.size, dtype=np.float64) / 2.0
        else:
            half = np.array([prim.radius, prim.radius, prim.height / 2.0])
        out.append(Box(T, half, f"{name}[{k}]", round=not hasattr(prim, "size")))
    return out


def _offset(T: np.ndarray, t: tuple[float, float, float]) -> np.ndarray:
    M = T.copy()
    M[:3, 3] = T[:3, 3] + T[:3, :3] @ np.asarray(t)
    return M


def gripper_boxes(T_world_tcp: np.ndarray, width: float) -> list[Box]:
    """Gripper body, knuckles and pads at TCP pose ``T_world_tcp`` (4×4, m), fingers opened to
    ``width`` (m); the camera housing is included."""
    bx, by, bz = g.BODY_SIZE
    z_body = -g.TCP_OFFSET + bz / 2.0
    boxes = [Box(_offset(T_world_tcp, (0.0, 0.0, z_body)), np.array([bx, by, bz]) / 2.0, "gripper_body")]
    px, pt, pz = g.PAD_SIZE
    kt = 0.012
    z_knuckle = -g.TCP_OFFSET + bz + g.KNUCKLE_LENGTH / 2.0
    for s, name in ((1.0, "left"), (-1.0, "right")):
        y_pad = s * (width / 2.0 + pt / 2.0)
        boxes.append(Box(_offset(T_world_tcp, (0.0, y_pad, 0.0)), np.array([px, pt, pz]) / 2.0, f"pad_{name}"))
        y_k = s * (width / 2.0 + g.KNUCKLE_RECESS + kt / 2.0)
        boxes.append(Box(_offset(T_world_tcp, (0.0, y_k, z_knuckle)),
                         np.array([px, kt, g.KNUCKLE_LENGTH]) / 2.0, f"knuckle_{name}"))
    return boxes


def finger_boxes(T_world_tcp: np.ndarray, width: float) -> list[Box]:
    """Only the pads and knuckles of :func:`gripper_boxes`."""
    return [b for b in gripper_boxes(T_world_tcp, width) if b.name.startswith(("pad", "knuckle"))]


ARM_SPHERES: tuple[tuple[str, float], ...] = (
    ("iiwa_link_3", 0.08), ("iiwa_link_4", 0.08), ("iiwa_link_5", 0.075), ("iiwa_link_6", 0.075),
    ("iiwa_link_7", 0.065),
)
"""(frame, radius m) spheres bounding the arm links near the table."""
_ARM_RADII = np.array([r for _, r in ARM_SPHERES])


class CollisionChecker:
    """Checks robot configurations against the support plane and obstacle boxes.

    ``plane``: the support plane; ``obstacles``: boxes of the known blocks (the base; the
    target when it is not held); ``plane_margin`` / ``block_margin``: clearances (m).
    """

    def __init__(self, robot: RobotModel, plane: Plane | list[Plane], obstacles: list[Box], *,
                 plane_margin: float = 0.004, block_margin: float = 0.002) -> None:
        self.robot = robot
        self.planes = list(plane) if isinstance(plane, (list, tuple)) else [plane]
        self.obstacles = list(obstacles)
        self.plane_margin = plane_margin
        self.block_margin = block_margin
        self.place_margin = min(block_margin, 0.0005)

    def pose_collision(self, T_world_tcp: np.ndarray, width: float, held: list[Box] | None = None,
                       T_tcp_held: list[np.ndarray] | None = None, *, obstacles: list[Box] | None = None,
                       held_plane_margin: float | None = None, held_block_margin: float | None = None,
                       place: bool = False) -> str | None:
        """Name of the first colliding part of gripper (+ held block) at ``T_world_tcp`` with
        fingers at ``width`` (m), or None. ``held`` / ``T_tcp_held``: held block boxes given by
        their pose in the TCP frame. Margins for the held block default to the checker's.
        ``place``: at the assembly pose the fingers may come within :attr:`place_margin` of
        the base (the block itself touches it)."""
        obs = self.obstacles if obstacles is None else obstacles
        bm = self.place_margin if place else self.block_margin
        for b in gripper_boxes(T_world_tcp, width):
            if min(box_plane_distance(b, pl) for pl in self.planes) < self.plane_margin:
                return f"{b.name} vs support plane"
            for o in obs:
                if boxes_overlap(b, o, bm / 2.0):
                    return f"{b.name} vs {o.name}"
        if held:
            hpm = self.plane_margin if held_plane_margin is None else held_plane_margin
            hbm = self.block_margin if held_block_margin is None else held_block_margin
            for hb, T_th in zip(held, T_tcp_held or []):
                box = Box(T_world_tcp @ T_th, hb.half, hb.name)
                if min(box_plane_distance(box, pl) for pl in self.planes) < hpm:
                    return f"held {hb.name} vs support plane"
                for o in obs:
                    if boxes_overlap(box, o, hbm / 2.0):
                        return f"held {hb.name} vs {o.name}"
        return None

    def arm_collision(self, q: np.ndarray) -> str | None:
        """Name of the first arm link sphere that comes closer than the margins to the plane
        or an obstacle at joints ``q`` (rad), or None."""
        rm = self.robot
        rm.fk_all(q)
        C = np.array([rm.data.oMf[rm.frame_id(f)].translation for f, _ in ARM_SPHERES])   # S×3
        # (sphere, test) clearance table, tests in the scalar version's order: planes first, then boxes
        H = np.min(np.stack([(C - pl.point) @ pl.normal for pl in self.planes]), axis=0) - _ARM_RADII
        bad = np.zeros((len(ARM_SPHERES), 1 + len(self.obstacles)), dtype=bool)
        bad[:, 0] = H < self.plane_margin
        for k, o in enumerate(self.obstacles):
            P = (C - o.T[:3, 3]) @ o.T[:3, :3]                      # sphere centres in the box frame
            Q = np.abs(P) - o.half
            d = np.linalg.norm(np.maximum(Q, 0.0), axis=1) + np.minimum(Q.max(axis=1), 0.0) - _ARM_RADII
            bad[:, 1 + k] = d < self.block_margin
        if not bad.any():
            return None
        i, j = np.argwhere(bad)[0]                                 # first sphere, then first test
        frame = ARM_SPHERES[int(i)][0]
        return f"{frame} vs support plane" if j == 0 else f"{frame} vs {self.obstacles[int(j) - 1].name}"

    def config_collision(self, q: np.ndarray, width: float, held: list[Box] | None = None,
                         T_tcp_held: list[np.ndarray] | None = None) -> str | None:
        """Arm spheres, gripper and held block at joints ``q`` (rad); name of the hit or None."""
        hit = self.arm_collision(q)
        if hit:
            return hit
        return self.pose_collision(self.robot.placement(desc.TCP), width, held, T_tcp_held)
