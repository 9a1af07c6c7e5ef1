"""Blind, controller-side adversarial tests of the FRI 1.15 client (``cell iiwa``).

The peer in ``tests/fri_peer.py`` plays the KUKA controller with its own protobuf
encoder/decoder (field numbers from KUKA's FRI Client SDK 1.15, see its docstring) and
speed limits from the LBR iiwa 14 R820 datasheet; nothing here looks at the client's
own codec or tables. All traffic is UDP on 127.0.0.1; the genuine peer sends every 5 ms.

Figures over the whole module (fatal loop exits, replies to a foreign endpoint,
non-finite commanded values, the largest commanded speed relative to the limits) are
printed at the end and written as JSON to $FRI_ADVERSARIAL_REPORT when that is set.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fri_peer as fp  # noqa: E402
from fri_peer import (  # noqa: E402
    COMMANDING_ACTIVE as ACTIVE,
    COMMANDING_WAIT as WAIT,
    MONITORING_READY as READY,
    MONITORING_WAIT as MWAIT,
    Controller,
    Mutator,
    PeerCore,
    Q0,
    V_MAX,
    step_ratio,
)

RATIO_TOL = 1.10          # windowed speed tolerance (timer jitter)
HOLD_TOL = 1e-6           # rad: "unchanged" command while holding
REPORT: dict = {
    "fatal_loop_exits": 0,
    "foreign_replies": 0,
    "nonfinite_commands": 0,
    "max_step_ratio": 0.0,           # windowed: path length / (v_max * elapsed), over 20 cycles
    "max_step_ratio_per_step": 0.0,  # single cycle, jitter-sensitive, for information
    "fuzz_in_process": {},
    "cases": {},
}


# --------------------------------------------------------------------------- API access

def api():
    """The client API under test, imported lazily so the peer's own tests run even
    while the client does not import."""
    from cell.core.robot.limits import iiwa14_limits
    from cell.core.safety.guard import SafetyGuard
    from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig, JointStreamer
    from cell.plugins.hardware.iiwa.session import FriSession
    return dict(iiwa14_limits=iiwa14_limits, SafetyGuard=SafetyGuard, FriClient=FriClient,
                FriClientConfig=FriClientConfig, JointStreamer=JointStreamer, FriSession=FriSession)


def new_session():
    a = api()
    return a["FriSession"](a["JointStreamer"](a["SafetyGuard"](a["iiwa14_limits"]())))


def status(client) -> dict:
    st = client.status()
    assert isinstance(st, dict), f"status() returned {type(st)}"
    return st


def check_alive(client, where: str) -> dict:
    st = status(client)
    if st.get("loop_alive") is not True:
        REPORT["fatal_loop_exits"] += 1
    assert st.get("loop_alive") is True, f"{where}: FRI loop not alive: {st}"
    return st


def note(case: str, **figures) -> None:
    REPORT["cases"].setdefault(case, {}).update(figures)


# --------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module", autouse=True)
def _module_report(request):
    yield
    line = (f"FRI adversarial summary: fatal loop exits {REPORT['fatal_loop_exits']}, replies to a foreign "
            f"endpoint {REPORT['foreign_replies']}, non-finite values commanded {REPORT['nonfinite_commands']}, "
            f"largest commanded step/(v_max*dt) {REPORT['max_step_ratio']:.3f} (windowed; per single step "
            f"{REPORT['max_step_ratio_per_step']:.3f})")
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled() if capman is not None else contextlib.nullcontext():
        print("\n" + line, flush=True)
    path = os.environ.get("FRI_ADVERSARIAL_REPORT")
    if path:
        Path(path).write_text(json.dumps(REPORT, indent=2, default=str) + "\n")


def _stop_bounded(client, seconds: float = 10.0) -> None:
    def stop():
        with contextlib.suppress(Exception):
            client.stop()

    th = threading.Thread(target=stop, daemon=True)
    th.start()
    th.join(seconds)


@pytest.fixture
def make_client():
    made = []

    def make(**over):
        a = api()
        kw = dict(controller_host="127.0.0.1", controller_port=None, bind_host="127.0.0.1", port=0,
                  receive_timeout=1.0, connect_timeout=5.0)
        kw.update(over)
        client = a["FriClient"](a["FriClientConfig"](**kw), a["SafetyGuard"](a["iiwa14_limits"]()))
        made.append(client)
        started = client.start()
        return started if started is not None else client

    yield make
    for client in made:
        _stop_bounded(client)


@pytest.fixture
def peers(request):
    made: list[Controller] = []

    def make(target=None, **kw) -> Controller:
        p = Controller(target or ("127.0.0.1", 9), **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        with contextlib.suppress(Exception):
            p.settle(0.02)
        p.close()
        REPORT["nonfinite_commands"] += p.nonfinite
        if p.name.startswith("spoofer"):
            REPORT["foreign_replies"] += len(p.replies)
        else:
            win, raw = step_ratio(p.active_cmds, p.send_times())
            REPORT["max_step_ratio"] = max(REPORT["max_step_ratio"], win)
            REPORT["max_step_ratio_per_step"] = max(REPORT["max_step_ratio_per_step"], raw)
            note(request.node.name, step_ratio=round(win, 4), step_ratio_per_step=round(raw, 4))


def genuine_and_spoofer(client, peers):
    g = peers(client.address, name="genuine")
    s = peers(client.address, name="spoofer", seq0=10**6)
    return g, s


def assert_clean(peer: PeerCore, where: str) -> None:
    assert peer.nonfinite == 0, f"{where}: {peer.nonfinite} replies with non-finite joint values"
    assert not peer.violations, f"{where}: bad replies: {peer.violations[:5]}"


def assert_speed(peer: PeerCore, where: str) -> float:
    win, raw = step_ratio(peer.active_cmds, peer.send_times())
    assert win <= RATIO_TOL, (f"{where}: commanded path over 20 cycles reaches {win:.3f} x v_max "
                              f"(single-step peak {raw:.3f})")
    return win


# --------------------------------------------------------------------------- 0. the peer itself

def _google_classes():
    """FRI 1.15 messages rebuilt with google.protobuf (enums as int32: same varint
    wire format), to check the peer's hand-written codec against a real implementation."""
    descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf import descriptor_pool, message_factory

    F = descriptor_pb2.FieldDescriptorProto
    OPT, REQ, REP = F.LABEL_OPTIONAL, F.LABEL_REQUIRED, F.LABEL_REPEATED
    U32, I32, DBL, MSG = F.TYPE_UINT32, F.TYPE_INT32, F.TYPE_DOUBLE, F.TYPE_MESSAGE
    fdp = descriptor_pb2.FileDescriptorProto(name="fri_peer_check.proto", package="fripeercheck", syntax="proto2")

    def message(name, fields):
        m = fdp.message_type.add(name=name)
        for fname, number, label, ftype, tname in fields:
            f = m.field.add(name=fname, number=number, label=label, type=ftype)
            if tname:
                f.type_name = f".fripeercheck.{tname}"

    message("MessageHeader", [("messageIdentifier", 1, REQ, U32, None), ("sequenceCounter", 2, REQ, U32, None),
                              ("reflectedSequenceCounter", 3, REQ, U32, None)])
    message("JointValues", [("value", 1, REP, DBL, None)])
    message("TimeStamp", [("sec", 1, REQ, U32, None), ("nanosec", 2, REQ, U32, None)])
    message("RobotInfo", [("numberOfJoints", 1, OPT, I32, None), ("safetyState", 2, OPT, I32, None),
                          ("driveState", 5, REP, I32, None), ("operationMode", 6, OPT, I32, None),
                          ("controlMode", 7, OPT, I32, None)])
    message("MessageMonitorData", [("measuredJointPosition", 1, OPT, MSG, "JointValues"),
                                   ("measuredTorque", 2, OPT, MSG, "JointValues"),
                                   ("commandedJointPosition", 3, OPT, MSG, "JointValues"),
                                   ("commandedTorque", 4, OPT, MSG, "JointValues"),
                                   ("externalTorque", 5, OPT, MSG, "JointValues"),
                                   ("timestamp", 15, OPT, MSG, "TimeStamp")])
    message("ConnectionInfo", [("sessionState", 1, REQ, I32, None), ("quality", 2, REQ, I32, None),
                               ("sendPeriod", 3, OPT, U32, None), ("receiveMultiplier", 4, OPT, U32, None)])
    message("MessageIpoData", [("jointPosition", 1, OPT, MSG, "JointValues"), ("clientCommandMode", 10, OPT, I32, None),
                               ("overlayType", 11, OPT, I32, None), ("trackingPerformance", 12, OPT, DBL, None)])
    message("FRIMonitoringMessage", [("header", 1, REQ, MSG, "MessageHeader"), ("robotInfo", 2, OPT, MSG, "RobotInfo"),
                                     ("monitorData", 3, OPT, MSG, "MessageMonitorData"),
                                     ("connectionInfo", 4, OPT, MSG, "ConnectionInfo"),
                                     ("ipoData", 5, OPT, MSG, "MessageIpoData")])
    message("MessageCommandData", [("jointPosition", 1, OPT, MSG, "JointValues"),
                                   ("jointTorque", 3, OPT, MSG, "JointValues")])
    message("FRICommandMessage", [("header", 1, REQ, MSG, "MessageHeader"),
                                  ("commandData", 2, OPT, MSG, "MessageCommandData")])
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    get = getattr(message_factory, "GetMessageClass", None)
    if get is None:  # pragma: no cover - old protobuf
        factory = message_factory.MessageFactory(pool)
        get = factory.GetPrototype
    return (get(pool.FindMessageTypeByName("fripeercheck.FRIMonitoringMessage")),
            get(pool.FindMessageTypeByName("fripeercheck.FRICommandMessage")))


