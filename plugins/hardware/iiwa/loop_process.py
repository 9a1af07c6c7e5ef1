"""The FRI loop process: ``python -m cell.plugins.hardware.iiwa.loop_process SETTINGS_JSON``.

Started by :class:`~cell.plugins.hardware.iiwa.client.FriClient`, never by hand. It inherits
the bound UDP socket and the read end of the control pipe (their descriptors are in the
settings), attaches the shared block, rebuilds the safety guard from the settings, takes
SCHED_FIFO where the OS allows it and runs :class:`~cell.plugins.hardware.iiwa.loop.FriLoop`
until the driving process closes the pipe, exits, or the connection is lost. It imports only
numpy, the FRI modules and the guard: no torch, no simulator.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sys
from typing import Any

import numpy as np

from cell.core.data import JointLimits
from cell.core.safety.guard import SafetyGuard


def set_realtime(priority: int | None, what: str) -> bool:
    """Give the calling thread SCHED_FIFO ``priority`` if the OS allows it; False otherwise."""
    from cell.plugins.hardware.iiwa._log import get_logger
    if priority is None:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (AttributeError, OSError, PermissionError) as exc:
        get_logger(__name__).info("real-time scheduling not available", thread=what, error=str(exc))
        return False


def guard_settings(guard: SafetyGuard) -> dict[str, Any]:
    """What :func:`guard_from_settings` needs to rebuild ``guard`` in another process."""
    lim = guard.limits
    return {"names": list(lim.names), "lower": lim.lower.tolist(), "upper": lim.upper.tolist(),
            "velocity": lim.velocity.tolist(), "acceleration": lim.acceleration.tolist(),
            "position_margin": guard.position_margin, "velocity_scale": guard.velocity_scale,
            "acceleration_scale": guard.acceleration_scale, "velocity_tolerance": guard.velocity_tolerance,
            "acceleration_tolerance": guard.acceleration_tolerance, "start_tolerance": guard.start_tolerance,
            "interpolation": guard.interpolation}


def guard_from_settings(d: dict[str, Any]) -> SafetyGuard:
    lim = JointLimits(names=tuple(d["names"]), lower=np.array(d["lower"]), upper=np.array(d["upper"]),
                      velocity=np.array(d["velocity"]), acceleration=np.array(d["acceleration"]))
    return SafetyGuard(lim, position_margin=d["position_margin"], velocity_scale=d["velocity_scale"],
                       acceleration_scale=d["acceleration_scale"], velocity_tolerance=d["velocity_tolerance"],
                       acceleration_tolerance=d["acceleration_tolerance"], start_tolerance=d["start_tolerance"],
                       interpolation=d["interpolation"])


def _attach(name: str, layout: Any) -> Any:
    from cell.plugins.hardware.iiwa.link import SharedLink
    link = SharedLink(layout, name=name)
    try:  # the driving process owns the block: this process must not unlink it at exit
        from multiprocessing import resource_tracker
        resource_tracker.unregister(link.shm._name, "shared_memory")  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001
        pass
    return link


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    cfg = json.loads(args[0])
    os.dup2(2, 1)  # nothing on stdout: the driving process's stdout may be a JSON stream
    from cell.core.logs import configure_logging
    configure_logging(**cfg.get("logging", {"level": "warning"}))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the driving process, which stops us
    from cell.plugins.hardware.iiwa.link import I, Layout
    from cell.plugins.hardware.iiwa.loop import FriLoop, LoopSettings
    from cell.plugins.hardware.iiwa.streamer import JointStreamer
    layout = Layout(**cfg["layout"])
    link = _attach(cfg["shm"], layout)
    sock = socket.socket(fileno=cfg["socket_fd"])
    sock.setblocking(False)
    guard = guard_from_settings(cfg["guard"])
    streamer = JointStreamer(guard, n=layout.n)
    rt = set_realtime(cfg.get("realtime_priority"), "fri-loop")
    link.i[I.REALTIME] = 1 if rt else 0
    link.i[I.PID] = os.getpid()
    settings = LoopSettings(controller_host=cfg["controller_host"], controller_port=cfg.get("controller_port"),
                            receive_timeout=cfg.get("receive_timeout"), connect_timeout=cfg["connect_timeout"])
    loop = FriLoop(sock, cfg["control_fd"], link, streamer, settings, cfg.get("max_sequence_jump"))
    try:
        loop.run()
    finally:
        sock.close()
        link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
