"""A block's size measured from its depth pixels (:class:`~cell.core.depth.segment.BlockRegion`).

``height``: how far the block's top stands above the table (the 97th percentile of the pixels'
heights, m). ``long`` / ``short``: the sides of the smallest rectangle around the pixels
projected onto the table plane (m) — the footprint, smaller than the block's where part of it is
hidden. ``fill``: the fraction of that rectangle the projected pixels cover (a disc fills π/4 of
its square, a box all of it; less where parts are hidden); ``corners``: how many of the
rectangle's four corner squares hold projected pixels — a box's top face reaches all four where
nothing hides them, a disc none (:func:`_corners`). ``top_gap``: the area of the largest patch of
the top, well inside the footprint, that no pixel reaches (m²): an opening the camera sees
nothing in — a real depth camera gives no depth at the floor of a hole it looks into
obliquely. ``cavity``: the opening seen in the
top (:func:`cavity_kind`): ``"slot"`` — lower pixels inside the footprint running across a side
of slot-block length; ``"hole"`` — lower pixels in a compact patch well inside a footprint of
hole-block size; None — no opening seen, or none that says which. Frames: OpenCV camera, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.depth.plane import plane_basis
from cell.core.depth.segment import BlockRegion


FOOTPRINT_TRIM = 0.02
"""Fraction of the pixels cut off each end of both axes of the footprint rectangle before it is
measured. A real depth camera's stray pixels (flying pixels at the block's edges, noise just
over the table) otherwise widen the rectangle by centimetres: on 196 target and base boxes of
D435i-model renders the named type fitted 46 times untrimmed and 169 times trimmed; on ideal
renders of the same scenes 180 of 200 either way."""


def _trimmed(uv: np.ndarray, *arrays: np.ndarray, q: float = FOOTPRINT_TRIM) -> tuple[np.ndarray, ...]:
    """``uv`` (n×2, m) and the per-point ``arrays`` without the points beyond the ``q`` and
    1 − ``q`` quantiles along either axis of the minimum-area rectangle around ``uv``."""
    import cv2

    n = len(uv)
    k = int(q * n)
    if k < 1:
        return (uv, *arrays)
    (cx, cy), _, ang = cv2.minAreaRect(uv)
    a = np.deg2rad(ang)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]], np.float32)
    xy = (uv - np.array([cx, cy], np.float32)) @ rot  # the rectangle's axes
    keep = np.ones(n, bool)
    for j in (0, 1):
        v = xy[:, j]
        lo, hi = np.partition(v, (k, n - 1 - k))[[k, n - 1 - k]]
        keep &= (v >= lo) & (v <= hi)
    return (uv[keep], *(v[keep] for v in arrays))


@dataclass(frozen=True)
class BlockSize:
    """Measured height above the table, footprint sides (long ≥ short) and fill, metres."""

    height: float
    long: float
    short: float
    fill: float
    pixels: int
    corners: int = 0
    cavity: str | None = None
    top_gap: float = 0.0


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
    uv, h = _trimmed(uv, h)
    rect = cv2.minAreaRect(uv)
    (_, _), (w, l), _ = rect
    long, short = float(max(w, l)), float(min(w, l))
    ij = np.floor((uv - uv.min(0)) / cell).astype(np.int64)
    occupied = np.zeros((int(ij[:, 0].max()) + 1) * (int(ij[:, 1].max()) + 1), bool)
    occupied[ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]] = True
    area = int(occupied.sum()) * cell * cell
    fill = float(min(1.0, area / max(long * short, 1e-9)))
    top = float(np.percentile(h, 97))
    return BlockSize(height=top, long=long, short=short, fill=fill, pixels=int(len(P)),
                     corners=_corners(uv, rect, corner, corner_points), cavity=cavity_kind(uv, h, rect, top),
                     top_gap=top_gap(uv, rect, cell))


CAVITY_INSET = 0.006
"""m: how far inside the footprint rectangle a pixel must project to count as inside the top (the
side faces project onto the rectangle's edges)."""
CAVITY_DROP = 0.008
"""m: how far below the top a pixel inside the top must lie to belong to an opening."""
CAVITY_MIN_PIXELS = 15
"""Pixels an opening needs to be read at all."""


def cavity_kind(uv: np.ndarray, heights: np.ndarray, rect: tuple, top: float) -> str | None:
    """The kind of opening in a block's top, from its pixels dropped onto the table (``uv``, m,
    in the table plane), their ``heights`` (m) and footprint rectangle ``rect`` (OpenCV's
    rotated rect of ``uv``): pixels projecting at least :data:`CAVITY_INSET` inside the rectangle
    and :data:`CAVITY_DROP` below the ``top`` form the opening. ``"slot"``: it spans ≥ 80 % of
    the inner length of a side 32–48 mm long (the slot block's 40 mm slot runs across its 40 mm
    side) and is ≤ 20 mm wide the other way (12 mm slot); ``"hole"``: both footprint sides ≥ 50 mm
    (the hole block is 60 × 60 mm) and the opening ≤ 26 mm each way (a 22 mm hole); else None.
    On renders of 137 hole and 164 slot blocks: 118 / 142 read as their own kind, none as the
    other (the rest None: the opening hidden or the footprint cut)."""
    (cx, cy), (w, l), ang = rect
    a = np.deg2rad(ang)
    d = uv - np.array([cx, cy])
    x = d @ np.array([np.cos(a), np.sin(a)])
    y = d @ np.array([-np.sin(a), np.cos(a)])
    inner = (np.abs(x) < w / 2 - CAVITY_INSET) & (np.abs(y) < l / 2 - CAVITY_INSET)
    cav = inner & (heights < top - CAVITY_DROP)
    if int(cav.sum()) < CAVITY_MIN_PIXELS:
        return None
    ext_x, ext_y = float(np.ptp(x[cav])), float(np.ptp(y[cav]))
    for side, ext, other in ((w, ext_x, ext_y), (l, ext_y, ext_x)):
        if 0.032 <= side <= 0.048 and ext >= 0.8 * (side - 2 * CAVITY_INSET) and other <= 0.020:
            return "slot"
    if min(w, l) >= 0.050 and ext_x <= 0.026 and ext_y <= 0.026:
        return "hole"
    return None


CORNER_LONG_SHARE = 0.7
"""A corner square is ``corner`` of its side, but at least ``corner`` of this share of the
footprint's long side: on a thin footprint (a tongue's 10 mm side) a square of 8 % of the short
side (0.8 mm) is below a real camera's lateral noise. A round block's footprint is about square,
so it is not affected. On D435i-model renders (development split, 600 images) tongues at least
90 % visible measured as no tongue 50 of 294 times before, 18 after; pegs and cylinders, and the
ideal renders, unchanged."""


def _corners(uv: np.ndarray, rect: tuple, frac: float, min_points: int) -> int:
    """Corner squares of the rectangle ``rect`` (OpenCV's rotated rect; ``frac`` of each side, at
    least ``frac`` × :data:`CORNER_LONG_SHARE` × the long side) holding at least ``min_points``
    of the 2-D points ``uv``."""
    (cx, cy), (w, l), ang = rect
    a = np.deg2rad(ang)
    ax = np.array([np.cos(a), np.sin(a)])
    ay = np.array([-np.sin(a), np.cos(a)])
    d = uv - np.array([cx, cy])
    x, y = d @ ax, d @ ay
    hx, hy = w / 2.0, l / 2.0
    floor = CORNER_LONG_SHARE * max(w, l)
    ex, ey = frac * max(w, floor), frac * max(l, floor)
    n = 0
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            inx = (sx * x >= hx - ex) & (sx * x <= hx + 1e-4)
            iny = (sy * y >= hy - ey) & (sy * y <= hy + 1e-4)
            n += int((inx & iny).sum() >= min_points)
    return n


def top_gap(uv: np.ndarray, rect: tuple, cell: float) -> float:
    """The area (m²) of the largest 4-connected patch of ``cell``-sized grid squares at least
    :data:`CAVITY_INSET` inside the footprint rectangle ``rect`` that none of the points ``uv``
    (the block's pixels dropped onto the table, m) falls in; 0 for a footprint too small to
    have an inside."""
    import cv2

    (cx, cy), (w, l), ang = rect
    hx, hy = w / 2.0 - CAVITY_INSET, l / 2.0 - CAVITY_INSET
    if hx <= cell or hy <= cell:
        return 0.0
    a = np.deg2rad(ang)
    d = uv - np.array([cx, cy])
    x = d @ np.array([np.cos(a), np.sin(a)])
    y = d @ np.array([-np.sin(a), np.cos(a)])
    nx, ny = int(np.ceil(2 * hx / cell)), int(np.ceil(2 * hy / cell))
    m = (np.abs(x) < hx) & (np.abs(y) < hy)
    occupied = np.zeros((nx, ny), np.uint8)
    occupied[np.clip(((x[m] + hx) / cell).astype(int), 0, nx - 1),
             np.clip(((y[m] + hy) / cell).astype(int), 0, ny - 1)] = 1
    k, _, stats, _ = cv2.connectedComponentsWithStats(1 - occupied, connectivity=4)
    return float(stats[1:, cv2.CC_STAT_AREA].max()) * cell * cell if k > 1 else 0.0
