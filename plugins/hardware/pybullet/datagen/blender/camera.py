"""The datagen camera in Blender: OpenCV intrinsics ``K`` and pose ``T_world_cam`` → a Blender
camera that projects every point to the same pixel.

Frames: the OpenCV camera has x right, y down, z forward; a Blender camera looks down its −z
axis with y up, so ``T_world_blendercam = T_world_cam · diag(1, −1, −1, 1)``.

Pixels: the datagen camera follows OpenCV's convention (as the TinyRenderer path does, see
:mod:`cell.plugins.hardware.pybullet.camera`): pixel (i, j) has its centre at (u, v) = (i, j),
so a point projecting to (u, v) lands in pixel (round(u), round(v)). Blender's image plane
spans [0, W] × [0, H] with pixel i covering [i, i + 1], so the principal point in Blender's
continuous coordinates is (cx + ½, cy + ½). With the sensor fitted horizontally (sensor width
``S`` mm across ``W`` pixels): ``lens = fx · S / W``; ``shift_x = (W/2 − (cx + ½)) / W``;
``shift_y = ((cy + ½) − H/2) · r / W`` with the pixel aspect ``r = fx / fy`` set as
``pixel_aspect_y / pixel_aspect_x`` (so that fy = fx / r).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.core.errors import ValidationError
from cell.core.geometry import check_transform

CV_TO_BLENDER_CAM = np.diag([1.0, -1.0, -1.0, 1.0])
"""``T_cvcam_blendercam``: the OpenCV camera axes → Blender's (a rotation of π about x)."""

SENSOR_WIDTH_MM = 36.0


@dataclass(frozen=True)
class BlenderCamera:
    """Blender camera settings equivalent to pinhole intrinsics (lengths in mm, shifts in units
    of the image width, as Blender has them)."""

    lens_mm: float
    sensor_width_mm: float
    shift_x: float
    shift_y: float
    pixel_aspect_x: float
    pixel_aspect_y: float
    width: int
    height: int


def blender_camera(K: np.ndarray, width: int, height: int, sensor_width_mm: float = SENSOR_WIDTH_MM) -> BlenderCamera:
    """The Blender camera of the pinhole camera matrix ``K`` (3×3, px) for a ``width`` ×
    ``height`` image (the conventions of the module docstring)."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValidationError(f"K must be a finite 3×3 matrix, got shape {K.shape}", field="K")
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    if fx <= 0 or fy <= 0 or abs(K[0, 1]) > 1e-9 * fx:
        raise ValidationError("K needs positive focal lengths and no skew", field="K")
    if width < 1 or height < 1:
        raise ValidationError(f"image size must be positive, got {width}×{height}", field="width")
    r = fx / fy  # Blender: ycor = aspect_y / aspect_x, fy = fx / ycor
    ax, ay = (1.0, r) if r >= 1.0 else (1.0 / r, 1.0)
    return BlenderCamera(lens_mm=fx * sensor_width_mm / width, sensor_width_mm=sensor_width_mm,
                         shift_x=(width / 2.0 - (cx + 0.5)) / width, shift_y=((cy + 0.5) - height / 2.0) * r / width,
                         pixel_aspect_x=ax, pixel_aspect_y=ay, width=int(width), height=int(height))


def blender_camera_pose(T_world_cam: np.ndarray) -> np.ndarray:
    """``T_world_blendercam`` (4×4, m) of the OpenCV camera pose ``T_world_cam``."""
    return check_transform(T_world_cam, "T_world_cam") @ CV_TO_BLENDER_CAM


def add_camera(bpy: Any, scene: Any, cam: BlenderCamera, T_world_cam: np.ndarray, *, near: float,
               far: float) -> Any:
    """Create the camera object in ``scene``, make it the scene camera and set the render size."""
    from mathutils import Matrix
    data = bpy.data.cameras.new("datagen_camera")
    data.type = "PERSP"
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = cam.sensor_width_mm
    data.lens = cam.lens_mm
    data.shift_x = cam.shift_x
    data.shift_y = cam.shift_y
    data.clip_start = float(near)
    data.clip_end = float(far)
    obj = bpy.data.objects.new("datagen_camera", data)
    scene.collection.objects.link(obj)
    obj.matrix_world = Matrix(blender_camera_pose(T_world_cam).tolist())
    scene.camera = obj
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = cam.width, cam.height, 100
    r.pixel_aspect_x, r.pixel_aspect_y = cam.pixel_aspect_x, cam.pixel_aspect_y
    return obj