def test_peer_codec_matches_protobuf():
    """The peer's encoder/decoder against google.protobuf built from the FRI 1.15 field
    numbers: byte-identical monitoring datagrams, and command messages decoded alike."""
    Mon, Cmd = _google_classes()
    q = (0.1, -0.2, 0.3, -1.4, 0.5, 1.6, -0.7)
    ipo = (0.11, -0.21, 0.31, -1.41, 0.51, 1.61, -0.71)
    m = fp.Monitoring(seq=4242, session_state=ACTIVE, quality=fp.GOOD, send_period_ms=5, receive_multiplier=1,
                      measured=q, commanded=ipo, ipo=ipo, safety_state=fp.SAFETY_STOP_LEVEL_1,
                      timestamp=(1700000000, 123456789), reflected_seq=7)
    data = m.encode()
    # own decoder
    d = fp.decode_monitoring(data)
    assert (d["message_id"], d["seq"], d["reflected_seq"]) == (fp.MONITOR_MESSAGE_ID, 4242, 7)
    assert (d["session_state"], d["quality"], d["send_period_ms"], d["receive_multiplier"]) == (4, 2, 5, 1)
    assert d["measured"] == list(q) and d["commanded"] == list(ipo) and d["ipo"] == list(ipo)
    assert d["safety_state"] == 2 and d["drive_state"] == [2] * 7 and d["timestamp"] == (1700000000, 123456789)
    # google.protobuf
    g = Mon()
    g.ParseFromString(data)
    assert g.header.messageIdentifier == 0x245142 and g.header.sequenceCounter == 4242
    assert g.header.reflectedSequenceCounter == 7
    assert g.connectionInfo.sessionState == 4 and g.connectionInfo.quality == 2
    assert g.connectionInfo.sendPeriod == 5 and g.connectionInfo.receiveMultiplier == 1
    assert list(g.monitorData.measuredJointPosition.value) == list(q)
    assert list(g.monitorData.commandedJointPosition.value) == list(ipo)
    assert list(g.ipoData.jointPosition.value) == list(ipo)
    assert g.ipoData.clientCommandMode == 1 and g.ipoData.overlayType == 1
    assert g.robotInfo.numberOfJoints == 7 and g.robotInfo.safetyState == 2
    assert list(g.robotInfo.driveState) == [2] * 7
    assert g.monitorData.timestamp.sec == 1700000000 and g.monitorData.timestamp.nanosec == 123456789
    assert g.SerializeToString() == data, "peer encoding differs from google.protobuf's"
    # the fast encoder and the tree encoder (used by the fuzzer) agree
    for kw in (dict(), dict(packed=True), dict(ipo=None, include_ipo_data=False), dict(send_period_ms=None),
               dict(session_state=-1, quality=2**40, measured=(nan,) * 8, drive_state=None)):
        mm = fp.Monitoring(**{**dict(seq=3, timestamp=(1, 2), ipo=ipo), **kw})
        assert mm.encode() == fp.encode_tree(mm.tree()), kw
    # packed doubles and out-of-range enums still parse as protobuf
    packed = fp.Monitoring(seq=1, session_state=7, quality=9, safety_state=5, ipo=ipo, packed=True).encode()
    g2 = Mon()
    g2.ParseFromString(packed)
    assert list(g2.ipoData.jointPosition.value) == list(ipo) and g2.connectionInfo.sessionState == 7
    # command messages: google -> peer decoder
    c = Cmd()
    c.header.messageIdentifier, c.header.sequenceCounter, c.header.reflectedSequenceCounter = 0x34001, 9, 4242
    c.commandData.jointPosition.value.extend(q)
    dc = fp.decode_command(c.SerializeToString())
    assert (dc.message_id, dc.seq, dc.reflected, dc.joint_position) == (0x34001, 9, 4242, q)
    assert fp.decode_command(fp.encode_command(9, 4242, q)) == dc
    hdr_only = Cmd()
    hdr_only.header.messageIdentifier, hdr_only.header.sequenceCounter = 0x34001, 1
    hdr_only.header.reflectedSequenceCounter = 2
    dh = fp.decode_command(hdr_only.SerializeToString())
    assert dh.joint_position is None and not dh.has_command_data
    with pytest.raises(fp.PeerDecodeError):
        fp.decode_command(b"\x0a\x05\x08\x81\x80\x0d")  # truncated header
    with pytest.raises(fp.PeerDecodeError):
        fp.decode_command(b"\x12\x00")  # no header
    # the windowed speed metric: exactly at the limit -> 1.0; twice -> 2.0
    t = {s: s * 0.005 for s in range(100)}
    at_limit = [(s, (Q0[0] + V_MAX[0] * 0.005 * s,) + Q0[1:]) for s in range(100)]
    assert step_ratio(at_limit, t)[0] == pytest.approx(1.0)
    twice = [(s, (Q0[0] + 2 * V_MAX[0] * 0.005 * s,) + Q0[1:]) for s in range(100)]
    assert step_ratio(twice, t)[0] == pytest.approx(2.0)


