"""The Sunrise controller side of FRI, emulated on loopback for tests and dry runs.

:class:`SunriseEmulator` is the timing master: every ``send_period`` it sends an
FRIMonitoringMessage to the client (127.0.0.1:``client_port``), collects the replies, judges
the connection quality from their timing (:mod:`.quality`), runs the session state machine,
checks every command (distinct :class:`ErrorCode` per check) and steps a plant (:mod:`.plant`).

States: IDLE →(:meth:`open_session`, at start) MONITORING_WAIT →(quality ≥ GOOD over a full
window) MONITORING_READY →(:meth:`start_overlay`, what the robot application does; or
``auto_overlay``) COMMANDING_WAIT →(``wait_cycles`` consecutive replies echoing the ipo
within ``wait_tolerance``) COMMANDING_ACTIVE →(:meth:`stop_overlay`, or an error: the overlay
aborts and the arm holds its last good command) MONITORING_READY / MONITORING_WAIT
→(:meth:`close_session`, or :meth:`stop`) IDLE.

An overlay starts (or restarts, ``restart_overlay``) only after ``ready_messages``
MONITORING_READY messages have been sent (automatic starts also wait ``overlay_delay`` s in
MONITORING_READY), so a client always sees MONITORING_READY between an abort and the next
COMMANDING_WAIT. :meth:`stop` closes the session and sends ``idle_messages`` IDLE messages
before the emulator falls silent.

The emulated robot application runs a position hold with a joint-position overlay:
``ipoData.jointPosition`` is the interpolator's setpoint, i.e. the position held when the
overlay started (the last accepted command, or the measured position after a simulation
reset), constant while the overlay runs; ``monitorData.commandedJointPosition`` is the last
accepted command (ipo + the client's overlay). A client that adds its offset to ipo each cycle,
as the SDK's ``LBRJointSineOverlayClient`` does, oscillates about the hold position.

It binds and sends on 127.0.0.0/8 only. ``bind_host`` / ``bind_port`` play the controller's
KONI address: a client that ``connect()``s its socket to controllerAddress:port, as the FRI
Client SDK does, needs a fixed ``bind_port`` (the same port number as the client's) and so
another loopback address than the client's (e.g. 127.0.0.2). The thresholds (quality,
tolerances, velocity and acceleration checks) are assumptions about Sunrise, configurable in
:class:`EmulatorConfig`, to be checked against a real controller. Emulator-side overruns (the
emulator itself late, e.g. while a plant job renders a camera image) are not held against the
client: the cycle clock resynchronises and those cycles count as ``overruns``.
"""

from __future__ import annotations

import enum
import ipaddress
import random
import select
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from cell.plugins.hardware.iiwa._log import get_logger

from cell.core.robot.limits import iiwa14_limits
from cell.plugins.hardware.iiwa import stamps
from cell.plugins.hardware.iiwa.codec import Codec, DecodeError
from cell.plugins.hardware.iiwa.emulator import registry
from cell.plugins.hardware.iiwa.emulator.faults import FaultConfig
from cell.plugins.hardware.iiwa.emulator.plant import KinematicPlant, Plant
from cell.plugins.hardware.iiwa.emulator.quality import QualityMonitor, QualityThresholds
from cell.plugins.hardware.iiwa.fri_schema import FRI_1_15, ClientCommandMode, ConnectionQuality, ControlMode, \
    DriveState, OperationMode, OverlayType, SafetyState, Schema, SessionState

log = get_logger(__name__)


class ErrorCode(enum.IntEnum):
    """Why the emulated controller rejected a reply or aborted the overlay."""

    NONE = 0
    BAD_MESSAGE_ID = 1
    DECODE = 2
    MISSING_JOINT_POSITION = 3
    MISSING_TORQUE = 4
    MISSING_WRENCH = 5
    POSITION_LIMIT = 6
    VELOCITY_LIMIT = 7
    ACCELERATION_LIMIT = 8
    SEQUENCE_COUNTER = 9
    QUALITY = 10
    WAIT_TIMEOUT = 11
    SAFETY_STOP = 12
    SESSION_CLOSED = 13
    NOT_FINITE = 14


SWITCH_INTERVAL = 0.0005
"""The process's interpreter switch interval (s) while an emulator runs: other threads of the
process (a plant's sim service, its Modbus server, the caller's work) hand over the lock to the
cycle thread within this time."""
def require_loopback(host: str) -> str:
    """Return ``host`` if it is an IPv4 loopback address (127.0.0.0/8), else raise ValueError."""
    try:
        ok = ipaddress.ip_address(host).is_loopback and ipaddress.ip_address(host).version == 4
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"the Sunrise emulator runs on loopback only (127.0.0.0/8), not {host!r}")
    return host


