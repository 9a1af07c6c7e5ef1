"""Plausibility bounds of stage results for the D435i-like camera (fx = 610 px)."""

from __future__ import annotations

import numpy as np

from cell.core.data import CameraIntrinsics, PoseResult
from cell.core.geometry import make_transform
from cell.core.plausibility import box_problem, pose_problem

INTR = CameraIntrinsics(610.0, 610.0, 320.0, 240.0, 640, 480)


def test_boxes_no_block_can_fill_are_named() -> None:
    assert box_problem(np.array([0.0, 0, 640, 480]), INTR) is not None  # the whole image
    assert "smaller" in box_problem(np.array([100.0, 100, 102, 102]), INTR)  # 2 px: < a 1 cm part at 2 m
    for box in ([100.0, 100, 160, 160], [0.0, 300, 12, 340], [200.0, 100, 560, 400]):  # a block, a sliver, a near bar
        assert box_problem(np.array(box), INTR) is None, box


def test_poses_outside_the_working_range_are_named() -> None:
    near = make_transform(None, [0.0, 0.0, 0.45])
    assert pose_problem(PoseResult(near, near, near)) is None
    far = make_transform(None, [0.1, 0.0, 2.9])
    assert "T_cam_target lies 2.900 m" in pose_problem(PoseResult(far, near, near))
    behind = make_transform(None, [0.0, 0.0, 0.05])
    assert "T_cam_assembly" in pose_problem(PoseResult(near, near, behind))
