"""Client-side FRI session semantics, as KUKA's SDK ``ClientApplication::step()`` defines them.

One call of :meth:`FriSession.step` handles one received datagram: decode, check the message
identifier, the sequence counter and the content (:mod:`.plausibility`), report a session-state
change, dispatch by state (MONITORING_WAIT/READY → ``monitor``, COMMANDING_WAIT →
``wait_for_command``, COMMANDING_ACTIVE → ``command``, IDLE → nothing), then answer every
``receiveMultiplier``-th message with our own sequence counter (from 0) and the monitoring
message's counter reflected. No sockets here: the transport is :mod:`.loop`, which makes this
logic testable byte for byte.

:meth:`FriSession.step` never raises: whatever the datagram holds, it returns the reply or None
and counts why it did not answer (:class:`SessionCounters`). Where it differs from the SDK, it
is on the side of safety:

* a datagram that does not decode, carries another message identifier, or decodes to
  nonsense (an unknown enum value, the wrong number of joints, a non-finite value, an
  implausible or changed send period) is dropped and counted instead of ending the session;
* a monitoring message whose ``sequenceCounter`` is not newer than the last one (a duplicate or
  a stale, reordered message) is dropped without a reply; so is one that jumps further ahead
  than ``max_sequence_jump`` (the window is not moved by it);
* a client callback may return None: no reply is sent (the controller then sees a missing
  reply and, after a few, ends the session);
* with a ``receiveMultiplier`` m > 1 the command callbacks run on the messages that are
  answered (every m-th), not on every message.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

from cell.plugins.hardware.iiwa._log import get_logger

from cell.plugins.hardware.iiwa.codec import Codec, DecodeError, PositionCommandEncoder
from cell.plugins.hardware.iiwa.fri_schema import FRI_1_15, ClientCommandMode, ConnectionQuality, SafetyState, \
    Schema, SessionState
from cell.plugins.hardware.iiwa.plausibility import Implausible, check_monitoring

log = get_logger(__name__)

_U32 = 1 << 32

DEFAULT_MAX_SEQUENCE_JUMP = 250
"""Messages a sequence counter may jump ahead of the last accepted one (1.25 s at 5 ms, well
beyond any receive timeout)."""


class BadMessageId(DecodeError):
    """A monitoring datagram carried another ``messageIdentifier`` than the schema's."""


@dataclass
class Command:
    """What a client callback returns: ``q`` joint positions (rad, Python floats), and in
    TORQUE / WRENCH modes the ``torque`` (N·m) or ``wrench`` (N, N·m) field."""

    q: list[float]
    torque: list[float] | None = None
    wrench: list[float] | None = None


class LBRClient(Protocol):
    """The callbacks of an FRI client application (the SDK's ``LBRClient``). ``monitor``,
    ``wait_for_command`` and ``command`` return the reply's command, or None for no reply;
    ``on_dropped`` hears of every datagram dropped for its content (not for its transport)."""

    def on_state_change(self, old: SessionState, new: SessionState, session: "FriSession") -> None: ...

    def monitor(self, session: "FriSession") -> Command | None: ...

    def wait_for_command(self, session: "FriSession") -> Command | None: ...

    def command(self, session: "FriSession") -> Command | None: ...

    def on_dropped(self, error: DecodeError, session: "FriSession") -> None: ...


class EchoClient:
    """The SDK's default behaviours: in monitoring states echo ``commandedJointPosition``, in
    commanding states echo the ipo position (plus zero torque / wrench in those modes, which the
    controller's consistency checks require)."""

    def on_state_change(self, old: SessionState, new: SessionState, session: "FriSession") -> None:
        log.info("fri session state", old=old.name, new=new.name)

    def monitor(self, session: "FriSession") -> Command | None:
        return Command(session.commanded_q)

    def wait_for_command(self, session: "FriSession") -> Command | None:
        return session.echo_ipo()

    def command(self, session: "FriSession") -> Command | None:
        return session.echo_ipo()

    def on_dropped(self, error: DecodeError, session: "FriSession") -> None:
        return None


@dataclass
class SessionCounters:
    """What the session counted: messages received (accepted) and answered; datagrams dropped
    as malformed (``decode_errors``), wrong identifier (``bad_id``), stale or duplicate
    (``stale``), too far ahead (``seq_jump``), decodable nonsense (``invalid``); accepted
    messages left unanswered because the client application had no safe command
    (``unanswered``) or failed (``client_errors``)."""

    received: int = 0
    replies: int = 0
    decode_errors: int = 0
    bad_id: int = 0
    stale: int = 0
    seq_jump: int = 0
    invalid: int = 0
    unanswered: int = 0
    client_errors: int = 0


