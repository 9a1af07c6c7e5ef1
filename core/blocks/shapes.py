"""Convex collision primitives and the mesh generators of the block shapes.

Every primitive is given in the block frame (metres): ``T_block_prim`` places the primitive's
own frame, in which a :class:`Box` spans ``±size/2`` and a :class:`Cylinder` is centred with its
axis along z (PyBullet's conventions for ``GEOM_BOX`` and ``GEOM_CYLINDER``). A block's solid is
the union of its primitives; primitives may overlap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from cell.core.blocks.mesh import Mesh
from cell.core.errors import ValidationError
from cell.core.geometry import make_transform, rot_z


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Box:
    """A cuboid of full edge lengths ``size`` (3,) metres, centred in its frame ``T_block_prim``."""

    size: np.ndarray
    T_block_prim: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", _frozen(self.size))
        object.__setattr__(self, "T_block_prim", _frozen(self.T_block_prim))
        if self.size.shape != (3,) or np.any(self.size <= 0):
            raise ValidationError(f"box size must be 3 positive lengths, got {self.size}", field="size")

    @property
    def volume(self) -> float:
        """m³."""
        return float(np.prod(self.size))

    def contains(self, points_block: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Mask of points (K, 3) in the block frame that lie inside the box (grown by ``tol`` m)."""
        q = _to_prim(self.T_block_prim, points_block)
        return np.all(np.abs(q) <= self.size / 2 + tol, axis=1)

    def corners(self) -> np.ndarray:
        """(8, 3) corners in the block frame, metres."""
        s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        q = s * self.size / 2
        return q @ self.T_block_prim[:3, :3].T + self.T_block_prim[:3, 3]


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A right circular cylinder of ``radius`` and ``height`` (metres), centred in its frame
    ``T_block_prim`` with its axis along the frame's z."""

    radius: float
    height: float
    T_block_prim: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_block_prim", _frozen(self.T_block_prim))
        if not (self.radius > 0 and self.height > 0):
            raise ValidationError("cylinder radius and height must be positive", field="radius",
                                  value=(self.radius, self.height))

    @property
    def volume(self) -> float:
        """m³."""
        return float(np.pi * self.radius ** 2 * self.height)

    def contains(self, points_block: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Mask of points (K, 3) in the block frame inside the cylinder (grown by ``tol`` m)."""
        q = _to_prim(self.T_block_prim, points_block)
        return (np.hypot(q[:, 0], q[:, 1]) <= self.radius + tol) & (np.abs(q[:, 2]) <= self.height / 2 + tol)


Primitive = Union[Box, Cylinder]


def _to_prim(T_block_prim: np.ndarray, points_block: np.ndarray) -> np.ndarray:
    P = np.asarray(points_block, dtype=np.float64).reshape(-1, 3)
    R, t = T_block_prim[:3, :3], T_block_prim[:3, 3]
    return (P - t) @ R


def union_contains(primitives: Sequence[Primitive], points_block: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Mask of points (K, 3) in the block frame inside at least one primitive."""
    P = np.asarray(points_block, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(P), dtype=bool)
    for prim in primitives:
        out |= prim.contains(P, tol)
    return out


def box_between(lo: Sequence[float], hi: Sequence[float]) -> Box:
    """Axis-aligned :class:`Box` spanning the corners ``lo`` … ``hi`` (block frame, metres)."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return Box(hi_a - lo_a, make_transform(t=(lo_a + hi_a) / 2))


# --- polygons -------------------------------------------------------------------------------


def regular_polygon(n: int, circumradius: float, phase: float = 0.0) -> np.ndarray:
    """(n, 2) counter-clockwise vertices of a regular n-gon, vertex k at angle phase + 2πk/n."""
    ang = phase + 2.0 * np.pi * np.arange(n) / n
    return np.stack([circumradius * np.cos(ang), circumradius * np.sin(ang)], axis=1)


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def triangulate_polygon(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear-clipping triangulation of a simple counter-clockwise polygon (K, 2); triangles are
    counter-clockwise index triples into ``poly``. Collinear vertices are allowed."""
    idx = list(range(len(poly)))
    tris: list[tuple[int, int, int]] = []

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(poly) ** 2:
            raise ValidationError("polygon could not be triangulated (not simple or not CCW)", field="polygon")
        m = len(idx)
        for k in range(m):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % m]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 1e-15:
                continue  # reflex or collinear corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = poly[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                del idx[k]
                break
    tris.append((idx[0], idx[1], idx[2]))
    return tris


# --- meshes ---------------------------------------------------------------------------------


