"""Solve the eye-in-hand problem AX = XB with OpenCV's ``calibrateHandEye`` methods and score
each by how consistently it places the (static) board in the robot base frame.

Inputs per view ``i``: ``T_base_flange[i]`` (forward kinematics of the measured joints) and
``T_cam_board[i]`` (the board's pose from the image). Unknown: X = ``T_flange_cam``. With the
right X every view maps the board to the same ``T_base_board = T_base_flange · X ·
T_cam_board``; the residual is the RMS spread (mm) of the board's four outer corners over the
views about their mean, and the rotation residual (deg) the RMS angle to the mean rotation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import structlog

from cell.core.errors import StageError

log = structlog.get_logger(__name__)

METHODS: dict[str, int] = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
"""OpenCV's hand-eye methods by name."""


class CalibrationError(StageError):
    """The calibration could not be done: too few usable views, the board not in view, all
    solvers failed, or the result is implausible. The message says what to change."""


@dataclass(frozen=True)
class MethodResult:
    """One method's ``T_flange_cam`` (4×4, m) and its residuals (mm, deg); ``error``: why it
    failed (then ``T_flange_cam`` is None)."""

    method: str
    T_flange_cam: np.ndarray | None
    residual_mm: float = float("inf")
    residual_deg: float = float("inf")
    error: str = ""


@dataclass(frozen=True)
class HandEyeSolution:
    """The best method's result, every method's, and the board pose it implies."""

    best: MethodResult
    methods: tuple[MethodResult, ...]
    T_base_board: np.ndarray
    per_view_mm: tuple[float, ...] = field(default=())


def _mean_rotation(Rs: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.sum(Rs, axis=0))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def board_consistency(T_base_flange: list[np.ndarray], T_cam_board: list[np.ndarray], X: np.ndarray,
                      points: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(RMS corner spread mm, RMS rotation spread deg, per-view RMS mm, mean T_base_board) of
    the board poses ``T_base_flange · X · T_cam_board``; ``points``: N×3 board-frame points (m)."""
    Bs = np.array([F @ X @ C for F, C in zip(T_base_flange, T_cam_board)])
    P = np.einsum("vij,nj->vni", Bs[:, :3, :3], points) + Bs[:, None, :3, 3]
    mean = P.mean(axis=0)
    d = np.linalg.norm(P - mean, axis=2)
    per_view = np.sqrt(np.mean(d ** 2, axis=1)) * 1000.0
    R_mean = _mean_rotation(Bs[:, :3, :3])
    ang = [np.degrees(np.arccos(np.clip((np.trace(R_mean.T @ R) - 1) / 2, -1, 1))) for R in Bs[:, :3, :3]]
    T_mean = np.eye(4)
    T_mean[:3, :3] = R_mean
    T_mean[:3, 3] = Bs[:, :3, 3].mean(axis=0)
    return (float(np.sqrt(np.mean(d ** 2)) * 1000.0), float(np.sqrt(np.mean(np.square(ang)))), per_view, T_mean)


def solve_hand_eye(T_base_flange: list[np.ndarray], T_cam_board: list[np.ndarray], board_points: np.ndarray,
                   methods: tuple[str, ...] = tuple(METHODS)) -> HandEyeSolution:
    """Solve with each of ``methods`` and keep the one with the smallest corner residual.

    ``board_points``: board-frame points (m) scored by the residual (the outer corners).
    Raises :class:`CalibrationError` with fewer than 3 views or when every method fails.
    """
    if len(T_base_flange) != len(T_cam_board):
        raise ValueError("need one board pose per flange pose")
    if len(T_base_flange) < 3:
        raise CalibrationError(f"hand-eye calibration needs at least 3 views (better ≥ 10), got {len(T_base_flange)}")
    R_g = [np.asarray(F[:3, :3], dtype=np.float64) for F in T_base_flange]
    t_g = [np.asarray(F[:3, 3], dtype=np.float64).reshape(3, 1) for F in T_base_flange]
    R_t = [np.asarray(C[:3, :3], dtype=np.float64) for C in T_cam_board]
    t_t = [np.asarray(C[:3, 3], dtype=np.float64).reshape(3, 1) for C in T_cam_board]
    results: list[MethodResult] = []
    for name in methods:
        try:
            R, t = cv2.calibrateHandEye(R_g, t_g, R_t, t_t, method=METHODS[name])
        except cv2.error as exc:
            results.append(MethodResult(name, None, error=str(exc).strip().splitlines()[-1]))
            continue
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = np.asarray(t).reshape(3)
        if not np.all(np.isfinite(X)) or abs(np.linalg.det(R) - 1.0) > 1e-3:
            results.append(MethodResult(name, None, error="non-finite or non-rotation result"))
            continue
        mm, deg, _, _ = board_consistency(T_base_flange, T_cam_board, X, board_points)
        results.append(MethodResult(name, X, mm, deg))
        log.info("hand-eye method", method=name, residual_mm=mm, residual_deg=deg)
    ok = [r for r in results if r.T_flange_cam is not None]
    if not ok:
        raise CalibrationError("every hand-eye method failed: " + "; ".join(f"{r.method}: {r.error}" for r in results))
    best = min(ok, key=lambda r: r.residual_mm)
    assert best.T_flange_cam is not None
    _, _, per_view, T_board = board_consistency(T_base_flange, T_cam_board, best.T_flange_cam, board_points)
    return HandEyeSolution(best, tuple(results), T_board, tuple(float(v) for v in per_view))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error mm, rotation error deg) between two 4×4 transforms."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1000.0)
    c = (np.trace(T_est[:3, :3].T @ T_true[:3, :3]) - 1.0) / 2.0
    return dt, float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
