"""Block set geometry: meshes, primitives, mass, symmetries, BOP models_info."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cell.core.blocks.catalog import (DENSITY, BlockSpec, all_blocks, clearance, get_block,
                                      symmetry_transforms)
from cell.core.blocks.mesh import Mesh, read_ply_vertices
from cell.core.blocks.models_info import models_info, write_bop_models, write_models_info
from cell.core.blocks.shapes import Box, Cylinder, triangulate_polygon, union_contains
from cell.core.blocks.vocabulary import BLOCK_TYPES, UnknownBlockError
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform, make_transform, rot_x, rot_z

MM = 1e-3
SPECS = all_blocks()
IDS = [s.type for s in SPECS]

EXPECTED_SIZE_MM = {
    "cube": (40, 40, 40), "bar": (80, 40, 20), "cylinder": (40, 40, 40), "hole_block": (60, 60, 40),
    "peg": (20, 20, 50), "slot_block": (60, 40, 40), "tongue": (10, 40, 50),
}
EXPECTED_SYMMETRY_COUNT = {"cube": 24, "bar": 4, "cylinder": 72, "hole_block": 4, "peg": 72,
                           "slot_block": 2, "tongue": 4}


def _apply(T: np.ndarray, P: np.ndarray) -> np.ndarray:
    return P @ T[:3, :3].T + T[:3, 3]


def _samples(spec: BlockSpec, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    h = spec.half_extents
    return rng.uniform(-h, h, size=(n, 3))


# --- catalogue ------------------------------------------------------------------------------


def test_every_vocabulary_type_has_a_spec() -> None:
    assert [s.type for s in SPECS] == list(BLOCK_TYPES)
    assert [s.type_id for s in SPECS] == list(range(1, 8))
    assert get_block("cube") is get_block("cube")


@pytest.mark.parametrize("name", ["sphere", "", "Cube"])
def test_unknown_block_raises(name: str) -> None:
    with pytest.raises(UnknownBlockError):
        get_block(name)
    with pytest.raises(UnknownBlockError):
        symmetry_transforms(name)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_sizes_like_childrens_blocks(spec: BlockSpec) -> None:
    assert np.allclose(np.array(spec.size) / MM, EXPECTED_SIZE_MM[spec.type], atol=1e-9)
    assert max(spec.size) <= 80 * MM and max(spec.size) >= 30 * MM
    lo, hi = spec.mesh.bounds
    assert np.allclose(lo, -spec.half_extents, atol=1e-12) and np.allclose(hi, spec.half_extents, atol=1e-12)
    assert np.allclose(spec.extents, spec.mesh.extents)


# --- meshes ---------------------------------------------------------------------------------


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_mesh_is_watertight_and_outward(spec: BlockSpec) -> None:
    m = spec.mesh
    assert m.vertices.dtype == np.float64 and m.faces.dtype.kind == "i"
    assert m.is_watertight()
    assert m.volume > 0
    # Outward normals: a point just outside each face centroid, along the normal, is outside.
    tri = m.triangles
    probe = tri.mean(axis=1) + 1e-4 * m.face_normals
    inside = m.contains(probe[::max(1, len(probe) // 200)])
    assert not inside.any()


def test_watertight_detects_holes_and_flips() -> None:
    m = get_block("cube").mesh
    assert not Mesh(m.vertices, m.faces[1:]).is_watertight()
    flipped = m.faces.copy()
    flipped[0] = flipped[0][::-1]
    assert not Mesh(m.vertices, flipped).is_watertight()
    with pytest.raises(ValidationError):
        Mesh(np.zeros((3, 2)), np.zeros((1, 3), int))
    with pytest.raises(ValidationError):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 5]]))


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_mesh_volume_matches_primitives(spec: BlockSpec) -> None:
    # Grid (cell-centred, 0.5 mm) estimate of the volume of the union of the primitives.
    h = spec.half_extents
    step = 0.5 * MM
    axes = [np.arange(-hi + step / 2, hi, step) for hi in h]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    v_prims = union_contains(spec.primitives, P).sum() * step ** 3
    assert v_prims == pytest.approx(spec.mesh.volume, rel=0.02)
    assert spec.volume == pytest.approx(spec.mesh.volume)
    assert spec.mass == pytest.approx(DENSITY * spec.mesh.volume)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_mesh_and_primitives_agree_pointwise(spec: BlockSpec) -> None:
    P = _samples(spec, 3000, seed=spec.type_id)
    in_mesh = spec.mesh.contains(P)
    in_prims = union_contains(spec.primitives, P)
    # Only the polygonal approximation of true cylinders (≤ 0.02 mm) may differ.
    assert (in_mesh != in_prims).mean() < 0.002
    # Primitives never leave the bounding box.
    for prim in spec.primitives:
        if isinstance(prim, Box):
            assert np.all(np.abs(prim.corners()) <= spec.half_extents + 1e-12)


def test_analytic_volumes_and_inertia() -> None:
    assert get_block("cube").volume == pytest.approx(64e-6)
    assert get_block("bar").volume == pytest.approx(80 * 40 * 20 * 1e-9)
    assert get_block("slot_block").volume == pytest.approx((60 * 40 * 40 - 12 * 25 * 40) * 1e-9)
    n = 72
    polygon_area = 0.5 * n * (20 * MM) ** 2 * np.sin(2 * np.pi / n)
    assert get_block("cylinder").volume == pytest.approx(polygon_area * 40 * MM)
    cube = get_block("cube")
    I = cube.mass * 2 * (40 * MM) ** 2 / 12
    assert np.allclose(cube.mass_properties.inertia, np.eye(3) * I, rtol=1e-9, atol=1e-15)
    # Blind hole and slot: the solid floor puts the CoM below the bbox centre.
    assert get_block("hole_block").mass_properties.com[2] < 0
    # Slot block: the removed slot (12 × 25 × 40 mm, centred 7.5 mm above the bbox centre).
    slot_volume, slot_z = 12 * 25 * 40 * 1e-9, 7.5 * MM
    assert get_block("slot_block").mass_properties.com[2] == pytest.approx(
        -slot_volume * slot_z / get_block("slot_block").volume)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_diameter(spec: BlockSpec) -> None:
    V = spec.mesh.vertices
    brute = np.sqrt(((V[:, None] - V[None]) ** 2).sum(-1)).max()
    assert spec.diameter == pytest.approx(brute)
    # Every shape reaches its bounding box's corners or (round shapes) the rim at angle 0 and π.
    assert spec.diameter == pytest.approx(np.linalg.norm(spec.extents), rel=1e-9) or \
        spec.peg is not None or spec.type == "cylinder"
    if spec.type in ("cylinder", "peg"):
        assert spec.diameter == pytest.approx(np.hypot(spec.size[0], spec.size[2]))


def test_hole_is_round_blind_and_clear() -> None:
    hb = get_block("hole_block")
    assert hb.hole is not None and hb.hole.segments >= 16
    assert hb.hole.diameter == pytest.approx(22 * MM)
    assert hb.hole.floor_z == pytest.approx(-10 * MM)
    rng = np.random.default_rng(1)
    # Points inside the hole (polygon's inscribed circle, above the floor) are empty, below solid.
    r = rng.uniform(0, hb.hole.diameter / 2 - 1e-6, 2000)
    a = rng.uniform(0, 2 * np.pi, 2000)
    z_in = rng.uniform(hb.hole.floor_z + 1e-6, hb.size[2] / 2, 2000)
    z_floor = rng.uniform(-hb.size[2] / 2, hb.hole.floor_z - 1e-6, 2000)
    P = np.stack([r * np.cos(a), r * np.sin(a), z_in], 1)
    assert not union_contains(hb.primitives, P).any()
    assert not hb.mesh.contains(P[:300]).any()
    P[:, 2] = z_floor
    assert union_contains(hb.primitives, P).all()
    # Just outside the polygon's corners the wall is solid.
    ang = 2 * np.pi * np.arange(hb.hole.segments) / hb.hole.segments
    Q = np.stack([(hb.hole.circumradius + 1e-5) * np.cos(ang), (hb.hole.circumradius + 1e-5) * np.sin(ang),
                  np.zeros_like(ang)], 1)
    assert union_contains(hb.primitives, Q).all()


def test_fit_clearances() -> None:
    c_peg = clearance("hole_block", "peg")
    c_tongue = clearance("slot_block", "tongue")
    assert 0 < c_peg <= 2 * MM and c_peg == pytest.approx(2 * MM)
    assert 0 < c_tongue <= 2 * MM and c_tongue == pytest.approx(2 * MM)
    assert get_block("tongue").tongue.length <= get_block("slot_block").slot.length + 1e-12
    with pytest.raises(ValidationError):
        clearance("cube", "peg")


def test_triangulate_concave_polygon() -> None:
    u = np.array([(0, 0), (3, 0), (3, 2), (2, 2), (2, 1), (1, 1), (1, 2), (0, 2)], float)
    tris = triangulate_polygon(u)
    assert len(tris) == len(u) - 2
    def tri_area(a: int, b: int, c: int) -> float:
        (x1, y1), (x2, y2) = u[b] - u[a], u[c] - u[a]
        return 0.5 * abs(x1 * y2 - y1 * x2)

    area = sum(tri_area(*t) for t in tris)
    assert area == pytest.approx(5.0)


def test_primitive_validation() -> None:
    with pytest.raises(ValidationError):
        Box(np.array([1.0, -1.0, 1.0]), np.eye(4))
    with pytest.raises(ValidationError):
        Cylinder(0.0, 1.0, np.eye(4))


# --- exports --------------------------------------------------------------------------------


def test_write_ply_and_obj(tmp_path) -> None:
    spec = get_block("hole_block")
    ply = spec.mesh.write_ply(tmp_path / "hb.ply", units="mm", color=(200, 30, 30))
    V = read_ply_vertices(ply)
    assert np.allclose(V, spec.mesh.vertices * 1000, atol=1e-5)
    text = ply.read_text()
    assert text.startswith("ply\nformat ascii 1.0") and "property uchar red" in text
    assert f"element face {len(spec.mesh.faces)}" in text
    obj = spec.mesh.write_obj(tmp_path / "hb.obj")
    lines = obj.read_text().splitlines()
    assert sum(l.startswith("v ") for l in lines) == len(spec.mesh.vertices)
    assert sum(l.startswith("f ") for l in lines) == len(spec.mesh.faces)
    with pytest.raises(ValidationError):
        spec.mesh.write_ply(tmp_path / "x.ply", units="cm")


# --- symmetries -----------------------------------------------------------------------------


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_symmetry_transforms_form(spec: BlockSpec) -> None:
    Ts = symmetry_transforms(spec.type)
    assert len(Ts) == EXPECTED_SYMMETRY_COUNT[spec.type]
    assert np.array_equal(Ts[0], np.eye(4))
    for T in Ts:
        check_transform(T)
    flat = np.round(np.array([T.reshape(-1) for T in Ts]), 9)
    assert len(np.unique(flat, axis=0)) == len(Ts)
    assert len(symmetry_transforms(spec.type, n_continuous=8)) == (
        16 if spec.symmetries.continuous else len(Ts))


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_symmetries_map_block_onto_itself(spec: BlockSpec) -> None:
    V = spec.mesh.vertices
    tree = cKDTree(V)
    P = _samples(spec, 4000, seed=7)
    inside = union_contains(spec.primitives, P)
    for S in spec.symmetry_transforms(36):
        # Discrete symmetries and 10° steps of the 72-gon map the vertex set onto itself.
        d, _ = tree.query(_apply(S, V))
        assert d.max() < 1e-6
        # The set of face orientations maps onto itself.
        nS = spec.mesh.face_normals @ S[:3, :3].T
        nt = cKDTree(spec.mesh.face_normals)
        assert nt.query(nS)[0].max() < 1e-6
        # The solid maps onto itself (points within 1 µm of the surface may differ).
        Q = _apply(S, P)
        assert union_contains(spec.primitives, Q, tol=1e-6)[inside].all()
        assert inside[union_contains(spec.primitives, Q, tol=-1e-6)].all()
    # Continuous symmetries: an arbitrary angle maps the vertices onto the true round surface.
    for c in spec.symmetries.continuous:
        R = c.transform(0.123)
        W = _apply(R, V)
        assert np.allclose(np.hypot(W[:, 0], W[:, 1]), np.hypot(V[:, 0], V[:, 1]))


@pytest.mark.parametrize("name,T", [("bar", make_transform(rot_z(np.pi / 2))),
                                    ("hole_block", make_transform(rot_x(np.pi))),
                                    ("slot_block", make_transform(rot_z(np.pi / 2))),
                                    ("hole_block", make_transform(rot_z(np.pi / 32)))])
def test_non_symmetries_are_detected(name: str, T: np.ndarray) -> None:
    spec = get_block(name)
    P = _samples(spec, 4000, seed=3)
    assert not np.array_equal(union_contains(spec.primitives, _apply(T, P)), union_contains(spec.primitives, P))
    assert cKDTree(spec.mesh.vertices).query(_apply(T, spec.mesh.vertices))[0].max() > 1e-4


# --- BOP models_info ------------------------------------------------------------------------


def test_models_info_fields_mm() -> None:
    info = models_info()
    assert sorted(info) == list(range(1, 8))
    cube = info[1]
    assert cube["diameter"] == pytest.approx(40 * np.sqrt(3))
    assert (cube["min_x"], cube["min_y"], cube["min_z"]) == pytest.approx((-20, -20, -20))
    assert (cube["size_x"], cube["size_y"], cube["size_z"]) == pytest.approx((40, 40, 40))
    assert len(cube["symmetries_discrete"]) == 23 and "symmetries_continuous" not in cube
    for S in cube["symmetries_discrete"]:
        assert len(S) == 16
        check_transform(np.array(S).reshape(4, 4))
    bar = info[2]
    assert (bar["size_x"], bar["size_y"], bar["size_z"]) == pytest.approx((80, 40, 20))
    for oid in (3, 5):  # cylinder, peg
        assert info[oid]["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]
        assert len(info[oid]["symmetries_discrete"]) == 1
    assert len(info[4]["symmetries_discrete"]) == 3  # hole_block: 90° steps about z
    assert len(info[6]["symmetries_discrete"]) == 1  # slot_block: 180° about z
    for oid, entry in info.items():
        spec = get_block(BLOCK_TYPES[oid - 1])
        assert entry["diameter"] == pytest.approx(spec.diameter * 1000)
        assert set(entry) >= {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"}
    m = models_info(units="m")
    assert m[1]["diameter"] == pytest.approx(0.04 * np.sqrt(3))
    with pytest.raises(ValidationError):
        models_info(units="inch")


def test_bop_models_written(tmp_path) -> None:
    d = write_bop_models(tmp_path / "models", color="red")
    data = json.loads((d / "models_info.json").read_text())
    assert sorted(data, key=int) == [str(i) for i in range(1, 8)]
    for oid in range(1, 8):
        V = read_ply_vertices(d / f"obj_{oid:06d}.ply")
        spec = get_block(BLOCK_TYPES[oid - 1])
        assert np.allclose(V.max(0) - V.min(0), np.array(spec.size) * 1000, atol=1e-4)
    write_models_info(tmp_path / "mi.json", units="mm")
    assert json.loads((tmp_path / "mi.json").read_text()) == data


def test_ply_with_normals_is_flat_shaded(tmp_path) -> None:
    """Every face gets its own three vertices carrying the face's outward normal."""
    mesh = get_block("cube").mesh
    ply = mesh.write_ply(tmp_path / "c.ply", units="mm", normals=True)
    text = ply.read_text().splitlines()
    start = text.index("end_header") + 1
    rows = np.array([[float(v) for v in l.split()] for l in text[start:start + 3 * len(mesh.faces)]])
    assert "property float nx" in text and f"element vertex {3 * len(mesh.faces)}" in text
    np.testing.assert_allclose(rows[:, :3], mesh.triangles.reshape(-1, 3) * 1000, atol=1e-5)
    np.testing.assert_allclose(rows[:, 3:6], np.repeat(mesh.face_normals, 3, axis=0), atol=1e-6)
    np.testing.assert_allclose(read_ply_vertices(ply), rows[:, :3])


