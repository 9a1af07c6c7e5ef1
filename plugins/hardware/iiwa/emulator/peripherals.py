"""What a separate ``cell emulate sunrise --plant pybullet`` process serves besides FRI: its
simulated plant's peripherals on loopback sockets, so that a driver in another process can use
them as it would use the real ones.

* **Gripper**: the plant's 2F-140 as a Robotiq behind a Modbus TCP server
  (:class:`~cell.plugins.hardware.robotiq.modbus.ModbusTcpServer`, unit 9, the register map of
  :mod:`cell.plugins.hardware.robotiq.registers`); :class:`SimRobotiq` is the register model.
  The ``robotiq`` driver talks to it with ``transport = "tcp"``.
* **Camera and oracle**: the *sim service* (:mod:`cell.plugins.hardware.iiwa.simservice`):
  the D435i frames rendered at the simulated arm's pose, and the privileged simulator state
  (scene reset, task, true boxes and poses, verification) through the same
  :class:`~cell.plugins.hardware.iiwa.oracle.EmulatedCellOracle` an in-process emulator uses.

Everything that touches PyBullet runs on the emulator thread between two FRI cycles
(:meth:`Plant.call`); the servers' own threads only answer from cached state or wait.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import numpy as np
import structlog

from cell.plugins.hardware.iiwa.emulator.plant import PyBulletPlant
from cell.plugins.hardware.robotiq import registers as reg
from cell.plugins.hardware.robotiq.gripper import RobotiqConfig

log = structlog.get_logger(__name__)


class SimRobotiq:
    """A Robotiq register model (:class:`~cell.plugins.hardware.robotiq.modbus.RegisterModel`)
    backed by the plant's simulated 2F-140.

    Writing the request registers behaves as the manual says: ``rACT`` 0 resets, 0 → 1 starts
    an activation that completes after ``activation_time`` s (the simulated fingers do not
    sweep their stroke as the real ones do); ``rGTO`` with a new position request starts a
    motion, run on the emulator thread by ``PyBulletRobot.move_gripper`` (the arm holds
    meanwhile). Until it ends the status reports ``gOBJ`` = 0 (moving); afterwards 2 / 1 when
    the fingers stopped on something while closing / opening, 3 at the requested position, and
    ``gPO`` the measured opening. A request before activation sets fault 0x07 (0x05 during it),
    as the real gripper. Counts ↔ SI follow ``counts`` (a :class:`RobotiqConfig`; default
    0 = open … 255 = closed over the 140 mm stroke, the driver's default). A motion cannot be
    stopped half-way (clearing ``rGTO`` takes effect at its end). A simulation failure during a
    motion reports fault 0x0C (internal fault)."""

    def __init__(self, plant: PyBulletPlant, *, activation_time: float = 0.2, counts: RobotiqConfig | None = None,
                 move_timeout: float = 120.0) -> None:
        self.plant = plant
        self.counts = counts or RobotiqConfig()
        self.activation_time = float(activation_time)
        self.move_timeout = float(move_timeout)
        self.request = reg.Request()
        self._lock = threading.Lock()
        self._gsta = reg.GSTA_RESET
        self._gobj = reg.GOBJ_MOVING
        self._gflt = 0
        self._gpo = self.counts.width_to_count(plant.call(lambda p: p.world.robot.gripper_width()))
        self._moving = False
        self._gen = 0
        self._t_act = 0.0
        self.moves = 0
        self._jobs: "queue.SimpleQueue[tuple[int, float, float, float] | None]" = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._run, name="sim-robotiq", daemon=True)
        self._worker.start()

    # --- RegisterModel ----------------------------------------------------------------------------
    def status_registers(self) -> list[int]:
        with self._lock:
            return self._status().registers()

    def request_registers(self) -> list[int]:
        with self._lock:
            return self.request.registers()

    def write_request(self, regs: list[int]) -> None:
        with self._lock:
            self._advance()
            old, new = self.request, reg.Request.from_registers(regs)
            self.request = new
            if not new.act:
                self._gsta, self._gflt = reg.GSTA_RESET, 0
                return
            if self._gsta == reg.GSTA_RESET:
                self._gsta, self._t_act, self._gflt = reg.GSTA_ACTIVATING, time.monotonic(), 0
            if not new.gto:
                return
            if self._gsta == reg.GSTA_ACTIVATING:
                self._gflt = 0x05
                return
            if self._gsta != reg.GSTA_ACTIVE:
                self._gflt = 0x07
                return
            if self._gflt in reg.MAJOR_FAULTS:
                return
            if not old.gto or new.position != old.position or abs(self._gpo - new.position) > 0.5:
                if self._gflt in (0x05, 0x07):
                    self._gflt = 0
                self._gen += 1
                self._moving, self._gobj = True, reg.GOBJ_MOVING
                c = self.counts
                speed = c.speed_min + (c.speed_max - c.speed_min) * new.speed / 255.0
                force = c.force_min + (c.force_max - c.force_min) * new.force / 255.0
                self._jobs.put((self._gen, c.count_to_width(new.position), speed, force))

    # --- model ------------------------------------------------------------------------------------
    def _advance(self) -> None:
        if self._gsta == reg.GSTA_ACTIVATING and time.monotonic() - self._t_act >= self.activation_time:
            self._gsta = reg.GSTA_ACTIVE
            if not self._moving:
                self._gobj = reg.GOBJ_AT_POSITION

    def _status(self) -> reg.Status:
        self._advance()
        r = self.request
        current = 0
        if self._gobj in (reg.GOBJ_CONTACT_CLOSING, reg.GOBJ_CONTACT_OPENING):
            current = max(1, int(r.force * 0.6))  # × 10 mA
        elif self._moving:
            current = 8
        return reg.Status(gact=int(r.act), ggto=int(r.gto and self._gsta == reg.GSTA_ACTIVE), gsta=self._gsta,
                          gobj=self._gobj, gflt=self._gflt, gpr=r.position, gpo=int(self._gpo), gcu=current)

    def sync(self, plant: PyBulletPlant) -> None:
        """Take the fingers' opening from the simulation (emulator thread, e.g. after a scene
        reset moved them); a motion still queued is forgotten."""
        w = plant.world.robot.gripper_width()
        with self._lock:
            self._gen += 1
            self._gpo = self.counts.width_to_count(w)
            self._moving = False
            if self._gsta == reg.GSTA_ACTIVE:
                self._gobj = reg.GOBJ_AT_POSITION

    def close(self) -> None:
        """Stop the motion worker."""
        self._jobs.put(None)
        self._worker.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            gen, width, speed, force = job
            with self._lock:
                if gen != self._gen:
                    continue  # superseded by a newer request or a reset

            def move(p: PyBulletPlant) -> tuple[Any, float]:
                start = p.world.robot.gripper_width()
                res = p.world.robot.move_gripper(width, speed, force)
                p.holding = bool(res.object_detected)
                return res, start

            try:
                res, start = self.plant.call(move, timeout=self.move_timeout)
            except Exception as exc:  # noqa: BLE001 - reported as the gripper's internal fault
                log.error("simulated gripper motion failed", error=f"{type(exc).__name__}: {exc}")
                with self._lock:
                    if gen == self._gen:
                        self._moving, self._gflt = False, 0x0C
                continue
            self.moves += 1
            with self._lock:
                if gen != self._gen:
                    continue
                self._moving = False
                self._gpo = self.counts.width_to_count(res.width)
                reached = abs(res.width - width) <= 2e-3
                if res.object_detected or not reached:
                    self._gobj = reg.GOBJ_CONTACT_CLOSING if width < start else reg.GOBJ_CONTACT_OPENING
                else:
                    self._gobj = reg.GOBJ_AT_POSITION
            log.info("simulated gripper moved", width=res.width, target=width, status=res.status)


class EmulatorPeripherals:
    """The gripper (Modbus TCP) and the sim service (camera + oracle) of a PyBullet plant, on
    loopback ``host``; ports 0 = any free port (see :meth:`announce`). ``client_port``: the FRI
    client port the emulator sends to (reported by ``hello`` so a driver can check it talks to
    the right process)."""

    def __init__(self, plant: PyBulletPlant, *, host: str = "127.0.0.1", sim_port: int = 0, gripper_port: int = 0,
                 client_port: int | None = None) -> None:
        from cell.plugins.hardware.iiwa.oracle import EmulatedCellOracle
        from cell.plugins.hardware.iiwa.simservice import SimService
        from cell.plugins.hardware.robotiq.modbus import ModbusTcpServer
        self.plant = plant
        self.client_port = client_port
        self.gripper = SimRobotiq(plant)
        self.oracle = EmulatedCellOracle(plant, after_reset=self.gripper.sync)
        self.modbus = ModbusTcpServer(self.gripper, host=host, port=gripper_port)
        self.sim = SimService({"capture": self._capture, "reset": self._reset, "task": self._task,
                               "true_grounding": self._true_grounding, "true_poses": self._true_poses,
                               "verify": self._verify, "identify": self._identify}, host=host, port=sim_port)

    def start(self) -> "EmulatorPeripherals":
        """Start both servers (the Modbus one first: ``hello`` announces its address)."""
        self.modbus.start()
        try:
            assert self.modbus.address is not None
            self.sim.info = {"plant": "pybullet", "fri_client_port": self.client_port,
                             "gripper": {"protocol": "modbus-tcp", "host": self.modbus.address[0],
                                         "port": self.modbus.address[1], "unit": self.modbus.unit_id}}
            self.sim.start()
        except BaseException:
            self.modbus.close()
            raise
        return self

    def close(self) -> None:
        """Stop both servers and the gripper worker. Idempotent."""
        self.sim.close()
        self.modbus.close()
        self.gripper.close()

    def announce(self) -> dict[str, Any]:
        """The addresses served: ``sim_service`` and ``gripper`` (host, port, protocol)."""
        assert self.sim.address is not None and self.modbus.address is not None
        return {"sim_service": {"protocol": "cell-sim", "host": self.sim.address[0], "port": self.sim.address[1]},
                "gripper": {"protocol": "modbus-tcp", "host": self.modbus.address[0], "port": self.modbus.address[1],
                            "unit": self.modbus.unit_id}}

    # --- sim service handlers -----------------------------------------------------------------------
    def _capture(self, args: dict[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        def render(p: PyBulletPlant) -> tuple[Any, np.ndarray, float]:
            rgbd = p.world.render()
            return rgbd, np.array(p.world.last_render_pose), float(p.world.robot.sim_time)

        rgbd, pose, t = self.plant.call(render)
        k = self.plant.config.intrinsics()
        result = {"intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height},
                  "T_world_cam": pose.tolist(), "timestamp": t}
        return result, {"rgb": np.asarray(rgbd.rgb, dtype=np.uint8), "depth": np.asarray(rgbd.depth, dtype=np.float32)}

    def _reset(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import arg_int, task_to_json
        return task_to_json(self.oracle.reset(arg_int(args, "seed"))), None

    def _task(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import task_to_json
        return task_to_json(self.oracle.task), None

    def _true_grounding(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import arg_int, grounding_to_json
        size = (arg_int(args, "width", 1, 1 << 16), arg_int(args, "height", 1, 1 << 16))
        return grounding_to_json(self.oracle.true_grounding(size)), None

    def _true_poses(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import poses_to_json
        return poses_to_json(self.oracle.true_poses()), None

    def _verify(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import verification_to_json
        return verification_to_json(self.oracle.verify()), None

    def _identify(self, args: dict[str, Any]) -> tuple[dict[str, Any], None]:
        from cell.plugins.hardware.iiwa.simservice import bad_args, grounding_from_json
        try:
            g = grounding_from_json(args["grounding"])
        except (KeyError, TypeError, ValueError) as exc:
            raise bad_args(f"'grounding' is not a grounding result: {type(exc).__name__}: {exc}") from None
        return dict(self.oracle.identify(g)), None