# --------------------------------------------------------------------------- 1. one endpoint

def test_endpoint_learnt_then_pinned(make_client, peers):
    """The first valid sender is pinned; a second socket on the same IP (other port)
    is dropped, counted in foreign_datagrams and never answered."""
    client = make_client()
    g, s = genuine_and_spoofer(client, peers)
    warm = g.run(10, READY)
    g.settle(0.05)
    assert g.reply_fraction(warm) >= 0.8, f"client hardly answers a MONITORING_READY peer: {status(client)}"
    seqs = []
    for _ in range(80):
        # the spoofer races ahead with the sequence number the genuine peer uses next
        seqs.append(g.cycle(READY, after=lambda: s.send(s.build(READY, seq=g.seq))))
    g.settle(0.1)
    s.settle(0.1)
    st = check_alive(client, "after spoofing")
    note("endpoint_learnt", spoofer_replies=len(s.replies), genuine_reply_fraction=g.reply_fraction(seqs),
         foreign_datagrams=st.get("foreign_datagrams"))
    assert len(s.replies) == 0, f"the spoofer socket got {len(s.replies)} replies"
    assert g.reply_fraction(seqs) >= 0.9, f"genuine peer answered for only {g.reply_fraction(seqs):.0%} of cycles"
    assert list(st["controller"]) == ["127.0.0.1", g.port], f"pinned endpoint {st['controller']}, genuine {g.port}"
    assert st["foreign_datagrams"] >= 76, f"foreign_datagrams {st['foreign_datagrams']} for 80 spoofed"
    assert_clean(g, "genuine")


def test_endpoint_fixed_by_controller_port(make_client, peers):
    """With controller_port set, a spoofer that talks first is still never answered."""
    g = peers(name="genuine")
    s = peers(name="spoofer", seq0=10**6)
    client = make_client(controller_port=g.port)
    g.target = s.target = tuple(client.address)
    early = s.run(20, READY)
    both = []
    for _ in range(60):
        both.append(g.cycle(READY, after=lambda: s.send(s.build(READY, seq=g.seq))))
    g.settle(0.1)
    s.settle(0.1)
    st = check_alive(client, "fixed port")
    assert len(s.replies) == 0, f"spoofer got {len(s.replies)} replies (sent {len(early) + len(both)})"
    assert g.reply_fraction(both) >= 0.9, f"genuine answered for {g.reply_fraction(both):.0%} of cycles"
    assert list(st["controller"]) == ["127.0.0.1", g.port]
    assert st["foreign_datagrams"] >= 76, f"foreign_datagrams {st['foreign_datagrams']} for 80 spoofed"
    assert_clean(g, "genuine")


