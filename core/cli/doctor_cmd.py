"""``cell doctor``: check each configured device and say what is missing and how to fix it."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from cell.core.cli.common import plugin_options
from cell.core.cli.driver_open import open_driver
from cell.core.cli.output import emit_json, say
from cell.core.devices import DeviceCheck, check_hand_eye
from cell.core.errors import CellError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``doctor``."""
    p = sub.add_parser("doctor", parents=[plugin_options()],
                       help="check the configured driver's devices (arm, gripper, camera, calibration)",
                       description="Connect the driver's devices without moving anything and check that each is "
                                   "reachable, in the right state and calibrated; print what is missing and how to "
                                   "fix it. Exit 0 when every check passes, 1 otherwise.")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_doctor)


def generic_checks(driver: Any, plugin: str) -> list[DeviceCheck]:
    """Checks of a driver without its own ``doctor()``: connect, read the joints, capture one
    frame, and the hand-eye (when the config has one). Nothing moves."""
    out: list[DeviceCheck] = []
    try:
        driver.setup()
    except CellError as exc:
        return [DeviceCheck("arm", False, f"{type(exc).__name__}: {exc}", "check the connection and the config")]
    try:
        q = driver.joint_state().q
        out.append(DeviceCheck("arm", True, f"connected; joints {np.round(np.degrees(q), 1).tolist()} deg"))
    except CellError as exc:
        out.append(DeviceCheck("arm", False, str(exc), "check the arm's connection"))
    try:
        obs = driver.capture()
        k = obs.camera.intrinsics
        out.append(DeviceCheck("camera", True, f"{k.width}x{k.height} fx={k.fx:.1f} fy={k.fy:.1f}"
                                               + (" with depth" if obs.depth is not None else "")))
    except CellError as exc:
        out.append(DeviceCheck("camera", False, str(exc), "check the camera"))
    cfg = getattr(driver, "config", None)
    if cfg is not None and hasattr(cfg, "hand_eye"):
        if cfg.hand_eye is None and driver.simulated:
            out.append(DeviceCheck("calibration", True, f"simulated camera on its nominal mount ([{plugin}] hand_eye unset)"))
        else:
            T = None if cfg.hand_eye is None else np.asarray(cfg.hand_eye, dtype=np.float64).reshape(4, 4) \
                if len(cfg.hand_eye) == 16 else np.zeros((3, 3))
            out.append(check_hand_eye(T, f"[{plugin}] hand_eye"))
    return out


def cmd_doctor(args: argparse.Namespace) -> int:
    """Print the checks; exit 0 when all pass."""
    try:
        od = open_driver(args)
    except CellError as exc:
        checks = [DeviceCheck("driver", False, str(exc),
                              "name the driver: --plugins iiwa (or pybullet), or plugins = [...] in cell.toml")]
        plugin = None
    else:
        plugin = od.plugin
        doctor = getattr(od.driver, "doctor", None)
        try:
            checks = list(doctor()) if callable(doctor) else generic_checks(od.driver, od.plugin)
        finally:
            od.driver.close()
    ok = all(c.ok for c in checks)
    if args.json:
        emit_json({"ok": ok, "driver": plugin, "checks": [c.to_json() for c in checks]})
    else:
        for c in checks:
            say(f"[{'ok' if c.ok else 'FAIL'}] {c.name}: {c.detail}")
            if not c.ok and c.fix:
                say(f"       fix: {c.fix}")
        say("all checks passed" if ok else f"{sum(not c.ok for c in checks)} check(s) failed")
    return 0 if ok else 1
