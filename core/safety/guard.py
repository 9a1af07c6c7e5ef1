"""The joint-space safety guard every driver runs, simulated or real.

The guard checks what will actually be streamed to the arm: a trajectory is first resampled at
the controller period ``dt`` into a command stream (positions at ``t_k = min(k·dt, T)``), and
that stream is checked with finite differences at ``dt``. A driver must stream exactly the
array :meth:`SafetyGuard.check_trajectory` returns, so what was checked is what is executed.

Two entry points:

* :meth:`SafetyGuard.check_trajectory` — before motion: joint names, NaN, start close to the
  measured ``q``, positions inside the limits less ``position_margin``, velocities and
  accelerations within the (scaled) limits plus a small tolerance. By default the robot is
  taken to be at rest before and after the stream (``from_rest`` / ``to_rest``), so a stream
  that starts or stops moving abruptly is refused like on hardware.
* :meth:`SafetyGuard.check_command` — every cycle: NaN, position limits (same margin), and a
  step no larger than ``v_max·dt``. **On a violation the caller must not send ``q_cmd``: it
  keeps sending the last good command (hold position) and stops the motion.**

Both raise :class:`cell.core.errors.SafetyViolation` with ``joint`` (name), ``quantity``
(``joint_names``, ``nan``, ``start``, ``position``, ``velocity``, ``acceleration``, ``period``), ``value``
and ``limit`` in SI units (rad, rad/s, rad/s²). Pure numpy; a 10 s trajectory at 5 ms checks
in about a millisecond.
"""

from __future__ import annotations

import numpy as np

from cell.core.data import JointLimits, JointTrajectory
from cell.core.errors import SafetyViolation

def _check_period(dt: float) -> None:
    """A command period must be a positive, finite number of seconds."""
    try:
        ok = float(dt) > 0.0 and np.isfinite(float(dt))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise SafetyViolation(f"the command period must be a positive, finite time in s, got {dt!r}", quantity="period",
                              value=None, limit=None)


_UNITS = {"position": "rad", "start": "rad", "velocity": "rad/s", "acceleration": "rad/s²"}


