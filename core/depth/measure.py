"""A block's size measured from its depth pixels (:class:`~cell.core.depth.segment.BlockRegion`).

``height``: how far the block's top stands above the table (the 97th percentile of the pixels'
heights, m). ``long`` / ``short``: the sides of the smallest rectangle around the pixels
projected onto the table plane (m) — the footprint, smaller than the block's where part of it is
hidden. ``fill``: the fraction of that rectangle the projected pixels cover (a disc fills π/4 of
its square, a box all of it; less where parts are hidden); ``corners``: how many of the
rectangle's four corner squares (``corner`` of each side) hold projected pixels — a box's top
face reaches all four where nothing hides them, a disc none. Frames: OpenCV camera, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.depth.plane import plane_basis
from cell.core.depth.segment import BlockRegion


@dataclass(frozen=True)
class BlockSize:
    """Measured height above the table, footprint sides (long ≥ short) and fill, metres."""

    height: float
    long: float
    short: float
    fill: float
    pixels: int
    corners: int = 0


def measure_region(region: BlockRegion, cell: float = 0.002, corner: float = 0.08, corner_points: int = 3
                   ) -> BlockSize | None:
    """The size of the block ``region`` holds, or None with fewer than 20 pixels. ``cell``: the
    grid (m) the footprint's fill is counted on."""
    import cv2

    P, h = region.points, region.heights
    if len(P) < 20:
        return None
    n = region.plane.n
    e1, e2 = plane_basis(n)
    F = P - np.outer(h, n)  # each point dropped onto the table along the normal
    uv = np.stack([F @ e1, F @ e2], axis=1).astype(np.float32)
    rect = cv2.minAreaRect(uv)
    (_, _), (w, l), _ = rect
    long, short = float(max(w, l)), float(min(w, l))
    ij = np.floor((uv - uv.min(0)) / cell).astype(np.int64)
    occupied = np.zeros((int(ij[:, 0].max()) + 1) * (int(ij[:, 1].max()) + 1), bool)
    occupied[ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]] = True
    area = int(occupied.sum()) * cell * cell
    fill = float(min(1.0, area / max(long * short, 1e-9)))
    return BlockSize(height=float(np.percentile(h, 97)), long=long, short=short, fill=fill, pixels=int(len(P)),
                     corners=_corners(uv, rect, corner, corner_points))


def _corners(uv: np.ndarray, rect: tuple, frac: float, min_points: int) -> int:
    """Corner squares (``frac`` of each side) of the rectangle ``rect`` (OpenCV's rotated rect)
    holding at least ``min_points`` of the 2-D points ``uv``."""
    (cx, cy), (w, l), ang = rect
    a = np.deg2rad(ang)
    ax = np.array([np.cos(a), np.sin(a)])
    ay = np.array([-np.sin(a), np.cos(a)])
    d = uv - np.array([cx, cy])
    x, y = d @ ax, d @ ay
    hx, hy = w / 2.0, l / 2.0
    n = 0
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            inx = (sx * x >= hx * (1 - 2 * frac)) & (sx * x <= hx + 1e-4)
            iny = (sy * y >= hy * (1 - 2 * frac)) & (sy * y <= hy + 1e-4)
            n += int((inx & iny).sum() >= min_points)
    return n
