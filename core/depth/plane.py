"""The table plane under a block, from depth (RGB-D): RANSAC over the depth pixels around a box
with a least-squares refit of the inliers. Used by the pose stage (support-plane refinement) and
the grounding stage (box refinement). Frames: OpenCV camera; lengths in metres. numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """``n·x = d`` (camera frame): unit normal ``n`` toward the camera, offset ``d`` m;
    ``inliers`` the number of depth points within the RANSAC threshold."""

    n: np.ndarray
    d: float
    inliers: int


def ring_points(depth: np.ndarray, K: np.ndarray, box: np.ndarray, margin: float = 1.0, max_points: int = 3000
                ) -> np.ndarray:
    """Camera-frame points (N×3 m) of the depth pixels in the ring around ``box`` (xyxy px),
    ``margin`` × the box's size wide each side, the box excluded; subsampled to ≤ ``max_points``."""
    H, W = depth.shape
    x1, y1, x2, y2 = (float(v) for v in box)
    mw, mh = margin * (x2 - x1), margin * (y2 - y1)
    X1, Y1 = int(max(0, np.floor(x1 - mw))), int(max(0, np.floor(y1 - mh)))
    X2, Y2 = int(min(W, np.ceil(x2 + mw))), int(min(H, np.ceil(y2 + mh)))
    if X2 <= X1 or Y2 <= Y1:
        return np.zeros((0, 3))
    vv, uu = np.mgrid[Y1:Y2, X1:X2]
    z = depth[Y1:Y2, X1:X2]
    keep = (z > 0.05) & np.isfinite(z) & ~((uu >= x1) & (uu < x2) & (vv >= y1) & (vv < y2))
    u, v, z = uu[keep] + 0.5, vv[keep] + 0.5, z[keep].astype(np.float64)
    if len(z) > max_points:
        idx = np.linspace(0, len(z) - 1, max_points).astype(int)
        u, v, z = u[idx], v[idx], z[idx]
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)


def fit_plane(P: np.ndarray, threshold: float = 0.002, iterations: int = 150, min_inliers: int = 150,
              min_ratio: float = 0.3, seed: int = 0) -> Plane | None:
    """RANSAC plane through ``P`` (N×3 m) with a least-squares refit of the inliers; None when
    fewer than ``min_inliers`` or ``min_ratio`` of the points agree. Deterministic (``seed``)."""
    N = len(P)
    if N < max(3, min_inliers):
        return None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, N, size=(iterations, 3))  # a repeated index is a degenerate sample, skipped below
    A, B, C = P[idx[:, 0]], P[idx[:, 1]], P[idx[:, 2]]
    n = np.cross(B - A, C - A)  # all hypotheses at once (iterations×3)
    nn = np.linalg.norm(n, axis=1)
    ok = nn >= 1e-9
    n = n / np.where(ok, nn, 1.0)[:, None]
    counts = np.zeros(iterations, np.int64)
    for j in range(0, iterations, 50):  # bounded memory: 50 hypotheses × N points at a time
        sl = slice(j, j + 50)
        counts[sl] = (np.abs(P @ n[sl].T - np.einsum("ij,ij->i", n[sl], A[sl])) < threshold).sum(0)
    counts[~ok] = -1
    h = int(np.argmax(counts))  # the first best hypothesis, as a sequential RANSAC would keep
    best_n = int(counts[h])
    best = (np.abs(P @ n[h] - n[h] @ A[h]) < threshold) if best_n > 0 else None
    if best is None or best_n < min_inliers or best_n < min_ratio * N:
        return None
    Q = P[best]
    c = Q.mean(0)
    n = np.linalg.svd(Q - c, full_matrices=False)[2][2]
    if n @ c > 0:  # toward the camera (the camera is at the origin, in front of the plane)
        n = -n
    inl = np.abs(P @ n - n @ c) < threshold
    return Plane(n=n, d=float(n @ c), inliers=int(inl.sum()))


def fit_planes(P: np.ndarray, threshold: float = 0.002, iterations: int = 150, min_inliers: int = 150,
               min_ratio: float = 0.3, second_ratio: float = 0.25, seed: int = 0) -> list[Plane]:
    """The planes ``P`` (N×3 m) holds: :func:`fit_plane`'s, and a second one through the points
    it leaves (beyond ``threshold``) when they are at least ``second_ratio`` of ``P`` and agree
    on a plane (``min_inliers``, ``second_ratio`` of ``P``). A ring around a block near the table's
    edge can hold two surfaces (the table and the floor or a fixture beyond it), and the one the
    ring shows most need not be the one the block stands on. Empty when no plane is found."""
    first = fit_plane(P, threshold=threshold, iterations=iterations, min_inliers=min_inliers,
                      min_ratio=min_ratio, seed=seed)
    if first is None:
        return []
    rest = P[np.abs(P @ first.n - first.d) >= threshold]
    if len(rest) < max(min_inliers, second_ratio * len(P)):
        return [first]
    second = fit_plane(rest, threshold=threshold, iterations=iterations, min_inliers=min_inliers,
                       min_ratio=second_ratio * len(P) / len(rest), seed=seed + 1)
    if second is None or abs(float(second.n @ first.n)) > 0.999 and abs(second.d - first.d) < 2 * threshold:
        return [first]
    return [first, second]


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(e1, e2)`` spanning the plane with unit normal ``n``, with
    ``e1 × e2 = n`` (a turn by θ in (e1, e2) coordinates is a turn by θ about ``n``)."""
    n = np.asarray(n, float)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)
