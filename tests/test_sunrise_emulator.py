"""The Sunrise emulator on real loopback sockets: the session walk, quality, distinct error
codes of its checks, fault injection (30 % loss aborts the overlay with the arm holding,
safety stop, sudden IDLE), foreign datagrams, loopback-only binding, and a short timing run."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from cell.core.errors import DriverFault, UsageError
from cell.plugins.hardware.iiwa import codec
from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, ErrorCode, FaultConfig, parse_faults
from cell.plugins.hardware.iiwa.fri_schema import COMMAND_MESSAGE_ID, ConnectionQuality, SessionState

from iiwa_fixtures import commanding, fri_pair, make_pair, restore_logging, sunrise  # noqa: F401


def _states(emu):
    return [d.split(" ")[0] for _, kind, d in emu.events if kind == "state"]


def test_full_session_walk(fri_pair):
    client, emu = fri_pair
    assert emu.wait_for_state(SessionState.MONITORING_READY, 5)
    assert emu.quality.quality >= ConnectionQuality.GOOD
    emu.start_overlay()
    assert client.wait_for_state((SessionState.COMMANDING_ACTIVE,), 5)
    emu.stop_overlay()
    assert client.wait_for_state((SessionState.MONITORING_READY,), 5)
    emu.close_session()
    assert client.wait_for_state((SessionState.IDLE,), 5)
    walk = _states(emu)
    assert walk[:5] == ["IDLE->MONITORING_WAIT", "MONITORING_WAIT->MONITORING_READY",
                        "MONITORING_READY->COMMANDING_WAIT", "COMMANDING_WAIT->COMMANDING_ACTIVE",
                        "COMMANDING_ACTIVE->MONITORING_READY"]
    assert walk[-1].endswith("->IDLE")
    time.sleep(1.3)  # the controller went silent: receive timeout → connection lost
    assert client.lost is not None and not client.running


def test_short_loopback_run_answers_nearly_everything(fri_pair):
    client, emu = fri_pair
    time.sleep(3.0)
    st = emu.stats
    assert st.sent > 300
    assert st.missed <= 0.1 * st.sent, (st.missed, st.sent, st.overruns)   # 0 expected on an idle machine
    assert emu.stats.latency_percentiles()["p50_ms"] < 5.0
    assert client.session.counters.decode_errors == 0 and not emu.stats.errors


def test_thirty_percent_loss_degrades_and_aborts_with_the_arm_holding(commanding):
    client, emu = commanding
    q0 = np.array(client.session.ipo_q)
    stream = q0 + np.linspace(0, 1, 2000)[:, None] * np.array([0.5, 0, 0, 0, 0, 0, 0])  # 10 s, slow
    job = client.submit(stream)
    time.sleep(0.3)
    emu.set_faults(FaultConfig(drop=0.3))
    assert job.wait(5.0)
    assert isinstance(job.error, DriverFault)
    assert emu.last_error == ErrorCode.QUALITY
    assert emu.state in (SessionState.MONITORING_WAIT, SessionState.MONITORING_READY)
    held = emu.commanded.copy()
    time.sleep(0.3)
    assert np.array_equal(emu.commanded, held)                      # the controller holds
    assert np.max(np.abs(emu.plant.measured_q() - held)) < 1e-3     # and so does the arm
    assert job.max_step <= float(np.max(client.streamer.guard.v_max)) * 0.005


def test_safety_stop_and_sudden_idle():
    from cell.plugins.hardware.iiwa.emulator.quality import SIMULATION
    client, emu = make_pair(quality=SIMULATION)  # timing barely judged: only the safety stop aborts
    try:
        assert emu.wait_for_state(SessionState.MONITORING_READY, 5.0)
        emu.start_overlay()
        assert client.wait_for_state((SessionState.COMMANDING_ACTIVE,), 5.0)
        q0 = np.array(client.session.ipo_q)
        job = client.submit(q0 + np.linspace(0, 1, 1000)[:, None] * np.array([0, 0, 0, 0, 0.2, 0, 0]))
        time.sleep(0.2)
        emu.safety_stop()
        assert job.wait(3.0) and isinstance(job.error, DriverFault)
        assert emu.last_error == ErrorCode.SAFETY_STOP
        emu.safety_stop(False)
        emu.close_session()
        assert client.wait_for_state((SessionState.IDLE,), 3.0)
    finally:
        emu.close()
        client.stop()


def test_time_triggered_faults():
    client, emu = make_pair(faults=parse_faults("idle_at=0.6"))
    try:
        assert client.wait_for_state((SessionState.MONITORING_WAIT, SessionState.MONITORING_READY), 3.0)
        assert client.wait_for_state((SessionState.IDLE,), 3.0)
        assert ("fault", "idle_at") in [(k, d) for _, k, d in emu.events]
    finally:
        emu.close()
        client.stop()


def test_injected_garbage_is_counted_not_fatal():
    client, emu = make_pair(faults=parse_faults("truncate=0.05,bad_id=0.05,dup=0.05,reorder=0.05"))
    try:
        time.sleep(2.0)
        c = client.session.counters
        assert c.decode_errors > 0 and c.bad_id > 0 and c.stale > 0
        assert client.running
    finally:
        emu.close()
        client.stop()


def _raw_commanding(emu, sock):
    """Answer like a plain client (echo ipo) until COMMANDING_ACTIVE; returns the last message."""
    seq = 0
    emu.start_overlay()
    deadline = time.monotonic() + 6
    while time.monotonic() < deadline:
        data, addr = sock.recvfrom(2048)
        m = codec.decode_monitoring(data)
        st = m["connectionInfo"]["sessionState"]
        q = (m.get("ipoData") or {}).get("jointPosition", m["monitorData"]["commandedJointPosition"])["value"]
        sock.sendto(_cmd(seq, m["header"]["sequenceCounter"], q), addr)
        seq += 1
        if st == SessionState.COMMANDING_ACTIVE:
            return m, seq, addr
        if st == SessionState.MONITORING_READY:
            emu.start_overlay()
    raise AssertionError(f"never reached COMMANDING_ACTIVE: {emu.events}")


def _cmd(seq, refl, q, ident=COMMAND_MESSAGE_ID):
    c = {"header": {"messageIdentifier": ident, "sequenceCounter": seq, "reflectedSequenceCounter": refl}}
    if q is not None:
        c["commandData"] = {"jointPosition": {"value": list(q)}}
    return codec.encode_command(c)


@pytest.mark.parametrize("fault,code", [
    ("jump", ErrorCode.VELOCITY_LIMIT), ("missing", ErrorCode.MISSING_JOINT_POSITION),
    ("limit", ErrorCode.POSITION_LIMIT), ("bad_id", ErrorCode.BAD_MESSAGE_ID),
    ("counter", ErrorCode.SEQUENCE_COUNTER), ("accel", ErrorCode.ACCELERATION_LIMIT)])
def test_each_check_has_its_error_code(sunrise, fault, code):
    emu, sock = sunrise
    m, seq, addr = _raw_commanding(emu, sock)
    q = np.array(m["ipoData"]["jointPosition"]["value"])
    data, addr = sock.recvfrom(2048)
    refl = codec.decode_monitoring(data)["header"]["sequenceCounter"]
    if fault == "jump":
        bad = _cmd(seq, refl, q + [1.0, 0, 0, 0, 0, 0, 0])
    elif fault == "missing":
        bad = _cmd(seq, refl, None)
    elif fault == "limit":
        q2 = q.copy()
        q2[1] = 2.2
        emu.v_max[:] = 1e6  # isolate the position check
        bad = _cmd(seq, refl, q2)
    elif fault == "bad_id":
        bad = _cmd(seq, refl, q, ident=0x1)
    elif fault == "counter":
        bad = _cmd(seq - 1, refl, q)
    else:
        bad = _cmd(seq, refl, q + [0.006, 0, 0, 0, 0, 0, 0])  # 1.2 rad/s from rest in one cycle
    sock.sendto(bad, addr)
    deadline = time.monotonic() + 2
    while emu.last_error == ErrorCode.NONE and time.monotonic() < deadline:
        time.sleep(0.01)
    assert emu.last_error == code, emu.events
    assert emu.state in (SessionState.MONITORING_READY, SessionState.MONITORING_WAIT)
    assert np.allclose(emu.commanded, q)   # the bad command was not taken


def test_foreign_datagrams_are_dropped_and_counted(fri_pair):
    client, emu = fri_pair
    emu.wait_for_state(SessionState.MONITORING_READY, 5)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.2", 0))
    try:
        m = codec.encode_monitoring({"header": {"messageIdentifier": 0x245142, "sequenceCounter": 2 ** 31,
                                                "reflectedSequenceCounter": 0},
                                     "connectionInfo": {"sessionState": 4, "quality": 3}})
        for _ in range(5):
            other.sendto(m, client.address)
        time.sleep(0.2)
        assert client.foreign == 5
        assert client.session.state == SessionState.MONITORING_READY
    finally:
        other.close()


def test_loopback_only_and_fault_spec_errors():
    with pytest.raises(ValueError):
        EmulatorConfig(client_host="192.170.10.1")
    with pytest.raises(ValueError):
        EmulatorConfig(bind_host="0.0.0.0")
    with pytest.raises(UsageError):
        parse_faults("drop=2")
    with pytest.raises(UsageError):
        parse_faults("explode=1")
    assert parse_faults("drop=0.3, delay=0.002") == FaultConfig(drop=0.3, delay=0.002)


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_cli_status_and_move_against_the_emulator(capsys, restore_logging):
    import json

    from cell.core.cli.main import main
    from cell.plugins.hardware.iiwa.emulator import SunriseEmulator
    from iiwa_fixtures import RT_PRIORITY, TEST_QUALITY
    port = _free_port()
    from cell.plugins.hardware.iiwa.emulator.quality import SIMULATION
    # this test is about the CLI, not quality handling: scheduler stalls on a busy machine must
    # not end the overlay mid-move (the loss tests keep the tolerant thresholds)
    emu = SunriseEmulator(EmulatorConfig(client_port=port, quality=SIMULATION, auto_overlay=True,
                                         restart_overlay=True, realtime_priority=RT_PRIORITY)).start()
    try:
        assert main(["--plugins", "iiwa", "iiwa", "status", "--host", "127.0.0.1", "--port", str(port),
                     "--seconds", "0.5", "--json"]) == 0
        st = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert st["connected"] and st["session_state"] != "IDLE" and len(st["measured_q"]) == 7
        goal = emu.plant.measured_q() + np.array([0.1, 0, 0, 0, 0, 0, -0.1])
        rc = main(["--plugins", "iiwa", "iiwa", "move", "--host", "127.0.0.1", "--port", str(port), "--to",
                   ",".join(f"{v:.6f}" for v in goal), "--velocity-scale", "0.5", "--acceleration-scale", "0.5",
                   "--rt-priority", str(RT_PRIORITY), "--receive-timeout", "1", "--json"])
        out = capsys.readouterr()
        assert rc == 0, out.err
        res = json.loads(out.out.strip().splitlines()[-1])
        assert res["goal_error_rad"] < 1e-3
    finally:
        emu.close()
