"""Snap an estimated assembly pose onto the assembly catalogue.

A learned pose stage regresses the assembly pose from the image and the instruction; the
catalogue knows exactly where each valid assembly puts the target relative to the base
(:func:`~cell.core.assembly.catalog.T_base_assembly`). Snapping keeps the network's choice of
*which* assembly the instruction asks for and takes the *where* from the catalogue: the
candidates are ``T_cam_base_canonical · T_base_assembly(action, face)`` for every action valid
for the (base, target) types, each resolved for this view as the ground truth is
(:mod:`cell.core.assembly.transforms`); the one whose position is nearest the regressed
position is chosen, unless it is farther than a gate.

Frames: camera (OpenCV, metres). ``up_cam`` is the support plane's upward normal in the camera
frame (world +z seen from the camera: ``T_cam_world[:3, 2]``); it decides the representative
of bases whose symmetries flip z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.assembly.catalog import valid_actions
from cell.core.assembly.transforms import plan_assembly
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform

VIEW_DIR_CAM = np.array([0.0, 0.0, 1.0])
CAM_RIGHT_CAM = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True, eq=False)
class SnapResult:
    """``T_cam_assembly`` (4×4 m): the snapped pose, or the regressed one when not snapped;
    ``action`` / ``face``: the chosen catalogue entry (None when not snapped); ``distance``: m
    between the regressed and the chosen candidate's position; ``snapped``: whether the
    catalogue pose was taken; ``candidates``: how many valid assemblies were compared."""

    T_cam_assembly: np.ndarray
    action: str | None
    face: str | None
    distance: float
    snapped: bool
    candidates: int


def assembly_candidates(base_type: str, target_type: str, T_cam_base: np.ndarray, up_cam: np.ndarray | None,
                        only: str | None = None) -> list[tuple[str, str | None, np.ndarray]]:
    """(action, face, T_cam_assembly) for every action valid for the pair, in ACTIONS order
    (``only``: just that action, when valid)."""
    out = []
    for a in valid_actions(base_type, target_type):
        if only is not None and a != only:
            continue
        plan = plan_assembly(base_type, target_type, a, T_cam_base, VIEW_DIR_CAM, cam_right_ref=CAM_RIGHT_CAM,
                             up_ref=up_cam)
        out.append((a, plan.face, plan.T_ref_assembly))
    return out


def snap_assembly(T_cam_assembly: np.ndarray, T_cam_base: np.ndarray, base_type: str, target_type: str,
                  up_cam: np.ndarray | None = None, gate: float = 0.04, action: str | None = None) -> SnapResult:
    """Snap the regressed ``T_cam_assembly`` onto the catalogue (see the module docstring).

    ``gate`` (m): the largest distance to the nearest candidate that is still snapped;
    ``action``: restrict the candidates to this action when it is given (e.g. parsed from the
    instruction) and valid for the pair — the regressed pose then only picks the face among
    equivalent entries and the gate does not apply, the action being known. Raises
    :class:`ValidationError` for a malformed pose or an unknown block type.
    """
    T = check_transform(T_cam_assembly, "T_cam_assembly")
    Tb = check_transform(T_cam_base, "T_cam_base")
    if not (np.isfinite(gate) and gate >= 0):
        raise ValidationError(f"gate must be a finite distance ≥ 0 m, got {gate!r}", field="gate")
    known = action is not None and action in valid_actions(base_type, target_type)
    cands = assembly_candidates(base_type, target_type, Tb, up_cam, only=action if known else None)
    if not cands:
        return SnapResult(np.array(T), None, None, float("inf"), False, 0)
    d = [float(np.linalg.norm(c[2][:3, 3] - T[:3, 3])) for c in cands]
    i = int(np.argmin(d))
    if d[i] > gate and not known:
        return SnapResult(np.array(T), None, None, d[i], False, len(cands))
    a, face, Ta = cands[i]
    return SnapResult(np.array(Ta), a, face, d[i], True, len(cands))
