"""A block's size measured from its depth pixels (:class:`~cell.core.depth.segment.BlockRegion`).

``height``: how far the block's top stands above the table (the 97th percentile of the pixels'
heights, m). ``long`` / ``short``: the sides of the smallest rectangle around the pixels
projected onto the table plane (m) — the footprint, smaller than the block's where part of it is
hidden. ``fill``: the fraction of that rectangle the projected pixels cover (a disc fills π/4 of
its square, a box all of it; less where parts are hidden). Frames: OpenCV camera, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.depth.segment import BlockRegion


@dataclass(frozen=True)
class BlockSize:
    """Measured height above the table, footprint sides (long ≥ short) and fill, metres."""

    height: float
    long: float
    short: float
    fill: float
    pixels: int


def measure_region(region: BlockRegion, cell: float = 0.002) -> BlockSize | None:
    """The size of the block ``region`` holds, or None with fewer than 20 pixels. ``cell``: the
    grid (m) the footprint's fill is counted on."""
    import cv2

    P, h = region.points, region.heights
    if len(P) < 20:
        return None
    n = region.plane.n
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    F = P - np.outer(h, n)  # each point dropped onto the table along the normal
    uv = np.stack([F @ e1, F @ e2], axis=1).astype(np.float32)
    (_, _), (w, l), _ = cv2.minAreaRect(uv)
    long, short = float(max(w, l)), float(min(w, l))
    cells = np.unique(np.floor((uv - uv.min(0)) / cell).astype(np.int64), axis=0)
    area = len(cells) * cell * cell
    fill = float(min(1.0, area / max(long * short, 1e-9)))
    return BlockSize(height=float(np.percentile(h, 97)), long=long, short=short, fill=fill, pixels=int(len(P)))
