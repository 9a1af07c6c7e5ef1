"""Tighten a detector's box around the block it covers, from depth (RGB-D).

A block stands out of the table it rests on, and its outline is a depth jump wherever it stands
in front of something else. Around a box (xyxy px) the table plane is fitted
(:func:`~cell.core.depth.plane.fit_plane` on a ring ``ring_margin`` × the box's size wide: wide
enough that the table outweighs the top face of a block the box covers only in part). Where a
second surface fills a quarter of the ring (:func:`~cell.core.depth.plane.fit_planes`: the floor
beyond a tilted table's low edge, a fixture), the block is looked for on each surface, the
pixels of the other one left out when it meets this one at an angle (``cross_angle_deg``; a
block's top face is parallel to its table), and the one found on the second surface is taken
when its box fits the given one better by IoU ``plane_switch_iou``, or as well while more of the
pixels around it lie on that surface (``plane_switch_support``: it stands on it). The
pixels of a search window (the box grown by
``pad`` of its size each side) that lie more than ``min_height`` above the plane are linked to
their 4-neighbours unless the depth between them jumps by more than ``jump`` (+ ``jump_rel`` ×
depth), and split into connected regions. The block is the region with the most pixels inside
the box, joined by regions lying almost wholly inside it (a block cut in two by something in
front of it), and by regions lying at least ``occluded_inside`` inside it that a third region
borders in front of both, across a depth jump (the part of a block beyond the object hiding its
middle); the regions are then grown by ``grow`` px into pixels at least ``base_height`` above
the plane (the block's foot, just above the table). The refined box is the bounding box of
those pixels (xyxy px, exclusive right/bottom edges, as the datasets' visible boxes).

When the region touches the search window's edge (the box was too small) the window is grown
once. No refinement (None) without a plane, with fewer than ``min_pixels`` block pixels, or when
the depth found something else: the refined and the input box overlap by less than ``min_iou``
(IoU), or neither lies mostly (``min_overlap`` of its area) inside the other.
:func:`find_block` says which of these happened (:class:`BlockFind`): a box whose block pixels
run into a neighbour's (touching blocks of the same height merge into one region) does show a
block, only not one that depth alone can delimit.
Frames: OpenCV camera, lengths in metres, pixels of the depth image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.depth.plane import Plane, fit_planes, ring_points


@dataclass(frozen=True)
class BoxRefineConfig:
    """Thresholds of :func:`refine_box` (m, px, fractions)."""

    pad: float = 0.2
    min_height: float = 0.003
    base_height: float = 0.0008
    jump: float = 0.004
    jump_rel: float = 0.01
    grow: int = 2
    min_pixels: int = 30
    min_iou: float = 0.2
    min_overlap: float = 0.6
    min_valid: float = 0.3
    inside_fraction: float = 0.85
    ring_margin: float = 1.0
    plane_points: int = 1200
    plane_iterations: int = 80
    occluded_inside: float = 0.3
    plane_switch_iou: float = 0.1
    plane_switch_support: float = 0.2
    support_band: int = 4
    cross_angle_deg: float = 2.0
    occluder_rise: float = 0.01


@dataclass(frozen=True)
class BlockRegion:
    """The pixels found for a block: their camera-frame ``points`` (N×3 m), their ``heights``
    above the table (N, m), the table ``plane``, and their image ``rows`` / ``cols`` (N, px of
    the depth image). ``support``: the fraction of the measured pixels just around the block
    (a band ``support_band`` px wide) that lie on the plane: near 1 for the surface the block
    stands on, lower for another one it is merely seen against."""

    points: np.ndarray
    heights: np.ndarray
    plane: Plane
    rows: np.ndarray | None = None
    cols: np.ndarray | None = None
    support: float | None = None


@dataclass(frozen=True)
class BlockFind:
    """What :func:`find_block` found in a box. ``status``: ``"found"`` (``box`` and ``region``
    set), ``"no_plane"`` (no table plane around the box), ``"no_depth"`` (fewer than
    ``min_valid`` of the box's pixels have a depth: closer than the camera's minimum range, dark,
    or otherwise unmeasured; depth cannot say what is there), ``"no_block"`` (fewer than
    ``min_pixels`` pixels inside the box stand out of the table), or ``"mismatch"`` (pixels stand
    out, but their region is not the box's block: it overlaps the box too little, e.g. merged
    with a touching neighbour)."""

    status: str
    box: np.ndarray | None = None
    region: BlockRegion | None = None


def _overlaps(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(IoU, intersection / the smaller area) of two xyxy boxes."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    aa, ab = (a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1])
    union = aa + ab - inter
    if union <= 0:
        return 0.0, 0.0
    return float(inter / union), float(inter / max(min(aa, ab), 1e-9))


def _components(valid: np.ndarray, z: np.ndarray, thr: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected regions of ``valid`` pixels (4-neighbours whose depths differ by < ``thr``)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w = valid.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols = [], []
    for a, b, za, zb, ta in ((idx[:, :-1], idx[:, 1:], z[:, :-1], z[:, 1:], thr[:, :-1]),
                             (idx[:-1, :], idx[1:, :], z[:-1, :], z[1:, :], thr[:-1, :])):
        va = valid.ravel()[a.ravel()] & valid.ravel()[b.ravel()]
        link = va & (np.abs(za - zb).ravel() < ta.ravel())
        rows.append(a.ravel()[link])
        cols.append(b.ravel()[link])
    r, c = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(h * w, h * w))
    n, labels = connected_components(g, directed=False)
    labels = labels.reshape(h, w)
    return n, labels


def _jump_pairs(labels: np.ndarray, above: np.ndarray, z: np.ndarray, thr: np.ndarray) -> np.ndarray:
    """K×2 (near, far) region pairs that border each other across a depth jump, the first
    nearer the camera."""
    pairs = []
    for la, lb, za, zb, ok in ((labels[:, :-1], labels[:, 1:], z[:, :-1], z[:, 1:], above[:, :-1] & above[:, 1:]),
                               (labels[:-1, :], labels[1:, :], z[:-1, :], z[1:, :], above[:-1, :] & above[1:, :])):
        t = thr[: la.shape[0], : la.shape[1]]
        jump = ok & (la != lb) & (np.abs(za - zb) >= t)
        a, b, front = la[jump], lb[jump], za[jump] < zb[jump]
        pairs.append(np.stack([np.where(front, a, b), np.where(front, b, a)], axis=1))
    return np.unique(np.concatenate(pairs), axis=0)


def _occluders_of(near_far: np.ndarray, main: int) -> set[int]:
    """The regions that stand in front of region ``main`` across a depth jump."""
    return set(near_far[near_far[:, 1] == main, 0].tolist()) - {main}


def _split_by_occluder(near_far: np.ndarray, n: int, main: int, occluders: set[int]) -> np.ndarray:
    """Per region (``n`` of them): whether it and region ``main`` are both bordered by a third
    region lying in front of them (``near_far``: :func:`_jump_pairs`; ``occluders``: the regions
    in front of ``main``, :func:`_occluders_of`), so that they may be one block cut in two by what
    stands in front of it."""
    out = np.zeros(n, bool)
    if not occluders:
        return out
    behind = near_far[np.isin(near_far[:, 0], list(occluders)), 1]
    out[behind] = True
    out[main] = False
    out[list(occluders)] = False
    return out


def refine_box(depth: np.ndarray, K: np.ndarray, box_xyxy: np.ndarray, config: BoxRefineConfig | None = None,
               plane: Plane | None = None) -> np.ndarray | None:
    """The box (xyxy px, float) around the block that ``box_xyxy`` covers, measured in ``depth``
    (H×W m, 0 = none; ``K`` 3×3 of the depth image); None when it cannot be refined (see the
    module docstring). ``plane``: the table plane if already known (camera frame)."""
    found = segment_block(depth, K, box_xyxy, config, plane)
    return None if found is None else found[0]


def segment_block(depth: np.ndarray, K: np.ndarray, box_xyxy: np.ndarray, config: BoxRefineConfig | None = None,
                  plane: Plane | None = None) -> tuple[np.ndarray, "BlockRegion"] | None:
    """(refined box, the block's pixels) for the block ``box_xyxy`` covers, as :func:`refine_box`;
    None when it cannot be refined."""
    found = find_block(depth, K, box_xyxy, config, plane)
    if found.status != "found" or found.box is None or found.region is None:
        return None
    return found.box, found.region


def find_block(depth: np.ndarray, K: np.ndarray, box_xyxy: np.ndarray, config: BoxRefineConfig | None = None,
               plane: Plane | None = None) -> BlockFind:
    """:func:`segment_block` with the reason when nothing is refined (:class:`BlockFind`)."""
    cfg = config or BoxRefineConfig()
    depth = np.asarray(depth, np.float32)
    K = np.asarray(K, float)
    box = np.asarray(box_xyxy, float)
    if not (box[2] > box[0] and box[3] > box[1]):
        return BlockFind("no_block")
    H, W = depth.shape
    x1, y1 = int(np.clip(np.floor(box[0]), 0, W)), int(np.clip(np.floor(box[1]), 0, H))
    x2, y2 = int(np.clip(np.ceil(box[2]), 0, W)), int(np.clip(np.ceil(box[3]), 0, H))
    inside = depth[y1:y2, x1:x2]
    if inside.size == 0 or float(np.mean(np.isfinite(inside) & (inside > 0.05))) < cfg.min_valid:
        return BlockFind("no_depth")
    if plane is not None:
        return _find_on_plane(depth, K, box, plane, cfg)
    planes = fit_planes(ring_points(depth, K, box, margin=cfg.ring_margin, max_points=cfg.plane_points),
                        iterations=cfg.plane_iterations)
    if not planes:
        return BlockFind("no_plane")
    finds = [_find_on_plane(depth, K, box, pl, cfg, [q for q in planes if q is not pl and _crosses(q, pl, cfg)])
             for pl in planes]
    best = finds[0]
    for f in finds[1:]:  # another surface around the box: the one whose block fits the box clearly better,
        if f.status != "found":  # or as well and stands on it clearly more
            continue
        if best.status != "found" or best.box is None or best.region is None:
            best = f
            continue
        if f.box is None or f.region is None:
            continue
        gain = _overlaps(f.box, box)[0] - _overlaps(best.box, box)[0]
        more = (f.region.support or 0.0) - (best.region.support or 0.0)
        if gain > cfg.plane_switch_iou or (gain > -cfg.plane_switch_iou and more > cfg.plane_switch_support):
            best = f
    return best


def _crosses(q: Plane, plane: Plane, cfg: BoxRefineConfig) -> bool:
    """Whether surface ``q`` meets ``plane`` at more than ``cross_angle_deg`` (the floor beyond a
    tilted table's edge does; a block's top face, parallel to the table it stands on, does not)."""
    return abs(float(q.n @ plane.n)) < np.cos(np.deg2rad(cfg.cross_angle_deg))


def _find_on_plane(depth: np.ndarray, K: np.ndarray, box: np.ndarray, plane: Plane, cfg: BoxRefineConfig,
                   others: list[Plane] | None = None) -> BlockFind:
    """The block in ``box`` standing out of ``plane``; pixels lying on one of the ``others`` (another
    surface around the box, the floor beyond the table's edge) are no block pixels."""
    pad = cfg.pad
    for _ in range(2):
        out, touches, region = _refine_once(depth, K, box, plane, pad, cfg, others or [])
        if out is None or not touches:
            break
        pad = 2.5 * pad
    if out is None or region is None:
        return BlockFind("no_block")
    iou, overlap = _overlaps(out, box)
    if iou < cfg.min_iou or overlap < cfg.min_overlap:
        return BlockFind("mismatch")
    return BlockFind("found", out, region)


def _refine_once(depth: np.ndarray, K: np.ndarray, box: np.ndarray, plane: Plane, pad: float,
                 cfg: BoxRefineConfig,
                 others: list[Plane] | None = None) -> tuple[np.ndarray | None, bool, "BlockRegion | None"]:
    H, W = depth.shape
    bw, bh = box[2] - box[0], box[3] - box[1]
    X1, Y1 = int(max(0, np.floor(box[0] - pad * bw - 2))), int(max(0, np.floor(box[1] - pad * bh - 2)))
    X2, Y2 = int(min(W, np.ceil(box[2] + pad * bw + 2))), int(min(H, np.ceil(box[3] + pad * bh + 2)))
    if X2 - X1 < 3 or Y2 - Y1 < 3:
        return None, False, None
    z = depth[Y1:Y2, X1:X2].astype(np.float64)
    measured = (z > 0.05) & np.isfinite(z)
    vv, uu = np.mgrid[Y1:Y2, X1:X2]
    u, v = uu + 0.5, vv + 0.5
    P = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    height = P @ plane.n - plane.d
    has = measured.copy()
    for q in others or []:  # pixels on another surface (the floor beyond the table's edge) are no block
        has &= np.abs(P @ q.n - q.d) >= cfg.min_height
    above = has & (height > cfg.min_height)
    thr = cfg.jump + cfg.jump_rel * z
    n, labels = _components(above, z, thr)
    lab = labels[above]
    if lab.size == 0:
        return None, False, None
    inside = ((uu >= box[0]) & (uu < box[2]) & (vv >= box[1]) & (vv < box[3]))[above]
    total = np.bincount(lab, minlength=n)
    n_in = np.bincount(lab, weights=inside.astype(float), minlength=n)
    main = int(np.argmax(n_in))
    if n_in[main] < cfg.min_pixels:
        return None, False, None
    keep = (n_in >= cfg.inside_fraction * np.maximum(total, 1)) & (total >= 0.15 * total[main])
    near_far = _jump_pairs(labels, above, z, thr)
    occluders = _occluders_of(near_far, main)
    top = np.full(n, -np.inf)
    np.maximum.at(top, lab, height[above])
    # what stands in front of the block and above its top (an object held over it, a block resting on it) is not the block
    keep[[r for r in occluders if top[r] > top[main] + cfg.occluder_rise]] = False
    keep[main] = True
    split = _split_by_occluder(near_far, n, main, occluders)
    keep |= split & (n_in >= cfg.occluded_inside * np.maximum(total, 1)) & (total >= cfg.min_pixels)
    mask = keep[labels] & above
    if cfg.grow > 0:
        k = np.ones((2 * cfg.grow + 1, 2 * cfg.grow + 1), np.uint8)
        grown = cv2.dilate(mask.astype(np.uint8), k) > 0
        mask = mask | (grown & has & (height > cfg.base_height) & ~(above & ~keep[labels]))
    ys, xs = np.nonzero(mask)
    x1, x2, y1, y2 = xs.min(), xs.max(), ys.min(), ys.max()
    touches = (x1 == 0 and X1 > 0) or (y1 == 0 and Y1 > 0) or (x2 == mask.shape[1] - 1 and X2 < W) \
        or (y2 == mask.shape[0] - 1 and Y2 < H)
    kb = np.ones((2 * cfg.support_band + 1, 2 * cfg.support_band + 1), np.uint8)
    band = (cv2.dilate(mask.astype(np.uint8), kb) > 0) & ~mask & measured
    support = float(np.mean(np.abs(height[band]) < cfg.min_height)) if band.any() else None
    region = BlockRegion(points=P[mask], heights=height[mask], plane=plane, rows=Y1 + ys, cols=X1 + xs,
                         support=support)
    return np.array([X1 + x1, Y1 + y1, X1 + x2 + 1, Y1 + y2 + 1], float), bool(touches), region