def parse_controller_address(spec: str | None, client_port: int) -> tuple[str, int]:
    """``A`` or ``A:P`` → (loopback address, UDP port) the emulator binds as the controller's
    address; the port defaults to ``client_port`` (the same number on both sides, as the FRI
    Client SDK expects). Empty or None → ("127.0.0.1", 0): any free port. Raises ValueError."""
    if not spec:
        return "127.0.0.1", 0
    host, sep, port = spec.strip().partition(":")
    host = "127.0.0.1" if host == "localhost" else host
    try:
        bind_port = int(port) if sep else int(client_port)
    except ValueError:
        raise ValueError(f"a controller address is A or A:P (loopback, UDP port), not {spec!r}") from None
    if not 1 <= bind_port <= 65535:
        raise ValueError(f"controller port {bind_port} out of range (1–65535)")
    return require_loopback(host), bind_port


@dataclass
class EmulatorConfig:
    """Emulator settings (defaults: our assumptions about Sunrise; check them on hardware).

    ``client_host`` / ``client_port``: where the FRI client listens (loopback only).
    ``bind_host`` / ``bind_port``: the emulator's own socket, the controller's address (0 = any
    free port; an SDK-style client that ``connect()``s to controllerAddress:port needs the
    client's port number here, on another loopback address such as 127.0.0.2).
    ``send_period_ms`` / ``receive_multiplier``: as in Sunrise's FRIConfiguration.
    ``quality``: quality thresholds. ``wait_cycles`` / ``wait_tolerance`` (rad) /
    ``wait_timeout`` (s): COMMANDING_WAIT → ACTIVE rule. ``velocity_scale``: fraction of the
    datasheet joint speeds a command step may reach (|Δq|/period); ``acceleration_factor``:
    multiple of the acceleration table a command's second difference may reach.
    ``position_margin``: rad inside the joint limits a command must stay.
    ``operation_mode``, ``control_mode``: reported in robotInfo. ``auto_overlay``: start the
    overlay ``overlay_delay`` s after MONITORING_READY (what an LBRServer-style app does);
    ``restart_overlay``: start it again after an error (an app that loops), also after
    ``overlay_delay`` s in MONITORING_READY. ``ready_messages``: MONITORING_READY messages sent
    before any overlay start (≥ 1: the client must see MONITORING_READY).
    ``plant``: the arm model; ``faults``: injected faults; ``seed``: fault RNG seed;
    ``idle_messages``: IDLE messages sent when a session closes (:meth:`close_session`, or
    :meth:`SunriseEmulator.stop`) before going silent.
    ``realtime_priority``: SCHED_FIFO priority of the emulator thread where allowed.
    """

    client_host: str = "127.0.0.1"
    client_port: int = 30200
    bind_host: str = "127.0.0.1"
    bind_port: int = 0
    send_period_ms: int = 5
    receive_multiplier: int = 1
    quality: QualityThresholds = field(default_factory=QualityThresholds)
    wait_cycles: int = 10
    wait_tolerance: float = 1e-3
    wait_timeout: float = 2.0
    velocity_scale: float = 1.0
    acceleration_factor: float = 2.0
    position_margin: float = 0.0
    operation_mode: OperationMode = OperationMode.TEST_MODE_1
    control_mode: ControlMode = ControlMode.POSITION_CONTROLMODE
    command_mode: ClientCommandMode = ClientCommandMode.POSITION
    auto_overlay: bool = False
    overlay_delay: float = 0.1
    restart_overlay: bool = False
    ready_messages: int = 3
    faults: FaultConfig = field(default_factory=FaultConfig)
    seed: int = 0
    idle_messages: int = 3
    realtime_priority: int | None = None

    def __post_init__(self) -> None:
        require_loopback(self.client_host)
        require_loopback(self.bind_host)
        if not 1 <= self.send_period_ms <= 100:
            raise ValueError("send_period_ms must be 1–100 ms")
        if self.receive_multiplier < 1:
            raise ValueError("receive_multiplier must be ≥ 1")
        if self.ready_messages < 1:
            raise ValueError("ready_messages must be ≥ 1")
        if self.overlay_delay < 0 or self.idle_messages < 0:
            raise ValueError("overlay_delay and idle_messages must be ≥ 0")
        if not 0 <= self.bind_port <= 65535:
            raise ValueError(f"bind_port {self.bind_port} out of range")
        if (self.bind_port and self.bind_port == self.client_port
                and ipaddress.ip_address(self.bind_host) == ipaddress.ip_address(self.client_host)):
            raise ValueError(f"the emulator cannot bind the client's own address {self.client_host}:"
                             f"{self.client_port}; use another loopback address, e.g. 127.0.0.2")


