"""The Robotiq 2F-140 gripper over Modbus RTU or Modbus TCP (pymodbus), as a :class:`GripperDevice`.

Wiring and set-up: docs/hardware.md. The gripper is slave 9 on an RS-485 bus at 115200 baud,
8N1, usually through a USB–RS-485 adapter (``/dev/ttyUSB0``, better the stable
``/dev/serial/by-id/…`` name). :meth:`RobotiqGripper.activate` resets and activates it (the
fingers open and close once); :meth:`RobotiqGripper.move` converts metres / m/s / N to the
0–255 requests, writes them with ``rGTO`` set and polls the status until the fingers stop.

``transport = "tcp"`` speaks the same registers as Modbus TCP (MBAP framing) to ``host``:
``tcp_port``, unit ``device_id``: a Modbus TCP–RTU gateway in front of the gripper, or the
simulated 2F-140 a ``cell emulate sunrise --plant pybullet`` process serves on loopback. A
non-loopback host needs ``allow_remote`` (the ``iiwa`` driver sets it only with ``real = true``).

A fault reported by the gripper raises :class:`GripperFault` (code and text from the manual's
table) and a grasp is never reported while a fault is present.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import structlog

from cell.core.data import GripperCommand
from cell.core.devices import DeviceCheck, DeviceNotFound, DeviceProtocolError, DeviceTimeout, GripperDevice, \
    GripperFault, GripperNotActivated, GripperState
from cell.core.errors import ConfigError, NotConnected
from cell.core.robot import gripper as grip
from cell.plugins.hardware.robotiq import registers as reg
from cell.plugins.hardware.loopback import is_loopback

if TYPE_CHECKING:
    from pymodbus.client import ModbusBaseSyncClient

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class RobotiqConfig:
    """Robotiq 2F-140 on Modbus RTU (or Modbus TCP).

    ``transport``: ``rtu`` (serial, ``port``/``baudrate``) or ``tcp`` (``host``:``tcp_port``;
    ``allow_remote`` permits a non-loopback host). ``port``: serial device (e.g. ``/dev/serial/by-id/usb-FTDI_…`` or ``/dev/ttyUSB0``);
    ``baudrate`` (115200), ``device_id`` (slave id, 9); ``timeout`` (s per Modbus reply) and
    ``retries`` (extra tries per request); ``activation_timeout`` / ``move_timeout`` (s);
    ``poll_period`` (s between status reads while moving). ``stroke`` (m) and
    ``open_count`` / ``closed_count``: the position counts at full opening and closed (measure
    them on the unit: the 2F-140 reports about 3 open and about 227–230 closed); widths are
    linear in between. ``speed_min`` / ``speed_max`` (m/s) and ``force_min`` / ``force_max``
    (N): what request 0 and 255 mean.
    """

    port: str = "/dev/ttyUSB0"
    baudrate: int = 115200
    transport: str = "rtu"
    host: str = "127.0.0.1"
    tcp_port: int = 502
    allow_remote: bool = False
    device_id: int = reg.SLAVE_ID
    timeout: float = 0.2
    retries: int = 2
    activation_timeout: float = 10.0
    move_timeout: float = 5.0
    poll_period: float = 0.01
    stroke: float = grip.STROKE
    open_count: int = 0
    closed_count: int = 255
    speed_min: float = grip.SPEED_MIN
    speed_max: float = grip.SPEED_MAX
    force_min: float = grip.FORCE_MIN
    force_max: float = grip.FORCE_MAX

    def validate(self) -> None:
        """Raise :class:`ConfigError` for inconsistent values."""
        if not 0 <= self.open_count < self.closed_count <= 255:
            raise ConfigError(f"robotiq: need 0 <= open_count < closed_count <= 255, got {self.open_count}, "
                              f"{self.closed_count}")
        if not 1 <= self.device_id <= 247:
            raise ConfigError(f"robotiq: Modbus slave id {self.device_id} outside 1..247")
        if self.timeout <= 0 or self.retries < 0:
            raise ConfigError("robotiq: timeout must be > 0 s and retries ≥ 0")
        if self.transport not in ("rtu", "tcp"):
            raise ConfigError(f"robotiq: transport must be 'rtu' or 'tcp', got {self.transport!r}")
        if self.transport == "tcp":
            if not 1 <= self.tcp_port <= 65535:
                raise ConfigError(f"robotiq: Modbus TCP port {self.tcp_port} outside 1..65535")
            if not self.allow_remote and not is_loopback(self.host):
                raise ConfigError(f"robotiq: Modbus TCP host {self.host} is not loopback: a real gripper behind a "
                                  f"gateway needs allow_remote (the iiwa driver: real = true)")

    # --- unit conversions -------------------------------------------------------------------
    def width_to_count(self, width: float) -> int:
        """Position request (0–255) for an opening ``width`` (m), clipped to the stroke."""
        w = min(max(float(width), 0.0), self.stroke)
        c = self.closed_count + (self.open_count - self.closed_count) * w / self.stroke
        return int(round(min(max(c, 0), 255)))

    def count_to_width(self, count: int) -> float:
        """Opening (m) of a position count."""
        w = self.stroke * (self.closed_count - count) / (self.closed_count - self.open_count)
        return float(min(max(w, 0.0), self.stroke))

    def speed_to_request(self, speed: float) -> int:
        """Speed request (0–255) for ``speed`` (m/s), clipped to the unit's range."""
        s = (float(speed) - self.speed_min) / (self.speed_max - self.speed_min)
        return int(round(255 * min(max(s, 0.0), 1.0)))

    def force_to_request(self, force: float) -> int:
        """Force request (0–255) for ``force`` (N), clipped to the unit's range."""
        f = (float(force) - self.force_min) / (self.force_max - self.force_min)
        return int(round(255 * min(max(f, 0.0), 1.0)))


