"""The FRI client: one UDP socket, a real-time thread, and a joint-position overlay streamer.

:class:`FriClient` binds ``bind_host:port`` (30200 by default), accepts datagrams only from the
configured controller address (others are dropped and counted), runs :class:`FriSession`
on its own thread and answers the sender. :class:`JointStreamer` is the client application:
in monitoring states it echoes the commanded position, in COMMANDING_WAIT the ipo position, in
COMMANDING_ACTIVE it holds its last command or streams a submitted trajectory.

Streaming: :meth:`FriClient.submit` hands over a command stream (M×7 rad, one row per
command period, already checked by :meth:`SafetyGuard.check_trajectory`). When the stream
starts — on the first COMMANDING_ACTIVE cycle after submission — it is *rebased* on the
position the controller holds then (the ipo position at activation, or our last command while
active): the first row is moved there and the offset fades out linearly over the stream, so the
goal is reached exactly and the first step is a normal one. An offset larger than the guard's
``start_tolerance`` aborts instead. Every cycle the guard's :meth:`check_command` runs before
sending; on a violation the last good command is held and the stream aborted. The stream is
also aborted, holding, when the quality falls below GOOD, the safety state is not normal, or
the session leaves COMMANDING_ACTIVE.

The loop preallocates its receive buffer and the encoder template; decoding still creates small
dicts per message. It runs in a thread of the caller's process (GIL shared): keep heavy Python
work in other processes for 1–2 ms periods; 5 ms is the default.
"""

from __future__ import annotations

import os
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from cell.plugins.hardware.iiwa._log import get_logger

from cell.core.errors import DriverFault, NotConnected, SafetyViolation
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa.codec import DecodeError
from cell.plugins.hardware.iiwa.fri_schema import ConnectionQuality, SafetyState, SessionState
from cell.plugins.hardware.iiwa.session import Command, FriSession
from cell.plugins.hardware.loopback import is_loopback  # noqa: F401 - re-exported (driver, commands)

log = get_logger(__name__)


def set_realtime(priority: int | None, what: str) -> bool:
    """Give the calling thread SCHED_FIFO ``priority`` if the OS allows it; False otherwise."""
    if priority is None:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (AttributeError, OSError, PermissionError) as exc:
        log.info("real-time scheduling not available", thread=what, error=str(exc))
        return False


@dataclass(frozen=True)
class FriClientConfig:
    """``controller_host``: the only address whose datagrams are accepted (the KONI side of the
    controller, e.g. 192.170.10.2; 127.0.0.1 for the emulator). ``controller_port``: also
    require this source port (None: any). ``bind_host``: local interface to bind (the PC's KONI
    address, e.g. 192.170.10.1; 127.0.0.1 for the emulator). ``port``: local UDP port (30200,
    as Sunrise's ``setPortOnRemote``). ``receive_timeout``: s without a datagram after the first
    one → connection lost (None: max(10 ms, 5 × sendPeriod) as the notes recommend);
    ``connect_timeout``: s to wait for the first datagram. ``switch_interval``: the process's
    GIL switch interval (s) while the client runs (lower = the loop gets the GIL sooner;
    None = leave as is). ``latency_window``: cycles kept for timing statistics.
    ``realtime_priority``: SCHED_FIFO priority (1–99) of the loop thread where the OS allows
    it (None: normal scheduling)."""

    controller_host: str = "127.0.0.1"
    controller_port: int | None = None
    bind_host: str = "127.0.0.1"
    port: int = 30200
    receive_timeout: float | None = None
    connect_timeout: float = 10.0
    switch_interval: float | None = 0.0005
    latency_window: int = 20000
    realtime_priority: int | None = None


