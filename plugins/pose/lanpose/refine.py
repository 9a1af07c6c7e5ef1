"""Depth refinement of the direct branch's pose (an RGB-D extension; the paper is RGB only).

The geometric head predicts, for each of the ROI's G×G cells, the visible-mask probability and
the object coordinates X (block frame, metres) of the surface point seen there. With a metric
depth image the same cells back-project to camera-frame points P = z·K⁻¹(u, v, 1). The pairs
(X_i, P_i) are 3-D–3-D correspondences, so the pose follows in closed form:

The network's rotation R is kept and t = median_i(P_i − R'·X_i), where R' is the symmetric
equivalent R·S_k of R whose fit leaves the least median residual (the coordinates X are
predicted in one canonical frame of a symmetric block, the rotation may be any equivalent).
Without the block's symmetries (unknown type) t is the translation of a trimmed Kabsch /
Umeyama fit of (R, t) to the correspondences (iterated, dropping pairs whose residual exceeds
``trim`` × the median residual), or of the translation-only fit when that fit is poorly
conditioned.

Cells without a depth measurement (0) or with a mask probability below ``mask_threshold`` are
ignored; with fewer than ``min_points`` left, or when the fit's median residual exceeds
``max_residual`` (1 cm: the predicted coordinates do not fit the measured surface), the
network's pose is returned unchanged. Frames:
OpenCV camera; lengths in metres. numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.plugins.pose.lanpose.config import XYZ_SCALE


@dataclass(frozen=True)
class Refined:
    """A refined pose: ``R`` 3×3, ``t`` (3,) m (camera frame), the ``mode`` actually applied
    and the number of correspondences ``n`` it used (0 when unchanged); ``residual`` the
    median 3-D residual (m) of the fit."""

    R: np.ndarray
    t: np.ndarray
    mode: str
    n: int
    residual: float


def correspondences(mask_prob: np.ndarray, xyz_norm: np.ndarray, roi: np.ndarray, K: np.ndarray, depth: np.ndarray,
                    mask_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(X n×3 object coordinates m, P n×3 camera points m) of the ROI cells that are predicted
    visible and have depth. ``mask_prob`` G×G, ``xyz_norm`` 3×G×G (x̃ = x/0.1 m + 0.5),
    ``roi`` (c_x, c_y, s, …) px, ``K`` 3×3 px, ``depth`` H×W metres (0 = none)."""
    G = mask_prob.shape[-1]
    H, W = depth.shape
    g = (np.arange(G) + 0.5) / G - 0.5
    u = np.floor(roi[0] + roi[2] * g).astype(int)
    v = np.floor(roi[1] + roi[2] * g).astype(int)
    uu, vv = np.meshgrid(u, v)
    inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
    uc, vc = np.clip(uu, 0, W - 1), np.clip(vv, 0, H - 1)
    z = depth[vc, uc]
    keep = inside & (z > 0) & (mask_prob > mask_threshold)
    z = z[keep].astype(np.float64)
    x = (uc[keep] + 0.5 - K[0, 2]) * z / K[0, 0]
    y = (vc[keep] + 0.5 - K[1, 2]) * z / K[1, 1]
    P = np.stack([x, y, z], -1)
    X = (np.moveaxis(xyz_norm, 0, -1)[keep].astype(np.float64) - 0.5) * XYZ_SCALE
    return X, P


def kabsch(X: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rigid (R, t) with P ≈ R·X + t; also the ratio of the two smallest singular
    values of the centred cross-covariance (small → rotation poorly determined)."""
    mx, mp = X.mean(0), P.mean(0)
    Hm = (X - mx).T @ (P - mp)
    U, S, Vt = np.linalg.svd(Hm)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d])
    R = Vt.T @ D @ U.T
    cond = float(S[2] / S[0]) if S[0] > 0 else 0.0
    return R, mp - R @ mx, cond


def refine_pose(R: np.ndarray, t: np.ndarray, mask_prob: np.ndarray, xyz_norm: np.ndarray, roi: np.ndarray,
                K: np.ndarray, depth: np.ndarray, *, mask_threshold: float = 0.5,
                min_points: int = 12, trim: float = 2.5, iterations: int = 3, min_cond: float = 0.02,
                symmetries: np.ndarray | None = None, max_residual: float = 0.01) -> Refined:
    """Refine the network's pose (R 3×3, t (3,) m) with depth; see the module docstring.
    ``symmetries``: the block's K×4×4 symmetry transforms (identity first; None → none)."""
    r = _refine(R, t, mask_prob, xyz_norm, roi, K, depth, mask_threshold=mask_threshold, min_points=min_points,
                trim=trim, iterations=iterations, min_cond=min_cond, symmetries=symmetries)
    if r.mode != "none" and not r.residual <= max_residual:
        return Refined(np.asarray(R, np.float64), np.asarray(t, np.float64), "none", r.n, r.residual)
    return r


def _refine(R: np.ndarray, t: np.ndarray, mask_prob: np.ndarray, xyz_norm: np.ndarray, roi: np.ndarray,
            K: np.ndarray, depth: np.ndarray, *, mask_threshold: float, min_points: int, trim: float,
            iterations: int, min_cond: float, symmetries: np.ndarray | None) -> Refined:
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64)
    X, P = correspondences(mask_prob, xyz_norm, roi, K, depth, mask_threshold)
    if len(X) < min_points:
        return Refined(R, t, "none", 0, float("nan"))
    if symmetries is None:  # the Kabsch fit is only needed here
        Rk, tk, ok = _trimmed_kabsch(X, P, min_points, trim, iterations, min_cond)
        if ok:
            r = np.linalg.norm(P - X @ Rk.T - tk, axis=1)
            # unknown block type: the rotation may be another symmetric equivalent, so take the fit's translation
            return Refined(R, tk, "translation", len(X), float(np.median(r)))
    if symmetries is None or len(symmetries) < 2:
        d = P - X @ R.T
        t_tr = np.median(d, axis=0)
        return Refined(R, t_tr, "translation", len(X), float(np.median(np.linalg.norm(d - t_tr, axis=1))))
    # every symmetric equivalent R·S_k: the one whose translation fit leaves the least residual
    cand = R[None] @ np.asarray(symmetries, dtype=np.float64)[:, :3, :3]  # K×3×3
    d = P[None] - np.einsum("nj,kij->kni", X, cand)  # K×n×3
    t_k = np.median(d, axis=1)  # K×3
    res = np.median(np.linalg.norm(d - t_k[:, None], axis=2), axis=1)  # K
    k = int(np.argmin(res))
    return Refined(cand[k], t_k[k], "translation", len(X), float(res[k]))


def _trimmed_kabsch(X: np.ndarray, P: np.ndarray, min_points: int, trim: float, iterations: int, min_cond: float
                    ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Kabsch on all pairs, then ``iterations`` refits without the pairs whose residual exceeds
    ``trim`` × the median; ``ok`` is False when the fit is poorly conditioned."""
    keep = np.ones(len(X), bool)
    Rk, tk, ok = np.eye(3), np.zeros(3), False
    for _ in range(iterations + 1):
        if keep.sum() < min_points:
            break
        Rn, tn, cond = kabsch(X[keep], P[keep])
        if cond < min_cond:  # a flat or linear patch: the rotation is not observable
            break
        Rk, tk, ok = Rn, tn, True
        r = np.linalg.norm(P - X @ Rk.T - tk, axis=1)
        keep = r <= trim * max(float(np.median(r[keep])), 1e-4)
    return Rk, tk, ok
