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

import ipaddress
import socket
import struct
import threading
from typing import Protocol

import structlog

from cell.core.errors import ConfigError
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


def require_loopback_host(host: str, what: str) -> str:
    """``host`` if it is a loopback address (``localhost`` → 127.0.0.1), else :class:`ConfigError`."""
    h = "127.0.0.1" if host == "localhost" else host
    try:
        ok = ipaddress.ip_address(h).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ConfigError(f"{what} binds loopback only (127.0.0.0/8 or ::1), not {host!r}")
    return h


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        try:
            chunk = sock.recv(n - len(buf))
        except OSError:
            return None
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


class ModbusTcpServer:
    """A Modbus TCP server for one gripper ``model`` (unit ``unit_id``) on ``host``:``port``
    (loopback only; port 0 = any free port, see :attr:`address`). ``start()`` serves on daemon
    threads (one per connection, at most ``max_connections``); ``close()`` stops. Every request
    is answered under one lock, so the model sees one request at a time."""

    def __init__(self, model: RegisterModel, *, host: str = "127.0.0.1", port: int = 0,
                 unit_id: int = reg.SLAVE_ID, max_connections: int = 4) -> None:
        self.host = require_loopback_host(host, "the Modbus TCP gripper server")
        if not 0 <= int(port) <= 65535:
            raise ConfigError(f"Modbus TCP port {port} out of range")
        self.port = int(port)
        self.model = model
        self.unit_id = int(unit_id)
        self.max_connections = int(max_connections)
        self.lock = threading.Lock()
        self.requests = 0
        self.bad_frames = 0
        self._sock: socket.socket | None = None
        self._conns: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self.address: tuple[str, int] | None = None

    def start(self) -> "ModbusTcpServer":
        """Bind, listen and serve on a daemon thread."""
        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        s = socket.socket(fam, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
        except OSError as exc:
            s.close()
            raise ConfigError(f"Modbus TCP gripper server: cannot bind {self.host}:{self.port}: {exc}") from None
        s.listen(self.max_connections)
        self._sock = s
        self.address = s.getsockname()[:2]
        t = threading.Thread(target=self._accept, name="robotiq-modbus-tcp", daemon=True)
        t.start()
        self._threads.append(t)
        log.info("robotiq modbus tcp server", address=self.address, unit_id=self.unit_id)
        return self

    def close(self) -> None:
        """Stop serving and close every connection. Idempotent."""
        self._stop.set()
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None
        for c in list(self._conns):
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()
        self._conns.clear()

    def __enter__(self) -> "ModbusTcpServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _accept(self) -> None:
        while not self._stop.is_set():
            sock = self._sock
            if sock is None:
                return
            try:
                conn, peer = sock.accept()
            except OSError:
                return
            if not ipaddress.ip_address(peer[0]).is_loopback or len(self._conns) >= self.max_connections:
                log.warning("modbus tcp connection refused", peer=peer[0], connections=len(self._conns))
                conn.close()
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.add(conn)
            t = threading.Thread(target=self._serve, args=(conn,), name="robotiq-modbus-conn", daemon=True)
            t.start()

    def _serve(self, conn: socket.socket) -> None:
        try:
            while not self._stop.is_set():
                head = _recv_exact(conn, 7)
                if head is None:
                    return
                tid, pid, length, unit = struct.unpack(">HHHB", head)
                if pid != 0 or not 2 <= length <= 254:
                    self.bad_frames += 1  # not Modbus TCP: framing cannot be trusted any more
                    log.warning("modbus tcp bad frame", protocol_id=pid, length=length)
                    return
                pdu = _recv_exact(conn, length - 1)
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
            self._conns.discard(conn)
            conn.close()
