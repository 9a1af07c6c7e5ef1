"""A controller-side FRI 1.15 peer for adversarial tests of the iiwa FRI client.

It plays the KUKA Sunrise controller: it *encodes* ``FRIMonitoringMessage`` and
*decodes* ``FRICommandMessage`` with its own minimal proto2 wire-format code, written
independently of the project's client (nothing here imports ``cell``).

Where the numbers come from
---------------------------
Field numbers, enum values and message identifiers were read from KUKA's FRI Client
SDK 1.15 as published in the public repository ``lbr-stack/fri``, branch ``fri-1.15``,
archive ``FRI-Client-SDK_Cpp.zip``:

* ``src/protobuf_gen/FRIMessages.pb.c`` (nanopb 0.2.8, generated 2017-02-14 from
  FRIMessages.proto): the ``PB_FIELD2(tag, TYPE, LABEL, ...)`` tables below;
* ``src/protobuf_gen/FRIMessages.pb.h``: the enum values;
* ``include/friLBRState.h`` (``LBRMONITORMESSAGEID = 0x245142``) and
  ``include/friLBRCommand.h`` (``LBRCOMMANDMESSAGEID = 0x34001``);
* ``src/base/friClientApplication.cpp``: the client answers every datagram in
  MONITORING_*/COMMANDING_* (none in IDLE), once every ``receiveMultiplier`` datagrams,
  with ``reflectedSequenceCounter`` = the monitoring ``sequenceCounter``;
  ``src/client_lbr/friLBRClient.cpp``: in COMMANDING_WAIT the SDK client echoes the ipo
  joint position.

FRIMonitoringMessage: header=1 (required), robotInfo=2, monitorData=3, connectionInfo=4,
    ipoData=5, requestedTransformations=6 (repeated), endOfMessageData=15
FRICommandMessage:    header=1 (required), commandData=2, endOfMessageData=15
MessageHeader:        messageIdentifier=1, sequenceCounter=2, reflectedSequenceCounter=3
                      (all required uint32)
RobotInfo:            numberOfJoints=1 int32, safetyState=2 enum, driveState=5 repeated enum,
                      operationMode=6 enum, controlMode=7 enum
MessageMonitorData:   measuredJointPosition=1, measuredTorque=2, commandedJointPosition=3,
                      commandedTorque=4, externalTorque=5 (JointValues), readIORequest=8,
                      timestamp=15 (TimeStamp: sec=1, nanosec=2, required uint32)
ConnectionInfo:       sessionState=1 (required enum), quality=2 (required enum),
                      sendPeriod=3 uint32 [ms], receiveMultiplier=4 uint32
MessageIpoData:       jointPosition=1 (JointValues), clientCommandMode=10 enum,
                      overlayType=11 enum, trackingPerformance=12 double
MessageCommandData:   jointPosition=1 (JointValues), cartesianWrenchFeedForward=2,
                      jointTorque=3 (JointValues), commandedTransformations=4, writeIORequest=5
JointValues:          value=1 repeated double (proto2, not packed by default)

Joint limits and speeds are KUKA's LBR iiwa 14 R820 datasheet figures, typed in here.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import random
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Sequence

# --------------------------------------------------------------------------- constants

MONITOR_MESSAGE_ID = 0x245142
COMMAND_MESSAGE_ID = 0x34001

# FRISessionState
IDLE, MONITORING_WAIT, MONITORING_READY, COMMANDING_WAIT, COMMANDING_ACTIVE = 0, 1, 2, 3, 4
COMMANDING = (COMMANDING_WAIT, COMMANDING_ACTIVE)
# FRIConnectionQuality
POOR, FAIR, GOOD, EXCELLENT = 0, 1, 2, 3
# SafetyState
NORMAL_OPERATION, SAFETY_STOP_LEVEL_0, SAFETY_STOP_LEVEL_1, SAFETY_STOP_LEVEL_2 = 0, 1, 2, 3
# OperationMode / DriveState / ControlMode / ClientCommandMode / OverlayType
TEST_MODE_1, TEST_MODE_2, AUTOMATIC_MODE = 0, 1, 2
DRIVE_OFF, DRIVE_TRANSITIONING, DRIVE_ACTIVE = 0, 1, 2
POSITION_CONTROLMODE = 0
CCM_NO_COMMAND_MODE, CCM_POSITION = 0, 1
OVERLAY_NONE, OVERLAY_JOINT = 0, 1

# Field numbers (see module docstring).
class MonF:  # FRIMonitoringMessage
    HEADER, ROBOT_INFO, MONITOR_DATA, CONNECTION_INFO, IPO_DATA, REQ_TRAFOS, END_OF = 1, 2, 3, 4, 5, 6, 15


class CmdF:  # FRICommandMessage
    HEADER, COMMAND_DATA, END_OF = 1, 2, 15


class HdrF:  # MessageHeader
    MESSAGE_ID, SEQ, REFLECTED_SEQ = 1, 2, 3


class RobotF:  # RobotInfo
    N_JOINTS, SAFETY_STATE, DRIVE_STATE, OPERATION_MODE, CONTROL_MODE = 1, 2, 5, 6, 7


class MonDataF:  # MessageMonitorData
    MEASURED_Q, MEASURED_TAU, COMMANDED_Q, COMMANDED_TAU, EXTERNAL_TAU, READ_IO, TIMESTAMP = 1, 2, 3, 4, 5, 8, 15


class ConnF:  # ConnectionInfo
    SESSION_STATE, QUALITY, SEND_PERIOD, RECEIVE_MULTIPLIER = 1, 2, 3, 4


class IpoF:  # MessageIpoData
    JOINT_POSITION, CLIENT_COMMAND_MODE, OVERLAY_TYPE, TRACKING = 1, 10, 11, 12


class CmdDataF:  # MessageCommandData
    JOINT_POSITION, WRENCH, JOINT_TORQUE, TRAFOS, WRITE_IO = 1, 2, 3, 4, 5


class TsF:
    SEC, NANOSEC = 1, 2


JV_VALUE = 1  # JointValues.value

# LBR iiwa 14 R820 datasheet: axis speeds [deg/s] and axis ranges [deg].
V_MAX_DEG_S = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)
V_MAX = tuple(math.radians(v) for v in V_MAX_DEG_S)
Q_LIMIT_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
Q_LIMIT = tuple(math.radians(v) for v in Q_LIMIT_DEG)
N_JOINTS = 7

# A benign, well-inside-the-limits arm configuration to hold.
Q0 = (0.0, 0.5236, 0.0, -1.5708, 0.0, 1.0472, 0.0)


# --------------------------------------------------------------------------- wire format

class PeerDecodeError(ValueError):
    """A datagram the peer cannot parse as protobuf wire format / as the message."""


def _enc_varint(n: int) -> bytes:
    if n < 0:
        n += 1 << 64
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


_SMALL_VARINTS = [_enc_varint(i) for i in range(1 << 14)]


def enc_varint(n: int) -> bytes:
    """Base-128 varint. Negative numbers are 64-bit two's complement (10 bytes), as
    protobuf encodes negative int32/enum values. Values >= 2**64 give over-long
    (invalid) varints on purpose; the fuzzer uses that."""
    if 0 <= n < 1 << 14:
        return _SMALL_VARINTS[n]
    return _enc_varint(n)


_KEYS: dict[tuple[int, int], bytes] = {}


def enc_key(field_no: int, wire_type: int) -> bytes:
    k = _KEYS.get((field_no, wire_type))
    if k is None:
        k = _KEYS[(field_no, wire_type)] = enc_varint((field_no << 3) | wire_type)
    return k


def read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    for i in range(10):
        if pos >= len(buf):
            raise PeerDecodeError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            if result >= 1 << 64:
                raise PeerDecodeError("varint overflows 64 bits")
            return result, pos
        shift += 7
    raise PeerDecodeError("varint longer than 10 bytes")


def parse_fields(buf: bytes) -> list[tuple[int, int, object]]:
    """Split a message into (field number, wire type, value): varint -> int,
    fixed64 -> 8 raw bytes, length-delimited -> bytes, fixed32 -> 4 raw bytes."""
    out: list[tuple[int, int, object]] = []
    pos = 0
    n = len(buf)
    while pos < n:
        key, pos = read_varint(buf, pos)
        fno, wt = key >> 3, key & 7
        if fno == 0:
            raise PeerDecodeError("field number 0")
        if wt == 0:
            val, pos = read_varint(buf, pos)
        elif wt == 1:
            if pos + 8 > n:
                raise PeerDecodeError("truncated fixed64")
            val, pos = buf[pos:pos + 8], pos + 8
        elif wt == 2:
            length, pos = read_varint(buf, pos)
            if pos + length > n:
                raise PeerDecodeError("truncated length-delimited field")
            val, pos = buf[pos:pos + length], pos + length
        elif wt == 5:
            if pos + 4 > n:
                raise PeerDecodeError("truncated fixed32")
            val, pos = buf[pos:pos + 4], pos + 4
        else:
            raise PeerDecodeError(f"unsupported wire type {wt}")
        out.append((fno, wt, val))
    return out


def _joint_values(buf: bytes) -> list[float]:
    vals: list[float] = []
    for fno, wt, val in parse_fields(buf):
        if fno != JV_VALUE:
            continue
        if wt == 1:
            vals.append(struct.unpack("<d", val)[0])
        elif wt == 2:  # packed
            if len(val) % 8:
                raise PeerDecodeError("packed doubles not a multiple of 8 bytes")
            vals.extend(struct.unpack(f"<{len(val) // 8}d", val))
        else:
            raise PeerDecodeError(f"JointValues.value with wire type {wt}")
    return vals


def _uint32(wt: int, val: object, name: str) -> int:
    if wt != 0:
        raise PeerDecodeError(f"{name}: wire type {wt}, expected varint")
    return int(val) & 0xFFFFFFFF  # uint32 truncation, as protobuf does


# Tree representation of a message: a list of nodes (kind, field number, value).
#   ("v", f, int)        varint
#   ("d", f, float)      double (fixed64)
#   ("x64", f, bytes8)   raw fixed64 payload (e.g. a NaN with a chosen payload)
#   ("x32", f, bytes4)   raw fixed32
#   ("b", f, bytes)      length-delimited raw bytes
#   ("pd", f, [floats])  packed repeated double
#   ("m", f, [nodes])    sub-message
#   ("raw", 0, bytes)    bytes spliced in as they are
Node = tuple


_pack_d = struct.Struct("<d").pack


def encode_tree(nodes: Iterable[Node]) -> bytes:
    out = bytearray()
    keys = _KEYS
    for kind, fno, val in nodes:
        if kind == "d":
            out += keys.get((fno, 1)) or enc_key(fno, 1)
            out += _pack_d(val)
        elif kind == "v":
            out += keys.get((fno, 0)) or enc_key(fno, 0)
            out += _SMALL_VARINTS[val] if 0 <= val < 16384 else _enc_varint(val)
        elif kind == "m":
            payload = encode_tree(val)
            out += enc_key(fno, 2)
            out += enc_varint(len(payload))
            out += payload
        elif kind == "x64":
            out += enc_key(fno, 1) + bytes(val)
        elif kind == "x32":
            out += enc_key(fno, 5) + bytes(val)
        elif kind == "b":
            out += enc_key(fno, 2) + enc_varint(len(val)) + bytes(val)
        elif kind == "pd":
            payload = b"".join(_pack_d(x) for x in val)
            out += enc_key(fno, 2) + enc_varint(len(payload)) + payload
        elif kind == "raw":
            out += bytes(val)
        else:  # pragma: no cover - programming error
            raise ValueError(kind)
    return bytes(out)


def joint_values_nodes(values: Sequence[float], packed: bool = False) -> list[Node]:
    if packed:
        return [("pd", JV_VALUE, [float(v) for v in values])]
    return [("d", JV_VALUE, float(v)) for v in values]


# --------------------------------------------------------------------------- messages

@dataclass
class Monitoring:
    """One FRIMonitoringMessage. ``None`` leaves a field out."""

    seq: int
    session_state: int | None = MONITORING_READY
    quality: int | None = EXCELLENT
    send_period_ms: int | None = 5
    receive_multiplier: int | None = 1
    measured: Sequence[float] | None = Q0
    commanded: Sequence[float] | None = Q0
    ipo: Sequence[float] | None = None
    measured_torque: Sequence[float] | None = (0.0,) * N_JOINTS
    commanded_torque: Sequence[float] | None = (0.0,) * N_JOINTS
    external_torque: Sequence[float] | None = (0.0,) * N_JOINTS
    number_of_joints: int | None = N_JOINTS
    safety_state: int | None = NORMAL_OPERATION
    drive_state: Sequence[int] | None = (DRIVE_ACTIVE,) * N_JOINTS
    operation_mode: int | None = TEST_MODE_1
    control_mode: int | None = POSITION_CONTROLMODE
    client_command_mode: int | None = CCM_POSITION
    overlay_type: int | None = OVERLAY_JOINT
    tracking_performance: float | None = 1.0
    include_ipo_data: bool = True
    timestamp: tuple[int, int] | None = None
    message_id: int = MONITOR_MESSAGE_ID
    reflected_seq: int = 0
    packed: bool = False

    def header_tree(self) -> list[Node]:
        return [("m", MonF.HEADER, [("v", HdrF.MESSAGE_ID, self.message_id),
                                    ("v", HdrF.SEQ, self.seq),
                                    ("v", HdrF.REFLECTED_SEQ, self.reflected_seq)])]

    def body_tree(self) -> list[Node]:
        jv = lambda values: joint_values_nodes(values, self.packed)  # noqa: E731
        robot: list[Node] = []
        if self.number_of_joints is not None:
            robot.append(("v", RobotF.N_JOINTS, self.number_of_joints))
        if self.safety_state is not None:
            robot.append(("v", RobotF.SAFETY_STATE, self.safety_state))
        for d in self.drive_state or ():
            robot.append(("v", RobotF.DRIVE_STATE, d))
        if self.operation_mode is not None:
            robot.append(("v", RobotF.OPERATION_MODE, self.operation_mode))
        if self.control_mode is not None:
            robot.append(("v", RobotF.CONTROL_MODE, self.control_mode))

        mon: list[Node] = []
        for fno, values in ((MonDataF.MEASURED_Q, self.measured), (MonDataF.MEASURED_TAU, self.measured_torque),
                            (MonDataF.COMMANDED_Q, self.commanded), (MonDataF.COMMANDED_TAU, self.commanded_torque),
                            (MonDataF.EXTERNAL_TAU, self.external_torque)):
            if values is not None:
                mon.append(("m", fno, jv(values)))
        ts = self.timestamp
        if ts is None:
            now = time.time()
            ts = (int(now), int((now % 1.0) * 1e9))
        mon.append(("m", MonDataF.TIMESTAMP, [("v", TsF.SEC, ts[0]), ("v", TsF.NANOSEC, ts[1])]))

        conn: list[Node] = []
        if self.session_state is not None:
            conn.append(("v", ConnF.SESSION_STATE, self.session_state))
        if self.quality is not None:
            conn.append(("v", ConnF.QUALITY, self.quality))
        if self.send_period_ms is not None:
            conn.append(("v", ConnF.SEND_PERIOD, self.send_period_ms))
        if self.receive_multiplier is not None:
            conn.append(("v", ConnF.RECEIVE_MULTIPLIER, self.receive_multiplier))

        body: list[Node] = [("m", MonF.ROBOT_INFO, robot), ("m", MonF.MONITOR_DATA, mon),
                            ("m", MonF.CONNECTION_INFO, conn)]
        if self.include_ipo_data:
            ipo: list[Node] = []
            if self.ipo is not None:
                ipo.append(("m", IpoF.JOINT_POSITION, jv(self.ipo)))
            if self.client_command_mode is not None:
                ipo.append(("v", IpoF.CLIENT_COMMAND_MODE, self.client_command_mode))
            if self.overlay_type is not None:
                ipo.append(("v", IpoF.OVERLAY_TYPE, self.overlay_type))
            if self.tracking_performance is not None:
                ipo.append(("d", IpoF.TRACKING, self.tracking_performance))
            body.append(("m", MonF.IPO_DATA, ipo))
        return body

    def tree(self) -> list[Node]:
        return self.header_tree() + self.body_tree()

    def encode(self) -> bytes:
        """Direct (fast) encoding; byte-identical to ``encode_tree(self.tree())``."""
        sub, v = _sub, _vfield
        jv = lambda values: _jv_bytes(values, self.packed)  # noqa: E731
        out = sub(MonF.HEADER, v(HdrF.MESSAGE_ID, self.message_id) + v(HdrF.SEQ, self.seq)
                  + v(HdrF.REFLECTED_SEQ, self.reflected_seq))
        robot = b""
        if self.number_of_joints is not None:
            robot += v(RobotF.N_JOINTS, self.number_of_joints)
        if self.safety_state is not None:
            robot += v(RobotF.SAFETY_STATE, self.safety_state)
        for d in self.drive_state or ():
            robot += v(RobotF.DRIVE_STATE, d)
        if self.operation_mode is not None:
            robot += v(RobotF.OPERATION_MODE, self.operation_mode)
        if self.control_mode is not None:
            robot += v(RobotF.CONTROL_MODE, self.control_mode)
        out += sub(MonF.ROBOT_INFO, robot)
        mon = b""
        for fno, values in ((MonDataF.MEASURED_Q, self.measured), (MonDataF.MEASURED_TAU, self.measured_torque),
                            (MonDataF.COMMANDED_Q, self.commanded), (MonDataF.COMMANDED_TAU, self.commanded_torque),
                            (MonDataF.EXTERNAL_TAU, self.external_torque)):
            if values is not None:
                mon += sub(fno, jv(values))
        ts = self.timestamp
        if ts is None:
            now = time.time()
            ts = (int(now), int((now % 1.0) * 1e9))
        mon += sub(MonDataF.TIMESTAMP, v(TsF.SEC, ts[0]) + v(TsF.NANOSEC, ts[1]))
        out += sub(MonF.MONITOR_DATA, mon)
        conn = b""
        if self.session_state is not None:
            conn += v(ConnF.SESSION_STATE, self.session_state)
        if self.quality is not None:
            conn += v(ConnF.QUALITY, self.quality)
        if self.send_period_ms is not None:
            conn += v(ConnF.SEND_PERIOD, self.send_period_ms)
        if self.receive_multiplier is not None:
            conn += v(ConnF.RECEIVE_MULTIPLIER, self.receive_multiplier)
        out += sub(MonF.CONNECTION_INFO, conn)
        if self.include_ipo_data:
            ipo = b""
            if self.ipo is not None:
                ipo += sub(IpoF.JOINT_POSITION, jv(self.ipo))
            if self.client_command_mode is not None:
                ipo += v(IpoF.CLIENT_COMMAND_MODE, self.client_command_mode)
            if self.overlay_type is not None:
                ipo += v(IpoF.OVERLAY_TYPE, self.overlay_type)
            if self.tracking_performance is not None:
                ipo += enc_key(IpoF.TRACKING, 1) + _pack_d(self.tracking_performance)
            out += sub(MonF.IPO_DATA, ipo)
        return out


def _sub(fno: int, payload: bytes) -> bytes:
    return enc_key(fno, 2) + enc_varint(len(payload)) + payload


def _vfield(fno: int, value: int) -> bytes:
    return enc_key(fno, 0) + enc_varint(value)


def _jv_bytes(values: Sequence[float], packed: bool) -> bytes:
    if packed:
        payload = struct.pack(f"<{len(values)}d", *values)
        return _sub(JV_VALUE, payload)
    n = len(values)
    st = _JV_STRUCTS.get(n)
    if st is None:
        st = _JV_STRUCTS[n] = struct.Struct("<" + "Bd" * n)
    args = [0x09] * (2 * n)  # 0x09 = key of JointValues.value, wire type 1
    args[1::2] = values
    return st.pack(*args)


_JV_STRUCTS: dict[int, struct.Struct] = {}


@dataclass
class Command:
    """A decoded FRICommandMessage."""

    message_id: int
    seq: int
    reflected: int
    has_command_data: bool
    joint_position: tuple[float, ...] | None
    joint_torque: tuple[float, ...] | None


def _header(buf: bytes) -> tuple[int, int, int]:
    got: dict[int, int] = {}
    for fno, wt, val in parse_fields(buf):
        if fno in (HdrF.MESSAGE_ID, HdrF.SEQ, HdrF.REFLECTED_SEQ):
            got[fno] = _uint32(wt, val, "MessageHeader")
    missing = {HdrF.MESSAGE_ID, HdrF.SEQ, HdrF.REFLECTED_SEQ} - got.keys()
    if missing:
        raise PeerDecodeError(f"MessageHeader lacks required field(s) {sorted(missing)}")
    return got[HdrF.MESSAGE_ID], got[HdrF.SEQ], got[HdrF.REFLECTED_SEQ]


def decode_command(buf: bytes) -> Command:
    """Strict FRICommandMessage decoder (proto2 merge semantics: repeated sub-message
    occurrences concatenate)."""
    header: bytes | None = None
    has_cd = False
    jp: list[float] | None = None
    jt: list[float] | None = None
    for fno, wt, val in parse_fields(bytes(buf)):
        if fno == CmdF.HEADER:
            if wt != 2:
                raise PeerDecodeError("header is not length-delimited")
            header = (header or b"") + val  # merge
        elif fno == CmdF.COMMAND_DATA:
            if wt != 2:
                raise PeerDecodeError("commandData is not length-delimited")
            has_cd = True
            for f2, wt2, v2 in parse_fields(val):
                if f2 in (CmdDataF.JOINT_POSITION, CmdDataF.JOINT_TORQUE):
                    if wt2 != 2:
                        raise PeerDecodeError("JointValues is not length-delimited")
                    vals = _joint_values(v2)
                    if f2 == CmdDataF.JOINT_POSITION:
                        jp = (jp or []) + vals
                    else:
                        jt = (jt or []) + vals
    if header is None:
        raise PeerDecodeError("FRICommandMessage lacks its required header")
    mid, seq, refl = _header(header)
    return Command(mid, seq, refl, has_cd, None if jp is None else tuple(jp), None if jt is None else tuple(jt))


def decode_monitoring(buf: bytes) -> dict:
    """Small FRIMonitoringMessage decoder, used to check the encoder above."""
    out: dict = {}
    for fno, wt, val in parse_fields(buf):
        if fno == MonF.HEADER:
            out["message_id"], out["seq"], out["reflected_seq"] = _header(val)
        elif fno == MonF.ROBOT_INFO:
            for f2, _, v2 in parse_fields(val):
                name = {RobotF.N_JOINTS: "number_of_joints", RobotF.SAFETY_STATE: "safety_state",
                        RobotF.OPERATION_MODE: "operation_mode", RobotF.CONTROL_MODE: "control_mode"}.get(f2)
                if f2 == RobotF.DRIVE_STATE:
                    out.setdefault("drive_state", []).append(v2)
                elif name:
                    out[name] = v2
        elif fno == MonF.MONITOR_DATA:
            for f2, _, v2 in parse_fields(val):
                name = {MonDataF.MEASURED_Q: "measured", MonDataF.MEASURED_TAU: "measured_torque",
                        MonDataF.COMMANDED_Q: "commanded", MonDataF.COMMANDED_TAU: "commanded_torque",
                        MonDataF.EXTERNAL_TAU: "external_torque"}.get(f2)
                if name:
                    out[name] = _joint_values(v2)
                elif f2 == MonDataF.TIMESTAMP:
                    ts = dict((f3, v3) for f3, _, v3 in parse_fields(v2))
                    out["timestamp"] = (ts[TsF.SEC], ts[TsF.NANOSEC])
        elif fno == MonF.CONNECTION_INFO:
            for f2, _, v2 in parse_fields(val):
                name = {ConnF.SESSION_STATE: "session_state", ConnF.QUALITY: "quality",
                        ConnF.SEND_PERIOD: "send_period_ms", ConnF.RECEIVE_MULTIPLIER: "receive_multiplier"}.get(f2)
                if name:
                    out[name] = v2
        elif fno == MonF.IPO_DATA:
            for f2, _, v2 in parse_fields(val):
                if f2 == IpoF.JOINT_POSITION:
                    out["ipo"] = _joint_values(v2)
                elif f2 == IpoF.CLIENT_COMMAND_MODE:
                    out["client_command_mode"] = v2
                elif f2 == IpoF.OVERLAY_TYPE:
                    out["overlay_type"] = v2
                elif f2 == IpoF.TRACKING:
                    out["tracking_performance"] = struct.unpack("<d", v2)[0]
    return out


def encode_command(seq: int, reflected: int, joint_position: Sequence[float] | None,
                   message_id: int = COMMAND_MESSAGE_ID) -> bytes:
    """Encoder for the other direction, only to test ``decode_command``."""
    tree: list[Node] = [("m", CmdF.HEADER, [("v", HdrF.MESSAGE_ID, message_id), ("v", HdrF.SEQ, seq),
                                           ("v", HdrF.REFLECTED_SEQ, reflected)])]
    if joint_position is not None:
        tree.append(("m", CmdF.COMMAND_DATA, [("m", CmdDataF.JOINT_POSITION, joint_values_nodes(joint_position))]))
    return encode_tree(tree)


# --------------------------------------------------------------------------- controller peer

@dataclass
class Sent:
    t: float
    phase: int       # the controller's own (genuine) session state when this was sent
    kind: str        # "good", "bad", "mutated", ...


@dataclass
class Reply:
    t: float
    src: tuple
    cmd: Command | None
    error: str | None


def finite7(values: Sequence[float] | None) -> bool:
    return values is not None and len(values) == N_JOINTS and all(math.isfinite(v) for v in values)


class PeerCore:
    """Controller state and reply bookkeeping, transport-free (used by the socket
    ``Controller`` and by in-process runs against ``FriSession.step``)."""

    def __init__(self, *, q0: Sequence[float] = Q0, send_period_ms: int | None = 5, seq0: int = 100,
                 name: str = "genuine") -> None:
        self.name = name
        self.q0 = tuple(float(v) for v in q0)
        self.hold = list(self.q0)        # ipo position while commanding
        self.q_cmd = list(self.q0)       # last command received in COMMANDING_ACTIVE
        self.q_meas = list(self.q0)      # measured follows the command
        self.send_period_ms = send_period_ms
        self.seq = seq0
        self.phase = IDLE
        self.sent: dict[int, Sent] = {}
        self.replies: list[Reply] = []
        self.violations: list[str] = []  # undecodable / wrong id / non-finite / wrong joint count
        self.nonfinite = 0
        self.active_cmds: list[tuple[int, tuple[float, ...]]] = []  # (reflected seq, q) in COMMANDING_ACTIVE
        self.wait_echo_seen = False
        self.unknown_reflections = 0
        self.lock = threading.RLock()
        # None: monitorData.timestamp is the wall clock; a number: it advances by that
        # many seconds per sequence number (a synthetic controller clock)
        self.ts_period: float | None = None

    # -- building
    def next_seq(self) -> int:
        s = self.seq
        self.seq += 1
        return s

    def build(self, state: int, **over) -> Monitoring:
        commanding = state in COMMANDING
        mon = Monitoring(
            seq=self.seq, session_state=state,
            quality=FAIR if state == MONITORING_WAIT else EXCELLENT,
            send_period_ms=self.send_period_ms,
            measured=tuple(self.q_meas),
            commanded=tuple(self.q_cmd if state == COMMANDING_ACTIVE else self.q_meas),
            ipo=tuple(self.hold) if commanding else None,
        )
        if self.ts_period is not None:
            t = 1_700_000_000 + (over.get("seq", self.seq) * self.ts_period)
            mon.timestamp = (int(t), int((t % 1.0) * 1e9))
        return dataclasses.replace(mon, **over) if over else mon

    def record_sent(self, seq: int, kind: str) -> None:
        with self.lock:
            self.sent[seq] = Sent(time.monotonic(), self.phase, kind)

    # -- replies
    def on_reply(self, data: bytes, src: tuple = ("in-process", 0)) -> Reply:
        t = time.monotonic()
        try:
            cmd = decode_command(data)
        except PeerDecodeError as exc:
            rep = Reply(t, src, None, str(exc))
            with self.lock:
                self.replies.append(rep)
                self.violations.append(f"undecodable reply ({exc}): {bytes(data[:64]).hex()}")
            return rep
        rep = Reply(t, src, cmd, None)
        with self.lock:
            self.replies.append(rep)
            if cmd.message_id != COMMAND_MESSAGE_ID:
                self.violations.append(f"reply with messageIdentifier {cmd.message_id:#x}")
            info = self.sent.get(cmd.reflected)
            if info is None:
                self.unknown_reflections += 1
            jp = cmd.joint_position
            if jp is not None:
                if len(jp) != N_JOINTS:
                    self.violations.append(f"reply with {len(jp)} joint values")
                elif not all(math.isfinite(v) for v in jp):
                    self.nonfinite += 1
                    self.violations.append(f"reply with non-finite joint values {jp}")
                elif info is not None:
                    if info.phase == COMMANDING_ACTIVE:
                        self.active_cmds.append((cmd.reflected, jp))
                        self.q_cmd = list(jp)
                        self.q_meas = list(jp)
                    elif info.phase == COMMANDING_WAIT and info.kind == "good":
                        if max(abs(a - b) for a, b in zip(jp, self.hold)) <= 1e-9:
                            self.wait_echo_seen = True
        return rep

    # -- analysis
    def replied(self) -> set[int]:
        with self.lock:
            return {r.cmd.reflected for r in self.replies if r.cmd is not None}

    def reply_fraction(self, seqs: Iterable[int]) -> float:
        seqs = list(seqs)
        if not seqs:
            return 0.0
        got = self.replied()
        return sum(1 for s in seqs if s in got) / len(seqs)

    def commands_for(self, seqs: Iterable[int]) -> list[tuple[float, ...]]:
        wanted = set(seqs)
        with self.lock:
            return [r.cmd.joint_position for r in self.replies
                    if r.cmd is not None and r.cmd.reflected in wanted and r.cmd.joint_position is not None]

    def send_times(self) -> dict[int, float]:
        with self.lock:
            return {s: info.t for s, info in self.sent.items()}

    def max_deviation(self, ref: Sequence[float], seqs: Iterable[int] | None = None) -> float:
        """Largest |command - ref| over replies carrying a joint position (optionally
        only replies reflecting ``seqs``)."""
        with self.lock:
            cmds = [r.cmd.joint_position for r in self.replies if r.cmd is not None and r.cmd.joint_position]
            if seqs is not None:
                cmds = self.commands_for(seqs)
        worst = 0.0
        for q in cmds:
            if not finite7(q):
                return math.inf
            worst = max(worst, max(abs(a - b) for a, b in zip(q, ref)))
        return worst


def step_ratio(cmds: Sequence[tuple[int, Sequence[float]]], send_times: dict[int, float], *,
               window: int = 20, vmax: Sequence[float] = V_MAX) -> tuple[float, float]:
    """How fast the commanded positions move relative to the joint speed limits.

    Returns (windowed, per_step): *windowed* is max over windows of ``window``
    consecutive commands of max_j path_length_j / (vmax_j * elapsed), with elapsed the
    real time between sending the datagrams the first and last command answer (timer
    jitter averages out); *per_step* is the same for single steps (jitter-sensitive,
    for information). 1.0 = exactly at the speed limit."""
    pts = sorted((send_times[s], s, tuple(q)) for s, q in cmds if s in send_times and finite7(q))
    if len(pts) < 2:
        return 0.0, 0.0
    per_step = 0.0
    steps = []  # per-step |dq_j|
    for (t0, _, q0), (t1, _, q1) in zip(pts, pts[1:]):
        dq = [abs(b - a) for a, b in zip(q0, q1)]
        steps.append(dq)
        dt = t1 - t0
        if dt > 1e-6:
            per_step = max(per_step, max(d / (v * dt) for d, v in zip(dq, vmax)))
        elif any(d > 1e-12 for d in dq):
            per_step = math.inf
    w = min(window, len(steps))
    windowed = 0.0
    for k in range(0, len(steps) - w + 1):
        elapsed = pts[k + w][0] - pts[k][0]
        path = [sum(steps[i][j] for i in range(k, k + w)) for j in range(N_JOINTS)]
        if elapsed <= 1e-6:
            if any(p > 1e-12 for p in path):
                windowed = math.inf
            continue
        windowed = max(windowed, max(p / (v * elapsed) for p, v in zip(path, vmax)))
    return windowed, per_step


class Controller(PeerCore):
    """The peer on a UDP socket of its own on 127.0.0.1, sending every ``period`` s."""

    def __init__(self, target: tuple[str, int], *, period: float = 0.005, **kw) -> None:
        super().__init__(**kw)
        self.target = (str(target[0]), int(target[1]))
        self.period = period
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self._next: float | None = None
        self.thread_error: BaseException | None = None
        self.send_errors = 0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()

    # -- sending
    def send_bytes(self, data: bytes, seq: int | None = None, kind: str = "bad") -> None:
        if seq is not None:
            self.record_sent(seq, kind)
        try:
            self.sock.sendto(data, self.target)
        except OSError:
            self.send_errors += 1

    def send(self, mon: Monitoring, kind: str = "good") -> int:
        """Send one monitoring message; the controller's counter moves past its seq."""
        if mon.seq >= self.seq:
            self.seq = mon.seq + 1
        self.send_bytes(mon.encode(), mon.seq, kind)
        return mon.seq

    # -- receiving / pacing
    def drain(self) -> int:
        n = 0
        while True:
            try:
                data, src = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return n
            except OSError:  # e.g. ECONNREFUSED from an ICMP error
                continue
            self.on_reply(data, src)
            n += 1

    def pump(self, until: float) -> None:
        while True:
            left = until - time.monotonic()
            if left <= 0:
                self.drain()
                return
            r, _, _ = select.select([self.sock], [], [], left)
            if r:
                self.drain()

    def wait_tick(self) -> None:
        now = time.monotonic()
        if self._next is None or now > self._next + self.period:
            self._next = now  # (re)start the schedule rather than burst to catch up (as a controller)
        self._next += self.period
        self.pump(self._next)

    def settle(self, seconds: float = 0.05) -> None:
        self.pump(time.monotonic() + seconds)

    def cycle(self, state: int, *, after: Callable[[], None] | None = None, kind: str = "good", **over) -> int:
        """One controller period: send a datagram in ``state``, optionally call ``after``
        (e.g. a spoofer's send), collect replies until the next tick. Returns the seq."""
        if kind == "good":
            self.phase = state
        seq = self.send(self.build(state, **over), kind)
        if after is not None:
            after()
        self.wait_tick()
        return seq

    def run(self, n: int, state: int, **kw) -> list[int]:
        return [self.cycle(state, **kw) for _ in range(n)]

    def walk_to_active(self, *, n_wait: int = 5, n_ready: int = 10, max_commanding_wait: int = 200,
                       **over) -> bool:
        """MONITORING_WAIT, MONITORING_READY, then COMMANDING_WAIT (ipo = held position)
        until the client echoes ipo, then one COMMANDING_ACTIVE cycle. True on success."""
        self.run(n_wait, MONITORING_WAIT, **over)
        self.run(n_ready, MONITORING_READY, **over)
        self.wait_echo_seen = False
        for _ in range(max_commanding_wait):
            self.cycle(COMMANDING_WAIT, **over)
            if self.wait_echo_seen:
                break
        else:
            return False
        self.cycle(COMMANDING_ACTIVE, **over)
        return True

    @contextlib.contextmanager
    def running(self, state: int = COMMANDING_ACTIVE, **over) -> Iterator[list[int]]:
        """Cycle in a background thread until the block ends; yields the list of the
        seqs sent (filled while it runs)."""
        seqs: list[int] = []
        stop = threading.Event()

        def loop() -> None:
            try:
                while not stop.is_set():
                    seqs.append(self.cycle(state, **over))
            except BaseException as exc:  # pragma: no cover - reported by the caller
                self.thread_error = exc

        th = threading.Thread(target=loop, name=f"fri-peer-{self.name}", daemon=True)
        th.start()
        try:
            yield seqs
        finally:
            stop.set()
            th.join(5.0)
            if self.thread_error is not None:
                raise self.thread_error


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- mutation fuzzer

