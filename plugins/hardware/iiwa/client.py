"""The FRI client: the arm's real-time loop in its own process, driven from this one.

:class:`FriClient` binds the UDP socket here (so a bad address fails at once), then starts the
FRI loop process (:mod:`.loop_process`), which inherits the socket and runs
:class:`~cell.plugins.hardware.iiwa.loop.FriLoop`: it answers the controller every cycle,
whatever perception or planning do in this process (they share no interpreter lock with it).
The two processes talk through shared memory (:mod:`.link`): this side reads snapshots of the
loop's state and writes command streams; a byte on a pipe wakes the loop, and closing the pipe
stops it (so does this process dying).

Streaming: :meth:`FriClient.submit` hands over a command stream (M×7 rad, one row per command
period, already checked by :meth:`SafetyGuard.check_trajectory`); :class:`RemoteJob` reports how
it ended. What the loop does with it — rebasing, the per-cycle guard on the client's own clock,
holding on any failure — is :class:`~cell.plugins.hardware.iiwa.streamer.JointStreamer`.
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.core.errors import ConfigError, DriverFault, NotConnected, SafetyViolation
from cell.core.logs import current_logging
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa._log import get_logger
from cell.plugins.hardware.iiwa.fri_schema import ConnectionQuality, SafetyState, SessionState
from cell.plugins.hardware.iiwa.link import ErrKind, F, I, Layout, SharedLink, T
from cell.plugins.hardware.iiwa.loop_process import guard_settings, set_realtime  # noqa: F401 - re-exported
from cell.plugins.hardware.iiwa.session import SessionCounters
from cell.plugins.hardware.iiwa.streamer import JointStreamer, StreamJob  # noqa: F401 - re-exported
from cell.plugins.hardware.loopback import is_loopback  # noqa: F401 - re-exported (driver, commands)

log = get_logger(__name__)

START_TIMEOUT = 30.0
"""s the loop process may take to start (it imports numpy and the FRI modules)."""
_POLL = 0.001


def fri_address(host: str, what: str) -> str:
    """``host`` as a numeric IPv4 address (``localhost`` → 127.0.0.1): FRI runs over IPv4 on the
    controller's KONI port. :class:`ConfigError` naming ``what`` for a name or an IPv6 address."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ConfigError(f"{what} {host!r} is not an IP address (FRI needs numeric IPv4 addresses, e.g. "
                          f"192.170.10.2 for the controller's KONI port)") from None
    if addr.version != 4:
        raise ConfigError(f"{what} {host} is IPv6: FRI runs over IPv4 on the controller's KONI port; use an IPv4 "
                          f"address (127.0.0.1 for the emulator)")
    return host


def binds_every_interface(host: str) -> bool:
    """True for the unspecified address (0.0.0.0): a socket bound there listens on every interface."""
    return bool(host) and host != "localhost" and ipaddress.ip_address(host).is_unspecified


