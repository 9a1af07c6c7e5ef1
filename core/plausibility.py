"""Plausibility of stage results: what no real scene seen by the eye-in-hand camera can produce.

The orchestrator checks each grounding and pose result against these bounds and fails the step
that produced an implausible one (:class:`~cell.core.errors.ImplausibleResult`), so a failure is
attributed to the stage that made it rather than to a later one that trusted it.

- Working range: blocks lie :data:`WORKING_RANGE_M` in front of the camera (the D435i measures
  depth from about 0.2 m; beyond 2 m a block is a few pixels wide and the arm cannot reach it).
- A box: its longer side is at least what the thinnest block part (:data:`THINNEST_M`) spans at
  the far end of the range, and neither side exceeds what the largest block (its diameter)
  spans at the near end: ``fx · size / z`` in pixels. With a depth image the range is the one
  measured around the box (so a 4 px box on a table 0.5 m away is refused: a block there spans
  12 px or more).
- A pose, given the camera's pose in the world: within :data:`REACH_M` of the robot's base axis
  and no lower than :data:`BELOW_BASE_M` under its mounting plane (the arm reaches no further).
"""

from __future__ import annotations

import numpy as np

from cell.core.data import CameraIntrinsics, GroundingResult, PoseResult

WORKING_RANGE_M = (0.15, 2.0)
"""m: the camera-frame depth range blocks can lie in."""
THINNEST_M = 0.01
"""m: the thinnest dimension of any catalogue block (a peg's diameter, a tongue's thickness)."""
REACH_M = 1.3
"""m: how far from the robot base's vertical axis a block can lie (iiwa 14 reach 0.82 m, the
gripper 0.19 m, and a margin)."""
BELOW_BASE_M = 0.3
"""m: how far below the robot's mounting plane a block can lie."""


def _largest_block_m() -> float:
    from cell.core.blocks.catalog import get_block
    from cell.core.blocks.vocabulary import BLOCK_TYPES

    return max(get_block(t).diameter for t in BLOCK_TYPES)


def measured_range(box_xyxy: np.ndarray, depth: np.ndarray) -> tuple[float, float] | None:
    """(near, far) depth (m, 5th / 95th percentile of the valid pixels) in and around a box
    (grown to three times its size, at least 15 px a side), clipped to the working range; None
    with fewer than 20 valid pixels there."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    hw, hh = max(1.5 * (x2 - x1), 15.0), max(1.5 * (y2 - y1), 15.0)
    H, W = depth.shape[:2]
    a, b = int(max(cx - hw, 0)), int(min(cx + hw, W))
    c, d = int(max(cy - hh, 0)), int(min(cy + hh, H))
    if a >= b or c >= d:
        return None
    z = np.asarray(depth[c:d, a:b], dtype=np.float64)
    z = z[np.isfinite(z) & (z > 0)]
    if z.size < 20:
        return None
    near, far = WORKING_RANGE_M
    lo, hi = np.percentile(z, [5, 95])
    return float(np.clip(lo, near, far)), float(np.clip(hi, near, far))


def box_problem(box_xyxy: np.ndarray, intrinsics: CameraIntrinsics, depth: np.ndarray | None = None) -> str | None:
    """Why a box (xyxy px) cannot hold a block at any depth of the working range — or, with a
    ``depth`` image (m), at the depths measured around it — or None."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = x2 - x1, y2 - y1
    f = min(intrinsics.fx, intrinsics.fy)
    near, far = WORKING_RANGE_M
    measured = measured_range(box_xyxy, depth) if depth is not None else None
    if measured is not None:
        near, far = measured
    smallest = f * THINNEST_M / far
    largest = f * _largest_block_m() / near
    if max(w, h) < smallest:
        return f"a {w:.1f}×{h:.1f} px box is smaller than any block part at {far:.3g} m ({smallest:.1f} px)"
    if max(w, h) > largest:
        return f"a {w:.0f}×{h:.0f} px box is larger than any block at {near:.3g} m ({largest:.0f} px)"
    return None


def grounding_problem(g: GroundingResult, intrinsics: CameraIntrinsics, depth: np.ndarray | None = None) -> str | None:
    """Why a grounding result is implausible for this camera (and the depth it measured, when
    given), the first problem, or None."""
    for role in ("target", "base"):
        why = box_problem(getattr(g, role).box_xyxy, intrinsics, depth)
        if why is not None:
            return f"the {role} box {np.round(getattr(g, role).box_xyxy, 1).tolist()}: {why}"
    return None


def pose_problem(p: PoseResult, T_world_cam: np.ndarray | None = None) -> str | None:
    """Why a pose result is implausible (a block outside the working range; with the camera's
    pose ``T_world_cam``, outside the arm's workspace), or None."""
    near, far = WORKING_RANGE_M
    for name in ("T_cam_target", "T_cam_base", "T_cam_assembly"):
        T = getattr(p, name)
        z = float(T[2, 3])
        if not near <= z <= far:
            return f"{name} lies {z:.3f} m in front of the camera, outside the working range {near:g}–{far:g} m"
        if T_world_cam is not None:
            w = np.asarray(T_world_cam, dtype=np.float64) @ T[:, 3]
            if float(np.hypot(w[0], w[1])) > REACH_M or float(w[2]) < -BELOW_BASE_M:
                return (f"{name} puts the block at {np.round(w[:3], 3).tolist()} m in the world, outside the arm's "
                        f"workspace (≤ {REACH_M:g} m from the base axis, ≥ {-BELOW_BASE_M:g} m high)")
    return None
