"""Rest-to-rest joint moves that any driver's ``execute`` accepts (calibration views, survey
views): a quintic in time per joint, scaled to stay inside the limits. Radians, seconds."""

from __future__ import annotations

import numpy as np

from cell.core.data import JointLimits, JointTrajectory


_QUINTIC_PEAK_V = 1.875
"""Peak speed of the rest-to-rest quintic, × distance / duration."""
_QUINTIC_PEAK_A = 5.7735
"""Peak acceleration of the quintic, × distance / duration²."""


def _quintic(T: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples every ``dt`` s of the rest-to-rest quintic over ``T`` s: (t, p, dp/dt, d²p/dt²),
    p going from 0 to 1."""
    n = int(np.ceil(T / dt)) + 1
    t = np.linspace(0.0, T, n)
    s = t / T
    p = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    pd = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    pdd = (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
    return t, p, pd, pdd


def joint_move(q_from: np.ndarray, q_to: np.ndarray, limits: JointLimits, *, velocity_scale: float = 0.2,
               acceleration_scale: float = 0.2, dt: float = 0.005, min_duration: float = 0.5) -> JointTrajectory:
    """A quintic (rest-to-rest) joint move sampled every ``dt`` s whose peak velocity and
    acceleration stay within the scaled limits (rad/s, rad/s²)."""
    q0 = np.asarray(q_from, dtype=np.float64)
    q1 = np.asarray(q_to, dtype=np.float64)
    dq = np.abs(q1 - q0)
    v = limits.velocity * velocity_scale
    a = limits.acceleration * acceleration_scale
    T = max(min_duration, float(np.max(_QUINTIC_PEAK_V * dq / v)), float(np.max(np.sqrt(_QUINTIC_PEAK_A * dq / a))))
    t, p, pd, pdd = _quintic(T, dt)
    d = q1 - q0
    return JointTrajectory(t=t, q=q0 + p[:, None] * d, qd=pd[:, None] * d, qdd=pdd[:, None] * d,
                           joint_names=limits.names)


def along(path: np.ndarray, limits: JointLimits, *, velocity_scale: float = 0.1, acceleration_scale: float = 0.1,
          dt: float = 0.005, min_duration: float = 0.2) -> JointTrajectory:
    """A rest-to-rest move through the joint positions ``path`` (K×n rad, linear between rows)
    on a quintic time law over the path's joint-space arc length (max-norm), scaled so that
    no joint exceeds ``velocity_scale`` / ``acceleration_scale`` of the slowest joint's limits
    (rad/s, rad/s²). For short, slow, densely sampled paths (a straight insertion, the way back
    out of one), where it needs no optimisation."""
    path = np.asarray(path, dtype=np.float64)
    if path.shape[0] < 2:
        path = np.vstack([path, path])
    seg = np.max(np.abs(np.diff(path, axis=0)), axis=1)
    u_knots = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(u_knots[-1])
    if length <= 1e-12:
        return JointTrajectory(t=np.array([0.0, min_duration]), q=np.vstack([path[0], path[0]]),
                               qd=np.zeros((2, path.shape[1])), qdd=np.zeros((2, path.shape[1])),
                               joint_names=limits.names)
    keep = np.concatenate([[True], seg > 1e-12])  # repeated rows would make u non-increasing
    path, u_knots = path[keep], u_knots[keep]
    v = float(np.min(limits.velocity)) * velocity_scale
    a = float(np.min(limits.acceleration)) * acceleration_scale
    T = max(min_duration, _QUINTIC_PEAK_V * length / v, float(np.sqrt(_QUINTIC_PEAK_A * length / a)))
    t, p, _, _ = _quintic(T, dt)
    u = length * p
    q = np.stack([np.interp(u, u_knots, path[:, j]) for j in range(path.shape[1])], axis=1)
    qd = np.gradient(q, t, axis=0)
    qd[0] = qd[-1] = 0.0
    qdd = np.gradient(qd, t, axis=0)
    return JointTrajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=limits.names)


def retrace(trajectory: JointTrajectory, t_stop: float, limits: JointLimits, *, velocity_scale: float = 0.1,
            acceleration_scale: float = 0.1, dt: float = 0.005, min_duration: float = 0.2) -> JointTrajectory:
    """A rest-to-rest move back along the path ``trajectory`` took from its start to ``t_stop``
    (s): the same joint positions in reverse (:func:`along`). The way out of a guarded move that
    stopped on contact: the path there was free, so the path back is too."""
    t_stop = float(min(max(t_stop, 0.0), trajectory.duration))
    keep = trajectory.t < t_stop
    path = np.vstack([trajectory.q[keep], trajectory.sample(t_stop)[None, :]])[::-1]
    return along(path, limits, velocity_scale=velocity_scale, acceleration_scale=acceleration_scale, dt=dt,
                 min_duration=min_duration)