@dataclass
class EmulatorStats:
    """Counters and latency samples (s) of one emulator run."""

    sent: int = 0
    replies: int = 0
    missed: int = 0
    """Expected replies that did not arrive within receiveMultiplier periods."""
    late: int = 0
    """Of those, replies that arrived after their slot was judged."""
    duplicates_received: int = 0
    overruns: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    latencies: list[float] = field(default_factory=list)

    def latency_percentiles(self) -> dict[str, float]:
        """p50 / p99 / max reply latency (ms) over the run."""
        if not self.latencies:
            return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
        a = np.asarray(self.latencies) * 1e3
        return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


class SunriseEmulator:
    """The emulated controller; ``start()`` runs it on its own thread, ``stop()`` ends it.
    Use as a context manager. Joint values in rad, times in s."""

    def __init__(self, config: EmulatorConfig | None = None, plant: Plant | None = None,
                 schema: Schema = FRI_1_15) -> None:
        self.config = config or EmulatorConfig()
        self.plant = plant or KinematicPlant()
        self.schema = schema
        self.codec = Codec(schema)
        lim = iiwa14_limits()
        self.lower = lim.lower + self.config.position_margin
        self.upper = lim.upper - self.config.position_margin
        self.v_max = lim.velocity * self.config.velocity_scale
        self.a_max = lim.acceleration * self.config.acceleration_factor
        self.period = self.config.send_period_ms * 1e-3
        self.quality = QualityMonitor(self.config.quality)
        self.stats = EmulatorStats()
        self.state = SessionState.IDLE
        self.safety_state = SafetyState.NORMAL_OPERATION
        self.last_error = ErrorCode.NONE
        self.last_error_text = ""
        self.events: list[tuple[float, str, str]] = []
        """(time since start s, event, detail): state changes, errors, faults."""
        self.commanded = np.array(self.plant.measured_q())
        """The last accepted command (rad): ``monitorData.commandedJointPosition``, what the arm holds."""
        self.ipo = self.commanded.copy()
        """The interpolator's setpoint (rad): ``ipoData.jointPosition``, the position held when the
        overlay started; constant while the overlay runs."""
        self._prev_cmd = self.commanded.copy()
        self._prev_step = np.zeros_like(self.commanded)
        self._rng = random.Random(self.config.seed)
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._requests: deque[str] = deque()
        self._seq = 0
        self._last_client_seq: int | None = None
        self._sent_at: dict[int, float] = {}
        self._answered: set[int] = set()
        self._held: bytes | None = None
        self._lat_by_seq: dict[int, float] = {}
        self._judged: set[int] = set()
        self._silent = 0
        self._wait_ok = 0
        self._wait_since = 0.0
        self._ready_since: float | None = None
        self._ready_sent = 0
        self._start_requested = False
        self._start_auto = False
        self._delayed: deque[tuple[float, bytes]] = deque()
        self._last_due = 0.0
        self._shutting_down = False
        self._shutdown_done = threading.Event()
        self._active_since: float | None = None
        self._t0 = time.monotonic()
        self._idle_left = 0
        self._faults_fired: set[str] = set()
        self.address: tuple[str, int] | None = None
        self._old_switch: float | None = None
        self._state_cv = threading.Condition()

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "SunriseEmulator":
        """Bind (loopback), open the session and run the cycle loop on a thread."""
        if self._thread is not None:
            return self
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((self.config.bind_host, self.config.bind_port))
        except OSError as exc:
            self._sock.close()
            self._sock = None
            hint = ""
            if self.config.bind_port:
                hint = (f"; a client bound to 0.0.0.0:{self.config.bind_port} (as the FRI Client SDK binds) holds "
                        f"that port on every local address: bind the client to {self.config.client_host}")
            raise OSError(exc.errno, f"cannot bind the emulator to {self.config.bind_host}:"
                                     f"{self.config.bind_port}: {exc.strerror}{hint}") from exc
        self._sock.setblocking(False)
        stamps.enable(self._sock)  # arrival times from the kernel: our own lateness is not the client's
        if self._old_switch is None:  # the cycle thread gets the interpreter lock soon after it asks
            self._old_switch = sys.getswitchinterval()
            sys.setswitchinterval(min(self._old_switch, SWITCH_INTERVAL))
        self.address = self._sock.getsockname()
        self._t0 = time.monotonic()
        self._stop.clear()
        self._shutting_down = False
        self._shutdown_done.clear()
        self._thread = threading.Thread(target=self._run, name="sunrise-emulator", daemon=True)
        self._thread.start()
        registry.register(self.config.client_port, self)
        self.open_session()
        log.info("sunrise emulator started", address=self.address, client=(self.config.client_host,
                 self.config.client_port), period_ms=self.config.send_period_ms)
        return self

    def stop(self) -> None:
        """Close the session as the controller does when the robot application ends (the
        configured ``idle_messages`` IDLE messages, delayed ones included, go out first), then
        end the loop and fall silent. Waits at most about 1 s beyond those messages."""
        t = self._thread
        if t is not None and t.is_alive():
            self._requests.append("shutdown")
            f = self.config.faults
            budget = (self.config.idle_messages + 3) * self.period + f.delay + f.jitter + 1.0
            if not self._shutdown_done.wait(budget):
                log.warning("sunrise emulator stopped before its IDLE messages went out", waited_s=round(budget, 3))
        self._stop.set()
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
        registry.unregister(self.config.client_port, self)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self.plant.thread_id = None

    def close(self) -> None:
        """Stop and release the plant."""
        self.stop()
        self.plant.close()

    def __enter__(self) -> "SunriseEmulator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- what the robot application does (thread-safe requests) ---------------------------------

    def open_session(self) -> None:
        """Open the FRI session (IDLE → MONITORING_WAIT); :meth:`start` does this."""
        self._requests.append("open")

    def close_session(self) -> None:
        """Close the session: ``idle_messages`` IDLE messages, then silence (the loop keeps running)."""
        self._requests.append("close")

    def start_overlay(self) -> None:
        """Start the FRI overlay. Effective in MONITORING_READY once ``ready_messages``
        MONITORING_READY messages have been sent; refused in other states (retried until
        MONITORING_READY when ``auto_overlay`` or ``restart_overlay`` is set)."""
        self._requests.append("start")

    def stop_overlay(self) -> None:
        """End the overlay (→ MONITORING_READY); the arm holds the last accepted command."""
        self._requests.append("stop")

    def safety_stop(self, active: bool = True) -> None:
        """Raise (or clear) a safety stop (level 1)."""
        self._requests.append("safety_on" if active else "safety_off")

    def set_faults(self, faults: FaultConfig) -> None:
        """Change the injected faults while running (e.g. loss once commanding is active)."""
        self.config.faults = faults

    def wait_for_state(self, state: SessionState, timeout: float = 5.0) -> bool:
        """Block until the session is in ``state``; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._state_cv:
            while self.state != state:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._state_cv.wait(left)
        return True

    @property
    def now(self) -> float:
        """Seconds since start."""
        return time.monotonic() - self._t0

    # --- internals -----------------------------------------------------------------------------

    def _event(self, what: str, detail: str = "") -> None:
        self.events.append((round(self.now, 4), what, detail))
        log.debug("emulator event", kind=what, detail=detail)

    def _set_state(self, new: SessionState, why: str = "") -> None:
        if new == self.state:
            return
        self._event("state", f"{self.state.name}->{new.name} {why}".strip())
        log.info("emulated session state", old=self.state.name, new=new.name, why=why)
        with self._state_cv:
            self.state = new
            self._state_cv.notify_all()
        if new == SessionState.COMMANDING_ACTIVE:
            self._active_since = self.now
        if new == SessionState.MONITORING_READY:
            self._ready_since = self.now
            self._ready_sent = 0

    def _error(self, code: ErrorCode, text: str) -> None:
        self.stats.errors[code.name] = self.stats.errors.get(code.name, 0) + 1
        self._event("error", f"{code.name}: {text}")

    def _abort(self, code: ErrorCode, text: str) -> None:
        """Abort the overlay: the arm holds the last good command; back to monitoring."""
        self._error(code, text)
        good = self.quality.quality >= ConnectionQuality.GOOD
        # state first, then the error: a thread that sees last_error also sees the aborted state
        self._set_state(SessionState.MONITORING_READY if good else SessionState.MONITORING_WAIT, f"({code.name})")
        self.last_error, self.last_error_text = code, text
        log.warning("emulated overlay aborted", code=code.name, why=text)
        if self.config.restart_overlay:
            self._start_auto = True  # after overlay_delay s and ready_messages in MONITORING_READY

    def _handle_requests(self) -> None:
        while self._requests:
            r = self._requests.popleft()
            if r == "open" and self.state == SessionState.IDLE:
                self.quality.reset()
                self._set_state(SessionState.MONITORING_WAIT, "(session opened)")
            elif r in ("close", "shutdown"):
                if r == "shutdown":
                    self._shutting_down = True  # the loop ends once the IDLE messages are out
                self._start_requested = self._start_auto = False
                if self.state == SessionState.IDLE:
                    continue
                if r == "close" and self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                    self._error(ErrorCode.SESSION_CLOSED, "session closed while commanding")
                    self.last_error, self.last_error_text = ErrorCode.SESSION_CLOSED, "session closed"
                self._set_state(SessionState.IDLE, "(session closed)" if r == "close" else "(emulator stopped)")
                self._idle_left = self.config.idle_messages
            elif r == "start" and not self._shutting_down:
                if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                    self._event("start_refused", f"{self.state.name} (overlay running)")
                elif (self.state == SessionState.MONITORING_READY or self.config.auto_overlay
                      or self.config.restart_overlay):
                    self._start_requested = True  # see _maybe_start_overlay
                else:
                    self._event("start_refused", self.state.name)
            elif r == "stop" and self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                self._set_state(SessionState.MONITORING_READY, "(overlay stopped)")
            elif r == "safety_on":
                self.safety_state = SafetyState.SAFETY_STOP_LEVEL_1
                self._event("safety_stop", "level 1")
                if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                    self._abort(ErrorCode.SAFETY_STOP, "safety stop")
            elif r == "safety_off":
                self.safety_state = SafetyState.NORMAL_OPERATION

    def _maybe_start_overlay(self) -> None:
        """Start a requested or automatic overlay once allowed: MONITORING_READY, normal safety,
        ``ready_messages`` MONITORING_READY messages sent and, for an automatic (re)start,
        ``overlay_delay`` s in MONITORING_READY. The hold (ipo) is the last accepted command, or
        the measured position after a simulation reset."""
        if not (self._start_requested or self._start_auto):
            return
        retry = self._start_auto or self.config.auto_overlay or self.config.restart_overlay
        if self.state != SessionState.MONITORING_READY or self.safety_state != SafetyState.NORMAL_OPERATION:
            if not retry:
                self._start_requested = False
                self._event("start_refused", self.state.name)
            return
        if self._ready_sent < self.config.ready_messages:
            return
        automatic = not self._start_requested
        if automatic and (self._ready_since is None or self.now - self._ready_since < self.config.overlay_delay):
            return
        self._start_requested = self._start_auto = False
        self._wait_ok = 0
        self._wait_since = self.now
        if self.plant.teleported:
            self.commanded = self.plant.measured_q()
            self.plant.teleported = False
        self.ipo = self.commanded.copy()
        self._prev_cmd = self.commanded.copy()
        self._prev_step[:] = 0.0
        self._set_state(SessionState.COMMANDING_WAIT, "(overlay started)")

    def _time_faults(self) -> None:
        f = self.config.faults
        now = self.now
        act = None if self._active_since is None else now - self._active_since
        checks = (("idle_at", f.idle_at, now, "close"), ("safety_stop_at", f.safety_stop_at, now, "safety_on"),
                  ("idle_after_active", f.idle_after_active, act, "close"),
                  ("safety_stop_after_active", f.safety_stop_after_active, act, "safety_on"))
        for name, at, t, req in checks:
            if at is not None and t is not None and t >= at and name not in self._faults_fired:
                self._faults_fired.add(name)
                self._event("fault", name)
                self._requests.append(req)

    def _monitoring_message(self, seq: int) -> dict:
        st = self.state
        meas = self.plant.measured_q().tolist()
        tau = self.plant.measured_torque().tolist()
        now = time.time()
        msg = {
            "header": {"messageIdentifier": self.schema.monitor_id, "sequenceCounter": seq,
                       "reflectedSequenceCounter": self._last_client_seq or 0},
            "robotInfo": {"numberOfJoints": 7, "safetyState": int(self.safety_state),
                          "driveState": [int(DriveState.ACTIVE)] * 7,
                          "operationMode": int(self.config.operation_mode), "controlMode": int(self.config.control_mode)},
            "monitorData": {"measuredJointPosition": {"value": meas}, "measuredTorque": {"value": tau},
                            "commandedJointPosition": {"value": self.commanded.tolist()},
                            "commandedTorque": {"value": tau},
                            "externalTorque": {"value": self.plant.external_torque().tolist()},
                            "timestamp": {"sec": int(now), "nanosec": int((now % 1.0) * 1e9)}},
            "connectionInfo": {"sessionState": int(st), "quality": int(self.quality.quality),
                               "sendPeriod": self.config.send_period_ms,
                               "receiveMultiplier": self.config.receive_multiplier},
        }
        if st in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
            err = float(np.max(np.abs(np.asarray(meas) - self.commanded)))
            msg["ipoData"] = {"jointPosition": {"value": self.ipo.tolist()},
                              "clientCommandMode": int(self.config.command_mode),
                              "overlayType": int(OverlayType.JOINT),
                              "trackingPerformance": float(max(0.0, 1.0 - err / 0.05))}
        return msg

    def _send(self, data: bytes) -> None:
        assert self._sock is not None
        try:
            self._sock.sendto(data, (self.config.client_host, self.config.client_port))
        except OSError as exc:
            log.debug("emulator send failed", error=str(exc))

    def _send_at(self, data: bytes, due: float) -> None:
        """Send ``data`` at monotonic time ``due`` (s): now if due, else queued for the loop.
        The queue is a FIFO link: a datagram never overtakes an earlier one."""
        if not self._delayed and due <= time.monotonic():
            self._send(data)
            return
        due = max(due, self._last_due)
        self._last_due = due
        self._delayed.append((due, data))

    def _flush_delayed(self) -> None:
        """Send the queued (delayed) datagrams that are due."""
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            self._send(self._delayed.popleft()[1])

    def _send_with_faults(self, data: bytes, t_nominal: float) -> None:
        """Send one monitoring message through the injected faults. ``delay`` / ``jitter`` add
        latency without throttling: the datagram is queued with its due time
        (``t_nominal`` + delay) and the loop sends it then, keeping its own period."""
        f = self.config.faults
        rng = self._rng
        if f.bad_id and rng.random() < f.bad_id:
            msg = self.codec.decode("FRIMonitoringMessage", data)
            msg["header"]["messageIdentifier"] = 0x123456
            data = self.codec.encode("FRIMonitoringMessage", msg)
            self._event("fault", "bad_id")
        if f.truncate and rng.random() < f.truncate:
            data = data[: rng.randrange(1, len(data))]
            self._event("fault", "truncate")
        if f.drop and rng.random() < f.drop:
            return
        due = t_nominal
        if f.delay or f.jitter:
            due += max(0.0, f.delay + (rng.uniform(-f.jitter, f.jitter) if f.jitter else 0.0))
        if self._held is not None:  # a message held back for reordering goes after this one
            self._send_at(data, due)
            self._send_at(self._held, due)
            self._held = None
            return
        if f.reorder and rng.random() < f.reorder:
            self._held = data
            return
        self._send_at(data, due)
        if f.dup and rng.random() < f.dup:
            self._send_at(data, due)

    def _check_command(self, msg: dict) -> None:
        """Checks on a reply in a commanding state; aborts the overlay on a violation."""
        cd = msg.get("commandData") or {}
        jp = (cd.get("jointPosition") or {}).get("value")
        st = self.state
        if jp is None or len(jp) != 7:
            return self._abort(ErrorCode.MISSING_JOINT_POSITION, "command without 7 jointPosition values")
        mode = self.config.command_mode
        if mode == ClientCommandMode.TORQUE and len((cd.get("jointTorque") or {}).get("value", [])) != 7:
            return self._abort(ErrorCode.MISSING_TORQUE, "TORQUE mode command without jointTorque")
        if mode == ClientCommandMode.WRENCH and len((cd.get("cartesianWrenchFeedForward") or {}).get("element", [])) != 6:
            return self._abort(ErrorCode.MISSING_WRENCH, "WRENCH mode command without cartesianWrenchFeedForward")
        q = np.asarray(jp, dtype=np.float64)
        if not np.all(np.isfinite(q)):
            return self._abort(ErrorCode.NOT_FINITE, "non-finite joint position")
        if st == SessionState.COMMANDING_WAIT:
            if float(np.max(np.abs(q - self.ipo))) <= self.config.wait_tolerance:
                self._wait_ok += 1
                if self._wait_ok >= self.config.wait_cycles:
                    self._set_state(SessionState.COMMANDING_ACTIVE, "(client follows the ipo)")
            else:
                self._wait_ok = 0
            return None
        if mode != ClientCommandMode.POSITION:
            return None  # joint positions are ignored in TORQUE / WRENCH modes in this emulator
        if np.any(q < self.lower) or np.any(q > self.upper):
            j = int(np.argmax(np.maximum(q - self.upper, self.lower - q)))
            return self._abort(ErrorCode.POSITION_LIMIT, f"A{j + 1} commanded {q[j]:.4f} rad beyond its limit")
        dt = self.period * self.config.receive_multiplier
        step = q - self._prev_cmd
        v = np.abs(step) / dt
        if np.any(v > self.v_max):
            j = int(np.argmax(v / self.v_max))
            return self._abort(ErrorCode.VELOCITY_LIMIT, f"A{j + 1} commanded at {v[j]:.3f} rad/s "
                                                          f"(limit {self.v_max[j]:.3f})")
        a = np.abs(step - self._prev_step) / (dt * dt)
        if np.any(a > self.a_max):
            j = int(np.argmax(a / self.a_max))
            return self._abort(ErrorCode.ACCELERATION_LIMIT, f"A{j + 1} commanded acceleration {a[j]:.2f} rad/s² "
                                                              f"(limit {self.a_max[j]:.2f})")
        self._prev_step = step
        self._prev_cmd = q
        self.commanded = q
        return None

    def _handle_reply(self, data: bytes, t_arrival: float) -> None:
        f = self.config.faults
        if f.drop_reply and self._rng.random() < f.drop_reply:
            return
        try:
            msg = self.codec.decode("FRICommandMessage", data)
        except DecodeError as exc:
            self._error(ErrorCode.DECODE, str(exc))
            return
        hdr = msg["header"]
        if hdr["messageIdentifier"] != self.schema.command_id:
            self._error(ErrorCode.BAD_MESSAGE_ID, f"{hdr['messageIdentifier']:#x}")
            if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                self._abort(ErrorCode.BAD_MESSAGE_ID, "command with a wrong message identifier")
            return
        refl = hdr["reflectedSequenceCounter"]
        if refl in self._answered:
            self.stats.duplicates_received += 1
            return
        cseq = hdr["sequenceCounter"]
        if self._last_client_seq is not None and not 0 < (cseq - self._last_client_seq) % (1 << 32) < 1 << 31:
            self._error(ErrorCode.SEQUENCE_COUNTER, f"client counter {cseq} after {self._last_client_seq}")
            if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
                self._abort(ErrorCode.SEQUENCE_COUNTER, "client sequence counter not increasing")
            return
        self._last_client_seq = cseq
        sent = self._sent_at.get(refl)
        if sent is not None:
            self._answered.add(refl)
            lat = t_arrival - sent
            self.stats.latencies.append(lat)
            self.stats.replies += 1
            if refl in self._judged:
                self.stats.late += 1  # its slot was already judged missing
            else:
                self._lat_by_seq[refl] = lat
        if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
            self._check_command(msg)

    def _close_slot(self, first: int) -> None:
        """Judge the slot of ``receive_multiplier`` messages from ``first`` once it has
        passed: answered in time (latency recorded in periods), late, or missing."""
        m = self.config.receive_multiplier
        lats = [self._lat_by_seq[s] for s in ((first + i) % (1 << 32) for i in range(m)) if s in self._lat_by_seq]
        lat = min(lats) if lats else None
        if lat is None:
            self.stats.missed += 1
            self._silent += 1
            if self._silent >= 10:
                self._last_client_seq = None  # a silent client that comes back is a new client
            q = self.quality.record(None)
        elif lat > self.period * m:
            self.stats.missed += 1
            q = self.quality.record(None)
        else:
            self._silent = 0
            q = self.quality.record(lat / self.period)
        st = self.state
        if st == SessionState.MONITORING_WAIT and q >= ConnectionQuality.GOOD:
            self._set_state(SessionState.MONITORING_READY, f"(quality {q.name})")
        elif st == SessionState.MONITORING_READY and q < ConnectionQuality.GOOD:
            self._set_state(SessionState.MONITORING_WAIT, f"(quality {q.name})")
        elif st in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE) and q < ConnectionQuality.GOOD:
            self._abort(ErrorCode.QUALITY, f"connection quality {q.name}")

    def _drain(self, sock: socket.socket, buf: bytearray) -> None:
        """Read and handle every datagram waiting on ``sock``, each with its arrival time."""
        while True:
            try:
                n, anc, _, addr = sock.recvmsg_into([buf], stamps.ANCILLARY_SIZE)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            t_arr = stamps.arrival(anc)
            if addr[0] != self.config.client_host:
                self._error(ErrorCode.DECODE, f"datagram from foreign address {addr[0]}")
                continue
            self._handle_reply(bytes(buf[:n]), t_arr)

    def _run(self) -> None:
        from cell.plugins.hardware.iiwa.client import set_realtime
        set_realtime(self.config.realtime_priority, "sunrise-emulator")
        self.plant.thread_id = threading.get_ident()
        sock = self._sock
        assert sock is not None
        period = self.period
        m = self.config.receive_multiplier
        t_next = time.monotonic()
        since_expect = 0
        pending: deque[int] = deque()
        buf = bytearray(2048)
        try:
            while not self._stop.is_set():
                if self.plant.run_jobs():
                    now = time.monotonic()
                    if now > t_next + period:
                        self.stats.overruns += int((now - t_next) / period)
                        t_next = now
                        pending.clear()  # the emulator was late, not the client
                    if self.plant.teleported and self.state in (SessionState.COMMANDING_WAIT,
                                                                SessionState.COMMANDING_ACTIVE):
                        # the simulation was reset under the arm: the app restarts the overlay
                        # (after MONITORING_READY messages; the new hold is the measured position)
                        self._set_state(SessionState.MONITORING_READY, "(simulation reset)")
                        self._start_auto = True
                    if self.plant.teleported and self.state not in (SessionState.COMMANDING_WAIT,
                                                                    SessionState.COMMANDING_ACTIVE):
                        self.commanded = self.plant.measured_q()
                now = time.monotonic()
                if now > t_next + period:
                    self.stats.overruns += int((now - t_next) / period)
                    t_next = now
                    pending.clear()
                self._flush_delayed()
                self._time_faults()
                self._handle_requests()
                if (self.config.auto_overlay and self.state == SessionState.MONITORING_READY
                        and "auto" not in self._faults_fired and not self._shutting_down):
                    self._faults_fired.add("auto")
                    self._start_auto = True  # after overlay_delay s and ready_messages
                self._maybe_start_overlay()
                if self.state == SessionState.COMMANDING_WAIT and self.now - self._wait_since > self.config.wait_timeout:
                    self._abort(ErrorCode.WAIT_TIMEOUT, "client did not follow the ipo position")
                send = self.state != SessionState.IDLE or self._idle_left > 0
                if self.state == SessionState.IDLE and self._idle_left > 0:
                    self._idle_left -= 1
                if send:
                    seq = self._seq
                    self._seq = (self._seq + 1) % (1 << 32)
                    data = self.codec.encode("FRIMonitoringMessage", self._monitoring_message(seq))
                    t_send = time.monotonic()  # ≥ t_next: the emulator's own lateness is not the client's
                    self._sent_at[seq] = t_send
                    self._send_with_faults(data, t_send)
                    self.stats.sent += 1
                    if self.state == SessionState.MONITORING_READY:
                        self._ready_sent += 1
                    if self.state != SessionState.IDLE:
                        since_expect += 1
                        if since_expect >= m:
                            since_expect = 0
                            pending.append(seq)
                if (self._shutting_down and self.state == SessionState.IDLE and self._idle_left <= 0
                        and not self._delayed):
                    if self._held is not None:  # a message held back for reordering still goes out
                        self._send(self._held)
                        self._held = None
                    self._shutdown_done.set()  # the IDLE messages are out: fall silent
                    break
                deadline = t_next + period
                while True:
                    self._flush_delayed()
                    now = time.monotonic()
                    left = deadline - now
                    if left <= 0:
                        self._drain(sock, buf)  # what arrived while this thread was late counts too
                        break
                    if self._delayed:
                        left = min(left, max(0.0, self._delayed[0][0] - now))
                    r, _, _ = select.select([sock], [], [], left)
                    if r:
                        self._drain(sock, buf)
                # the slot of each expected message closes m periods after it was *sent* (not
                # after the cycle it was sent in: a cycle the emulator starts late leaves the
                # client less time, which must not count against it)
                now = time.monotonic()
                while pending and now - self._sent_at.get(pending[0], -np.inf) >= m * period:
                    s = pending.popleft()
                    self._judged.add(s)
                    if self.state != SessionState.IDLE:
                        self._close_slot(s)
                f = self.config.faults
                keep = 4 * m + 8 + int((f.delay + f.jitter) / period) + 1  # periods a reply may take
                for s in [s for s in self._sent_at if (self._seq - s) % (1 << 32) > keep]:
                    self._sent_at.pop(s, None)
                    self._answered.discard(s)
                    self._lat_by_seq.pop(s, None)
                    self._judged.discard(s)
                self.plant.step(self.commanded, period)
                t_next = deadline
        except Exception as exc:  # noqa: BLE001 - the emulator thread must report, not vanish
            log.error("sunrise emulator crashed", error=f"{type(exc).__name__}: {exc}")
            self._event("crash", f"{type(exc).__name__}: {exc}")
            raise
