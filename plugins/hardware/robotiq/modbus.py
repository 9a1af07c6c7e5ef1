"""The server side of the Robotiq register protocol, shared by the gripper emulators.

* :func:`reply_pdu`: the Modbus application layer (PDU) of a 2F-140: function 3 (read holding
  registers: the request block at ``0x03E8``, or the status block), 4 (read input registers: the
  status block at ``0x07D0``) and 16 (write multiple registers: the three request registers at
  ``0x03E8``); exception 1 (illegal function) and 2 (illegal data address) otherwise, 3
  (illegal data value) for a PDU of the wrong length. The register map is :mod:`.registers`.
  The same PDUs travel in RTU frames (:mod:`.emulator`, slave id + CRC-16) and in Modbus TCP
  frames (:class:`ModbusTcpServer`, MBAP header).
* :class:`ModbusTcpServer`: Modbus TCP (MBAP framing: transaction id, protocol id 0, length,
  unit id; TCP port 502 on a real gateway) on **loopback only**. Requests for another unit id
  than the gripper's (9) get exception 0x0B (gateway target device failed to respond), as a
  Modbus TCP–RTU gateway in front of the gripper answers.

A register model (:class:`RegisterModel`) provides the gripper behind the protocol: the
pseudo-terminal emulator's timed model, or the PyBullet plant's simulated 2F-140
(:mod:`cell.plugins.hardware.iiwa.emulator.peripherals`).
"""

from __future__ import annotations

import socket
import struct
import threading
from typing import Protocol

import structlog

from cell.plugins.hardware.loopback import LoopbackTcpServer, recv_exact
from cell.plugins.hardware.robotiq import registers as reg

log = structlog.get_logger(__name__)

ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE, GATEWAY_TARGET_FAILED = 0x01, 0x02, 0x03, 0x0B
"""Modbus exception codes used here."""


class RegisterModel(Protocol):
    """A gripper as its two register blocks (called with the server's lock held)."""

    def status_registers(self) -> list[int]:
        """The three robot-input (status) registers now."""

    def request_registers(self) -> list[int]:
        """The three robot-output (request) registers last written."""

    def write_request(self, regs: list[int]) -> None:
        """Three request registers written by the master (function 16)."""


def exception_pdu(fc: int, code: int) -> bytes:
    """An exception response PDU: ``fc | 0x80`` and the exception ``code``."""
    return bytes([(fc | 0x80) & 0xFF, code])


def reply_pdu(model: RegisterModel, pdu: bytes) -> bytes:
    """The response PDU of the gripper ``model`` to the request ``pdu`` (function code and
    data, no slave id, CRC or MBAP header)."""
    if not pdu:
        return exception_pdu(0, ILLEGAL_FUNCTION)
    fc = pdu[0]
    if fc in (3, 4):
        if len(pdu) != 5:
            return exception_pdu(fc, ILLEGAL_VALUE)
        addr, count = struct.unpack(">HH", pdu[1:5])
        if addr == reg.INPUT_ADDRESS and 1 <= count <= reg.N_REGISTERS:
            regs = model.status_registers()[:count]
        elif addr == reg.OUTPUT_ADDRESS and fc == 3 and 1 <= count <= reg.N_REGISTERS:
            regs = model.request_registers()[:count]
        else:
            return exception_pdu(fc, ILLEGAL_ADDRESS)
        return bytes([fc, 2 * count]) + struct.pack(f">{count}H", *regs)
    if fc == 16:
        if len(pdu) < 6:
            return exception_pdu(fc, ILLEGAL_VALUE)
        addr, count, nbytes = struct.unpack(">HHB", pdu[1:6])
        if addr != reg.OUTPUT_ADDRESS or count != reg.N_REGISTERS or nbytes != 2 * count:
            return exception_pdu(fc, ILLEGAL_ADDRESS)
        if len(pdu) != 6 + nbytes:
            return exception_pdu(fc, ILLEGAL_VALUE)
        model.write_request(list(struct.unpack(f">{count}H", pdu[6:6 + nbytes])))
        return bytes([fc]) + struct.pack(">HH", addr, count)
    return exception_pdu(fc, ILLEGAL_FUNCTION)


class ModbusTcpServer(LoopbackTcpServer):
    """A Modbus TCP server for one gripper ``model`` (unit ``unit_id``) on ``host``:``port``
    (loopback only; port 0 = any free port, see :attr:`address`). ``start()`` serves on daemon
    threads (one per connection, at most ``max_connections``); ``close()`` stops. Every request
    is answered under one lock, so the model sees one request at a time."""

    what = "the Modbus TCP gripper server"

    def __init__(self, model: RegisterModel, *, host: str = "127.0.0.1", port: int = 0,
                 unit_id: int = reg.SLAVE_ID, max_connections: int = 4) -> None:
        super().__init__(host, port, max_connections)
        self.model = model
        self.unit_id = int(unit_id)
        self.lock = threading.Lock()
        self.requests = 0
        self.bad_frames = 0

    def start(self) -> "ModbusTcpServer":
        """Bind, listen and serve on a daemon thread."""
        super().start()
        log.info("robotiq modbus tcp server", address=self.address, unit_id=self.unit_id)
        return self

    def _serve(self, conn: socket.socket) -> None:
        try:
            while not self._stop.is_set():
                head = recv_exact(conn, 7)
                if head is None:
                    return
                tid, pid, length, unit = struct.unpack(">HHHB", head)
                if pid != 0 or not 2 <= length <= 254:
                    self.bad_frames += 1  # not Modbus TCP: framing cannot be trusted any more
                    log.warning("modbus tcp bad frame", protocol_id=pid, length=length)
                    return
                pdu = recv_exact(conn, length - 1)
                if pdu is None:
                    return
                with self.lock:
                    self.requests += 1
                    if unit != self.unit_id:
                        rep = exception_pdu(pdu[0], GATEWAY_TARGET_FAILED)
                    else:
                        rep = reply_pdu(self.model, pdu)
                conn.sendall(struct.pack(">HHHB", tid, 0, len(rep) + 1, unit) + rep)
        except OSError:
            return
        finally:
            self._drop(conn)
