"""`cell emulate sunrise` against a client written the way KUKA's FRI Client SDK works.

The client below does what the SDK's ``UdpConnection`` / ``ClientApplication`` /
``LBRJointSineOverlayClient`` do, in Python: it binds its UDP port and ``connect()``s the socket
to controllerAddress:port (the same port number on both sides), blocks in ``recv`` for each
monitoring message, and answers it: commandedJointPosition while monitoring, the ipo in
COMMANDING_WAIT, and ``ipo + A·sin(φ)`` on A4 in COMMANDING_ACTIVE (φ advancing by
2π·f·sampleTime per message), resetting φ when the session becomes MONITORING_READY. IDLE
messages are not answered.

Against an emulator whose ipo followed the last command this client integrated its own offset
and ran away (VELOCITY_LIMIT within a second); against a controller whose ipo is the
position-hold setpoint it oscillates ±A about the hold. The test holds the sine for 30 s,
then forces an abort and checks that MONITORING_READY comes before the next COMMANDING_WAIT,
and finally stops the emulator with SIGTERM and checks that the blocking ``recv`` gets IDLE.
The socket timeout is a guard against a hanging test only. The emulator judges timing with its
``simulation`` profile: the subject here is what the messages mean, and a Python client thread
sharing the test process's GIL on a loaded 2-core machine can miss cycles (strict timing is
measured by ``benchmarks/bench_fri_loop.py`` and ``bench_fri_episodes.py``).
"""

from __future__ import annotations

import gc
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from cell.plugins.hardware.iiwa.codec import Codec
from cell.plugins.hardware.iiwa.fri_schema import COMMAND_MESSAGE_ID, SessionState

from iiwa_fixtures import RT_PRIORITY, free_udp_port

CONTROLLER = "127.0.0.2"
AMPLITUDE = 0.04   # rad, the SDK example's default
FREQUENCY = 0.25   # Hz, the SDK example's default
JOINT = 3          # A4
HOLD_S = 30.0