@dataclass(frozen=True)
class FriClientConfig:
    """``controller_host``: the only address whose datagrams are considered (the KONI side of
    the controller, e.g. 192.170.10.2; 127.0.0.1 for the emulator). ``controller_port``: the
    controller's source port (None: pinned on the first accepted datagram). ``bind_host``: local
    interface to bind (the PC's KONI address, e.g. 192.170.10.1; 127.0.0.1 for the emulator).
    ``port``: local UDP port (30200, as Sunrise's ``setPortOnRemote``; 0 = any free port).
    ``receive_timeout``: s without an accepted datagram after the first one → connection lost
    (None: max(10 ms, 5 × sendPeriod)); ``connect_timeout``: s to wait for the first one.
    ``latency_window``: cycles kept for timing statistics. ``realtime_priority``: SCHED_FIFO
    priority (1–99) of the loop process where the OS allows it (None: normal scheduling).
    ``max_sequence_jump``: messages a sequence counter may jump ahead. ``stream_capacity``:
    the longest command stream, in rows (65,536 = 5.5 min at 5 ms)."""

    controller_host: str = "127.0.0.1"
    controller_port: int | None = None
    bind_host: str = "127.0.0.1"
    port: int = 30200
    receive_timeout: float | None = None
    connect_timeout: float = 10.0
    latency_window: int = 20000
    realtime_priority: int | None = None
    max_sequence_jump: int = 250
    stream_capacity: int = 65536

    def validate(self) -> None:
        """Raise :class:`ConfigError` for addresses, ports or times the client cannot use."""
        fri_address(self.controller_host, "controller_host")
        fri_address(self.bind_host, "bind_host")
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port {self.port} out of range")
        if self.controller_port is not None and not 1 <= self.controller_port <= 65535:
            raise ConfigError(f"controller_port {self.controller_port} out of range")
        for name in ("receive_timeout", "connect_timeout"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive time in s, got {v}")
        if self.max_sequence_jump < 1 or self.stream_capacity < 2 or self.latency_window < 1:
            raise ConfigError("max_sequence_jump, stream_capacity and latency_window must be positive")


@dataclass(frozen=True)
class LinkState:
    """A consistent snapshot of the FRI loop's state (joints in rad, times in s)."""

    state: SessionState
    quality: ConnectionQuality
    safety_state: SafetyState
    send_period_ms: int
    receive_multiplier: int
    monitor_seq: int
    measured_q: list[float] | None
    ipo_q: list[float] | None
    commanded_q: list[float] | None
    hold: np.ndarray | None
    """The command the loop holds in COMMANDING_ACTIVE (rad), None outside it."""
    timestamp: float
    """The controller's time stamp of the last accepted message (Unix s)."""
    counters: SessionCounters
    max_step_seen: float
    """Largest per-cycle |Δq| commanded while streaming, over the whole run (rad)."""
    max_step_ratio: float
    """Largest per-cycle |Δq| / (v_max · dt), dt on the loop's own clock."""
    own_period: float
    """The command period the loop measured (s)."""
    external_torque: list[float] | None = None
    """``externalTorque`` of the last monitoring message (N·m per joint): the joint torques
    the controller's model does not explain, i.e. what contact causes."""

    @property
    def sample_time(self) -> float:
        return self.send_period_ms * 1e-3

    @property
    def command_period(self) -> float:
        """Seconds between replies as the controller declares it (sendPeriod × multiplier)."""
        return self.send_period_ms * 1e-3 * max(self.receive_multiplier, 1)


class RemoteJob:
    """A command stream running in the FRI loop process."""

    def __init__(self, client: "FriClient", job_id: int, rows: int) -> None:
        self._client = client
        self.id = job_id
        self.rows = rows
        self._error: Exception | None = None
        self._done = False
        self.max_step = 0.0
        """Largest |Δq| of any joint between two commands of this job (rad)."""

    @property
    def done(self) -> bool:
        if not self._done:
            self._poll()
        return self._done

    @property
    def error(self) -> Exception | None:
        """None when the stream ran to its end; else why it stopped (the arm holds)."""
        self.done  # noqa: B018 - refresh
        return self._error

    @property
    def index(self) -> int:
        """Rows of the stream commanded so far (0 before the loop took it)."""
        i, _, _ = self._client._snap()
        if int(i[I.JOB_ACK]) == self.id or int(i[I.JOB_DONE]) == self.id:
            return int(i[I.JOB_INDEX])
        return 0

    def _poll(self) -> None:
        i, f, t = self._client._snap()
        if int(i[I.JOB_DONE]) == self.id:
            self._done = True
            self.max_step = float(f[F.JOB_MAX_STEP])
            if int(i[I.JOB_STATUS]) == 2:
                self._error = self._client._job_error(i, f, t)
        elif int(i[I.JOB_ACK]) == self.id:
            self.max_step = float(f[F.JOB_MAX_STEP])
        if not self._done and not self._client.running:
            self._done = True
            self._error = NotConnected(f"FRI connection lost: {self._client.lost}")

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the stream ended (True) or ``timeout`` s passed (False)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.done:
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(_POLL)
        return True


class FriClient:
    """The FRI client for one arm of ``n_joints`` joints; see the module docstring."""

    def __init__(self, config: FriClientConfig, guard: SafetyGuard, n_joints: int = 7) -> None:
        self.config = config
        self.guard = guard
        self.n = n_joints
        self._layout = Layout(n=n_joints, capacity=config.stream_capacity, window=config.latency_window)
        self._link: SharedLink | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._ctl: int | None = None
        self._address: tuple[str, int] | None = None
        self._job: RemoteJob | None = None
        self._next_job = 0
        self._lost_exit: str | None = None
        self._final: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """The last snapshot, kept after :meth:`stop` for ``status``, ``lost`` and finished jobs."""

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "FriClient":
        """Bind the socket, start the loop process and wait until it runs."""
        if self._proc is not None:
            return self
        self.config.validate()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((fri_address(self.config.bind_host, "bind_host"), self.config.port))
        except OSError as exc:
            sock.close()
            raise NotConnected(f"cannot bind UDP {self.config.bind_host}:{self.config.port}: {exc}") from exc
        self._address = sock.getsockname()
        self._link = SharedLink(self._layout, create=True)
        r, w = os.pipe()
        c = self.config
        lo = self._layout
        settings = {"shm": self._link.name, "layout": {"n": lo.n, "capacity": lo.capacity, "window": lo.window},
                    "socket_fd": sock.fileno(), "control_fd": r,
                    "controller_host": fri_address(c.controller_host, "controller_host"),
                    "controller_port": c.controller_port, "receive_timeout": c.receive_timeout,
                    "connect_timeout": c.connect_timeout, "realtime_priority": c.realtime_priority,
                    "max_sequence_jump": c.max_sequence_jump, "guard": guard_settings(self.guard),
                    "logging": current_logging() or {"level": "warning"}}
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "cell.plugins.hardware.iiwa.loop_process", json.dumps(settings)],
                pass_fds=(sock.fileno(), r), stdin=subprocess.DEVNULL, close_fds=True)
        except OSError as exc:
            os.close(r)
            os.close(w)
            sock.close()
            self._close_link()
            raise NotConnected(f"cannot start the FRI loop process: {exc}") from exc
        os.close(r)
        sock.close()  # the loop process holds the socket now
        self._ctl = w
        deadline = time.monotonic() + START_TIMEOUT
        while not int(self._link.i[I.ALIVE]):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                why = (f"exited with code {self._proc.returncode}" if self._proc.returncode is not None
                       else f"did not start within {START_TIMEOUT:.0f} s")
                self.stop()
                raise NotConnected(f"the FRI loop process {why}")
            time.sleep(0.005)
        log.info("fri client listening", bind=self._address, controller=c.controller_host, pid=self._proc.pid)
        return self

    def stop(self) -> None:
        """Stop the loop process and release the socket (the controller sees missing replies)."""
        if self._ctl is not None:
            try:
                os.close(self._ctl)
            except OSError:
                pass
            self._ctl = None
        if self._proc is not None:
            try:
                self._proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=3.0)
            if self._link is not None and int(self._link.i[I.ALIVE]) and self._lost_exit is None:
                self._lost_exit = "stopped"
        if self._link is not None:
            self._final = self._link.snapshot()
        self._close_link()

    def _close_link(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self) -> "FriClient":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- state --------------------------------------------------------------------------------

    def _snap(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._link is not None:
            return self._link.snapshot()
        if self._final is None:
            raise NotConnected("the FRI client is not running")
        return self._final

    @property
    def address(self) -> tuple[str, int]:
        """The bound local address."""
        if self._address is None:
            raise NotConnected("the FRI client is not running")
        return self._address

    @property
    def running(self) -> bool:
        """True while the loop process runs and the connection is not lost."""
        if self._proc is None or self._link is None or self._proc.poll() is not None:
            return False
        return bool(self._link.i[I.ALIVE])

    @property
    def lost(self) -> str | None:
        """Why the loop ended (None while it runs)."""
        if self.running:
            return None
        try:
            i, _, t = self._snap()
        except NotConnected:
            return "not started"
        text = SharedLink._decode(t[T.LOST])
        if text:
            return text
        if self._proc is not None and self._proc.returncode is not None:
            return f"the FRI loop process exited with code {self._proc.returncode}"
        return self._lost_exit or "not running"

    @property
    def session(self) -> LinkState:
        """A snapshot of the loop's session (re-read on every access)."""
        i, f, _ = self._snap()
        n = self.n

        def vec(flag: I, at: F) -> list[float] | None:
            return f[at:at + n].tolist() if i[flag] else None

        counters = SessionCounters(received=int(i[I.RECEIVED]), replies=int(i[I.REPLIES]),
                                   decode_errors=int(i[I.DECODE_ERRORS]), bad_id=int(i[I.BAD_ID]),
                                   stale=int(i[I.STALE]), seq_jump=int(i[I.SEQ_JUMP]), invalid=int(i[I.INVALID]),
                                   unanswered=int(i[I.UNANSWERED]), client_errors=int(i[I.CLIENT_ERRORS]))
        return LinkState(state=SessionState(int(i[I.STATE])), quality=ConnectionQuality(int(i[I.QUALITY])),
                         safety_state=SafetyState(int(i[I.SAFETY])), send_period_ms=int(i[I.PERIOD_MS]),
                         receive_multiplier=int(i[I.MULT]) or 1, monitor_seq=int(i[I.MONITOR_SEQ]),
                         measured_q=vec(I.HAS_MEASURED, F.MEASURED), ipo_q=vec(I.HAS_IPO, F.IPO),
                         commanded_q=vec(I.HAS_MEASURED, F.COMMANDED),
                         hold=np.array(f[F.HOLD:F.HOLD + n]) if i[I.HAS_HOLD] else None,
                         timestamp=float(f[F.TIMESTAMP]), counters=counters, max_step_seen=float(f[F.MAX_STEP]),
                         max_step_ratio=float(f[F.MAX_RATIO]), own_period=float(f[F.PERIOD_OWN]),
                         external_torque=vec(I.HAS_EXTERNAL, F.EXTERNAL))

    @property
    def foreign(self) -> int:
        """Datagrams dropped because they came from another endpoint than the controller's."""
        return int(self._snap()[0][I.FOREIGN])

    def status(self) -> dict[str, Any]:
        """The loop's state as a JSON-ready dict: ``loop_alive``, ``lost``, ``last_error``,
        ``connected``, ``controller`` (the pinned [host, port] or None), ``foreign_datagrams``,
        ``queued_datagrams`` (found queued behind another while the loop was late; each handled as its own cycle),
        ``loop_pid`` (the FRI loop process, e.g. for ``chrt``), ``counters``, session fields and timing."""
        i, f, t = self._snap()
        s = self.session
        pinned = None
        if i[I.PINNED]:
            pinned = [socket.inet_ntoa(int(i[I.PINNED_IP]).to_bytes(4, "big")), int(i[I.PINNED_PORT])]
        return {"loop_alive": self.running, "lost": self.lost, "last_error": SharedLink._decode(t[T.LAST_ERROR]),
                "connected": bool(i[I.CONNECTED]), "controller": pinned, "foreign_datagrams": int(i[I.FOREIGN]),
                "queued_datagrams": int(i[I.QUEUED]), "loop_pid": int(i[I.PID]),
                "counters": {**vars(s.counters), "refused_by_guard": int(i[I.REFUSED]),
                             "socket_errors": int(i[I.SOCKET_ERRORS]), "send_errors": int(i[I.SEND_ERRORS])},
                "session_state": s.state.name, "quality": s.quality.name, "safety_state": s.safety_state.name,
                "send_period_ms": s.send_period_ms, "receive_multiplier": s.receive_multiplier,
                "own_period_ms": s.own_period * 1e3, "measured_q": s.measured_q,
                "max_step_rad": s.max_step_seen, "max_step_ratio": s.max_step_ratio,
                "realtime": bool(i[I.REALTIME]), "timing": self.timing()}

    def timing(self) -> dict[str, float]:
        """Loop timing (ms): the time from a datagram's arrival (the kernel's receive stamp) to its
        reply being sent, and the gap between the arrivals of accepted datagrams, as p50 / p99 / max
        over the recent window."""
        if self._link is None:
            return {"cycles": float(self._snap()[0][I.N_TIMING])}
        total = int(self._link.i[I.N_TIMING])
        n = min(total, self._link.proc.shape[0])
        out: dict[str, float] = {"cycles": float(total)}
        for name, arr in (("processing", self._link.proc[:n]), ("gap", self._link.gap[:n])):
            if n:
                a = np.array(arr) * 1e3
                out.update({f"{name}_p50_ms": float(np.percentile(a, 50)),
                            f"{name}_p99_ms": float(np.percentile(a, 99)), f"{name}_max_ms": float(a.max())})
        return out

    # --- waiting --------------------------------------------------------------------------------

    def wait_connected(self, timeout: float) -> bool:
        """True once a first monitoring message was accepted; False on timeout or loss."""
        deadline = time.monotonic() + timeout
        while True:
            if self._link is not None and int(self._link.i[I.CONNECTED]):
                return True
            if not self.running or time.monotonic() >= deadline:
                return False
            time.sleep(_POLL)

    def wait_for_state(self, states: tuple[SessionState, ...], timeout: float) -> bool:
        """Block until the session is in one of ``states``; False on timeout or loss."""
        deadline = time.monotonic() + timeout
        want = {int(s) for s in states}
        while True:
            if self._link is not None and int(self._link.i[I.STATE]) in want:
                return True
            if not self.running or time.monotonic() >= deadline:
                return False
            time.sleep(_POLL)

    # --- commanding -----------------------------------------------------------------------------

    def _poke(self) -> None:
        if self._ctl is not None:
            try:
                os.write(self._ctl, b"r")
            except OSError:
                pass

    def submit(self, stream: np.ndarray) -> RemoteJob:
        """Queue a command stream (M×n rad at the command period); returns its job."""
        if not self.running:
            lost = self.lost
            raise NotConnected(f"FRI connection lost: {lost}" if lost else "the FRI client is not running")
        arr = np.asarray(stream, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != self.n or arr.shape[0] < 1:
            raise DriverFault(f"a command stream is M×{self.n}, got shape {arr.shape}")
        if arr.shape[0] > self._layout.capacity:
            raise DriverFault(f"a command stream of {arr.shape[0]} rows exceeds the loop's capacity "
                              f"({self._layout.capacity} rows)")
        if self._job is not None and not self._job.done:
            raise DriverFault("a trajectory is already streaming")
        assert self._link is not None
        self._link.stream[: arr.shape[0]] = arr
        self._link.i[I.ROWS] = arr.shape[0]
        self._next_job += 1
        self._link.i[I.SUBMIT] = self._next_job
        self._job = RemoteJob(self, self._next_job, arr.shape[0])
        self._poke()
        return self._job

    def cancel(self, reason: str) -> None:
        """Abort the pending or running stream (the arm holds)."""
        if self._link is None or not self.running:
            return
        self._link.set_text(T.CANCEL_REASON, reason)
        self._link.i[I.CANCEL] += 1
        self._poke()

    def _job_error(self, i: np.ndarray, f: np.ndarray, t: np.ndarray) -> Exception:
        msg = SharedLink._decode(t[T.JOB_ERROR]) or "the stream failed"
        kind = ErrKind(int(i[I.ERR_KIND]))
        if kind == ErrKind.SAFETY:
            j = int(i[I.ERR_JOINT])
            value, limit = float(f[F.ERR_VALUE]), float(f[F.ERR_LIMIT])
            return SafetyViolation(msg, joint=self.guard.names[j] if 0 <= j < len(self.guard.names) else None,
                                   quantity=SharedLink._decode(t[T.ERR_QUANTITY]),
                                   value=None if np.isnan(value) else value, limit=None if np.isnan(limit) else limit)
        if kind == ErrKind.NOT_CONNECTED:
            return NotConnected(msg)
        return DriverFault(msg)
