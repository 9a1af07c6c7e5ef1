"""``cell emulate sunrise`` and ``cell iiwa status|move`` (added by the ``iiwa`` plugin).

``emulate sunrise`` runs the controller emulator on 127.0.0.1; with ``--plant pybullet`` it also
serves the plant's simulated Robotiq over Modbus TCP (``--gripper-port``) and its camera and
oracle over the sim service (``--sim-port``), both on loopback, and announces the ports (a
``{"event": "ready", ...}`` line with ``--json``). ``status`` and ``move`` refuse a controller
that is not on loopback unless ``--real`` is given; ``move`` streams a TOPP-RA-timed joint move
through the safety guard.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from cell.core.cli.output import emit_json, err, say
from cell.core.errors import CellError, DriverFault, UsageError
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig, binds_every_interface, fri_address, \
    is_loopback


def _check_host(args: argparse.Namespace) -> str:
    """The controller address of ``--host``, after the rules for a real controller: a
    non-loopback host needs ``--real`` and ``--bind``; binding all interfaces needs ``--real``;
    FRI is IPv4 only."""
    host = fri_address(args.host, "--host")
    if args.bind:
        fri_address(args.bind, "--bind")
    if binds_every_interface(args.bind) and not args.real:
        raise UsageError(f"--bind {args.bind} listens on every interface: add --real, or bind the one interface "
                         f"that faces the controller")
    if not is_loopback(host) and not args.real:
        raise UsageError(f"{host} is not a loopback address: add --real to talk to a real controller "
                         f"(and --bind with this PC's KONI address)")
    if not is_loopback(host) and not args.bind:
        raise UsageError("a real controller needs --bind ADDRESS (this PC's address on the KONI network)")
    for what, port in (("--port", args.port),):
        if not 0 <= port <= 65535:
            raise UsageError(f"{what} {port} out of range")
    return host


DEFAULT_SIM_PORT = 30300
"""Default TCP port of the sim service of ``cell emulate sunrise --plant pybullet``."""
DEFAULT_GRIPPER_PORT = 1502
"""Default Modbus TCP port of its simulated Robotiq (502 is the standard one, but privileged)."""


def cmd_emulate(args: argparse.Namespace) -> int:
    """Run the Sunrise emulator in the foreground until Ctrl-C, SIGTERM or ``--seconds``."""
    from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, KinematicPlant, PyBulletPlant, SunriseEmulator, \
        parse_controller_address, parse_faults
    from cell.plugins.hardware.iiwa.emulator.quality import SIMULATION, TOLERANT, QualityThresholds
    if args.plant != "pybullet" and (args.sim_port is not None or args.gripper_port is not None):
        raise UsageError("--sim-port and --gripper-port serve the simulated camera, gripper and oracle: they need "
                         "--plant pybullet")
    sim_port = DEFAULT_SIM_PORT if args.sim_port is None else args.sim_port
    gripper_port = DEFAULT_GRIPPER_PORT if args.gripper_port is None else args.gripper_port
    for name, v in (("--port", args.port), ("--sim-port", sim_port), ("--gripper-port", gripper_port)):
        if not 0 <= v <= 65535:
            raise UsageError(f"{name} {v} out of range")
    quality = {"tolerant": TOLERANT, "simulation": SIMULATION}.get(args.quality, QualityThresholds())
    try:
        bind_host, bind_port = parse_controller_address(args.controller_address, args.port)
        cfg = EmulatorConfig(client_port=args.port, bind_host=bind_host, bind_port=bind_port,
                             send_period_ms=args.period_ms, receive_multiplier=args.multiplier,
                             faults=parse_faults(args.faults), auto_overlay=not args.no_auto_overlay,
                             restart_overlay=not args.no_auto_overlay, realtime_priority=args.rt_priority or None,
                             quality=quality)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    plant = PyBulletPlant() if args.plant == "pybullet" else KinematicPlant()
    periph = None
    if isinstance(plant, PyBulletPlant):
        from cell.plugins.hardware.iiwa.emulator.peripherals import EmulatorPeripherals
        try:
            periph = EmulatorPeripherals(plant, sim_port=sim_port, gripper_port=gripper_port,
                                         client_port=args.port).start()
        except BaseException:
            plant.close()
            raise
    emu = SunriseEmulator(cfg, plant)
    done = threading.Event()
    old = signal.signal(signal.SIGINT, lambda *_: done.set())
    old_term = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        try:
            emu.start()
        except OSError as exc:
            raise UsageError(str(exc)) from None
        if emu.address is None:  # start() binds the socket or raises
            raise RuntimeError("the Sunrise emulator started without an address")
        served: dict[str, Any] = periph.announce() if periph is not None else {"sim_service": None, "gripper": None}
        if args.json:
            emit_json({"event": "ready", "fri": {"host": emu.address[0], "port": emu.address[1],
                                                 "client_port": args.port, "period_ms": args.period_ms},
                       "plant": args.plant, "quality": args.quality, **served})
        else:
            say(f"Sunrise emulator on {emu.address[0]}:{emu.address[1]} → client 127.0.0.1:{args.port}, "
                f"{args.period_ms} ms, plant {args.plant}, quality {args.quality}; Ctrl-C to stop")
            if periph is not None:
                s, g = served["sim_service"], served["gripper"]
                say(f"sim service (camera, oracle) on {s['host']}:{s['port']}; Robotiq 2F-140 (Modbus TCP, unit "
                    f"{g['unit']}) on {g['host']}:{g['port']}")
                say(f"  cell run --plugins oracle-grounding,oracle-pose,iiwa --set iiwa.port={args.port} "
                    f"--set iiwa.sim_port={s['port']}")
            sys.stdout.flush()
        done.wait(args.seconds if args.seconds > 0 else None)
    finally:
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
        if periph is not None:
            periph.close()
        emu.close()
    stats: dict[str, Any] = {"sent": emu.stats.sent, "replies": emu.stats.replies, "missed": emu.stats.missed,
                             "late": emu.stats.late, "overruns": emu.stats.overruns, "errors": emu.stats.errors,
                             "latency": emu.stats.latency_percentiles(), "last_error": emu.last_error.name,
                             "state": emu.state.name}
    if args.json:
        emit_json({"event": "stopped", **stats})
    else:
        say(f"sent {stats['sent']}, replies {stats['replies']}, missed {stats['missed']}, errors {stats['errors']}, "
            f"latency p50 {stats['latency']['p50_ms']:.3f} ms p99 {stats['latency']['p99_ms']:.3f} ms")
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    """Listen for ``--seconds`` (answering like the SDK's default client: echo, never move) and
    report the loop's real state. Exit 0 only when valid datagrams arrived and the loop still
    ran at the end; 1 otherwise; 2 for bad arguments."""
    host = _check_host(args)
    if not (np.isfinite(args.seconds) and args.seconds > 0):
        raise UsageError(f"--seconds must be a positive time, got {args.seconds}")
    bind = args.bind or "127.0.0.1"
    try:
        client = FriClient(FriClientConfig(controller_host=host, bind_host=bind, port=args.port,
                                           connect_timeout=max(args.seconds, 1.0), receive_timeout=1.0,
                                           realtime_priority=args.rt_priority or None),
                           SafetyGuard(iiwa14_limits()))
        client.start()
    except CellError as exc:
        err(f"{type(exc).__name__}: {exc}")
        return 1
    interrupted = False
    try:
        connected = client.wait_connected(max(args.seconds, 1.0))
        if connected:
            deadline = time.monotonic() + args.seconds
            while time.monotonic() < deadline and client.running:
                time.sleep(0.05)
        out = client.status()
    except KeyboardInterrupt:
        interrupted = True
        out = client.status()
    finally:
        client.stop()
    ok = bool(out["connected"]) and bool(out["loop_alive"]) and not interrupted
    out.update({"host": host, "port": args.port, "ok": ok, "interrupted": interrupted})
    if args.json:
        emit_json(out)
    else:
        if not out["connected"]:
            say(f"no valid FRI monitoring message from {host} on UDP {bind}:{args.port}")
        else:
            ctl = out["controller"]
            say(f"session {out['session_state']}, quality {out['quality']}, safety {out['safety_state']}, "
                f"period {out['send_period_ms']} ms ×{out['receive_multiplier']}"
                + (f", controller {ctl[0]}:{ctl[1]}" if ctl else ""))
            say("measured q (rad): " + ", ".join(f"{v:.4f}" for v in (out["measured_q"] or [])))
            t = out["timing"]
            if "gap_p50_ms" in t:
                say(f"inter-arrival p50 {t['gap_p50_ms']:.3f} ms p99 {t['gap_p99_ms']:.3f} ms; processing "
                    f"p50 {t['processing_p50_ms']:.3f} ms p99 {t['processing_p99_ms']:.3f} ms")
        c = out["counters"]
        dropped = {k: v for k, v in c.items() if k not in ("received", "replies") and v}
        if out["foreign_datagrams"] or dropped:
            say(f"dropped: {out['foreign_datagrams']} from another endpoint, " +
                ", ".join(f"{v} {k}" for k, v in dropped.items()))
        if not out["loop_alive"]:
            say(f"the FRI loop ended: {out['lost']}")
        if out["last_error"]:
            say(f"last error: {out['last_error']}")
    return 0 if ok else 1


def _goal(text: str) -> np.ndarray:
    try:
        goal = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UsageError(f"--to needs 7 comma-separated numbers (rad), got {text!r}") from None
    if goal.shape != (7,):
        raise UsageError(f"--to needs 7 joint values, got {goal.shape[0]}")
    if not np.all(np.isfinite(goal)):
        raise UsageError(f"--to needs finite joint values (rad), got {text!r}")
    return goal


def cmd_move(args: argparse.Namespace) -> int:
    """Move to ``--to`` with a TOPP-RA-timed joint trajectory streamed through the guard. Exit 0
    when the goal was reached, 1 for a failed move (the arm holds), 2 for bad arguments."""
    from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver
    from cell.plugins.hardware.iiwa.timing import joint_move
    host = _check_host(args)
    goal = _goal(args.to)
    for name, v in (("--velocity-scale", args.velocity_scale), ("--acceleration-scale", args.acceleration_scale)):
        if not (np.isfinite(v) and 0 < v <= 1):
            raise UsageError(f"{name} must be in (0, 1], got {v}")
    for name, v in (("--overlay-timeout", args.overlay_timeout), ("--receive-timeout", args.receive_timeout)):
        if not (np.isfinite(v) and v >= 0) or (name == "--overlay-timeout" and v == 0):
            raise UsageError(f"{name} must be a positive time in s, got {v}")
    cfg = IiwaConfig(host=host, port=args.port, bind_host=args.bind, real=args.real, gripper="none", camera="none",
                     velocity_scale=args.velocity_scale, acceleration_scale=args.acceleration_scale,
                     overlay_timeout=args.overlay_timeout, realtime_priority=args.rt_priority,
                     receive_timeout=args.receive_timeout)
    drv = IiwaDriver(cfg)
    try:
        with drv:
            lim = drv.joint_limits
            if np.any(goal < lim.lower + drv.guard.position_margin) or np.any(goal > lim.upper - drv.guard.position_margin):
                raise UsageError("the goal is outside the joint limits less the guard's margin")
            from cell.plugins.hardware.iiwa.fri_schema import SessionState
            assert drv.client is not None
            if not drv.client.wait_for_state((SessionState.COMMANDING_ACTIVE,), args.overlay_timeout):
                s = drv.client.session
                raise DriverFault(f"the FRI overlay did not become active within {args.overlay_timeout:g} s (session "
                                  f"{s.state.name}, quality {s.quality.name})")
            dt = drv.client.session.command_period
            if not dt > 0:
                raise DriverFault("the controller declared no send period")
            q0 = drv.joint_state().q
            traj = joint_move(q0, goal, lim, velocity_scale=args.velocity_scale,
                              acceleration_scale=args.acceleration_scale, dt=dt)
            drv.execute(traj)
            q1 = drv.joint_state().q
            max_step = drv.last_job.max_step if drv.last_job is not None else None
    except UsageError:
        raise
    except KeyboardInterrupt:
        err("interrupted: the stream was aborted and the arm holds")
        return 1
    except CellError as exc:
        err(f"{type(exc).__name__}: {exc}")
        return 1
    res = {"duration_s": traj.duration, "goal_error_rad": float(np.max(np.abs(q1 - goal))), "q": q1.tolist(),
           "max_step_rad": max_step}
    if args.json:
        emit_json(res)
    else:
        say(f"moved in {res['duration_s']:.2f} s; goal error {res['goal_error_rad']:.2e} rad")
    return 0
