"""What a driver's camera sees at one instant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float, frozen_array
from cell.core.data.camera import Camera
from cell.core.errors import ValidationError


MAX_DEPTH_M = 20.0
"""m: a median depth beyond this is no table-top scene in metres (the D435i's ideal range ends
near 10 m); such depth is taken to be in another unit and refused."""


def check_depth_values(depth: np.ndarray) -> None:
    """Refuse (:class:`ValidationError`) a depth image (H×W m, 0 = no measurement) that has no
    measurement at all, or whose values are not metres (median beyond :data:`MAX_DEPTH_M`:
    millimetres or raw sensor units, with the conversion to apply)."""
    valid = depth > 0
    if not valid.any():
        raise ValidationError("depth has no measurement (every pixel is 0): check the depth stream, or pass "
                              "depth=None for an RGB-only observation", field="depth")
    med = float(np.median(depth[valid]))
    if med > MAX_DEPTH_M:
        hint = (f"it looks like millimetres: divide by 1000 (median {med:.0f} → {med / 1000:.3f} m)"
                if med < 20000.0 else "it looks like raw sensor units: multiply by the depth scale")
        raise ValidationError(f"depth must be in metres, but its median is {med:.1f}; {hint}", field="depth",
                              value=med)


@dataclass(frozen=True)
class Observation:
    """One capture.

    ``rgb``: H×W×3 uint8, RGB order. ``depth``: optional H×W float32 metric depth in metres
    along the camera z axis, 0 where there is no measurement. ``camera``: intrinsics (whose
    size must match the image) and ``T_world_cam``. ``timestamp``: seconds (driver clock).
    """

    rgb: np.ndarray
    camera: Camera
    timestamp: float = 0.0
    depth: np.ndarray | None = None

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        if rgb.dtype != np.uint8:
            raise ValidationError(f"rgb must be uint8, got {rgb.dtype}", field="rgb")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValidationError(f"rgb must be H×W×3, got shape {rgb.shape}", field="rgb", value=rgb.shape)
        rgb = rgb.copy()
        rgb.setflags(write=False)
        object.__setattr__(self, "rgb", rgb)
        if not isinstance(self.camera, Camera):
            raise ValidationError("camera must be a Camera", field="camera")
        h, w = rgb.shape[:2]
        intr = self.camera.intrinsics
        if (intr.width, intr.height) != (w, h):
            raise ValidationError(
                f"image is {w}×{h} but intrinsics are for {intr.width}×{intr.height}", field="camera")
        object.__setattr__(self, "timestamp", finite_float(self.timestamp, "timestamp"))
        if self.depth is not None:
            d = frozen_array(self.depth, "depth", shape=(h, w), dtype=np.float32)
            if np.any(d < 0):
                raise ValidationError("depth must be ≥ 0 (0 = no measurement)", field="depth")
            check_depth_values(d)
            object.__setattr__(self, "depth", d)

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return int(self.rgb.shape[0])
