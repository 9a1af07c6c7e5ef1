"""The metrics module (cell.core.metrics) against independent computations on known poses:
brute-force point-to-triangle distances on densely sampled meshes, rotation errors over a fine
enumeration of the symmetry group, and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell.core.blocks.catalog import get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.metrics import add, add_s, adi, eval_points, point_to_mesh, pose_correct, rotation_error_deg


def _dense_surface(block_type: str, n: int = 60000) -> np.ndarray:
    return np.asarray(eval_points(block_type, n, seed=7))


def test_point_to_mesh_on_a_unit_triangle_and_a_box() -> None:
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    pts = np.array([[0.2, 0.2, 0.5],    # above the interior: the plane distance
                    [-1.0, -1.0, 0.0],  # beyond the corner at the origin
                    [0.5, -2.0, 0.0],   # beside the edge on the x axis
                    [1.0, 1.0, 0.0]])   # beyond the hypotenuse
    np.testing.assert_allclose(point_to_mesh(pts, V, F), [0.5, np.sqrt(2), 2.0, np.sqrt(0.5)], atol=1e-12)
    cube = get_block("cube")
    h = float(np.abs(cube.mesh.vertices).max())
    inside = np.array([[0.0, 0.0, 0.0], [h - 0.001, 0.0, 0.0]])
    np.testing.assert_allclose(point_to_mesh(inside, cube.mesh.vertices, cube.mesh.faces), [h, 0.001], atol=1e-12)


@pytest.mark.parametrize("block_type", BLOCK_TYPES)
def test_adi_matches_a_dense_nearest_neighbour_search(block_type: str) -> None:
    """On random small pose errors the exact ADI is never above a nearest-neighbour search among
    60,000 surface samples, and within the samples' spacing of it."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(BLOCK_TYPES.index(block_type))
    dense = _dense_surface(block_type)
    pts = eval_points(block_type)
    for _ in range(3):
        R_gt = Rotation.random(random_state=rng).as_matrix()
        t_gt = rng.normal(0, 0.05, 3) + [0, 0, 0.5]
        R = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix() @ R_gt
        t = t_gt + rng.normal(0, 0.003, 3)
        exact = adi(R, t, R_gt, t_gt, block_type)
        tree = cKDTree(dense @ R.T + t)
        nn = float(tree.query(pts @ R_gt.T + t_gt)[0].mean())
        assert exact <= nn + 1e-9
        assert nn - exact < 0.6e-3, (block_type, exact, nn)


def test_adi_of_a_symmetric_move_is_zero_and_add_is_not() -> None:
    R = Rotation.random(random_state=4).as_matrix()
    t = np.array([0.02, 0.01, 0.45])
    for block_type in ("cylinder", "peg"):
        Rz = Rotation.from_euler("z", 37.0, degrees=True).as_matrix()  # about the continuous axis
        assert adi(R @ Rz, t, R, t, block_type) < 2e-5  # the mesh is a 72-gon: 37° turns a facet off itself
        assert rotation_error_deg(R @ Rz, R, block_type) < 1e-6
        assert add(R @ Rz, t, R, t, eval_points(block_type)) > 1e-3
    Rz90 = Rotation.from_euler("z", 90.0, degrees=True).as_matrix()
    assert adi(R @ Rz90, t, R, t, "cube") < 1e-9 and rotation_error_deg(R @ Rz90, R, "cube") < 1e-6


@pytest.mark.parametrize("block_type", BLOCK_TYPES)
def test_rotation_error_matches_a_fine_enumeration_of_the_symmetries(block_type: str) -> None:
    """Exact for continuous symmetries: a 0.1° enumeration of the group gives the same angle
    to within 0.05°, where the 5° enumeration used before could be 2.5° off."""
    rng = np.random.default_rng(11 + BLOCK_TYPES.index(block_type))
    S = np.stack(get_block(block_type).symmetry_transforms(3600))[:, :3, :3]
    for _ in range(5):
        R_gt = Rotation.random(random_state=rng).as_matrix()
        R = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix() @ R_gt
        cos = (np.einsum("ij,kij->k", R, R_gt[None] @ S) - 1) / 2
        brute = float(np.degrees(np.arccos(np.clip(cos.max(), -1, 1))))
        assert rotation_error_deg(R, R_gt, block_type) == pytest.approx(brute, abs=0.05)


def test_add_s_and_the_criteria() -> None:
    R = Rotation.random(random_state=4).as_matrix()
    t = np.array([0.02, 0.01, 0.45])
    assert add_s(R, t + [0.1, 0, 0], R, t, "cube") == float("inf")  # ‖Δt‖ ≥ diameter (BOP)
    Rx = Rotation.from_euler("x", 1.5, degrees=True).as_matrix()
    c = pose_correct(R @ Rx, t + [0.0, 0.0, 0.015], R, t, "hole_block")
    assert c["deg2cm2"] and c["deg5cm5"] and 1.4 < c["_re"] < 1.6 and c["_te"] == pytest.approx(0.015)
    c = pose_correct(R, t + [0.03, 0.0, 0.0], R, t, "bar")
    assert not c["deg2cm2"] and c["deg5cm5"]
    d = get_block("cube").diameter
    # a pure translation δ of a cube along one of its face normals: the points of the two faces
    # across it move by δ, the others stay on the surface: ADI = δ·(area of two faces)/(area of six)
    delta = 0.004
    e = adi(np.eye(3), np.array([delta, 0, 0]), np.eye(3), np.zeros(3), "cube")
    assert e == pytest.approx(delta / 3, rel=0.15)
    assert pose_correct(np.eye(3), np.array([delta, 0, 0]), np.eye(3), np.zeros(3), "cube")["add_0.02d"] == (e < 0.02 * d)
