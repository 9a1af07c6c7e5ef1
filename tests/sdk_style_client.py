"""A client written the way KUKA's FRI Client SDK works, run as its own program.

It does what the SDK's ``UdpConnection`` / ``ClientApplication`` / ``LBRJointSineOverlayClient``
do, in Python: it binds its UDP port and ``connect()``s the socket to controllerAddress:port (the
same port number on both sides), blocks in ``recv`` for each monitoring message, and answers it:
commandedJointPosition while monitoring, the ipo in COMMANDING_WAIT, and ``ipo + A·sin(φ)`` on A4
in COMMANDING_ACTIVE (φ advancing by 2π·f·sampleTime per message), resetting φ when the session
becomes MONITORING_READY. IDLE messages are not answered; the third one ends the application.

A program of its own, as the SDK's client is: it keeps its cycle whatever the test process does.
Usage: ``python sdk_style_client.py PORT CONTROLLER OUT_PREFIX [RT_PRIORITY]``. Each session
state change is printed as a JSON line; SIGUSR1 adds a 0.05 rad step to the next COMMANDING_ACTIVE
command (10 rad/s at 5 ms: the controller must abort). At the end it writes
``OUT_PREFIX.npz`` (per message: time, state, ipo, commanded, measured) and ``OUT_PREFIX.json``
(transitions, IDLE messages received, the message index where SIGUSR1 arrived, error).
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import socket
import sys
import time

import numpy as np

from cell.plugins.hardware.iiwa.codec import Codec
from cell.plugins.hardware.iiwa.fri_schema import COMMAND_MESSAGE_ID, SessionState

AMPLITUDE = 0.04   # rad, the SDK example's default
FREQUENCY = 0.25   # Hz, the SDK example's default
JOINT = 3          # A4
JUMP = 0.05        # rad


class SdkStyleClient:
    """The SDK's client loop on a connected UDP socket (see the module docstring)."""

    def __init__(self, port: int, controller: str, guard_timeout: float = 15.0) -> None:
        self.codec = Codec()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.connect((controller, port))
        self.sock.settimeout(guard_timeout)  # a guard against a hanging test; the SDK blocks without one
        self.state = SessionState.IDLE
        self.t: list[float] = []
        self.states: list[int] = []
        self.rows: list[np.ndarray] = []
        """(ipo, commanded, measured) per monitoring message."""
        self.transitions: list[str] = []
        self.idle_received = 0
        self.jump_at: int | None = None
        self._jump_pending = False
        self._phi = 0.0
        self._seq = 0

    def request_jump(self, *_: object) -> None:
        if self.jump_at is None:
            self.jump_at = len(self.t)
            self._jump_pending = True

    def run(self) -> None:
        """ClientApplication::step until the session ends (three IDLE messages)."""
        while True:
            data = self.sock.recv(2048)          # blocks, as the SDK's receive without timeout
            m = self.codec.decode("FRIMonitoringMessage", data)
            st = SessionState(m["connectionInfo"]["sessionState"])
            mon = m["monitorData"]
            ipo = np.array(((m.get("ipoData") or {}).get("jointPosition") or {}).get("value") or [np.nan] * 7)
            cmd = np.array(mon["commandedJointPosition"]["value"])
            self.t.append(time.monotonic())
            self.states.append(int(st))
            self.rows.append(np.stack([ipo, cmd, np.array(mon["measuredJointPosition"]["value"])]))
            if st != self.state:
                self.on_state_change(st)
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

    def on_state_change(self, new: SessionState) -> None:
        self.state = new
        self.transitions.append(new.name)
        if new == SessionState.MONITORING_READY:
            self._phi = 0.0                      # the sine client's reset
        print(json.dumps({"state": new.name, "n": len(self.t)}), flush=True)

    def command(self, ipo: np.ndarray, sample_time: float) -> np.ndarray:
        """LBRJointSineOverlayClient::command: ipo + A·sin(φ) on A4."""
        q = ipo.copy()
        q[JOINT] += AMPLITUDE * math.sin(self._phi)
        self._phi += 2.0 * math.pi * FREQUENCY * sample_time
        if self._jump_pending:
            q[JOINT] += JUMP
            self._jump_pending = False
        return q

    def _encode(self, reflected: int, q: np.ndarray) -> bytes:
        msg = {"header": {"messageIdentifier": COMMAND_MESSAGE_ID, "sequenceCounter": self._seq,
                          "reflectedSequenceCounter": reflected},
               "commandData": {"jointPosition": {"value": [float(v) for v in q]}}}
        self._seq += 1
        return self.codec.encode("FRICommandMessage", msg)


def main(argv: list[str]) -> int:
    port, controller, out = int(argv[0]), argv[1], argv[2]
    if len(argv) > 3:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(argv[3])))
        except (AttributeError, OSError):
            pass
    gc.disable()                                 # no collector pauses in the cycle
    client = SdkStyleClient(port, controller)
    signal.signal(signal.SIGUSR1, client.request_jump)
    print(json.dumps({"ready": True}), flush=True)
    error = None
    try:
        client.run()
    except Exception as exc:  # noqa: BLE001 - reported to the test
        error = repr(exc)
    rows = np.array(client.rows) if client.rows else np.zeros((0, 3, 7))
    np.savez(out + ".npz", t=np.array(client.t), state=np.array(client.states, dtype=np.int64), rows=rows)
    with open(out + ".json", "w") as f:
        json.dump({"transitions": client.transitions, "idle_received": client.idle_received,
                   "jump_at": client.jump_at, "error": error}, f)
    return 0 if error is None else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
