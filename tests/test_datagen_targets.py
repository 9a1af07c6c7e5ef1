"""Geometry targets and the torch Datasets reading a generated dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.cli.main import main
from cell.core.datagen import targets as tg


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dgt") / "ds"
    assert main(["datagen", "--out", str(out), "--images", "4", "--seed", "11", "--shard-size", "4",
                 "--no-progress"]) == 0
    return out


def test_fps_points_spread_on_surface() -> None:
    for t in BLOCK_TYPES:
        c = tg.fps_points(t)
        assert c.shape == (64, 3)
        ext = tg.extent(t)
        assert np.all(np.abs(c) <= ext / 2 + 1e-6)
        d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(64)
        assert d.min() > 1e-3  # distinct


def test_dzi_and_crop_matrix() -> None:
    c, s = tg.dzi([100, 50, 40, 20], None)
    assert np.allclose(c, [120, 60]) and s == pytest.approx(60)
    rng = np.random.default_rng(0)
    for _ in range(50):
        c2, s2 = tg.dzi([100, 50, 40, 20], rng)
        assert 0.75 * 60 - 1e-9 <= s2 <= 1.25 * 60 + 1e-9
        assert abs(c2[0] - 120) <= 10 + 1e-9 and abs(c2[1] - 60) <= 5 + 1e-9
    M = tg.crop_matrix(np.array([120.0, 60.0]), 60.0, 64)
    # the ROI's corners map to the output's corners (pixel-corner coordinates)
    corner = M @ np.array([90 - 0.5, 30 - 0.5, 1.0]) + 0.5
    assert np.allclose(corner, [0, 0])


def test_pose_dataset_xyz_reprojects(ds: Path) -> None:
    from cell.core.datasets import PoseDataset
    p = PoseDataset(ds, train=True, seed=1)
    assert len(p) == 4
    it = p[0]
    for role in ("target", "base"):
        r = it[role]
        assert r["rgb"].shape == (3, 64, 64) and r["xyz"].shape == (3, 64, 64)
        m = r["mask"] > 0
        assert m.sum() > 20
        assert r["region"][m].min() >= 1 and r["region"][m].max() <= 64 and (r["region"][~m] == 0).all()
        # XYZ → camera → pixel lands on the ROI pixel's own image position (within ~1.5 px)
        ext = r["extent"].numpy()
        X = (r["xyz"].numpy().transpose(1, 2, 0)[m.numpy()] - 0.5) * ext
        T = r["T_cam_obj"].numpy().astype(np.float64)
        K = it["K"].numpy().astype(np.float64)
        P = X @ T[:3, :3].T + T[:3, 3]
        uv = (P @ K.T)[:, :2] / P[:, 2:3]
        c2d = r["coord2d"].numpy().transpose(1, 2, 0)[m.numpy()] * np.array([640, 480])
        px = r["side"] / 64
        assert np.median(np.linalg.norm(uv - c2d, axis=1)) < 1.0 + px
        # SITE: recover the translation from the targets
        dx, dy, dz = r["site"].numpy()
        cx, cy = r["center"].numpy()
        w, h = r["bbox"].numpy()[2:]
        tz = dz * r["resize_ratio"]
        ox, oy = dx * w + cx, dy * h + cy
        t = np.array([(ox - K[0, 2]) * tz / K[0, 0], (oy - K[1, 2]) * tz / K[1, 1], tz])
        assert np.allclose(t, T[:3, 3], atol=1e-4)
    assert it["T_cam_assembly"].shape == (4, 4) and isinstance(it["caption"], str)
    s, e = it["target_span"].tolist()
    assert 0 <= s < e <= len(it["caption"])
    batch = next(iter(torch.utils.data.DataLoader(p, batch_size=2)))
    assert batch["target"]["xyz"].shape == (2, 3, 64, 64) and len(batch["caption"]) == 2


def test_pose_dataset_instance_mode(ds: Path) -> None:
    from cell.core.datasets import PoseDataset
    p = PoseDataset(ds, mode="instance", train=False, input_res=128, output_res=32)
    assert len(p) >= 8
    r = p[0]["roi"]
    assert r["rgb"].shape == (3, 128, 128) and r["mask"].shape == (32, 32)


def test_grounding_dataset(ds: Path) -> None:
    from cell.core.datasets import GroundingDataset, collate_grounding
    g = GroundingDataset(ds, size=(128, 96))
    it = g[1]
    assert it["image"].shape == (3, 96, 128) and 0 <= float(it["image"].min()) <= float(it["image"].max()) <= 1
    assert ((it["target_box"] > 0) & (it["target_box"] <= 1)).all()
    assert (it["roles"] == 1).sum() == 1 and (it["roles"] == 2).sum() == 1
    s, e = it["target_span"].tolist()
    assert it["caption"][s:e]
    b = collate_grounding([g[0], g[1], g[2]])
    assert b["image"].shape == (3, 3, 96, 128) and len(b["boxes"]) == 3


def test_lighting_default_unchanged() -> None:
    from cell.plugins.hardware.pybullet.camera import Lighting, render_rgbd
    from cell.plugins.hardware.pybullet.world import PyBulletWorld
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480
    w = PyBulletWorld(intrinsics=D435I_COLOR_640x480)
    try:
        w.reset(2)
        T = w.last_render_pose
        a = render_rgbd(w.client, T, D435I_COLOR_640x480)
        b = render_rgbd(w.client, T, D435I_COLOR_640x480, lighting=Lighting())
        c = render_rgbd(w.client, T, D435I_COLOR_640x480, lighting=Lighting(direction=(1, 0, 0.2), ambient=0.3))
        assert np.array_equal(a.rgb, b.rgb) and not np.array_equal(a.rgb, c.rgb)
        assert np.array_equal(a.segmentation, c.segmentation)
    finally:
        w.close()