class _Builder:
    """Accumulates vertices (deduplicated by exact coordinates) and faces."""

    def __init__(self) -> None:
        self.vertices: list[tuple[float, float, float]] = []
        self.index: dict[tuple[float, float, float], int] = {}
        self.faces: list[tuple[int, int, int]] = []

    def v(self, p: Sequence[float]) -> int:
        x, y, z = (round(float(c), 12) + 0.0 for c in p)
        key = (x, y, z)
        if key not in self.index:
            self.index[key] = len(self.vertices)
            self.vertices.append(key)
        return self.index[key]

    def tri(self, a: int, b: int, c: int) -> None:
        self.faces.append((a, b, c))

    def quad(self, a: int, b: int, c: int, d: int) -> None:
        """Planar convex quad a→b→c→d, counter-clockwise seen from outside."""
        self.faces.append((a, b, c))
        self.faces.append((a, c, d))

    def mesh(self) -> Mesh:
        return Mesh(np.array(self.vertices), np.array(self.faces))


def extrude(polygon: np.ndarray, z0: float, z1: float, R_block_local: np.ndarray | None = None) -> Mesh:
    """Prism of the simple CCW polygon (K, 2) in the local xy-plane between local z0 < z1
    (metres), mapped into the block frame by the proper rotation ``R_block_local``."""
    poly = np.asarray(polygon, dtype=np.float64)
    if _signed_area(poly) <= 0:
        raise ValidationError("polygon must be counter-clockwise", field="polygon")
    R = np.eye(3) if R_block_local is None else np.asarray(R_block_local, float)
    b = _Builder()
    bot = [b.v(R @ [x, y, z0]) for x, y in poly]
    top = [b.v(R @ [x, y, z1]) for x, y in poly]
    n = len(poly)
    for i, j, k in triangulate_polygon(poly):
        b.tri(top[i], top[j], top[k])
        b.tri(bot[k], bot[j], bot[i])
    for i in range(n):
        j = (i + 1) % n
        b.quad(bot[i], bot[j], top[j], top[i])
    return b.mesh()


def box_mesh(size: Sequence[float]) -> Mesh:
    """Cuboid of edge lengths ``size`` (metres), centred at the origin."""
    sx, sy, sz = (float(s) for s in size)
    poly = np.array([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]])
    return extrude(poly, -sz / 2, sz / 2)


def cylinder_mesh(radius: float, height: float, segments: int) -> Mesh:
    """Regular ``segments``-gon prism inscribed in the cylinder of ``radius`` × ``height``
    (metres), axis z, centred; vertex k at angle 2πk/segments."""
    return extrude(regular_polygon(segments, radius), -height / 2, height / 2)


def _ray_to_square(angle: float, half: float) -> np.ndarray:
    d = np.array([np.cos(angle), np.sin(angle)])
    return d * (half / np.abs(d).max())


def blind_hole_block_mesh(width: float, height: float, hole_circumradius: float, segments: int,
                          hole_depth: float) -> Mesh:
    """Square block ``width`` × ``width`` × ``height`` (metres, centred) with a blind hole: a
    regular ``segments``-gon (vertex k at angle 2πk/segments, ``segments`` divisible by 8 so the
    square's corners lie on vertex rays) opening at the top face, ``hole_depth`` deep."""
    if segments % 8:
        raise ValidationError("segments must be divisible by 8", field="segments", value=segments)
    h2, w2 = height / 2, width / 2
    z_floor = h2 - hole_depth
    ang = 2.0 * np.pi * np.arange(segments) / segments
    outer = np.array([_ray_to_square(a, w2) for a in ang])
    inner = regular_polygon(segments, hole_circumradius)
    b = _Builder()
    o_top = [b.v((x, y, h2)) for x, y in outer]
    o_bot = [b.v((x, y, -h2)) for x, y in outer]
    i_top = [b.v((x, y, h2)) for x, y in inner]
    i_flr = [b.v((x, y, z_floor)) for x, y in inner]
    c_bot, c_flr = b.v((0, 0, -h2)), b.v((0, 0, z_floor))
    n = segments
    for i in range(n):
        j = (i + 1) % n
        b.quad(o_bot[i], o_bot[j], o_top[j], o_top[i])     # outer side walls, facing out
        b.quad(i_top[i], o_top[i], o_top[j], i_top[j])     # top ring, facing +z
        b.tri(c_bot, o_bot[j], o_bot[i])                   # bottom, facing −z
        b.quad(i_flr[j], i_flr[i], i_top[i], i_top[j])     # hole wall, facing the axis
        b.tri(c_flr, i_flr[i], i_flr[j])                   # hole floor, facing +z
    return b.mesh()


def polygon_ring_boxes(apothem: float, segments: int, radial_depth: float, tangential_width: float,
                       z0: float, z1: float, phase: float) -> list[Box]:
    """One thin box per edge of a regular polygon of ``apothem`` (edge normals at angles
    ``phase + 2πk/segments``): its inner face lies on the edge line, it extends
    ``radial_depth`` outwards and ``tangential_width`` along the edge, between z0 and z1."""
    boxes = []
    for k in range(segments):
        phi = phase + 2.0 * np.pi * k / segments
        r_mid = apothem + radial_depth / 2
        T = make_transform(rot_z(phi), [r_mid * np.cos(phi), r_mid * np.sin(phi), (z0 + z1) / 2])
        boxes.append(Box(np.array([radial_depth, tangential_width, z1 - z0]), T))
    return boxes
