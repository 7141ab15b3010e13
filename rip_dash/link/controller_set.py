"""The controller set of the rig link: a :class:`FirmwareSpec` as the bytes CTRL_PART carries.

The layout is docs/protocol.md's "controller set" table: a 28-byte head (sample period [µs],
counts per rev, Vmax [V], the catch window [rad], ``nc`` and flags), the compensator's matrices
row-major as float32, the reset and catch-copy bytes, and the swing-up's 11 constants. The
device's arm-angle limit is its own, so ``spec.theta_limit`` is not sent.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from rip_dash.firmware.spec import FirmwareSpec
from rip_dash.link.protocol import MAX_PART, ProtocolError, crc16

__all__ = [
    "HEAD",
    "MATRICES",
    "SWINGUP_FIELDS",
    "ControllerSet",
    "decode_set",
    "encode_set",
    "set_length",
    "set_parts",
]

#: ts_us, counts_theta, counts_alpha, vmax, catch_enter, catch_exit, nc, flags, reserved.
HEAD = struct.Struct("<IIIfffBBH")
#: The float32 arrays after the head, in order, as (FirmwareSpec attribute, shape given nc).
MATRICES: tuple[tuple[str, str], ...] = (
    ("Ac", "nc,nc"), ("Bc", "nc,2"), ("Cc", "nc"), ("Dc", "2"), ("Ec", "nc"),
    ("Ce", "4,nc"), ("De", "4,2"), ("x0_gain", "nc,2"), ("wrap_gain", "nc"),
)  # fmt: skip
#: The swing-up's constants, in the set's order (rip_dash.firmware.spec.SwingUp).
SWINGUP_FIELDS = ("c", "b", "mr2", "d", "mu", "Er", "amax", "kc", "kd", "a_m", "b_m")
_F_SWING, _F_COPY = 0x01, 0x02


def _shape(text: str, nc: int) -> tuple[int, ...]:
    return tuple(nc if part == "nc" else int(part) for part in text.split(","))


def encode_set(spec: FirmwareSpec) -> bytes:
    """The set's bytes for ``spec`` (float32 coefficients; the head's ``ts`` in whole µs)."""
    nc = spec.nc
    ts_us = round(spec.ts * 1e6)
    if abs(ts_us - spec.ts * 1e6) > 1e-6 * ts_us:
        raise ProtocolError(f"the sample period {spec.ts} s is not a whole number of microseconds")
    flags = (_F_SWING if spec.swingup is not None else 0) | (_F_COPY if spec.catch_copy else 0)
    out = bytearray(
        HEAD.pack(ts_us, spec.counts_theta, spec.counts_alpha, spec.vmax, spec.catch_enter,
                  spec.catch_exit, nc, flags, 0)
    )  # fmt: skip
    for name, _ in MATRICES:
        out += np.asarray(getattr(spec, name), dtype="<f4").tobytes()
    out += bytes(int(r) for r in spec.reset)
    if spec.catch_copy:
        out += np.asarray(spec.catch_copy, dtype="i1").tobytes()
    if spec.swingup is not None:
        out += np.array([getattr(spec.swingup, f) for f in SWINGUP_FIELDS], dtype="<f4").tobytes()
    return bytes(out)


@dataclass(frozen=True, slots=True)
class ControllerSet:
    """A decoded set: the head's fields and the arrays (float32 values as float64)."""

    ts_us: int
    counts_theta: int
    counts_alpha: int
    vmax: float
    catch_enter: float
    catch_exit: float
    nc: int
    arrays: dict[str, np.ndarray]
    reset: tuple[bool, ...]
    catch_copy: tuple[int, ...]
    swingup: tuple[float, ...] | None


def set_length(nc: int, flags: int) -> int:
    """Bytes of a set with ``nc`` states and ``flags``."""
    floats = sum(int(np.prod(_shape(s, nc))) for _, s in MATRICES)
    return HEAD.size + 4 * floats + nc + (nc if flags & _F_COPY else 0) + (44 if flags & _F_SWING else 0)


def decode_set(data: bytes) -> ControllerSet:
    """Read a set (:func:`encode_set`'s inverse up to float32 rounding); ProtocolError if malformed."""
    data = bytes(data)
    if len(data) < HEAD.size:
        raise ProtocolError(f"a controller set has at least {HEAD.size} bytes, not {len(data)}")
    ts_us, ct, ca, vmax, cin, cout, nc, flags, _ = HEAD.unpack_from(data)
    if nc < 1 or flags & ~(_F_SWING | _F_COPY) or len(data) != set_length(nc, flags):
        raise ProtocolError(f"malformed controller set (nc {nc}, flags {flags:#x}, {len(data)} bytes)")
    pos, arrays = HEAD.size, {}
    for name, s in MATRICES:
        shape = _shape(s, nc)
        count = int(np.prod(shape))
        arrays[name] = np.frombuffer(data, "<f4", count, pos).astype(float).reshape(shape)
        pos += 4 * count
    reset = tuple(bool(b) for b in data[pos : pos + nc])
    pos += nc
    copy: tuple[int, ...] = ()
    if flags & _F_COPY:
        copy = tuple(int(v) for v in np.frombuffer(data, "i1", nc, pos))
        pos += nc
    swing = None
    if flags & _F_SWING:
        swing = tuple(float(v) for v in np.frombuffer(data, "<f4", 11, pos))
    return ControllerSet(ts_us, ct, ca, vmax, cin, cout, nc, arrays, reset, copy, swing)


def set_parts(data: bytes) -> tuple[int, int, list[tuple[int, bytes]]]:
    """``(total, crc, [(offset, part), ...])``: what CTRL_BEGIN and the CTRL_PARTs carry."""
    parts = [(off, data[off : off + MAX_PART]) for off in range(0, len(data), MAX_PART)]
    return len(data), crc16(data), parts
