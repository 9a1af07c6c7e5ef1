"""Emulators running in this process, by the client port they serve.

The ``iiwa`` driver uses this to find an in-process emulator's simulated plant (for the
gripper, the camera and the simulator oracle). Nothing here is reachable over the network: a
driver talking to a separate emulator process or to a real controller finds nothing (a
separate process serves its plant through :mod:`.peripherals` instead).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cell.plugins.hardware.iiwa.emulator.controller import SunriseEmulator

_lock = threading.Lock()
_running: dict[int, "SunriseEmulator"] = {}


def register(port: int, emulator: "SunriseEmulator") -> None:
    with _lock:
        _running[int(port)] = emulator


def unregister(port: int, emulator: "SunriseEmulator") -> None:
    with _lock:
        if _running.get(int(port)) is emulator:
            del _running[int(port)]


def find(client_port: int) -> "SunriseEmulator | None":
    """The running in-process emulator that sends to loopback ``client_port``, if any."""
    with _lock:
        return _running.get(int(client_port))
