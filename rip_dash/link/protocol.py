"""Frames and messages of the rig link, version 1: the contract is ``docs/protocol.md``.

A frame is ``version u8, type u8, seq u16, t_us u32, body, crc u16`` (little-endian), the CRC
being CRC-16/CCITT-FALSE of everything before it; on the wire it is COBS-encoded and ends in one
``0x00``. :func:`encode_frame` makes those bytes; :class:`FrameDecoder` takes bytes as they
arrive, in any chunks, and returns the valid frames, counting what it drops. The message bodies
are :data:`BODY` structs, packed by :func:`pack_body` and read by :func:`unpack_body`.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import Any

from rip_dash.errors import RipDashError

__all__ = [
    "BODY",
    "HEADER",
    "MAX_BODY",
    "MAX_FRAME",
    "MAX_OL_SAMPLES",
    "MAX_PART",
    "MIN_FRAME",
    "VERSION",
    "Fault",
    "Frame",
    "FrameDecoder",
    "LinkMode",
    "Msg",
    "Nak",
    "ProtocolError",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "encode_frame",
    "frame_bytes",
    "pack_body",
    "unpack_body",
]

#: The protocol version this module speaks.
VERSION = 1
#: The header: version, type, seq, t_us.
HEADER = struct.Struct("<BBHI")
#: Shortest and longest decoded frame [bytes]: a header and a CRC; at most 254 (one COBS block).
MIN_FRAME = HEADER.size + 2
MAX_FRAME = 254
#: Longest body [bytes].
MAX_BODY = MAX_FRAME - MIN_FRAME
#: Most bytes of the controller set in one CTRL_PART, and voltages in one OL_DATA.
MAX_PART = 200
MAX_OL_SAMPLES = 48


class ProtocolError(RipDashError):
    """A message cannot be encoded or decoded (one-line message)."""


class Msg(enum.IntEnum):
    """Message types (docs/protocol.md, Messages)."""

    HELLO = 0x01
    HEARTBEAT = 0x02
    ARM = 0x03
    DISARM = 0x04
    STOP = 0x05
    CTRL_BEGIN = 0x10
    CTRL_PART = 0x11
    CTRL_COMMIT = 0x12
    OL_DATA = 0x20
    INFO = 0x81
    TELEMETRY = 0x82
    ACK = 0x83
    NAK = 0x84


class LinkMode(enum.IntEnum):
    """The device's mode in TELEMETRY (0..3 are the exported controller's RIP_MODE_*)."""

    OFF = 0
    SWING = 1
    BALANCE = 2
    FAULT = 3
    OPEN_LOOP = 4


class Fault(enum.IntFlag):
    """Latched fault bits in TELEMETRY."""

    THETA_LIMIT = 0x01
    WATCHDOG = 0x02
    NONFINITE = 0x04
    OVERRUN = 0x08


class Nak(enum.IntEnum):
    """NAK reasons."""

    VERSION = 1
    TYPE = 2
    LENGTH = 3
    NO_CONTROLLER = 4
    NOT_AT_REST = 5
    FAULTED = 6
    SET_CRC = 7
    SET_TS = 8
    SET_COUNTS = 9
    SET_VMAX = 10
    SET_TOO_BIG = 11
    SET_BAD = 12
    OL_ORDER = 13
    OL_EMPTY = 14
    ARMED = 15


#: Fixed-size bodies: (struct, field names). CTRL_PART and OL_DATA have a fixed head and a tail.
BODY: dict[Msg, tuple[struct.Struct, tuple[str, ...]]] = {
    Msg.HELLO: (struct.Struct("<"), ()),
    Msg.HEARTBEAT: (struct.Struct("<"), ()),
    Msg.ARM: (struct.Struct("<B"), ("what",)),
    Msg.DISARM: (struct.Struct("<"), ()),
    Msg.STOP: (struct.Struct("<"), ()),
    Msg.CTRL_BEGIN: (struct.Struct("<HH"), ("total", "crc")),
    Msg.CTRL_PART: (struct.Struct("<H"), ("offset",)),
    Msg.CTRL_COMMIT: (struct.Struct("<"), ()),
    Msg.OL_DATA: (struct.Struct("<I"), ("index",)),
    Msg.INFO: (
        struct.Struct("<BBHIIIffHBBH"),
        tuple(
            "fw_major fw_minor flags ts_us counts_theta counts_alpha vmax theta_limit watchdog_ms "
            "max_nc reserved ol_capacity".split()
        ),
    ),
    Msg.TELEMETRY: (
        struct.Struct("<iifBBHHH"),
        ("theta_counts", "alpha_counts", "volts", "mode", "faults", "overruns", "ol_left", "ack_seq"),
    ),
    Msg.ACK: (struct.Struct("<BH"), ("of_type", "of_seq")),
    Msg.NAK: (struct.Struct("<BHB"), ("of_type", "of_seq", "reason")),
}
#: Types whose body has a tail after the fixed head: the tail's (min, max) bytes and item size.
_TAIL: dict[Msg, tuple[int, int, int]] = {
    Msg.CTRL_PART: (1, MAX_PART, 1),
    Msg.OL_DATA: (4, 4 * MAX_OL_SAMPLES, 4),
}


def _crc16_bitwise(data: bytes, crc: int) -> int:
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


_CRC_TABLE = tuple(_crc16_bitwise(bytes([i]), 0) for i in range(256))


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``: poly 0x1021, init 0xFFFF, MSB first, no final xor.

    The catalogue's check value: ``crc16(b"123456789") == 0x29B1``. ``crc`` continues a CRC.
    """
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing of ``data``: the same bytes with no zero among them.

    Each block is a code byte ``c`` and ``c - 1`` data bytes; a block with ``c < 255`` stands
    for its bytes followed by a zero (the last block's zero is not there). Data of at most 254
    bytes grows by exactly one byte.
    """
    data = bytes(data)
    out = bytearray()
    i, n = 0, len(data)
    while True:
        j = i
        while j < n and data[j] != 0 and j - i < 254:
            j += 1
        out.append(j - i + 1)
        out += data[i:j]
        if j >= n:
            return bytes(out)
        i = j if j - i == 254 else j + 1  # a full block stands for no zero; any other consumes one


def cobs_decode(data: bytes) -> bytes:
    """Invert :func:`cobs_encode`; :class:`ProtocolError` on bytes no encoder makes."""
    data = bytes(data)
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ProtocolError("not COBS: a zero code or a block past the end")
        block = data[i + 1 : end]
        if 0 in block:
            raise ProtocolError("not COBS: a zero inside a block")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame: ``type`` (an int; a :class:`Msg` when known), ``seq``, ``t_us``, ``body``."""

    type: int
    seq: int
    t_us: int
    body: bytes = b""
    version: int = VERSION


def frame_bytes(frame: Frame) -> bytes:
    """The decoded frame: header, body, CRC (no COBS, no delimiter)."""
    if len(frame.body) > MAX_BODY:
        raise ProtocolError(f"a body has at most {MAX_BODY} bytes, not {len(frame.body)}")
    head = HEADER.pack(frame.version & 0xFF, frame.type & 0xFF, frame.seq & 0xFFFF, frame.t_us & 0xFFFFFFFF)
    raw = head + frame.body
    return raw + struct.pack("<H", crc16(raw))


def encode_frame(frame: Frame) -> bytes:
    """The frame's bytes on the wire: COBS of :func:`frame_bytes`, then ``0x00``."""
    return cobs_encode(frame_bytes(frame)) + b"\x00"


@dataclass(slots=True)
class FrameDecoder:
    """Frames from a byte stream; counts what it drops (docs/protocol.md, Frames).

    :meth:`feed` returns the valid frames of any version (a device answers another version
    with a NAK, so the caller sees them and decides); ``version_errors`` counts those.
    ``lost`` counts gaps in the peer's ``seq``.
    """

    bad_frames: int = 0
    crc_errors: int = 0
    version_errors: int = 0
    lost: int = 0
    frames: int = 0
    _buf: bytearray = field(default_factory=bytearray)
    _last_seq: int | None = None
    _overflow: bool = False

    def feed(self, data: bytes) -> list[Frame]:
        """Take ``data`` (any chunk of the stream); return the frames it completes."""
        out: list[Frame] = []
        buf = self._buf
        start = 0
        while True:
            z = data.find(b"\x00", start)
            if z < 0:
                buf += data[start:]
                if len(buf) > MAX_FRAME + 1:  # longer than any frame: drop until the next 0x00
                    buf.clear()
                    self._overflow = True
                return out
            chunk = bytes(buf) + data[start:z]
            buf.clear()
            start = z + 1
            if self._overflow:
                self._overflow = False
                self.bad_frames += 1
                continue
            if not chunk:
                continue  # back-to-back delimiters: a resync, not a frame
            frame = self._frame(chunk)
            if frame is not None:
                out.append(frame)

    def _frame(self, chunk: bytes) -> Frame | None:
        try:
            raw = cobs_decode(chunk)
        except ProtocolError:
            self.bad_frames += 1
            return None
        if not MIN_FRAME <= len(raw) <= MAX_FRAME:
            self.bad_frames += 1
            return None
        (crc,) = struct.unpack_from("<H", raw, len(raw) - 2)
        if crc != crc16(raw[:-2]):
            self.crc_errors += 1
            return None
        version, typ, seq, t_us = HEADER.unpack_from(raw)
        if version != VERSION:
            self.version_errors += 1
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) & 0xFFFF
            if gap < 0x8000:  # a larger gap is a repeat or a restarted peer, not a loss
                self.lost += gap
        self._last_seq = seq
        self.frames += 1
        return Frame(typ, seq, t_us, raw[HEADER.size : -2], version)


