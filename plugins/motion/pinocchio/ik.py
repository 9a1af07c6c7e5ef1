"""Inverse kinematics of the TCP: pink's QP differential IK (qpsolvers: daqp, else quadprog)
with joint position and velocity limits and a posture task toward one consistent elbow-up
configuration, and a damped-least-squares (DLS) fallback with seeded restarts.

A solution is accepted only within ``pos_tol`` (1 mm) and ``rot_tol`` (0.5°) of the target and
inside the joint limits less ``limit_margin``; otherwise :class:`IKInfeasible` names the pose.
Frames: targets are ``T_world_tcp`` (4×4, m) in the robot base frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import qpsolvers
import structlog

from cell.core.errors import IKInfeasible
from cell.core.robot import description as desc
from cell.plugins.motion.pinocchio.model import RobotModel

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class IKOptions:
    """IK settings. ``pos_tol`` (m) / ``rot_tol`` (rad): acceptance; ``limit_margin`` (rad):
    kept clear of each position limit; ``dt`` (s): pink integration step; ``max_iters``: pink
    steps per attempt; ``posture_cost``: weight of the posture task; ``restarts``: DLS restarts
    from perturbed seeds; ``solver``: QP solver name (``daqp`` or ``quadprog``)."""

    pos_tol: float = 1e-3
    rot_tol: float = np.deg2rad(0.5)
    limit_margin: float = 0.04
    dt: float = 0.05
    max_iters: int = 120
    posture_cost: float = 1e-3
    restarts: int = 2
    solver: str = "daqp"
    converge_pos: float = 2e-5
    converge_rot: float = 2e-4


def pick_solver(preferred: str = "daqp") -> str:
    """``preferred`` if qpsolvers has it, else ``daqp`` or ``quadprog``."""
    avail = set(qpsolvers.available_solvers)
    for s in (preferred, "daqp", "quadprog"):
        if s in avail:
            return s
    raise RuntimeError(f"no QP solver among daqp/quadprog installed (have {sorted(avail)})")


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error rad) between two 4×4 poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    c = (np.trace(T_a[:3, :3].T @ T_b[:3, :3]) - 1.0) / 2.0
    return dp, float(np.arccos(np.clip(c, -1.0, 1.0)))


def posture_for(T_world_tcp: np.ndarray) -> np.ndarray:
    """The reference posture (rad) for a target: the elbow-up home configuration
    (:data:`cell.core.robot.description.HOME_Q`) turned about A1 toward the target."""
    q = np.array(desc.HOME_Q, dtype=np.float64)
    p = T_world_tcp[:3, 3]
    q[0] = float(np.arctan2(p[1], p[0]))
    return q


class IKSolver:
    """TCP inverse kinematics on a :class:`RobotModel` (see the module docstring)."""

    def __init__(self, robot: RobotModel, options: IKOptions = IKOptions()) -> None:
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask

        self.robot = robot
        self.opt = options
        self.solver = pick_solver(options.solver)
        self._pink = pink
        self._frame_task = FrameTask(desc.TCP, position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
        self._posture_task = PostureTask(cost=options.posture_cost)
        self._limits = [ConfigurationLimit(robot.model, config_limit_gain=0.6),
                        VelocityLimit(robot.model, np.array(robot.model.velocityLimit) * 4.0)]
        self.lo = robot.limits.lower + options.limit_margin
        self.hi = robot.limits.upper - options.limit_margin
        self.stats = {"pink": 0, "dls": 0, "fail": 0}

    # -- public ------------------------------------------------------------------------------
    def solve(self, T_world_tcp: np.ndarray, q_seed: np.ndarray | None = None, *,
              q_posture: np.ndarray | None = None, name: str = "target", max_iters: int | None = None) -> np.ndarray:
        """Joints (rad) that put the TCP at ``T_world_tcp`` (4×4, m). ``q_seed``: start (rad;
        default the reference posture); ``q_posture``: posture target (default
        :func:`posture_for`). Raises :class:`IKInfeasible` naming ``name`` and the pose."""
        q = self.try_solve(T_world_tcp, q_seed, q_posture=q_posture, max_iters=max_iters)
        if q is None:
            p = np.round(T_world_tcp[:3, 3], 4).tolist()
            z = np.round(T_world_tcp[:3, 2], 3).tolist()
            raise IKInfeasible(f"no IK solution within 1 mm / 0.5° and the joint limits for the {name} pose "
                               f"(TCP at {p} m, approach z {z})", T_world_tcp=np.array(T_world_tcp))
        return q

    def try_solve(self, T_world_tcp: np.ndarray, q_seed: np.ndarray | None = None, *,
                  q_posture: np.ndarray | None = None, max_iters: int | None = None,
                  thorough: bool = True) -> np.ndarray | None:
        """Like :meth:`solve` but returns None instead of raising. ``thorough=False`` skips the
        wrist / elbow restarts (fast rejection while screening grasp candidates)."""
        T = np.asarray(T_world_tcp, dtype=np.float64)
        post = posture_for(T) if q_posture is None else np.asarray(q_posture, dtype=np.float64)
        seed = post if q_seed is None else np.asarray(q_seed, dtype=np.float64)
        q = self._pink_solve(T, seed, post, max_iters or self.opt.max_iters)
        if q is not None and self.accept(q, T):
            self.stats["pink"] += 1
            return q
        # restarts: the same elbow-up posture with the wrist (A7) and A5 turned, then DLS
        for a7 in (1.6, -1.6, 2.8, -2.8) if thorough else ():
            for a5, a3 in ((0.0, 0.0), (1.2, 0.0), (-1.2, 0.0), (0.0, 0.9), (0.0, -0.9)):
                s = post.copy()
                s[6] = np.clip(post[6] + a7, self.lo[6], self.hi[6])
                s[4], s[2] = a5, a3
                q = self._pink_solve(T, s, s, max_iters or self.opt.max_iters)
                if q is not None and self.accept(q, T):
                    self.stats["pink"] += 1
                    return q
        rng = np.random.default_rng(abs(hash(T[:3, 3].round(6).tobytes())) % (2 ** 32))
        seeds = [post] + ([seed] if q_seed is not None else []) + [np.clip(post + rng.normal(0.0, 0.35, post.shape), self.lo, self.hi)
                                for _ in range(self.opt.restarts if thorough else 0)]
        for s in seeds:
            q = self._dls_solve(T, s, post)
            if q is not None and self.accept(q, T):
                self.stats["dls"] += 1
                return q
        self.stats["fail"] += 1
        return None

    def track(self, T_world_tcp: np.ndarray, q_seed: np.ndarray, iters: int = 8) -> np.ndarray | None:
        """Joints (rad) for a pose a small step (≈ 1 cm) from where ``q_seed`` puts the TCP:
        full damped Newton steps from ``q_seed`` (no posture pull, so the solution stays on the
        seed's branch), accepted like :meth:`try_solve`; None when it does not converge. Used
        along straight segments, where pink's QP per iteration costs ~10× more."""
        rm = self.robot
        model, data, fid = rm.model, rm.data, rm.tcp_id
        oMdes = pin.SE3(np.asarray(T_world_tcp[:3, :3], dtype=np.float64).copy(),
                        np.asarray(T_world_tcp[:3, 3], dtype=np.float64).copy())
        q = np.asarray(q_seed, dtype=np.float64).copy()
        for _ in range(iters):
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacement(model, data, fid)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err[:3]) < 1e-6 and np.linalg.norm(err[3:]) < 1e-5:
                break
            J = -pin.Jlog6(iMd.inverse()) @ pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            q = q - J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), err)
        if self.accept(q, T_world_tcp):
            self.stats["track"] = self.stats.get("track", 0) + 1
            return q
        return None

    def _close(self, q: np.ndarray, T: np.ndarray, tol: float) -> bool:
        dp, _ = pose_error(self.robot.fk(q), T)
        return dp < tol

    def accept(self, q: np.ndarray, T_world_tcp: np.ndarray) -> bool:
        """True when FK(q) is within the tolerances of ``T_world_tcp`` and q inside the limits
        less the margin."""
        if not np.all(np.isfinite(q)) or np.any(q < self.lo - 1e-9) or np.any(q > self.hi + 1e-9):
            return False
        dp, dr = pose_error(self.robot.fk(q), T_world_tcp)
        return dp <= self.opt.pos_tol and dr <= self.opt.rot_tol

    # -- pink --------------------------------------------------------------------------------
    def _pink_solve(self, T: np.ndarray, seed: np.ndarray, post: np.ndarray, iters: int) -> np.ndarray | None:
        pink = self._pink
        rm = self.robot
        q0 = np.clip(seed, self.lo, self.hi)
        try:
            conf = pink.Configuration(rm.model, rm.data, q0.copy())
        except Exception:  # noqa: BLE001 - outside limits
            return None
        self._frame_task.set_target(pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()))
        self._posture_task.set_target(post)
        dt = self.opt.dt
        for _ in range(iters):
            Tc = conf.get_transform_frame_to_world(desc.TCP)
            dp = float(np.linalg.norm(Tc.translation - T[:3, 3]))
            dr = float(np.linalg.norm(pin.log3(Tc.rotation.T @ T[:3, :3])))
            if dp < self.opt.converge_pos and dr < self.opt.converge_rot:
                break
            try:
                v = pink.solve_ik(conf, [self._frame_task, self._posture_task], dt, solver=self.solver,
                                  damping=1e-9, limits=self._limits, safety_break=False)
            except Exception:  # noqa: BLE001 - NoSolutionFound and solver errors
                return None
            conf.integrate_inplace(v, dt)
        q = np.array(conf.q)
        return np.clip(q, self.lo, self.hi) if np.all(np.isfinite(q)) else None

    # -- damped least squares ----------------------------------------------------------------
    def _dls_solve(self, T: np.ndarray, seed: np.ndarray, post: np.ndarray, iters: int = 150,
                   damp: float = 1e-6) -> np.ndarray | None:
        rm = self.robot
        model, data = rm.model, rm.data
        oMdes = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
        q = np.clip(seed, self.lo, self.hi).astype(np.float64)
        step = 0.5
        for _ in range(iters):
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacement(model, data, rm.tcp_id)
            iMd = data.oMf[rm.tcp_id].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err[:3]) < 1e-5 and np.linalg.norm(err[3:]) < 1e-4:
                return q
            J = pin.computeFrameJacobian(model, data, q, rm.tcp_id, pin.ReferenceFrame.LOCAL)
            J = -pin.Jlog6(iMd.inverse()) @ J
            JJt = J @ J.T + damp * np.eye(6)
            v = -J.T @ np.linalg.solve(JJt, err)
            # null-space pull toward the posture keeps the elbow consistent
            N = np.eye(model.nv) - np.linalg.pinv(J) @ J
            v += N @ (0.1 * (post - q))
            q = np.clip(q + step * v, self.lo, self.hi)
        return q
