"""RGB-D rendering of a PyBullet world from an OpenCV pinhole camera.

The camera frame is OpenCV's (x right, y down, z forward, metres); ``T_world_cam`` maps camera
points into the world. PyBullet's view and projection matrices are built from the pose and the
intrinsics so that a camera-frame point (x, y, z) lands at pixel (fx·x/z + cx, fy·y/z + cy)
in OpenCV's pixel convention: pixel (i, j) (column i, row j) has its centre at (i, j), so a
point that projects to (u, v) lands in pixel (round(u), round(v)) — the convention of the
intrinsics a RealSense reports and of every OpenCV routine (solvePnP, calibrateHandEye).
The OpenGL depth buffer is converted to metric depth along the camera z axis; pixels that see
nothing (or lie outside [near, far]) get depth 0, as a RealSense reports no measurement.

The default renderer is ER_TINY_RENDERER, which works in DIRECT mode without a GPU (≈60 ms per
640×480 frame on a CPU): render on demand, once per perception step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from cell.core.data import CameraIntrinsics
from cell.core.geometry import check_transform, invert

D435I_COLOR_640x480 = CameraIntrinsics(fx=610.0, fy=610.0, cx=320.0, cy=240.0, width=640, height=480)
"""Nominal D435i colour intrinsics at 640×480 (≈55.4° × 43.0° field of view)."""

# OpenCV camera axes -> OpenGL eye axes (y up, looking along −z).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class RGBD:
    """A rendered frame: ``rgb`` H×W×3 uint8, ``depth`` H×W float32 metres along the camera z
    axis (0 = no measurement), ``segmentation`` H×W int32 PyBullet body ids (−1 = none)."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray


def view_matrix(T_world_cam: np.ndarray) -> np.ndarray:
    """4×4 OpenGL view matrix (world → eye, row-major) of an OpenCV camera pose."""
    T = check_transform(T_world_cam, "T_world_cam")
    return _CV_TO_GL @ invert(T)


def projection_matrix(intrinsics: CameraIntrinsics, near: float, far: float) -> np.ndarray:
    """4×4 OpenGL projection matrix (row-major) of pinhole ``intrinsics`` with clip planes
    ``near`` < ``far`` (m)."""
    if not 0 < near < far:
        raise ValueError(f"need 0 < near < far, got {near}, {far}")
    W, H = intrinsics.width, intrinsics.height
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    return np.array([
        [2 * fx / W, 0.0, (W - 2 * cx) / W, 0.0],
        # +2/H: TinyRenderer's row flip puts GL's pixel grid one row above OpenCV's (measured)
        [0.0, 2 * fy / H, (2 * cy - H + 2.0) / H, 0.0],
        [0.0, 0.0, (far + near) / (near - far), 2 * far * near / (near - far)],
        [0.0, 0.0, -1.0, 0.0],
    ])


def metric_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth (m, float32) along the camera axis from an OpenGL depth ``buffer`` in
    [0, 1]; pixels at the far plane or beyond become 0."""
    d = np.asarray(buffer, dtype=np.float64)
    z = far * near / (far - (far - near) * d)
    z[(d >= 1.0 - 1e-7) | ~np.isfinite(z) | (z > far)] = 0.0
    return z.astype(np.float32)


@dataclass(frozen=True)
class Lighting:
    """Optional light settings of :func:`render_rgbd` (PyBullet's TinyRenderer model).

    ``direction``: world-frame vector towards the light (unnormalised is fine); ``color``: RGB
    in [0, 1]; ``distance``: light distance (m, matters for shadows only); ``ambient``,
    ``diffuse``, ``specular``: the Phong coefficients; ``shadow``: cast shadows (≈ +50 % time).
    A field left None keeps PyBullet's default.
    """

    direction: tuple[float, float, float] | None = None
    color: tuple[float, float, float] | None = None
    distance: float | None = None
    ambient: float | None = None
    diffuse: float | None = None
    specular: float | None = None
    shadow: bool | None = None

    def kwargs(self) -> dict:
        """Keyword arguments for ``pybullet.getCameraImage`` (only the fields that are set)."""
        out: dict = {}
        if self.direction is not None:
            out["lightDirection"] = [float(v) for v in self.direction]
        if self.color is not None:
            out["lightColor"] = [float(v) for v in self.color]
        if self.distance is not None:
            out["lightDistance"] = float(self.distance)
        if self.ambient is not None:
            out["lightAmbientCoeff"] = float(self.ambient)
        if self.diffuse is not None:
            out["lightDiffuseCoeff"] = float(self.diffuse)
        if self.specular is not None:
            out["lightSpecularCoeff"] = float(self.specular)
        return out


def render_rgbd(client: int, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics = D435I_COLOR_640x480, *,
                near: float = 0.05, far: float = 3.0, renderer: int = p.ER_TINY_RENDERER,
                shadow: bool = False, lighting: Lighting | None = None) -> RGBD:
    """Render the world of PyBullet ``client`` seen from ``T_world_cam`` (4×4, m, OpenCV axes)
    with ``intrinsics``; clip planes ``near`` / ``far`` (m). ``lighting`` (optional) overrides
    the light; its ``shadow``, when set, overrides ``shadow``. Without it the output is as before."""
    W, H = intrinsics.width, intrinsics.height
    view = view_matrix(T_world_cam)
    proj = projection_matrix(intrinsics, near, far)
    extra = lighting.kwargs() if lighting is not None else {}
    if lighting is not None and lighting.shadow is not None:
        shadow = lighting.shadow
    _, _, rgba, depth_buf, seg = p.getCameraImage(
        W, H, viewMatrix=view.T.reshape(-1).tolist(), projectionMatrix=proj.T.reshape(-1).tolist(),
        renderer=renderer, shadow=int(shadow), physicsClientId=client, **extra)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4)[:, :, :3].copy()
    depth = metric_depth(np.asarray(depth_buf, dtype=np.float64).reshape(H, W), near, far)
    segmentation = np.asarray(seg, dtype=np.int32).reshape(H, W)
    return RGBD(rgb=rgb, depth=depth, segmentation=segmentation)
