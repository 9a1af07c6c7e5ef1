"""Triangle meshes of the blocks: a small dataclass with the checks and exports the block set needs.

Vertices are in metres in the block frame (origin at the centre of the axis-aligned bounding box,
z up). Faces are counter-clockwise seen from outside, so normals point outwards and the signed
volume is positive.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cell.core.errors import ValidationError

_UNIT_SCALE = {"m": 1.0, "mm": 1000.0}


def unit_scale(units: str) -> float:
    """Factor from metres to ``units`` (``'m'`` or ``'mm'``)."""
    try:
        return _UNIT_SCALE[units]
    except KeyError:
        raise ValidationError(f"units must be one of {sorted(_UNIT_SCALE)}, got {units!r}",
                              field="units", value=units) from None


@dataclass(frozen=True, eq=False)
class MassProperties:
    """Rigid-body properties of a homogeneous solid.

    ``mass`` kg, ``volume`` m³, ``com`` (3,) metres in the mesh frame, ``inertia`` (3, 3) kg·m²
    about the centre of mass, axes of the mesh frame.
    """

    mass: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh: ``vertices`` (N, 3) float64 metres, ``faces`` (M, 3) int64 vertex indices.

    The arrays are copied and made read-only on construction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        V = np.array(self.vertices, dtype=np.float64)
        F = np.array(self.faces, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3:
            raise ValidationError(f"vertices must have shape (N, 3), got {V.shape}", field="vertices", value=V.shape)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValidationError(f"faces must have shape (M, 3), got {F.shape}", field="faces", value=F.shape)
        if not np.all(np.isfinite(V)):
            raise ValidationError("vertices contain NaN or inf", field="vertices")
        if F.size and (F.min() < 0 or F.max() >= len(V)):
            raise ValidationError("face index out of range", field="faces", value=(int(F.min()), int(F.max())))
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)

    # --- geometry -------------------------------------------------------------------------

    @property
    def triangles(self) -> np.ndarray:
        """(M, 3, 3) corner coordinates of every face, metres."""
        return self.vertices[self.faces]

    @property
    def face_normals(self) -> np.ndarray:
        """(M, 3) unit outward normals (zero rows for degenerate faces)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)

    @property
    def face_areas(self) -> np.ndarray:
        """(M,) triangle areas, m²."""
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    @property
    def area(self) -> float:
        """Surface area, m²."""
        return float(self.face_areas.sum())

    @property
    def volume(self) -> float:
        """Signed enclosed volume, m³ (positive for a closed mesh with outward normals)."""
        t = self.triangles
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the axis-aligned bounding box, metres."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def extents(self) -> np.ndarray:
        """(3,) size of the axis-aligned bounding box along x, y, z, metres."""
        lo, hi = self.bounds
        return hi - lo

    @property
    def diameter(self) -> float:
        """Largest distance between two vertices, metres (BOP ``diameter``)."""
        if "diameter" not in self._cache:
            V = self.vertices
            if len(V) > 8:
                from scipy.spatial import ConvexHull

                V = V[ConvexHull(V).vertices]
            d = np.sqrt(((V[:, None, :] - V[None, :, :]) ** 2).sum(-1)).max() if len(V) else 0.0
            self._cache["diameter"] = float(d)
        return self._cache["diameter"]

    def is_watertight(self) -> bool:
        """True if every edge is shared by exactly two faces that traverse it in opposite
        directions (a closed, consistently oriented 2-manifold) and no face is degenerate."""
        F = self.faces
        if len(F) == 0 or np.any(self.face_areas <= 0):
            return False
        directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        counts = Counter(map(tuple, directed.tolist()))
        for (a, b), n in counts.items():
            if n != 1 or counts.get((b, a), 0) != 1:
                return False
        return True

    def mass_properties(self, density: float) -> MassProperties:
        """Mass, centre of mass and inertia about the CoM of the solid filled with ``density``
        kg/m³ (exact for a closed polyhedron, by summing signed tetrahedra from the origin)."""
        t = self.triangles
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))  # 6 × signed volume of each tetrahedron
        vol = vol6.sum() / 6.0
        if vol <= 0:
            raise ValidationError(f"mesh volume {vol:.3e} m³ is not positive", field="mesh", value=vol)
        com = (vol6[:, None] * (a + b + c)).sum(0) / (24.0 * vol)
        # Second moments ∫ x_i x_j dV over each tetrahedron (0, a, b, c).
        s = a + b + c
        outer = (np.einsum("k,ki,kj->ij", vol6, a, a) + np.einsum("k,ki,kj->ij", vol6, b, b)
                 + np.einsum("k,ki,kj->ij", vol6, c, c) + np.einsum("k,ki,kj->ij", vol6, s, s)) / 120.0
        C = density * outer  # ∫ ρ x xᵀ dV about the origin
        m = density * vol
        C_com = C - m * np.outer(com, com)
        inertia = np.trace(C_com) * np.eye(3) - C_com
        return MassProperties(mass=float(m), volume=float(vol), com=com, inertia=inertia)

    def contains(self, points: np.ndarray, *, chunk: int = 4096) -> np.ndarray:
        """Boolean (K,) mask of the points (K, 3) metres inside the closed mesh (generalised
        winding number > 0.5). Points on the surface may go either way."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        t = self.triangles
        out = np.empty(len(P), dtype=bool)
        for s in range(0, len(P), chunk):
            q = P[s:s + chunk, None, None, :]
            r = t[None, :, :, :] - q  # (k, M, 3, 3)
            ln = np.linalg.norm(r, axis=-1)
            a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
            la, lb, lc = ln[..., 0], ln[..., 1], ln[..., 2]
            num = np.einsum("kmi,kmi->km", a, np.cross(b, c))
            den = (la * lb * lc + np.einsum("kmi,kmi->km", a, b) * lc
                   + np.einsum("kmi,kmi->km", b, c) * la + np.einsum("kmi,kmi->km", c, a) * lb)
            w = np.arctan2(num, den).sum(axis=1) / (2.0 * np.pi)
            out[s:s + chunk] = w > 0.5
        return out

    def transformed(self, T_a_mesh: np.ndarray) -> "Mesh":
        """The mesh with its vertices mapped into frame ``a`` by the rigid 4×4 ``T_a_mesh``."""
        T = np.asarray(T_a_mesh, dtype=np.float64)
        return Mesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces)

    # --- export ---------------------------------------------------------------------------

    def write_ply(self, path: str | Path, units: str = "mm",
                  color: tuple[int, int, int] | None = None, normals: bool = False) -> Path:
        """Write an ASCII PLY (BOP models are in millimetres: ``units='mm'``; ``'m'`` also
        accepted). ``color`` (sRGB 0..255) adds per-vertex ``red green blue`` properties.
        ``normals`` adds per-vertex ``nx ny nz``: every face gets its own three vertices with
        the face's outward normal (a flat-shaded mesh, as BOP's models of boxes are), so the
        vertex count is three per face."""
        sc = unit_scale(units)
        path = Path(path)
        if normals:
            V = self.triangles.reshape(-1, 3)
            N = np.repeat(self.face_normals, 3, axis=0)
            F = np.arange(len(V)).reshape(-1, 3)
        else:
            V, N, F = self.vertices, None, self.faces
        lines = ["ply", "format ascii 1.0", "comment generated by cell.core.blocks",
                 f"comment units {units}", f"element vertex {len(V)}",
                 "property float x", "property float y", "property float z"]
        if N is not None:
            lines += ["property float nx", "property float ny", "property float nz"]
        if color is not None:
            lines += ["property uchar red", "property uchar green", "property uchar blue"]
        lines += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
        rgb = "" if color is None else " " + " ".join(str(int(c)) for c in color)
        if N is None:
            lines += [f"{x:.6f} {y:.6f} {z:.6f}{rgb}" for x, y, z in (V * sc).tolist()]
        else:
            lines += [f"{x:.6f} {y:.6f} {z:.6f} {a:.6f} {b:.6f} {c:.6f}{rgb}"
                      for (x, y, z), (a, b, c) in zip((V * sc).tolist(), N.tolist())]
        lines += [f"3 {a} {b} {c}" for a, b, c in F.tolist()]
        path.write_text("\n".join(lines) + "\n")
        return path

    def sample_surface(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points spread uniformly (by area) over the surface, and their faces' outward
        unit normals (metres, the mesh's frame). Deterministic given ``seed``."""
        rng = np.random.default_rng(seed)
        area = self.face_areas
        f = rng.choice(len(self.faces), size=int(n), p=area / area.sum())
        r1, r2 = rng.random(int(n)), rng.random(int(n))
        s = np.sqrt(r1)
        t = self.triangles
        a, b, c = t[f, 0], t[f, 1], t[f, 2]
        pts = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
        return pts, np.array(self.face_normals[f])

    def write_point_ply(self, path: str | Path, spacing: float, units: str = "mm", seed: int = 0) -> Path:
        """Write the surface as an ASCII PLY of points about ``spacing`` m apart (area-uniform
        samples, :meth:`sample_surface`) with their normals and no faces: a model to compute
        point-distance pose errors on (BOP's ``models_eval``)."""
        if spacing <= 0:
            raise ValidationError("spacing must be positive", field="spacing", value=spacing)
        sc = unit_scale(units)
        P, N = self.sample_surface(max(int(np.ceil(self.area / spacing ** 2)), 8), seed)
        path = Path(path)
        lines = ["ply", "format ascii 1.0", "comment generated by cell.core.blocks",
                 f"comment units {units}; area-uniform surface samples {spacing * 1000:g} mm apart",
                 f"element vertex {len(P)}", "property float x", "property float y", "property float z",
                 "property float nx", "property float ny", "property float nz",
                 "element face 0", "property list uchar int vertex_indices", "end_header"]
        lines += [f"{x:.6f} {y:.6f} {z:.6f} {a:.6f} {b:.6f} {c:.6f}"
                  for (x, y, z), (a, b, c) in zip((P * sc).tolist(), N.tolist())]
        path.write_text("\n".join(lines) + "\n")
        return path

    def write_obj(self, path: str | Path, units: str = "m") -> Path:
        """Write a Wavefront OBJ (metres by default, as PyBullet expects)."""
        s = unit_scale(units)
        path = Path(path)
        lines = [f"# generated by cell.core.blocks, units {units}"]
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in (self.vertices * s).tolist()]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in self.faces.tolist()]
        path.write_text("\n".join(lines) + "\n")
        return path


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """Read the vertex coordinates (as stored, no unit conversion) of an ASCII PLY written by
    :meth:`Mesh.write_ply`."""
    text = Path(path).read_text().splitlines()
    n = next(int(l.split()[2]) for l in text if l.startswith("element vertex"))
    start = text.index("end_header") + 1
    return np.array([[float(v) for v in l.split()[:3]] for l in text[start:start + n]])
