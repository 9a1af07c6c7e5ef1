"""The ``iiwa`` driver: a KUKA LBR iiwa 14 R820 over FRI, plus a gripper and a camera.

Composition (lerobot-style, one config per device, built from the flat ``[iiwa]`` section):
the arm (:class:`FriArmConfig`: FRI client + safety guard), the gripper
(:class:`GripperConfig`) and the camera (:class:`CameraConfig`). The real devices are the
Robotiq 2F-140 (``robotiq``: Modbus RTU on ``robotiq_port``, or Modbus TCP at ``robotiq_tcp``)
and the RealSense D435i (``realsense``, or a ``replay`` recording), see
:mod:`cell.plugins.hardware.devices`. ``emulator`` means the simulated 2F-140 and D435i of a
Sunrise emulator's PyBullet plant, wherever that emulator runs:

* ``emulate = "kinematic" | "pybullet"`` starts it on loopback *inside the driver* (the
  Sunrise app is emulated too: it starts the overlay when the session is ready and again after
  a simulation reset); the devices and the oracle are the plant's objects.
* ``sim_port = S`` uses a *separate* ``cell emulate sunrise --plant pybullet``
  process (its ``--port`` = our ``port``): the camera and the oracle come from its sim service
  on 127.0.0.1:S (:mod:`cell.plugins.hardware.iiwa.simservice`), the gripper is its simulated
  Robotiq over Modbus TCP at the address the service announces, driven by the real
  ``robotiq`` driver.

With a PyBullet plant (either way) the plugin's ``cell_make_oracle`` returns a simulator
oracle; against a real controller there is none.

Security: the driver talks to a non-loopback controller only with ``real = true``, binds the
configured local interface (``bind_host``, required for a real controller), and accepts
datagrams only from ``host``. The sim service is loopback only; a Modbus TCP gripper off
loopback needs ``real = true``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
import structlog

from cell.core.data import Camera, GripperCommand, JointLimits, JointState, JointTrajectory, Observation
from cell.core.devices import GripperDevice
from cell.core.errors import ConfigError, DriverFault, NotConnected
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.core.stages import Driver, StageContext
from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig, RemoteJob, binds_every_interface, \
    fri_address, is_loopback
from cell.plugins.hardware.iiwa.fri_schema import SessionState

if TYPE_CHECKING:
    from cell.core.robot.wrench import WristWrench
    from cell.plugins.hardware.devices import CellDevices
    from cell.plugins.hardware.iiwa.emulator.controller import SunriseEmulator
    from cell.plugins.hardware.iiwa.simservice import SimClient, SimHello

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class FriArmConfig:
    """The arm: FRI client settings and the guard (``position_margin`` rad, scales of the
    limit table), how long to wait for the overlay (``overlay_timeout`` s) and for the arm to
    settle on the goal after a stream (``settle_tolerance`` rad, ``settle_timeout`` s)."""

    client: FriClientConfig
    position_margin: float = 0.035
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    overlay_timeout: float = 10.0
    settle_tolerance: float = 1e-3
    settle_timeout: float = 1.0

    def guard(self) -> SafetyGuard:
        return SafetyGuard(iiwa14_limits(), position_margin=self.position_margin, velocity_scale=self.velocity_scale,
                           acceleration_scale=self.acceleration_scale)


@dataclass(frozen=True)
class GripperConfig:
    """``kind``: ``emulator`` (the emulator's simulated 2F-140: in-process, or a separate
    process's Modbus TCP server), ``robotiq`` or ``none``."""

    kind: str = "emulator"


@dataclass(frozen=True)
class CameraConfig:
    """``kind``: ``emulator`` (the emulator's simulated D435i: in-process, or a separate
    process's sim service), ``realsense``, ``replay`` or ``none``."""

    kind: str = "emulator"


@dataclass(frozen=True)
class IiwaConfig:
    """Options of the ``iiwa`` driver (section ``[iiwa]``).

    ``host``: the controller's FRI address (KONI, e.g. 192.170.10.2; 127.0.0.1 = emulator).
    ``port``: local UDP port the client binds (30200; 0 = any free port, emulator only).
    ``bind_host``: local interface (the PC's KONI address); default 127.0.0.1 for a loopback
    host, required otherwise. ``controller_port``: also require this source port.
    ``real``: allow a non-loopback controller (the arm moves!). ``emulate``: run a Sunrise
    emulator in this process (``kinematic`` or ``pybullet``); ``faults``: its fault spec;
    ``emulator_quality``: its quality thresholds, ``strict`` (our Sunrise assumptions),
    ``tolerant`` (a loaded, shared machine) or ``simulation`` (timing barely judged);
    ``emulator_period_ms``: its FRI send period (1–100 ms as Sunrise's FRIConfiguration; 5 by
    default; an in-process PyBullet plant on a busy 2-core machine keeps up at 10).
    ``sim_host`` / ``sim_port``: the sim service of a separate ``cell emulate sunrise --plant
    pybullet`` process (loopback only; 0 = none): its camera, gripper and oracle serve the
    ``emulator`` devices; ``sim_timeout`` (s): the longest a sim-service request may take.
    ``gripper`` / ``camera``: ``emulator`` or ``none``, or the real devices
    (:mod:`cell.plugins.hardware.devices`): ``robotiq`` on ``robotiq_port`` (slave
    ``robotiq_id``) or, with ``robotiq_tcp = "host:port"``, over Modbus TCP (a gateway; off
    loopback only with ``real``), ``realsense`` (``realsense_serial``, "" = the only one) or ``replay``
    (``replay_path``), ``frame_timeout`` (s); ``hand_eye``: T_flange_cam, 16 row-major numbers
    (m), written by ``cell calibrate hand-eye``. ``survey_views``: joint positions (rad, 7 numbers
    per view, views in visiting order) the camera surveys the table from, taught on the cell
    so that together they cover it; an episode starts looking from the first and moves to the
    next when a referent is not found (empty: look from wherever the arm is). ``velocity_scale`` /
    ``acceleration_scale`` / ``position_margin``: guard settings (use ≤ 0.2 for first runs in
    T1). ``connect_timeout`` / ``overlay_timeout`` (s): waits for the first datagram and for
    COMMANDING_ACTIVE. ``receive_timeout`` (s): silence after which the connection is lost
    (0 = max(10 ms, 5 × sendPeriod); an in-process PyBullet emulator pauses while it renders or
    resets, so 30 s is used there). ``realtime_priority``: SCHED_FIFO priority of the loop
    process (0 = normal scheduling). ``settle_tolerance`` (rad) / ``settle_timeout`` (s): wait
    for the measured joints to reach the goal after a stream. ``split``, ``settle_time``,
    ``success_threshold_mm``: scene split and success check of the emulated PyBullet cell.
    """

    host: str = "127.0.0.1"
    port: int = 30200
    bind_host: str = ""
    controller_port: int = 0
    real: bool = False
    emulate: Literal["none", "kinematic", "pybullet"] = "none"
    faults: str = ""
    emulator_quality: Literal["strict", "tolerant", "simulation"] = "strict"
    emulator_period_ms: int = 5
    gripper: Literal["emulator", "none", "robotiq"] = "emulator"
    camera: Literal["emulator", "none", "realsense", "replay"] = "emulator"
    robotiq_port: str = "/dev/ttyUSB0"
    robotiq_id: int = 9
    robotiq_tcp: str = ""
    realsense_serial: str = ""
    replay_path: str = ""
    frame_timeout: float = 1.0
    hand_eye: tuple[float, ...] | None = None
    survey_views: tuple[float, ...] = ()
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    position_margin: float = 0.035
    connect_timeout: float = 10.0
    overlay_timeout: float = 10.0
    receive_timeout: float = 0.0
    realtime_priority: int = 0
    settle_tolerance: float = 1e-3
    settle_timeout: float = 1.0
    sim_host: str = "127.0.0.1"
    sim_port: int = 0
    sim_timeout: float = 120.0
    split: str = "train"
    settle_time: float = 1.0
    success_threshold_mm: float = 5.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` for an unsafe or inconsistent configuration."""
        if not 1 <= int(self.emulator_period_ms) <= 100:
            raise ConfigError(f"[iiwa] emulator_period_ms must be 1–100 ms, got {self.emulator_period_ms}")
        if not is_loopback(self.host) and not self.real:
            raise ConfigError(f"[iiwa] host {self.host} is not loopback: set real = true (the arm will move) "
                              f"or use the emulator on 127.0.0.1")
        if self.emulate != "none" and not is_loopback(self.host):
            raise ConfigError("[iiwa] emulate needs a loopback host (the emulator runs on 127.0.0.1 only)")
        if not is_loopback(self.host) and not self.bind_host:
            raise ConfigError("[iiwa] a real controller needs bind_host: the PC's address on the KONI network "
                              "(e.g. 192.170.10.1); the client never binds all interfaces by default")
        for name in ("port", "controller_port", "sim_port"):
            if not 0 <= getattr(self, name) <= 65535:
                raise ConfigError(f"[iiwa] {name} {getattr(self, name)} out of range 0–65535")
        for name in ("velocity_scale", "acceleration_scale"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"[iiwa] {name} must be in (0, 1] of the limit table, got {getattr(self, name)}")
        for name in ("frame_timeout", "connect_timeout", "overlay_timeout", "settle_tolerance", "settle_timeout",
                     "sim_timeout", "success_threshold_mm"):
            if not 0.0 < getattr(self, name) < float("inf"):
                raise ConfigError(f"[iiwa] {name} must be positive and finite, got {getattr(self, name)}")
        for name in ("position_margin", "receive_timeout", "settle_time"):
            if not 0.0 <= getattr(self, name) < float("inf"):
                raise ConfigError(f"[iiwa] {name} must be ≥ 0 and finite, got {getattr(self, name)}")
        if not 1 <= self.robotiq_id <= 247:
            raise ConfigError(f"[iiwa] robotiq_id must be a Modbus unit id 1–247, got {self.robotiq_id}")
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError(f"[iiwa] realtime_priority must be 0 (none) to 99, got {self.realtime_priority}")
        for what, addr in (("host", self.host), ("bind_host", self.bind_host)):
            if addr:
                fri_address(addr, f"[iiwa] {what}")
        if binds_every_interface(self.bind_host) and not self.real:
            raise ConfigError(f"[iiwa] bind_host {self.bind_host} listens on every interface: set real = true, or "
                              f"bind the interface that faces the controller")
        if not 0 <= self.sim_port <= 65535:
            raise ConfigError(f"[iiwa] sim_port {self.sim_port} out of range (0 = no sim service)")
        if self.sim_port:
            if not is_loopback(self.sim_host):
                raise ConfigError(f"[iiwa] sim_host {self.sim_host} is not loopback: the sim service of "
                                  f"`cell emulate sunrise` runs on 127.0.0.1 only")
            if self.emulate != "none":
                raise ConfigError("[iiwa] sim_port (a separate emulator process) and emulate (an emulator in this "
                                  "process) exclude each other: set one")
            if not is_loopback(self.host):
                raise ConfigError("[iiwa] sim_port needs a loopback host: the emulator process serves FRI on "
                                  "127.0.0.1")
            if self.port == 0:
                raise ConfigError("[iiwa] sim_port needs a fixed port: the emulator process sends FRI to the "
                                  "client port it was started with (--port)")
            if self.sim_timeout <= 0:
                raise ConfigError("[iiwa] sim_timeout must be > 0 s")
        if self.survey_views:
            v = np.asarray(self.survey_views, dtype=np.float64)
            if v.size % 7 or not np.all(np.isfinite(v)):
                raise ConfigError(f"[iiwa] survey_views takes 7 finite joint positions (rad) per view, got "
                                  f"{v.size} numbers")
            lim = iiwa14_limits()
            outside = np.argwhere((v.reshape(-1, 7) < lim.lower + self.position_margin)
                                  | (v.reshape(-1, 7) > lim.upper - self.position_margin))
            if outside.size:
                k, j = (int(i) for i in outside[0])
                raise ConfigError(f"[iiwa] survey_views: view {k} puts {lim.names[j]} at {v.reshape(-1, 7)[k, j]:.3f} "
                                  f"rad, outside the limits less position_margin")
        if self.gripper == "robotiq" and self.robotiq_tcp:
            from cell.plugins.hardware.devices import parse_tcp_address
            host, _ = parse_tcp_address(self.robotiq_tcp, "[iiwa] robotiq_tcp")
            if not is_loopback(host) and not self.real:
                raise ConfigError(f"[iiwa] robotiq_tcp host {host} is not loopback: set real = true for a real "
                                  f"gripper behind a Modbus TCP gateway")

    def arm(self) -> FriArmConfig:
        """The arm's device config."""
        bind = self.bind_host or ("127.0.0.1" if is_loopback(self.host) else "")
        # a PyBullet emulator (in this process or behind a sim service) pauses while it renders or resets
        rt = self.receive_timeout or (30.0 if self.emulate == "pybullet" or self.sim_port else None)
        client = FriClientConfig(controller_host="127.0.0.1" if self.host == "localhost" else self.host,
                                 controller_port=self.controller_port or None, bind_host=bind, port=self.port,
                                 receive_timeout=rt, connect_timeout=self.connect_timeout,
                                 realtime_priority=self.realtime_priority or None)
        return FriArmConfig(client, position_margin=self.position_margin, velocity_scale=self.velocity_scale,
                            acceleration_scale=self.acceleration_scale, overlay_timeout=self.overlay_timeout,
                            settle_tolerance=self.settle_tolerance, settle_timeout=self.settle_timeout)

    def gripper_config(self) -> GripperConfig:
        return GripperConfig(self.gripper)

    def camera_config(self) -> CameraConfig:
        return CameraConfig(self.camera)


class IiwaDriver(Driver[IiwaConfig]):
    """KUKA LBR iiwa 14 R820 over FRI 1.15 (+ gripper + camera as configured)."""

    config_cls = IiwaConfig
    conformance: ClassVar[dict[str, Any]] = {
        # the suite runs against the in-process Sunrise emulator with the PyBullet plant on loopback
        "config": {"port": 0, "emulate": "pybullet", "emulator_quality": "simulation", "receive_timeout": 1.0,
                   "realtime_priority": 20},
    }
    """Settings for ``cell plugins check iiwa --conformance`` (never a real robot)."""
    simulated = False

    def __init__(self, config: IiwaConfig | None = None) -> None:
        super().__init__(config)
        self.arm_config = self.config.arm()
        self.guard = self.arm_config.guard()
        self._limits = iiwa14_limits()
        self.client: FriClient | None = None
        self.emulator: SunriseEmulator | None = None
        self._owns_emulator = False
        self.holding = False
        self.last_job: RemoteJob | None = None
        self._wrench: "WristWrench | None" = None  # WristWrench, built on the first guarded move
        self.devices: CellDevices | None = None  # real gripper/camera + hand-eye
        self.sim: SimClient | None = None  # of a separate emulator process's sim service (sim_port)
        self.sim_hello: SimHello | None = None

    # --- lifecycle ----------------------------------------------------------------------------

    def _setup(self, context: StageContext) -> None:
        cfg = self.config
        cfg.validate()
        arm = self.arm_config
        client_cfg = arm.client
        if cfg.emulate != "none" and client_cfg.port != 0:
            from dataclasses import replace
            client_cfg = replace(client_cfg, port=0)  # the in-process emulator is told the port
        if cfg.sim_port:
            self._connect_sim()
        try:
            self.client = FriClient(client_cfg, self.guard).start()
        except BaseException:
            self._close()
            raise
        try:
            if cfg.emulate != "none":
                self._start_emulator()
            if not self.client.wait_connected(client_cfg.connect_timeout):
                raise NotConnected(f"no FRI monitoring message from {cfg.host} within {client_cfg.connect_timeout:.0f} s "
                                   f"on UDP {client_cfg.bind_host}:{self.client.address[1]}: is the Sunrise FRI app "
                                   f"running and its client IP/port set to this PC?")
            if self.emulator is None:
                from cell.plugins.hardware.iiwa.emulator import registry
                self.emulator = registry.find(self.client.address[1])
            for dev in (cfg.gripper, cfg.camera):
                if dev == "emulator" and self.sim_plant() is None and self.sim is None:
                    log.info("iiwa: no in-process simulated plant and no sim service; gripper/camera 'emulator' "
                             "unavailable", emulate=cfg.emulate)
                    break
            from cell.plugins.hardware.devices import devices_from_config
            self.devices = devices_from_config(cfg, "[iiwa]")
            if self.sim_hello is not None and cfg.gripper == "emulator":
                self.devices.gripper = self._emulator_gripper()
            self.devices.open()
            log.info("iiwa driver connected", host=cfg.host, state=self.client.session.state.name,
                     quality=self.client.session.quality.name)
        except BaseException:
            self._close()
            raise

    def _connect_sim(self) -> None:
        """Connect to the sim service of a separate emulator process and check it is the one
        serving our FRI port."""
        from cell.plugins.hardware.iiwa.simservice import SimClient
        cfg = self.config
        self.sim = SimClient(cfg.sim_host, cfg.sim_port, timeout=cfg.sim_timeout)
        try:
            hello = self.sim.connect()
            if hello.plant != "pybullet":
                raise ConfigError(f"[iiwa] the sim service at {cfg.sim_host}:{cfg.sim_port} has plant {hello.plant!r}, "
                                  f"not 'pybullet'")
            if hello.fri_client_port is not None and int(hello.fri_client_port) != cfg.port:
                raise ConfigError(f"[iiwa] the emulator behind sim service {cfg.sim_host}:{cfg.sim_port} sends FRI to "
                                  f"client port {hello.fri_client_port}, but [iiwa] port = {cfg.port}: start it with "
                                  f"--port {cfg.port} or set iiwa.port={hello.fri_client_port}")
        except BaseException:
            self.sim.close()
            self.sim = None
            raise
        self.sim_hello = hello
        log.info("iiwa: sim service connected", sim=(cfg.sim_host, cfg.sim_port),
                 gripper=(hello.gripper_host, hello.gripper_port))

    def _emulator_gripper(self) -> GripperDevice:
        """The separate emulator's simulated 2F-140: the ``robotiq`` driver over Modbus TCP at
        the address its sim service announced."""
        from cell.plugins.hardware.devices import gripper_from_config
        h = self.sim_hello
        if h is None or h.gripper_port is None or h.gripper_host is None:
            raise DriverFault(f"the emulator behind sim service {self.config.sim_host}:{self.config.sim_port} serves "
                              f"no gripper")
        # the simulated fingers move on the emulator thread, which also renders: generous limits
        gripper = gripper_from_config("robotiq", tcp=f"{h.gripper_host}:{h.gripper_port}", device_id=h.gripper_unit,
                                      timeout=1.0, retries=2, move_timeout=60.0)
        if gripper is None:  # None only for a kind other than robotiq
            raise RuntimeError("gripper_from_config made no robotiq gripper")
        return gripper

    def _start_emulator(self) -> None:
        from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, KinematicPlant, PyBulletPlant, \
            SunriseEmulator, parse_faults
        cfg = self.config
        if self.client is None:
            raise NotConnected("the emulator is told the FRI client's port: start the client first")
        plant = (PyBulletPlant(split=cfg.split, settle_time=cfg.settle_time, success_threshold_mm=cfg.success_threshold_mm)
                 if cfg.emulate == "pybullet" else KinematicPlant())
        from cell.plugins.hardware.iiwa.emulator.quality import SIMULATION, TOLERANT, QualityThresholds
        ecfg = EmulatorConfig(client_port=self.client.address[1], auto_overlay=True, restart_overlay=True,
                              faults=parse_faults(cfg.faults), realtime_priority=cfg.realtime_priority or None,
                              send_period_ms=cfg.emulator_period_ms,
                              quality={"tolerant": TOLERANT, "simulation": SIMULATION}.get(cfg.emulator_quality,
                                                                             QualityThresholds()))
        self.emulator = SunriseEmulator(ecfg, plant).start()
        self._owns_emulator = True

    def _close(self) -> None:
        if self.devices is not None:
            self.devices.close()
            self.devices = None
        if self.client is not None:
            self.client.cancel("driver closed")
            self.client.stop()
            self.client = None
        if self.emulator is not None and self._owns_emulator:
            self.emulator.close()
        self.emulator = None
        self._owns_emulator = False
        if self.sim is not None:
            self.sim.close()
            self.sim = None
            self.sim_hello = None

    # --- helpers ------------------------------------------------------------------------------

    def sim_plant(self):  # type: ignore[no-untyped-def]
        """The simulated PyBullet plant of an in-process emulator serving this driver, or None
        (always None against a real controller or an emulator in another process)."""
        from cell.plugins.hardware.iiwa.emulator.plant import PyBulletPlant
        emu = self.emulator
        if emu is None or not is_loopback(self.config.host):
            return None
        return emu.plant if isinstance(emu.plant, PyBulletPlant) else None

    def _link(self) -> FriClient:
        self.require_ready()
        c = self.client
        if c is None or not c.running:
            raise NotConnected(f"FRI connection lost: {c.lost if c is not None else 'not connected'}")
        return c

    # --- Driver contract ----------------------------------------------------------------------

    @property
    def joint_limits(self) -> JointLimits:
        """The project's iiwa 14 R820 limit table (what the guard enforces)."""
        return self._limits

    def survey_views(self) -> list[np.ndarray]:
        """The configured survey views (``survey_views``, rad), in visiting order."""
        return [np.array(q, dtype=np.float64) for q in np.reshape(np.asarray(self.config.survey_views, dtype=np.float64),
                                                                  (-1, 7))] if self.config.survey_views else []

    def joint_state(self) -> JointState:
        """Measured joints (rad) from the last monitoring message; ``timestamp``: its FRI
        (Unix) time in s. Velocities are not measured by FRI (None)."""
        c = self._link()
        s = c.session
        q = s.measured_q
        if q is None:
            raise DriverFault("no measured joint positions received yet")
        return JointState(names=JOINT_NAMES, q=np.array(q), timestamp=float(s.timestamp))

    def _start_stream(self, trajectory: JointTrajectory) -> tuple[FriClient, np.ndarray, float, RemoteJob]:
        """Check ``trajectory`` at the session's command period and submit it in
        COMMANDING_ACTIVE: (client, checked stream, period s, job)."""
        c = self._link()
        if not c.wait_for_state((SessionState.COMMANDING_ACTIVE,), self.arm_config.overlay_timeout):
            s = c.session
            raise DriverFault(f"the FRI overlay is not active (session {s.state.name}, quality {s.quality.name}): "
                              f"start the FRI application on the smartPAD" + (f"; {c.lost}" if c.lost else ""))
        dt = c.session.command_period
        q_meas = self.joint_state().q
        stream = self.guard.check_trajectory(trajectory, dt=dt, q_start=q_meas)
        job = c.submit(stream)
        self.last_job = job
        return c, stream, dt, job

    def execute(self, trajectory: JointTrajectory) -> None:
        """Check ``trajectory`` as it will be streamed at the session's command period (refused
        before motion on a violation), stream it in COMMANDING_ACTIVE, and wait until the arm
        settles on the goal. Raises :class:`SafetyViolation` or :class:`DriverFault` (quality,
        safety stop, overlay ended, connection lost) — the arm then holds."""
        c, stream, dt, job = self._start_stream(trajectory)
        if not job.wait(stream.shape[0] * dt * 3.0 + 5.0):
            c.cancel("trajectory did not finish in time")
            job.wait(1.0)
        if job.error is not None:
            raise job.error
        self._settle(c, stream[-1], dt)

    senses_contact: ClassVar[bool] = True
    """The iiwa feels contact through its joint torque sensors (FRI ``externalTorque``)."""

    def execute_guarded(self, trajectory: JointTrajectory, max_force: float) -> tuple[float | None, float]:
        """:meth:`Driver.execute_guarded` on the arm's own torque sensing: while the stream runs,
        every command period, the flange force that explains FRI's ``externalTorque`` at the
        measured joints (:class:`cell.core.robot.wrench.WristWrench`); when it has changed by
        more than ``max_force`` N from the step's start, the stream is cancelled and the arm
        holds. ``t_stop``: the stream rows commanded by then × the period. Raises
        :class:`DriverFault` when the controller reports no external torque."""
        from cell.core.robot.wrench import WristWrench

        if self._wrench is None:
            self._wrench = WristWrench()
        c = self._link()
        s = c.session
        if s.external_torque is None or s.measured_q is None:
            raise DriverFault("the controller reports no externalTorque: the arm cannot feel contact for a guarded move")
        f0 = self._wrench.force(s.measured_q, s.external_torque)
        c, stream, dt, job = self._start_stream(trajectory)
        deadline = time.monotonic() + stream.shape[0] * dt * 3.0 + 5.0
        felt, stop = 0.0, None
        last_seq = -1
        while not job.done:
            if time.monotonic() > deadline:
                c.cancel("trajectory did not finish in time")
                break
            s = c.session
            if s.monitor_seq != last_seq and s.external_torque is not None and s.measured_q is not None:
                last_seq = s.monitor_seq
                felt = max(felt, float(np.linalg.norm(self._wrench.force(s.measured_q, s.external_torque) - f0)))
                if felt > max_force:
                    c.cancel(f"contact: the wrist force changed by {felt:.1f} N")
                    stop = job.index * dt
                    break
            time.sleep(min(dt, 0.002))
        job.wait(1.0)
        if stop is not None:
            log.info("iiwa guarded move stopped on contact", at_s=round(stop, 3), force_N=round(felt, 2))
            return stop, felt
        if job.error is not None:
            raise job.error
        self._settle(c, stream[-1], dt)
        return None, felt

    def _settle(self, c: FriClient, goal: np.ndarray, dt: float) -> None:
        """Wait until the measured joints are within the settle tolerance of ``goal``."""
        deadline = time.monotonic() + self.arm_config.settle_timeout
        err = np.inf
        while time.monotonic() < deadline:
            err = float(np.max(np.abs(np.asarray(c.session.measured_q) - goal)))
            if err <= self.arm_config.settle_tolerance:
                break
            time.sleep(dt)
        job = self.last_job
        log.info("iiwa trajectory done", goal_error_rad=err, max_step_rad=job.max_step if job is not None else None)

    def stop(self) -> None:
        """Abort the stream now; the arm holds the last command."""
        if self.client is not None:
            self.client.cancel("stop requested")

    def gripper(self, command: GripperCommand) -> bool:
        """Move the fingers (``emulator`` gripper: the simulated 2F-140); True when an object is
        held afterwards."""
        self._link()
        if self.devices is not None and self.devices.gripper is not None:
            self.holding = self.devices.grip(command)
            return self.holding
        plant = self._device_plant("gripper", self.config.gripper)

        def move(p):  # type: ignore[no-untyped-def]
            robot = p.world.robot
            start = robot.gripper_width()
            res = robot.move_gripper(command.width, command.speed, command.force)
            return res, start

        res, start = plant.call(move)
        self.holding = plant.holding = bool(res.object_detected)
        if command.width < start - 0.02 and res.status == "timeout":
            raise DriverFault(f"gripper did not reach {command.width * 1000:.0f} mm (status {res.status})")
        return self.holding

    def capture(self) -> Observation:
        """One RGB-D capture (``emulator`` camera: rendered at the simulated arm's pose, in
        this process or by the separate emulator's sim service)."""
        self._link()
        if self.devices is not None and self.devices.camera is not None:
            from cell.plugins.hardware.devices import flange_pose
            frame = self.devices.capture_image()
            return self.devices.observation(frame, flange_pose(self.joint_state().q))
        if self.sim is not None and self.config.camera == "emulator":
            return self.sim.capture()
        plant = self._device_plant("camera", self.config.camera)

        def render(p):  # type: ignore[no-untyped-def]
            rgbd = p.world.render()
            return rgbd, p.world.last_render_pose, p.world.robot.sim_time

        rgbd, pose, t = plant.call(render)
        cam = Camera(plant.config.intrinsics(), pose)
        return Observation(rgb=rgbd.rgb, camera=cam, timestamp=t, depth=rgbd.depth)

    def capture_image(self):  # type: ignore[no-untyped-def]
        """The real camera's next frame without a pose (needs no hand-eye; calibration uses it)."""
        self._link()
        if self.devices is None or self.devices.camera is None:
            from cell.core.devices import CameraFrame
            obs = self.capture()
            return CameraFrame(obs.rgb, obs.camera.intrinsics, obs.timestamp, obs.depth)
        return self.devices.capture_image()

    def doctor(self) -> list:
        """``cell doctor``: arm, gripper, camera and calibration checks; nothing moves."""
        from cell.plugins.hardware.devices import arm_driver_checks
        return arm_driver_checks(type(self), self.config, "[iiwa]")

    def _device_plant(self, what: str, kind: str):  # type: ignore[no-untyped-def]
        if kind == "none":
            raise DriverFault(f"no {what} configured ([iiwa] {what} = \"none\")")
        plant = self.sim_plant()
        if plant is None:
            raise DriverFault(f"{what} 'emulator' needs a Sunrise emulator with the pybullet plant: in this process "
                              f"([iiwa] emulate = \"pybullet\") or a separate `cell emulate sunrise --plant pybullet` "
                              f"and its sim service ([iiwa] sim_port)")
        return plant
