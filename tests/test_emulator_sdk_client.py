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
The client is a program of its own (``tests/sdk_style_client.py``), as the SDK's client is, so
the test process cannot stall its cycle. The socket timeout is a guard against a hanging test
only. The emulator judges timing with its ``simulation`` profile: the subject here is what the
messages mean (strict timing is measured by ``benchmarks/bench_fri_loop.py`` and
``bench_fri_episodes.py``).
"""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from cell.plugins.hardware.iiwa.fri_schema import SessionState

from iiwa_fixtures import RT_PRIORITY, free_udp_port

CONTROLLER = "127.0.0.2"
AMPLITUDE = 0.04   # rad, the client's sine amplitude (the SDK example's default)
JOINT = 3          # A4
HOLD_S = 30.0
CLIENT = Path(__file__).with_name("sdk_style_client.py")


class Lines:
    """The JSON lines a child process prints, collected by a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.items: list[dict] = []
        self._proc = proc
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            line = line.strip()
            if line.startswith("{"):
                self.items.append(json.loads(line))

    def states(self) -> list[str]:
        return [d["state"] for d in self.items if "state" in d]

    def wait(self, pred, timeout: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            if self._proc.poll() is not None and not self._thread.is_alive():
                return bool(pred())
            time.sleep(0.02)
        return False


def test_sdk_style_sine_overlay_holds_30_s_sees_ready_after_an_abort_and_idle_on_exit(tmp_path):
    port = free_udp_port()
    log_path = tmp_path / "emulator.log"
    out = str(tmp_path / "client")
    cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "iiwa", "emulate", "sunrise", "--port", str(port),
           "--controller-address", CONTROLLER, "--quality", "simulation", "--rt-priority", str(RT_PRIORITY), "--json"]
    proc = client = None
    try:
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
        client = subprocess.Popen([sys.executable, str(CLIENT), str(port), CONTROLLER, out, str(RT_PRIORITY)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = Lines(client)
        assert lines.wait(lambda: "COMMANDING_ACTIVE" in lines.states(), 30.0), (lines.items, client.poll())
        time.sleep(HOLD_S)
        k = len(lines.states())
        client.send_signal(signal.SIGUSR1)  # a 10 rad/s step: the emulator aborts the overlay
        assert lines.wait(lambda: lines.states()[k:].count("COMMANDING_ACTIVE") >= 1, 10.0), lines.states()
        time.sleep(1.0)
        assert lines.states()[-1] == "COMMANDING_ACTIVE", lines.states()

        # SIGTERM: the blocking receive gets IDLE messages, then the application ends
        proc.send_signal(signal.SIGTERM)
        _, err = client.communicate(timeout=30)
        summary = json.loads(Path(out + ".json").read_text())
        assert client.returncode == 0 and summary["error"] is None, f"no IDLE before silence: {summary}; {err[-2000:]}"
        assert summary["idle_received"] == 3 and summary["transitions"][-1] == "IDLE"
        rec = np.load(out + ".npz")
        t, state, rows = rec["t"], rec["state"], rec["rows"]
        n1 = summary["jump_at"]
        assert n1 is not None

        # the sine overlay for 30 s: no abort, A4 oscillates ±A about the hold
        n0 = int(np.argmax(state == int(SessionState.COMMANDING_ACTIVE)))
        hold = rows[n0, 0].copy()
        run = slice(n0, n1)
        assert np.all(state[run] == int(SessionState.COMMANDING_ACTIVE)), \
            f"the overlay ended: {summary['transitions']}; {log_path.read_text()[-2000:]}"
        assert t[n1 - 1] - t[n0] >= HOLD_S - 0.5
        assert np.all(rows[run, 0] == hold)                                   # ipo: the hold position
        a4 = rows[run, 2, JOINT] - hold[JOINT]
        assert np.max(np.abs(a4)) <= AMPLITUDE + 0.003, np.max(np.abs(a4))   # no drift, no run-away
        assert np.max(a4) > 0.9 * AMPLITUDE and np.min(a4) < -0.9 * AMPLITUDE  # and it does oscillate
        others = np.delete(rows[run, 2] - hold, JOINT, axis=1)
        assert np.max(np.abs(others)) < 1e-3

        # after the abort: MONITORING_READY before the restarted COMMANDING_WAIT, and the new
        # hold is the last accepted command
        after = lines.states()[k:k + 3]
        assert after == ["MONITORING_READY", "COMMANDING_WAIT", "COMMANDING_ACTIVE"], lines.states()[k:]
        st_after = state[n1:]
        ready_i = n1 + int(np.argmax(st_after == int(SessionState.MONITORING_READY)))
        wait_i = n1 + int(np.argmax(st_after == int(SessionState.COMMANDING_WAIT)))
        assert np.array_equal(rows[wait_i, 0], rows[ready_i, 1])

        out_text, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, log_path.read_text()[-2000:]
        stopped = json.loads(out_text.strip().splitlines()[-1])
        assert stopped["event"] == "stopped" and stopped["state"] == "IDLE"
        aborts = [ln for ln in log_path.read_text().splitlines() if "aborted" in ln]
        assert stopped["errors"] == {"VELOCITY_LIMIT": 1}, (stopped, aborts)   # the forced abort only
        assert stopped["last_error"] == "VELOCITY_LIMIT"
    finally:
        for p in (client, proc):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
