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

import numpy as np

from cell.core.cli.output import emit_json, err, say
from cell.core.errors import CellError, UsageError
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig, is_loopback


def _check_host(args: argparse.Namespace) -> str:
    host = "127.0.0.1" if args.host == "localhost" else args.host
    if not is_loopback(host) and not args.real:
        raise UsageError(f"{host} is not a loopback address: add --real to talk to a real controller "
                         f"(and --bind with this PC's KONI address)")
    if not is_loopback(host) and not args.bind:
        raise UsageError("a real controller needs --bind ADDRESS (this PC's address on the KONI network)")
    return host


DEFAULT_SIM_PORT = 30300
"""Default TCP port of the sim service of ``cell emulate sunrise --plant pybullet``."""
DEFAULT_GRIPPER_PORT = 1502
"""Default Modbus TCP port of its simulated Robotiq (502 is the standard one, but privileged)."""


def cmd_emulate(args: argparse.Namespace) -> int:
    """Run the Sunrise emulator in the foreground until Ctrl-C, SIGTERM or ``--seconds``."""
    from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, KinematicPlant, PyBulletPlant, SunriseEmulator, \
        parse_faults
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
        cfg = EmulatorConfig(client_port=args.port, send_period_ms=args.period_ms, receive_multiplier=args.multiplier,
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
        emu.start()
        served = periph.announce() if periph is not None else {"sim_service": None, "gripper": None}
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
    stats = {"sent": emu.stats.sent, "replies": emu.stats.replies, "missed": emu.stats.missed,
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
    """Listen for ``--seconds`` (answering like the SDK's default client: echo, never move)."""
    host = _check_host(args)
    bind = args.bind or "127.0.0.1"
    client = FriClient(FriClientConfig(controller_host=host, bind_host=bind, port=args.port,
                                       connect_timeout=max(args.seconds, 1.0), receive_timeout=1.0,
                                       realtime_priority=args.rt_priority or None),
                       SafetyGuard(iiwa14_limits()))
    try:
        client.start()
    except CellError as exc:
        err(str(exc))
        return 1
    try:
        connected = client.wait_connected(max(args.seconds, 1.0))
        if connected:
            time.sleep(args.seconds)
    finally:
        client.stop()
    s = client.session
    out = {"connected": connected, "host": host, "port": args.port, "session_state": s.state.name,
           "quality": s.quality.name, "safety_state": s.safety_state.name, "send_period_ms": s.send_period_ms,
           "receive_multiplier": s.receive_multiplier, "measured_q": s.measured_q,
           "counters": vars(s.counters), "foreign_datagrams": client.foreign, "timing": client.timing(),
           "lost": client.lost}
    if args.json:
        emit_json(out)
    else:
        if not connected:
            say(f"no FRI monitoring message from {host} on UDP {bind}:{args.port}")
        else:
            say(f"session {out['session_state']}, quality {out['quality']}, safety {out['safety_state']}, "
                f"period {out['send_period_ms']} ms ×{out['receive_multiplier']}")
            say("measured q (rad): " + ", ".join(f"{v:.4f}" for v in (s.measured_q or [])))
            t = out["timing"]
            if "gap_p50_ms" in t:
                say(f"inter-arrival p50 {t['gap_p50_ms']:.3f} ms p99 {t['gap_p99_ms']:.3f} ms; processing "
                    f"p50 {t['processing_p50_ms']:.3f} ms p99 {t['processing_p99_ms']:.3f} ms")
    return 0 if connected else 1


def cmd_move(args: argparse.Namespace) -> int:
    """Move to ``--to`` with a TOPP-RA-timed joint trajectory streamed through the guard."""
    from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver
    from cell.plugins.hardware.iiwa.timing import joint_move
    host = _check_host(args)
    try:
        goal = np.array([float(v) for v in args.to.split(",")])
    except ValueError:
        raise UsageError(f"--to needs 7 comma-separated numbers (rad), got {args.to!r}") from None
    if goal.shape != (7,):
        raise UsageError(f"--to needs 7 joint values, got {goal.shape[0]}")
    if not (0 < args.velocity_scale <= 1 and 0 < args.acceleration_scale <= 1):
        raise UsageError("--velocity-scale and --acceleration-scale must be in (0, 1]")
    cfg = IiwaConfig(host=host, port=args.port, bind_host=args.bind, real=args.real, gripper="none", camera="none",
                     velocity_scale=args.velocity_scale, acceleration_scale=args.acceleration_scale,
                     overlay_timeout=args.overlay_timeout, realtime_priority=args.rt_priority,
                     receive_timeout=args.receive_timeout)
    drv = IiwaDriver(cfg)
    try:
        with drv:
            q0 = drv.joint_state().q
            lim = drv.joint_limits
            if np.any(goal < lim.lower + drv.guard.position_margin) or np.any(goal > lim.upper - drv.guard.position_margin):
                raise UsageError("the goal is outside the joint limits less the guard's margin")
            from cell.plugins.hardware.iiwa.fri_schema import SessionState
            drv.client.wait_for_state((SessionState.COMMANDING_ACTIVE,), args.overlay_timeout)
            q0 = drv.joint_state().q
            traj = joint_move(q0, goal, lim, velocity_scale=args.velocity_scale,
                              acceleration_scale=args.acceleration_scale, dt=drv.client.session.command_period or 0.005)
            drv.execute(traj)
            q1 = drv.joint_state().q
    except UsageError:
        raise
    except CellError as exc:
        err(f"{type(exc).__name__}: {exc}")
        return 1
    res = {"duration_s": traj.duration, "goal_error_rad": float(np.max(np.abs(q1 - goal))), "q": q1.tolist(),
           "max_step_rad": drv.last_job.max_step if drv.last_job is not None else None}
    if args.json:
        emit_json(res)
    else:
        say(f"moved in {res['duration_s']:.2f} s; goal error {res['goal_error_rad']:.2e} rad")
    return 0
