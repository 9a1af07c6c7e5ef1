"""View-dependent assembly poses: from the base's pose and the camera's viewing direction to
the pose where the target must go.

All inputs share one reference frame ``ref`` (camera, world, …): ``T_ref_base`` (4×4, metres),
``view_dir_ref`` (the camera's viewing direction, its +z axis in OpenCV convention) and the
optional ``cam_right_ref`` (camera +x) and ``up_ref`` (the support plane's upward normal).

Words to directions (all projected onto the base's xy-plane):

* ``front`` = toward the camera, −view_dir; ``back`` = away from it, +view_dir;
* ``right`` = camera right (``cam_right_ref``, or view_dir × z_base if not given); ``left`` = −right.
  When the camera looks straight along the base's z the front falls back to right × z_base.

Symmetric bases: a pose estimate of a symmetric base is only defined up to its symmetries, so the
pose is first made canonical. With ``up_ref`` the representative whose +z is closest to up is
chosen (needed for cube, bar, cylinder, tongue, whose symmetries flip z); then, among the
symmetries that keep +z, the one whose +x is closest to the camera's right (exact for a
continuous z symmetry). The assembly pose is then ``T_ref_base_canonical · T_base_assembly``, so
equal physical scenes give equal ground truth whichever representative was passed in. Side
actions use the face of the canonical base whose outward normal is closest to the word's
direction. In camera coordinates the ground truth is ``T_cam_assembly = T_cam_base · T_base_assembly``
with ``T_cam_base`` the canonical base pose, ``view_dir = (0, 0, 1)``, ``cam_right = (1, 0, 0)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.assembly.catalog import (FACE_NORMALS, FACES, SIDE_ACTIONS, T_base_assembly,
                                        approach_direction, check_assembly)
from cell.core.blocks.catalog import get_block
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform, make_transform, rot_z

_EPS = 1e-6
_TIE = 1e-9


def _unit(v: np.ndarray | None, name: str) -> np.ndarray | None:
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < _EPS:
        raise ValidationError(f"{name} must be a finite non-zero 3-vector", field=name, value=a.tolist())
    return a / np.linalg.norm(a)


def _project(v: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    p = v - np.dot(v, z) * z
    n = np.linalg.norm(p)
    return p / n if n > 1e-3 else None


def view_frame(T_ref_base: np.ndarray, view_dir_ref: np.ndarray,
               cam_right_ref: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Unit directions (ref frame, in the base's xy-plane) of ``front``, ``back``, ``right``,
    ``left`` as seen from the camera. Raises :class:`ValidationError` if they are undefined."""
    T = check_transform(T_ref_base, "T_ref_base")
    view = _unit(view_dir_ref, "view_dir_ref")
    if view is None:
        raise ValidationError("view_dir_ref is required", field="view_dir_ref")
    right_in = _unit(cam_right_ref, "cam_right_ref")
    z = T[:3, 2]
    right = _project(right_in if right_in is not None else np.cross(view, z), z)
    if right is None:
        raise ValidationError("camera right is undefined (the camera looks along the base's z); "
                              "pass cam_right_ref", field="cam_right_ref")
    front = _project(-view, z)
    if front is None:
        front = np.cross(right, z)
    return {"front": front, "back": -front, "right": right, "left": -right}


