"""The adversarial cases against the project's own Sunrise emulator as the genuine controller:
the emulator plays the controller from a fixed endpoint (127.0.0.2, the client's port number,
as KUKA's SDK expects), the real FriClient answers it, and an attacker on the controller's
address but another port sends spoofed session states with a far setpoint, a far sequence
counter and mutated datagrams while a TOPP-RA move streams. The genuine session must not
notice: no emulator error, the move reaches its goal within 1e-3 rad at bounded steps, the
attacker hears nothing."""

from __future__ import annotations

import json
import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig
from cell.plugins.hardware.iiwa.fri_schema import SessionState
from cell.plugins.hardware.iiwa.timing import joint_move

from fri_peer import COMMANDING_ACTIVE, MONITORING_READY, Monitoring, Mutator
from iiwa_fixtures import RT_PRIORITY, free_udp_port

CONTROLLER = "127.0.0.2"


CELL = [sys.executable, "-c", "import sys; from cell.core.cli.main import main; sys.exit(main())"]


@pytest.fixture()
def session():  # type: ignore[no-untyped-def]
    """(client, emulator process, its ready line, attacker socket, port); the emulator's final
    statistics are checked by the test through :func:`_stop`."""
    port = free_udp_port()
    client = FriClient(FriClientConfig(controller_host=CONTROLLER, port=port, receive_timeout=2.0,
                                       realtime_priority=RT_PRIORITY), SafetyGuard(iiwa14_limits())).start()
    emu = subprocess.Popen([*CELL, "--plugins", "iiwa", "emulate", "sunrise", "--plant", "kinematic", "--port", str(port),
                            "--controller-address", CONTROLLER, "--quality", "tolerant", "--rt-priority",
                            str(RT_PRIORITY), "--seconds", "120", "--json"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind((CONTROLLER, 0))
    attacker.setblocking(False)
    try:
        assert select.select([emu.stdout], [], [], 60.0)[0], "the emulator did not start"
        ready = json.loads(emu.stdout.readline())
        assert ready["fri"]["host"] == CONTROLLER and ready["fri"]["port"] == port
        assert client.wait_for_state((SessionState.COMMANDING_ACTIVE,), 20.0), client.status()
        yield client, emu, attacker, port
    finally:
        attacker.close()
        if emu.poll() is None:
            emu.kill()
            emu.communicate()
        client.stop()


def _stop(emu: subprocess.Popen) -> dict:  # type: ignore[type-arg]
    emu.send_signal(signal.SIGINT)
    out, _ = emu.communicate(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def _spoofs(q: np.ndarray, seq: int) -> list[bytes]:
    far = tuple(q + np.array([0.5, 0, 0, 0, 0, 0, 0]))
    out = [Monitoring(seq=seq + 1, session_state=MONITORING_READY, measured=tuple(q), commanded=tuple(q)).encode(),
           Monitoring(seq=seq + 2, session_state=COMMANDING_ACTIVE, measured=tuple(q), commanded=tuple(q),
                      ipo=far).encode(),
           Monitoring(seq=seq + (1 << 30), session_state=COMMANDING_ACTIVE, measured=tuple(q), commanded=tuple(q),
                      ipo=tuple(q)).encode()]
    mut = Mutator(7)
    base = Monitoring(seq=seq + 3, session_state=COMMANDING_ACTIVE, measured=tuple(q), commanded=tuple(q),
                      ipo=tuple(q))
    out += [mut.mutate(base) for _ in range(300)]
    return out


def test_the_genuine_session_survives_a_spoofer_while_a_move_streams(session):  # type: ignore[no-untyped-def]
    client, emu, attacker, port = session
    s = client.session
    assert client.status()["controller"] == [CONTROLLER, port]
    q0 = np.array(s.measured_q)
    goal = q0 + np.array([0.3, -0.2, 0.2, 0.25, -0.2, 0.2, 0.3])
    stream = client.guard.check_trajectory(joint_move(q0, goal, iiwa14_limits(), velocity_scale=0.3,
                                                      acceleration_scale=0.3, dt=s.command_period),
                                           dt=s.command_period, q_start=q0)
    job = client.submit(stream)
    spoofs = _spoofs(q0, s.monitor_seq)
    for k, data in enumerate(spoofs):
        attacker.sendto(data, ("127.0.0.1", port))
        if k % 10 == 9:
            time.sleep(0.005)
    assert job.wait(60.0) and job.error is None, job.error
    time.sleep(0.3)
    st = client.status()
    assert st["loop_alive"] and st["session_state"] == "COMMANDING_ACTIVE"
    assert st["foreign_datagrams"] >= len(spoofs)
    assert np.max(np.abs(np.array(client.session.measured_q) - goal)) < 1e-3
    assert st["max_step_ratio"] <= 1.0
    with pytest.raises(BlockingIOError):
        attacker.recvfrom(2048)  # not one reply went to the attacker
    stats = _stop(emu)
    assert stats["event"] == "stopped" and stats["errors"] == {}, stats
    assert stats["state"] == "IDLE" and stats["replies"] > 0
