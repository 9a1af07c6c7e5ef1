"""Client-side FRI session semantics (SDK step()) and the joint streamer, byte for byte without
sockets: state dispatch, receive multiplier, counters, stale/duplicate/bad-id handling,
rebasing, the per-cycle guard (1 rad jump blocked, arm holds) and quality/safety stops."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.errors import DriverFault, SafetyViolation
from cell.core.robot.description import HOME_Q
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa import codec
from cell.plugins.hardware.iiwa.client import JointStreamer, StreamJob
from cell.plugins.hardware.iiwa.fri_schema import MONITOR_MESSAGE_ID, ClientCommandMode, SessionState
from cell.plugins.hardware.iiwa.session import FriSession

CMD_Q = [0.01 * i for i in range(7)]
IPO_Q = list(HOME_Q)


def mon(seq, state, quality=3, multiplier=1, ipo=IPO_Q, mode=1, safety=0, ident=MONITOR_MESSAGE_ID):
    m = {"header": {"messageIdentifier": ident, "sequenceCounter": seq, "reflectedSequenceCounter": 0},
         "robotInfo": {"numberOfJoints": 7, "safetyState": safety},
         "monitorData": {"measuredJointPosition": {"value": IPO_Q}, "commandedJointPosition": {"value": CMD_Q}},
         "connectionInfo": {"sessionState": int(state), "quality": quality, "sendPeriod": 5,
                            "receiveMultiplier": multiplier}}
    if state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
        m["ipoData"] = {"jointPosition": {"value": list(ipo)}, "clientCommandMode": mode, "overlayType": 1}
    return codec.encode_monitoring(m)


def step(s, k, *args, **kw):
    """Feed monitoring message ``k`` to session ``s`` as if it arrived at k × 5 ms."""
    return s.step(mon(k, *args, **kw), rx_time=k * 0.005)


def reply(b):
    return codec.decode_command(b)


def test_state_dispatch_counters_and_echo():
    changes = []
    s = FriSession()
    s.client.on_state_change = lambda old, new, sess: changes.append((old, new))  # type: ignore[method-assign]
    assert step(s, 10, SessionState.IDLE) is None
    r = reply(step(s, 11, SessionState.MONITORING_WAIT))
    assert r["header"] == {"messageIdentifier": 0x34001, "sequenceCounter": 0, "reflectedSequenceCounter": 11}
    assert r["commandData"]["jointPosition"]["value"] == CMD_Q            # monitoring: commanded echoed
    r = reply(step(s, 12, SessionState.COMMANDING_WAIT))
    assert r["header"]["sequenceCounter"] == 1 and r["commandData"]["jointPosition"]["value"] == IPO_Q
    r = reply(step(s, 13, SessionState.COMMANDING_ACTIVE))
    assert r["commandData"]["jointPosition"]["value"] == IPO_Q
    assert [n for _, n in changes] == [SessionState.MONITORING_WAIT, SessionState.COMMANDING_WAIT,
                                       SessionState.COMMANDING_ACTIVE]


def test_receive_multiplier_answers_every_third():
    s = FriSession()
    out = [step(s, k, SessionState.MONITORING_READY, multiplier=3) for k in range(1, 10)]
    assert [o is not None for o in out] == [False, False, True] * 3
    assert [reply(o)["header"]["reflectedSequenceCounter"] for o in out if o] == [3, 6, 9]
    assert s.command_period == pytest.approx(0.015)


def test_stale_duplicate_bad_id_and_garbage_are_dropped_and_counted():
    s = FriSession()
    assert step(s, 5, SessionState.MONITORING_WAIT) is not None
    assert step(s, 5, SessionState.MONITORING_WAIT) is None   # duplicate
    assert step(s, 4, SessionState.MONITORING_WAIT) is None   # reordered, stale
    assert step(s, 6, SessionState.MONITORING_WAIT, ident=0x123456) is None
    assert s.step(mon(7, SessionState.MONITORING_WAIT)[:30]) is None   # truncated: dropped, never raised
    assert step(s, 8, SessionState.MONITORING_WAIT) is not None
    c = s.counters
    assert (c.received, c.stale, c.bad_id, c.decode_errors, c.replies) == (2, 2, 1, 1, 2)


def test_torque_mode_sends_the_consistency_fields():
    s = FriSession()
    r = reply(step(s, 1, SessionState.COMMANDING_WAIT, mode=int(ClientCommandMode.TORQUE)))
    assert r["commandData"]["jointTorque"]["value"] == [0.0] * 7
    r = reply(step(s, 2, SessionState.COMMANDING_WAIT, mode=int(ClientCommandMode.WRENCH)))
    assert r["commandData"]["cartesianWrenchFeedForward"]["element"] == [0.0] * 6


def _streaming_session():
    guard = SafetyGuard(iiwa14_limits())
    st = JointStreamer(guard)
    s = FriSession(st)
    step(s, 1, SessionState.COMMANDING_WAIT)
    return guard, st, s


def _sent(b):
    return np.array(reply(b)["commandData"]["jointPosition"]["value"])


def test_stream_is_rebased_and_reaches_its_goal_exactly():
    guard, st, s = _streaming_session()
    off = np.full(7, 0.004)                       # planned from a slightly different measured q
    m = 200
    ramp = np.linspace(0, 1, m)[:, None]
    stream = (np.asarray(IPO_Q) - off) + 0.2 * (3 * ramp ** 2 - 2 * ramp ** 3) * np.array([1, 0, 0, 0, 0, 0, 0])
    job = StreamJob(stream)
    st.submit(job)
    sent = [_sent(step(s, k, SessionState.COMMANDING_ACTIVE)) for k in range(2, 2 + m + 5)]
    assert job.done.is_set() and job.error is None
    steps = np.abs(np.diff(np.vstack([IPO_Q, sent]), axis=0))
    assert np.all(steps <= guard.v_max * 0.005 + 1e-12)
    assert np.allclose(sent[-1], stream[-1], atol=1e-12)      # goal exact after the faded offset


def test_one_radian_jump_is_blocked_and_the_arm_holds():
    guard, st, s = _streaming_session()
    stream = np.vstack([np.tile(IPO_Q, (5, 1)), np.tile(np.asarray(IPO_Q) + [1.0, 0, 0, 0, 0, 0, 0], (5, 1))])
    job = StreamJob(stream)
    st.submit(job)
    sent = [_sent(step(s, k, SessionState.COMMANDING_ACTIVE)) for k in range(2, 14)]
    assert isinstance(job.error, SafetyViolation) and job.error.quantity == "velocity"
    assert job.error.joint == "iiwa_joint_1"
    assert np.allclose(sent, IPO_Q)                          # never jumped, held the last good command
    assert np.max(np.abs(np.diff(sent, axis=0))) == 0.0


def test_quality_below_good_or_safety_stop_stops_streaming():
    for kw in ({"quality": 1}, {"safety": 2}):
        guard, st, s = _streaming_session()
        stream = np.asarray(IPO_Q) + np.linspace(0, 0.05, 100)[:, None] * np.array([1, 0, 0, 0, 0, 0, 0])
        job = StreamJob(stream)
        st.submit(job)
        a = _sent(step(s, 2, SessionState.COMMANDING_ACTIVE))
        b = _sent(step(s, 3, SessionState.COMMANDING_ACTIVE, **kw))
        c = _sent(step(s, 4, SessionState.COMMANDING_ACTIVE, **kw))
        assert isinstance(job.error, DriverFault) and "stopped streaming" in str(job.error)
        assert np.array_equal(b, a) and np.array_equal(c, a)


def test_start_offset_beyond_tolerance_is_refused():
    guard, st, s = _streaming_session()
    job = StreamJob(np.tile(np.asarray(IPO_Q) + 0.05, (10, 1)))
    st.submit(job)
    sent = _sent(step(s, 2, SessionState.COMMANDING_ACTIVE))
    assert isinstance(job.error, SafetyViolation) and job.error.quantity == "start"
    assert np.allclose(sent, IPO_Q)


def test_leaving_commanding_aborts_the_stream():
    guard, st, s = _streaming_session()
    job = StreamJob(np.asarray(IPO_Q) + np.linspace(0, 0.05, 100)[:, None] * np.ones(7))
    st.submit(job)
    step(s, 2, SessionState.COMMANDING_ACTIVE)
    step(s, 3, SessionState.MONITORING_WAIT, quality=1)
    assert isinstance(job.error, DriverFault) and "ended the overlay" in str(job.error)


# --- what a controller (or anyone on the network) may send that makes no sense -----------------

def _raw(seq, state, **parts):
    """A monitoring message with parts replaced (``None`` removes a part)."""
    m = codec.Codec().decode("FRIMonitoringMessage", mon(seq, state))
    for key, value in parts.items():
        part, _, name = key.partition("__")
        if value is None and not name:
            m.pop(part, None)
        elif value is None:
            m[part].pop(name, None)
        else:
            m.setdefault(part, {})[name] = value
    return codec.encode_monitoring(m)


@pytest.mark.parametrize("parts, field", [
    ({"connectionInfo__sessionState": 7}, "sessionState"),
    ({"connectionInfo__quality": 9}, "quality"),
    ({"robotInfo__safetyState": 5}, "safetyState"),
    ({"monitorData__measuredJointPosition": {"value": [0.0] * 6}}, "6 values"),
    ({"robotInfo__numberOfJoints": 8}, "numberOfJoints"),
    ({"monitorData__measuredJointPosition": {"value": [float("nan")] * 7}}, "not finite"),
    ({"monitorData__commandedJointPosition": {"value": [float("inf")] * 7}}, "not finite"),
    ({"connectionInfo__sendPeriod": 0}, "sendPeriod"),
    ({"connectionInfo__sendPeriod": None}, "sendPeriod"),
    ({"connectionInfo__sendPeriod": 100000}, "sendPeriod"),
    ({"connectionInfo__receiveMultiplier": 0}, "receiveMultiplier"),
])
def test_decodable_nonsense_is_dropped_and_counted_never_raised(parts, field):
    s = FriSession(JointStreamer(SafetyGuard(iiwa14_limits())))
    assert s.step(_raw(1, SessionState.MONITORING_WAIT, **parts), rx_time=0.005) is None
    assert s.counters.invalid == 1 and s.counters.replies == 0 and field in s.last_drop
    assert step(s, 2, SessionState.MONITORING_WAIT) is not None       # the next good one is answered


def test_the_period_may_not_change_within_a_session_and_a_far_jump_does_not_move_the_window():
    s = FriSession()
    assert step(s, 1, SessionState.MONITORING_WAIT) is not None
    assert s.step(_raw(2, SessionState.MONITORING_WAIT, connectionInfo__sendPeriod=100), rx_time=0.01) is None
    assert "changed" in s.last_drop
    assert s.step(_raw(3 + (1 << 30), SessionState.MONITORING_WAIT)) is None
    assert s.counters.seq_jump == 1
    assert all(step(s, k, SessionState.MONITORING_WAIT) is not None for k in range(3, 50))  # none dropped as stale
    assert s.counters.stale == 0


def test_a_far_ipo_is_not_echoed_nor_held_and_nan_ipo_never_becomes_the_hold():
    far = list(np.asarray(IPO_Q) + [0.5, 0, 0, 0, 0, 0, 0])
    for bad in (far, [float("nan")] * 7):
        s = FriSession(JointStreamer(SafetyGuard(iiwa14_limits())))
        step(s, 1, SessionState.MONITORING_READY)
        sent = s.step(_raw(2, SessionState.COMMANDING_WAIT, ipoData__jointPosition={"value": bad}), rx_time=0.01)
        if sent is not None:                       # a far ipo: answered with the measured position instead
            assert np.allclose(_sent(sent), IPO_Q)
        w = _sent(step(s, 3, SessionState.COMMANDING_WAIT))
        assert np.allclose(w, IPO_Q)
        a = s.step(_raw(4, SessionState.COMMANDING_ACTIVE, ipoData__jointPosition={"value": bad}), rx_time=0.02)
        if a is not None:
            assert np.allclose(_sent(a), IPO_Q)    # the hold is the last good command, not the far setpoint
        for k in range(5, 10):
            assert np.allclose(_sent(step(s, k, SessionState.COMMANDING_ACTIVE)), IPO_Q)


def test_steps_are_checked_on_the_clients_clock_not_the_declared_period():
    guard = SafetyGuard(iiwa14_limits())
    st = JointStreamer(guard)
    s = FriSession(st)

    def fast(k, state):  # declares 100 ms, arrives every 5 ms
        return s.step(_raw(k, state, connectionInfo__sendPeriod=100), rx_time=k * 0.005)

    for k in range(1, 12):
        fast(k, SessionState.COMMANDING_WAIT)
    v = guard.v_max[0] * 0.5
    stream = np.asarray(IPO_Q) + (np.arange(50) * v * 0.1)[:, None] * np.array([1, 0, 0, 0, 0, 0, 0])
    job = StreamJob(stream)
    st.submit(job)
    sent = [_sent(fast(k, SessionState.COMMANDING_ACTIVE)) for k in range(12, 30)]
    assert isinstance(job.error, SafetyViolation) and job.error.quantity == "velocity"
    steps = np.abs(np.diff(np.vstack([IPO_Q, sent]), axis=0))
    assert np.all(steps <= guard.v_max * 0.005 * 1.0001)


def test_a_non_finite_measured_position_aborts_the_stream_with_the_arm_holding():
    guard, st, s = _streaming_session()
    job = StreamJob(np.asarray(IPO_Q) + np.linspace(0, 0.05, 100)[:, None] * np.array([1, 0, 0, 0, 0, 0, 0]))
    st.submit(job)
    a = _sent(step(s, 2, SessionState.COMMANDING_ACTIVE))
    b = _sent(step(s, 3, SessionState.COMMANDING_ACTIVE))
    assert s.step(_raw(4, SessionState.COMMANDING_ACTIVE,
                       monitorData__measuredJointPosition={"value": [float("nan")] * 7}), rx_time=0.02) is None
    assert isinstance(job.error, DriverFault) and "implausible" in str(job.error)
    assert np.array_equal(_sent(step(s, 5, SessionState.COMMANDING_ACTIVE)), b) and not np.array_equal(a, b)


def test_with_a_receive_multiplier_the_stream_advances_once_per_reply():
    guard = SafetyGuard(iiwa14_limits())
    st = JointStreamer(guard)
    s = FriSession(st)
    for k in range(1, 4):
        step(s, k, SessionState.COMMANDING_WAIT, multiplier=3)
    stream = np.asarray(IPO_Q) + np.linspace(0, 0.01, 6)[:, None] * np.array([1, 0, 0, 0, 0, 0, 0])
    job = StreamJob(stream)
    st.submit(job)
    sent = [step(s, k, SessionState.COMMANDING_ACTIVE, multiplier=3) for k in range(4, 4 + 3 * 6)]
    got = [_sent(b) for b in sent if b is not None]
    assert len(got) == 6 and job.done.is_set() and job.error is None
    assert np.allclose(got[-1], stream[-1])


def test_the_cycle_leaves_nothing_behind_with_the_collector_off():
    """The loop process runs with the garbage collector disabled: a cycle (decode, checks, the
    guard, the reply) may create temporaries only if reference counting frees them at once.
    Over thousands of streaming and holding cycles, memory does not grow and no reference
    cycle is left for a collector that never runs."""
    import gc
    import tracemalloc

    guard, st, s = _streaming_session()
    n = 3000
    ramp = np.linspace(0, 1, n)[:, None]
    stream = np.asarray(IPO_Q) + 0.3 * (3 * ramp ** 2 - 2 * ramp ** 3) * np.array([1, 0, 0, 0, 0, 0, 0])
    msgs = [mon(k, SessionState.COMMANDING_ACTIVE) for k in range(2, 2 + 2 * n)]
    for k in range(50):  # warm caches (struct formats, the first reply)
        s.step(msgs[k], rx_time=(k + 2) * 0.005)
    job = StreamJob(stream)
    st.submit(job)
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        tracemalloc.start()
        for k in range(50, 1000):  # what a cycle keeps (the last message, the hold) is kept by now
            assert s.step(msgs[k], rx_time=(k + 2) * 0.005) is not None
        before = tracemalloc.get_traced_memory()[0]
        for k in range(1000, len(msgs)):  # the rest of the stream, then holding at its goal
            assert s.step(msgs[k], rx_time=(k + 2) * 0.005) is not None
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        garbage = gc.collect()
    finally:
        if was:
            gc.enable()
    assert job.done.is_set() and job.error is None
    assert grown < 1024, grown   # 5,000 cycles: not one object per cycle
    assert garbage == 0
