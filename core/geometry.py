"""SE(3) helpers on 4×4 float64 homogeneous transforms.

A transform named ``T_a_b`` maps points expressed in frame ``b`` into frame ``a``:
``p_a = T_a_b @ p_b`` (homogeneous). Translations are in metres, angles in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cell.core.errors import ValidationError

ROTATION_TOL = 1e-6


def check_transform(T: object, name: str = "T", *, tol: float = ROTATION_TOL) -> np.ndarray:
    """Return ``T`` as a float64 (4, 4) array after checking it is a valid rigid transform.

    Raises :class:`ValidationError` if the shape is wrong, an entry is not finite, the
    rotation is not orthonormal (``|RᵀR − I| > tol``), ``det R`` is not +1, or the last row is
    not ``[0, 0, 0, 1]``.
    """
    try:
        A = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} is not numeric: {exc}", field=name) from None
    if A.shape != (4, 4):
        raise ValidationError(f"{name} must have shape (4, 4), got {A.shape}", field=name, value=A.shape)
    if not np.all(np.isfinite(A)):
        raise ValidationError(f"{name} contains NaN or inf", field=name)
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        raise ValidationError(f"{name} last row must be [0, 0, 0, 1], got {A[3].tolist()}", field=name)
    R = A[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol:
        raise ValidationError(f"{name} rotation is not orthonormal (max |RᵀR−I| = {err:.2e})", field=name, value=err)
    det = float(np.linalg.det(R))
    if det < 0:
        raise ValidationError(f"{name} rotation has det {det:+.3f}; a reflection is not a rotation", field=name, value=det)
    A.setflags(write=False)
    return A


def make_transform(R: ArrayLike | None = None, t: ArrayLike | None = None) -> np.ndarray:
    """Build a 4×4 transform from a 3×3 rotation ``R`` and a translation ``t`` (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=np.float64)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: ``invert(T_a_b) == T_b_a``."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def rot_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about the (not necessarily unit) ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def rot_x(angle: float) -> np.ndarray:
    """Rotation of ``angle`` radians about x."""
    return rot_axis_angle(np.array([1.0, 0, 0]), angle)


def rot_y(angle: float) -> np.ndarray:
    """Rotation of ``angle`` radians about y."""
    return rot_axis_angle(np.array([0, 1.0, 0]), angle)


def rot_z(angle: float) -> np.ndarray:
    """Rotation of ``angle`` radians about z."""
    return rot_axis_angle(np.array([0, 0, 1.0]), angle)


def rotation_angle(R: np.ndarray) -> float:
    """Angle (radians, 0..π) of the rotation ``R``."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def rotation_distance(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle (radians) between two rotations."""
    return rotation_angle(R_a.T @ R_b)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Closest rotation matrix (SVD projection, det +1) to a 3×3 matrix."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def look_at(eye: np.ndarray, target: np.ndarray, down_hint: np.ndarray) -> np.ndarray:
    """Camera pose (4×4, OpenCV axes) at ``eye`` (m) whose optical axis (z) points at
    ``target``; image-down (y) is the component of ``down_hint`` orthogonal to the axis."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z = z / np.linalg.norm(z)
    d = np.asarray(down_hint, dtype=np.float64)
    y = d - (d @ z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return make_transform(np.column_stack([x, y, z]), np.asarray(eye, dtype=np.float64))
