"""Kernel receive time stamps of UDP datagrams (Linux ``SO_TIMESTAMPNS``).

A datagram's arrival is the moment the kernel queued it, not the moment a thread got round to
reading it: a reader that was descheduled or waited for the interpreter lock reads several
datagrams at once, and their read times would say the controller sent them microseconds apart.
Both ends of the FRI link (the client's loop and the Sunrise emulator) time datagrams this way.
Where the option is missing, the read time is used.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

SO_TIMESTAMPNS: int | None = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
ANCILLARY_SIZE = socket.CMSG_SPACE(16)
"""Ancillary buffer for one ``struct timespec`` (pass to ``recvmsg`` / ``recvmsg_into``)."""

MAX_AGE = 1.0
"""s; a stamp older than this (a wall clock that jumped) is taken as this old."""


def enable(sock: socket.socket) -> bool:
    """Ask the kernel to stamp every datagram ``sock`` receives; False where it cannot."""
    if SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def arrival(ancillary: list[tuple[int, int, bytes]], now: float | None = None) -> float:
    """The arrival time (s, ``time.monotonic``) of a datagram from its ancillary data: the
    kernel's stamp (wall clock) moved onto the monotonic clock, clamped to [now − MAX_AGE, now];
    ``now`` (monotonic, default the current time) when there is no stamp."""
    t = time.monotonic() if now is None else now
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack("qq", data[:16])
            age = time.time() - (sec + nsec * 1e-9)
            return t - min(max(age, 0.0), MAX_AGE)
    return t
