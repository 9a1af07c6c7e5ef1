"""Time parameterisation with TOPP-RA under joint velocity and acceleration limits, sampled at
the controller period and post-validated with the :class:`SafetyGuard`.

The geometric path is a cubic spline through *dense* joint waypoints (≤ ``max_step`` rad per
knot, path parameter = cumulative joint-space arc length, which avoids spline overshoot),
parameterised by ``ParametrizeConstAccel`` on a fixed grid. TOPP-RA's ``None`` (failure) is a
:class:`TrajectoryInfeasible`. The result is rest-to-rest, sampled every ``dt`` s; if the
sampled stream exceeds the scaled limits, time is stretched by the worst ratio and resampled.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import structlog

from cell.core.data import JointLimits, JointTrajectory
from cell.core.errors import SafetyViolation, TrajectoryInfeasible
from cell.core.robot.limits import JOINT_NAMES
from cell.core.safety.guard import SafetyGuard

log = structlog.get_logger(__name__)
logging.getLogger("toppra").setLevel(logging.ERROR)


@dataclass(frozen=True)
class TimingOptions:
    """``velocity_scale`` / ``acceleration_scale``: fractions of the limit table TOPP-RA may
    use; ``dt``: controller period (s) of the output samples; ``max_step``: largest joint
    change (rad) between spline knots; ``grid_min`` / ``grid_per_knot``: TOPP-RA grid size."""

    velocity_scale: float = 0.5
    acceleration_scale: float = 0.5
    dt: float = 0.005
    max_step: float = 0.05
    grid_min: int = 60
    grid_per_knot: int = 3


def densify(waypoints: np.ndarray, max_step: float) -> np.ndarray:
    """Insert linear-interpolation points so that no joint moves more than ``max_step`` (rad)
    between consecutive rows; duplicates are dropped."""
    W = np.asarray(waypoints, dtype=np.float64)
    out = [W[0]]
    for a, b in zip(W[:-1], W[1:]):
        d = float(np.max(np.abs(b - a)))
        if d < 1e-9:
            continue
        n = int(np.ceil(d / max_step))
        for k in range(1, n + 1):
            out.append(a + (b - a) * (k / n))
    return np.array(out)


def _stationary(q: np.ndarray, dt: float, names: tuple[str, ...]) -> JointTrajectory:
    q2 = np.vstack([q, q])
    return JointTrajectory(t=np.array([0.0, dt]), q=q2, qd=np.zeros_like(q2), qdd=np.zeros_like(q2), joint_names=names)


def sample(traj: object, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) of a TOPP-RA ``ParametrizeConstAccel`` trajectory at times ``t`` (s).

    The same formulas as ``traj(t, order)`` (constant path acceleration on each grid interval,
    s(t) = s_i + v_i·dt + u_i·dt²/2, then the path's derivatives), vectorised: toppra 0.6
    evaluates s(t) in a Python loop per sample and per order, ~1 ms per call here, three calls
    per sampling. Falls back to ``traj(t, order)`` if the parametrizer's fields differ."""
    try:
        ts, ss, vel, us, path = traj._ts, traj._ss, traj._velocities, traj._us, traj._path  # type: ignore[attr-defined]
    except AttributeError:
        return np.asarray(traj(t)), np.asarray(traj(t, 1)), np.asarray(traj(t, 2))  # type: ignore[operator]
    idx = np.minimum(np.searchsorted(ts, t, side="right") - 1, len(us) - 1)
    dt = t - ts[idx]
    u = us[idx]
    v = vel[idx] + dt * u
    s = ss[idx] + dt * vel[idx] + 0.5 * dt * dt * u
    d1 = np.asarray(path(s, 1))
    return np.asarray(path(s)), d1 * v[:, None], np.asarray(path(s, 2)) * (v * v)[:, None] + d1 * u[:, None]