def test_models_eval_give_the_projects_adi_to_a_bop_style_adi(tmp_path) -> None:
    """An ADI computed as BOP's pose_error does (mean distance from each true-pose model point to
    the nearest estimated-pose model point) on ``models_eval`` agrees with cell's ADI (exact
    point-to-mesh distance) within 0.35 mm; on the mesh vertices of ``models`` (a cube's 8
    corners ×3) it reads over a millimetre high."""
    from scipy.spatial import cKDTree

    from cell.core.metrics import adi

    write_bop_models(tmp_path / "models")
    rng = np.random.default_rng(7)
    worst, corners = 0.0, []
    for oid, block_type in enumerate(BLOCK_TYPES, start=1):
        P = read_ply_vertices(tmp_path / "models_eval" / f"obj_{oid:06d}.ply") * MM
        V = read_ply_vertices(tmp_path / "models" / f"obj_{oid:06d}.ply") * MM
        for _ in range(3):
            R = rot_z(rng.normal(0, np.radians(3)))[:3, :3] @ rot_x(rng.normal(0, np.radians(2)))[:3, :3]
            t_gt, t = np.array([0, 0, 0.6]), np.array([0, 0, 0.6]) + rng.normal(0, 0.002, 3)

            def bop_adi(pts: np.ndarray) -> float:
                return float(cKDTree(pts @ R.T + t).query(pts + t_gt)[0].mean())

            ours = adi(R, t, np.eye(3), t_gt, block_type)
            worst = max(worst, abs(bop_adi(P) - ours))
            if block_type == "cube":
                corners.append(bop_adi(V) - ours)
    assert worst < 0.35 * MM
    assert min(corners) > 1.0 * MM
    assert json.loads((tmp_path / "models_eval" / "models_info.json").read_text()) == \
        json.loads((tmp_path / "models" / "models_info.json").read_text())
