"""The FRI loop: one UDP socket, one controller endpoint, one session, published to shared memory.

:class:`FriLoop` runs in the FRI loop process (:mod:`.loop_process`), never in the process that
does perception and planning, so it keeps time while they run. Every cycle it waits for a
datagram, checks where it came from, hands it to :class:`FriSession` (which decodes, checks and
answers through the :class:`JointStreamer`), sends the reply to the controller endpoint and
publishes the state to the :class:`SharedLink`.

**One endpoint.** Only datagrams from ``controller_host`` are considered; the first one the
session accepts pins its source port too (or ``controller_port`` fixes it from the start).
From then on every datagram from another address or port is dropped, counted
(``foreign_datagrams``) and never answered, and replies go to the pinned endpoint only.

**What ends the loop:** the socket failing, the controller silent for the receive timeout
(only accepted datagrams count), or the driving process closing the control pipe (or dying).
Nothing a datagram contains ends it.

**Late loop.** Every datagram is timed by the kernel's receive stamp (:mod:`.stamps`), not by
the moment the loop read it. When several of the controller's datagrams queued up while the loop
was late (a busy machine), each is handled in order as the controller cycle it is, with its own
arrival time, so the client's clock still sees the controller's period and the stream advances a
row per controller cycle; they are counted (``queued_datagrams``).
"""

from __future__ import annotations

import gc
import os
import select
import socket
import time
from dataclasses import dataclass

import numpy as np

from cell.core.errors import NotConnected, SafetyViolation
from cell.plugins.hardware.iiwa import stamps
from cell.plugins.hardware.iiwa._log import get_logger
from cell.plugins.hardware.iiwa.link import ErrKind, F, I, SharedLink, T
from cell.plugins.hardware.iiwa.session import DEFAULT_MAX_SEQUENCE_JUMP, FriSession
from cell.plugins.hardware.iiwa.streamer import JointStreamer, StreamJob

log = get_logger(__name__)

MAX_QUEUED = 64
"""Datagrams read in one go when several queued up behind the first (the rest wait a cycle)."""

_COUNTERS = (("received", I.RECEIVED), ("replies", I.REPLIES), ("decode_errors", I.DECODE_ERRORS),
             ("bad_id", I.BAD_ID), ("stale", I.STALE), ("seq_jump", I.SEQ_JUMP), ("invalid", I.INVALID),
             ("unanswered", I.UNANSWERED), ("client_errors", I.CLIENT_ERRORS))


@dataclass(frozen=True)
class LoopSettings:
    """``controller_host`` (IPv4), ``controller_port`` (None: pinned on the first accepted
    datagram), ``receive_timeout`` (s; None: max(10 ms, 5 × sendPeriod)), ``connect_timeout``
    (s to the first accepted datagram)."""

    controller_host: str
    controller_port: int | None
    receive_timeout: float | None
    connect_timeout: float