def pack_body(msg: Msg, tail: bytes = b"", **fields: Any) -> bytes:
    """The body of ``msg`` from its fields (:data:`BODY`), plus ``tail`` for CTRL_PART / OL_DATA."""
    st, names = BODY[msg]
    if set(fields) != set(names):
        raise ProtocolError(f"{msg.name} takes the fields {names}, not {tuple(fields)}")
    body = st.pack(*(fields[n] for n in names)) + bytes(tail)
    _check_length(msg, len(body))
    return body


def _check_length(msg: Msg, n: int) -> None:
    st, _ = BODY[msg]
    if msg in _TAIL:
        lo, hi, item = _TAIL[msg]
        tail = n - st.size
        if not (lo <= tail <= hi and tail % item == 0):
            raise ProtocolError(f"{msg.name} body of {n} bytes does not fit its type")
    elif n != st.size:
        raise ProtocolError(f"{msg.name} body of {n} bytes does not fit its type ({st.size})")


def unpack_body(frame: Frame) -> tuple[Msg, dict[str, Any], bytes]:
    """``(msg, fields, tail)`` of a frame; :class:`ProtocolError` for an unknown type or a bad length."""
    try:
        msg = Msg(frame.type)
    except ValueError:
        raise ProtocolError(f"unknown message type 0x{frame.type:02x}") from None
    _check_length(msg, len(frame.body))
    st, names = BODY[msg]
    values = st.unpack_from(frame.body)
    return msg, dict(zip(names, values, strict=True)), frame.body[st.size :]
