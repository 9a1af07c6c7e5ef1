"""The Sunrise emulator on real loopback sockets: the session walk, quality, distinct error
codes of its checks, fault injection (30 % loss aborts the overlay with the arm holding,
safety stop, sudden IDLE, delay without throttling), foreign datagrams, loopback-only binding,
a short timing run, the ipo as the hold position, MONITORING_READY before every overlay
(re)start, IDLE messages when the emulator stops, and ``--controller-address``."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from cell.core.errors import DriverFault, UsageError
from cell.plugins.hardware.iiwa import codec
from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, ErrorCode, FaultConfig, parse_faults
from cell.plugins.hardware.iiwa.fri_schema import COMMAND_MESSAGE_ID, ConnectionQuality, SessionState

from iiwa_fixtures import commanding, free_udp_port, fri_pair, make_pair, restore_logging, sunrise  # noqa: F401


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
    assert job.max_step <= float(np.max(client.guard.v_max)) * 0.005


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



def test_cli_status_and_move_against_the_emulator(capsys, restore_logging):
    import json

    from cell.core.cli.main import main
    from cell.plugins.hardware.iiwa.emulator import SunriseEmulator
    from iiwa_fixtures import RT_PRIORITY
    port = free_udp_port()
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


# --- ipo, overlay (re)start, stop, controller address, delay -------------------------------------

def _msg_q(m, block, field):
    return np.array(((m.get(block) or {}).get(field) or {}).get("value") or [np.nan] * 7)


class _EchoClient:
    """A plain raw-socket client on its own thread: echoes commandedJointPosition while
    monitoring and the ipo in COMMANDING_WAIT; in COMMANDING_ACTIVE it sends ``ipo + offset(k)``
    (``offset``: k-th active cycle → 7 offsets, rad; default zero). ``jump``: an extra offset
    sent once. Records every message as (monotonic s, state, ipo, commanded, measured)."""

    def __init__(self, sock, emu_address, offset=None):
        import threading
        self.sock, self.addr, self.offset = sock, emu_address, offset
        self.log = []
        self.jump = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._k = 0

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)

    def _run(self):
        import os
        from iiwa_fixtures import RT_PRIORITY
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        except (AttributeError, OSError):
            pass
        seq = 0
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data = self.sock.recv(2048)
            except OSError:
                continue
            m = codec.decode_monitoring(data)
            st = SessionState(m["connectionInfo"]["sessionState"])
            ipo, cmd = _msg_q(m, "ipoData", "jointPosition"), _msg_q(m, "monitorData", "commandedJointPosition")
            self.log.append((time.monotonic(), st, ipo, cmd, _msg_q(m, "monitorData", "measuredJointPosition")))
            if st == SessionState.IDLE:
                continue
            if st == SessionState.COMMANDING_ACTIVE:
                q = ipo + (self.offset(self._k) if self.offset is not None else 0.0)
                self._k += 1
                if self.jump is not None:
                    q, self.jump = q + self.jump, None
            else:
                self._k = 0
                q = ipo if st == SessionState.COMMANDING_WAIT else cmd
            self.sock.sendto(_cmd(seq, m["header"]["sequenceCounter"], q), self.addr)
            seq += 1

    def states(self):
        return [st for _, st, *_ in self.log]

    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(self):
                return True
            time.sleep(0.01)
        return False


def _runs(states):
    """Consecutive runs of equal states: [(state, count), ...]."""
    out = []
    for st in states:
        if out and out[-1][0] == st:
            out[-1][1] += 1
        else:
            out.append([st, 1])
    return [tuple(r) for r in out]


def _raw_emulator(**kw):
    from cell.plugins.hardware.iiwa.emulator import SunriseEmulator
    from iiwa_fixtures import RT_PRIORITY, TEST_QUALITY
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    cfg = dict(client_port=sock.getsockname()[1], quality=TEST_QUALITY, realtime_priority=RT_PRIORITY)
    cfg.update(kw)
    return SunriseEmulator(EmulatorConfig(**cfg)).start(), sock


def test_ipo_is_the_hold_position_and_a_reset_moves_the_hold():
    """ipo stays at the position held when the overlay started while commandedJointPosition
    follows the client (ipo + offset); after a simulation reset the overlay restarts, after
    MONITORING_READY messages, holding the new measured position."""
    ramp = np.array([0, 0, 0, 1e-4, 0, 0, 0])  # 0.02 rad/s on A4: ipo + k·1e-4
    emu, sock = _raw_emulator(auto_overlay=True)
    try:
        with _EchoClient(sock, emu.address, offset=lambda k: ramp * min(k, 200)) as c:
            assert c.wait(lambda c: c.states().count(SessionState.COMMANDING_ACTIVE) > 250, 10), emu.events
            act = [e for e in c.log if e[1] == SessionState.COMMANDING_ACTIVE]
            hold = act[0][2]
            assert all(np.array_equal(e[2], hold) for e in act)               # the ipo does not move
            assert act[-1][3][3] == pytest.approx(hold[3] + 0.02, abs=2e-4)   # the command did
            assert np.allclose(act[-1][4], hold + ramp * 200, atol=1e-3)      # and so did the arm
            assert not emu.stats.errors, emu.events
            new_q = emu.plant.measured_q() + np.array([0.1, 0, 0, 0, 0, 0, 0])
            n = len(c.log)
            emu.plant.call(lambda p: p.reset(new_q))
            assert c.wait(lambda c: SessionState.COMMANDING_ACTIVE in c.states()[n + 5:], 10), emu.events
            after = c.log[n:]
            runs = _runs([e[1] for e in after])
            if runs[0][0] == SessionState.COMMANDING_ACTIVE:  # sent before the reset ran
                runs = runs[1:]
            assert runs[0][0] == SessionState.MONITORING_READY and runs[0][1] >= emu.config.ready_messages, runs
            assert runs[1][0] == SessionState.COMMANDING_WAIT, runs
            new_hold = next(e[2] for e in after if e[1] == SessionState.COMMANDING_WAIT)
            assert np.allclose(new_hold, new_q, atol=1e-4)                    # the new hold: measured
        assert not emu.stats.errors, emu.events
    finally:
        emu.close()
        sock.close()


def test_restart_after_an_abort_sends_monitoring_ready_first():
    emu, sock = _raw_emulator(auto_overlay=True, restart_overlay=True)
    try:
        with _EchoClient(sock, emu.address) as c:
            assert c.wait(lambda c: c.states().count(SessionState.COMMANDING_ACTIVE) > 20, 10), emu.events
            n = len(c.log)
            c.jump = np.array([0, 0, 0, 0.05, 0, 0, 0])  # 10 rad/s in one cycle
            assert c.wait(lambda c: SessionState.COMMANDING_ACTIVE in c.states()[n + 30:], 10), emu.events
            assert emu.last_error == ErrorCode.VELOCITY_LIMIT
            after = c.log[n:]
            runs = _runs([e[1] for e in after])
            assert [r[0] for r in runs[:4]] == [SessionState.COMMANDING_ACTIVE, SessionState.MONITORING_READY,
                                                 SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE], runs
            assert runs[1][1] >= emu.config.ready_messages
            ready = [e[0] for e in after if e[1] == SessionState.MONITORING_READY]
            wait0 = next(e[0] for e in after if e[1] == SessionState.COMMANDING_WAIT)
            assert wait0 - ready[0] >= emu.config.overlay_delay - 0.02     # the app's restart delay
            held = next(e[3] for e in after if e[1] == SessionState.MONITORING_READY)
            assert np.array_equal(next(e[2] for e in after if e[1] == SessionState.COMMANDING_WAIT), held)
    finally:
        emu.close()
        sock.close()


def test_explicit_start_waits_for_monitoring_ready_messages():
    emu, sock = _raw_emulator()
    try:
        with _EchoClient(sock, emu.address) as c:
            assert emu.wait_for_state(SessionState.MONITORING_READY, 5), emu.events
            emu.start_overlay()
            assert c.wait(lambda c: SessionState.COMMANDING_ACTIVE in c.states(), 5), emu.events
            runs = _runs(c.states())
            i = [r[0] for r in runs].index(SessionState.COMMANDING_WAIT)
            assert runs[i - 1][0] == SessionState.MONITORING_READY and runs[i - 1][1] >= emu.config.ready_messages
            emu.stop_overlay()
            assert emu.wait_for_state(SessionState.MONITORING_READY, 2)
            emu.close_session()
            assert emu.wait_for_state(SessionState.IDLE, 2)
            emu.start_overlay()                                           # refused in IDLE
            time.sleep(0.1)
            assert emu.state == SessionState.IDLE and ("start_refused", "IDLE") in [(k, d) for _, k, d in emu.events]
    finally:
        emu.close()
        sock.close()


@pytest.mark.parametrize("when", ["commanding", "closed"])
def test_stop_sends_idle_messages_before_going_silent(when):
    emu, sock = _raw_emulator(auto_overlay=True)
    try:
        with _EchoClient(sock, emu.address) as c:
            assert c.wait(lambda c: SessionState.COMMANDING_ACTIVE in c.states(), 10), emu.events
            if when == "closed":
                emu.close_session()
                assert c.wait(lambda c: c.states()[-3:] == [SessionState.IDLE] * 3, 2)
            n = len(c.log)
            emu.stop()                            # returns once the IDLE messages are out
            time.sleep(0.3)
        states = c.states()
        if when == "commanding":
            assert states[-emu.config.idle_messages:] == [SessionState.IDLE] * emu.config.idle_messages
            assert SessionState.IDLE not in states[:-emu.config.idle_messages]
            assert "SESSION_CLOSED" not in emu.stats.errors   # stopping is not a client error
        else:
            assert len(states) == n               # already closed: nothing more is sent
        assert emu.state == SessionState.IDLE
        sock.settimeout(0.2)
        with pytest.raises(socket.timeout):
            sock.recv(2048)                        # and then silence
    finally:
        emu.close()
        sock.close()


def test_delay_adds_latency_without_throttling():
    """delay = 20 ms (4 periods): the emulator still sends at 200 Hz, and the reply latency it
    measures grows by about the delay; the IDLE messages on stop still go out (delayed)."""
    p50, rates = {}, {}
    for delay in (0.0, 0.02):
        emu, sock = _raw_emulator(faults=FaultConfig(delay=delay))
        try:
            with _EchoClient(sock, emu.address) as c:
                time.sleep(0.5)
                t0, n0, l0 = time.monotonic(), emu.stats.sent, len(emu.stats.latencies)
                time.sleep(1.0)
                t1, n1 = time.monotonic(), emu.stats.sent
                rates[delay] = (n1 - n0) / (t1 - t0)
                p50[delay] = float(np.median(emu.stats.latencies[l0:]))
                emu.stop()
                time.sleep(delay + 0.1)
            assert c.states()[-emu.config.idle_messages:] == [SessionState.IDLE] * emu.config.idle_messages
        finally:
            emu.close()
            sock.close()
    # a send path that waited out the delay would fall to 1 / (5 ms + 20 ms) = 40 Hz; a loaded
    # 2-core machine makes the emulator miss a few cycles of its own (191 Hz seen), hence 10 %
    for delay, rate in rates.items():
        assert rate == pytest.approx(200.0, rel=0.10), rates
    assert p50[0.02] - p50[0.0] == pytest.approx(0.02, abs=0.003), p50


def test_controller_address_parsing_and_checks():
    from cell.plugins.hardware.iiwa.emulator import parse_controller_address
    assert parse_controller_address(None, 30200) == ("127.0.0.1", 0)
    assert parse_controller_address("127.0.0.2", 30200) == ("127.0.0.2", 30200)
    assert parse_controller_address("127.0.0.3:30201", 30200) == ("127.0.0.3", 30201)
    for bad in ("192.170.10.2", "0.0.0.0", "127.0.0.2:x", "127.0.0.2:70000"):
        with pytest.raises(ValueError):
            parse_controller_address(bad, 30200)
    with pytest.raises(ValueError):  # the client's own address and port
        EmulatorConfig(client_port=30200, bind_host="127.0.0.1", bind_port=30200)
    from cell.plugins.hardware.iiwa.emulator import SunriseEmulator
    wild = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    wild.bind(("0.0.0.0", 0))  # as the SDK's UdpConnection binds: port P on every local address
    try:
        port = wild.getsockname()[1]
        with pytest.raises(OSError, match="0.0.0.0"):
            SunriseEmulator(EmulatorConfig(client_port=port, bind_host="127.0.0.2", bind_port=port)).start()
    finally:
        wild.close()


def test_cli_refuses_a_non_loopback_controller_address(capsys, restore_logging):
    from cell.core.cli.main import main
    assert main(["--plugins", "iiwa", "emulate", "sunrise", "--controller-address", "192.170.10.2",
                 "--seconds", "0.1"]) == 2
    assert "loopback" in capsys.readouterr().err


def _cli_emulator(port, log_path, *extra):
    import subprocess
    import sys
    from iiwa_fixtures import RT_PRIORITY
    cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "iiwa", "emulate", "sunrise", "--port", str(port),
           "--controller-address", "127.0.0.2", "--quality", "tolerant", "--rt-priority", str(RT_PRIORITY), "--json",
           *extra]
    with open(log_path, "w") as log_file:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log_file, text=True)


def _ready_line(proc, log_path, timeout=60.0):
    import json
    import select
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            return json.loads(proc.stdout.readline())
    raise AssertionError(f"no ready line (rc {proc.poll()}): {log_path.read_text()[-2000:]}")


@pytest.mark.parametrize("how", ["seconds", "sigterm", "sigint"])
def test_cli_controller_address_and_idle_on_exit(how, tmp_path):
    """``--controller-address 127.0.0.2``: the emulator sends from 127.0.0.2:P (P = --port) to a
    client that binds 127.0.0.1:P and ``connect()``s to 127.0.0.2:P, as the FRI Client SDK
    does; when it ends (``--seconds``, SIGTERM, SIGINT) the client receives IDLE messages."""
    import json
    import signal
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.connect(("127.0.0.2", port))
    sock.settimeout(15.0)  # a guard only: the emulator's IDLE messages end the loop
    log_path = tmp_path / "emulator.log"
    proc = _cli_emulator(port, log_path, *(["--seconds", "2"] if how == "seconds" else []))
    try:
        ready = _ready_line(proc, log_path)
        assert ready["event"] == "ready" and ready["fri"]["host"] == "127.0.0.2" and ready["fri"]["port"] == port
        states, seq, signalled = [], 0, False
        t0 = time.monotonic()
        while states[-3:] != [SessionState.IDLE] * 3:
            m = codec.decode_monitoring(sock.recv(2048))      # connected: only 127.0.0.2:port gets through
            st = SessionState(m["connectionInfo"]["sessionState"])
            states.append(st)
            if st != SessionState.IDLE:
                commanding = st in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE)
                q = _msg_q(m, "ipoData", "jointPosition") if commanding else \
                    _msg_q(m, "monitorData", "commandedJointPosition")
                sock.send(_cmd(seq, m["header"]["sequenceCounter"], q))
                seq += 1
            if how != "seconds" and not signalled and time.monotonic() - t0 > 1.0:
                proc.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGINT)
                signalled = True
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, log_path.read_text()[-2000:]
        stopped = json.loads(out.strip().splitlines()[-1])
        assert stopped["event"] == "stopped" and stopped["state"] == "IDLE" and stopped["replies"] > 100
        assert not stopped["errors"], stopped
        assert SessionState.COMMANDING_ACTIVE in states and states[-3:] == [SessionState.IDLE] * 3
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        sock.close()