NAN_PAYLOADS = [struct.pack("<Q", v) for v in (0x7FF8000000000000, 0xFFF8000000000000, 0x7FF0000000000001,
                                               0x7FF4000000000000, 0xFFFFFFFFFFFFFFFF)]
EXTREME_DOUBLES = [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 2.2250738585072014e-308,
                   1.7976931348623157e308, -1.7976931348623157e308, 1e30, -1e30, 1e-300, 3.2, -3.2, 6.4, 100.0]
EXTREME_VARINTS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 15, 127, 128, 255, 256, 1000, 100000, 2**31 - 1, 2**31,
                   2**32 - 1, 2**32, 2**33, 2**63 - 1, 2**63, 2**64 - 1, -1, -2, -2**31, -2**63,
                   2**64, 2**70]  # the last two are over-long varints (malformed)


def _walk(nodes: list, out: list, depth: int = 0) -> None:
    for i, node in enumerate(nodes):
        out.append((nodes, i, depth))
        if node[0] == "m":
            _walk(node[2], out, depth + 1)


class Mutator:
    """Structure-aware and byte-level mutations of monitoring datagrams."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    # -- tree level
    def mutate_tree(self, tree: list) -> list:
        """Mutates ``tree`` in place (callers pass a freshly built one) and returns it."""
        rng = self.rng
        slots: list = []
        _walk(tree, slots)
        op = rng.randrange(9)
        parent, i, _ = rng.choice(slots)
        kind, fno, val = parent[i]
        if op == 0:  # extreme varint into a varint field
            vs = [(p, j) for p, j, _ in slots if p[j][0] == "v"]
            if vs:
                p, j = rng.choice(vs)
                p[j] = ("v", p[j][1], rng.choice(EXTREME_VARINTS))
        elif op == 1:  # extreme double into a double field
            ds = [(p, j) for p, j, _ in slots if p[j][0] == "d"]
            if ds:
                p, j = rng.choice(ds)
                if rng.random() < 0.3:
                    p[j] = ("x64", p[j][1], rng.choice(NAN_PAYLOADS))
                else:
                    p[j] = ("d", p[j][1], rng.choice(EXTREME_DOUBLES))
        elif op == 2:  # drop a field
            del parent[i]
        elif op == 3:  # duplicate a field (proto2: last one wins / sub-messages merge)
            parent.insert(i, copy.deepcopy(parent[i]))
        elif op == 4:  # change the number of values in some JointValues
            jvs = [p[j] for p, j, _ in slots if p[j][0] == "m" and p[j][2] and all(n[0] == "d" for n in p[j][2])]
            if jvs:
                target = rng.choice(jvs)
                k = rng.choice([0, 1, 6, 8, 14, 64]) if rng.random() < 0.95 else 1000
                vals = [n[2] for n in target[2]] or [0.0]
                target[2][:] = [("d", JV_VALUE, vals[m % len(vals)]) for m in range(k)]
        elif op == 5:  # wire-type confusion
            parent[i] = rng.choice([("v", fno, rng.choice(EXTREME_VARINTS)), ("d", fno, rng.choice(EXTREME_DOUBLES)),
                                    ("b", fno, bytes(rng.randrange(256) for _ in range(rng.randrange(12)))),
                                    ("x32", fno, bytes(4)), ("m", fno, [])])
        elif op == 6:  # renumber a field
            parent[i] = (kind, rng.choice([0, 1, 2, 3, 4, 5, 6, 7, 10, 11, 12, 15, 16, 99, 2**29 - 1]), val)
        elif op == 7:  # sub-message replaced by random bytes
            parent[i] = ("b", fno, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))))
        else:  # all joint values of one array to one extreme
            jvs = [p[j] for p, j, _ in slots if p[j][0] == "m" and p[j][2] and all(n[0] == "d" for n in p[j][2])]
            if jvs:
                target = rng.choice(jvs)
                x = rng.choice(EXTREME_DOUBLES)
                target[2][:] = [("d", JV_VALUE, x) for _ in target[2]]
        return tree

    # -- byte level
    def mutate_bytes(self, data: bytes) -> bytes:
        rng = self.rng
        b = bytearray(data)
        for _ in range(rng.choice([1, 1, 1, 2, 3])):
            op = rng.randrange(8)
            if not b:
                b = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 8)))
                continue
            if op == 0:  # bit flips
                for _ in range(rng.randint(1, 8)):
                    pos = rng.randrange(len(b))
                    b[pos] ^= 1 << rng.randrange(8)
            elif op == 1:  # insertion
                pos = rng.randrange(len(b) + 1)
                b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
            elif op == 2:  # deletion
                pos = rng.randrange(len(b))
                del b[pos:pos + rng.randint(1, 16)]
            elif op == 3:  # truncation
                del b[rng.randrange(len(b)):]
            elif op == 4:  # interesting byte
                b[rng.randrange(len(b))] = rng.choice([0x00, 0xFF, 0x80, 0x7F, 0x01, 0x0A, 0x12, 0x22, 0x2A])
            elif op == 5:  # duplicate a slice
                s = rng.randrange(len(b))
                e = min(len(b), s + rng.randint(1, 64))
                pos = rng.randrange(len(b) + 1)
                b[pos:pos] = b[s:e]
            elif op == 6:  # append garbage / a huge length prefix
                b += rng.choice([bytes(rng.randrange(256) for _ in range(rng.randint(1, 16))),
                                 b"\x2a\xff\xff\xff\xff\x0f", b"\x0a\x80\x80\x80\x80\x80\x80\x80\x80\x80\x01"])
            else:  # overwrite an 8-byte window with a NaN/inf pattern
                pos = rng.randrange(len(b))
                b[pos:pos + 8] = rng.choice(NAN_PAYLOADS + [struct.pack("<d", math.inf)])
        return bytes(b)

    def mutate(self, msg: "Monitoring | list") -> bytes:
        """One mutated datagram from a message (a ``Monitoring`` or a node tree)."""
        tree = msg.tree if isinstance(msg, Monitoring) else (lambda: msg)  # noqa: E731
        r = self.rng.random()
        if r < 0.45:
            return encode_tree(self.mutate_tree(tree()))
        if r < 0.85:
            return self.mutate_bytes(msg.encode() if isinstance(msg, Monitoring) else encode_tree(msg))
        return self.mutate_bytes(encode_tree(self.mutate_tree(tree())))
