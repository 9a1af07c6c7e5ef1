"""Client-side FRI session semantics, as KUKA's SDK ``ClientApplication::step()`` defines them.

One call of :meth:`FriSession.step` handles one received datagram: decode, check the message
identifier, report a session-state change, dispatch by state (MONITORING_WAIT/READY →
``monitor``, COMMANDING_WAIT → ``wait_for_command``, COMMANDING_ACTIVE → ``command``, IDLE →
nothing), then answer every ``receiveMultiplier``-th message with our own sequence counter
(from 0) and the monitoring message's counter reflected. No sockets here: the transport is
:mod:`.client`, which makes this logic testable byte for byte.

Two deliberate differences from the SDK, both on the side of robustness: a malformed datagram
or one with a wrong identifier is dropped and counted instead of ending the session (the
controller's own quality accounting sees the missing reply), and a monitoring message whose
``sequenceCounter`` is not newer than the last one (a duplicate or a reordered, stale one) is
dropped and counted without a reply.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from cell.plugins.hardware.iiwa._log import get_logger

from cell.plugins.hardware.iiwa.codec import Codec, DecodeError, PositionCommandEncoder
from cell.plugins.hardware.iiwa.fri_schema import FRI_1_15, ClientCommandMode, ConnectionQuality, SafetyState, \
    Schema, SessionState

log = get_logger(__name__)

_U32 = 1 << 32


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
    """The callbacks of an FRI client application (the SDK's ``LBRClient``)."""

    def on_state_change(self, old: SessionState, new: SessionState, session: "FriSession") -> None: ...

    def monitor(self, session: "FriSession") -> Command: ...

    def wait_for_command(self, session: "FriSession") -> Command: ...

    def command(self, session: "FriSession") -> Command: ...


class EchoClient:
    """The SDK's default behaviours: in monitoring states echo ``commandedJointPosition``, in
    commanding states echo the ipo position (plus zero torque / wrench in those modes, which the
    controller's consistency checks require)."""

    def on_state_change(self, old: SessionState, new: SessionState, session: "FriSession") -> None:
        log.info("fri session state", old=old.name, new=new.name)

    def monitor(self, session: "FriSession") -> Command:
        return Command(session.commanded_q)

    def wait_for_command(self, session: "FriSession") -> Command:
        return session.echo_ipo()

    def command(self, session: "FriSession") -> Command:
        return session.echo_ipo()


@dataclass
class SessionCounters:
    """What the session counted: messages received and answered, and datagrams dropped as
    malformed, wrong-identifier, or stale/duplicate."""

    received: int = 0
    replies: int = 0
    decode_errors: int = 0
    bad_id: int = 0
    stale: int = 0


class FriSession:
    """The SDK's state semantics for an LBR client, for one arm of ``n_joints`` joints."""

    def __init__(self, client: LBRClient | None = None, *, schema: Schema = FRI_1_15, n_joints: int = 7) -> None:
        self.client: LBRClient = client or EchoClient()
        self.schema = schema
        self.n = n_joints
        self._codec = Codec(schema)
        self._encoder = PositionCommandEncoder(schema, n_joints)
        self.state = SessionState.IDLE
        """The session state of the last accepted monitoring message (initially IDLE)."""
        self.quality = ConnectionQuality.POOR
        self.safety_state = SafetyState.NORMAL_OPERATION
        self.send_period_ms = 0
        self.receive_multiplier = 1
        self.sequence_counter = 0
        """Our next ``header.sequenceCounter``."""
        self._last_send_counter = 0
        self._last_monitor_seq: int | None = None
        self.monitor_seq = 0
        """``sequenceCounter`` of the last accepted monitoring message."""
        self.message: dict[str, Any] = {}
        """The last accepted monitoring message, decoded."""
        self.counters = SessionCounters()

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
    def commanded_q(self) -> list[float]:
        """``monitorData.commandedJointPosition`` (rad); the measured position if absent."""
        v = self._jv("monitorData", "commandedJointPosition") or self.measured_q
        if v is None:
            raise DecodeError("monitoring message without commanded or measured joint positions")
        return v

    @property
    def ipo_q(self) -> list[float] | None:
        """``ipoData.jointPosition`` (rad); present in commanding states only."""
        return self._jv("ipoData", "jointPosition")

    @property
    def measured_torque(self) -> list[float] | None:
        return self._jv("monitorData", "measuredTorque")

    @property
    def external_torque(self) -> list[float] | None:
        return self._jv("monitorData", "externalTorque")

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
        """Seconds between two of our replies: sendPeriod × receiveMultiplier."""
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

    def step(self, data: bytes | bytearray | memoryview, length: int | None = None) -> bytes | None:
        """Handle one received datagram; return the reply to send, or None. Raises
        :class:`DecodeError` / :class:`BadMessageId` after counting them (the caller drops the
        datagram). Exceptions of the client callbacks propagate."""
        try:
            msg = self._codec.decode("FRIMonitoringMessage", data, length)
        except DecodeError:
            self.counters.decode_errors += 1
            raise
        hdr = msg["header"]
        if hdr["messageIdentifier"] != self.schema.monitor_id:
            self.counters.bad_id += 1
            raise BadMessageId(f"monitoring message identifier {hdr['messageIdentifier']:#x}, "
                               f"expected {self.schema.monitor_id:#x}")
        seq = hdr["sequenceCounter"]
        if self._last_monitor_seq is not None:
            d = (seq - self._last_monitor_seq) % _U32
            if d == 0 or d >= _U32 // 2:
                self.counters.stale += 1
                return None
        self._last_monitor_seq = seq
        self.monitor_seq = seq
        self.counters.received += 1
        self.message = msg
        ci = msg.get("connectionInfo") or {}
        new_state = SessionState(ci.get("sessionState", 0))
        self.quality = ConnectionQuality(ci.get("quality", 0))
        self.send_period_ms = ci.get("sendPeriod", self.send_period_ms)
        self.receive_multiplier = ci.get("receiveMultiplier", self.receive_multiplier) or 1
        ri = msg.get("robotInfo") or {}
        self.safety_state = SafetyState(ri.get("safetyState", self.safety_state))
        if new_state != self.state:
            old, self.state = self.state, new_state
            self.client.on_state_change(old, new_state, self)
        st = self.state
        if st == SessionState.MONITORING_WAIT or st == SessionState.MONITORING_READY:
            cmd = self.client.monitor(self)
        elif st == SessionState.COMMANDING_WAIT:
            cmd = self.client.wait_for_command(self)
        elif st == SessionState.COMMANDING_ACTIVE:
            cmd = self.client.command(self)
        else:
            return None
        self._last_send_counter += 1
        if self._last_send_counter < self.receive_multiplier:
            return None
        self._last_send_counter = 0
        out = self._encoder.encode(self.sequence_counter, seq, cmd.q, cmd.torque, cmd.wrench)
        self.sequence_counter = (self.sequence_counter + 1) % _U32
        self.counters.replies += 1
        return out