@dataclass
class StreamJob:
    """A submitted command stream and its outcome."""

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
    """Joint-position overlay client application (see the module docstring)."""

    def __init__(self, guard: SafetyGuard, n: int = 7) -> None:
        self.guard = guard
        self.n = n
        self.hold: np.ndarray | None = None
        """The last command sent in COMMANDING_ACTIVE (rad), None outside commanding."""
        self._pending: StreamJob | None = None
        self.job: StreamJob | None = None
        self.max_step_seen = 0.0
        """Largest per-cycle |Δq| sent while commanding, over the whole run (rad)."""
        self.abort_reason: str | None = None

    def submit(self, job: StreamJob) -> None:
        if self._pending is not None or (self.job is not None and not self.job.done.is_set()):
            raise DriverFault("a trajectory is already streaming")
        self._pending = job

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

    # --- LBRClient callbacks ----------------------------------------------------------------

    def on_state_change(self, old: SessionState, new: SessionState, session: FriSession) -> None:
        log.info("fri session state", old=old.name, new=new.name, quality=session.quality.name)
        if old == SessionState.COMMANDING_ACTIVE:
            self.hold = None
            if self.job is not None:
                self._finish(self.job, DriverFault(f"the controller ended the overlay (session {new.name}, "
                                                   f"quality {session.quality.name}, safety "
                                                   f"{session.safety_state.name}); the arm holds"))
        if new == SessionState.IDLE and self._pending is not None:
            self.cancel("the FRI session closed (IDLE)")

    def monitor(self, session: FriSession) -> Command:
        return Command(session.commanded_q)

    def wait_for_command(self, session: FriSession) -> Command:
        return session.echo_ipo()

    def command(self, session: FriSession) -> Command:
        if self.hold is None:
            ipo = session.ipo_q
            if ipo is None:
                raise DecodeError("COMMANDING_ACTIVE without ipoData.jointPosition")
            self.hold = np.array(ipo, dtype=np.float64)
        prev = self.hold
        bad = session.quality < ConnectionQuality.GOOD or session.safety_state != SafetyState.NORMAL_OPERATION
        if self._pending is not None and self.job is None:
            job, self._pending = self._pending, None
            offset = prev - job.stream[0]
            if bad:
                self._finish(job, DriverFault(f"not streaming: quality {session.quality.name}, safety "
                                              f"{session.safety_state.name}"))
            elif np.any(np.abs(offset) > self.guard.start_tolerance):
                j = int(np.argmax(np.abs(offset)))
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
        job = self.job
        if job is not None:
            if bad:
                self._finish(job, DriverFault(
                    f"stopped streaming: connection quality {session.quality.name}, safety state "
                    f"{session.safety_state.name}; the arm holds"))
            else:
                m = job.stream.shape[0]
                k = job.index
                w = 1.0 - k / (m - 1) if m > 1 else 0.0
                q = job.stream[k] + job.offset * w
                try:
                    self.guard.check_command(q, prev, session.command_period)
                except SafetyViolation as exc:
                    self._finish(job, exc)
                else:
                    step = float(np.max(np.abs(q - prev)))
                    job.max_step = max(job.max_step, step)
                    self.max_step_seen = max(self.max_step_seen, step)
                    self.hold = q
                    job.index = k + 1
                    if job.index >= m:
                        self._finish(job, None)
        return Command(self.hold.tolist())


