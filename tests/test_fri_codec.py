"""FRI 1.15 codec: reference bytes of KUKA's SDK encoder (from the research notes, §3.6),
round trips, packed/unpacked repeated fields, unknown fields, errors, and speed (generous
bounds here; the strict figures are in benchmarks/bench_fri.py)."""

from __future__ import annotations

import struct
import time

import pytest

from cell.plugins.hardware.iiwa import codec
from cell.plugins.hardware.iiwa.codec import Codec, DecodeError, EncodeError, PositionCommandEncoder
from cell.plugins.hardware.iiwa.fri_schema import COMMAND_MESSAGE_ID, FRI_2_7, MONITOR_MESSAGE_ID

Q = [0.1, -0.5, 0.25, -1.2, 0.0, 1.6, -3.0]
HEADER_5_300 = bytes.fromhex("0a090881800d100518ac02")  # ID 0x34001, seq 5, reflected 300


def _unpacked(values):
    return b"".join(b"\x09" + struct.pack("<d", v) for v in values)


def _cmd(q=Q, seq=5, refl=300, **data):
    cd = {"jointPosition": {"value": list(q)}} if q is not None else {}
    cd.update(data)
    return {"header": {"messageIdentifier": COMMAND_MESSAGE_ID, "sequenceCounter": seq,
                       "reflectedSequenceCounter": refl}, "commandData": cd}


def monitoring_467() -> dict:
    """The reference monitoring message's content: header (seq 300), robotInfo, five JointValues
    and a timestamp in monitorData, connectionInfo (COMMANDING_ACTIVE, EXCELLENT, 5 ms, ×1),
    ipoData (jointPosition, POSITION, JOINT, trackingPerformance)."""
    jv = lambda k: {"value": [0.01 * (i + k) for i in range(7)]}  # noqa: E731
    return {"header": {"messageIdentifier": MONITOR_MESSAGE_ID, "sequenceCounter": 300, "reflectedSequenceCounter": 4},
            "robotInfo": {"numberOfJoints": 7, "safetyState": 0, "driveState": [2] * 7, "operationMode": 0,
                          "controlMode": 0},
            "monitorData": {"measuredJointPosition": jv(0), "measuredTorque": jv(1), "commandedJointPosition": jv(2),
                            "commandedTorque": jv(3), "externalTorque": jv(4),
                            "timestamp": {"sec": 1700000000, "nanosec": 123456789}},
            "connectionInfo": {"sessionState": 4, "quality": 3, "sendPeriod": 5, "receiveMultiplier": 1},
            "ipoData": {"jointPosition": jv(5), "clientCommandMode": 1, "overlayType": 1, "trackingPerformance": 0.99}}


def test_position_command_reference_bytes():
    expected = HEADER_5_300 + bytes.fromhex("12410a3f") + _unpacked(Q)
    assert len(expected) == 78
    assert codec.encode_command(_cmd()) == expected
    assert PositionCommandEncoder().encode(5, 300, Q) == expected
    assert codec.decode_command(expected) == _cmd()


def test_header_only_reply_reference_bytes():
    hdr = {"header": {"messageIdentifier": COMMAND_MESSAGE_ID, "sequenceCounter": 5, "reflectedSequenceCounter": 300}}
    assert codec.encode_command(hdr).hex() == "0a090881800d100518ac02"
    assert PositionCommandEncoder().header_only(5, 300) == HEADER_5_300


def test_wrench_command_reference_layout():
    w = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    b = codec.encode_command(_cmd(q=None, cartesianWrenchFeedForward={"element": w}))
    assert b == HEADER_5_300 + bytes.fromhex("123412320a30") + struct.pack("<6d", *w)
    both = codec.encode_command(_cmd(cartesianWrenchFeedForward={"element": w}))
    assert PositionCommandEncoder().encode(5, 300, Q, wrench=w) == both


def test_torque_command_fast_path_matches_generic():
    tau = [0.5] * 7
    assert PositionCommandEncoder().encode(7, 9, Q, torque=tau) == codec.encode_command(
        _cmd(seq=7, refl=9, jointTorque={"value": tau}))


@pytest.mark.parametrize("seq,refl", [(0, 0), (127, 128), (300, 5), (2 ** 32 - 1, 2 ** 31), (16384, 2097152)])
def test_fast_encoder_matches_generic_for_all_counter_sizes(seq, refl):
    assert PositionCommandEncoder().encode(seq, refl, Q) == codec.encode_command(_cmd(seq=seq, refl=refl))


