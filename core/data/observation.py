"""What a driver's camera sees at one instant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float, frozen_array
from cell.core.data.camera import Camera
from cell.core.errors import ValidationError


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
            object.__setattr__(self, "depth", d)

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return int(self.rgb.shape[0])
