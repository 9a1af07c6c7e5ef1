"""Pure-Python protobuf (proto2) wire codec driven by the :mod:`.fri_schema` tables.

Decoding follows the protobuf rules nanopb implements: fields in any order, unknown fields
skipped (any wire type), repeated scalars accepted packed *and* unpacked, a later singular
value overrides an earlier one, required fields checked. Encoding mimics KUKA's SDK encoder
(nanopb 0.2.8): fields in table order, required fields always written (0 when absent),
optional fields only when present, ``JointValues.value`` unpacked (tag 0x09 per double),
fields marked ``packed`` written packed, doubles little-endian fixed64.

Messages are plain dicts keyed by field name; repeated fields are lists; enums are ints;
nested messages are dicts. :class:`PositionCommandEncoder` is a precompiled template for the
per-cycle reply (the hot path), byte-identical to the generic encoder.
"""

from __future__ import annotations

import struct
from typing import Any

from cell.plugins.hardware.iiwa.fri_schema import FRI_1_15, Field, Message, Schema

_D = struct.Struct("<d")
_D_unpack = _D.unpack_from
_F32 = struct.Struct("<I")


class DecodeError(ValueError):
    """A datagram is not a valid message of the schema (truncated, bad wire type, missing
    required field)."""


class EncodeError(ValueError):
    """A value cannot be encoded (wrong type, too long, over the message size limit)."""