def _sample_spline_time(traj: object, T: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = int(np.ceil(T / dt - 1e-9))
    t = np.minimum(np.arange(n + 1) * dt, T)
    if n >= 1 and t[-1] - t[-2] < 1e-6:
        t = t[:-1]
        t[-1] = T
    q, qd, qdd = sample(traj, t)
    return t, q, qd, qdd


@lru_cache(maxsize=32)
def _constraints(vlim: tuple[float, ...], alim: tuple[float, ...]) -> tuple:
    """TOPP-RA's joint velocity and acceleration constraints for these limits (rad/s, rad/s²),
    built once: their constructors format every limit into a string, which costs more than a
    short segment's parameterisation."""
    import toppra.constraint as constraint

    return (constraint.JointVelocityConstraint(np.array(vlim)),
            constraint.JointAccelerationConstraint(np.array(alim),
                                                   discretization_scheme=constraint.DiscretizationType.Interpolation))


def time_parameterize(waypoints: np.ndarray, limits: JointLimits, options: TimingOptions = TimingOptions(), *,
                      velocity_scale: float | None = None, name: str = "segment") -> JointTrajectory:
    """A rest-to-rest :class:`JointTrajectory` through ``waypoints`` (K×7 rad) within
    ``velocity_scale`` / ``acceleration_scale`` of ``limits``, sampled every ``options.dt`` s.
    Raises :class:`TrajectoryInfeasible` when TOPP-RA fails or validation cannot be met."""
    import toppra as ta
    import toppra.algorithm as algo

    vs = options.velocity_scale if velocity_scale is None else velocity_scale
    as_ = options.acceleration_scale
    W = densify(waypoints, options.max_step)
    names = JOINT_NAMES
    if W.shape[0] < 2:
        return _stationary(W[0], options.dt, names)
    seg = np.max(np.abs(np.diff(W, axis=0)), axis=1)
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
    ss = ss / ss[-1]
    bc = "clamped" if W.shape[0] > 2 else "natural"
    path = ta.SplineInterpolator(ss, W, bc_type=bc)
    cons = list(_constraints(tuple(np.asarray(limits.velocity, float) * vs), tuple(np.asarray(limits.acceleration, float) * as_)))
    N = max(options.grid_min, options.grid_per_knot * W.shape[0])
    grid = np.linspace(0.0, 1.0, N + 1)
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        code = getattr(getattr(inst, "problem_data", None), "return_code", "unknown")
        raise TrajectoryInfeasible(f"TOPP-RA failed to parameterise the {name} path "
                                   f"({W.shape[0]} knots, max step {float(seg.max()):.3f} rad): return code {code}")
    T = float(traj.duration)
    t, q, qd, qdd = _sample_spline_time(traj, T, options.dt)
    q[0], q[-1] = W[0], W[-1]
    qd[0] = qd[-1] = 0.0
    guard = SafetyGuard(limits, position_margin=0.0, velocity_scale=min(vs, 1.0), acceleration_scale=min(as_, 1.0))
    for _ in range(4):
        jt = JointTrajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=names)
        try:
            guard.check_trajectory(jt, dt=options.dt)
            return jt
        except SafetyViolation as exc:
            if exc.quantity not in ("velocity", "acceleration") or exc.limit is None or exc.value is None:
                raise TrajectoryInfeasible(f"{name}: {exc}") from exc
            ratio = abs(exc.value) / exc.limit
            stretch = max(ratio, 1.02) if exc.quantity == "velocity" else max(np.sqrt(ratio), 1.02)
            log.debug("stretching trajectory", segment=name, quantity=exc.quantity, ratio=round(ratio, 4))
            T *= stretch * 1.01
            ts = np.minimum(np.arange(int(np.ceil(T / options.dt - 1e-9)) + 1) * options.dt, T)
            if ts.shape[0] >= 2 and ts[-1] - ts[-2] < 1e-6:
                ts = ts[:-1]
                ts[-1] = T
            # time-scale the original parameterisation: q(t') = q_orig(t' / k)
            k = T / float(traj.duration)
            tu = np.minimum(ts / k, float(traj.duration))
            q, qd, qdd = sample(traj, tu)
            qd = qd / k
            qdd = qdd / (k * k)
            q[0], q[-1] = W[0], W[-1]
            qd[0] = qd[-1] = 0.0
            t = ts
    raise TrajectoryInfeasible(f"{name}: trajectory still exceeds the limits after time stretching")
