"""The block set: geometry, collision primitives, mass and symmetries of the seven block types.

Block frame (every type): origin at the centre of the axis-aligned bounding box, z along the
block's height, the bottom face at z = −size_z/2, openings (hole, slot) at the top (+z).
Units are SI (metres, kilograms).

Dimensions (mm):

=============  ======================================================================
cube           40 × 40 × 40
bar            80 × 40 × 20 (x × y × z)
cylinder       ø40 × 40
hole_block     60 × 60 × 40 with a blind 32-gon hole, 22 across flats, 30 deep (10 mm floor)
peg            ø20 × 50 (fits the hole: 2 mm diametral clearance, 1 mm per side)
slot_block     60 × 40 × 40 with a 12 mm wide, 25 deep slot along y, open at the top and ends
tongue         10 × 40 × 50 plate (fits the slot: 2 mm clearance, 1 mm per side)
=============  ======================================================================

Round shapes are meshed as regular polygons: cylinder and peg with 72 sides inscribed in the
true circle (their collision shape is the true cylinder; the mesh deviates by ≤ 0.02 mm); the
hole is a 32-gon in both mesh and collision primitives (a ring of thin boxes), so they agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np

from cell.core.blocks.mesh import MassProperties, Mesh
from cell.core.blocks.shapes import (Box, Cylinder, Primitive, blind_hole_block_mesh, box_between,
                                     box_mesh, cylinder_mesh, extrude, polygon_ring_boxes)
from cell.core.blocks.symmetry import Symmetries, cuboid_symmetries, cylinder_symmetries
from cell.core.blocks.vocabulary import BLOCK_TYPES, check_type, type_id
from cell.core.errors import ValidationError

DENSITY = 700.0
"""kg/m³, a hardwood / dense plastic, like children's building blocks."""

CYLINDER_SEGMENTS = 72
"""Polygon sides of the cylinder and peg meshes (72 so 5° steps map the mesh onto itself)."""

HOLE_SEGMENTS = 32
"""Polygon sides of the hole (mesh and collision primitives)."""

MM = 1e-3


@dataclass(frozen=True)
class HoleFeature:
    """A blind vertical hole on the block's z axis, opening at the top face.

    ``diameter``: across the polygon's flats (the narrowest width), m; ``circumradius``: centre
    to polygon vertex, m; ``depth`` m; ``floor_z``: z of the hole floor in the block frame, m.
    """

    diameter: float
    circumradius: float
    depth: float
    floor_z: float
    segments: int


@dataclass(frozen=True)
class SlotFeature:
    """A rectangular slot (U channel) running along the block's y axis, open at the top and both
    ends, centred on x = 0: ``width`` along x, ``depth`` along z, ``length`` along y (m);
    ``floor_z``: z of the slot floor in the block frame, m."""

    width: float
    depth: float
    length: float
    floor_z: float


@dataclass(frozen=True)
class PegFeature:
    """The block is a round peg along z: ``diameter`` and ``length`` m."""

    diameter: float
    length: float


@dataclass(frozen=True)
class TongueFeature:
    """The block is a plate that slides into a slot: ``thickness`` along x, ``length`` along y,
    ``height`` along z (m)."""

    thickness: float
    length: float
    height: float


@dataclass(frozen=True, eq=False)
class BlockSpec:
    """Everything the cell knows about one block type.

    ``size``: bounding-box extents (x, y, z) m; ``mass`` kg (mesh volume × ``density``);
    ``primitives``: convex collision primitives whose union is the solid (block frame);
    ``mesh``: the watertight triangle mesh (block frame, m); ``symmetries``: BOP-style
    symmetries; ``mass_properties``: CoM (block frame) and inertia about it; the features say
    which assembly fits the block takes part in.
    """

    type: str
    type_id: int
    size: tuple[float, float, float]
    mass: float
    density: float
    primitives: tuple[Primitive, ...]
    mesh: Mesh
    symmetries: Symmetries
    mass_properties: MassProperties
    hole: Optional[HoleFeature] = None
    slot: Optional[SlotFeature] = None
    peg: Optional[PegFeature] = None
    tongue: Optional[TongueFeature] = None

    @property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size along x, y, z, metres."""
        return np.array(self.size)

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) half of :attr:`extents`, metres."""
        return np.array(self.size) / 2

    @property
    def diameter(self) -> float:
        """Largest distance between two mesh vertices, metres (BOP ``diameter``)."""
        return self.mesh.diameter

    @property
    def volume(self) -> float:
        """Solid volume, m³."""
        return self.mass_properties.volume

    def symmetry_transforms(self, n_continuous: int = 36) -> list[np.ndarray]:
        """Symmetry transforms (4×4, metres, identity first); see :func:`symmetry_transforms`."""
        return self.symmetries.transforms(n_continuous)


