"""Model fit on the table plane (core/depth/fit.py): on PyBullet renders, a block pose pushed off
along the table and turned about its normal is brought back to the truth from the depth pixels;
pixels the model cannot explain are refused."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.blocks.catalog import get_block
from cell.core.depth.fit import PlanarFitConfig, _about, fit_on_plane, surface_samples
from cell.core.depth.plane import Plane, plane_basis
from cell.core.depth.segment import segment_block


def _error(T_est: np.ndarray, T_true: np.ndarray, block_type: str) -> tuple[float, float]:
    """(mm, deg) to the nearest symmetric equivalent of the truth."""
    best = (np.inf, np.inf)
    for S in get_block(block_type).symmetry_transforms(n_continuous=72):
        T = T_true @ S
        dt = 1000 * float(np.linalg.norm(T_est[:3, 3] - T[:3, 3]))
        ang = float(np.degrees(np.arccos(np.clip((np.trace(T_est[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1))))
        if dt + ang < sum(best):
            best = (dt, ang)
    return best


def test_surface_samples_lie_on_the_block_surface() -> None:
    pts, normals = surface_samples("cube", 500)
    h = get_block("cube").half_extents
    assert pts.shape == (500, 3) and np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.all(np.isclose(np.abs(pts), h, atol=1e-9).any(axis=1))  # every point on a face


@pytest.fixture(scope="module")
def renders() -> list:
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator

    gen = ImageGenerator(DatagenConfig())
    try:
        return [gen.generate(8, i) for i in range(5)]
    finally:
        gen.close()


def test_a_pose_pushed_off_on_the_table_is_fitted_back(renders) -> None:
    rng = np.random.default_rng(0)
    before, after = [], []
    for s in renders:
        for inst in s.instances:
            if inst.visib_fract < 0.9 or inst.px_count_visib < 300:
                continue
            x, y, w, h = inst.bbox_visib
            found = segment_block(s.depth, s.K, np.array([x, y, x + w, y + h], float))
            assert found is not None
            region = found[1]
            n = region.plane.n
            e1, e2 = plane_basis(n)
            T0 = inst.T_cam_block.copy()
            T0[:3, :3] = _about(n, np.deg2rad(rng.uniform(-6, 6))) @ T0[:3, :3]
            T0[:3, 3] += rng.uniform(-0.004, 0.004) * e1 + rng.uniform(-0.004, 0.004) * e2
            fit = fit_on_plane(region.points, T0, inst.type, region.plane)
            before.append(_error(T0, inst.T_cam_block, inst.type))
            after.append(_error(fit.T_cam_block, inst.T_cam_block, inst.type) if fit else before[-1])
    b, a = np.array(before), np.array(after)
    assert len(a) >= 8
    assert np.median(a[:, 0]) < 1.0 and np.median(a[:, 1]) < 1.0
    assert np.median(a[:, 0]) < 0.5 * np.median(b[:, 0])


def test_pixels_of_another_shape_are_refused(renders) -> None:
    """The peg's model does not explain a cube's pixels (or the reverse): no fit."""
    tried = 0
    for s in renders:
        for inst in s.instances:
            if inst.visib_fract < 0.9 or inst.type not in ("cube", "bar", "hole_block", "slot_block"):
                continue
            x, y, w, h = inst.bbox_visib
            found = segment_block(s.depth, s.K, np.array([x, y, x + w, y + h], float))
            assert found is not None
            assert fit_on_plane(found[1].points, inst.T_cam_block, "peg", found[1].plane) is None
            tried += 1
    assert tried >= 3


def test_too_few_points_give_no_fit() -> None:
    plane = Plane(n=np.array([0.0, 0.0, -1.0]), d=-0.5, inliers=100)
    assert fit_on_plane(np.zeros((5, 3)), np.eye(4), "cube", plane, PlanarFitConfig()) is None