_CONTACT = {reg.GOBJ_CONTACT_CLOSING: "closing", reg.GOBJ_CONTACT_OPENING: "opening"}


class RobotiqGripper(GripperDevice):
    """Robotiq 2F-140 (or 2F-85 with ``stroke = 0.085``) over Modbus RTU."""

    def __init__(self, config: RobotiqConfig | None = None) -> None:
        self.config = config or RobotiqConfig()
        self.config.validate()
        self._client: ModbusBaseSyncClient | None = None  # serial (RTU) or TCP
        self._last_request = reg.Request()
        self.bad_crc = 0
        """Replies received with a wrong CRC (counted, then dropped by pymodbus)."""

    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending and len(data) >= 4 and data[0] == self.config.device_id and not reg.crc_ok(data):
            self.bad_crc += 1
        return data

    # --- lifecycle -----------------------------------------------------------------------------
    def open(self) -> None:
        """Open the serial port and read the status once (no motion). Raises
        :class:`DeviceNotFound` (no such port, no permission) or :class:`DeviceTimeout` (port
        open but no reply: power, wiring, baud rate, slave id, wrong port)."""
        if self._client is not None:
            return
        cfg = self.config
        if cfg.transport == "tcp":
            return self._open_tcp()
        if not os.path.exists(cfg.port):
            raise DeviceNotFound(f"Robotiq gripper: serial port {cfg.port} does not exist: check that the USB–RS-485 "
                                 f"adapter is plugged in (ls /dev/serial/by-id/) and set the port in the config")
        if not os.access(cfg.port, os.R_OK | os.W_OK):
            raise DeviceNotFound(f"Robotiq gripper: no permission to open {cfg.port}: add the user to the "
                                 f"'dialout' group (sudo usermod -aG dialout $USER, then log in again)")
        try:
            from pymodbus.client import ModbusSerialClient
        except ImportError as exc:  # pragma: no cover - dependency declared in pyproject
            raise DeviceNotFound(f"Robotiq gripper needs pymodbus and pyserial (pip install pymodbus pyserial): {exc}")
        client = ModbusSerialClient(port=cfg.port, baudrate=cfg.baudrate, bytesize=8, parity="N", stopbits=1,
                                    timeout=cfg.timeout, retries=cfg.retries, reconnect_delay=0,
                                    trace_packet=self._trace)
        if not client.connect():
            raise DeviceNotFound(f"Robotiq gripper: could not open serial port {cfg.port} (in use by another "
                                 f"program? unplugged?)")
        self._client = client
        try:
            st = self._read_status()
        except BaseException:
            self.close()
            raise
        log.info("robotiq connected", port=cfg.port, activated=st.activated, fault=st.gflt)

    def _open_tcp(self) -> None:
        cfg = self.config
        try:
            from pymodbus.client import ModbusTcpClient
        except ImportError as exc:  # pragma: no cover - dependency declared in pyproject
            raise DeviceNotFound(f"Robotiq gripper needs pymodbus (pip install pymodbus): {exc}")
        client = ModbusTcpClient(cfg.host, port=cfg.tcp_port, timeout=cfg.timeout, retries=cfg.retries,
                                 reconnect_delay=0)
        if not client.connect():
            raise DeviceNotFound(f"Robotiq gripper: no Modbus TCP server at {cfg.host}:{cfg.tcp_port}: is the gateway "
                                 f"(or `cell emulate sunrise --plant pybullet`, see its announced gripper port) "
                                 f"running?")
        self._client = client
        try:
            st = self._read_status()
        except BaseException:
            self.close()
            raise
        log.info("robotiq connected", transport="tcp", host=cfg.host, port=cfg.tcp_port, activated=st.activated,
                 fault=st.gflt)

    def close(self) -> None:
        """Close the port (the fingers keep their position). Idempotent."""
        if self._client is not None:
            try:
                self._client.close()
            finally:
                self._client = None

    # --- Modbus ----------------------------------------------------------------------------------
    def _require(self):  # type: ignore[no-untyped-def]
        if self._client is None:
            raise NotConnected("Robotiq gripper is not connected; call open() first")
        return self._client

    def _where(self) -> str:
        c = self.config
        if c.transport == "tcp":
            return f"unit {c.device_id} at Modbus TCP {c.host}:{c.tcp_port}"
        return f"slave {c.device_id} on {c.port} at {c.baudrate} baud"

    def _call(self, what: str, fn, *args, **kwargs):  # type: ignore[no-untyped-def]
        from pymodbus.exceptions import ModbusException
        bad_before = self.bad_crc
        try:
            rr = fn(*args, device_id=self.config.device_id, **kwargs)
        except ModbusException as exc:
            text = str(exc)
            tries = self.config.retries + 1
            if self.bad_crc > bad_before or "crc" in text.lower():
                raise DeviceProtocolError(f"Robotiq gripper: corrupted replies (CRC errors) from {self._where()} "
                                          f"while {what}: check RS-485 termination, shielding and ground, and "
                                          f"that only one master is on the bus") from None
            if self.config.transport == "tcp":
                raise DeviceTimeout(f"Robotiq gripper: no valid Modbus TCP reply from {self._where()} while {what} "
                                    f"({tries} tries, {self.config.timeout:.2f} s each): check that the server runs "
                                    f"and the unit id ({text})") from None
            raise DeviceTimeout(f"Robotiq gripper: no valid Modbus reply from {self._where()} while {what} "
                                f"({tries} tries, {self.config.timeout:.2f} s each): check the 24 V power, the "
                                f"RS-485 A/B wiring, the baud rate (115200 8N1), the slave id (9) and that "
                                f"{self.config.port} is the gripper's adapter ({text})") from None
        if rr.isError():
            raise DeviceProtocolError(f"Robotiq gripper: exception reply {rr} from {self._where()} while {what}")
        return rr

    def _read_status(self) -> reg.Status:
        client = self._require()
        rr = self._call("reading the status", client.read_input_registers, reg.INPUT_ADDRESS, count=reg.N_REGISTERS)
        return reg.Status.from_registers(list(rr.registers))

    def _write(self, request: reg.Request) -> None:
        client = self._require()
        self._call("writing a request", client.write_registers, reg.OUTPUT_ADDRESS, request.registers())
        self._last_request = request

    # --- device interface ------------------------------------------------------------------------
    def _state(self, s: reg.Status) -> GripperState:
        fault = s.gflt
        moving = s.ggto == 1 and s.gobj == reg.GOBJ_MOVING and s.activated
        return GripperState(activated=s.activated, moving=moving, width=self.config.count_to_width(s.gpo),
                            requested_width=self.config.count_to_width(s.gpr), contact=_CONTACT.get(s.gobj, ""),
                            fault_code=fault, fault=reg.fault_text(fault) if fault else "", current=s.gcu * 0.01,
                            raw={"gACT": s.gact, "gGTO": s.ggto, "gSTA": s.gsta, "gOBJ": s.gobj, "gFLT": s.gflt,
                                 "kFLT": s.kflt, "gPR": s.gpr, "gPO": s.gpo, "gCU": s.gcu})

    def state(self) -> GripperState:
        """Read the status registers (no motion)."""
        return self._state(self._read_status())

    def _raise_fault(self, s: reg.Status, during: str) -> None:
        if s.gflt:
            hint = " (clear it by re-activating: rACT 0 then 1)" if s.gflt in reg.MAJOR_FAULTS else ""
            raise GripperFault(f"Robotiq gripper fault {s.gflt:#04x} while {during}: {reg.fault_text(s.gflt)}{hint}",
                               code=s.gflt, description=reg.fault_text(s.gflt))

    def activate(self, timeout: float | None = None) -> GripperState:
        """Reset and activate (the fingers open and close once; nothing may be between them),
        then wait until ``gSTA`` = 3. Already activated and fault-free: nothing is written.
        Raises :class:`GripperNotActivated` after ``timeout`` s (default
        ``activation_timeout``) or :class:`GripperFault`."""
        s = self._read_status()
        if s.activated and s.gflt == 0:
            return self._state(s)
        self._write(reg.Request(act=False))
        self._write(reg.Request(act=True))
        limit = self.config.activation_timeout if timeout is None else timeout
        deadline = time.monotonic() + limit
        while True:
            s = self._read_status()
            if s.gflt and s.gflt not in (0x05,):
                self._raise_fault(s, "activating")
            if s.activated:
                log.info("robotiq activated", where=self._where())
                return self._state(s)
            if time.monotonic() > deadline:
                raise GripperNotActivated(f"Robotiq gripper did not finish activation within "
                                          f"{limit:.1f} s "
                                          f"(gSTA={s.gsta}): check that nothing blocks the fingers and the supply "
                                          f"gives 24 V")
            time.sleep(self.config.poll_period)

    def move(self, command: GripperCommand) -> GripperState:
        """Go to ``command.width`` (m) at ``command.speed`` (m/s) with at most
        ``command.force`` (N) and wait until the fingers stop (``gOBJ`` ≠ 0). Returns the final
        state (``object_detected`` when they stopped on an object while closing). Raises
        :class:`GripperNotActivated`, :class:`GripperFault` (any fault code: never a grasp) or
        :class:`DeviceTimeout` (the fingers did not stop within ``move_timeout``; they are
        then stopped)."""
        cfg = self.config
        s = self._read_status()
        if not s.activated:
            raise GripperNotActivated("Robotiq gripper is not activated (gSTA="
                                      f"{s.gsta}): activate it first (the driver does at setup)")
        self._raise_fault(s, "preparing a move")
        target = cfg.width_to_count(command.width)
        req = reg.Request(act=True, gto=True, position=target, speed=cfg.speed_to_request(command.speed),
                          force=cfg.force_to_request(command.force))
        self._write(req)
        deadline = time.monotonic() + cfg.move_timeout
        while True:
            time.sleep(cfg.poll_period)
            s = self._read_status()
            self._raise_fault(s, f"moving to {command.width * 1000:.0f} mm")
            if s.gpr == target and s.gobj != reg.GOBJ_MOVING:
                st = self._state(s)
                log.info("robotiq moved", width=st.width, contact=st.contact, object_detected=st.object_detected)
                return st
            if time.monotonic() > deadline:
                self.stop()
                raise DeviceTimeout(f"Robotiq gripper did not stop within {cfg.move_timeout:.1f} s moving to "
                                    f"{command.width * 1000:.0f} mm (position {s.gpo}/255, gOBJ={s.gobj}); stopped")

    def stop(self) -> None:
        """Clear ``rGTO``: the fingers stop where they are."""
        r = self._last_request
        self._write(reg.Request(act=True, gto=False, position=r.position, speed=r.speed, force=r.force))

    def checks(self) -> list[DeviceCheck]:
        """Reachable (a status reply), activated, no fault (read-only)."""
        try:
            if self._client is None:
                self.open()
            st = self.state()
        except (DeviceNotFound, DeviceTimeout, DeviceProtocolError) as exc:
            return [DeviceCheck("gripper", False, str(exc), "see docs/hardware.md, 'Robotiq 2F-140'")]
        out = [DeviceCheck("gripper", True, f"Robotiq 2F-140 answers as {self._where()} "
                                            f"(width {st.width * 1000:.0f} mm)")]
        if st.fault_code:
            out.append(DeviceCheck("gripper fault", False, f"fault {st.fault_code:#04x}: {st.fault}",
                                   "fix the cause; the driver re-activates the gripper at setup"))
        if not st.activated:
            out.append(DeviceCheck("gripper activation", False, f"not activated (gSTA={st.raw['gSTA']})",
                                   "the driver activates it at setup (the fingers open and close once)"))
        else:
            out.append(DeviceCheck("gripper activation", True, "activated"))
        return out
