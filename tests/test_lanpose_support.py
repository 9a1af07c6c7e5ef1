"""Support-plane refinement (plugins/pose/lanpose/support.py): the table plane from a synthetic
depth image, a block's tilted axis turned onto its normal, and the centre set to rest on it."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.geometry import rot_x, rot_y
from cell.plugins.pose.lanpose.support import Plane, align_to_plane, fit_plane, lift_to_plane, ring_points

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])


def plane_depth(n: np.ndarray, d: float, H: int = 480, W: int = 640) -> np.ndarray:
    """Depth (m) of the plane n·x = d seen by the camera K."""
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack([(uu + 0.5 - K[0, 2]) / K[0, 0], (vv + 0.5 - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    return (d / (rays @ n)).astype(np.float32)


N_TRUE = rot_x(0.25) @ np.array([0.0, -0.6, -0.8])
N_TRUE /= np.linalg.norm(N_TRUE)
D_TRUE = float(N_TRUE @ np.array([0.0, 0.0, 0.45]))


def test_the_table_plane_is_found_despite_other_objects() -> None:
    depth = plane_depth(N_TRUE, D_TRUE)
    rng = np.random.default_rng(0)
    depth = depth + rng.normal(0, 0.0005, depth.shape).astype(np.float32)  # sensor noise
    depth[200:240, 380:430] -= 0.04  # another block in the ring, 4 cm closer
    depth[300:310, 300:310] = 0  # no measurement
    box = np.array([300.0, 220, 360, 280])
    pl = fit_plane(ring_points(depth, K, box))
    assert pl is not None
    assert np.degrees(np.arccos(min(1.0, pl.n @ N_TRUE))) < 0.3  # normal toward the camera
    assert pl.d == pytest.approx(D_TRUE, abs=0.001) and pl.inliers > 1000


def test_no_plane_without_enough_depth() -> None:
    depth = np.zeros((480, 640), np.float32)
    depth[0:5, 0:5] = 0.4
    assert fit_plane(ring_points(depth, K, np.array([300.0, 220, 360, 280]))) is None


def test_a_tilted_block_is_turned_onto_the_normal_keeping_its_yaw() -> None:
    pl = Plane(n=N_TRUE, d=D_TRUE, inliers=1000)
    # a block lying with its +y axis up (on its side), yaw 0.4 rad, estimated 8° off
    z = N_TRUE
    x0 = np.cross([1.0, 0, 0], z)
    x0 /= np.linalg.norm(x0)
    R_true = np.column_stack([x0, z, np.cross(x0, z)]) @ rot_y(0.4)
    R_est = rot_x(np.radians(8)) @ R_true
    R_al, axis = align_to_plane(R_est, pl)
    assert axis == 1
    np.testing.assert_allclose(R_al[:, 1], N_TRUE, atol=1e-9)
    np.testing.assert_allclose(R_al.T @ R_al, np.eye(3), atol=1e-9)
    # a normal 35° from the block's nearest axis (and ≥ 55° from the others): unchanged
    from cell.core.geometry import rot_axis_angle
    a = np.cross(R_true[:, 1], [0.3, 0.5, 0.8])
    n35 = rot_axis_angle(a / np.linalg.norm(a), np.radians(35)) @ R_true[:, 1]
    R2, axis2 = align_to_plane(R_true, Plane(n=n35, d=D_TRUE, inliers=1000))
    assert axis2 is None and np.array_equal(R2, R_true)


def test_the_centre_rests_on_the_plane() -> None:
    pl = Plane(n=N_TRUE, d=D_TRUE, inliers=1000)
    h = 0.02
    on_table = np.array([0.01, 0.03, 0.0])
    on_table[2] = (D_TRUE - N_TRUE[:2] @ on_table[:2]) / N_TRUE[2]  # a point of the plane
    resting = on_table + h * N_TRUE
    # a small error: moved along the normal
    t = resting + 0.004 * N_TRUE + np.array([0.001, 0, 0])
    t2 = lift_to_plane(t, h, pl)
    assert N_TRUE @ t2 - D_TRUE == pytest.approx(h)
    np.testing.assert_allclose(t2 - t, (N_TRUE @ (t2 - t)) * N_TRUE, atol=1e-12)
    # a wrong depth (6 cm): moved along the camera ray, so its projection stays
    t = resting * (1 + 0.06 / np.linalg.norm(resting))
    t3 = lift_to_plane(t, h, pl)
    assert N_TRUE @ t3 - D_TRUE == pytest.approx(h)
    np.testing.assert_allclose(t3 / t3[2], t / t[2], atol=1e-12)
    np.testing.assert_allclose(t3, resting, atol=1e-9)
    # an implausible move (scale 3) is refused
    t = resting * 3
    np.testing.assert_array_equal(lift_to_plane(t, h, pl), t)


def test_a_block_cut_by_the_image_border_is_also_fitted_from_starts_towards_the_cut():
    from types import SimpleNamespace

    from cell.plugins.pose.lanpose.estimator import TRUNCATED_STARTS_M, _fit_starts

    obs = SimpleNamespace(width=640, height=480)
    plane = SimpleNamespace(n=np.array([0.0, 0.0, -1.0]))  # the table faces the camera
    t = np.array([0.1, 0.0, 0.5])
    assert len(_fit_starts(obs, np.array([100.0, 100, 150, 150]), plane, t)) == 1   # inside: the network's only
    starts = _fit_starts(obs, np.array([0.0, 100, 40, 150]), plane, t)               # cut on the left
    assert len(starts) == 1 + len(TRUNCATED_STARTS_M)
    assert all(s[0] < t[0] and abs(s[2] - t[2]) < 1e-12 for s in starts[1:])       # towards −x, along the table
    corner = _fit_starts(obs, np.array([600.0, 440, 640, 480]), plane, t)           # cut right and bottom
    assert len(corner) == 1 + 3 * len(TRUNCATED_STARTS_M)
    assert all(s[0] >= t[0] and s[1] >= t[1] for s in corner[1:])
