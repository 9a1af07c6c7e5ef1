"""Support-plane refinement (RGB-D; not in the paper): blocks rest on the table, so one of a
block's axes is the table's normal and its centre lies half the block's extent along that axis
above the table.

The plane is fitted to the depth pixels around the block's box (a ring the box's size wide,
the box itself left out) by RANSAC and a least-squares refit of the inliers; its normal points
toward the camera. The block axis (±x, ±y, ±z of the estimated rotation) closest to the normal
is turned onto it by the smallest rotation, leaving the rotation about the normal (the yaw) as
estimated, and the centre is moved to rest on the plane: along the normal for a small
correction, along the camera ray (a wrong depth) for a large one. Nothing changes when the plane
is not found (too few depth pixels, too few inliers), when the closest axis is more than
``max_tilt`` from the normal, or when resting would move the centre along its ray by more than
a factor ``max_scale``. Frames: OpenCV camera; lengths in metres. numpy only.
"""

from __future__ import annotations

import numpy as np

from cell.core.depth.plane import Plane, fit_plane, ring_points

__all__ = ["Plane", "align_to_plane", "fit_plane", "lift_to_plane", "ring_points"]


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.eye(3)
    Vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + Vx + Vx @ Vx * ((1 - c) / s ** 2)


def align_to_plane(R: np.ndarray, plane: Plane, max_tilt_deg: float = 20.0) -> tuple[np.ndarray, int | None]:
    """(R', axis index): ``R`` turned so its axis closest to the plane normal lies on it, or
    (``R``, None) when that axis is more than ``max_tilt_deg`` off."""
    R = np.asarray(R, float)
    dots = R.T @ plane.n
    i = int(np.argmax(np.abs(dots)))
    if np.degrees(np.arccos(np.clip(abs(dots[i]), -1.0, 1.0))) > max_tilt_deg:
        return R, None
    return _align(R[:, i] * np.sign(dots[i]), plane.n) @ R, i


def lift_to_plane(t: np.ndarray, half_extent: float, plane: Plane, max_lift: float = 0.015,
                  max_scale: float = 1.6) -> np.ndarray:
    """``t`` (camera frame, m) moved so the centre is ``half_extent`` m above the plane: along
    the normal when that is at most ``max_lift`` m away (a depth-refined centre is right but for
    millimetres); else along the camera ray through the centre, which keeps its image projection
    and corrects a wrong depth, when the ray's scale factor lies in [1/``max_scale``,
    ``max_scale``]; else unchanged."""
    t = np.asarray(t, float)
    lift = float(half_extent) - float(plane.n @ t - plane.d)
    if abs(lift) <= max_lift:
        return t + lift * plane.n
    nt = float(plane.n @ t)
    if abs(nt) < 1e-9:
        return t
    scale = (plane.d + float(half_extent)) / nt
    return t * scale if 1.0 / max_scale <= scale <= max_scale else t