# --- geometry of each type -------------------------------------------------------------------


def _box_spec(size: tuple[float, float, float]) -> tuple[tuple[Primitive, ...], Mesh, Symmetries]:
    return (Box(np.array(size), np.eye(4)),), box_mesh(size), Symmetries(discrete=cuboid_symmetries(size))


def _cylinder_spec(diameter: float, height: float) -> tuple[tuple[Primitive, ...], Mesh, Symmetries]:
    r = diameter / 2
    return ((Cylinder(r, height, np.eye(4)),), cylinder_mesh(r, height, CYLINDER_SEGMENTS), cylinder_symmetries())


def _hole_block_geometry() -> tuple[tuple[Primitive, ...], Mesh, Symmetries, HoleFeature]:
    w, h = 60 * MM, 40 * MM
    depth, apothem, n = 30 * MM, 11 * MM, HOLE_SEGMENTS
    circ = apothem / np.cos(np.pi / n)
    z_top, z_floor = h / 2, h / 2 - depth
    # Union decomposition of the solid: a full-width floor; in the wall layer, four boxes cover
    # everything with max(|x|, |y|) ≥ c, and a ring of thin boxes, one per hole edge, covers the
    # rest outside the polygon. Each ring box's inner face lies on its edge line (so it never
    # enters the hole) and it reaches radius ≥ c·√2 with tangential half-width ≥ c·√2·sin(π/n),
    # so every point of the square |x|,|y| < c outside the polygon is in the box of its sector.
    c = 14 * MM
    reach, half_width = 22 * MM, 3 * MM
    assert reach > c * np.sqrt(2) and half_width > reach * np.sin(np.pi / n)
    assert np.hypot(reach, half_width) < w / 2 and c > circ
    prims: list[Primitive] = [box_between((-w / 2, -w / 2, -h / 2), (w / 2, w / 2, z_floor))]
    prims += [box_between((c, -w / 2, z_floor), (w / 2, w / 2, z_top)),
              box_between((-w / 2, -w / 2, z_floor), (-c, w / 2, z_top)),
              box_between((-c, c, z_floor), (c, w / 2, z_top)),
              box_between((-c, -w / 2, z_floor), (c, -c, z_top))]
    prims += polygon_ring_boxes(apothem, n, reach - apothem, 2 * half_width, z_floor, z_top, phase=np.pi / n)
    mesh = blind_hole_block_mesh(w, h, circ, n, depth)
    sym = Symmetries(discrete=cuboid_symmetries((w, w, h), keep_z=True))
    hole = HoleFeature(diameter=2 * apothem, circumradius=float(circ), depth=depth, floor_z=z_floor, segments=n)
    return tuple(prims), mesh, sym, hole


