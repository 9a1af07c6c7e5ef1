"""Plausibility of stage results: what no real scene seen by the eye-in-hand camera can produce.

The orchestrator checks each grounding and pose result against these bounds and fails the step
that produced an implausible one (:class:`~cell.core.errors.ImplausibleResult`), so a failure is
attributed to the stage that made it rather than to a later one that trusted it.

- Working range: blocks lie :data:`WORKING_RANGE_M` in front of the camera (the D435i measures
  depth from about 0.2 m; beyond 2 m a block is a few pixels wide and the arm cannot reach it).
- A box: its longer side is at least what the thinnest block part (:data:`THINNEST_M`) spans at
  the far end of the range, and neither side exceeds what the largest block (its diameter)
  spans at the near end: ``fx · size / z`` in pixels.
"""

from __future__ import annotations

import numpy as np

from cell.core.data import CameraIntrinsics, GroundingResult, PoseResult

WORKING_RANGE_M = (0.15, 2.0)
"""m: the camera-frame depth range blocks can lie in."""
THINNEST_M = 0.01
"""m: the thinnest dimension of any catalogue block (a peg's diameter, a tongue's thickness)."""


def _largest_block_m() -> float:
    from cell.core.blocks.catalog import get_block
    from cell.core.blocks.vocabulary import BLOCK_TYPES

    return max(get_block(t).diameter for t in BLOCK_TYPES)


def box_problem(box_xyxy: np.ndarray, intrinsics: CameraIntrinsics) -> str | None:
    """Why a box (xyxy px) cannot hold a block at any depth of the working range, or None."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = x2 - x1, y2 - y1
    f = min(intrinsics.fx, intrinsics.fy)
    near, far = WORKING_RANGE_M
    smallest = f * THINNEST_M / far
    largest = f * _largest_block_m() / near
    if max(w, h) < smallest:
        return f"a {w:.1f}×{h:.1f} px box is smaller than any block part at {far:g} m ({smallest:.1f} px)"
    if max(w, h) > largest:
        return f"a {w:.0f}×{h:.0f} px box is larger than any block at {near:g} m ({largest:.0f} px)"
    return None


def grounding_problem(g: GroundingResult, intrinsics: CameraIntrinsics) -> str | None:
    """Why a grounding result is implausible for this camera (the first problem), or None."""
    for role in ("target", "base"):
        why = box_problem(getattr(g, role).box_xyxy, intrinsics)
        if why is not None:
            return f"the {role} box {np.round(getattr(g, role).box_xyxy, 1).tolist()}: {why}"
    return None


def pose_problem(p: PoseResult) -> str | None:
    """Why a pose result is implausible (a block outside the working range), or None."""
    near, far = WORKING_RANGE_M
    for name in ("T_cam_target", "T_cam_base", "T_cam_assembly"):
        z = float(getattr(p, name)[2, 3])
        if not near <= z <= far:
            return f"{name} lies {z:.3f} m in front of the camera, outside the working range {near:g}–{far:g} m"
    return None
