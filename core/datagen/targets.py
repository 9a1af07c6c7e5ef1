"""Geometry targets for GDR-Net-style training, **computed by the loader** (nothing extra is
stored): dense object-coordinate (XYZ) maps by back-projecting the stored depth, surface-region
labels from farthest-point-sampled (FPS) model points, and the dynamic zoom-in (DZI) crop.

Why computed, not stored: the XYZ of a visible pixel is R⁻¹(d·K⁻¹[u, v, 1]ᵀ − t), which the
depth PNG (0.1 mm steps), the mask and the pose already determine exactly (GDRNPP's
"XYZ by back-projection"); computing it for a 64×64 ROI costs ≈ 1 ms on a CPU, while storing
float XYZ crops would add ≈ 50 KB per instance.

Frames and units: object frame = the block frame of :mod:`cell.core.blocks.catalog` (= the
BOP model frame, metres here); camera frame OpenCV; pixel centres at (i + ½, j + ½).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from cell.core.blocks.catalog import get_block

N_REGIONS = 64


@lru_cache(maxsize=None)
def fps_points(block_type: str, n: int = N_REGIONS, n_samples: int = 6000) -> np.ndarray:
    """``n`` farthest-point-sampled surface points (n×3, m, object frame) of a block: the
    region centres. Deterministic (area-weighted surface samples from a fixed seed; FPS starts
    at the sample farthest from the centre)."""
    mesh = get_block(block_type).mesh
    tri = mesh.triangles
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(12345)
    idx = rng.choice(len(tri), size=n_samples, p=area / area.sum())
    r1, r2 = rng.uniform(size=(2, n_samples))
    s = np.sqrt(r1)
    pts = (1 - s)[:, None] * tri[idx, 0] + (s * (1 - r2))[:, None] * tri[idx, 1] + (s * r2)[:, None] * tri[idx, 2]
    chosen = [int(np.argmax(np.linalg.norm(pts, axis=1)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(1, n):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(pts - pts[k], axis=1))
    out = pts[chosen].astype(np.float32)
    out.setflags(write=False)
    return out


def extent(block_type: str) -> np.ndarray:
    """Size of the block's bounding box (3, m), the XYZ normalisation of GDR-Net."""
    return np.asarray(get_block(block_type).mesh.extents, dtype=np.float32)


def back_project(depth_m: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray, x0: int = 0, y0: int = 0) -> np.ndarray:
    """Object-frame coordinates (H×W×3, m) of every pixel of ``depth_m`` (a window of the
    image whose top-left pixel is (x0, y0)); pixels without depth get 0."""
    h, w = depth_m.shape
    u = np.arange(x0, x0 + w, dtype=np.float32) + 0.5
    v = np.arange(y0, y0 + h, dtype=np.float32) + 0.5
    uu, vv = np.meshgrid(u, v)
    z = depth_m.astype(np.float32)
    P = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    R = T_cam_obj[:3, :3].astype(np.float32)
    t = T_cam_obj[:3, 3].astype(np.float32)
    X = (P - t) @ R  # row-vector form of Rᵀ(P − t)
    X[z <= 0] = 0.0
    return X


def region_labels(xyz_m: np.ndarray, mask: np.ndarray, block_type: str, n: int = N_REGIONS) -> np.ndarray:
    """Region label per pixel (int64): 1 + index of the nearest FPS point for mask pixels,
    0 elsewhere (background)."""
    lab = np.zeros(mask.shape, np.int64)
    if not mask.any():
        return lab
    c = fps_points(block_type, n)
    p = xyz_m[mask]
    d = ((p[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    lab[mask] = np.argmin(d, axis=1) + 1
    return lab


def dzi(bbox_xywh: list[float] | np.ndarray, rng: np.random.Generator | None, *, pad: float = 1.5,
        scale_ratio: float = 0.25, shift_ratio: float = 0.25, max_size: float | None = None
        ) -> tuple[np.ndarray, float]:
    """GDR-Net's dynamic zoom-in: ROI centre (2, px) and side ``s`` (px) from a box
    [x, y, w, h]; with ``rng`` the centre is shifted by U[−shift, shift]·(w, h) and the side
    scaled by U[1 − scale, 1 + scale] (training), without it the plain padded box (testing)."""
    x, y, w, h = (float(v) for v in bbox_xywh)
    c = np.array([x + w / 2, y + h / 2])
    s = max(w, h)
    if rng is not None:
        c = c + rng.uniform(-shift_ratio, shift_ratio, size=2) * np.array([w, h])
        s = s * rng.uniform(1 - scale_ratio, 1 + scale_ratio)
    s = s * pad
    if max_size is not None:
        s = min(s, max_size)
    return c, max(float(s), 2.0)


def crop_matrix(center: np.ndarray, side: float, out: int) -> np.ndarray:
    """2×3 affine (cv2 pixel-index convention) mapping the square ROI (centre, side px) onto
    an ``out``×``out`` image."""
    r = out / side
    ox = center[0] - side / 2
    oy = center[1] - side / 2
    return np.array([[r, 0, r * (0.5 - ox) - 0.5], [0, r, r * (0.5 - oy) - 0.5]], dtype=np.float64)


def crop(img: np.ndarray, center: np.ndarray, side: float, out: int, *, nearest: bool = False) -> np.ndarray:
    """Crop and resize the square ROI of ``img`` to ``out``×``out`` (zero outside the image)."""
    M = crop_matrix(center, side, out)
    flag = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(img, M, (out, out), flags=flag, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def roi_coord2d(center: np.ndarray, side: float, out: int, width: int, height: int) -> np.ndarray:
    """2×out×out image-absolute pixel-centre coordinates of the ROI pixels, normalised by the
    image width / height (GDR-Net's 2-D coordinate input)."""
    a = (np.arange(out, dtype=np.float32) + 0.5) * side / out
    u = center[0] - side / 2 + a
    v = center[1] - side / 2 + a
    uu, vv = np.meshgrid(u / width, v / height)
    return np.stack([uu, vv]).astype(np.float32)


def roi_xyz(depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray, center: np.ndarray,
            side: float, out: int) -> tuple[np.ndarray, np.ndarray]:
    """XYZ (out×out×3, m, object frame) and visible mask (out×out bool) of an ROI, computed on
    the full-resolution window then cropped with nearest interpolation (as GDR-Net does)."""
    H, W = depth_m.shape
    x0 = int(max(0, np.floor(center[0] - side / 2)))
    y0 = int(max(0, np.floor(center[1] - side / 2)))
    x1 = int(min(W, np.ceil(center[0] + side / 2) + 1))
    y1 = int(min(H, np.ceil(center[1] + side / 2) + 1))
    if x1 <= x0 or y1 <= y0:
        return np.zeros((out, out, 3), np.float32), np.zeros((out, out), bool)
    m = mask[y0:y1, x0:x1]
    X = back_project(depth_m[y0:y1, x0:x1], K, T_cam_obj, x0, y0)
    X[~m] = 0.0
    c = np.array([center[0] - x0, center[1] - y0])
    Xr = crop(X, c, side, out, nearest=True)
    mr = crop(m.astype(np.uint8), c, side, out, nearest=True).astype(bool)
    return Xr, mr
