"""Depth proposals (core/depth/proposals.py): every block standing out of the table gets a box,
the table itself and a flat mark on it get none, noise of a real sensor's size adds none."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.data.grounding import box_iou
from cell.core.depth.proposals import block_proposals, table_plane

W, H = 320, 240
K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]])


def _scene(tilt: float = 0.2) -> tuple[np.ndarray, list[list[float]]]:
    """A table tilted ``tilt`` rad about camera x at ~0.6 m with two raised blocks (25 and 12 mm
    tall, as seen from above: their top faces nearer the camera) and one 1 mm flat mark."""
    v, u = np.mgrid[0:H, 0:W] + 0.5
    ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    n = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])  # toward the camera
    d = n @ np.array([0, 0, 0.6])
    z = d / (ray @ n)
    boxes = [[40, 50, 80, 90], [200, 150, 230, 190]]
    for (x0, y0, x1, y1), h in zip(boxes, (0.025, 0.012)):
        z[y0:y1, x0:x1] = (d + h) / (ray[y0:y1, x0:x1] @ n)
    z[100:120, 150:180] = (d + 0.001) / (ray[100:120, 150:180] @ n)
    return z, boxes


def test_each_raised_block_gets_its_box_and_nothing_else_does() -> None:
    z, boxes = _scene()
    got = block_proposals(z, K)
    assert len(got) == 2
    for b in boxes:
        assert max(box_iou(np.array(b, float), g) for g in got) > 0.85
    plane = table_plane(z, K)
    assert plane is not None and abs(abs(plane.d) - 0.6 * np.cos(0.2)) < 0.003


def test_sensor_noise_and_holes_add_no_proposals() -> None:
    z, boxes = _scene()
    rng = np.random.default_rng(0)
    z = z + rng.normal(0.0, 0.0008, z.shape)  # about the D435i's RMS at 0.6 m
    z[rng.random(z.shape) < 0.03] = 0.0  # scattered dropouts
    got = block_proposals(z, K)
    assert len(got) == 2
    for b in boxes:
        assert max(box_iou(np.array(b, float), g) for g in got) > 0.75


@pytest.mark.parametrize("depth", [np.zeros((H, W)), np.full((H, W), np.nan)])
def test_no_depth_gives_no_proposals(depth: np.ndarray) -> None:
    assert block_proposals(depth, K) == []


def test_a_wrongly_shaped_input_is_refused() -> None:
    with pytest.raises(ValueError, match="H×W depth"):
        block_proposals(np.zeros((H, W, 3)), K)