def test_monitoring_message_reference_layout():
    b = codec.encode_monitoring(monitoring_467())
    assert len(b) == 467
    h = b.hex()
    assert "22080804100318052001" in h                       # connectionInfo
    assert "7a0b" in h                                       # monitorData.timestamp
    i = h.index("2a4e")                                      # ipoData, 78 bytes
    ipo = bytes.fromhex(h[i + 4:i + 4 + 78 * 2])
    assert ipo[:2] == b"\x0a\x3f" and ipo[65:69] == bytes.fromhex("50015801") and ipo[69] == 0x61
    assert b.count(b"\x28\x02") >= 7                         # driveState unpacked
    assert codec.decode_monitoring(b) == monitoring_467()


def test_decoder_accepts_packed_joint_values_and_driveState():
    packed_jv = b"\x0a\x38" + struct.pack("<7d", *Q)
    b = HEADER_5_300 + b"\x12" + bytes([2 + len(packed_jv)]) + b"\x0a" + bytes([len(packed_jv)]) + packed_jv
    assert codec.decode_command(b)["commandData"]["jointPosition"]["value"] == Q
    c = Codec()
    ri = c.decode("RobotInfo", b"\x08\x07\x2a\x03\x02\x02\x01")
    assert ri == {"numberOfJoints": 7, "driveState": [2, 2, 1]}
    # mixed: packed then unpacked elements append
    assert c.decode("JointValues", b"\x0a\x08" + struct.pack("<d", 1.5) + b"\x09" + struct.pack("<d", 2.5)) == \
        {"value": [1.5, 2.5]}


def test_decoder_skips_unknown_fields_of_every_wire_type():
    unknown = (b"\xf8\x01\x96\x01"                        # field 31 varint
               + b"\xf9\x01" + struct.pack("<d", 9.0)      # field 31 fixed64
               + b"\xfa\x01\x03abc"                        # field 31 length-delimited
               + b"\xfd\x01\x01\x02\x03\x04")              # field 31 fixed32
    b = codec.encode_command(_cmd())
    assert codec.decode_command(unknown + b + unknown) == _cmd()
    m = codec.encode_monitoring(monitoring_467())
    assert codec.decode_monitoring(m + unknown) == monitoring_467()


def test_errors():
    b = codec.encode_monitoring(monitoring_467())
    for n in (1, 5, 40, 200, 466):
        with pytest.raises(DecodeError):
            codec.decode_monitoring(b[:n])
    with pytest.raises(DecodeError):  # required header fields missing
        codec.decode_command(b"\x0a\x02\x08\x01")
    with pytest.raises(DecodeError):  # wrong wire type for a known field
        codec.decode_command(b"\x0d\x00\x00\x00\x00")
    with pytest.raises(EncodeError):
        codec.encode_command(_cmd(q=[0.0] * 8))
    with pytest.raises(EncodeError):
        codec.encode_command({"header": {"messageIdentifier": -1}})


def test_int32_negative_round_trip():
    c = Codec()
    b = c.encode("RobotInfo", {"numberOfJoints": -3})
    assert len(b) == 11 and c.decode("RobotInfo", b) == {"numberOfJoints": -3}


def test_fri_2_7_table_drops_commanded_position():
    c = Codec(FRI_2_7)
    md = {"measuredJointPosition": {"value": Q}, "externalForce": {"element": [1.0] * 6},
          "measuredCartesianPose": {"name": "flange", "element": [0.0] * 7}}
    assert c.decode("MessageMonitorData", c.encode("MessageMonitorData", md)) == md
    # a 1.15 commandedJointPosition (field 3) is an unknown field for 2.7 and is skipped
    old = Codec().encode("MessageMonitorData", {"commandedJointPosition": {"value": Q}})
    assert c.decode("MessageMonitorData", old) == {}


def _median_us(fn, n=2000, reps=7):
    best = []
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best.append((time.perf_counter() - t) / n * 1e6)
    best.sort()
    return best[len(best) // 2]


def test_speed_generous_bounds():
    m = codec.encode_monitoring(monitoring_467())
    enc = PositionCommandEncoder()
    dec_us = _median_us(lambda: codec.decode_monitoring(m))
    enc_us = _median_us(lambda: enc.encode(5, 300, Q))
    assert dec_us < 200 and enc_us < 50, (dec_us, enc_us)  # targets 20 / 5 µs: see bench_fri.py
