"""TOPP-RA timing of a straight joint-space move, for ``cell iiwa move`` and the tests.

The path is the straight line from ``q0`` to ``q1`` (densified so no joint moves more than
``max_step`` rad between spline knots), parameterised with ``ParametrizeConstAccel`` under
the scaled velocity and acceleration limits, sampled every ``dt`` s, rest to rest, then
post-validated with the :class:`SafetyGuard` (time stretched by the worst ratio if needed).
"""

from __future__ import annotations

import logging

import numpy as np

from cell.core.data import JointLimits, JointTrajectory
from cell.core.errors import SafetyViolation, TrajectoryInfeasible
from cell.core.safety.guard import SafetyGuard

logging.getLogger("toppra").setLevel(logging.ERROR)


def joint_move(q0: np.ndarray, q1: np.ndarray, limits: JointLimits, *, velocity_scale: float = 0.2,
               acceleration_scale: float = 0.2, dt: float = 0.005, max_step: float = 0.05) -> JointTrajectory:
    """A rest-to-rest TOPP-RA trajectory from ``q0`` to ``q1`` (rad) within the scaled
    limits, sampled every ``dt`` s. Raises :class:`TrajectoryInfeasible`."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    names = limits.names
    d = float(np.max(np.abs(q1 - q0)))
    if d < 1e-9:
        q = np.vstack([q0, q0])
        return JointTrajectory(t=np.array([0.0, dt]), q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), joint_names=names)
    k = max(int(np.ceil(d / max_step)), 1) + 1
    s = np.linspace(0.0, 1.0, k)
    W = q0 + s[:, None] * (q1 - q0)
    # evenly spaced collinear knots with not-a-knot ends: the spline is exactly the straight line
    # at constant path speed ("clamped" ends zero dq/ds there and made TOPP-RA fail as
    # uncontrollable on some starts)
    path = ta.SplineInterpolator(s, W)
    vlim = np.asarray(limits.velocity) * velocity_scale
    alim = np.asarray(limits.acceleration) * acceleration_scale
    cons = [constraint.JointVelocityConstraint(vlim),
            constraint.JointAccelerationConstraint(alim, discretization_scheme=constraint.DiscretizationType.Interpolation)]
    inst = algo.TOPPRA(cons, path, gridpoints=np.linspace(0.0, 1.0, max(200, 3 * k) + 1),
                       parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        code = getattr(getattr(inst, "problem_data", None), "return_code", "unknown")
        raise TrajectoryInfeasible(f"TOPP-RA failed for the joint move: return code {code}")
    T0 = float(traj.duration)
    guard = SafetyGuard(limits, position_margin=0.0, velocity_scale=velocity_scale, acceleration_scale=acceleration_scale)
    stretch = 1.0
    for _ in range(6):
        T = T0 * stretch
        n = int(np.ceil(T / dt - 1e-9))
        t = np.minimum(np.arange(n + 1) * dt, T)
        if n >= 1 and t[-1] - t[-2] < 1e-6:
            t = t[:-1]
            t[-1] = T
        tu = np.minimum(t / stretch, T0)
        q = np.asarray(traj(tu))
        qd = np.asarray(traj(tu, 1)) / stretch
        qdd = np.asarray(traj(tu, 2)) / stretch ** 2
        q[0], q[-1] = q0, q1
        qd[0] = qd[-1] = 0.0
        jt = JointTrajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=names)
        try:
            guard.check_trajectory(jt, dt=dt)
            return jt
        except SafetyViolation as exc:
            if exc.quantity not in ("velocity", "acceleration") or not exc.limit or exc.value is None:
                raise TrajectoryInfeasible(str(exc)) from exc
            r = abs(exc.value) / exc.limit
            stretch *= 1.02 * (r if exc.quantity == "velocity" else np.sqrt(r))
    raise TrajectoryInfeasible("joint move still exceeds the limits after time stretching")
