"""Metric shape measurement from depth: the support plane, a blob's height above it and the
size of its top face (metres). Types are told apart by these numbers."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.data import CameraIntrinsics


@dataclass(frozen=True)
class Plane:
    """A plane in the camera frame: unit ``normal`` towards the camera and a ``point`` (m)."""

    normal: np.ndarray
    point: np.ndarray


def backproject(depth: np.ndarray, K: CameraIntrinsics, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Camera-frame points (N×3, m) of pixels (us, vs) with their metric depth."""
    z = depth[vs, us].astype(np.float64)
    return np.stack([(us + 0.5 - K.cx) / K.fx * z, (vs + 0.5 - K.cy) / K.fy * z, z], axis=1)


def fit_plane(points: np.ndarray, rng: np.random.Generator, *, iters: int = 60, tol: float = 0.003) -> Plane:
    """RANSAC plane through ``points`` (N×3, m), refined by least squares on the inliers."""
    best, best_in = None, -1
    n = len(points)
    for _ in range(iters):
        a, b, c = points[rng.choice(n, 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        if np.linalg.norm(nrm) < 1e-9:
            continue
        nrm = nrm / np.linalg.norm(nrm)
        inl = np.abs((points - a) @ nrm) < tol
        if inl.sum() > best_in:
            best, best_in = inl, int(inl.sum())
    P = points[best]
    c = P.mean(axis=0)
    nrm = np.linalg.eigh((P - c).T @ (P - c))[1][:, 0]  # smallest-variance direction
    if nrm @ -c < 0:  # towards the camera
        nrm = -nrm
    return Plane(nrm, c)


@dataclass(frozen=True)
class Measure:
    """``height`` above the plane, top-face ``length`` ≥ ``width`` (m), top-face
    ``rectangularity`` (hull area / min-area rectangle area) and ``recess`` (fraction of the
    top footprint that is clearly lower: a hole or slot)."""

    height: float
    length: float
    width: float
    rectangularity: float
    recess: float


def measure(points: np.ndarray, plane: Plane) -> Measure | None:
    """Measure a blob from its camera-frame points (N×3, m)."""
    if len(points) < 20:
        return None
    h = (points - plane.point) @ plane.normal
    H = float(np.percentile(h, 92))
    top = points[h > H - 0.004]
    if len(top) < 8:
        return None
    e1 = np.cross(plane.normal, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(plane.normal, e1)
    uv = np.stack([top @ e1, top @ e2], axis=1).astype(np.float32) * 1000.0  # mm
    (_, _), (a, b), _ = cv2.minAreaRect(uv)
    hull = cv2.convexHull(uv)
    rect = max(a * b, 1e-6)
    rectangularity = float(cv2.contourArea(hull) / rect)
    all_uv = np.stack([points @ e1, points @ e2], axis=1).astype(np.float32) * 1000.0
    lo = np.floor(all_uv.min(axis=0)) - 3
    size = (np.ceil(all_uv.max(axis=0) - lo) + 4).astype(int)
    canvas = np.zeros((size[1], size[0]), np.uint8)  # 1 mm raster of the top face's hull
    cv2.fillConvexPoly(canvas, np.round(hull.reshape(-1, 2) - lo).astype(np.int32), 1)
    canvas = cv2.erode(canvas, np.ones((5, 5), np.uint8))  # 2 mm inside the rim
    ij = np.clip(np.round(all_uv - lo).astype(int), 0, size - 1)
    inside = canvas[ij[:, 1], ij[:, 0]] > 0
    low = inside & (h < H - 0.010)
    recess = float(low.sum() / max(inside.sum(), 1))
    return Measure(H, max(a, b) / 1000.0, min(a, b) / 1000.0, rectangularity, recess)


def classify(m: Measure | None) -> str | None:
    """Block type from metric measurements (sizes of the seven types in docs/simulation.md)."""
    if m is None:
        return None
    if m.height > 0.045 and m.width < 0.03:
        return "peg" if m.length < 0.03 else "tongue"
    if m.height < 0.028:
        return "bar"
    if m.recess > 0.04 or m.length > 0.052:
        return "hole_block" if m.width > 0.05 else "slot_block"
    return "cylinder" if m.rectangularity < 0.86 else "cube"