def canonical_base_pose(base_type: str, T_ref_base: np.ndarray, view_dir_ref: np.ndarray, *,
                        cam_right_ref: np.ndarray | None = None,
                        up_ref: np.ndarray | None = None) -> np.ndarray:
    """The representative ``T_ref_base · S`` (S a symmetry of the base) described in the module
    docstring: +z closest to ``up_ref`` (if given), then +x closest to the camera's right."""
    spec = get_block(base_type)
    T = np.array(check_transform(T_ref_base, "T_ref_base"))
    up = _unit(up_ref, "up_ref")
    discrete = [np.eye(4)] + [np.array(S) for S in spec.symmetries.discrete]
    if up is not None:
        scores = [float(np.dot(T[:3, :3] @ S[:3, 2], up)) for S in discrete]
        best = int(np.argmax(np.array(scores) > max(scores) - _TIE))  # first of the best
        T = T @ discrete[best]
    right = view_frame(T, view_dir_ref, cam_right_ref)["right"]
    right_b = T[:3, :3].T @ right  # in the base frame, in its xy-plane
    continuous_z = any(np.allclose(c.axis, [0, 0, 1]) and np.allclose(c.offset, 0)
                       for c in spec.symmetries.continuous)
    if continuous_z:
        return T @ make_transform(rot_z(float(np.arctan2(right_b[1], right_b[0]))))
    keep_z = [S for S in discrete if S[2, 2] > 1 - 1e-9]
    scores = [float(np.dot(S[:3, 0], right_b)) for S in keep_z]
    best = int(np.argmax(np.array(scores) > max(scores) - _TIE))
    return T @ keep_z[best]


def side_face(action: str, T_ref_base: np.ndarray, view_dir_ref: np.ndarray,
              cam_right_ref: np.ndarray | None = None) -> str:
    """The base face (``'+x'`` …) whose outward normal best matches the direction of the side
    action ``action`` as seen by the camera (ties go to the first in :data:`FACES`)."""
    if action not in SIDE_ACTIONS:
        raise ValidationError(f"{action!r} is not a side action", field="action", value=action)
    T = check_transform(T_ref_base, "T_ref_base")
    d = view_frame(T, view_dir_ref, cam_right_ref)[action]
    scores = [float(np.dot(T[:3, :3] @ FACE_NORMALS[f], d)) for f in FACES]
    return FACES[int(np.argmax(np.array(scores) > max(scores) - _TIE))]


@dataclass(frozen=True, eq=False)
class AssemblyPlan:
    """Where the target goes and how it gets there (ref frame, metres).

    ``T_ref_base``: the canonical base pose used; ``face``: the base face for side actions
    (else ``None``); ``T_base_assembly``: catalogue transform; ``T_ref_assembly``: target pose;
    ``approach_ref``: unit direction of the final approach motion.
    """

    base_type: str
    target_type: str
    action: str
    face: str | None
    T_ref_base: np.ndarray
    T_base_assembly: np.ndarray
    T_ref_assembly: np.ndarray
    approach_ref: np.ndarray


def plan_assembly(base_type: str, target_type: str, action: str, T_ref_base: np.ndarray,
                  view_dir_ref: np.ndarray, *, cam_right_ref: np.ndarray | None = None,
                  up_ref: np.ndarray | None = None) -> AssemblyPlan:
    """Resolve the action for this view into an :class:`AssemblyPlan`. Raises
    :class:`~cell.core.assembly.catalog.InvalidAssemblyError` for an invalid triple."""
    check_assembly(base_type, target_type, action)
    T_base = canonical_base_pose(base_type, T_ref_base, view_dir_ref, cam_right_ref=cam_right_ref, up_ref=up_ref)
    face = side_face(action, T_base, view_dir_ref, cam_right_ref) if action in SIDE_ACTIONS else None
    T_ba = T_base_assembly(base_type, target_type, action, face)
    approach = T_base[:3, :3] @ approach_direction(base_type, target_type, action, face)
    return AssemblyPlan(base_type=base_type, target_type=target_type, action=action, face=face,
                        T_ref_base=T_base, T_base_assembly=T_ba, T_ref_assembly=T_base @ T_ba,
                        approach_ref=approach)


def assembly_pose(base_type: str, target_type: str, action: str, T_ref_base: np.ndarray,
                  view_dir_ref: np.ndarray, *, cam_right_ref: np.ndarray | None = None,
                  up_ref: np.ndarray | None = None) -> np.ndarray:
    """``T_ref_assembly`` (4×4, metres): the pose the target's block frame must reach, see
    :func:`plan_assembly` and the module docstring."""
    return plan_assembly(base_type, target_type, action, T_ref_base, view_dir_ref,
                         cam_right_ref=cam_right_ref, up_ref=up_ref).T_ref_assembly