class FriSession:
    """The SDK's state semantics for an LBR client, for one arm of ``n_joints`` joints.

    ``max_sequence_jump``: how far ahead of the last accepted message a sequence counter may
    be. The window restarts only after the controller reported IDLE.
    """

    def __init__(self, client: LBRClient | None = None, *, schema: Schema = FRI_1_15, n_joints: int = 7,
                 max_sequence_jump: int = DEFAULT_MAX_SEQUENCE_JUMP) -> None:
        self.client: LBRClient = client or EchoClient()
        self.schema = schema
        self.n = n_joints
        self.max_sequence_jump = int(max_sequence_jump)
        self._codec = Codec(schema)
        self._encoder = PositionCommandEncoder(schema, n_joints)
        self.state = SessionState.IDLE
        """The session state of the last accepted monitoring message (initially IDLE)."""
        self.quality = ConnectionQuality.POOR
        self.safety_state = SafetyState.NORMAL_OPERATION
        self.send_period_ms = 0
        self.receive_multiplier = 1
        self._pinned_period: int | None = None
        self._pinned_multiplier: int | None = None
        self.sequence_counter = 0
        """Our next ``header.sequenceCounter``."""
        self._last_send_counter = 0
        self._last_monitor_seq: int | None = None
        self.monitor_seq = 0
        """``sequenceCounter`` of the last accepted monitoring message."""
        self.message: dict[str, Any] = {}
        """The last accepted monitoring message, decoded."""
        self.rx_time = 0.0
        """Client clock (``time.monotonic``, s) at which the current datagram arrived."""
        self.counters = SessionCounters()
        self.last_drop: str | None = None
        """Why the last dropped datagram was dropped."""

    # --- accessors of the last monitoring message (rad, N·m) ------------------------------------

    def _jv(self, part: str, name: str) -> list[float] | None:
        d = self.message.get(part)
        if d is None:
            return None
        v = d.get(name)
        return None if v is None else v.get("value")

    @property
    def measured_q(self) -> list[float] | None:
        """``monitorData.measuredJointPosition`` (rad)."""
        return self._jv("monitorData", "measuredJointPosition")

    @property
    def commanded_q_reported(self) -> list[float] | None:
        """``monitorData.commandedJointPosition`` (rad) as the controller reported it, or None."""
        return self._jv("monitorData", "commandedJointPosition")

    @property
    def commanded_q(self) -> list[float]:
        """``monitorData.commandedJointPosition`` (rad); the measured position if absent."""
        v = self._jv("monitorData", "commandedJointPosition") or self.measured_q
        if v is None:
            raise DecodeError("monitoring message without commanded or measured joint positions")
        return v

    @property
    def ipo_q(self) -> list[float] | None:
        """``ipoData.jointPosition`` (rad), the interpolator's setpoint; commanding states only."""
        return self._jv("ipoData", "jointPosition")

    @property
    def measured_torque(self) -> list[float] | None:
        return self._jv("monitorData", "measuredTorque")

    @property
    def external_torque(self) -> list[float] | None:
        return self._jv("monitorData", "externalTorque")

    @property
    def timestamp(self) -> float:
        """``monitorData.timestamp`` of the last accepted message (controller Unix time, s)."""
        ts = (self.message.get("monitorData") or {}).get("timestamp") or {}
        return float(ts.get("sec", 0)) + float(ts.get("nanosec", 0)) * 1e-9

    @property
    def client_command_mode(self) -> ClientCommandMode:
        ipo = self.message.get("ipoData") or {}
        return ClientCommandMode(ipo.get("clientCommandMode", 0))

    @property
    def tracking_performance(self) -> float | None:
        ipo = self.message.get("ipoData") or {}
        return ipo.get("trackingPerformance")

    @property
    def sample_time(self) -> float:
        """``sendPeriod`` in seconds (the SDK's ``getSampleTime``)."""
        return self.send_period_ms * 1e-3

    @property
    def command_period(self) -> float:
        """Seconds between two of our replies as the controller declares it: sendPeriod ×
        receiveMultiplier."""
        return self.send_period_ms * 1e-3 * max(self.receive_multiplier, 1)

    def echo_ipo(self) -> Command:
        """The ipo position, with zero torque / wrench in TORQUE / WRENCH modes."""
        q = self.ipo_q
        if q is None:
            raise DecodeError("commanding state without ipoData.jointPosition")
        mode = self.client_command_mode
        return Command(q, torque=[0.0] * self.n if mode == ClientCommandMode.TORQUE else None,
                       wrench=[0.0] * 6 if mode == ClientCommandMode.WRENCH else None)

    # --- the step ---------------------------------------------------------------------------

    def _drop(self, counter: str, why: str) -> None:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        self.last_drop = why

    def step(self, data: bytes | bytearray | memoryview, length: int | None = None,
             rx_time: float | None = None) -> bytes | None:
        """Handle one received datagram (``rx_time``: its arrival on the client's monotonic
        clock, s; now if None); return the reply to send, or None. Never raises: a datagram
        that is dropped is counted in :attr:`counters` and described in :attr:`last_drop`."""
        self.rx_time = time.monotonic() if rx_time is None else rx_time
        try:
            msg = self._codec.decode("FRIMonitoringMessage", data, length)
        except DecodeError as exc:
            self._drop("decode_errors", str(exc))
            return None
        except Exception as exc:  # noqa: BLE001 - no datagram may end the session
            self._drop("decode_errors", f"{type(exc).__name__}: {exc}")
            return None
        hdr = msg["header"]
        if hdr["messageIdentifier"] != self.schema.monitor_id:
            self._drop("bad_id", f"monitoring message identifier {hdr['messageIdentifier']:#x}, "
                                 f"expected {self.schema.monitor_id:#x}")
            return None
        seq = hdr["sequenceCounter"]
        if self._last_monitor_seq is not None:
            d = (seq - self._last_monitor_seq) % _U32
            if d == 0 or d >= _U32 // 2:
                self._drop("stale", f"sequence counter {seq} not after {self._last_monitor_seq}")
                return None
            if d > self.max_sequence_jump:
                self._drop("seq_jump", f"sequence counter {seq} jumps {d} ahead of {self._last_monitor_seq}")
                return None
        try:
            period, mult = check_monitoring(msg, self.n, self._pinned_period, self._pinned_multiplier)
        except Implausible as exc:
            self._drop("invalid", str(exc))
            self._tell_dropped(exc)
            return None
        self._last_monitor_seq = seq
        self.monitor_seq = seq
        self.counters.received += 1
        self.message = msg
        ci = msg["connectionInfo"]
        new_state = SessionState(ci["sessionState"])
        self.quality = ConnectionQuality(ci["quality"])
        self.send_period_ms, self.receive_multiplier = period, mult
        self._pinned_period, self._pinned_multiplier = period, mult
        ri = msg.get("robotInfo") or {}
        self.safety_state = SafetyState(ri.get("safetyState", self.safety_state))
        try:
            return self._dispatch(new_state, seq)
        except Exception as exc:  # noqa: BLE001 - a failing client application sends nothing
            self.counters.client_errors += 1
            self.last_drop = f"client application failed: {type(exc).__name__}: {exc}"
            log.error("fri client application failed", error=self.last_drop)
            return None
        finally:
            if new_state == SessionState.IDLE:
                # a closed session: the next one may start with any counter and period
                self._last_monitor_seq = None
                self._pinned_period = self._pinned_multiplier = None

    def _tell_dropped(self, exc: DecodeError) -> None:
        try:
            self.client.on_dropped(exc, self)
        except Exception as err:  # noqa: BLE001
            self.counters.client_errors += 1
            log.error("fri client application failed", error=f"{type(err).__name__}: {err}")

    def _dispatch(self, new_state: SessionState, seq: int) -> bytes | None:
        if new_state != self.state:
            old, self.state = self.state, new_state
            self.client.on_state_change(old, new_state, self)
        st = self.state
        if st == SessionState.IDLE:
            return None
        self._last_send_counter += 1
        if self._last_send_counter < self.receive_multiplier:
            return None
        self._last_send_counter = 0
        # the command callbacks run once per reply (the SDK runs them on every message), so a
        # stream sampled at the command period advances one row per command sent
        if st == SessionState.COMMANDING_ACTIVE:
            cmd = self.client.command(self)
        elif st == SessionState.COMMANDING_WAIT:
            cmd = self.client.wait_for_command(self)
        else:
            cmd = self.client.monitor(self)
        if cmd is None:
            self.counters.unanswered += 1
            return None
        out = self._encoder.encode(self.sequence_counter, seq, cmd.q, cmd.torque, cmd.wrench)
        self.sequence_counter = (self.sequence_counter + 1) % _U32
        self.counters.replies += 1
        return out