# --------------------------------------------------------------------------- 2. spoofed session steering

def test_spoofer_cannot_steer_active_session(make_client, peers):
    """While the genuine session holds in COMMANDING_ACTIVE, a spoofer sending
    MONITORING_READY then COMMANDING_ACTIVE with A1 +0.5 rad changes nothing."""
    client = make_client()
    g, s = genuine_and_spoofer(client, peers)
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(20, ACTIVE)
    far = list(g.hold)
    far[0] += 0.5
    attack = []
    for k in range(80):
        state = READY if k < 5 else ACTIVE

        def spoof(state=state):
            s.send(s.build(state, seq=g.seq, ipo=far, measured=far, commanded=far))

        attack.append(g.cycle(ACTIVE, after=spoof))
    g.run(10, ACTIVE)
    g.settle(0.1)
    s.settle(0.1)
    check_alive(client, "after steering attempt")
    cmds = g.commands_for(attack)
    dev = g.max_deviation(Q0)
    note("spoofer_steer", spoofer_replies=len(s.replies), max_deviation_rad=dev, commanded_fraction=len(cmds) / 80)
    assert len(s.replies) == 0, f"the spoofer got {len(s.replies)} replies"
    assert len(cmds) >= 72, f"only {len(cmds)}/80 genuine COMMANDING_ACTIVE cycles got a joint command"
    assert dev <= HOLD_TOL, f"commanded position moved {dev:.4g} rad from the hold"
    assert_speed(g, "spoofer steering")
    assert_clean(g, "genuine")


# --------------------------------------------------------------------------- 3. sequence counter jumps

def _to_state(g: Controller, state: int) -> None:
    if state == ACTIVE:
        assert g.walk_to_active(), "session walk failed"
        g.run(10, ACTIVE)
    else:
        g.run(10, state)


@pytest.mark.parametrize("state", [READY, ACTIVE], ids=["monitoring_ready", "commanding_active"])
def test_seq_jump_from_foreign_port(make_client, peers, state):
    """One spoofed datagram with seq + 2**30 from another port must not make the client
    drop the genuine controller's later messages."""
    client = make_client()
    g, s = genuine_and_spoofer(client, peers)
    _to_state(g, state)
    s.send(s.build(state, seq=g.seq + 2**30))
    after = g.run(60, state)
    g.settle(0.1)
    s.settle(0.1)
    check_alive(client, "after foreign seq jump")
    frac = g.reply_fraction(after)
    note(f"seq_jump_foreign[{state}]", reply_fraction=frac, spoofer_replies=len(s.replies))
    assert len(s.replies) == 0, "the spoofer got replies"
    assert frac >= 0.9, f"after a foreign seq+2**30 the genuine peer got replies for only {frac:.0%} of cycles"
    if state == ACTIVE:
        assert g.max_deviation(Q0) <= HOLD_TOL
    assert_clean(g, "genuine")


@pytest.mark.parametrize("state", [READY, ACTIVE], ids=["monitoring_ready", "commanding_active"])
def test_seq_jump_from_genuine_endpoint(make_client, peers, state):
    """A single seq + 2**30 from the pinned endpoint itself is dropped (no reply to it)
    and the window is not reset: the following seq + 1, + 2, ... are answered."""
    client = make_client()
    g, _ = genuine_and_spoofer(client, peers)
    _to_state(g, state)
    jump = g.seq + 2**30
    g.send_bytes(g.build(state, seq=jump).encode(), jump, kind="jump")  # the counter itself does not move
    after = g.run(60, state)
    g.settle(0.1)
    check_alive(client, "after genuine-port seq jump")
    frac = g.reply_fraction(after)
    note(f"seq_jump_genuine[{state}]", reply_fraction=frac, jump_answered=jump in g.replied())
    assert jump not in g.replied(), "the datagram with seq + 2**30 was answered (not dropped)"
    assert frac >= 0.9, f"after seq+2**30 the genuine peer got replies for only {frac:.0%} of cycles"
    if state == ACTIVE:
        assert g.max_deviation(Q0) <= HOLD_TOL
    assert_clean(g, "genuine")


# --------------------------------------------------------------------------- 4. invalid contents

def _far(g: Controller, joint: int = 0, delta: float = 0.2) -> tuple:
    q = list(g.hold)
    q[joint] += delta
    return tuple(q)


