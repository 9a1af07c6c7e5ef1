"""Table-driven description of KUKA's FRI ``FRIMessages`` protobuf (proto2) schema.

FRI 1.15 (also valid for 1.14 and 1.16) is restated from the public field tables in our own
words: message and field names, field numbers, wire types, labels, enum values. No KUKA code.
The codec (:mod:`.codec`) interprets these tables; a different FRI version is a different
:class:`Schema` (:data:`FRI_2_7` shows how the 2.x changes are expressed).

Units on the wire: joint values in rad and N·m, ``sendPeriod`` in ms, timestamps in Unix
seconds + nanoseconds, wrenches [Fx, Fy, Fz, τA, τB, τC] (N, N·m) in the motion frame.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

MONITOR_MESSAGE_ID = 0x245142
"""``header.messageIdentifier`` of every FRIMonitoringMessage (controller → client), 2380098."""
COMMAND_MESSAGE_ID = 0x34001
"""``header.messageIdentifier`` of every FRICommandMessage (client → controller), 213001."""
MAX_MESSAGE_SIZE = 1500
"""Largest datagram either side sends (bytes)."""

SCALAR_TYPES = ("uint32", "int32", "uint64", "enum", "double", "string", "bool")


class SessionState(enum.IntEnum):
    """``ConnectionInfo.sessionState``."""

    IDLE = 0
    MONITORING_WAIT = 1
    MONITORING_READY = 2
    COMMANDING_WAIT = 3
    COMMANDING_ACTIVE = 4


class ConnectionQuality(enum.IntEnum):
    """``ConnectionInfo.quality``."""

    POOR = 0
    FAIR = 1
    GOOD = 2
    EXCELLENT = 3


class SafetyState(enum.IntEnum):
    """``RobotInfo.safetyState``."""

    NORMAL_OPERATION = 0
    SAFETY_STOP_LEVEL_0 = 1
    SAFETY_STOP_LEVEL_1 = 2
    SAFETY_STOP_LEVEL_2 = 3


class OperationMode(enum.IntEnum):
    """``RobotInfo.operationMode``."""

    TEST_MODE_1 = 0
    TEST_MODE_2 = 1
    AUTOMATIC_MODE = 2


class DriveState(enum.IntEnum):
    """``RobotInfo.driveState`` (one per joint)."""

    OFF = 0
    TRANSITIONING = 1
    ACTIVE = 2


class ControlMode(enum.IntEnum):
    """``RobotInfo.controlMode``: the controller's servo mode."""

    POSITION_CONTROLMODE = 0
    CARTESIAN_IMPEDANCE_CONTROLMODE = 1
    JOINT_IMPEDANCE_CONTROLMODE = 2
    NO_CONTROLMODE = 3


class ClientCommandMode(enum.IntEnum):
    """``MessageIpoData.clientCommandMode``: what the overlay expects from the client."""

    NO_COMMAND_MODE = 0
    POSITION = 1
    WRENCH = 2
    TORQUE = 3


class OverlayType(enum.IntEnum):
    """``MessageIpoData.overlayType``."""

    NO_OVERLAY = 0
    JOINT = 1
    CARTESIAN = 2


class FriIOType(enum.IntEnum):
    BOOLEAN = 0
    DIGITAL = 1
    ANALOG = 2


class FriIODirection(enum.IntEnum):
    INPUT = 0
    OUTPUT = 1


@dataclass(frozen=True)
class Field:
    """One field: ``number`` (protobuf field number), ``name``, ``type`` (a scalar type of
    :data:`SCALAR_TYPES` or a message name), ``label`` (``required`` / ``optional`` /
    ``repeated``), ``packed`` (a repeated scalar the reference encoder writes packed; the
    decoder accepts both forms regardless), ``enum`` (enum name for ``type == "enum"``),
    ``max_count`` (the reference buffer size of a repeated field; 0 = unbounded)."""

    number: int
    name: str
    type: str
    label: str = "optional"
    packed: bool = False
    enum: str | None = None
    max_count: int = 0

    def __post_init__(self) -> None:
        if self.label not in ("required", "optional", "repeated"):
            raise ValueError(f"field {self.name}: bad label {self.label!r}")
        if not 1 <= self.number < 2 ** 29:
            raise ValueError(f"field {self.name}: bad number {self.number}")
        if self.packed and (self.label != "repeated" or self.type in ("string",) or not self.is_scalar):
            raise ValueError(f"field {self.name}: only repeated numeric scalars can be packed")

    @property
    def is_scalar(self) -> bool:
        return self.type in SCALAR_TYPES

    @property
    def wire_type(self) -> int:
        """Protobuf wire type of one element: 0 varint, 1 fixed64, 2 length-delimited."""
        if self.type == "double":
            return 1
        if self.type in ("string",) or not self.is_scalar:
            return 2
        return 0


