"""Pinhole camera intrinsics and the camera's pose in the world.

The camera frame is OpenCV's: x right, y down, z forward (metres). Pixel (u, v) has u to the
right and v down, origin at the top-left pixel's corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics: focal lengths ``fx``, ``fy`` and principal point ``cx``, ``cy`` in
    pixels, image ``width`` × ``height`` in pixels. No distortion (rectified images)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            object.__setattr__(self, name, finite_float(getattr(self, name), name, lo=1e-9))
        for name in ("cx", "cy"):
            object.__setattr__(self, name, finite_float(getattr(self, name), name))
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v <= 0:
                raise ValidationError(f"{name} must be a positive integer, got {v!r}", field=name, value=v)
            object.__setattr__(self, name, int(v))

    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> "CameraIntrinsics":
        """Build from a 3×3 camera matrix."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValidationError(f"K must be 3×3, got {K.shape}", field="K")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project N×3 points in the camera frame (metres) to N×2 pixel coordinates."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2:3]
        return np.hstack([self.fx * p[:, 0:1] / z + self.cx, self.fy * p[:, 1:2] / z + self.cy])


@dataclass(frozen=True)
class Camera:
    """A camera: its ``intrinsics`` and its pose ``T_world_cam`` (4×4, metres) at capture time."""

    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise ValidationError("intrinsics must be a CameraIntrinsics", field="intrinsics")
        object.__setattr__(self, "T_world_cam", check_transform(self.T_world_cam, "T_world_cam"))