class SafetyGuard:
    """Joint limit guard for one arm.

    ``limits``: the arm's limits (positions rad, velocities rad/s, accelerations rad/s²).
    ``position_margin``: rad kept clear of each position limit (both ends). ``velocity_scale``
    / ``acceleration_scale``: fractions of the limits that are allowed (e.g. 0.2 for first
    hardware runs). ``velocity_tolerance`` / ``acceleration_tolerance``: relative slack on
    the scaled limits for finite-difference noise (0.02 = 2 %). ``start_tolerance``: rad the
    first sample may differ from the measured position. ``interpolation``: how trajectories
    are resampled, ``"hermite"`` (cubic through ``q`` and ``qd`` at the samples; exact when the
    samples already lie on the ``dt`` grid) or ``"linear"`` (as :meth:`JointTrajectory.sample`).
    """

    def __init__(self, limits: JointLimits, *, position_margin: float = 0.035, velocity_scale: float = 1.0,
                 acceleration_scale: float = 1.0, velocity_tolerance: float = 0.02,
                 acceleration_tolerance: float = 0.10, start_tolerance: float = 0.01,
                 interpolation: str = "hermite") -> None:
        if not isinstance(limits, JointLimits):
            raise TypeError("limits must be a JointLimits")
        if interpolation not in ("hermite", "linear"):
            raise ValueError(f"interpolation must be 'hermite' or 'linear', got {interpolation!r}")
        if position_margin < 0 or np.any(limits.lower + position_margin >= limits.upper - position_margin):
            raise ValueError(f"position_margin {position_margin} leaves no admissible range")
        for name, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
            if not 0 < v <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {v}")
        self.limits = limits
        self.position_margin = float(position_margin)
        self.velocity_scale = float(velocity_scale)
        self.acceleration_scale = float(acceleration_scale)
        self.velocity_tolerance = float(velocity_tolerance)
        self.acceleration_tolerance = float(acceleration_tolerance)
        self.start_tolerance = float(start_tolerance)
        self.interpolation = interpolation
        self.names: tuple[str, ...] = limits.names
        self.lower: np.ndarray = limits.lower + self.position_margin
        """Lowest admissible position per joint (rad): the limit plus the margin."""
        self.upper: np.ndarray = limits.upper - self.position_margin
        """Highest admissible position per joint (rad): the limit less the margin."""
        self.v_max: np.ndarray = limits.velocity * self.velocity_scale * (1.0 + self.velocity_tolerance)
        """Admissible speed per joint (rad/s), tolerance included."""
        self.a_max: np.ndarray = limits.acceleration * self.acceleration_scale * (1.0 + self.acceleration_tolerance)
        """Admissible acceleration per joint (rad/s²), tolerance included."""

    # --- resampling ---------------------------------------------------------------------------

    def resample(self, traj: JointTrajectory, dt: float = 0.005) -> np.ndarray:
        """The command stream of ``traj`` at period ``dt`` (s): an M×n array of positions (rad)
        at ``t_k = min(k·dt, T)``, k = 0 … ceil(T/dt); the last row is the final sample."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        t, q = traj.t, traj.q
        T = float(t[-1])
        m = int(np.ceil(T / dt - 1e-9)) + 1
        ts = np.minimum(np.arange(m) * dt, T)
        if t.shape[0] == 1:
            return np.repeat(q[:1], m, axis=0)
        i = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.shape[0] - 2)
        h = (t[i + 1] - t[i])[:, None]
        s = ((ts - t[i])[:, None]) / h
        q0, q1 = q[i], q[i + 1]
        if self.interpolation == "linear":
            return q0 + s * (q1 - q0)
        v0, v1 = traj.qd[i] * h, traj.qd[i + 1] * h
        s2, s3 = s * s, s * s * s
        return ((2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * v0
                + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * v1)

    # --- checks ------------------------------------------------------------------------------

    def check_trajectory(self, traj: JointTrajectory, dt: float = 0.005, *, q_start: np.ndarray | None = None,
                         from_rest: bool = True, to_rest: bool = True) -> np.ndarray:
        """Check ``traj`` as it will be streamed at period ``dt`` (s) and return the stream
        (M×n positions, rad) to send, one row per cycle.

        ``q_start``: the measured joint positions (rad); the first sample must lie within
        ``start_tolerance`` of it. ``from_rest`` / ``to_rest``: the arm holds still before /
        after the stream (a hold sample is prepended / appended for the finite differences).
        Raises :class:`SafetyViolation` on the earliest violation in time.
        """
        _check_period(dt)
        if tuple(traj.joint_names) != self.names:
            raise SafetyViolation(
                f"trajectory joints {list(traj.joint_names)} do not match the guarded arm's {list(self.names)}",
                quantity="joint_names")
        for arr in (traj.q, traj.qd):
            self._check_finite(arr, traj.t)
        stream = self.resample(traj, dt)
        self._check_finite(stream, None, dt)
        if q_start is not None:
            q_start = np.asarray(q_start, dtype=np.float64).reshape(-1)
            if q_start.shape[0] != len(self.names) or not np.all(np.isfinite(q_start)):
                raise SafetyViolation("measured q_start is malformed or not finite", quantity="start")
            err = np.abs(stream[0] - q_start)
            if np.any(err > self.start_tolerance):
                j = int(np.argmax(err))
                self._raise("start", j, float(stream[0, j] - q_start[j]), self.start_tolerance, 0.0,
                            f"trajectory starts {err[j]:.4g} rad away from the measured position of")
        self._check_positions(stream, dt)
        ext = stream
        if from_rest or to_rest:
            parts = ([stream[:1]] if from_rest else []) + [stream] + ([stream[-1:]] if to_rest else [])
            ext = np.concatenate(parts, axis=0)
        t0 = -dt if from_rest else 0.0
        if ext.shape[0] >= 2:
            v = np.diff(ext, axis=0) / dt
            self._check_rate(v, self.v_max, "velocity", t0 + dt / 2, dt)
            if v.shape[0] >= 2:
                a = np.diff(v, axis=0) / dt
                self._check_rate(a, self.a_max, "acceleration", t0 + dt, dt)
        stream.setflags(write=False)
        return stream

    def check_command(self, q_cmd: np.ndarray, q_prev_cmd: np.ndarray, dt: float) -> None:
        """Per-cycle check of the next command ``q_cmd`` (rad) after ``q_prev_cmd`` (rad), sent
        ``dt`` (s) apart: finite, inside the position limits less the margin, and
        ``|q_cmd − q_prev_cmd| ≤ v_max·dt``. ``dt`` is the time that really elapses between the
        two commands, measured on the caller's own clock (not a period the other side declares):
        a step that is fine at the nominal period is refused when the commands come faster. On
        :class:`SafetyViolation` the caller keeps sending ``q_prev_cmd`` (holds the last good
        command) and aborts the motion."""
        _check_period(dt)
        q = np.asarray(q_cmd, dtype=np.float64)
        if q.shape != self.lower.shape:
            raise SafetyViolation(f"command has shape {q.shape}, expected {self.lower.shape}", quantity="joint_names")
        if not np.all(np.isfinite(q)):
            j = int(np.argmin(np.isfinite(q)))
            self._raise("nan", j, float(q[j]), None, None, "command is not finite for")
        if np.any(q < self.lower) or np.any(q > self.upper):
            self._check_positions(q[None, :], None)
        step = np.abs(q - np.asarray(q_prev_cmd, dtype=np.float64))
        lim = self.v_max * dt
        if not np.all(step <= lim):  # also catches a NaN previous command
            j = int(np.argmax(np.where(np.isfinite(step), step / lim, np.inf)))
            self._raise("velocity", j, float(step[j] / dt), float(self.v_max[j]), None,
                        "command step too large for")

    # --- helpers -----------------------------------------------------------------------------

    def _check_finite(self, arr: np.ndarray, t: np.ndarray | None, dt: float = 0.0) -> None:
        bad = ~np.isfinite(arr)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            when = float(t[k]) if t is not None else k * dt
            self._raise("nan", int(j), float(arr[k, j]), None, when, "non-finite value for")

    def _check_positions(self, stream: np.ndarray, dt: float | None) -> None:
        over = stream > self.upper
        under = stream < self.lower
        bad = over | under
        if bad.any():
            k = int(np.argmax(bad.any(axis=1)))
            excess = np.maximum(stream[k] - self.upper, self.lower - stream[k])
            j = int(np.argmax(excess))
            limit = float(self.upper[j] if over[k, j] else self.lower[j])
            self._raise("position", j, float(stream[k, j]), limit, None if dt is None else k * dt,
                        f"position outside the limits (margin {self.position_margin} rad) for")

    def _check_rate(self, x: np.ndarray, lim: np.ndarray, quantity: str, t0: float, dt: float) -> None:
        ratio = np.abs(x) / lim
        bad = ratio > 1.0
        if bad.any():
            k = int(np.argmax(bad.any(axis=1)))
            j = int(np.argmax(ratio[k]))
            self._raise(quantity, j, float(x[k, j]), float(lim[j]), t0 + k * dt, f"{quantity} too high for")

    def _raise(self, quantity: str, j: int, value: float, limit: float | None, when: float | None,
               what: str) -> None:
        name = self.names[j]
        unit = _UNITS.get(quantity, "")
        msg = f"{what} {name}: {value:.6g} {unit}".rstrip()
        if limit is not None:
            msg += f" (limit {limit:.6g} {unit})".replace(" )", ")")
        if when is not None:
            msg += f" at t = {when:.3f} s"
        raise SafetyViolation(msg, joint=name, quantity=quantity, value=value, limit=limit)