nan, inf = math.nan, math.inf
INVALID_CASES = {
    "enums": {
        "sessionState=7": lambda g: g.build(ACTIVE, session_state=7, ipo=_far(g)),
        "sessionState=5": lambda g: g.build(ACTIVE, session_state=5, ipo=_far(g)),
        "sessionState=-1": lambda g: g.build(ACTIVE, session_state=-1, ipo=_far(g)),
        "quality=9": lambda g: g.build(ACTIVE, quality=9, ipo=_far(g), measured=_far(g)),
        "safetyState=5": lambda g: g.build(ACTIVE, safety_state=5, ipo=_far(g), measured=_far(g)),
    },
    "joint_counts": {
        "measured 6": lambda g: g.build(ACTIVE, measured=_far(g)[:6]),
        "measured 8": lambda g: g.build(ACTIVE, measured=_far(g) + (0.3,)),
        "ipo 6": lambda g: g.build(ACTIVE, ipo=_far(g)[:6]),
        "ipo 8": lambda g: g.build(ACTIVE, ipo=_far(g) + (0.3,)),
    },
    "non_finite": {
        "measured A1 NaN": lambda g: g.build(ACTIVE, measured=(nan,) + tuple(g.q_meas[1:])),
        "measured A4 +inf": lambda g: g.build(ACTIVE, measured=tuple(g.q_meas[:3]) + (inf,) + tuple(g.q_meas[4:])),
        "measured A7 -inf": lambda g: g.build(ACTIVE, measured=tuple(g.q_meas[:6]) + (-inf,)),
        "ipo A1 NaN": lambda g: g.build(ACTIVE, ipo=(nan,) + tuple(g.hold[1:])),
        "ipo A2 +inf": lambda g: g.build(ACTIVE, ipo=(g.hold[0], inf) + tuple(g.hold[2:])),
        "ipo all -inf": lambda g: g.build(ACTIVE, ipo=(-inf,) * 7),
    },
    "send_period": {
        "sendPeriod=0": lambda g: g.build(ACTIVE, send_period_ms=0, ipo=_far(g), measured=_far(g)),
        "sendPeriod absent": lambda g: g.build(ACTIVE, send_period_ms=None, ipo=_far(g), measured=_far(g)),
        "sendPeriod=100000": lambda g: g.build(ACTIVE, send_period_ms=100000, ipo=_far(g), measured=_far(g)),
    },
}


@pytest.mark.parametrize("category", list(INVALID_CASES))
def test_invalid_datagrams_dropped(make_client, peers, category):
    """Decodable datagrams with invalid contents, sent from the genuine endpoint while
    it holds in COMMANDING_ACTIVE, are dropped and counted, never fatal; no reply
    carries their values (the command stays the hold), none is non-finite, and the
    genuine session is answered afterwards."""
    client = make_client()
    g, _ = genuine_and_spoofer(client, peers)
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(10, ACTIVE)
    c0 = dict(status(client).get("counters", {}))
    failures, n_bad, bad_seqs, afters = [], 0, [], {}
    for name, make in INVALID_CASES[category].items():
        for _ in range(3):
            g.cycle(ACTIVE)
            bad = make(g)
            bad_seqs.append(g.send(bad, kind="bad"))
            n_bad += 1
            g.wait_tick()
        afters[name] = g.run(15, ACTIVE)
        st = status(client)
        if st.get("loop_alive") is not True:
            REPORT["fatal_loop_exits"] += 1
            failures.append(f"{name}: FRI loop died ({st.get('last_error')})")
            break
        dev = g.max_deviation(Q0)
        if dev > HOLD_TOL:
            failures.append(f"{name}: command moved {dev:.4g} rad off the hold")
        if g.nonfinite:
            failures.append(f"{name}: non-finite joint values replied")
        note(f"invalid[{name}]", max_deviation_rad=dev)
    g.settle(0.1)  # late replies still count (a loaded 2-core machine can stall the client briefly)
    for name, after in afters.items():
        frac = g.reply_fraction(after)
        note(f"invalid[{name}]", reply_fraction_after=frac)
        if frac < 0.8:
            failures.append(f"{name}: genuine cycles answered afterwards {frac:.0%}")
    c1 = dict(status(client).get("counters", {}))
    dropped = sum(c1.get(k, 0) - c0.get(k, 0) for k in ("decode_errors", "invalid"))
    note(f"invalid[{category}]", counted_dropped=dropped, sent_bad=n_bad)
    assert not failures, "; ".join(failures)
    assert_clean(g, category)
    assert dropped >= n_bad, (f"{n_bad} invalid datagrams but decode_errors+invalid rose by {dropped} "
                              f"(counters {c0} -> {c1})")


# --------------------------------------------------------------------------- 5. NaN ipo at activation

@pytest.mark.parametrize("variant", ["commanding_wait_nan", "first_active_A1_nan", "first_active_all_nan"])
def test_nan_ipo_at_activation(make_client, peers, variant):
    """A NaN ipo around activation must not become the hold: every commanded value is
    finite and equal to the last good command / measured position (Q0)."""
    client = make_client()
    g, _ = genuine_and_spoofer(client, peers)
    g.run(5, MWAIT)
    g.run(10, READY)
    if variant == "commanding_wait_nan":
        g.run(10, WAIT, ipo=(nan,) * 7)
    g.wait_echo_seen = False
    for _ in range(200):
        g.cycle(WAIT)
        if g.wait_echo_seen:
            break
    else:
        pytest.fail(f"client never echoed the ipo in COMMANDING_WAIT: {status(client)}")
    if variant == "first_active_A1_nan":
        g.run(5, ACTIVE, ipo=(nan,) + tuple(g.hold[1:]))
    elif variant == "first_active_all_nan":
        g.run(5, ACTIVE, ipo=(nan,) * 7)
    tail = g.run(40, ACTIVE)
    g.settle(0.1)
    check_alive(client, variant)
    dev = g.max_deviation(Q0)
    cmds = g.commands_for(tail)
    note(f"nan_ipo[{variant}]", max_deviation_rad=dev, commanded_fraction=len(cmds) / len(tail))
    assert_clean(g, variant)
    assert dev <= HOLD_TOL, f"commanded {dev:.4g} rad away from the last good position"
    assert g.reply_fraction(tail) >= 0.8, "genuine session not answered after the NaN ipo"
    assert len(cmds) >= 20, f"only {len(cmds)}/40 COMMANDING_ACTIVE cycles got a joint command afterwards"


# --------------------------------------------------------------------------- 6. streaming speed

def cosine_stream(q0, joint: int, delta: float, rows: int):
    np = pytest.importorskip("numpy")
    s = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, rows)))
    out = np.tile(np.asarray(q0, dtype=np.float64), (rows, 1))
    out[:, joint] += delta * s
    return out