def _slot_block_geometry() -> tuple[tuple[Primitive, ...], Mesh, Symmetries, SlotFeature]:
    sx, sy, sz = 60 * MM, 40 * MM, 40 * MM
    width, depth = 12 * MM, 25 * MM
    z_floor = sz / 2 - depth
    prims = (box_between((-sx / 2, -sy / 2, -sz / 2), (sx / 2, sy / 2, z_floor)),
             box_between((-sx / 2, -sy / 2, z_floor), (-width / 2, sy / 2, sz / 2)),
             box_between((width / 2, -sy / 2, z_floor), (sx / 2, sy / 2, sz / 2)))
    # U profile in the block's xz-plane, counter-clockwise seen from −y, extruded along y.
    u = np.array([(-sx / 2, -sz / 2), (sx / 2, -sz / 2), (sx / 2, sz / 2), (width / 2, sz / 2),
                  (width / 2, z_floor), (-width / 2, z_floor), (-width / 2, sz / 2), (-sx / 2, sz / 2)])
    R_block_local = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # local (u, v, w) → (u, −w, v)
    mesh = extrude(u, -sy / 2, sy / 2, R_block_local)
    sym = Symmetries(discrete=cuboid_symmetries((sx, sy, sz), keep_z=True))
    slot = SlotFeature(width=width, depth=depth, length=sy, floor_z=z_floor)
    return prims, mesh, sym, slot


@lru_cache(maxsize=None)
def get_block(type_name: str) -> BlockSpec:
    """The :class:`BlockSpec` of a block type (cached; specs are immutable).

    Raises :class:`~cell.core.blocks.vocabulary.UnknownBlockError` for an unknown name.
    """
    name = check_type(type_name)
    features: dict[str, object] = {}
    if name == "cube":
        prims, mesh, sym = _box_spec((40 * MM, 40 * MM, 40 * MM))
    elif name == "bar":
        prims, mesh, sym = _box_spec((80 * MM, 40 * MM, 20 * MM))
    elif name == "cylinder":
        prims, mesh, sym = _cylinder_spec(40 * MM, 40 * MM)
    elif name == "hole_block":
        prims, mesh, sym, features["hole"] = _hole_block_geometry()
    elif name == "peg":
        prims, mesh, sym = _cylinder_spec(20 * MM, 50 * MM)
        features["peg"] = PegFeature(diameter=20 * MM, length=50 * MM)
    elif name == "slot_block":
        prims, mesh, sym, features["slot"] = _slot_block_geometry()
    elif name == "tongue":
        size = (10 * MM, 40 * MM, 50 * MM)
        prims, mesh, sym = _box_spec(size)
        features["tongue"] = TongueFeature(thickness=size[0], length=size[1], height=size[2])
    else:  # pragma: no cover - vocabulary and catalogue out of sync
        raise AssertionError(f"no geometry for block type {name!r}")
    mp = mesh.mass_properties(DENSITY)
    size_t = tuple(float(s) for s in np.round(mesh.extents, 12))
    return BlockSpec(type=name, type_id=type_id(name), size=size_t, mass=mp.mass, density=DENSITY,  # type: ignore[arg-type]
                     primitives=tuple(prims), mesh=mesh, symmetries=sym, mass_properties=mp, **features)  # type: ignore[arg-type]


def all_blocks() -> list[BlockSpec]:
    """The specs of every block type, in BOP ``obj_id`` order."""
    return [get_block(t) for t in BLOCK_TYPES]


def symmetry_transforms(type_name: str, n_continuous: int = 36) -> list[np.ndarray]:
    """Symmetry transforms of a block type (4×4, block frame, metres), identity first: each of
    ``n_continuous`` rotations about a continuous axis times each discrete symmetry. Use them
    for ADD-S and symmetry-aware rotation errors."""
    return get_block(type_name).symmetries.transforms(n_continuous)


def clearance(base_type: str, target_type: str) -> float:
    """Diametral clearance (m) of the fit between ``target_type`` and ``base_type``: hole
    diameter (across flats) − peg diameter, or slot width − tongue thickness. Raises
    :class:`~cell.core.errors.ValidationError` if the pair forms no fit."""
    base, target = get_block(base_type), get_block(target_type)
    if base.hole is not None and target.peg is not None:
        return base.hole.diameter - target.peg.diameter
    if base.slot is not None and target.tongue is not None:
        return base.slot.width - target.tongue.thickness
    raise ValidationError(f"{target_type!r} does not fit into {base_type!r}", field="pair",
                          value=(base_type, target_type))

