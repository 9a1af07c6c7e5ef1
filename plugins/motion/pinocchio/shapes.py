"""The shapes collision checks are made of: oriented boxes and cylinders for the blocks and the
gripper, the support plane, and their coal counterparts.

A :class:`Box` is the planner's description of one convex part (centre pose, half extents,
metres, world frame; ``round``: a cylinder about its z axis); :func:`coal_shape` gives the coal
geometry (``coal.Box`` / ``coal.Cylinder``: a cylinder is exact, not its bounding box). Overlap and distance queries go through coal (GJK / EPA).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import coal
import numpy as np

from cell.core.blocks.catalog import BlockSpec
from cell.core.robot import gripper as g


@dataclass(frozen=True)
class Box:
    """An oriented box: ``T`` its pose (4×4, world, m), ``half`` its half extents (3,) m."""

    T: np.ndarray
    half: np.ndarray
    name: str = ""
    round: bool = False
    """A cylinder about the box's z axis (radius = x half extent, half height = z half extent)."""


@dataclass(frozen=True)
class Plane:
    """The support plane: a ``point`` on it and its unit upward ``normal`` (world, m)."""

    point: np.ndarray
    normal: np.ndarray

    def height(self, p: np.ndarray) -> np.ndarray:
        """Signed height (m) of point(s) ``p`` (…×3) above the plane."""
        return (np.asarray(p) - self.point) @ self.normal

    def halfspace(self) -> coal.Halfspace:
        """The solid below the plane as a coal half-space (world frame)."""
        n = np.asarray(self.normal, dtype=np.float64)
        return coal.Halfspace(n, float(n @ np.asarray(self.point, dtype=np.float64)))


@lru_cache(maxsize=512)
def _shape(round_: bool, hx: float, hy: float, hz: float) -> coal.ShapeBase:
    if round_:
        return coal.Cylinder(hx, 2.0 * hz)
    return coal.Box(2.0 * hx, 2.0 * hy, 2.0 * hz)


def coal_shape(box: Box) -> coal.ShapeBase:
    """The coal geometry of ``box`` in its own frame (cached by size)."""
    h = np.asarray(box.half, dtype=np.float64)
    return _shape(bool(box.round), float(h[0]), float(h[1]), float(h[2]))


def coal_transform(T: np.ndarray) -> coal.Transform3s:
    """A 4×4 pose (m) as a coal transform."""
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def box_plane_distance(box: Box, plane: Plane) -> float:
    """Signed distance (m) of the lowest point of ``box`` (a cylinder when ``round``) above
    ``plane`` (< 0: penetration)."""
    R = box.T[:3, :3]
    c = float(plane.height(box.T[:3, 3]))
    if box.round:
        cz = float(abs(R[:, 2] @ plane.normal))
        return c - cz * float(box.half[2]) - float(np.sqrt(max(1.0 - cz * cz, 0.0))) * float(box.half[0])
    return c - float(np.sum(np.abs(R.T @ plane.normal) * box.half))


def signed_distance(a: Box, b: Box) -> float:
    """Signed distance (m) between the shapes of ``a`` and ``b`` (< 0: penetration depth)."""
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    coal.distance(coal_shape(a), coal_transform(a.T), coal_shape(b), coal_transform(b.T), req, res)
    return float(res.min_distance)


def boxes_overlap(a: Box, b: Box, margin: float = 0.0) -> bool:
    """True when ``a`` and ``b``, each grown by ``margin`` (m; negative: shrunk), intersect,
    i.e. when their distance is below ``2 · margin``."""
    ra = float(np.linalg.norm(a.half)) + margin
    rb = float(np.linalg.norm(b.half)) + margin
    if float(np.linalg.norm(a.T[:3, 3] - b.T[:3, 3])) > ra + rb:
        return False
    if margin >= 0.0:
        req, res = coal.CollisionRequest(), coal.CollisionResult()
        req.security_margin = 2.0 * margin
        return bool(coal.collide(coal_shape(a), coal_transform(a.T), coal_shape(b), coal_transform(b.T), req, res))
    return signed_distance(a, b) < 2.0 * margin


def block_boxes(spec: BlockSpec, T_world_block: np.ndarray, name: str = "block") -> list[Box]:
    """The collision shapes of a block (catalogue primitives: boxes and cylinders) at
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
    ``width`` (m). The camera housing is part of the robot's collision model
    (:class:`cell.plugins.motion.pinocchio.collision.CollisionChecker` adds it)."""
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
