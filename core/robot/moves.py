"""Rest-to-rest joint moves that any driver's ``execute`` accepts (calibration views, survey
views): a quintic in time per joint, scaled to stay inside the limits. Radians, seconds."""

from __future__ import annotations

import numpy as np

from cell.core.data import JointLimits, JointTrajectory


def joint_move(q_from: np.ndarray, q_to: np.ndarray, limits: JointLimits, *, velocity_scale: float = 0.2,
               acceleration_scale: float = 0.2, dt: float = 0.005, min_duration: float = 0.5) -> JointTrajectory:
    """A quintic (rest-to-rest) joint move sampled every ``dt`` s whose peak velocity and
    acceleration stay within the scaled limits (rad/s, rad/s²)."""
    q0 = np.asarray(q_from, dtype=np.float64)
    q1 = np.asarray(q_to, dtype=np.float64)
    dq = np.abs(q1 - q0)
    v = limits.velocity * velocity_scale
    a = limits.acceleration * acceleration_scale
    T = max(min_duration, float(np.max(1.875 * dq / v)), float(np.max(np.sqrt(5.7735 * dq / a))))
    n = int(np.ceil(T / dt)) + 1
    t = np.linspace(0.0, T, n)
    s = t / T
    p = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    pd = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    pdd = (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
    d = q1 - q0
    return JointTrajectory(t=t, q=q0 + p[:, None] * d, qd=pd[:, None] * d, qdd=pdd[:, None] * d,
                           joint_names=limits.names)
