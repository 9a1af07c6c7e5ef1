"""The *sim service*: a separate ``cell emulate sunrise --plant pybullet`` process serves its
simulated D435i camera and the simulator's privileged state (the oracle) over loopback TCP.

The arm speaks FRI (UDP) and the gripper Modbus TCP (:mod:`cell.plugins.hardware.robotiq.modbus`),
as the real devices do. A real RealSense has no network protocol and a real cell has no oracle,
so these two travel over this small protocol instead. It is loopback only on both ends: the
server binds 127.0.0.0/8 (or ::1) and drops any other peer; the client refuses another host.

**Framing** (both directions, one request → one reply, in order, on one TCP connection)::

    magic        4 bytes   b"CSIM"
    header_len   uint32 big-endian   1 … 1 MiB
    payload_len  uint32 big-endian   requests ≤ 64 KiB, replies ≤ 256 MiB
    header       UTF-8 JSON object (header_len bytes)
    payload      raw array bytes (payload_len bytes)

A header may describe arrays in the payload: ``"arrays": [{"name", "dtype", "shape",
"offset", "nbytes"}]`` (dtype ``uint8``, ``uint16``, ``float32`` or ``float64``, C order, little
endian); every array must lie inside the payload and its nbytes match dtype × shape.

**Request** header: ``{"v": 1, "id": N, "op": "...", "args": {...}}``. **Reply**:
``{"v": 1, "id": N, "ok": true, "result": {...}, "arrays": [...]}`` or ``{"v": 1, "id": N,
"ok": false, "error": {"code", "type", "message"}}``. Error codes: ``bad_frame`` (wrong magic or
a length over the limits: the server replies, then closes the connection, since the framing
can no longer be trusted), ``malformed`` (header not a UTF-8 JSON object), ``version``,
``unknown_op``, ``bad_args``, ``failed`` (the simulation raised; ``type`` is the exception's
class, e.g. ``NothingGrounded``). The client raises :class:`SimServiceError` (or the named
:class:`cell.core.errors.CellError` subclass for ``failed``).

**Operations** (SI units, poses 4×4 row-major nested lists, metres):

========================  ==========================================================================
``hello``                 ``{protocol: "cell-sim", version, plant, fri_client_port, gripper:
                          {protocol: "modbus-tcp", host, port, unit} | null}``
``capture``               ``{intrinsics: {fx, fy, cx, cy, width, height}, T_world_cam, timestamp}``
                          + arrays ``rgb`` (H×W×3 uint8) and ``depth`` (H×W float32, m)
``reset`` ``{seed}``      the scene for ``seed``; returns the task (below)
``task``                  ``{instruction, target_id, base_id, action, target_span, base_span,
                          template_id}``
``true_grounding``        args ``{width, height}``; ``{target, base: {box_xyxy, score, phrase, span},
                          image_size, instruction, action}``
``true_poses``            ``{T_cam_target, T_cam_base, T_cam_assembly}`` (frame of the last capture)
``verify``                ``{success, assembly_error_mm, rotation_error_deg, details}``
``identify``              args ``{grounding}`` (as ``true_grounding`` returns); ``{target_id, base_id}``
========================  ==========================================================================

Every operation that touches the simulation runs on the emulator thread between two FRI
cycles (:meth:`Plant.call`), exactly as for an in-process emulator: a ``reset`` teleports the
arm, the emulated app restarts the overlay and the client rebases on the new ipo position.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import structlog

from cell.core import errors as cell_errors
from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation, PoseResult, \
    Verification
from cell.core.errors import ConfigError, DriverFault, NotConnected
from cell.core.oracle import Task
from cell.plugins.hardware.loopback import LoopbackTcpServer, recv_exact
from cell.plugins.hardware.loopback import require_loopback as _require_loopback

log = structlog.get_logger(__name__)

PROTOCOL = "cell-sim"
VERSION = 1
MAGIC = b"CSIM"
MAX_HEADER = 1 << 20
MAX_REQUEST_PAYLOAD = 64 << 10
MAX_REPLY_PAYLOAD = 256 << 20
DTYPES = ("uint8", "uint16", "float32", "float64")
_PREFIX = struct.Struct(">4sII")


class SimServiceError(DriverFault):
    """The sim service answered with an error, or spoke something that is not its protocol.
    ``code``: ``bad_frame``, ``malformed``, ``version``, ``unknown_op``, ``bad_args``,
    ``failed`` or ``protocol`` (a malformed reply, client side); ``type``: the exception class
    on the server for ``failed``."""

    def __init__(self, message: str, *, code: str, type: str = "") -> None:  # noqa: A002 - wire field name
        super().__init__(message)
        self.code = code
        self.type = type


class _BadRequest(Exception):
    def __init__(self, code: str, message: str, *, fatal: bool = False) -> None:
        super().__init__(message)
        self.code = code
        self.fatal = fatal


def bad_args(message: str) -> Exception:
    """The exception a handler raises for arguments it cannot use (reply code ``bad_args``)."""
    return _BadRequest("bad_args", message)


def arg_int(args: dict[str, Any], name: str, lo: int = 0, hi: int = (1 << 31) - 1) -> int:
    """``args[name]`` as an int in [lo, hi], else a ``bad_args`` error."""
    v = args.get(name)
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise bad_args(f"{name!r} must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def require_loopback(host: str, what: str = "the sim service") -> str:
    """``host`` (``localhost`` → 127.0.0.1) if it is a loopback address, else :class:`ConfigError`."""
    return _require_loopback(host, what)


# --- framing ----------------------------------------------------------------------------------


def encode_frame(header: dict[str, Any], arrays: dict[str, np.ndarray] | None = None) -> bytes:
    """One frame: ``header`` (JSON) plus ``arrays`` described in ``header["arrays"]``."""
    parts: list[bytes] = []
    descr = []
    off = 0
    for name, a in (arrays or {}).items():
        a = np.ascontiguousarray(a)
        if a.dtype.name not in DTYPES:
            raise ValueError(f"array {name!r}: dtype {a.dtype} not in {DTYPES}")
        b = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        descr.append({"name": name, "dtype": a.dtype.name, "shape": list(a.shape), "offset": off, "nbytes": len(b)})
        parts.append(b)
        off += len(b)
    if descr:
        header = {**header, "arrays": descr}
    head = json.dumps(header, default=_json_default, allow_nan=True).encode()
    return _PREFIX.pack(MAGIC, len(head), off) + head + b"".join(parts)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def decode_arrays(header: dict[str, Any], payload: bytes) -> dict[str, np.ndarray]:
    """The arrays a header describes, checked against the payload (ValueError otherwise)."""
    out: dict[str, np.ndarray] = {}
    descr = header.get("arrays", [])
    if not isinstance(descr, list):
        raise ValueError("'arrays' must be a list")
    for d in descr:
        if not isinstance(d, dict):
            raise ValueError("array descriptor must be an object")
        name, dtype, shape, off, nb = d.get("name"), d.get("dtype"), d.get("shape"), d.get("offset"), d.get("nbytes")
        if not isinstance(name, str) or dtype not in DTYPES or not isinstance(shape, list) \
                or not all(isinstance(s, int) and s >= 0 for s in shape) or not isinstance(off, int) \
                or not isinstance(nb, int):
            raise ValueError(f"bad array descriptor {d!r}")
        dt = np.dtype(dtype).newbyteorder("<")
        if int(np.prod(shape, dtype=np.int64)) * dt.itemsize != nb or off < 0 or off + nb > len(payload):
            raise ValueError(f"array {name!r} does not fit its descriptor / the payload")
        out[name] = np.frombuffer(payload, dtype=dt, count=nb // dt.itemsize, offset=off).reshape(shape) \
            .astype(dt.newbyteorder("="))
    return out


def read_frame(sock: socket.socket, max_payload: int) -> tuple[dict[str, Any], bytes] | None:
    """The next frame from ``sock`` (None on a clean end of stream). Raises
    :class:`_BadRequest` for wrong magic, sizes over the limits or a malformed header."""
    pre = recv_exact(sock, _PREFIX.size)
    if pre is None:
        return None
    magic, hlen, plen = _PREFIX.unpack(pre)
    if magic != MAGIC:
        raise _BadRequest("bad_frame", f"wrong magic {magic!r} (expected {MAGIC!r})", fatal=True)
    if not 1 <= hlen <= MAX_HEADER or plen > max_payload:
        raise _BadRequest("bad_frame", f"header {hlen} B / payload {plen} B over the limits "
                                       f"({MAX_HEADER} B / {max_payload} B)", fatal=True)
    head = recv_exact(sock, hlen)
    payload = recv_exact(sock, plen) if plen else b""
    if head is None or payload is None:
        return None
    try:
        header = json.loads(head.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _BadRequest("malformed", f"header is not UTF-8 JSON: {exc}") from None
    if not isinstance(header, dict):
        raise _BadRequest("malformed", "header is not a JSON object")
    return header, payload


# --- (de)serialisation of the oracle's data -----------------------------------------------------


def _mat(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"{name} must be 4x4")
    return a


def _span(v: Any) -> tuple[int, int] | None:
    return None if v is None else (int(v[0]), int(v[1]))


def task_to_json(t: Task) -> dict[str, Any]:
    return {"instruction": t.instruction, "target_id": t.target_id, "base_id": t.base_id, "action": t.action,
            "target_span": t.target_span, "base_span": t.base_span, "template_id": t.template_id}


def task_from_json(d: dict[str, Any]) -> Task:
    return Task(instruction=str(d["instruction"]), target_id=int(d["target_id"]), base_id=int(d["base_id"]),
                action=str(d["action"]), target_span=_span(d.get("target_span")), base_span=_span(d.get("base_span")),
                template_id=d.get("template_id"))


def _phrase_to_json(p: GroundedPhrase) -> dict[str, Any]:
    return {"box_xyxy": np.asarray(p.box_xyxy, dtype=np.float64).tolist(), "score": float(p.score),
            "phrase": p.phrase, "span": p.span, "block_type": p.block_type}


def grounding_to_json(g: GroundingResult) -> dict[str, Any]:
    return {"target": _phrase_to_json(g.target), "base": _phrase_to_json(g.base), "image_size": list(g.image_size),
            "instruction": g.instruction, "action": g.action}


def grounding_from_json(d: dict[str, Any]) -> GroundingResult:
    def ph(x: dict[str, Any]) -> GroundedPhrase:
        bt = x.get("block_type")
        return GroundedPhrase(np.asarray(x["box_xyxy"], dtype=np.float64), float(x["score"]), str(x.get("phrase", "")),
                              _span(x.get("span")), None if bt is None else str(bt))
    w, h = d["image_size"]
    return GroundingResult(ph(d["target"]), ph(d["base"]), (int(w), int(h)), str(d.get("instruction", "")),
                           d.get("action"))


def poses_to_json(p: PoseResult) -> dict[str, Any]:
    return {"T_cam_target": p.T_cam_target.tolist(), "T_cam_base": p.T_cam_base.tolist(),
            "T_cam_assembly": p.T_cam_assembly.tolist(), "target_score": p.target_score,
            "base_score": p.base_score, "assembly_score": p.assembly_score}


def poses_from_json(d: dict[str, Any]) -> PoseResult:
    return PoseResult(_mat(d["T_cam_target"], "T_cam_target"), _mat(d["T_cam_base"], "T_cam_base"),
                      _mat(d["T_cam_assembly"], "T_cam_assembly"), float(d.get("target_score", 1.0)),
                      float(d.get("base_score", 1.0)), float(d.get("assembly_score", 1.0)))


def verification_to_json(v: Verification) -> dict[str, Any]:
    return {"success": bool(v.success), "assembly_error_mm": v.assembly_error_mm,
            "rotation_error_deg": v.rotation_error_deg, "details": dict(v.details)}


def verification_from_json(d: dict[str, Any]) -> Verification:
    def f(x: Any) -> float | None:
        return None if x is None else float(x)
    return Verification(success=bool(d["success"]), assembly_error_mm=f(d.get("assembly_error_mm")),
                        rotation_error_deg=f(d.get("rotation_error_deg")), details=dict(d.get("details") or {}))


# --- server -----------------------------------------------------------------------------------


Handler = Callable[[dict[str, Any]], "tuple[dict[str, Any], dict[str, np.ndarray] | None]"]


class SimService(LoopbackTcpServer):
    """The server: ``handlers`` maps an op name to ``fn(args) -> (result, arrays | None)``;
    ``hello`` is answered from ``info``. Loopback only (:class:`ConfigError` otherwise);
    ``port`` 0 = any free port (see :attr:`address`). One thread per connection, at most
    ``max_connections``."""

    what = "the sim service"

    def __init__(self, handlers: dict[str, Handler], *, info: dict[str, Any] | None = None, host: str = "127.0.0.1",
                 port: int = 0, max_connections: int = 4) -> None:
        super().__init__(host, port, max_connections)
        self.handlers = dict(handlers)
        self.info = dict(info or {})
        self.requests = 0
        self.errors: dict[str, int] = {}

    def start(self) -> "SimService":
        """Bind (loopback), listen, and accept on a daemon thread."""
        super().start()
        log.info("sim service listening", address=self.address, ops=sorted(self.handlers))
        return self

    def _error_reply(self, rid: Any, code: str, message: str, etype: str = "") -> bytes:
        self.errors[code] = self.errors.get(code, 0) + 1
        log.warning("sim service error reply", code=code, type=etype, message=message)
        return encode_frame({"v": VERSION, "id": rid, "ok": False,
                             "error": {"code": code, "type": etype, "message": message}})

    def _serve(self, conn: socket.socket) -> None:
        try:
            while not self._stop.is_set():
                try:
                    frame = read_frame(conn, MAX_REQUEST_PAYLOAD)
                except _BadRequest as exc:
                    conn.sendall(self._error_reply(None, exc.code, str(exc)))
                    if exc.fatal:
                        return
                    continue
                if frame is None:
                    return
                conn.sendall(self._handle(*frame))
        except OSError:
            return
        finally:
            self._drop(conn)

    def _handle(self, header: dict[str, Any], payload: bytes) -> bytes:
        self.requests += 1
        rid = header.get("id")
        if header.get("v") != VERSION:
            return self._error_reply(rid, "version", f"protocol version {header.get('v')!r} not supported "
                                                     f"(this service speaks {VERSION})")
        op = header.get("op")
        args = header.get("args", {})
        if not isinstance(args, dict):
            return self._error_reply(rid, "bad_args", "'args' must be a JSON object")
        if op == "hello":
            return encode_frame({"v": VERSION, "id": rid, "ok": True,
                                 "result": {"protocol": PROTOCOL, "version": VERSION, **self.info}})
        fn = self.handlers.get(op) if isinstance(op, str) else None
        if fn is None:
            return self._error_reply(rid, "unknown_op", f"unknown op {op!r}; known: "
                                                        f"{', '.join(['hello', *sorted(self.handlers)])}")
        try:
            result, arrays = fn(args)
        except _BadRequest as exc:
            return self._error_reply(rid, exc.code, f"{op}: {exc}")
        except Exception as exc:  # noqa: BLE001 - reported to the client as data
            return self._error_reply(rid, "failed", str(exc), type(exc).__name__)
        return encode_frame({"v": VERSION, "id": rid, "ok": True, "result": result}, arrays)


# --- client -----------------------------------------------------------------------------------


def _cell_error_class(name: str) -> type[cell_errors.CellError] | None:
    cls = getattr(cell_errors, name, None)
    if isinstance(cls, type) and issubclass(cls, cell_errors.CellError):
        return cls
    return None


@dataclass(frozen=True)
class SimHello:
    """What ``hello`` says about the emulator: its plant, the FRI client port it sends to, and
    its Modbus TCP gripper (``gripper_host``/``gripper_port``/``gripper_unit``; None: none)."""

    plant: str
    fri_client_port: int | None
    gripper_host: str | None
    gripper_port: int | None
    gripper_unit: int


class SimClient:
    """A connection to a sim service on loopback ``host``:``port``. Thread-safe (one request
    at a time); ``timeout`` (s) per request — a scene reset or a verification may take a few
    seconds on a loaded machine."""

    def __init__(self, host: str = "127.0.0.1", port: int = 30300, *, timeout: float = 120.0) -> None:
        self.host = require_loopback(host, "the sim service client")
        if not 1 <= int(port) <= 65535:
            raise ConfigError(f"sim service port {port} out of range")
        self.port = int(port)
        self.timeout = float(timeout)
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._id = 0

    def connect(self) -> SimHello:
        """Connect and say hello; raises :class:`NotConnected` when nothing listens there and
        :class:`SimServiceError` when the peer does not speak this protocol."""
        if self._sock is None:
            try:
                self._sock = socket.create_connection((self.host, self.port), timeout=min(self.timeout, 10.0))
            except OSError as exc:
                raise NotConnected(f"no sim service at {self.host}:{self.port} ({exc}): start "
                                   f"`cell emulate sunrise --plant pybullet --sim-port {self.port}` "
                                   f"and use the port it announces") from None
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock.settimeout(self.timeout)
        r, _ = self.request("hello")
        if r.get("protocol") != PROTOCOL or r.get("version") != VERSION:
            raise SimServiceError(f"{self.host}:{self.port} is not a {PROTOCOL} v{VERSION} service: {r}",
                                  code="protocol")
        g = r.get("gripper") or {}
        return SimHello(plant=str(r.get("plant", "")), fri_client_port=r.get("fri_client_port"),
                        gripper_host=g.get("host"), gripper_port=g.get("port"), gripper_unit=int(g.get("unit", 9)))

    def close(self) -> None:
        """Close the connection. Idempotent."""
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None

    def request(self, op: str, **args: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Send one request and return ``(result, arrays)``; raises :class:`SimServiceError`
        (or the server's :class:`CellError` subclass for a failed operation),
        :class:`NotConnected` when the connection is gone."""
        with self._lock:
            sock = self._sock
            if sock is None:
                raise NotConnected(f"sim service {self.host}:{self.port}: not connected")
            self._id += 1
            rid = self._id
            try:
                sock.sendall(encode_frame({"v": VERSION, "id": rid, "op": op, "args": args}))
                frame = read_frame(sock, MAX_REPLY_PAYLOAD)
            except socket.timeout:
                self._drop()
                from cell.core.devices import DeviceTimeout
                raise DeviceTimeout(f"sim service {self.host}:{self.port}: no reply to {op!r} within "
                                    f"{self.timeout:.0f} s") from None
            except _BadRequest as exc:
                self._drop()
                raise SimServiceError(f"sim service {self.host}:{self.port}: malformed reply to {op!r}: {exc}",
                                      code="protocol") from None
            except OSError as exc:
                self._drop()
                raise NotConnected(f"sim service {self.host}:{self.port}: connection lost ({exc})") from None
            if frame is None:
                self._drop()
                raise NotConnected(f"sim service {self.host}:{self.port} closed the connection (emulator stopped?)")
        header, payload = frame
        if header.get("id") != rid:
            raise SimServiceError(f"sim service reply id {header.get('id')!r} for request {rid}", code="protocol")
        if not header.get("ok"):
            e = header.get("error") or {}
            code, etype, msg = str(e.get("code", "")), str(e.get("type", "")), str(e.get("message", ""))
            cls = _cell_error_class(etype) if code == "failed" else None
            typed: Exception | None = None
            if cls is not None:
                try:
                    typed = cls(msg)
                except TypeError:  # a class that needs more than a message
                    typed = None
            if typed is not None:
                raise typed
            raise SimServiceError(f"sim service {op!r}: {code}: {msg}" + (f" ({etype})" if etype else ""),
                                  code=code, type=etype)
        try:
            arrays = decode_arrays(header, payload)
        except ValueError as exc:
            raise SimServiceError(f"sim service reply to {op!r}: {exc}", code="protocol") from None
        result = header.get("result")
        if not isinstance(result, dict):
            raise SimServiceError(f"sim service reply to {op!r} has no result object", code="protocol")
        return result, arrays

    def _drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # --- typed operations ---------------------------------------------------------------------

    def capture(self) -> Observation:
        """One RGB-D frame of the simulated D435i with its pose (as the emulator rendered it)."""
        r, a = self.request("capture")
        if "rgb" not in a:
            raise SimServiceError("capture reply without an rgb array", code="protocol")
        k = r["intrinsics"]
        intr = CameraIntrinsics(fx=float(k["fx"]), fy=float(k["fy"]), cx=float(k["cx"]), cy=float(k["cy"]),
                                width=int(k["width"]), height=int(k["height"]))
        return Observation(rgb=a["rgb"], camera=Camera(intr, _mat(r["T_world_cam"], "T_world_cam")),
                           timestamp=float(r["timestamp"]), depth=a.get("depth"))

    def reset(self, seed: int) -> Task:
        return task_from_json(self.request("reset", seed=int(seed))[0])

    def task(self) -> Task:
        return task_from_json(self.request("task")[0])

    def true_grounding(self, observation_size: tuple[int, int]) -> GroundingResult:
        w, h = observation_size
        return grounding_from_json(self.request("true_grounding", width=int(w), height=int(h))[0])

    def true_poses(self) -> PoseResult:
        return poses_from_json(self.request("true_poses")[0])

    def verify(self) -> Verification:
        return verification_from_json(self.request("verify")[0])

    def identify(self, grounding: GroundingResult) -> dict[str, int | None]:
        r = self.request("identify", grounding=grounding_to_json(grounding))[0]
        return {k: (None if r.get(k) is None else int(r[k])) for k in ("target_id", "base_id")}