class FriLoop:
    """The loop over ``sock`` (bound, non-blocking) for ``streamer``'s arm; ``control`` is the
    read end of the pipe from the driving process (a byte: look at the requests; end of file:
    stop)."""

    def __init__(self, sock: socket.socket, control: int, link: SharedLink, streamer: JointStreamer,
                 settings: LoopSettings, max_sequence_jump: int | None = None) -> None:
        self.sock = sock
        stamps.enable(sock)
        self.control = control
        self.link = link
        self.streamer = streamer
        self.settings = settings
        jump = DEFAULT_MAX_SEQUENCE_JUMP if max_sequence_jump is None else max_sequence_jump
        self.session = FriSession(streamer, n_joints=streamer.n, max_sequence_jump=jump)
        self.pinned: tuple[str, int] | None = (
            (settings.controller_host, settings.controller_port) if settings.controller_port else None)
        self.foreign = 0
        self.queued = 0
        """Datagrams from the controller host found already queued behind the one the loop read
        (the loop was late for them); each was handled as its own cycle."""
        self._job: StreamJob | None = None
        self._job_id = 0
        self._cancel_seen = 0
        self._last_ok: float | None = None
        self._n_timing = 0
        self._last_rx: float | None = None
        self._last_error: str | None = None
        self._published_error: str | None = None
        self._socket_errors = 0
        self._send_errors = 0

    # --- requests from the driving process -------------------------------------------------------

    def _requests(self) -> None:
        li = self.link.i
        sub = int(li[I.SUBMIT])
        if sub != self._job_id:
            rows = int(li[I.ROWS])
            self._job_id = sub
            if 1 <= rows <= self.link.stream.shape[0]:
                job = StreamJob(np.array(self.link.stream[:rows]))
                try:
                    self.streamer.submit(job)
                    self._job = job
                except Exception as exc:  # noqa: BLE001 - reported to the driving process
                    job.error = exc
                    self._job = job
                    job.done.set()
            else:
                job = StreamJob(np.zeros((1, self.streamer.n)))
                job.error = NotConnected(f"stream of {rows} rows refused by the FRI loop")
                job.done.set()
                self._job = job
        can = int(li[I.CANCEL])
        if can != self._cancel_seen:
            self._cancel_seen = can
            self.streamer.cancel(self.link.text(T.CANCEL_REASON) or "cancelled")

    # --- publishing ------------------------------------------------------------------------------

    def _publish(self, lost: str | None = None, alive: bool = True) -> None:
        lk, s, st = self.link, self.session, self.streamer
        li, lf = lk.i, lk.f
        lk.begin_write()
        li[I.ALIVE] = 1 if alive else 0
        li[I.CONNECTED] = 1 if s.counters.received > 0 else 0
        li[I.STATE] = int(s.state)
        li[I.QUALITY] = int(s.quality)
        li[I.SAFETY] = int(s.safety_state)
        li[I.PERIOD_MS] = s.send_period_ms
        li[I.MULT] = s.receive_multiplier
        li[I.MONITOR_SEQ] = s.monitor_seq
        c = s.counters
        for name, idx in _COUNTERS:
            li[idx] = getattr(c, name)
        li[I.FOREIGN] = self.foreign
        li[I.QUEUED] = self.queued
        li[I.REFUSED] = st.refused
        li[I.N_TIMING] = self._n_timing
        li[I.SOCKET_ERRORS] = self._socket_errors
        li[I.SEND_ERRORS] = self._send_errors
        if self.pinned is not None and not li[I.PINNED]:
            li[I.PINNED] = 1
            li[I.PINNED_PORT] = self.pinned[1]
            li[I.PINNED_IP] = int.from_bytes(socket.inet_aton(self.pinned[0]), "big")
        n = st.n
        m = s.measured_q
        li[I.HAS_MEASURED] = 0 if m is None else 1
        if m is not None:
            lf[F.MEASURED:F.MEASURED + n] = m
        ipo = s.ipo_q
        li[I.HAS_IPO] = 0 if ipo is None else 1
        if ipo is not None:
            lf[F.IPO:F.IPO + n] = ipo
        ext = s.external_torque
        li[I.HAS_EXTERNAL] = 0 if ext is None else 1
        if ext is not None:
            lf[F.EXTERNAL:F.EXTERNAL + n] = ext
        cmd = s.commanded_q_reported
        if cmd is not None:
            lf[F.COMMANDED:F.COMMANDED + n] = cmd
        li[I.HAS_HOLD] = 0 if st.hold is None else 1
        if st.hold is not None:
            lf[F.HOLD:F.HOLD + n] = st.hold
        lf[F.TIMESTAMP] = s.timestamp if s.message else 0.0
        lf[F.MAX_STEP] = st.max_step_seen
        lf[F.MAX_RATIO] = st.max_step_ratio
        lf[F.PERIOD_OWN] = st.period(s) if s.send_period_ms else 0.0
        job = self._job
        if job is not None:
            li[I.JOB_ACK] = self._job_id
            li[I.JOB_INDEX] = job.index
            lf[F.JOB_MAX_STEP] = job.max_step
            if job.done.is_set() and li[I.JOB_DONE] != self._job_id:
                self._publish_outcome(job)
        if lost is not None:
            lk.set_text(T.LOST, lost)
        if self._last_error is not self._published_error:
            lk.set_text(T.LAST_ERROR, self._last_error)
            lk.set_text(T.LAST_DROP, s.last_drop)
            self._published_error = self._last_error
        lk.end_write()

    def _publish_outcome(self, job: StreamJob) -> None:
        lk, li, lf = self.link, self.link.i, self.link.f
        err = job.error
        li[I.JOB_STATUS] = 1 if err is None else 2
        li[I.ERR_JOINT] = -1
        kind = ErrKind.NONE
        if isinstance(err, SafetyViolation):
            kind = ErrKind.SAFETY
            names = self.streamer.guard.names
            li[I.ERR_JOINT] = names.index(err.joint) if err.joint in names else -1
            lf[F.ERR_VALUE] = np.nan if err.value is None else float(err.value)
            lf[F.ERR_LIMIT] = np.nan if err.limit is None else float(err.limit)
            lk.set_text(T.ERR_QUANTITY, err.quantity)
        elif isinstance(err, NotConnected):
            kind = ErrKind.NOT_CONNECTED
        elif err is not None:
            kind = ErrKind.DRIVER
        li[I.ERR_KIND] = int(kind)
        lk.set_text(T.JOB_ERROR, None if err is None else str(err))
        li[I.JOB_DONE] = self._job_id
        self._job = None

    # --- the loop --------------------------------------------------------------------------------

    def run(self) -> str:
        """Run until stopped or lost; returns why it ended."""
        gc.collect()
        gc.freeze()
        gc.disable()
        why = "stopped"
        try:
            why = self._loop()
        except Exception as exc:  # noqa: BLE001 - reported, never silent
            why = f"FRI loop failed: {type(exc).__name__}: {exc}"
            log.error("fri loop failed", error=why)
        finally:
            gc.enable()
            self.streamer.cancel(f"FRI connection lost: {why}")
            self._publish(lost=why, alive=False)
        return why

    def _timeout(self) -> float:
        s = self.session
        if self.link.i[I.CONNECTED] and s.send_period_ms:
            return self.settings.receive_timeout or max(0.010, 5 * s.sample_time)
        return self.settings.connect_timeout

    # --- datagrams that queued up ----------------------------------------------------------------

    def _from_controller(self, addr: tuple[str, int]) -> bool:
        return addr[0] == self.settings.controller_host and (self.pinned is None or addr[1] == self.pinned[1])

    def _queued(self, sock: socket.socket) -> list[tuple[bytes, tuple[str, int], float]]:
        """The datagrams already waiting behind the one just read (oldest first, at most
        :data:`MAX_QUEUED`), each with its source and its kernel arrival time. Normally none: one
        ``recv`` that finds the socket empty."""
        out: list[tuple[bytes, tuple[str, int], float]] = []
        while len(out) < MAX_QUEUED:
            try:
                data, anc, _, addr = sock.recvmsg(2048, stamps.ANCILLARY_SIZE, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # the next blocking read reports a failing socket
            out.append((data, addr, stamps.arrival(anc)))
        return out

    def _pin(self, addr: tuple[str, int]) -> None:
        if self.pinned is None:
            self.pinned = (addr[0], addr[1])
            log.info("fri controller endpoint pinned", host=addr[0], port=addr[1])

    def _send(self, sock: socket.socket, reply: bytes, addr: tuple[str, int]) -> None:
        try:
            sock.sendto(reply, self.pinned or addr)
        except OSError as exc:
            self._send_errors += 1
            self._last_error = f"send failed: {exc}"

    def _step_queued(self, sock: socket.socket, queued: list[tuple[bytes, tuple[str, int], float]]) -> None:
        """Handle datagrams that queued up while the loop was late, in the order they arrived,
        each as its own controller cycle (its kernel arrival time on the client's clock)."""
        for data, addr, t_rx in queued:
            if not self._from_controller(addr):
                self.foreign += 1
                continue
            self.queued += 1
            self._handle(sock, data, len(data), addr, t_rx)

    def _handle(self, sock: socket.socket, payload: bytes | memoryview, n: int, addr: tuple[str, int],
                t_rx: float) -> None:
        """Step the session on one datagram from the controller host and send its reply."""
        session = self.session
        before = session.counters.received
        reply = session.step(payload, n, t_rx)
        accepted = session.counters.received != before
        if accepted:
            self._pin(addr)
            self._last_ok = t_rx
            self.link.f[F.LAST_RX] = time.time()
        elif session.last_drop and session.last_drop != self._last_error:
            self._last_error = session.last_drop
            log.debug("fri datagram dropped", why=session.last_drop)
        if reply is not None:
            self._send(sock, reply, addr)
        if accepted:
            t_done = time.monotonic()
            proc, gap = self.link.proc, self.link.gap
            i = self._n_timing % proc.shape[0]
            proc[i] = t_done - t_rx
            gap[i] = t_rx - self._last_rx if self._last_rx is not None else 0.0
            self._n_timing += 1
            self._last_rx = t_rx

    def _loop(self) -> str:
        sock, ctl = self.sock, self.control
        buf = bytearray(2048)
        view = memoryview(buf)
        t_start = time.monotonic()
        self._last_rx = None
        watched: list[socket.socket | int] = [sock, ctl]
        self._publish()
        while True:
            timeout = self._timeout()
            try:
                r, _, _ = select.select(watched, [], [], min(timeout, 0.25))
            except InterruptedError:
                continue
            if ctl in r:
                data = os.read(ctl, 64)
                if not data:
                    return "stopped by the driving process"
                self._requests()
            if sock not in r:
                now = time.monotonic()
                if self._last_ok is not None and now - self._last_ok >= timeout:
                    return f"no valid datagram from the controller for {timeout * 1e3:.0f} ms"
                if self._last_ok is None and now - t_start >= timeout:
                    return f"no valid datagram from the controller within {timeout:.1f} s"
                if self._last_ok is None:
                    gc.collect(0)
                continue
            try:
                n, anc, _, addr = sock.recvmsg_into([buf], stamps.ANCILLARY_SIZE)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError as exc:
                self._socket_errors += 1
                return f"the FRI socket failed: {exc}"
            t_rx = stamps.arrival(anc)
            self._requests()
            if not self._from_controller(addr):
                self.foreign += 1
            else:
                self._handle(sock, view, n, addr, t_rx)
            queued = self._queued(sock)
            if queued:  # the loop was late: each queued datagram is a controller cycle of its own
                self._step_queued(sock, queued)
            self._publish()
