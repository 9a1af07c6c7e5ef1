"""Scale-invariant translation (SITE, GDR-Net / CDPN) of an object seen in an ROI.

ROI: centre (c_x, c_y) px, side s px (square), box size (w, h) px; zoom ratio r = res / s where
res is the network's input side. Targets: δx = (o_x − c_x)/w, δy = (o_y − c_y)/h with o the
projection of the object centre, δz = t_z / r · f_ref / f (metres · px / px), with f the focal
length of the image's intrinsics (√(f_x·f_y), px) and f_ref = :data:`FOCAL_REF`. Recovery inverts
these with the intrinsics K (3×3, px).

The focal term is not in GDR-Net, whose datasets each have one camera: an object's apparent size
is proportional to f / t_z, so without it the same scene seen at half the resolution (half the
focal length in pixels) would be estimated twice as far away.
"""

from __future__ import annotations

import numpy as np
import torch

FOCAL_REF = 610.0
"""px: the focal length δz is normalised to (the datagen camera's, a D435i colour stream at
640 × 480, which the shipped weights were trained on; for such images the factor is 1)."""


def site_targets(t: np.ndarray, K: np.ndarray, roi: np.ndarray, res: int) -> np.ndarray:
    """(δx, δy, δz) for translation ``t`` (3,) m in the camera frame. ``roi`` = (c_x, c_y, s, w, h) px."""
    cx, cy, s, w, h = (float(v) for v in roi)
    o = K @ t
    ox, oy = o[0] / o[2], o[1] / o[2]
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    return np.array([(ox - cx) / w, (oy - cy) / h, t[2] * s / res * FOCAL_REF / f], dtype=np.float32)


def site_to_translation(delta: torch.Tensor, K: torch.Tensor, roi: torch.Tensor, res: int) -> torch.Tensor:
    """B×3 (δx, δy, δz) + B×3×3 K + B×5 ROIs (c_x, c_y, s, w, h) → B×3 translations (m, camera)."""
    cx, cy, s, w, h = roi.unbind(-1)
    ox = delta[:, 0] * w + cx
    oy = delta[:, 1] * h + cy
    tz = delta[:, 2] * res / s * torch.sqrt(K[:, 0, 0] * K[:, 1, 1]) / FOCAL_REF
    tx = (ox - K[:, 0, 2]) * tz / K[:, 0, 0]
    ty = (oy - K[:, 1, 2]) * tz / K[:, 1, 1]
    return torch.stack([tx, ty, tz], dim=-1)


def roi_from_box(box_xyxy: np.ndarray, pad_scale: float = 1.5, scale: float = 1.0,
                 shift: tuple[float, float] = (0.0, 0.0), max_side: float | None = None) -> np.ndarray:
    """ROI (c_x, c_y, s, w, h) px of a box (x1, y1, x2, y2) px: centre = box centre + shift·(w, h),
    side = max(w, h)·pad_scale·scale (clipped to ``max_side``)."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = x2 - x1, y2 - y1
    cx = 0.5 * (x1 + x2) + shift[0] * w
    cy = 0.5 * (y1 + y2) + shift[1] * h
    s = max(w, h) * pad_scale * scale
    if max_side is not None:
        s = min(s, max_side)
    return np.array([cx, cy, s, w, h], dtype=np.float64)


def roi_affine(roi: np.ndarray, out: int) -> np.ndarray:
    """2×3 affine map from image px to ROI px (out × out) — for ``cv2.warpAffine``."""
    cx, cy, s = float(roi[0]), float(roi[1]), float(roi[2])
    a = out / s
    return np.array([[a, 0.0, out / 2 - a * cx], [0.0, a, out / 2 - a * cy]], dtype=np.float64)


def site_targets_torch(t: torch.Tensor, K: torch.Tensor, roi: torch.Tensor, res: int) -> torch.Tensor:
    """Batched :func:`site_targets`: B×3 t (m), B×3×3 K, B×5 ROIs → B×3 (δx, δy, δz)."""
    o = (K @ t[:, :, None])[:, :, 0]
    ox, oy = o[:, 0] / o[:, 2], o[:, 1] / o[:, 2]
    cx, cy, s, w, h = roi.unbind(-1)
    f = torch.sqrt(K[:, 0, 0] * K[:, 1, 1])
    return torch.stack([(ox - cx) / w, (oy - cy) / h, t[:, 2] * s / res * FOCAL_REF / f], -1)
