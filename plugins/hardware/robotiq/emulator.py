"""A Robotiq 2F-140 emulated as a Modbus RTU slave on a pseudo-terminal, for tests.

:class:`RobotiqEmulator` opens a pty pair (``os.openpty``): the client opens :attr:`port` (the
slave side, a real tty path) with any serial library; the emulator thread reads raw bytes on
the master side, checks each RTU frame's CRC-16 (frames with a bad CRC or another slave id are
ignored, like a real slave), serves functions 3, 4 (read) and 16 (write) on the gripper's
register blocks (:mod:`.registers`, PDU layer shared with the Modbus TCP server in
:mod:`.modbus`), answers exception 1 / 2 for other functions or addresses,
and simulates the fingers: activation, go-to at the requested speed, stopping on an object of
:attr:`object_width` (``gOBJ`` = 2) or at the target (``gOBJ`` = 3), motor current.

Faults (:class:`EmulatorFaults`, mutable while running): never reply (unplugged / wrong port),
drop every n-th request (timeouts), corrupt every n-th reply's CRC, report a fixed fault code,
raise a fault on contact (e.g. overcurrent 0x0E while the fingers hold an object), never finish
activation, or end activation with fault 0x0D.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
import tty
from dataclasses import dataclass

import structlog

from cell.core.robot import gripper as grip
from cell.plugins.hardware.robotiq import registers as reg
from cell.plugins.hardware.robotiq.modbus import reply_pdu
from cell.plugins.hardware.robotiq.registers import crc16, with_crc

log = structlog.get_logger(__name__)


@dataclass
class EmulatorFaults:
    """Injected faults. ``silent``: never reply. ``drop_every``: ignore every n-th request
    (0 = never). ``corrupt_crc_every``: every n-th reply has a wrong CRC (1 = all).
    ``fault_code``: report this ``gFLT`` permanently (0 = none). ``fault_on_contact``: when the
    fingers stop on the object, set this fault code. ``never_activates``: activation stays in
    progress. ``activation_fault``: activation ends in fault 0x0D."""

    silent: bool = False
    drop_every: int = 0
    corrupt_crc_every: int = 0
    fault_code: int = 0
    fault_on_contact: int = 0
    never_activates: bool = False
    activation_fault: bool = False


@dataclass
class EmulatorConfig:
    """``slave_id``; ``activation_time`` (s, the real unit takes a few seconds);
    ``object_width``: an object between the pads (m; None = nothing); ``stroke`` (m),
    ``speed_min`` / ``speed_max`` (m/s at rSP 0 / 255); ``reply_delay`` (s)."""

    slave_id: int = reg.SLAVE_ID
    activation_time: float = 0.1
    object_width: float | None = None
    stroke: float = grip.STROKE
    speed_min: float = grip.SPEED_MIN
    speed_max: float = grip.SPEED_MAX
    reply_delay: float = 0.0005


class RobotiqEmulator:
    """The emulated gripper. Use as a context manager; :attr:`port` is the tty to open."""

    def __init__(self, config: EmulatorConfig | None = None, faults: EmulatorFaults | None = None) -> None:
        self.config = config or EmulatorConfig()
        self.faults = faults or EmulatorFaults()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.port: str = os.ttyname(self._slave)
        self.request = reg.Request()
        self._gsta = reg.GSTA_RESET
        self._gobj = reg.GOBJ_MOVING
        self._gflt = 0
        self._pos = 0.0  # counts, 0 = open
        self._moving = False
        self._t_act = 0.0
        self._t_last = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.requests = 0
        self.replies = 0
        self.bad_frames = 0

    # --- lifecycle ----------------------------------------------------------------------------
    def start(self) -> "RobotiqEmulator":
        """Start serving in a daemon thread."""
        self._thread = threading.Thread(target=self._serve, name="robotiq-emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and close the pty. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1

    def __enter__(self) -> "RobotiqEmulator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the gripper model ----------------------------------------------------------------------
    @property
    def width(self) -> float:
        """Current opening (m)."""
        with self._lock:
            return self.config.stroke * (1.0 - self._pos / 255.0)

    def status(self) -> reg.Status:
        """The status block now (after advancing the simulation)."""
        with self._lock:
            self._advance(time.monotonic())
            return self._status()

    def _status(self) -> reg.Status:
        r = self.request
        gflt = self.faults.fault_code or self._gflt
        current = 0
        if self._gobj in (reg.GOBJ_CONTACT_CLOSING, reg.GOBJ_CONTACT_OPENING):
            current = max(1, int(r.force * 0.6))  # × 10 mA
        elif self._moving:
            current = 8
        return reg.Status(gact=int(r.act), ggto=int(r.gto and self._gsta == reg.GSTA_ACTIVE), gsta=self._gsta,
                          gobj=self._gobj, gflt=gflt, gpr=r.position, gpo=int(round(self._pos)), gcu=current)

    def _object_count(self) -> float | None:
        w = self.config.object_width
        if w is None:
            return None
        return 255.0 * (1.0 - min(max(w, 0.0), self.config.stroke) / self.config.stroke)

    def _advance(self, now: float) -> None:
        dt = max(now - self._t_last, 0.0)
        self._t_last = now
        r = self.request
        f = self.faults
        if not r.act:
            self._gsta, self._gflt, self._moving = reg.GSTA_RESET, 0, False
            return
        if self._gsta == reg.GSTA_RESET:
            self._gsta, self._t_act, self._gflt = reg.GSTA_ACTIVATING, now, 0
        if self._gsta == reg.GSTA_ACTIVATING:
            if f.never_activates or now - self._t_act < self.config.activation_time:
                return
            if f.activation_fault:
                self._gflt = 0x0D
                return
            self._gsta = reg.GSTA_ACTIVE
            self._gobj = reg.GOBJ_AT_POSITION
        if (self._gflt or f.fault_code) in reg.MAJOR_FAULTS:
            self._moving = False
            return
        if not r.gto or not self._moving:
            return
        speed = self.config.speed_min + (self.config.speed_max - self.config.speed_min) * r.speed / 255.0
        rate = 255.0 * speed / self.config.stroke  # counts/s
        target = float(r.position)
        step = rate * dt
        obj = self._object_count()
        if target > self._pos:  # closing
            stop_at = min(target, obj) if obj is not None and obj >= self._pos - 1e-9 else target
            self._pos = min(self._pos + step, stop_at)
            if self._pos >= stop_at - 1e-9:
                self._moving = False
                if stop_at < target:
                    self._gobj = reg.GOBJ_CONTACT_CLOSING
                    if f.fault_on_contact:
                        self._gflt = f.fault_on_contact
                else:
                    self._gobj = reg.GOBJ_AT_POSITION
        else:
            self._pos = max(self._pos - step, target)
            if self._pos <= target + 1e-9:
                self._moving = False
                self._gobj = reg.GOBJ_AT_POSITION

    def _write(self, regs: list[int]) -> None:
        now = time.monotonic()
        self._advance(now)
        old = self.request
        new = reg.Request.from_registers(regs)
        self.request = new
        if new.gto and self._gsta != reg.GSTA_ACTIVE and new.act and self._gsta != reg.GSTA_ACTIVATING:
            self._gflt = 0x07
        elif new.gto and self._gsta == reg.GSTA_ACTIVATING:
            self._gflt = 0x05
        if new.gto and self._gsta == reg.GSTA_ACTIVE and (not old.gto or new.position != old.position
                                                           or abs(self._pos - new.position) > 0.5):
            if self._gflt in (0x05, 0x07):
                self._gflt = 0
            self._moving = True
            self._gobj = reg.GOBJ_MOVING
        self._advance(now)

    # --- Modbus RTU -------------------------------------------------------------------------------
    def _serve(self) -> None:
        buf = b""
        t_last = time.monotonic()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.01)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if ready:
                try:
                    chunk = os.read(self._master, 512)
                except OSError:
                    return
                if buf and now - t_last > 0.05:  # a stale partial frame: resynchronise
                    buf = b""
                buf += chunk
                t_last = now
            while buf:
                n = self._frame_length(buf)
                if n is None or len(buf) < n:
                    break
                frame, buf = buf[:n], buf[n:]
                self._handle(frame)
            if buf and now - t_last > 0.05:
                self.bad_frames += 1
                buf = b""

    @staticmethod
    def _frame_length(buf: bytes) -> int | None:
        if len(buf) < 2:
            return None
        fc = buf[1]
        if fc in (3, 4, 6):
            return 8
        if fc == 16:
            return 9 + buf[6] if len(buf) >= 7 else None
        return len(buf)  # unknown function: take what arrived, the CRC check decides

    def _handle(self, frame: bytes) -> None:
        if len(frame) < 4 or crc16(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
            self.bad_frames += 1
            return
        if frame[0] != self.config.slave_id:
            return
        self.requests += 1
        f = self.faults
        if f.silent or (f.drop_every and self.requests % f.drop_every == 0):
            return
        pdu = self._reply_pdu(frame)
        reply = with_crc(bytes([frame[0]]) + pdu)
        self.replies += 1
        if f.corrupt_crc_every and self.replies % f.corrupt_crc_every == 0:
            reply = reply[:-2] + bytes([reply[-2] ^ 0xFF, reply[-1]])
        if self.config.reply_delay:
            time.sleep(self.config.reply_delay)
        try:
            os.write(self._master, reply)
        except OSError:
            pass

    # --- register model (modbus.RegisterModel; called with the lock held) -------------------
    def status_registers(self) -> list[int]:
        self._advance(time.monotonic())
        return self._status().registers()

    def request_registers(self) -> list[int]:
        return self.request.registers()

    def write_request(self, regs: list[int]) -> None:
        self._write(regs)

    def _reply_pdu(self, frame: bytes) -> bytes:
        with self._lock:
            return reply_pdu(self, frame[1:-2])
