"""Entry point of the ``iiwa`` plugin: the driver, its simulator oracle (a PyBullet emulator in
this process, or a separate emulator process's sim service) and the ``cell emulate sunrise`` /
``cell iiwa status|move`` commands."""

from __future__ import annotations

import argparse

from cell.core.hookspecs import hookimpl
from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register the FRI arm (+ gripper + camera) as the ``driver`` stage ``iiwa``."""
    registry.add("driver", "iiwa", IiwaDriver, IiwaConfig)


@hookimpl
def cell_make_oracle(driver):  # type: ignore[no-untyped-def]
    """A simulator oracle only when ``driver`` is an :class:`IiwaDriver` whose controller is a
    Sunrise emulator with the PyBullet plant: running in this process (loopback), or a separate
    process whose sim service the driver is connected to (``[iiwa] sim_port``). None for a real
    robot, a kinematic plant, or other drivers."""
    if not isinstance(driver, IiwaDriver):
        return None
    plant = driver.sim_plant()
    if plant is not None:
        from cell.plugins.hardware.iiwa.oracle import EmulatedCellOracle
        return EmulatedCellOracle(plant)
    if driver.sim is not None:
        from cell.plugins.hardware.iiwa.oracle import RemoteCellOracle
        return RemoteCellOracle(driver.sim)
    return None


@hookimpl
def cell_add_commands(subparsers):  # type: ignore[no-untyped-def]
    """``cell emulate sunrise`` and ``cell iiwa status|move``."""
    from cell.plugins.hardware.iiwa import commands

    emu = subparsers.add_parser("emulate", help="run a controller emulator on loopback")
    esub = emu.add_subparsers(dest="emulated", required=True)
    p = esub.add_parser("sunrise", help="KUKA Sunrise FRI controller side on 127.0.0.1",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--port", type=int, default=30200, help="the client's UDP port to send to")
    p.add_argument("--controller-address", default=None, metavar="A[:P]",
                   help="the emulated controller's address: send from and listen on loopback address A, UDP "
                        "port P (default: the same as --port, as an FRI Client SDK configured with the "
                        "controller's address expects), e.g. 127.0.0.2; unset: 127.0.0.1 and a port the OS "
                        "chooses")
    p.add_argument("--plant", choices=("kinematic", "pybullet"), default="kinematic")
    p.add_argument("--faults", default="", help="fault spec, e.g. drop=0.3 or delay=0.002,jitter=0.001,idle_at=5")
    p.add_argument("--period-ms", type=int, default=5, help="send period (ms)")
    p.add_argument("--multiplier", type=int, default=1, help="receive multiplier")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0 = until Ctrl-C)")
    p.add_argument("--no-auto-overlay", action="store_true", help="never start the overlay (monitoring only)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the emulator thread (0 = off)")
    p.add_argument("--quality", choices=("strict", "tolerant", "simulation"), default="strict",
                   help="quality thresholds: strict (our Sunrise assumptions), tolerant (a loaded machine), "
                        "simulation (timing barely judged)")
    p.add_argument("--sim-port", type=int, default=None,
                   help="pybullet plant: TCP port of the sim service (camera + oracle) on 127.0.0.1 "
                        "(default 30300; 0 = any free port, announced)")
    p.add_argument("--gripper-port", type=int, default=None,
                   help="pybullet plant: Modbus TCP port of the simulated Robotiq 2F-140 on 127.0.0.1 "
                        "(default 1502; 0 = any free port, announced)")
    p.add_argument("--json", action="store_true",
                   help="one JSON line when ready (the ports served) and one with the final statistics")
    p.set_defaults(func=commands.cmd_emulate)

    iiwa = subparsers.add_parser("iiwa", help="talk to a KUKA LBR iiwa over FRI (or the emulator)")
    isub = iiwa.add_subparsers(dest="iiwa_cmd", required=True)
    for name, helptext, fn in (("status", "session state, quality, joints, timing", commands.cmd_status),
                               ("move", "a TOPP-RA-timed joint move through the safety guard", commands.cmd_move)):
        q = isub.add_parser(name, help=helptext, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        q.add_argument("--host", required=True, help="controller address (127.0.0.1 = emulator)")
        q.add_argument("--port", type=int, default=30200, help="local UDP port")
        q.add_argument("--bind", default="", help="local interface (required for a real controller)")
        q.add_argument("--real", action="store_true", help="allow a non-loopback controller")
        q.add_argument("--json", action="store_true", help="one JSON object on stdout")
        q.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the FRI thread (0 = off)")
        if name == "status":
            q.add_argument("--seconds", type=float, default=2.0, help="how long to listen")
        else:
            q.add_argument("--to", required=True, help="goal joints q1,…,q7 (rad)")
            q.add_argument("--velocity-scale", type=float, default=0.1, help="fraction of the joint speed limits")
            q.add_argument("--acceleration-scale", type=float, default=0.1, help="fraction of the acceleration limits")
            q.add_argument("--overlay-timeout", type=float, default=30.0, help="s to wait for COMMANDING_ACTIVE")
            q.add_argument("--receive-timeout", type=float, default=0.0,
                           help="s of silence = connection lost (0: max(10 ms, 5 × send period))")
        q.set_defaults(func=fn)