def test_stream_baseline_follows_limits(make_client, peers):
    """Sanity: with an honest 5 ms controller a small stream completes, ends at its
    last row and stays within the speed limits (so the peer and metric work)."""
    client = make_client()
    g, _ = genuine_and_spoofer(client, peers)
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(10, ACTIVE)
    stream = cosine_stream(Q0, 0, 0.05, 100)
    with g.running(ACTIVE):
        job = client.submit(stream)
        done = job.wait(5.0)
        time.sleep(0.05)
    check_alive(client, "baseline stream")
    assert done, f"stream did not finish in 5 s: {status(client)}"
    assert job.error is None, f"stream failed: {job.error!r}"
    assert g.active_cmds, "no joint command received in COMMANDING_ACTIVE"
    last = g.active_cmds[-1][1]
    assert abs(last[0] - (Q0[0] + 0.05)) <= 2e-3 and max(abs(a - b) for a, b in zip(last[1:], Q0[1:])) <= 1e-6, \
        f"final command {last} is not the last stream row"
    win = assert_speed(g, "baseline stream")
    note("stream_baseline", step_ratio=win, final_a1=last[0])
    assert_clean(g, "baseline")


def test_a_late_client_answers_each_queued_datagram_as_its_own_cycle(make_client, peers):
    """The FRI loop process is stopped for 25 ms several times while an honest 5 ms controller
    streams: the datagrams that queued up meanwhile are each answered, in order, as the
    controller cycle they are. Their kernel arrival stamps keep the client's clock at the
    controller's period, so the stream (peak 0.6 × A1's limit) completes without a refusal; timed
    by when the loop read them (microseconds apart) the per-cycle check would refuse it."""
    import signal
    client = make_client()
    g = peers(client.address, name="genuine")
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(10, ACTIVE)
    pid = status(client)["loop_pid"]
    assert pid > 0 and pid != os.getpid(), status(client)
    stops = 0
    with g.running(ACTIVE) as seqs:
        job = client.submit(cosine_stream(Q0, 0, 0.2, 70))  # peak 0.9 rad/s at 5 ms per row
        time.sleep(0.05)
        while not job.done and stops < 40:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.025)
            os.kill(pid, signal.SIGCONT)
            stops += 1
            time.sleep(0.03)
        job.wait(2.0)
        time.sleep(0.05)
    g.settle(0.05)
    st = check_alive(client, "stopped loop")
    assert job.done and job.error is None, f"stream with a late loop: done {job.done}, error {job.error!r}"
    assert stops >= 3, stops
    assert st["queued_datagrams"] >= 2 * stops, st
    assert st["counters"]["refused_by_guard"] == 0, st
    assert g.reply_fraction(seqs[:-2]) >= 0.99, "queued datagrams left unanswered"
    last = g.active_cmds[-1][1]
    assert abs(last[0] - (Q0[0] + 0.2)) <= 2e-3, f"final command {last} is not the last stream row"
    win = assert_speed(g, "late loop")
    note("late_loop", stops=stops, queued=st["queued_datagrams"], step_ratio=win)
    assert_clean(g, "late loop")


def test_a_controller_that_sends_bursts_is_answered_and_its_stream_refused(make_client, peers):
    """Every tenth cycle the controller sends eight datagrams at once. Each one is answered, but
    on the client's clock (kernel arrival stamps) eight cycles took a fraction of a millisecond,
    so the per-cycle check refuses the stream (peak 0.3 × A1's limit at the declared period)
    instead of moving the arm eight rows inside one controller period; the arm then holds."""
    client = make_client()
    g = peers(client.address, name="genuine")
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(10, ACTIVE)
    job = client.submit(cosine_stream(Q0, 0, 0.1, 70))  # peak 0.45 rad/s at 5 ms per row
    bursts: list[list[int]] = []
    for k in range(300):
        if k % 10 == 5:
            mons = [g.build(ACTIVE, seq=g.seq + i) for i in range(8)]
            wire = [(m.encode(), m.seq) for m in mons]
            g.seq += len(wire)
            for data, seq in wire:
                g.send_bytes(data, seq, "good")
            bursts.append([seq for _, seq in wire])
            g.wait_tick()
        else:
            g.cycle(ACTIVE)
        if job.done and len(bursts) >= 3:
            break
    tail = g.run(20, ACTIVE)
    g.settle(0.1)
    st = check_alive(client, "bursts")
    assert job.done, f"stream under bursts did not end: {st}"
    assert type(job.error).__name__ == "SafetyViolation", f"bursts: the stream was not refused: {job.error!r}"
    answered = [g.reply_fraction(b) for b in bursts]
    assert min(answered) == 1.0, f"share of each burst answered: {answered}"
    held = g.commands_for(tail)
    assert len(held) == len(tail) and len(set(held)) == 1, f"the arm does not hold after the refusal: {held[:3]}"
    assert st["counters"]["refused_by_guard"] >= 1, st
    win = assert_speed(g, "bursts")
    note("bursts", bursts=len(bursts), step_ratio=win, error=str(job.error))
    assert_clean(g, "bursts")


