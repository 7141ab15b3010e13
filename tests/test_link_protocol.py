"""The rig link's frames, messages and controller set (rip_dash.link; docs/protocol.md)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from rip_dash.design import Designs
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.link.controller_set import SWINGUP_FIELDS, decode_set, encode_set, set_length, set_parts
from rip_dash.link.protocol import (
    BODY,
    MAX_FRAME,
    MAX_PART,
    Frame,
    FrameDecoder,
    Msg,
    ProtocolError,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
    frame_bytes,
    pack_body,
    unpack_body,
)
from rip_dash.sim.simulate import SimSpec

TELEMETRY = {"theta_counts": 12, "alpha_counts": -2047, "volts": 1.5, "mode": 2, "faults": 0,
             "overruns": 3, "ol_left": 0, "ack_seq": 65535}  # fmt: skip


def _telemetry(seq: int) -> Frame:
    return Frame(Msg.TELEMETRY, seq, 1000 * seq, pack_body(Msg.TELEMETRY, **TELEMETRY))


def test_crc16_is_ccitt_false() -> None:
    """The catalogue's check value of CRC-16/CCITT-FALSE (reveng.sourceforge.io's CRC catalogue)."""
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF
    assert crc16(b"56789", crc16(b"1234")) == 0x29B1  # continues


@pytest.mark.parametrize("n", [0, 1, 2, 253, 254, 255, 256, 508, 509, 600])
def test_cobs_round_trips_and_has_no_zero(n: int) -> None:
    rng = random.Random(n)
    cases = [bytes(n), b"\x01" * n, bytes(rng.randrange(256) for _ in range(n)), b"\x01" * n + b"\x00"]
    for data in cases:
        enc = cobs_encode(data)
        assert 0 not in enc
        assert cobs_decode(enc) == data
        if len(data) <= 254:
            assert len(enc) == len(data) + 1  # the frame figure of docs/protocol.md
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"  # Cheshire & Baker's example


@pytest.mark.parametrize("bad", [b"\x00", b"\x05\x01", b"\x03\x01\x00", b"\x02"])
def test_cobs_rejects_what_no_encoder_makes(bad: bytes) -> None:
    if bad == b"\x02":
        with pytest.raises(ProtocolError):
            cobs_decode(b"\x03\x01")  # block past the end
        return
    with pytest.raises(ProtocolError):
        cobs_decode(bad)


def test_telemetry_frame_is_32_bytes_on_the_wire() -> None:
    """docs/protocol.md's figures: 8 + 20 + 2 decoded, +2 on the wire; 34.7 % of 921600 baud at 1 kHz."""
    wire = encode_frame(_telemetry(1))
    assert len(frame_bytes(_telemetry(1))) == 30
    assert len(wire) == 32
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert round(100 * len(wire) * 10 * 1000 / 921600, 1) == 34.7
    msg, fields, tail = unpack_body(FrameDecoder().feed(wire)[0])
    assert msg is Msg.TELEMETRY and tail == b"" and fields == TELEMETRY


def test_decoder_takes_any_chunking_and_counts_losses() -> None:
    stream = b"".join(encode_frame(_telemetry(s)) for s in [65534, 65535, 0, 3, 4])
    dec = FrameDecoder()
    got = []
    for i in range(len(stream)):  # one byte at a time
        got += dec.feed(stream[i : i + 1])
    assert [f.seq for f in got] == [65534, 65535, 0, 3, 4]
    assert dec.lost == 2 and dec.frames == 5 and dec.crc_errors == dec.bad_frames == 0
    assert FrameDecoder().feed(stream) == got


def test_decoder_drops_and_counts_every_kind_of_bad_frame() -> None:
    good = encode_frame(_telemetry(7))
    flipped = bytearray(good)
    flipped[5] ^= 0x40  # a payload bit: the CRC catches it
    short = cobs_encode(b"\x01\x82\x00") + b"\x00"
    huge = b"\x07" * 600 + b"\x00"
    other_version = encode_frame(Frame(Msg.TELEMETRY, 8, 0, pack_body(Msg.TELEMETRY, **TELEMETRY), version=2))
    dec = FrameDecoder()
    frames = dec.feed(bytes(flipped) + short + huge + b"\x00\x00" + other_version + good)
    assert dec.crc_errors == 1 and dec.bad_frames == 2
    assert [(f.seq, f.version) for f in frames] == [(8, 2), (7, 1)]
    assert dec.version_errors == 1


def test_random_bytes_never_raise_and_resync_on_the_next_frame() -> None:
    rng = random.Random(3)
    dec = FrameDecoder()
    for _ in range(200):
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
        dec.feed(junk)
    frames = dec.feed(b"\x00" + encode_frame(_telemetry(1)))
    assert [f.seq for f in frames][-1:] == [1]
    assert dec.crc_errors + dec.bad_frames > 0


def test_bodies_are_checked_on_both_sides() -> None:
    assert BODY[Msg.INFO][0].size == 30 and BODY[Msg.TELEMETRY][0].size == 20
    with pytest.raises(ProtocolError, match="fields"):
        pack_body(Msg.ARM)
    with pytest.raises(ProtocolError, match="does not fit"):
        pack_body(Msg.OL_DATA, tail=b"\x00" * 3, index=0)
    with pytest.raises(ProtocolError, match="does not fit"):
        unpack_body(Frame(Msg.ARM, 0, 0, b""))
    with pytest.raises(ProtocolError, match="unknown message type 0x7f"):
        unpack_body(Frame(0x7F, 0, 0, b""))
    with pytest.raises(ProtocolError, match="at most"):
        frame_bytes(Frame(Msg.CTRL_PART, 0, 0, b"\x01" * (MAX_FRAME)))
    _, fields, tail = unpack_body(Frame(Msg.OL_DATA, 0, 0, pack_body(Msg.OL_DATA, tail=b"\0" * 8, index=5)))
    assert fields == {"index": 5} and len(tail) == 8


def test_controller_set_round_trips_in_float32(designs: Designs) -> None:
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=1.0)
    spec = firmware_spec(designs, sim, "lqr", theta_limit_deg=90.0)
    data = encode_set(spec)
    flags = 1 | (2 if spec.catch_copy else 0)
    assert len(data) == set_length(spec.nc, flags)
    got = decode_set(data)
    assert got.ts_us == round(spec.ts * 1e6) and got.nc == spec.nc
    assert (got.counts_theta, got.counts_alpha) == (spec.counts_theta, spec.counts_alpha)
    for name, arr in got.arrays.items():
        want = np.asarray(getattr(spec, name))
        np.testing.assert_array_equal(arr, want.astype(np.float32).astype(float).reshape(arr.shape))
    assert got.reset == spec.reset
    assert got.swingup == tuple(float(np.float32(getattr(spec.swingup, f))) for f in SWINGUP_FIELDS)
    total, crc, parts = set_parts(data)
    assert total == len(data) and crc == crc16(data)
    assert b"".join(p for _, p in parts) == data and all(len(p) <= MAX_PART for _, p in parts)
    with pytest.raises(ProtocolError, match="malformed"):
        decode_set(data[:-1])