class SdkStyleClient:
    """The SDK's client loop on a connected UDP socket (see the module docstring)."""

    def __init__(self, port: int, controller: str, guard_timeout: float = 15.0) -> None:
        self.codec = Codec()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.connect((controller, port))
        self.sock.settimeout(guard_timeout)  # test guard only; the SDK blocks without a timeout
        self.state = SessionState.IDLE
        self.log: list[tuple[float, SessionState, np.ndarray, np.ndarray, np.ndarray]] = []
        """(monotonic s, state, ipo, commanded, measured) per monitoring message."""
        self.transitions: list[SessionState] = []
        self.jump: float | None = None
        """An extra A4 offset (rad) sent once in COMMANDING_ACTIVE (to force an abort)."""
        self.error: BaseException | None = None
        self.idle_received = 0
        self._phi = 0.0
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sdk-style-client", daemon=True)

    def start(self) -> "SdkStyleClient":
        self._thread.start()
        return self

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    # --- ClientApplication::step ------------------------------------------------------------

    def _run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        except (AttributeError, OSError):
            pass
        try:
            while not self._stop.is_set():
                data = self.sock.recv(2048)          # blocks, as the SDK's receive without timeout
                m = self.codec.decode("FRIMonitoringMessage", data)
                st = SessionState(m["connectionInfo"]["sessionState"])
                mon = m["monitorData"]
                ipo = np.array(((m.get("ipoData") or {}).get("jointPosition") or {}).get("value") or [np.nan] * 7)
                cmd = np.array(mon["commandedJointPosition"]["value"])
                self.log.append((time.monotonic(), st, ipo, cmd, np.array(mon["measuredJointPosition"]["value"])))
                if st != self.state:
                    self.on_state_change(self.state, st)
                    self.state = st
                if st == SessionState.IDLE:
                    self.idle_received += 1
                    if self.idle_received >= 3:
                        return                       # the application ends on the session's end
                    continue                         # nothing to send back in IDLE
                if st == SessionState.COMMANDING_ACTIVE:
                    q = self.command(ipo, m["connectionInfo"]["sendPeriod"] * 1e-3)
                elif st == SessionState.COMMANDING_WAIT:
                    q = ipo                          # waitForCommand
                else:
                    q = cmd                          # monitor
                self.sock.send(self._encode(m["header"]["sequenceCounter"], q))
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc

    def on_state_change(self, old: SessionState, new: SessionState) -> None:
        self.transitions.append(new)
        if new == SessionState.MONITORING_READY:
            self._phi = 0.0                          # the sine client's reset

    def command(self, ipo: np.ndarray, sample_time: float) -> np.ndarray:
        """LBRJointSineOverlayClient::command: ipo + A·sin(φ) on A4."""
        q = ipo.copy()
        q[JOINT] += AMPLITUDE * math.sin(self._phi)
        self._phi += 2.0 * math.pi * FREQUENCY * sample_time
        if self.jump is not None:
            q[JOINT] += self.jump
            self.jump = None
        return q

    def _encode(self, reflected: int, q: np.ndarray) -> bytes:
        msg = {"header": {"messageIdentifier": COMMAND_MESSAGE_ID, "sequenceCounter": self._seq,
                          "reflectedSequenceCounter": reflected},
               "commandData": {"jointPosition": {"value": [float(v) for v in q]}}}
        self._seq += 1
        return self.codec.encode("FRICommandMessage", msg)

    def wait(self, pred, timeout: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.error is not None:
                raise AssertionError(f"client failed: {self.error!r}")
            if pred():
                return True
            time.sleep(0.02)
        return False



def test_sdk_style_sine_overlay_holds_30_s_sees_ready_after_an_abort_and_idle_on_exit(tmp_path):
    port = free_udp_port()
    client = SdkStyleClient(port, CONTROLLER)
    log_path = tmp_path / "emulator.log"
    cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "iiwa", "emulate", "sunrise", "--port", str(port),
           "--controller-address", CONTROLLER, "--quality", "simulation", "--rt-priority", str(RT_PRIORITY), "--json"]
    old_switch, gc_was_enabled = sys.getswitchinterval(), gc.isenabled()
    proc = None
    try:
        sys.setswitchinterval(0.0005)  # the client thread gets the GIL soon after its datagram arrives
        gc.disable()                   # no collector pauses in the client's cycle (as the FRI loop process)
        with open(log_path, "w") as log_file:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log_file, text=True)
        deadline = time.monotonic() + 60.0
        line = ""
        while not line and time.monotonic() < deadline and proc.poll() is None:
            if select.select([proc.stdout], [], [], 0.5)[0]:
                line = proc.stdout.readline()
        assert line, f"no ready line (rc {proc.poll()}): {log_path.read_text()[-2000:]}"
        ready = json.loads(line)
        assert ready["fri"]["host"] == CONTROLLER and ready["fri"]["port"] == port  # the SDK's controller address
        client.start()

        # the main thread stays idle while the client streams (the client shares its GIL):
        # everything is recorded and checked at the end
        assert client.wait(lambda: client.state == SessionState.COMMANDING_ACTIVE, 15.0), client.transitions
        time.sleep(HOLD_S)
        n1, k = len(client.log), len(client.transitions)
        client.jump = 0.05  # a 10 rad/s step: the emulator aborts the overlay
        assert client.wait(lambda: client.transitions[k:].count(SessionState.COMMANDING_ACTIVE) >= 1, 10.0), \
            client.transitions
        time.sleep(1.0)
        assert client.state == SessionState.COMMANDING_ACTIVE

        # SIGTERM: the blocking receive gets IDLE messages, then the application ends
        proc.send_signal(signal.SIGTERM)
        client.join(20.0)
        assert client.error is None, f"no IDLE before silence: {client.error!r}"
        assert client.idle_received == 3 and client.state == SessionState.IDLE

        # the 30 s sine overlay for 30 s: no abort, A4 oscillates ±A about the hold
        n0 = next(i for i, e in enumerate(client.log) if e[1] == SessionState.COMMANDING_ACTIVE)
        hold = client.log[n0][2].copy()
        run = client.log[n0:n1]
        assert all(e[1] == SessionState.COMMANDING_ACTIVE for e in run), \
            f"the overlay ended: {client.transitions}; {log_path.read_text()[-2000:]}"
        assert run[-1][0] - run[0][0] >= HOLD_S - 0.5
        assert all(np.array_equal(e[2], hold) for e in run)                  # ipo: the hold position
        a4 = np.array([e[4][JOINT] for e in run]) - hold[JOINT]
        assert np.max(np.abs(a4)) <= AMPLITUDE + 0.003, np.max(np.abs(a4))   # no drift, no run-away
        assert np.max(a4) > 0.9 * AMPLITUDE and np.min(a4) < -0.9 * AMPLITUDE  # and it does oscillate
        others = np.array([np.delete(e[4] - hold, JOINT) for e in run])
        assert np.max(np.abs(others)) < 1e-3

        # after the abort: MONITORING_READY before the restarted COMMANDING_WAIT, and the new
        # hold is the last accepted command
        assert client.transitions[k:k + 3] == [SessionState.MONITORING_READY, SessionState.COMMANDING_WAIT,
                                               SessionState.COMMANDING_ACTIVE], client.transitions[k:]
        after = client.log[n1:]
        held = next(e[3] for e in after if e[1] == SessionState.MONITORING_READY)
        new_hold = next(e[2] for e in after if e[1] == SessionState.COMMANDING_WAIT)
        assert np.array_equal(new_hold, held)

        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, log_path.read_text()[-2000:]
        stopped = json.loads(out.strip().splitlines()[-1])
        assert stopped["event"] == "stopped" and stopped["state"] == "IDLE"
        aborts = [ln for ln in log_path.read_text().splitlines() if "aborted" in ln]
        assert stopped["errors"] == {"VELOCITY_LIMIT": 1}, (stopped, aborts)   # the forced abort only
        assert stopped["last_error"] == "VELOCITY_LIMIT"
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        client.close()
        sys.setswitchinterval(old_switch)
        if gc_was_enabled:
            gc.enable()
