"""Calibration views: camera poses around the board, flange IK for them, and smooth joint
moves that any driver's ``execute`` accepts.

Frames: ``base`` is the robot base (the Pinocchio model's root, the driver's world for a
base at the origin), ``flange`` the robot's flange, ``cam`` the OpenCV optical frame, ``board``
the ChArUco board frame (z into the board). Metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cell.core.data import JointLimits
from cell.core.geometry import look_at
from cell.core.robot.description import FLANGE
from cell.core.robot.kinematics import load_pinocchio_model


@dataclass(frozen=True)
class ViewOptions:
    """Where the camera goes: ``n_views`` poses at ``distance`` (m, ± ``distance_spread``)
    from the board centre, tilted from the board normal by ``tilt_deg`` (one ring per value),
    rolled about the viewing axis by up to ± ``roll_deg``; ``seed`` for the small jitter."""

    n_views: int = 14
    distance: float = 0.30
    distance_spread: float = 0.04
    tilt_deg: tuple[float, ...] = (18.0, 32.0)
    roll_deg: float = 25.0
    seed: int = 0


def camera_views(T_base_board: np.ndarray, board_centre: np.ndarray, T_base_cam_ref: np.ndarray,
                 options: ViewOptions = ViewOptions()) -> list[np.ndarray]:
    """Camera poses (``T_base_cam``) looking at the board centre from rings of tilt about the
    board normal, ordered by azimuth so consecutive moves are short; image-down follows the
    reference camera's (``T_base_cam_ref``) with alternating roll offsets."""
    rng = np.random.default_rng(options.seed)
    c = T_base_board[:3, :3] @ board_centre + T_base_board[:3, 3]
    n = -T_base_board[:3, 2]  # towards the viewer
    u = T_base_board[:3, 0]
    v = np.cross(n, u)
    down_ref = T_base_cam_ref[:3, 1]
    views = []
    k = options.n_views
    for i in range(k):
        az = 2 * np.pi * i / k + rng.uniform(-0.1, 0.1)
        tilt = np.radians(options.tilt_deg[i % len(options.tilt_deg)] + rng.uniform(-3, 3))
        d = options.distance + options.distance_spread * np.sin(3.0 * az + 0.5)
        eye = c + d * (np.cos(tilt) * n + np.sin(tilt) * (np.cos(az) * u + np.sin(az) * v))
        target = c + rng.uniform(-0.015, 0.015, 3) * np.array([1, 1, 0])
        T = look_at(eye, target, down_ref)
        roll = np.radians(options.roll_deg) * (1 if i % 2 else -1) * rng.uniform(0.5, 1.0)
        Rz = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]])
        T[:3, :3] = T[:3, :3] @ Rz
        views.append(T)
    return views


class FlangeKinematics:
    """Forward and inverse kinematics of the flange (arm-only Pinocchio model of the project URDF)."""

    def __init__(self, limits: JointLimits) -> None:
        self.model = load_pinocchio_model()
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(FLANGE)
        self.limits = limits

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``T_base_flange`` (4×4, m) at joints ``q`` (rad)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return np.array(self.data.oMf[self.fid].homogeneous)

    def ik(self, T_base_flange: np.ndarray, q_seed: np.ndarray, *, margin: float = 0.08, iters: int = 300,
           pos_tol: float = 5e-4, rot_tol: float = np.radians(0.2)) -> np.ndarray | None:
        """Damped-least-squares IK from ``q_seed`` within the limits less ``margin`` (rad);
        None when it does not converge to ``pos_tol`` (m) / ``rot_tol`` (rad)."""
        goal = pin.SE3(T_base_flange[:3, :3].copy(), T_base_flange[:3, 3].copy())
        lo = self.limits.lower + margin
        hi = self.limits.upper - margin
        q = np.clip(np.asarray(q_seed, dtype=np.float64).copy(), lo, hi)
        for _ in range(iters):
            pin.framesForwardKinematics(self.model, self.data, q)
            iMd = self.data.oMf[self.fid].actInv(goal)
            err = pin.log(iMd).vector
            if np.linalg.norm(err[:3]) < pos_tol and np.linalg.norm(err[3:]) < rot_tol:
                return q
            J = pin.computeFrameJacobian(self.model, self.data, q, self.fid)
            J = -pin.Jlog6(iMd.inverse()) @ J
            dq = -J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
            q = np.clip(pin.integrate(self.model, q, 0.5 * dq), lo, hi)
        return None