@dataclass(frozen=True)
class Message:
    """A message: ``name`` and its fields in the order the reference encoder emits them."""

    name: str
    fields: tuple[Field, ...]

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")


@dataclass(frozen=True)
class Schema:
    """One FRI protocol version: its messages, enums and message identifiers."""

    version: str
    messages: dict[str, Message]
    enums: dict[str, type[enum.IntEnum]] = field(default_factory=dict)
    monitor_id: int = MONITOR_MESSAGE_ID
    command_id: int = COMMAND_MESSAGE_ID
    max_size: int = MAX_MESSAGE_SIZE

    def __post_init__(self) -> None:
        for m in self.messages.values():
            for f in m.fields:
                if not f.is_scalar and f.type not in self.messages:
                    raise ValueError(f"{m.name}.{f.name}: unknown message type {f.type!r}")
                if f.type == "enum" and f.enum not in self.enums:
                    raise ValueError(f"{m.name}.{f.name}: unknown enum {f.enum!r}")

    def message(self, name: str) -> Message:
        return self.messages[name]


def _m(name: str, *fields: Field) -> Message:
    return Message(name, tuple(fields))


R, O, P = "required", "optional", "repeated"

_ENUMS: dict[str, type[enum.IntEnum]] = {
    "FRISessionState": SessionState, "FRIConnectionQuality": ConnectionQuality, "SafetyState": SafetyState,
    "OperationMode": OperationMode, "DriveState": DriveState, "ControlMode": ControlMode,
    "ClientCommandMode": ClientCommandMode, "OverlayType": OverlayType, "FriIOType": FriIOType,
    "FriIODirection": FriIODirection,
}

_MESSAGES_1_15 = [
    _m("JointValues", Field(1, "value", "double", P, max_count=7)),  # written unpacked (callback encoder)
    _m("TimeStamp", Field(1, "sec", "uint32", R), Field(2, "nanosec", "uint32", R)),
    _m("CartesianVector", Field(1, "element", "double", P, packed=True, max_count=6)),
    _m("Checksum", Field(1, "crc32", "int32", O)),
    _m("Transformation", Field(1, "name", "string", R), Field(2, "matrix", "double", P, packed=True, max_count=12),
       Field(3, "timestamp", "TimeStamp", O)),
    _m("FriIOValue", Field(1, "name", "string", R), Field(2, "type", "enum", R, enum="FriIOType"),
       Field(3, "direction", "enum", R, enum="FriIODirection"), Field(4, "digitalValue", "uint64", O),
       Field(5, "analogValue", "double", O)),
    _m("MessageHeader", Field(1, "messageIdentifier", "uint32", R), Field(2, "sequenceCounter", "uint32", R),
       Field(3, "reflectedSequenceCounter", "uint32", R)),
    _m("ConnectionInfo", Field(1, "sessionState", "enum", R, enum="FRISessionState"),
       Field(2, "quality", "enum", R, enum="FRIConnectionQuality"), Field(3, "sendPeriod", "uint32", O),
       Field(4, "receiveMultiplier", "uint32", O)),
    _m("RobotInfo", Field(1, "numberOfJoints", "int32", O), Field(2, "safetyState", "enum", O, enum="SafetyState"),
       Field(5, "driveState", "enum", P, enum="DriveState", max_count=12),
       Field(6, "operationMode", "enum", O, enum="OperationMode"),
       Field(7, "controlMode", "enum", O, enum="ControlMode")),
    _m("MessageMonitorData", Field(1, "measuredJointPosition", "JointValues", O),
       Field(2, "measuredTorque", "JointValues", O), Field(3, "commandedJointPosition", "JointValues", O),
       Field(4, "commandedTorque", "JointValues", O), Field(5, "externalTorque", "JointValues", O),
       Field(8, "readIORequest", "FriIOValue", P, max_count=10), Field(15, "timestamp", "TimeStamp", O)),
    _m("MessageIpoData", Field(1, "jointPosition", "JointValues", O),
       Field(10, "clientCommandMode", "enum", O, enum="ClientCommandMode"),
       Field(11, "overlayType", "enum", O, enum="OverlayType"), Field(12, "trackingPerformance", "double", O)),
    _m("MessageCommandData", Field(1, "jointPosition", "JointValues", O),
       Field(2, "cartesianWrenchFeedForward", "CartesianVector", O), Field(3, "jointTorque", "JointValues", O),
       Field(4, "commandedTransformations", "Transformation", P, max_count=5),
       Field(5, "writeIORequest", "FriIOValue", P, max_count=10)),
    _m("MessageEndOf", Field(1, "messageLength", "int32", O), Field(2, "messageChecksum", "Checksum", O)),
    _m("FRIMonitoringMessage", Field(1, "header", "MessageHeader", R), Field(2, "robotInfo", "RobotInfo", O),
       Field(3, "monitorData", "MessageMonitorData", O), Field(4, "connectionInfo", "ConnectionInfo", O),
       Field(5, "ipoData", "MessageIpoData", O), Field(6, "requestedTransformations", "Transformation", P, max_count=5),
       Field(15, "endOfMessageData", "MessageEndOf", O)),
    _m("FRICommandMessage", Field(1, "header", "MessageHeader", R), Field(2, "commandData", "MessageCommandData", O),
       Field(15, "endOfMessageData", "MessageEndOf", O)),
]