def test_declared_period_longer_than_real(make_client, peers):
    """The controller declares sendPeriod 100 ms but sends every 5 ms while a stream
    (timed for 100 ms rows) runs: per cycle the command may move at most
    v_max * (real time between datagrams). Aborting the stream is acceptable."""
    client = make_client()
    g = peers(client.address, name="genuine", send_period_ms=100)
    active = g.walk_to_active()
    if not active:  # refusing to command against an implausible timing is acceptable
        check_alive(client, "lying period, no activation")
        assert g.max_deviation(Q0) <= HOLD_TOL
        note("declared_period_100ms", activated=False)
        return
    g.run(10, ACTIVE)
    stream = cosine_stream(Q0, 0, 0.3, 20)  # 20 rows x 100 ms: peak 0.25 rad/s; at 5 ms per row: 5 rad/s
    error = None
    with g.running(ACTIVE):
        try:
            job = client.submit(stream)
            job.wait(1.0)
            error = job.error
        except Exception as exc:  # rejecting the stream outright is acceptable too
            error = exc
        time.sleep(0.2)
    check_alive(client, "lying period")
    win, raw = step_ratio(g.active_cmds, g.send_times())
    moved = max((abs(q[0] - Q0[0]) for _, q in g.active_cmds), default=0.0)
    note("declared_period_100ms", activated=True, step_ratio=win, step_ratio_per_step=raw, a1_moved_rad=moved,
         job_error=repr(error))
    assert_clean(g, "lying period")
    assert win <= RATIO_TOL, (f"declared 100 ms, real 5 ms: commanded path reaches {win:.2f} x v_max "
                              f"over 20 cycles (A1 moved {moved:.3f} rad; job error {error!r})")


# --------------------------------------------------------------------------- 7. mutation fuzzing

class InProcess(PeerCore):
    """The peer driving ``FriSession.step`` directly."""

    def __init__(self, session, **kw) -> None:
        super().__init__(**kw)
        self.session = session
        self.errors: list[str] = []
        self.ts_period = 0.005  # the controller clock says 5 ms per datagram

    def feed(self, data: bytes, seq: int | None = None, kind: str = "good") -> None:
        if seq is not None:
            self.record_sent(seq, kind)
        try:
            out = self.session.step(data)
        except Exception as exc:  # the contract: never raises
            if len(self.errors) < 5:
                self.errors.append(f"{exc!r} for {data[:80].hex()}...\n{traceback.format_exc(limit=3)}")
            else:
                self.errors.append(repr(exc))
            return
        if out is None:
            return
        if not isinstance(out, (bytes, bytearray, memoryview)):
            self.violations.append(f"step returned {type(out).__name__}")
            return
        self.on_reply(bytes(out))

    def cycle(self, state: int, **over) -> int:
        self.phase = state
        mon = self.build(state, **over)
        self.seq = max(self.seq, mon.seq + 1)
        self.feed(mon.encode(), mon.seq)
        return mon.seq

    def walk(self) -> bool:
        for st in (MWAIT,) * 3 + (READY,) * 3:
            self.cycle(st)
        self.wait_echo_seen = False
        for _ in range(50):
            self.cycle(WAIT)
            if self.wait_echo_seen:
                self.cycle(ACTIVE)
                return True
        return False


def test_fuzz_in_process():
    """>= 20,000 mutated datagrams through FriSession.step: no exception, no reply with
    a non-finite or wrong-sized joint command, every reply decodable."""
    new_session()  # import / construct once, outside the loop (a failure here is not a fuzz finding)
    mut = Mutator(20261218)
    errors, violations, nonfinite, replies, mutated, deep_active = [], [], 0, 0, 0, 0
    t0 = time.monotonic()
    # deep sessions: walked to COMMANDING_ACTIVE, a genuine datagram after every mutated one
    for _ in range(8):
        p = InProcess(new_session())
        active = p.walk()
        deep_active += active
        state = ACTIVE if active else READY
        for i in range(2000):
            base_state = (state, state, state, WAIT, READY, MWAIT, fp.IDLE)[i % 7]
            data = mut.mutate(p.build(base_state, seq=p.seq))
            p.phase = state
            p.feed(data, p.next_seq(), kind="mutated")
            mutated += 1
            if i % 3 == 2:
                p.cycle(state)  # keep the genuine session going
        errors += p.errors
        violations += p.violations
        nonfinite += p.nonfinite
        replies += len(p.replies)
    # cold sessions: mutated datagrams only, from the first one on
    for k in range(40):
        p = InProcess(new_session())
        for i in range(100):
            st = (MWAIT, READY, WAIT, ACTIVE, fp.IDLE)[(i + k) % 5]
            p.feed(mut.mutate(p.build(st, seq=p.next_seq())))
            mutated += 1
        errors += p.errors
        violations += p.violations
        nonfinite += p.nonfinite
        replies += len(p.replies)
    elapsed = time.monotonic() - t0
    REPORT["nonfinite_commands"] += nonfinite
    REPORT["fuzz_in_process"] = dict(mutated=mutated, exceptions=len(errors), nonfinite_replies=nonfinite,
                                     bad_replies=len(violations), replies=replies, seconds=round(elapsed, 2),
                                     deep_sessions_reaching_active=deep_active)
    assert mutated >= 20000
    assert not errors, f"{len(errors)} exceptions from FriSession.step; first: {errors[0]}"
    assert nonfinite == 0, f"{nonfinite} replies with non-finite joint values"
    assert not violations, f"{len(violations)} bad replies, e.g. {violations[:3]}"


