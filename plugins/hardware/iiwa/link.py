"""Shared memory between the FRI loop process and the process that drives the arm.

One :class:`multiprocessing.shared_memory.SharedMemory` block holds, as fixed numpy views:

* the **state** the loop publishes after every datagram (session state, quality, joints,
  counters, the current job's progress and outcome, texts such as the last error), written
  under a sequence lock: the loop makes the counter odd, writes, makes it even; a reader copies
  the block and retries while the counter was odd or changed (:meth:`SharedLink.snapshot`);
* the **requests** the driving process writes (a submitted stream's rows and length, the
  submit and cancel counters, a cancel reason), each written before the counter that
  announces it;
* two timing rings (processing time, a datagram's kernel arrival → its reply sent, and the
  inter-arrival gap, s) that the loop fills and readers take percentiles of.

Nothing in it is a Python object: both sides index preallocated arrays, so publishing allocates
nothing.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

MAGIC = 0x46524931  # "FRI1"
TEXT_BYTES = 512
_INTS = 64
_FLOATS = 128


class I(enum.IntEnum):
    """Indices of the integer block."""

    MAGIC = 0
    SEQ = 1
    ALIVE = 2
    """1 while the loop runs; 0 after it ended (``LOST`` text says why)."""
    CONNECTED = 3
    STATE = 4
    QUALITY = 5
    SAFETY = 6
    PERIOD_MS = 7
    MULT = 8
    MONITOR_SEQ = 9
    HAS_MEASURED = 10
    HAS_IPO = 11
    HAS_HOLD = 12
    FOREIGN = 13
    PINNED = 14
    PINNED_PORT = 15
    PINNED_IP = 16
    RECEIVED = 17
    REPLIES = 18
    DECODE_ERRORS = 19
    BAD_ID = 20
    STALE = 21
    SEQ_JUMP = 22
    INVALID = 23
    UNANSWERED = 24
    CLIENT_ERRORS = 25
    REFUSED = 26
    N_TIMING = 27
    JOB_ACK = 28
    """The submit counter of the last request the loop took."""
    JOB_DONE = 29
    """The submit counter of the last job that ended."""
    JOB_STATUS = 30
    """0 running or none, 1 finished, 2 failed."""
    JOB_INDEX = 31
    ERR_KIND = 32
    ERR_JOINT = 33
    """Joint index of a SafetyViolation, -1 for none."""
    SOCKET_ERRORS = 34
    SEND_ERRORS = 35
    REALTIME = 36
    PID = 37
    HAS_EXTERNAL = 38
    """1 when the last monitoring message carried ``externalTorque``."""
    QUEUED = 39
    """The controller's datagrams the loop found already queued behind the one it read (it was late)."""
    # requests (written by the driving process only)
    SUBMIT = 48
    ROWS = 49
    CANCEL = 50


class F(enum.IntEnum):
    """Indices of the float block (7-vectors take seven slots)."""

    MEASURED = 0
    IPO = 8
    COMMANDED = 16
    HOLD = 24
    TIMESTAMP = 32
    MAX_STEP = 33
    MAX_RATIO = 34
    JOB_MAX_STEP = 35
    ERR_VALUE = 36
    ERR_LIMIT = 37
    LAST_RX = 38
    """Unix time (s) of the last accepted datagram."""
    PERIOD_OWN = 39
    """The command period the loop measured on its own clock (s)."""
    EXTERNAL = 40
    """``monitorData.externalTorque`` (N·m), seven slots."""


class T(enum.IntEnum):
    """Text slots (``TEXT_BYTES`` UTF-8 bytes each, NUL padded)."""

    LOST = 0
    LAST_ERROR = 1
    JOB_ERROR = 2
    ERR_QUANTITY = 3
    CANCEL_REASON = 4
    LAST_DROP = 5


class ErrKind(enum.IntEnum):
    """How a job's error crosses the process boundary."""

    NONE = 0
    SAFETY = 1
    DRIVER = 2
    NOT_CONNECTED = 3