class FriClient:
    """UDP transport and real-time thread around a :class:`FriSession`."""

    def __init__(self, config: FriClientConfig, guard: SafetyGuard, n_joints: int = 7) -> None:
        self.config = config
        self.streamer = JointStreamer(guard, n_joints)
        self.session = FriSession(self.streamer, n_joints=n_joints)
        self.foreign = 0
        """Datagrams dropped because they came from another address than the controller's."""
        self.lost: str | None = None
        """Why the connection was lost (None while running)."""
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._first = threading.Event()
        self._state_cv = threading.Condition()
        self._proc = np.zeros(config.latency_window)
        self._gap = np.zeros(config.latency_window)
        self._n_timing = 0
        self._last_rx: float | None = None
        self._old_switch: float | None = None
        self.last_rx_time: float | None = None

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "FriClient":
        """Bind the socket and start the loop thread."""
        if self._thread is not None:
            return self
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((self.config.bind_host, self.config.port))
        except OSError as exc:
            self._sock.close()
            self._sock = None
            raise NotConnected(f"cannot bind UDP {self.config.bind_host}:{self.config.port}: {exc}") from exc
        self._sock.setblocking(False)
        if self.config.switch_interval is not None:
            self._old_switch = sys.getswitchinterval()
            sys.setswitchinterval(min(self._old_switch, self.config.switch_interval))
        self._stop.clear()
        self.lost = None
        self._thread = threading.Thread(target=self._run, name="fri-client", daemon=True)
        self._thread.start()
        log.info("fri client listening", bind=(self.config.bind_host, self.config.port),
                 controller=self.config.controller_host)
        return self

    def stop(self) -> None:
        """Stop the loop and close the socket (the controller will see missing replies)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None

    @property
    def address(self) -> tuple[str, int]:
        """The bound local address."""
        if self._sock is None:
            raise NotConnected("the FRI client is not running")
        return self._sock.getsockname()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and self.lost is None

    # --- use from other threads ---------------------------------------------------------------

    def wait_connected(self, timeout: float) -> bool:
        """True once a first monitoring message was accepted."""
        return self._first.wait(timeout)

    def wait_for_state(self, states: tuple[SessionState, ...], timeout: float) -> bool:
        """Block until the session is in one of ``states``; False on timeout or loss."""
        deadline = time.monotonic() + timeout
        with self._state_cv:
            while self.session.state not in states:
                left = deadline - time.monotonic()
                if left <= 0 or self.lost is not None:
                    return False
                self._state_cv.wait(min(left, 0.05))
        return True

    def submit(self, stream: np.ndarray) -> StreamJob:
        """Queue a command stream (M×n rad at the command period); returns its job."""
        if not self.running:
            raise NotConnected(f"FRI connection lost: {self.lost}" if self.lost else "the FRI client is not running")
        job = StreamJob(np.asarray(stream, dtype=np.float64))
        self.streamer.submit(job)
        return job

    def timing(self) -> dict[str, float]:
        """Client-side timing (ms): processing time receive → reply sent, and the gap between
        accepted datagrams, as p50 / p99 / max over the recent window."""
        n = min(self._n_timing, self._proc.shape[0])
        out: dict[str, float] = {"cycles": float(self._n_timing)}
        for name, arr in (("processing", self._proc[:n]), ("gap", self._gap[:n])):
            if n:
                a = arr * 1e3
                out.update({f"{name}_p50_ms": float(np.percentile(a, 50)),
                            f"{name}_p99_ms": float(np.percentile(a, 99)), f"{name}_max_ms": float(a.max())})
        return out

    # --- the loop -----------------------------------------------------------------------------

    def _run(self) -> None:
        set_realtime(self.config.realtime_priority, "fri-client")
        sock = self._sock
        assert sock is not None
        buf = bytearray(2048)
        view = memoryview(buf)
        session = self.session
        host, cport = self.config.controller_host, self.config.controller_port
        if host == "localhost":
            host = "127.0.0.1"
        proc, gap, win = self._proc, self._gap, self._proc.shape[0]
        last_state = session.state
        t_start = time.monotonic()
        try:
            while not self._stop.is_set():
                if session.send_period_ms and self._first.is_set():
                    timeout = self.config.receive_timeout or max(0.010, 5 * session.sample_time)
                else:
                    timeout = self.config.connect_timeout
                r, _, _ = select.select([sock], [], [], min(timeout, 0.25))
                if not r:
                    now = time.monotonic()
                    if self._first.is_set() and self._last_rx is not None and now - self._last_rx >= timeout:
                        self._lose(f"no datagram from the controller for {timeout * 1e3:.0f} ms")
                        return
                    if not self._first.is_set() and now - t_start >= timeout:
                        self._lose(f"no datagram from the controller within {timeout:.1f} s")
                        return
                    continue
                try:
                    n, addr = sock.recvfrom_into(buf)
                except (BlockingIOError, InterruptedError):
                    continue
                t_rx = time.monotonic()
                if addr[0] != host or (cport is not None and addr[1] != cport):
                    self.foreign += 1
                    continue
                try:
                    reply = session.step(view, n)
                except DecodeError as exc:
                    log.debug("fri datagram dropped", error=str(exc))
                    continue
                if reply is not None:
                    sock.sendto(reply, addr)
                t_done = time.monotonic()
                i = self._n_timing % win
                proc[i] = t_done - t_rx
                gap[i] = t_rx - self._last_rx if self._last_rx is not None else 0.0
                self._n_timing += 1
                self._last_rx = t_rx
                self.last_rx_time = time.time()
                if not self._first.is_set():
                    self._first.set()
                if session.state != last_state:
                    last_state = session.state
                    with self._state_cv:
                        self._state_cv.notify_all()
        except Exception as exc:  # noqa: BLE001 - report instead of dying silently
            log.error("fri client loop crashed", error=f"{type(exc).__name__}: {exc}")
            self._lose(f"client loop crashed: {type(exc).__name__}: {exc}")

    def _lose(self, why: str) -> None:
        self.lost = why
        log.warning("fri connection lost", why=why)
        self.streamer.cancel(f"FRI connection lost: {why}")
        with self._state_cv:
            self._state_cv.notify_all()