def encode_varint(value: int) -> bytes:
    """Protobuf base-128 varint; negative ints are written as 64-bit two's complement."""
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _read_varint(buf: bytes | bytearray | memoryview, pos: int, end: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= end:
            raise DecodeError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, pos
        shift += 7
        if shift >= 70:
            raise DecodeError("varint too long")


def _signed32(v: int) -> int:
    v &= 0xFFFFFFFFFFFFFFFF
    if v >= 1 << 63:
        v -= 1 << 64
    return int(((v + (1 << 31)) & 0xFFFFFFFF) - (1 << 31))


class _Compiled:
    """Per-message lookup tables: field number → (field, kind code, sub-message tables)."""

    __slots__ = ("msg", "by_number", "fast", "required", "repeated", "fast_doubles")

    def __init__(self, msg: Message) -> None:
        self.msg = msg
        self.by_number: dict[int, tuple[Field, int, Any]] = {}
        self.fast: dict[int, tuple[str, int, Any, bool]] = {}
        """tag (number << 3 | schema wire type) → (name, kind, sub-tables or mask or field, repeated)"""
        self.required = tuple(f.name for f in msg.fields if f.label == "required")
        self.repeated = tuple(f.name for f in msg.fields if f.label == "repeated")
        # A message made of one repeated double (JointValues, CartesianVector): decoded by one
        # struct call when its bytes have the regular unpacked or packed layout.
        self.fast_doubles: str | None = None
        if len(msg.fields) == 1 and msg.fields[0].type == "double" and msg.fields[0].label == "repeated":
            self.fast_doubles = msg.fields[0].name


# kind codes
_K_VARINT, _K_INT32, _K_DOUBLE, _K_STRING, _K_MESSAGE, _K_BOOL = range(6)


class Codec:
    """Encoder/decoder for one :class:`Schema` (default FRI 1.15)."""

    def __init__(self, schema: Schema = FRI_1_15) -> None:
        self.schema = schema
        self._c: dict[str, _Compiled] = {name: _Compiled(m) for name, m in schema.messages.items()}
        for comp in self._c.values():
            for f in comp.msg.fields:
                if f.type == "double":
                    kind = _K_DOUBLE
                elif f.type == "string":
                    kind = _K_STRING
                elif f.type == "int32":
                    kind = _K_INT32
                elif f.type == "bool":
                    kind = _K_BOOL
                elif f.is_scalar:
                    kind = _K_VARINT
                else:
                    kind = _K_MESSAGE
                comp.by_number[f.number] = (f, kind, self._c.get(f.type))
                extra: Any = self._c.get(f.type) if kind == _K_MESSAGE else f
                if kind == _K_VARINT:
                    extra = 0xFFFFFFFF if f.type == "uint32" else 0xFFFFFFFFFFFFFFFF
                comp.fast[(f.number << 3) | f.wire_type] = (f.name, kind, extra, f.label == "repeated")
        self._unpacked_structs: dict[int, struct.Struct] = {}
        self._packed_structs: dict[int, struct.Struct] = {}

    # --- decoding -----------------------------------------------------------------------------

    def decode(self, message: str, data: bytes | bytearray | memoryview, length: int | None = None) -> dict[str, Any]:
        """Decode ``data[:length]`` as ``message`` (e.g. ``"FRIMonitoringMessage"``) into a
        dict. Raises :class:`DecodeError`."""
        end = len(data) if length is None else length
        comp = self._c[message]
        try:
            if comp.fast_doubles is not None:
                v = self._doubles(comp.fast_doubles, data, 0, end)
                if v is not None:
                    return v
            return self._decode(comp, data, 0, end)
        except (IndexError, struct.error) as exc:
            raise DecodeError(f"truncated {message}: {exc}") from None

    def _doubles(self, name: str, buf: Any, pos: int, end: int) -> dict[str, list[float]] | None:
        """Fast path of a message made of one repeated double: its regular unpacked layout
        (tag 0x09 before each double) or packed layout, else None."""
        n = end - pos
        if n % 9 == 0 and n:
            k = n // 9
            if buf[pos:end:9] == b"\x09" * k:
                st = self._unpacked_structs.get(k)
                if st is None:
                    st = self._unpacked_structs[k] = struct.Struct("<" + "xd" * k)
                return {name: list(st.unpack_from(buf, pos))}
        if n >= 2 and buf[pos] == 0x0A:
            ln, p = _read_varint(buf, pos + 1, end)
            if p + ln == end and ln % 8 == 0:
                k = ln // 8
                st = self._packed_structs.get(k)
                if st is None:
                    st = self._packed_structs[k] = struct.Struct("<%dd" % k)
                return {name: list(st.unpack_from(buf, p))}
        return None

    def _decode(self, comp: _Compiled, buf: Any, pos: int, end: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        by_number = comp.fast
        read_varint = _read_varint
        d_unpack = _D_unpack
        while pos < end:
            key = buf[pos]
            if key < 0x80:
                pos += 1
            else:
                key, pos = read_varint(buf, pos, end)
            entry = by_number.get(key)
            if entry is not None:
                # the common case: a known field with its schema wire type
                name, kind, sub, rep = entry
                if kind == _K_DOUBLE:
                    if pos + 8 > end:
                        raise DecodeError(f"{comp.msg.name}: truncated fixed64")
                    v = d_unpack(buf, pos)[0]
                    pos += 8
                elif kind == _K_MESSAGE:
                    ln = buf[pos]
                    if ln < 0x80:
                        pos += 1
                    else:
                        ln, pos = read_varint(buf, pos, end)
                    sub_end = pos + ln
                    if sub_end > end:
                        raise DecodeError(f"{comp.msg.name}: length {ln} runs past the end")
                    v = None
                    if sub.fast_doubles is not None:
                        v = self._doubles(sub.fast_doubles, buf, pos, sub_end)
                    if v is None:
                        v = self._decode(sub, buf, pos, sub_end)
                    pos = sub_end
                elif kind == _K_VARINT:
                    v = buf[pos]
                    if v < 0x80:
                        pos += 1
                    else:
                        v, pos = read_varint(buf, pos, end)
                        v &= sub
                else:
                    v, pos = self._other(comp, kind, sub, buf, pos, end)
                if rep:
                    lst = out.get(name)
                    if lst is None:
                        out[name] = [v]
                    else:
                        lst.append(v)
                else:
                    out[name] = v
                continue
            pos = self._slow_field(comp, key, buf, pos, end, out)
        if pos != end:
            raise DecodeError(f"{comp.msg.name}: field runs past the end")
        for name in comp.required:
            if name not in out:
                raise DecodeError(f"{comp.msg.name}: required field {name!r} missing")
        return out

    def _other(self, comp: _Compiled, kind: int, f: Field, buf: Any, pos: int, end: int) -> tuple[Any, int]:
        """Decode a string, int32 or bool in its schema wire type."""
        if kind == _K_STRING:
            ln, pos = _read_varint(buf, pos, end)
            if pos + ln > end:
                raise DecodeError(f"{comp.msg.name}.{f.name}: string runs past the end")
            try:
                return bytes(buf[pos:pos + ln]).decode("utf-8"), pos + ln
            except UnicodeDecodeError as exc:
                raise DecodeError(f"{comp.msg.name}.{f.name}: bad UTF-8") from exc
        v, pos = _read_varint(buf, pos, end)
        return (_signed32(v) if kind == _K_INT32 else bool(v)), pos

    def _slow_field(self, comp: _Compiled, key: int, buf: Any, pos: int, end: int, out: dict[str, Any]) -> int:
        """An unknown field (skipped) or a known field in another wire type (packed
        repeated scalars); returns the new position."""
        num, wt = key >> 3, key & 7
        entry = comp.by_number.get(num)
        if wt == 0:
            _, pos = _read_varint(buf, pos, end)
        elif wt == 1:
            pos += 8
        elif wt == 5:
            pos += 4
        elif wt == 2:
            ln, pos = _read_varint(buf, pos, end)
            if entry is not None:
                f, kind, _ = entry
                if f.label != "repeated" or not f.is_scalar or f.type == "string":
                    raise DecodeError(f"{comp.msg.name}.{f.name}: wire type 2 for a {f.label} {f.type}")
                if pos + ln > end:
                    raise DecodeError(f"{comp.msg.name}.{f.name}: packed field runs past the end")
                vals = self._packed(f, kind, buf, pos, pos + ln)
                out.setdefault(f.name, []).extend(vals)
                return pos + ln
            pos += ln
        else:
            raise DecodeError(f"{comp.msg.name}: unsupported wire type {wt} (field {num})")
        if pos > end:
            raise DecodeError(f"{comp.msg.name}: field {num} runs past the end")
        if entry is not None:
            raise DecodeError(f"{comp.msg.name}.{entry[0].name}: wire type {wt} for a {entry[0].type}")
        return pos

    def _packed(self, f: Field, kind: int, buf: Any, pos: int, end: int) -> list[Any]:
        if kind == _K_DOUBLE:
            n = end - pos
            if n % 8:
                raise DecodeError(f"{f.name}: packed doubles of {n} bytes")
            return list(struct.unpack_from("<%dd" % (n // 8), buf, pos))
        vals = []
        while pos < end:
            v, pos = _read_varint(buf, pos, end)
            if kind == _K_INT32:
                v = _signed32(v)
            elif kind == _K_BOOL:
                v = bool(v)
            vals.append(v)
        return vals

    # --- encoding -----------------------------------------------------------------------------

    def encode(self, message: str, value: dict[str, Any]) -> bytes:
        """Encode the dict ``value`` as ``message``, the way the SDK's encoder does. Raises
        :class:`EncodeError` (also when the result exceeds the schema's datagram size)."""
        out = bytearray()
        self._encode(self._c[message], value, out)
        if len(out) > self.schema.max_size:
            raise EncodeError(f"{message} is {len(out)} bytes, over the {self.schema.max_size}-byte limit")
        return bytes(out)

    def _encode(self, comp: _Compiled, value: dict[str, Any], out: bytearray) -> None:
        if not isinstance(value, dict):
            raise EncodeError(f"{comp.msg.name}: expected a dict, got {type(value).__name__}")
        for f in comp.msg.fields:
            v: Any = value.get(f.name)
            _, kind, sub = comp.by_number[f.number]
            if v is None:
                if f.label != "required":
                    continue
                v = {} if kind == _K_MESSAGE else ("" if kind == _K_STRING else 0)
            if f.label == "repeated":
                if f.max_count and len(v) > f.max_count:
                    raise EncodeError(f"{comp.msg.name}.{f.name}: {len(v)} values, at most {f.max_count}")
                if f.packed:
                    payload = bytearray()
                    for x in v:
                        self._scalar(kind, f, x, payload)
                    out += encode_varint((f.number << 3) | 2)
                    out += encode_varint(len(payload))
                    out += payload
                else:
                    tag = encode_varint((f.number << 3) | f.wire_type)
                    for x in v:
                        out += tag
                        self._value(kind, f, sub, x, out)
            else:
                out += encode_varint((f.number << 3) | f.wire_type)
                self._value(kind, f, sub, v, out)

    def _value(self, kind: int, f: Field, sub: _Compiled | None, v: Any, out: bytearray) -> None:
        if kind == _K_MESSAGE:
            payload = bytearray()
            self._encode(sub, v, payload)  # type: ignore[arg-type]
            out += encode_varint(len(payload))
            out += payload
        elif kind == _K_STRING:
            b = str(v).encode("utf-8")
            out += encode_varint(len(b))
            out += b
        else:
            self._scalar(kind, f, v, out)

    @staticmethod
    def _scalar(kind: int, f: Field, v: Any, out: bytearray) -> None:
        try:
            if kind == _K_DOUBLE:
                out += _D.pack(float(v))
            else:
                iv = int(v)
                if f.type in ("uint32", "uint64") and iv < 0:
                    raise EncodeError(f"{f.name}: negative value {iv} for {f.type}")
                out += encode_varint(iv)
        except (TypeError, ValueError, OverflowError) as exc:
            if isinstance(exc, EncodeError):
                raise
            raise EncodeError(f"{f.name}: cannot encode {v!r} as {f.type}") from exc


class PositionCommandEncoder:
    """Precompiled FRICommandMessage encoder for the hot path: a header plus
    ``commandData.jointPosition`` (rad, ``n`` joints) and optionally ``jointTorque`` (N·m) or
    ``cartesianWrenchFeedForward`` (N, N·m). Byte-identical to :meth:`Codec.encode`.

    The tag bytes are derived from the schema's field numbers at construction; per call only
    the two counters' varints and the doubles are written.
    """

    def __init__(self, schema: Schema = FRI_1_15, n: int = 7) -> None:
        cmd = schema.message("FRICommandMessage")
        hdr = schema.message("MessageHeader")
        data = schema.message("MessageCommandData")
        jv = schema.message("JointValues").field("value")
        cv = schema.message("CartesianVector").field("element")
        if jv.packed or not cv.packed:
            raise ValueError("the template assumes unpacked JointValues and packed CartesianVector")
        self.n = n
        tag = lambda m, name: encode_varint((m.field(name).number << 3) | m.field(name).wire_type)  # noqa: E731
        self._hdr_tag = tag(cmd, "header")
        self._data_tag = tag(cmd, "commandData")
        self._id = tag(hdr, "messageIdentifier") + encode_varint(schema.command_id)
        self._seq_tag = tag(hdr, "sequenceCounter")
        self._refl_tag = tag(hdr, "reflectedSequenceCounter")
        vtag = encode_varint((jv.number << 3) | 1)
        if len(vtag) != 1:
            raise ValueError("JointValues.value tag must be one byte")
        self._jv_struct = struct.Struct("<" + ("B" + "d") * n)
        jv_len = self._jv_struct.size
        self._vtag = vtag[0]
        self._jp = tag(data, "jointPosition") + encode_varint(jv_len)
        self._jt = tag(data, "jointTorque") + encode_varint(jv_len)
        self._jv_len = jv_len
        self._wrench_struct = struct.Struct("<6d")
        self._wrench = (tag(data, "cartesianWrenchFeedForward") + encode_varint(2 + 48)
                        + encode_varint((cv.number << 3) | 2) + encode_varint(48))
        self._header_only_body_len = None
        v = self._vtag
        # the tag byte (an int) alternating with the n doubles
        self._pack_args: list[float] = [v] * (2 * n)

    def _header(self, seq: int, reflected: int) -> bytes:
        body = (self._id + self._seq_tag + (bytes((seq,)) if seq < 0x80 else encode_varint(seq))
                + self._refl_tag + (bytes((reflected,)) if reflected < 0x80 else encode_varint(reflected)))
        return self._hdr_tag + bytes((len(body),)) + body

    def header_only(self, seq: int, reflected: int) -> bytes:
        """A header-only reply (no commandData), as the SDK sends in IDLE-adjacent cases."""
        return self._header(seq, reflected)

    def encode(self, seq: int, reflected: int, q: list[float] | tuple[float, ...],
               torque: list[float] | tuple[float, ...] | None = None,
               wrench: list[float] | tuple[float, ...] | None = None) -> bytes:
        """Encode a command: ``seq`` (client sequence counter), ``reflected`` (the monitoring
        message's counter), ``q`` (n joint positions, rad, as Python floats), optional
        ``torque`` (n, N·m) or ``wrench`` (6)."""
        args = self._pack_args
        args[1::2] = q
        payload = self._jp + self._jv_struct.pack(*args)
        if wrench is not None:
            payload += self._wrench + self._wrench_struct.pack(*wrench)
        if torque is not None:
            args[1::2] = torque
            payload += self._jt + self._jv_struct.pack(*args)
        n = len(payload)
        return self._header(seq, reflected) + self._data_tag + (bytes((n,)) if n < 0x80 else encode_varint(n)) + payload


_DEFAULT = Codec()


def decode_monitoring(data: bytes | bytearray | memoryview, length: int | None = None) -> dict[str, Any]:
    """Decode an FRI 1.15 FRIMonitoringMessage."""
    return _DEFAULT.decode("FRIMonitoringMessage", data, length)


def decode_command(data: bytes | bytearray | memoryview, length: int | None = None) -> dict[str, Any]:
    """Decode an FRI 1.15 FRICommandMessage."""
    return _DEFAULT.decode("FRICommandMessage", data, length)


def encode_monitoring(value: dict[str, Any]) -> bytes:
    """Encode an FRI 1.15 FRIMonitoringMessage."""
    return _DEFAULT.encode("FRIMonitoringMessage", value)


def encode_command(value: dict[str, Any]) -> bytes:
    """Encode an FRI 1.15 FRICommandMessage."""
    return _DEFAULT.encode("FRICommandMessage", value)
