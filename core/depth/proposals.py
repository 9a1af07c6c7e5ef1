"""Boxes of whatever stands out of the table, from depth alone (RGB-D).

A detector can miss a block outright: then no check on its candidates can find the block a
phrase names. Depth does not miss it: the table is the dominant plane of an eye-in-hand view, and
a block is a connected region of pixels standing above it. :func:`block_proposals` fits that
plane over the whole image (:func:`~cell.core.depth.plane.fit_plane` on a grid of pixels), keeps
the pixels more than ``min_height`` above it, links 4-neighbours whose depths do not jump (as
:mod:`cell.core.depth.segment` does), and returns the bounding box of every region of at least
``min_pixels`` pixels whose top stands ``min_top`` above the table. Touching blocks of one height
come out as one region (one box): a proposal says *something is here*, the checks that read it
(:class:`~cell.core.depth.segment.BlockRegion` sizes, colours) say what.

Work is done on the depth image subsampled by ``stride`` (boxes are given in full-resolution
pixels, xyxy, exclusive right/bottom edges). Frames: OpenCV camera; lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.depth.plane import Plane, fit_plane


@dataclass(frozen=True)
class ProposalConfig:
    """Thresholds of :func:`block_proposals` (m, px of the full-resolution image, fractions)."""

    stride: int = 2
    plane_grid: int = 8
    plane_threshold: float = 0.003
    plane_iterations: int = 120
    min_height: float = 0.004
    min_top: float = 0.008
    min_pixels: int = 120
    jump: float = 0.004
    jump_rel: float = 0.01


def table_plane(depth: np.ndarray, K: np.ndarray, config: ProposalConfig | None = None) -> Plane | None:
    """The dominant plane of the whole depth image (the table, in an eye-in-hand view), or None
    when no plane holds enough of the pixels. Camera frame, m."""
    cfg = config or ProposalConfig()
    depth = np.asarray(depth, np.float64)
    g = max(int(cfg.plane_grid), 1)
    vv, uu = np.mgrid[0:depth.shape[0]:g, 0:depth.shape[1]:g]
    z = depth[vv, uu]
    keep = np.isfinite(z) & (z > 0.05)
    u, v, z = uu[keep] + 0.5, vv[keep] + 0.5, z[keep]
    P = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return fit_plane(P, threshold=cfg.plane_threshold, iterations=cfg.plane_iterations)


def block_proposals(depth: np.ndarray, K: np.ndarray, config: ProposalConfig | None = None,
                    plane: Plane | None = None) -> list[np.ndarray]:
    """Boxes (xyxy px, float64) of the regions standing out of the table, largest first; empty
    without a table plane. ``depth`` H×W m (0 or non-finite: no measurement), ``K`` 3×3."""
    from cell.core.depth.segment import _components

    cfg = config or ProposalConfig()
    depth = np.asarray(depth, np.float64)
    K = np.asarray(K, np.float64)
    if depth.ndim != 2 or K.shape != (3, 3):
        raise ValueError(f"block_proposals needs an H×W depth image and a 3×3 K, got {depth.shape} and {K.shape}")
    if plane is None:
        plane = table_plane(depth, K, cfg)
    if plane is None:
        return []
    s = max(int(cfg.stride), 1)
    z = depth[::s, ::s]
    vv, uu = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    u, v = uu * s + 0.5 * s, vv * s + 0.5 * s
    has = np.isfinite(z) & (z > 0.05)
    zz = np.where(has, z, 0.0)
    P = np.stack([(u - K[0, 2]) / K[0, 0] * zz, (v - K[1, 2]) / K[1, 1] * zz, zz], axis=-1)
    height = P @ plane.n - plane.d
    above = has & (height > cfg.min_height)
    if not above.any():
        return []
    n, labels = _components(above, zz, cfg.jump + cfg.jump_rel * zz)
    lab = labels[above]
    counts = np.bincount(lab, minlength=n)
    top = np.full(n, -np.inf)
    np.maximum.at(top, lab, height[above])
    need = cfg.min_pixels / (s * s)
    boxes: list[tuple[int, np.ndarray]] = []
    ys, xs = np.nonzero(above)
    for k in np.nonzero((counts >= need) & (top >= cfg.min_top))[0]:
        sel = lab == k
        x, y = xs[sel], ys[sel]
        box = np.array([x.min() * s, y.min() * s, (x.max() + 1) * s, (y.max() + 1) * s], np.float64)
        box[[0, 2]] = np.clip(box[[0, 2]], 0, depth.shape[1])
        box[[1, 3]] = np.clip(box[[1, 3]], 0, depth.shape[0])
        boxes.append((int(counts[k]), box))
    boxes.sort(key=lambda t: -t[0])
    return [b for _, b in boxes]
