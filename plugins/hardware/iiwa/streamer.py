"""The client application of the FRI loop: a joint-position overlay that streams checked
trajectories and holds otherwise, with every command it sends passing the safety guard.

:class:`JointStreamer` implements the :class:`~cell.plugins.hardware.iiwa.session.LBRClient`
callbacks:

* **monitoring** (MONITORING_WAIT / READY): echo ``commandedJointPosition`` (the controller
  ignores it) if it lies inside the guarded limits, else nothing;
* **COMMANDING_WAIT**: echo the ipo position (the interpolator's setpoint) if it is inside the
  limits and within one cycle at full speed of the measured position; otherwise the last good
  command, or the measured position, so that the controller never activates on a setpoint it
  should not have;
* **COMMANDING_ACTIVE**: on the first cycle the hold is the ipo position, checked like any
  command against the last command sent (or the measured position); if it fails, the hold is
  the last good command, else the measured position, else nothing is sent (the controller then
  ends the session). Afterwards it holds, or streams a submitted job.

The per-cycle check is :meth:`SafetyGuard.check_command` with the time between commands
measured on the client's own clock (the mean over the last ``clock_window`` replies, never more
than the period the controller declares), so a controller that declares 100 ms and sends every
5 ms cannot make a stream move 20 × faster than it was checked for.

Streaming: a job's stream (M×7 rad, one row per command period, already checked by
:meth:`SafetyGuard.check_trajectory`) is *rebased* on the position held when it starts: row 0
is moved there and the offset fades out linearly, so the goal is reached exactly and the first
step is a normal one. An offset beyond the guard's ``start_tolerance`` aborts the job. A
violation, a quality below GOOD, a safety state other than normal, leaving COMMANDING_ACTIVE, or
an implausible monitoring message (e.g. a non-finite measured position) aborts the job with
the arm holding the last good command.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cell.core.errors import DriverFault, SafetyViolation
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa._log import get_logger
from cell.plugins.hardware.iiwa.codec import DecodeError
from cell.plugins.hardware.iiwa.fri_schema import ConnectionQuality, SafetyState, SessionState
from cell.plugins.hardware.iiwa.session import Command

if TYPE_CHECKING:
    from cell.plugins.hardware.iiwa.session import FriSession

log = get_logger(__name__)


@dataclass
class StreamJob:
    """A submitted command stream (M×n rad) and its outcome."""

    stream: np.ndarray
    done: threading.Event = field(default_factory=threading.Event)
    error: Exception | None = None
    started_at: float | None = None
    finished_at: float | None = None
    index: int = 0
    offset: np.ndarray | None = None
    max_step: float = 0.0
    """Largest |Δq| of any joint between two sent commands while this job ran (rad)."""

    def wait(self, timeout: float | None = None) -> bool:
        return self.done.wait(timeout)


class JointStreamer:
    """Joint-position overlay client application (see the module docstring).

    ``guard``: the arm's safety guard; ``n``: joints; ``clock_window``: replies over which the
    client measures its command period."""

    def __init__(self, guard: SafetyGuard, n: int = 7, clock_window: int = 8) -> None:
        self.guard = guard
        self.n = n
        self.hold: np.ndarray | None = None
        """The last command sent in COMMANDING_ACTIVE (rad), None outside commanding."""
        self.last_good: np.ndarray | None = None
        """The last command sent in a commanding state (rad), None outside commanding."""
        self._pending: StreamJob | None = None
        self.job: StreamJob | None = None
        self.max_step_seen = 0.0
        """Largest per-cycle |Δq| sent while commanding, over the whole run (rad)."""
        self.max_step_ratio = 0.0
        """Largest per-cycle |Δq| / (v_max · dt) sent while commanding, dt on the client's clock."""
        self.abort_reason: str | None = None
        self.refused = 0
        """Commands the guard refused (each one replaced by a hold or by no reply)."""
        self._times = np.zeros(clock_window + 1)
        self._nt = 0

    # --- jobs -----------------------------------------------------------------------------------

    def submit(self, job: StreamJob) -> None:
        """Queue ``job``; it starts on the next COMMANDING_ACTIVE cycle."""
        if self._pending is not None or (self.job is not None and not self.job.done.is_set()):
            raise DriverFault("a trajectory is already streaming")
        self._pending = job

    @property
    def busy(self) -> bool:
        """True while a job is pending or streaming."""
        return self._pending is not None or self.job is not None

    def cancel(self, reason: str) -> None:
        """Abort the pending or running stream (the arm holds)."""
        job = self._pending or self.job
        self._pending = None
        if job is not None and not job.done.is_set():
            self._finish(job, DriverFault(reason))

    def _finish(self, job: StreamJob, error: Exception | None) -> None:
        job.error = error
        job.finished_at = time.monotonic()
        if error is not None:
            self.abort_reason = str(error)
            log.warning("fri stream aborted", reason=str(error), at_row=job.index)
        if self.job is job:
            self.job = None
        job.done.set()

    # --- the client's clock ---------------------------------------------------------------------

    def _tick(self, t: float) -> None:
        w = self._times.shape[0]
        self._times[self._nt % w] = t
        self._nt += 1

    def period(self, session: "FriSession") -> float:
        """Seconds between commands for the per-cycle check: the mean interval of the last
        replies on the client's clock, at most the controller's declared command period."""
        declared = session.command_period
        w = self._times.shape[0]
        k = min(self._nt, w) - 1
        if k < 1:
            return declared
        newest = self._times[(self._nt - 1) % w]
        oldest = self._times[(self._nt - 1 - k) % w]
        own = (newest - oldest) / k
        return min(declared, own) if declared > 0 else own

    # --- guarded values -------------------------------------------------------------------------

    def _inside(self, q: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(q)) and np.all(q >= self.guard.lower) and np.all(q <= self.guard.upper))

    def _measured(self, session: "FriSession") -> np.ndarray | None:
        m = session.measured_q
        if m is None:
            return None
        q = np.array(m, dtype=np.float64)
        return q if q.shape == (self.n,) and self._inside(q) else None

    def _fallback(self, session: "FriSession") -> np.ndarray | None:
        """The last good command, else the measured position, else None (no reply)."""
        if self.last_good is not None and self._inside(self.last_good):
            return self.last_good
        return self._measured(session)

    def _refuse(self, what: str, exc: SafetyViolation) -> None:
        self.refused += 1
        log.warning("fri command refused by the guard", what=what, error=str(exc))

    # --- LBRClient callbacks ----------------------------------------------------------------

    def on_state_change(self, old: SessionState, new: SessionState, session: "FriSession") -> None:
        log.info("fri session state", old=old.name, new=new.name, quality=session.quality.name)
        if old == SessionState.COMMANDING_ACTIVE:
            self.hold = None
            if self._pending is not None:
                self.cancel(f"the controller ended the overlay (session {new.name}) before the stream started")
            if self.job is not None:
                self._finish(self.job, DriverFault(f"the controller ended the overlay (session {new.name}, "
                                                   f"quality {session.quality.name}, safety "
                                                   f"{session.safety_state.name}); the arm holds"))
        if new in (SessionState.IDLE, SessionState.MONITORING_WAIT, SessionState.MONITORING_READY):
            self.last_good = None
            self.hold = None
        if new == SessionState.IDLE and self._pending is not None:
            self.cancel("the FRI session closed (IDLE)")

    def on_dropped(self, error: DecodeError, session: "FriSession") -> None:
        if self.job is not None:
            self._finish(self.job, DriverFault(f"the controller sent an implausible message ({error}); "
                                               f"the arm holds"))

    def monitor(self, session: "FriSession") -> Command | None:
        self._tick(session.rx_time)
        q = np.array(session.commanded_q, dtype=np.float64)
        if q.shape == (self.n,) and self._inside(q):
            return Command(session.commanded_q)
        m = self._measured(session)
        return None if m is None else Command(m.tolist())

    def wait_for_command(self, session: "FriSession") -> Command | None:
        self._tick(session.rx_time)
        echo = session.echo_ipo()
        ipo = np.array(echo.q, dtype=np.float64)
        meas = self._measured(session)
        try:
            if meas is None:
                raise SafetyViolation("no measured position inside the limits", quantity="position")
            self.guard.check_command(ipo, meas, self.period(session))
        except SafetyViolation as exc:
            self._refuse("ipo echo in COMMANDING_WAIT", exc)
            q = self._fallback(session)
            return None if q is None else Command(q.tolist(), echo.torque, echo.wrench)
        self.last_good = ipo
        return echo

    def command(self, session: "FriSession") -> Command | None:
        self._tick(session.rx_time)
        dt = self.period(session)
        if self.hold is None:
            ipo = session.ipo_q
            cand = None if ipo is None else np.array(ipo, dtype=np.float64)
            ref = self.last_good if self.last_good is not None else self._measured(session)
            try:
                if cand is None or ref is None:
                    raise SafetyViolation("no ipo or reference position at activation", quantity="position")
                self.guard.check_command(cand, ref, dt)
            except SafetyViolation as exc:
                self._refuse("hold at activation", exc)
                cand = self._fallback(session)
                if cand is None:
                    self.cancel("no safe position to hold at activation; the controller gets no reply")
                    return None
            self.hold = cand
            self.last_good = cand
        prev = self.hold
        bad = session.quality < ConnectionQuality.GOOD or session.safety_state != SafetyState.NORMAL_OPERATION
        if self._pending is not None and self.job is None:
            self._start(prev, bad, session)
        job = self.job
        if job is not None:
            if bad:
                self._finish(job, DriverFault(
                    f"stopped streaming: connection quality {session.quality.name}, safety state "
                    f"{session.safety_state.name}; the arm holds"))
            else:
                self._advance(job, prev, dt)
        return Command(self.hold.tolist())

    def _start(self, prev: np.ndarray, bad: bool, session: "FriSession") -> None:
        job, self._pending = self._pending, None
        assert job is not None
        offset = prev - job.stream[0]
        if bad:
            self._finish(job, DriverFault(f"not streaming: quality {session.quality.name}, safety "
                                          f"{session.safety_state.name}"))
        elif not np.all(np.abs(offset) <= self.guard.start_tolerance):
            j = int(np.argmax(np.where(np.isfinite(offset), np.abs(offset), np.inf)))
            self._finish(job, SafetyViolation(
                f"trajectory starts {abs(offset[j]):.4g} rad away from the held position of "
                f"{self.guard.names[j]} (tolerance {self.guard.start_tolerance})",
                joint=self.guard.names[j], quantity="start", value=float(offset[j]),
                limit=self.guard.start_tolerance))
        else:
            job.offset = offset
            job.started_at = time.monotonic()
            job.index = 1 if job.stream.shape[0] > 1 else 0  # row 0 + offset == the held position
            self.job = job

    def _advance(self, job: StreamJob, prev: np.ndarray, dt: float) -> None:
        m = job.stream.shape[0]
        k = job.index
        w = 1.0 - k / (m - 1) if m > 1 else 0.0
        if job.offset is None:
            raise RuntimeError("a streaming job advanced before it was started (no offset)")
        q = job.stream[k] + job.offset * w
        try:
            self.guard.check_command(q, prev, dt)
        except SafetyViolation as exc:
            self.refused += 1
            self._finish(job, exc)
            return
        step = np.abs(q - prev)
        smax = float(np.max(step))
        job.max_step = max(job.max_step, smax)
        self.max_step_seen = max(self.max_step_seen, smax)
        if dt > 0:
            self.max_step_ratio = max(self.max_step_ratio, float(np.max(step / (self.guard.v_max * dt))))
        self.hold = q
        self.last_good = q
        job.index = k + 1
        if job.index >= m:
            self._finish(job, None)