@dataclass(frozen=True)
class Layout:
    """Byte offsets of the block for ``n`` joints, a stream of ``capacity`` rows and timing
    rings of ``window`` samples."""

    n: int
    capacity: int
    window: int

    @property
    def ints(self) -> int:
        return 0

    @property
    def floats(self) -> int:
        return _INTS * 8

    @property
    def texts(self) -> int:
        return self.floats + _FLOATS * 8

    @property
    def rings(self) -> int:
        return self.texts + len(T) * TEXT_BYTES

    @property
    def stream(self) -> int:
        return self.rings + 2 * self.window * 8

    @property
    def size(self) -> int:
        return self.stream + self.capacity * self.n * 8


class SharedLink:
    """The views over one shared block. Create with ``create=True`` in the driving process
    (it owns and unlinks the block), attach by ``name`` in the loop process."""

    def __init__(self, layout: Layout, name: str | None = None, create: bool = False) -> None:
        self.layout = layout
        self.shm = shared_memory.SharedMemory(name=name, create=create, size=layout.size if create else 0)
        self._owner = create
        buf = self.shm.buf
        lo = layout
        self.i = np.ndarray((_INTS,), dtype=np.int64, buffer=buf, offset=lo.ints)
        self.f = np.ndarray((_FLOATS,), dtype=np.float64, buffer=buf, offset=lo.floats)
        self.t = np.ndarray((len(T), TEXT_BYTES), dtype=np.uint8, buffer=buf, offset=lo.texts)
        self.proc = np.ndarray((lo.window,), dtype=np.float64, buffer=buf, offset=lo.rings)
        self.gap = np.ndarray((lo.window,), dtype=np.float64, buffer=buf, offset=lo.rings + lo.window * 8)
        self.stream = np.ndarray((lo.capacity, lo.n), dtype=np.float64, buffer=buf, offset=lo.stream)
        if create:
            self.i[:] = 0
            self.f[:] = 0.0
            self.t[:] = 0
            self.i[I.MAGIC] = MAGIC
            self.i[I.ERR_JOINT] = -1
        elif int(self.i[I.MAGIC]) != MAGIC:
            raise ValueError(f"shared block {name!r} is not an FRI link")

    @property
    def name(self) -> str:
        return self.shm.name

    # --- texts ------------------------------------------------------------------------------------

    def set_text(self, slot: T, text: str | None) -> None:
        """Write ``text`` (truncated to the slot) into ``slot``; None clears it."""
        row = self.t[slot]
        row[:] = 0
        if text:
            b = text.encode("utf-8", "replace")[: TEXT_BYTES - 1]
            row[: len(b)] = np.frombuffer(b, dtype=np.uint8)

    @staticmethod
    def _decode(row: np.ndarray) -> str | None:
        b = row.tobytes().split(b"\0", 1)[0]
        return b.decode("utf-8", "replace") if b else None

    def text(self, slot: T) -> str | None:
        return self._decode(self.t[slot])

    # --- the state's sequence lock -----------------------------------------------------------------

    def begin_write(self) -> None:
        self.i[I.SEQ] += 1

    def end_write(self) -> None:
        self.i[I.SEQ] += 1

    def snapshot(self, tries: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A consistent copy of the (int, float, text) blocks."""
        for _ in range(tries):
            s0 = int(self.i[I.SEQ])
            if s0 & 1:
                continue
            i, f, t = self.i.copy(), self.f.copy(), self.t.copy()
            if int(self.i[I.SEQ]) == s0:
                return i, f, t
        return self.i.copy(), self.f.copy(), self.t.copy()

    def close(self) -> None:
        """Drop the views and the mapping; the creator also unlinks the block."""
        for name in ("i", "f", "t", "proc", "gap", "stream"):
            if hasattr(self, name):
                delattr(self, name)
        try:
            self.shm.close()
        except BufferError:
            return
        if self._owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
