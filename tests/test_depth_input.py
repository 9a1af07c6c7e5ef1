"""Depth a user may hand over by mistake is refused with a message naming the problem (never a
silently degraded pose): no measurement at all, millimetres instead of metres, raw sensor
units, another size than the image."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.data import Camera, CameraIntrinsics, Observation
from cell.core.errors import ValidationError

CAM = Camera(CameraIntrinsics(600.0, 600.0, 320.0, 240.0, 640, 480), np.eye(4))
RGB = np.full((480, 640, 3), 90, np.uint8)


def _depth(value: float, shape=(480, 640)) -> np.ndarray:  # type: ignore[no-untyped-def]
    d = np.full(shape, value, np.float32)
    d[:40] = 0.0  # a few holes, as a real sensor has
    return d


@pytest.mark.parametrize("depth, words", [
    (np.zeros((480, 640), np.float32), "no measurement"),
    (_depth(452.0), "millimetres: divide by 1000"),
    (_depth(45200.0), "raw sensor units"),
    (_depth(0.45, (240, 320)), "shape 480×640"),
])
def test_bad_depth_is_refused_with_the_reason(depth: np.ndarray, words: str) -> None:
    with pytest.raises(ValidationError) as ei:
        Observation(rgb=RGB, camera=CAM, depth=depth)
    assert words in str(ei.value) and ei.value.field == "depth"


def test_metric_depth_with_holes_is_accepted() -> None:
    obs = Observation(rgb=RGB, camera=CAM, depth=_depth(0.45))
    assert obs.depth is not None and float(np.median(obs.depth[obs.depth > 0])) == pytest.approx(0.45)
