"""Which block type a detected block is: from the grounded phrase, else measured from depth.

Shared by every stage that needs block types without privileged knowledge (the pose stage's
catalogue snapping, the grasp planner). Frames: world = robot base (m); a block's canonical pose
is the representative (under its symmetries) whose +z is closest to world up.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import structlog

from cell.core.blocks.catalog import BlockSpec, get_block

if TYPE_CHECKING:
    from cell.core.depth.measure import BlockSize

log = structlog.get_logger(__name__)

UP = np.array([0.0, 0.0, 1.0])
"""World up (the robot base's +z)."""


def canonical_pose(spec: BlockSpec, T_world_block: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """``T_world_block · S`` for the symmetry S (identity included) whose +z is closest to ``up``."""
    best, best_s = T_world_block, float(T_world_block[:3, 2] @ up)
    for S in spec.symmetries.discrete:
        T = T_world_block @ S
        s = float(T[:3, 2] @ up)
        if s > best_s + 1e-9:
            best, best_s = T, s
    return np.array(best)


def type_from_phrase(phrase: str) -> str | None:
    """The block type a grounded phrase names ("the red peg …" → ``peg``), or None when it
    is empty, uses a generic noun ("the green block", "the piece") or cannot be parsed."""
    from cell.core.language.parsing import parse_expression

    if not phrase:
        return None
    try:
        return parse_expression(phrase).type
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return None


def block_points(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, box: np.ndarray,
                 T_world_block: np.ndarray, stride: int = 2) -> np.ndarray | None:
    """Depth pixels (``depth`` H×W m, 0 = none; ``K`` 3×3) inside ``box`` (xyxy px) as points
    (N×3, m) in the block frame ``T_world_block``; None with fewer than 20 valid pixels."""
    x1, y1, x2, y2 = (int(np.floor(box[0])), int(np.floor(box[1])), int(np.ceil(box[2])), int(np.ceil(box[3])))
    x1, y1 = max(x1, 0), max(y1, 0)
    d = np.asarray(depth)[y1:y2:stride, x1:x2:stride]
    vv, uu = np.mgrid[y1:y1 + d.shape[0] * stride:stride, x1:x1 + d.shape[1] * stride:stride]
    ok = np.isfinite(d) & (d > 0.05)
    z = d[ok]
    if z.size < 20:
        return None
    pc = np.stack([(uu[ok] + 0.5 - K[0, 2]) / K[0, 0] * z, (vv[ok] + 0.5 - K[1, 2]) / K[1, 1] * z, z], axis=1)
    T = np.linalg.inv(T_world_block) @ T_world_cam
    return pc @ T[:3, :3].T + T[:3, 3]


def measure_type(depth: np.ndarray | None, K: np.ndarray, T_world_cam: np.ndarray, box: np.ndarray,
                 T_world_block_est: np.ndarray, candidates: list[str]) -> str | None:
    """The candidate type whose shape best explains the depth pixels in ``box`` around the
    estimated pose (height from the top face — the frame origin is the box centre —, footprint
    extents, and empty corners for round blocks). None without usable depth."""
    if depth is None:
        return None
    best, best_err = None, np.inf
    for t in candidates:
        spec = get_block(t)
        T = canonical_pose(spec, T_world_block_est)
        P = block_points(depth, K, T_world_cam, box, T)
        if P is None:
            return None
        h = spec.half_extents
        win = np.abs(P[:, 0]) < h[0] + 0.006
        win &= np.abs(P[:, 1]) < h[1] + 0.006
        win &= P[:, 2] > -h[2] + 0.004
        Q = P[win]
        if Q.shape[0] < 15:
            continue
        top = float(np.percentile(Q[:, 2], 97))
        ex = float(np.percentile(np.abs(Q[:, 0]), 97))
        ey = float(np.percentile(np.abs(Q[:, 1]), 97))
        err = abs(top - h[2]) + abs(ex - h[0]) + abs(ey - h[1])
        # footprint occupancy: points well above the plane outside the candidate's box
        out = (np.abs(P[:, 0]) > h[0] + 0.003) | (np.abs(P[:, 1]) > h[1] + 0.003)
        out &= (P[:, 2] > -h[2] + 0.006) & (np.abs(P[:, 0]) < 0.05) & (np.abs(P[:, 1]) < 0.05)
        err += 0.05 * float(np.mean(out)) if P.shape[0] else 0.0
        round_ = bool(spec.symmetries.continuous)
        corner = (np.abs(Q[:, 0]) > 0.8 * h[0]) & (np.abs(Q[:, 1]) > 0.8 * h[1]) & (Q[:, 2] > 0.0)
        frac = float(np.mean(corner))
        err += 0.01 * frac / 0.1 if round_ else 0.01 * max(0.0, 0.05 - frac) / 0.05
        log.debug("type fit", type=t, err=round(err, 5))
        if err < best_err:
            best, best_err = t, err
    return best


HEIGHT_TOLERANCE = 0.006
"""m: how far a measured height may differ from a type's height (upright on the table)."""
FOOTPRINT_TOLERANCE = 0.008
"""m: how far a measured footprint side may exceed the type's (hidden parts only shrink it)."""
ROUND_MAX_CORNERS = 2
"""A round block's footprint reaches at most this many corners of its bounding rectangle (a disc
none; renders of 216 cylinders and pegs: 0 for 90 %, ≥ 3 once)."""
BOX_MIN_CORNERS = 1
"""A box-shaped block's footprint reaches at least this many corners (renders of 763 boxes: all
four for 83 %, none once)."""


OPENINGS = {"hole_block": "hole", "slot_block": "slot"}
"""The opening each type shows in its top (:func:`cell.core.depth.measure.cavity_kind`). A slot
block fits every footprint a hole block's does, and a cube fits both (hidden parts shrink a
footprint), so the opening tells them apart: a block showing another opening is not of the type,
nor one whose whole top is seen (all four corners, fill ≥ :data:`TOP_SEEN_FILL`, no patch of the
top without depth as large as :data:`OPENING_GAP`) without an opening (renders of val: 190 of 214
cubes so excluded, 2 of 235 hole blocks and 0 of 249 slot blocks wrongly)."""
TOP_SEEN_FILL = 0.9
"""Footprint fill above which (with four corners reached) a block's whole top is in view."""
OPENING_GAP = 150e-6
"""m²: a patch of a block's top this large that no depth pixel reaches may be an opening the
camera sees nothing in (a real depth camera gives none at the floor of a hole seen obliquely),
so the top does not count as seen whole. On the development split (600 images, blocks at least
90 % visible) no cube, bar, cylinder, peg or tongue reaches it on ideal renders and one bar of
113 on D435i-model renders; on those, 27 of 298 hole blocks showed no opening and were measured
as no hole block, none with this rule."""


def size_fits_type(size: "BlockSize | None", type_name: str, openings: bool = True) -> bool | None:
    """Whether a block measured from depth (:class:`cell.core.depth.measure.BlockSize`, m) can
    be a ``type_name`` resting upright on the table: its height within
    :data:`HEIGHT_TOLERANCE` of the type's, and neither footprint side more than
    :data:`FOOTPRINT_TOLERANCE` beyond the type's (the footprint may be smaller: part of the
    block hidden). None when undecidable: no measurement, or a height above every block's (the
    block is not on the table, or the pixels joined another object). A round type (cylinder, peg)
    also needs a footprint that leaves the corners of its rectangle empty
    (:data:`ROUND_MAX_CORNERS`), a box-shaped one a footprint that reaches them
    (:data:`BOX_MIN_CORNERS`); a hole or slot block its own opening where its top is seen
    (:data:`OPENINGS`; ``openings=False``: sizes only)."""
    from cell.core.blocks.catalog import all_blocks

    if size is None:
        return None
    tallest = max(float(b.size[2]) for b in all_blocks())
    if size.height > tallest + HEIGHT_TOLERANCE:
        return None
    spec = get_block(type_name)
    sx, sy, sz = (float(v) for v in spec.size)
    if abs(size.height - sz) > HEIGHT_TOLERANCE:
        return False
    if spec.symmetries.continuous and size.corners > ROUND_MAX_CORNERS:
        return False
    if not spec.symmetries.continuous and size.corners < BOX_MIN_CORNERS:
        return False
    if openings and type_name in OPENINGS:
        if size.cavity is not None and size.cavity != OPENINGS[type_name]:
            return False
        if (size.cavity is None and size.corners == 4 and size.fill >= TOP_SEEN_FILL
                and size.top_gap < OPENING_GAP):
            return False
    return size.long <= max(sx, sy) + FOOTPRINT_TOLERANCE and size.short <= min(sx, sy) + FOOTPRINT_TOLERANCE