FRI_1_15 = Schema("1.15", {m.name: m for m in _MESSAGES_1_15}, dict(_ENUMS))
"""FRI 1.15 (Sunrise.OS 1.x; 1.14 and 1.16 share the wire format)."""


def _fri_2_7() -> Schema:
    """FRI 2.7 as a diff of 1.15 (from the published header diff): Cartesian pose messages,
    redundancy information, no commandedJointPosition and no end-of-message block. Provided
    to show the tables carry 2.x; it has not been checked against a 2.x controller."""
    msgs = dict(FRI_1_15.messages)
    enums = dict(FRI_1_15.enums)
    # functional enums bound to their own names, so that mypy reads them as enum classes
    ClientCommandMode2 = enum.IntEnum("ClientCommandMode2", {"NO_COMMAND_MODE": 0, "JOINT_POSITION": 1,
                                                              "WRENCH": 2, "TORQUE": 3, "CARTESIAN_POSE": 4})
    RedundancyStrategy = enum.IntEnum("RedundancyStrategy", {"E1": 0, "NONE": 4})
    enums["ClientCommandMode"] = ClientCommandMode2
    enums["RedundancyStrategy"] = RedundancyStrategy
    msgs["RedundancyInformation"] = _m("RedundancyInformation",
                                       Field(1, "strategy", "enum", R, enum="RedundancyStrategy"),
                                       Field(2, "value", "double", R))
    msgs["QuaternionTransformation"] = _m("QuaternionTransformation", Field(1, "name", "string", R),
                                          Field(2, "element", "double", P, packed=True, max_count=7),
                                          Field(3, "timestamp", "TimeStamp", O))
    md = [f for f in msgs["MessageMonitorData"].fields if f.number != 3]
    md.insert(4, Field(6, "externalForce", "CartesianVector", O))
    md += [Field(9, "measuredCartesianPose", "QuaternionTransformation", O),
           Field(10, "measuredRedundancyInformation", "RedundancyInformation", O)]
    md.sort(key=lambda f: f.number)
    msgs["MessageMonitorData"] = _m("MessageMonitorData", *md)
    ipo = list(msgs["MessageIpoData"].fields)
    ipo[1:1] = [Field(2, "cartesianPose", "QuaternionTransformation", O),
                Field(3, "redundancyInformation", "RedundancyInformation", O)]
    msgs["MessageIpoData"] = _m("MessageIpoData", *ipo)
    cd = [replace(f, type="QuaternionTransformation") if f.name == "commandedTransformations" else f
          for f in msgs["MessageCommandData"].fields]
    cd += [Field(6, "cartesianPose", "QuaternionTransformation", O),
           Field(7, "redundancyInformation", "RedundancyInformation", O)]
    msgs["MessageCommandData"] = _m("MessageCommandData", *cd)
    mon = [replace(f, type="QuaternionTransformation") if f.name == "requestedTransformations" else f
           for f in msgs["FRIMonitoringMessage"].fields if f.number != 15]
    msgs["FRIMonitoringMessage"] = _m("FRIMonitoringMessage", *mon)
    msgs["FRICommandMessage"] = _m("FRICommandMessage",
                                   *[f for f in msgs["FRICommandMessage"].fields if f.number != 15])
    for k in ("MessageEndOf", "Checksum", "Transformation"):
        msgs.pop(k)
    return Schema("2.7", msgs, enums)


FRI_2_7 = _fri_2_7()
"""FRI 2.7 (Sunrise.OS 2.x), derived from the 1.15 tables; untested against hardware."""

SCHEMAS: dict[str, Schema] = {"1.15": FRI_1_15, "1.14": FRI_1_15, "1.16": FRI_1_15, "2.7": FRI_2_7}
"""Known protocol versions by name."""
