"""Fit a known block to its depth pixels while it rests on the table (RGB-D; not in the paper).

A block resting upright on the table has three free coordinates left: where it stands on the
plane and its yaw about the plane's normal. Starting from an estimated pose ``T_cam_block``,
an iterative closest point fit moves it within those three: each measured point (camera frame)
is paired with the nearest point of the block's surface (area-uniform samples of the catalogue
mesh, ``sample_spacing`` apart on average whatever the block's size, with their face normals;
a sparser sampling would add its own spacing to every distance, and more for a large block than
for a small one), pairs farther than ``trim`` × the median distance (but never closer than ``min_trim``, which
keeps the pairs of a start a few millimetres off; and than ``max_pair``) are dropped, and a Gauss-Newton step solves for the small rotation about the
normal and the move along the plane that minimise the point-to-plane distances of the pairs
(fast on the side faces, which fix the block in the plane) plus ``point_weight`` × their
point-to-point distances (which hold the directions no visible face constrains). The fit is
kept when the final median distance is at most ``max_residual`` and at least ``min_inliers`` of
the points are paired, else None (another object's pixels, a wrong type, a bad start).
Frames: OpenCV camera; metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from cell.core.depth.plane import Plane, plane_basis


@dataclass(frozen=True)
class PlanarFitConfig:
    """Settings of :func:`fit_on_plane` (m, counts, fractions)."""

    iterations: int = 15
    sample_spacing: float = 0.0007
    trim: float = 4.0
    min_trim: float = 0.003
    point_weight: float = 0.1
    max_pair: float = 0.008
    max_residual: float = 0.0015
    min_inliers: float = 0.6
    min_points: int = 40
    max_points: int = 600
    max_shift: float = 0.02
    max_turn_deg: float = 20.0


@dataclass(frozen=True)
class PlanarFit:
    """The fitted pose ``T_cam_block`` (4×4), the final median pair distance (m), the fraction of
    points paired, and the move from the start (m, rad)."""

    T_cam_block: np.ndarray
    residual: float
    inliers: float
    shift: float
    turn: float


@lru_cache(maxsize=16)
def surface_samples(block_type: str, n: int = 3000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points spread uniformly over the catalogue mesh of ``block_type`` and their outward
    unit normals (block frame, m; :meth:`cell.core.blocks.mesh.Mesh.sample_surface`)."""
    from cell.core.blocks.catalog import get_block

    pts, normals = get_block(block_type).mesh.sample_surface(n, seed)
    pts.setflags(write=False)
    normals.setflags(write=False)
    return pts, normals


def samples_for(block_type: str, spacing: float) -> int:
    """How many surface samples put them ``spacing`` m apart on average over the block's mesh."""
    from cell.core.blocks.catalog import get_block

    return max(500, int(np.ceil(float(get_block(block_type).mesh.face_areas.sum()) / spacing ** 2)))


@lru_cache(maxsize=16)
def _surface_tree(block_type: str, spacing: float) -> tuple[np.ndarray, np.ndarray, Any]:
    """(samples, normals, their KD-tree) of ``block_type`` at ``spacing`` (cached)."""
    from scipy.spatial import cKDTree

    model, normals = surface_samples(block_type, samples_for(block_type, spacing))
    return model, normals, cKDTree(model)


def _about(n: np.ndarray, theta: float) -> np.ndarray:
    """Rotation by ``theta`` rad about the unit axis ``n``."""
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def fit_on_plane(points: np.ndarray, T_cam_block: np.ndarray, block_type: str, plane: Plane,
                 config: PlanarFitConfig | None = None) -> PlanarFit | None:
    """The pose of ``block_type`` best fitting ``points`` (N×3 m, camera frame; the block's
    measured surface) reached from ``T_cam_block`` by a rotation about ``plane``'s normal and a
    move along the plane; None when the fit is not trusted (see the module docstring)."""
    cfg = config or PlanarFitConfig()
    P = np.asarray(points, float)
    if len(P) < cfg.min_points:
        return None
    if len(P) > cfg.max_points:
        P = P[np.linspace(0, len(P) - 1, cfg.max_points).astype(int)]
    model, normals, tree = _surface_tree(block_type, float(cfg.sample_spacing))
    n = np.asarray(plane.n, float)
    e1, e2 = plane_basis(n)
    R0, t0 = np.asarray(T_cam_block, float)[:3, :3], np.asarray(T_cam_block, float)[:3, 3]
    R, t = R0.copy(), t0.copy()
    w = np.sqrt(cfg.point_weight)
    for _ in range(cfg.iterations):
        Q = (P - t) @ R  # measured points in the block frame
        dist, j = tree.query(Q)
        med = float(np.median(dist))
        keep = (dist <= max(cfg.trim * med, cfg.min_trim)) & (dist <= cfg.max_pair)
        if keep.sum() < cfg.min_points:
            return None
        A = model[j[keep]] @ R.T + t  # their model partners, camera frame
        N = normals[j[keep]] @ R.T
        B = P[keep]
        c = A.mean(0)
        dA = np.cross(n, A - c)  # d/dθ of a partner under a turn about the normal through c
        # unknowns (θ, g1, g2): G(A) ≈ A + θ·n×(A − c) + g1·e1 + g2·e2
        J_pl = np.stack([np.einsum("ij,ij->i", N, dA), N @ e1, N @ e2], axis=1)
        r_pl = np.einsum("ij,ij->i", N, B - A)
        J_pt = np.concatenate([np.stack([dA[:, k], np.full(len(A), e1[k]), np.full(len(A), e2[k])], axis=1)
                               for k in range(3)])
        r_pt = np.concatenate([(B - A)[:, k] for k in range(3)])
        J = np.concatenate([J_pl, w * J_pt])
        r = np.concatenate([r_pl, w * r_pt])
        x = np.linalg.lstsq(J, r, rcond=None)[0]
        theta, g = float(x[0]), x[1] * e1 + x[2] * e2
        Rg = _about(n, theta)
        R, t = Rg @ R, Rg @ (t - c) + c + g
        if abs(theta) < 1e-5 and np.linalg.norm(g) < 1e-6:
            break
    Q = (P - t) @ R
    dist, _ = tree.query(Q)
    med = float(np.median(dist))
    inl = float(np.mean(dist <= max(cfg.trim * med, cfg.min_trim)))
    shift = float(np.linalg.norm(t - t0))
    turn = float(np.arccos(np.clip((np.trace(R0.T @ R) - 1) / 2, -1.0, 1.0)))
    if med > cfg.max_residual or inl < cfg.min_inliers or shift > cfg.max_shift \
            or turn > np.deg2rad(cfg.max_turn_deg):
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return PlanarFit(T_cam_block=T, residual=med, inliers=inl, shift=shift, turn=turn)
