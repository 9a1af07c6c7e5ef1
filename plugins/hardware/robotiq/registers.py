"""Robotiq 2F-85 / 2F-140 register map (Modbus RTU, slave 9) as pure functions.

Robot output (request) registers, three 16-bit holding registers from ``0x03E8`` written with
function 16; each register holds two bytes, high byte first:

=======  ==========================================================================
byte 0   ACTION REQUEST: bit 0 ``rACT`` (activate), bit 3 ``rGTO`` (go to), bit 4
         ``rATR`` (automatic release), bit 5 ``rARD`` (release direction)
byte 1-2 reserved (0)
byte 3   POSITION REQUEST ``rPR`` 0-255 (0 = open, 255 = closed)
byte 4   SPEED ``rSP`` 0-255
byte 5   FORCE ``rFR`` 0-255 (caps the motor current)
=======  ==========================================================================

Robot input (status) registers, three from ``0x07D0`` read with function 4 (or 3):

=======  ==========================================================================
byte 0   GRIPPER STATUS: bit 0 ``gACT``, bit 3 ``gGTO``, bits 4-5 ``gSTA`` (0 reset, 1
         activation in progress, 3 activation complete), bits 6-7 ``gOBJ`` (0 moving, 1
         stopped by contact while opening, 2 stopped by contact while closing, 3 at the
         requested position)
byte 1   reserved
byte 2   FAULT STATUS: low nibble ``gFLT`` (table :data:`FAULTS`), high nibble ``kFLT``
byte 3   POSITION REQUEST ECHO ``gPR``
byte 4   POSITION ``gPO`` 0-255
byte 5   CURRENT ``gCU`` (× 10 mA)
=======  ==========================================================================

Source: Robotiq 2F-85/2F-140 instruction manual, "Control" chapter (registers, fault table).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

SLAVE_ID: int = 9
"""Default Modbus slave id of a Robotiq gripper."""
OUTPUT_ADDRESS: int = 0x03E8
"""First robot-output (request) register."""
INPUT_ADDRESS: int = 0x07D0
"""First robot-input (status) register."""
N_REGISTERS: int = 3
"""Both blocks are three registers (six bytes)."""

RACT, RGTO, RATR, RARD = 0x01, 0x08, 0x10, 0x20

GSTA_RESET, GSTA_ACTIVATING, GSTA_ACTIVE = 0, 1, 3
GOBJ_MOVING, GOBJ_CONTACT_OPENING, GOBJ_CONTACT_CLOSING, GOBJ_AT_POSITION = 0, 1, 2, 3

FAULTS: dict[int, str] = {
    0x00: "no fault",
    0x05: "priority fault: action delayed, the activation (re-activation) must complete first",
    0x06: "priority fault: the gripper is in its automatic-release state",
    0x07: "priority fault: the activation bit must be set prior to an action",
    0x08: "minor fault: maximum operating temperature exceeded, wait for cool-down",
    0x09: "minor fault: no communication during at least 1 second",
    0x0A: "major fault: under minimum operating voltage (check the 24 V supply)",
    0x0B: "major fault: automatic release in progress",
    0x0C: "major fault: internal fault, contact Robotiq support",
    0x0D: "major fault: activation fault, check that nothing blocks the fingers",
    0x0E: "major fault: overcurrent triggered",
    0x0F: "major fault: automatic release completed",
}
"""``gFLT`` codes and their meaning."""

MAJOR_FAULTS = frozenset(range(0x0A, 0x10))
"""Faults that need a re-activation (``rACT`` 0 then 1) to clear."""


def fault_text(code: int) -> str:
    """Human-readable text of a ``gFLT`` code."""
    return FAULTS.get(code, f"unknown fault {code:#04x}")


@dataclass(frozen=True)
class Request:
    """The robot-output block: action bits, position/speed/force requests (0-255 each)."""

    act: bool = False
    gto: bool = False
    atr: bool = False
    ard: bool = False
    position: int = 0
    speed: int = 0
    force: int = 0

    def registers(self) -> list[int]:
        """The three 16-bit register values to write at :data:`OUTPUT_ADDRESS`."""
        for name in ("position", "speed", "force"):
            v = getattr(self, name)
            if not 0 <= v <= 255:
                raise ValueError(f"{name} request {v} outside 0..255")
        action = (RACT if self.act else 0) | (RGTO if self.gto else 0) | (RATR if self.atr else 0) | \
                 (RARD if self.ard else 0)
        return [action << 8, self.position & 0xFF, ((self.speed & 0xFF) << 8) | (self.force & 0xFF)]

    @classmethod
    def from_registers(cls, regs: list[int]) -> "Request":
        """Decode three register values."""
        action = (regs[0] >> 8) & 0xFF
        return cls(bool(action & RACT), bool(action & RGTO), bool(action & RATR), bool(action & RARD),
                   regs[1] & 0xFF, (regs[2] >> 8) & 0xFF, regs[2] & 0xFF)


@dataclass(frozen=True)
class Status:
    """The robot-input block, decoded."""

    gact: int = 0
    ggto: int = 0
    gsta: int = 0
    gobj: int = 0
    gflt: int = 0
    kflt: int = 0
    gpr: int = 0
    gpo: int = 0
    gcu: int = 0

    def registers(self) -> list[int]:
        """The three register values (what a gripper returns)."""
        b0 = (self.gact & 1) | ((self.ggto & 1) << 3) | ((self.gsta & 3) << 4) | ((self.gobj & 3) << 6)
        b2 = (self.gflt & 0x0F) | ((self.kflt & 0x0F) << 4)
        return [b0 << 8, (b2 << 8) | (self.gpr & 0xFF), ((self.gpo & 0xFF) << 8) | (self.gcu & 0xFF)]

    @classmethod
    def from_registers(cls, regs: list[int]) -> "Status":
        """Decode three register values read at :data:`INPUT_ADDRESS`."""
        if len(regs) != N_REGISTERS:
            raise ValueError(f"expected {N_REGISTERS} status registers, got {len(regs)}")
        b0 = (regs[0] >> 8) & 0xFF
        b2 = (regs[1] >> 8) & 0xFF
        return cls(gact=b0 & 1, ggto=(b0 >> 3) & 1, gsta=(b0 >> 4) & 3, gobj=(b0 >> 6) & 3, gflt=b2 & 0x0F,
                   kflt=(b2 >> 4) & 0x0F, gpr=regs[1] & 0xFF, gpo=(regs[2] >> 8) & 0xFF, gcu=regs[2] & 0xFF)

    @property
    def activated(self) -> bool:
        """Activation complete (``gSTA`` = 3 and ``gACT``)."""
        return self.gsta == GSTA_ACTIVE and self.gact == 1


def crc16(data: bytes) -> int:
    """Modbus CRC-16 (polynomial 0xA001 reflected, initial 0xFFFF) of ``data``."""
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(pdu: bytes) -> bytes:
    """``pdu`` (address + function + data) followed by its CRC, low byte first."""
    return pdu + struct.pack("<H", crc16(pdu))


def crc_ok(frame: bytes) -> bool:
    """True when the last two bytes of ``frame`` are the CRC of the rest."""
    return len(frame) >= 4 and crc16(frame[:-2]) == struct.unpack("<H", frame[-2:])[0]
