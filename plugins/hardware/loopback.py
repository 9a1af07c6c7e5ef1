"""Loopback-only networking shared by the emulated devices: address checks, exact reads and a
threaded TCP server base (one daemon thread accepting, one per connection) that refuses peers
off loopback. Used by the Robotiq Modbus TCP server and the iiwa sim service."""

from __future__ import annotations

import ipaddress
import socket
import threading

import structlog

from cell.core.errors import ConfigError

log = structlog.get_logger(__name__)


def is_loopback(host: str) -> bool:
    """True for an address in 127.0.0.0/8 (or ::1) or the name ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def require_loopback(host: str, what: str) -> str:
    """``host`` (``localhost`` → 127.0.0.1) if it is a loopback address, else :class:`ConfigError`
    naming ``what``."""
    if not is_loopback(host):
        raise ConfigError(f"{what} is loopback only (127.0.0.0/8 or ::1), not {host!r}")
    return "127.0.0.1" if host == "localhost" else host


def recv_exact(sock: socket.socket, n: int) -> bytes | None:
    """Exactly ``n`` bytes from ``sock``, or None when the peer closed or the socket failed."""
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        try:
            k = sock.recv_into(view[got:], n - got)
        except OSError:
            return None
        if k == 0:
            return None
        got += k
    return bytes(buf)


class LoopbackTcpServer:
    """A TCP server bound to a loopback ``host`` (``port`` 0 = any free port, see
    :attr:`address`), at most ``max_connections`` clients; subclasses implement
    :meth:`_serve` for one connection (which must call :meth:`_drop` when it ends). ``what``
    names the server in errors and logs."""

    what = "loopback server"

    def __init__(self, host: str, port: int, max_connections: int) -> None:
        self.host = require_loopback(host, self.what)
        if not 0 <= int(port) <= 65535:
            raise ConfigError(f"{self.what}: port {port} out of range")
        self.port = int(port)
        self.max_connections = int(max_connections)
        self.address: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self._conns: set[socket.socket] = set()
        self._stop = threading.Event()

    def start(self) -> "LoopbackTcpServer":
        """Bind, listen and accept on a daemon thread; :class:`ConfigError` if the bind fails."""
        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        s = socket.socket(fam, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
        except OSError as exc:
            s.close()
            raise ConfigError(f"{self.what}: cannot bind {self.host}:{self.port}: {exc}") from None
        s.listen(self.max_connections)
        self._sock = s
        self.address = s.getsockname()[:2]
        threading.Thread(target=self._accept, name=self.what, daemon=True).start()
        return self

    def close(self) -> None:
        """Stop accepting and close every connection. Idempotent."""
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

    def __enter__(self):  # type: ignore[no-untyped-def]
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
            if not is_loopback(peer[0]) or len(self._conns) >= self.max_connections:
                log.warning("connection refused", server=self.what, peer=peer[0], connections=len(self._conns))
                conn.close()
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.add(conn)
            threading.Thread(target=self._serve, args=(conn,), name=f"{self.what} connection", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        raise NotImplementedError

    def _drop(self, conn: socket.socket) -> None:
        """Forget and close a finished connection."""
        self._conns.discard(conn)
        conn.close()