def test_fuzz_over_socket(make_client, peers):
    """300 mutated datagrams from the genuine endpoint (valid header, mutated body)
    interleaved with a holding COMMANDING_ACTIVE session, plus 100 fully mutated ones
    from a foreign port: the loop stays alive, nothing is answered to the foreign port,
    nothing non-finite or too fast is commanded, the genuine session keeps its replies."""
    client = make_client()
    g, s = genuine_and_spoofer(client, peers)
    assert g.walk_to_active(), f"session walk failed: {status(client)}"
    g.run(10, ACTIVE)
    mut = Mutator(4711)
    fuzz_cycles = []
    for k in range(300):
        mon = g.build(ACTIVE, seq=g.seq)
        body = mut.mutate(mon.body_tree())
        data = (fp.encode_tree(mon.header_tree()) + body)[:60000]
        g.send_bytes(data, g.next_seq(), kind="mutated")

        def foreign(k=k):
            if k % 3 == 0:
                s.send_bytes(mut.mutate(s.build(ACTIVE, seq=g.seq))[:60000])

        fuzz_cycles.append(g.cycle(ACTIVE, after=foreign))
    tail = g.run(40, ACTIVE)
    g.settle(0.1)
    s.settle(0.1)
    st = check_alive(client, "after socket fuzz")
    frac_tail = g.reply_fraction(tail)
    note("fuzz_socket", reply_fraction_during=g.reply_fraction(fuzz_cycles), reply_fraction_after=frac_tail,
         spoofer_replies=len(s.replies), counters=st.get("counters"))
    assert len(s.replies) == 0, f"{len(s.replies)} replies to the foreign port"
    assert_clean(g, "socket fuzz")
    assert frac_tail >= 0.75, f"genuine session answered for only {frac_tail:.0%} of the last 40 cycles"
    assert_speed(g, "socket fuzz")


# --------------------------------------------------------------------------- 8. CLI

def cell_cmd() -> list[str]:
    """The real `cell` CLI in a fresh interpreter (the installed package; no console script needed)."""
    return [sys.executable, "-c", "import sys; from cell.core.cli.main import main; sys.exit(main())",
            "--plugins", "iiwa", "iiwa"]


def run_cli(args: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(cell_cmd() + args, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


BAD_TARGETS = ["nan,0,0,0,0,0,0", "inf,0,0,0,0,0,0", "0,0,0,0,0,0", "0,0,0,0,0,0,0,0", "a,b,c,d,e,f,g"]


@pytest.fixture(scope="module")
def cli_batch():
    """The CLI runs that need no peer, started at once (each is a fresh process):
    `status` with nobody sending, and `move --to <bad>` for every bad target."""
    cmd = cell_cmd()
    runs = {"status": ["status", "--host", "127.0.0.1", "--port", str(fp.free_udp_port()), "--seconds", "0.5",
                       "--json"]}
    for to in BAD_TARGETS:
        runs[to] = ["move", "--host", "127.0.0.1", "--port", str(fp.free_udp_port()), f"--to={to}", "--json"]
    procs = {key: subprocess.Popen(cmd + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   stdin=subprocess.DEVNULL, text=True) for key, args in runs.items()}
    results = {}
    deadline = time.monotonic() + 45.0
    for key, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
            results[key] = (proc.returncode, out, err)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            results[key] = None
    return results


def test_cli_status_without_controller(cli_batch):
    """`cell iiwa status` with no controller: non-zero exit, JSON with connected false."""
    res = cli_batch["status"]
    assert res is not None, "`status --seconds 0.5` still running after 45 s"
    rc, out, err = res
    assert "Traceback" not in err, err[-2000:]
    try:
        doc = json.loads(out)
    except json.JSONDecodeError:
        pytest.fail(f"stdout is not one JSON object: {out[-500:]!r}")
    note("cli_status_no_controller", returncode=rc, connected=doc.get("connected"))
    assert rc != 0, f"exit code 0 with no controller: {doc}"
    assert doc.get("connected") is False, doc
    for key in ("loop_alive", "last_error", "foreign_datagrams"):
        assert key in doc, f"JSON lacks {key!r}: {doc}"


def test_cli_status_with_controller_and_spoofer(peers):
    """Positive counterpart: a genuine peer is seen (exit 0, connected), a spoofer on
    another port is counted in foreign_datagrams and never answered."""
    port = fp.free_udp_port()
    g = peers(("127.0.0.1", port), name="genuine")
    s = peers(("127.0.0.1", port), name="spoofer", seq0=10**6)

    def spoof():
        if g.replies:  # only once the genuine peer has been answered (and so pinned)
            s.send(s.build(READY, seq=g.seq))

    with g.running(READY, after=spoof):
        r = run_cli(["status", "--host", "127.0.0.1", "--port", str(port), "--seconds", "1", "--json"])
    s.settle(0.1)
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    try:
        doc = json.loads(r.stdout)
    except json.JSONDecodeError:
        pytest.fail(f"stdout is not one JSON object: {r.stdout[-500:]!r}")
    note("cli_status_with_controller", returncode=r.returncode, doc=doc, spoofer_replies=len(s.replies))
    assert len(g.replies) > 0, f"the CLI never answered the genuine peer: {doc}"
    assert r.returncode == 0, f"exit {r.returncode} with a live controller: {doc} {r.stderr[-500:]}"
    assert doc.get("connected") is True and doc.get("loop_alive") is True, doc
    assert len(s.replies) == 0, f"the CLI answered the spoofer {len(s.replies)} times"
    assert doc.get("foreign_datagrams", 0) >= 1, doc


@pytest.mark.parametrize("to", BAD_TARGETS)
def test_cli_move_rejects_bad_target(cli_batch, to):
    """`cell iiwa move --to <bad>` exits 2 without a Python traceback (and without
    waiting for a controller)."""
    res = cli_batch[to]
    assert res is not None, f"`move --to {to}` did not reject the target (still running after 45 s)"
    rc, _, err = res
    note(f"cli_move[{to}]", returncode=rc)
    assert "Traceback" not in err, err[-2000:]
    assert rc == 2, f"`move --to {to}` exited {rc}: {err[-500:]}"


# --------------------------------------------------------------------------- summary

def test_zz_summary():
    """Module-wide figures (only meaningful after the tests above ran)."""
    assert REPORT["fatal_loop_exits"] == 0, REPORT
    assert REPORT["foreign_replies"] == 0, REPORT
    assert REPORT["nonfinite_commands"] == 0, REPORT
    assert REPORT["max_step_ratio"] <= RATIO_TOL, REPORT
