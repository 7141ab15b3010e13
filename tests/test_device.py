"""The rig link's device firmware (rip_dash/firmware/c, through rip_dash.firmware.device), driven
with frames made by rip_dash.link.protocol: the C link against the Python link, the table-driven
core against the Python reference and the generated C, and docs/protocol.md's Behaviour, rule by
rule."""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import math
import os
import random
import select
import struct
import subprocess
import sys
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from firmware_harness import HostController, build_host

from rip_dash.design import Designs, EstimatorSpec, design_all
from rip_dash.design.spec import DesignSpec
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.build import compile_arduino_sketch
from rip_dash.firmware.device import C_DIR, C_SOURCES, Core, Device, DeviceConfig, DeviceError, device_library
from rip_dash.firmware.device_board import (
    avr_device_run,
    device_cross,
    simavr_runner,
    simavr_serve,
    uno_link_elf,
)
from rip_dash.firmware.emit_c import c_files, selftest_counts
from rip_dash.firmware.reference import Reference
from rip_dash.firmware.sil import run_sil
from rip_dash.firmware.spec import FirmwareSpec, SwingUp
from rip_dash.link.controller_set import encode_set, set_parts
from rip_dash.link.protocol import (
    Fault,
    Frame,
    FrameDecoder,
    LinkMode,
    Msg,
    Nak,
    ProtocolError,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
    frame_bytes,
    pack_body,
    unpack_body,
)
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimSpec

HANGING = (0.0, math.pi, 0.0, 0.0)
FIVE_DEG = (0.0, math.radians(5.0), 0.0, 0.0)
LIMIT = 1.5  # the device's arm-angle limit [rad]
CFG = DeviceConfig(ts_us=1000, counts_theta=4096, counts_alpha=4096, vmax=10.0, theta_limit=LIMIT)
HALF = 2048  # alpha counts of the pendulum hanging
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lib64() -> Path:
    return device_library(f32=False)


@pytest.fixture(scope="module")
def designs_2ms(paper: PlantParams) -> Designs:
    return design_all(paper, DesignSpec(ts_fb=0.002))


@pytest.fixture(scope="module")
def swing(designs: Designs) -> FirmwareSpec:
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=8.0)
    return firmware_spec(designs, sim, "lqr", theta_limit_deg=3600.0)


@pytest.fixture(scope="module")
def balance(designs: Designs) -> FirmwareSpec:
    sim = SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=5.0)
    return firmware_spec(designs, sim, "lqr", theta_limit_deg=3600.0)


def spec32(spec: FirmwareSpec, theta_limit: float = LIMIT) -> FirmwareSpec:
    """``spec`` as a device holds it: every coefficient rounded to float32 (the set's), the
    device's own arm-angle limit (float32 in its config)."""
    r = lambda v: np.asarray(v, dtype=np.float32).astype(float)  # noqa: E731
    fields = {f: getattr(spec, f) for f in spec.__dataclass_fields__}
    for name in ("Ac", "Bc", "Cc", "Dc", "Ec", "Ce", "De", "x0_gain", "wrap_gain"):
        fields[name] = r(fields[name])
    for name in ("vmax", "catch_enter", "catch_exit"):
        fields[name] = float(r(fields[name]))
    fields["theta_limit"] = float(r(theta_limit))
    if spec.swingup is not None:
        su = spec.swingup
        fields["swingup"] = SwingUp(**{f: float(r(getattr(su, f))) for f in su.__dataclass_fields__})
    return FirmwareSpec(**fields)


def _random_counts(rng: np.random.Generator, n: int, cpr: int) -> np.ndarray:
    """Random walks of both encoders: balance, swings through +-pi and catches in one sequence."""
    th = np.cumsum(rng.integers(-3, 4, n))
    al = np.cumsum(rng.integers(-6, 7, n)) + rng.integers(-2, 3, n)
    al[n // 3 :] += np.cumsum(rng.integers(-40, 41, n - n // 3))
    return np.column_stack([th, al % (8 * cpr) - 4 * cpr])


class Host:
    """A device and the host's side of its link: frames out with a seq, frames back decoded."""

    def __init__(self, config: DeviceConfig = CFG, library: Path | None = None) -> None:
        self.dev = Device(config, library)
        self.dec = FrameDecoder()
        self.seq = 0
        self.now = 0
        self.got: list[tuple[Msg, dict, Frame]] = []
        self.pending = bytearray()

    def raw(self, data: bytes) -> None:
        self.dev.rx(data, self.now)

    def send(self, msg: Msg, tail: bytes = b"", **fields: int) -> int:
        self.seq += 1
        self.raw(encode_frame(Frame(msg, self.seq, 0, pack_body(msg, tail, **fields))))
        return self.seq

    def step(self, theta: int = 0, alpha: int = 0, n: int = 1) -> float:
        u = 0.0
        for _ in range(n):
            self.now += self.dev.config.ts_us
            u = self.dev.step(theta, alpha, self.now)
            self.pending += self.dev.tx()  # as a UART drains it
        return u

    def frames(self) -> list[tuple[Msg, dict, Frame]]:
        data = bytes(self.pending) + self.dev.tx()
        self.pending.clear()
        out = [(*unpack_body(f)[:2], f) for f in self.dec.feed(data)]
        self.got += out
        return out

    def answers(self) -> list[tuple[str, int, int]]:
        """ACK/NAK since the last call: (ACK|NAK reason name, of_type, of_seq)."""
        out = []
        for msg, f, _ in self.frames():
            if msg is Msg.ACK:
                out.append(("ACK", f["of_type"], f["of_seq"]))
            elif msg is Msg.NAK:
                out.append((Nak(f["reason"]).name, f["of_type"], f["of_seq"]))
        return out

    def telemetry(self) -> dict:
        tel = [f for m, f, _ in self.frames() if m is Msg.TELEMETRY]
        return tel[-1]

    def info(self) -> dict:
        self.send(Msg.HELLO)
        return next(f for m, f, _ in self.frames() if m is Msg.INFO)

    def load(self, set_bytes: bytes, crc: int | None = None) -> list[tuple[str, int, int]]:
        """BEGIN, PARTs, COMMIT, one sample: the answers."""
        total, good, parts = set_parts(set_bytes)
        self.send(Msg.CTRL_BEGIN, total=total, crc=good if crc is None else crc)
        for off, part in parts:
            self.send(Msg.CTRL_PART, part, offset=off)
        self.send(Msg.CTRL_COMMIT)
        self.step()
        return self.answers()


def test_hello_answers_info_then_telemetry_every_sample() -> None:
    h = Host()
    h.step(n=3)
    assert h.dev.tx() == b""  # silent until the first HELLO
    info = h.info()
    assert info == {"fw_major": 1, "fw_minor": 0, "flags": 0, "ts_us": 1000, "counts_theta": 4096,
                    "counts_alpha": 4096, "vmax": 10.0, "theta_limit": 1.5, "watchdog_ms": 100,
                    "max_nc": 8, "reserved": 0, "ol_capacity": 256}  # fmt: skip
    for k in range(5):
        h.step(theta=k, alpha=-3 * k)
    tel = h.frames()
    assert [m for m, _, _ in tel] == [Msg.TELEMETRY] * 5
    assert [(f["theta_counts"], f["alpha_counts"]) for _, f, _ in tel] == [(k, -3 * k) for k in range(5)]
    assert all(f["volts"] == 0.0 and f["mode"] == LinkMode.OFF and f["ack_seq"] == 1 for _, f, _ in tel)
    assert [fr.t_us for _, _, fr in tel] == [4000 + 1000 * k for k in range(5)]
    assert [fr.seq for _, _, fr in tel] == [1, 2, 3, 4, 5]  # INFO was 0
    assert h.dec.lost == 0 and h.dec.crc_errors == 0


BAD_CONFIG = [("ts_us", 0), ("max_nc", 9), ("vmax", -1.0), ("ol_capacity", 0), ("theta_limit", float("nan")),
              ("counts_alpha", 1.5)]  # fmt: skip


@pytest.mark.parametrize(("field", "value"), BAD_CONFIG)
def test_bad_config_refused(field: str, value: object) -> None:
    kwargs = {"ts_us": 1000, "counts_theta": 2048, "counts_alpha": 4096, "vmax": 10.0, "theta_limit": 1.5}
    kwargs[field] = value
    with pytest.raises(DeviceError, match=field):
        DeviceConfig(**kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------- the C link vs the Python link


class CLink:
    """rip_link.c through ctypes."""

    def __init__(self) -> None:
        lib = ctypes.CDLL(str(device_library()))
        u8p, u32 = ctypes.c_char_p, ctypes.c_uint32
        lib.rip_crc16.argtypes, lib.rip_crc16.restype = [u8p, u32, ctypes.c_uint16], ctypes.c_uint16
        lib.rip_cobs_encode.argtypes, lib.rip_cobs_encode.restype = [u8p, u32, ctypes.c_void_p], u32
        lib.rip_cobs_decode.argtypes = [u8p, u32, ctypes.c_void_p, u32]
        lib.rip_cobs_decode.restype = ctypes.c_int32
        lib.rip_frame_encode.argtypes = [ctypes.c_uint8, ctypes.c_uint8, ctypes.c_uint16, u32, u8p, u32,
                                         ctypes.c_void_p]  # fmt: skip
        lib.rip_frame_encode.restype = u32
        lib.rip_decoder_byte.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_void_p]
        self.lib = lib
        self.out = ctypes.create_string_buffer(4096)
        self.dec = (ctypes.c_uint64 * (lib.rip_decoder_size() // 8 + 1))()
        lib.rip_decoder_init.argtypes = [ctypes.c_void_p]
        lib.rip_decoder_init(self.dec)

    def crc(self, data: bytes) -> int:
        return self.lib.rip_crc16(data, len(data), 0xFFFF)

    def cobs(self, data: bytes) -> bytes:
        n = self.lib.rip_cobs_encode(data, len(data), self.out)
        return self.out.raw[:n]

    def uncobs(self, data: bytes) -> bytes | None:
        n = self.lib.rip_cobs_decode(data, len(data), self.out, 4096)
        return None if n < 0 else self.out.raw[:n]

    def frame(self, f: Frame) -> bytes:
        n = self.lib.rip_frame_encode(f.version, f.type, f.seq, f.t_us, f.body, len(f.body), self.out)
        return self.out.raw[:n]

    def feed(self, data: bytes) -> list[Frame]:
        class F(ctypes.Structure):
            _fields_ = [("version", ctypes.c_uint8), ("type", ctypes.c_uint8), ("seq", ctypes.c_uint16),
                        ("t_us", ctypes.c_uint32), ("body", ctypes.POINTER(ctypes.c_uint8)),
                        ("n", ctypes.c_uint32)]  # fmt: skip

        out, f = [], F()
        for b in data:
            if self.lib.rip_decoder_byte(self.dec, b, ctypes.byref(f)):
                out.append(Frame(f.type, f.seq, f.t_us, bytes(f.body[: f.n]), f.version))
        return out

    def counts(self) -> tuple[int, int, int]:
        words = np.frombuffer(bytes(self.dec), dtype="<u4")
        return tuple(int(v) for v in words[:3])  # rip_decoder_t starts: frames, bad_frames, crc_errors


def test_c_link_is_the_python_link_on_random_frames() -> None:
    """Both ways: the C encodes every random frame to the Python's bytes, each decodes the other's,
    and on random bytes the two COBS decoders agree on what they refuse."""
    c, rng = CLink(), random.Random(17)
    assert c.crc(b"123456789") == 0x29B1 == crc16(b"123456789")
    py_dec, wire, c_wire = FrameDecoder(), bytearray(), bytearray()
    frames = []
    for k in range(400):
        n = rng.choice([0, 1, 2, 20, 243, 244, rng.randrange(245)])
        body = bytes(rng.choice([0, 0, 255, rng.randrange(256)]) for _ in range(n))
        f = Frame(rng.randrange(256), rng.randrange(65536), rng.randrange(2**32), body, rng.choice([1, 1, 2]))
        assert c.frame(f) == encode_frame(f), k
        assert c.crc(frame_bytes(f)[:-2]) == crc16(frame_bytes(f)[:-2])
        frames.append(f)
        wire += encode_frame(f)
        c_wire += c.frame(f)
    assert c.feed(bytes(wire)) == frames  # the C decodes the Python's frames
    assert py_dec.feed(bytes(c_wire)) == frames  # and the Python the C's
    for _ in range(300):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        assert c.cobs(data) == cobs_encode(data)
        assert c.uncobs(cobs_encode(data)) == data
        junk = bytes(rng.choice([0, 1, 2, 3, 255, rng.randrange(256)]) for _ in range(rng.randrange(1, 40)))
        try:
            expect: bytes | None = cobs_decode(junk)
        except ProtocolError:
            expect = None
        assert c.uncobs(junk) == expect, junk


def test_c_decoder_counts_what_it_drops_as_the_python_one() -> None:
    c, py = CLink(), FrameDecoder()
    good = encode_frame(Frame(Msg.HELLO, 1, 2))
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x40
    stream = (good + b"\x00\x00" + bytes(bad_crc) + b"\x05\x01\x00" + bytes([7] * 300) + b"\x00"
              + good[:5] + b"\x00" + good)  # fmt: skip
    assert c.feed(stream) == py.feed(stream) == [Frame(Msg.HELLO, 1, 2)] * 2
    frames, bad, crc = c.counts()
    assert (frames, bad, crc) == (2, py.bad_frames, py.crc_errors) == (2, 3, 1)


# ---------------------------------------------------------------- the core


@pytest.mark.parametrize("case", ["swing", "balance", "pid", "observer", "kalman"])
def test_core_double_is_the_reference_bit_for_bit(designs: Designs, lib64: Path, case: str) -> None:
    """The double build, loaded from the set (float32 coefficients), gives the reference's voltages
    and modes on the same float32 coefficients exactly: the same sums in the same order."""
    ctl, est = {"pid": ("pid", None), "observer": ("lqr", "observer"), "kalman": ("lqr", "kalman")}.get(
        case, ("lqr", None)
    )
    sim = SimSpec(controller=ctl, quantize=True, swingup=case != "balance", x0=HANGING, duration=5.0)
    spec = firmware_spec(
        designs, sim, ctl, estimator=EstimatorSpec(est) if est else None, theta_limit_deg=3600.0
    )
    core = Core(encode_set(spec), LIMIT, lib64)
    ref = Reference(spec32(spec))
    counts = np.vstack([selftest_counts(spec32(spec)), _random_counts(np.random.default_rng(3), 3000, 4096)])
    modes = set()
    for k, (ct, ca) in enumerate(counts):
        if k == len(selftest_counts(spec)):  # the self-test ends in FAULT: start again
            ref.init()
            core.init()
        u_ref, u = ref.step(int(ct), int(ca)), core.step(int(ct), int(ca))
        assert u == u_ref and core.mode == ref.mode, (k, u, u_ref)
        modes.add(ref.mode)
    assert modes >= {2, 3} | ({1} if case != "balance" else {0})


@pytest.mark.parametrize("case", ["swing", "observer"])
def test_core_float_is_the_generated_float32_c(designs: Designs, tmp_path: Path, case: str) -> None:
    """The float build equals rip_controller.c generated with --float32 for the same (float32) spec."""
    est = EstimatorSpec("observer") if case == "observer" else None
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=5.0)
    spec = spec32(firmware_spec(designs, sim, "lqr", estimator=est, theta_limit_deg=3600.0))
    src = tmp_path / "gen"
    src.mkdir()
    for name, text in c_files(spec, f32=True).items():
        (src / name).write_text(text, encoding="utf-8")
    gen = HostController(build_host(src, tmp_path / "libgen.so"), f32=True)
    core = Core(encode_set(spec), LIMIT)
    for k, (ct, ca) in enumerate(_random_counts(np.random.default_rng(5), 4000, 4096)):
        u_gen, u = gen.step(int(ct), int(ca)), core.step(int(ct), int(ca))
        assert u == u_gen and core.mode == gen.mode, (k, u, u_gen)


def test_core_refuses_malformed_sets(swing: FirmwareSpec) -> None:
    data = encode_set(swing)
    with pytest.raises(DeviceError, match="malformed"):
        Core(data[:-1], LIMIT)
    with pytest.raises(DeviceError, match="too big"):
        Core(data, LIMIT, max_nc=swing.nc - 1)
    nan = bytearray(data)
    nan[32:36] = struct.pack("<f", float("nan"))
    with pytest.raises(DeviceError, match="malformed"):
        Core(bytes(nan), LIMIT)


# ---------------------------------------------------------------- the controller set


def test_set_applied_at_the_next_sample_and_acknowledged(swing: FirmwareSpec) -> None:
    h = Host()
    assert h.info()["flags"] == 0
    total, crc, parts = set_parts(encode_set(swing))
    s_begin = h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
    s_parts = [h.send(Msg.CTRL_PART, part, offset=off) for off, part in parts]
    s_commit = h.send(Msg.CTRL_COMMIT)
    assert h.answers() == [("ACK", Msg.CTRL_BEGIN, s_begin)] + [("ACK", Msg.CTRL_PART, s) for s in s_parts]
    assert not h.dev.loaded  # not before the sample boundary
    h.step()
    assert h.answers() == [("ACK", Msg.CTRL_COMMIT, s_commit)]
    assert h.dev.loaded and h.info()["flags"] == 1


@pytest.mark.parametrize(
    ("change", "reason"),
    [({"ts": 0.002}, Nak.SET_TS), ({"counts_theta": 2048}, Nak.SET_COUNTS),
     ({"counts_alpha": 8192}, Nak.SET_COUNTS), ({"vmax": 12.0}, Nak.SET_VMAX)],
)  # fmt: skip
def test_set_mismatch_named(swing: FirmwareSpec, change: dict, reason: Nak) -> None:
    """A set whose sample period, counts or Vmax is not the device's is refused, saying which."""
    h = Host()
    bad = dataclasses_replace(swing, **change)
    answers = h.load(encode_set(bad))
    assert answers[-1][:2] == (reason.name, Msg.CTRL_COMMIT)
    assert not h.dev.loaded
    assert h.load(encode_set(swing))[-1][:2] == ("ACK", Msg.CTRL_COMMIT)  # the right one then loads


def dataclasses_replace(spec: FirmwareSpec, **change: object) -> FirmwareSpec:
    fields = {f: getattr(spec, f) for f in spec.__dataclass_fields__}
    return FirmwareSpec(**{**fields, **change})


def test_set_crc_length_size_and_malformed_refused(swing: FirmwareSpec) -> None:
    h = Host()
    data = encode_set(swing)
    assert h.load(data, crc=crc16(data) ^ 1)[-1][0] == "SET_CRC"
    total, crc, parts = set_parts(data)
    h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
    h.send(Msg.CTRL_PART, parts[0][1], offset=0)  # one part missing
    h.send(Msg.CTRL_COMMIT)
    assert h.answers()[-1][0] == "SET_CRC"
    h.send(Msg.CTRL_BEGIN, total=2000, crc=0)
    assert h.answers()[-1][0] == "SET_TOO_BIG"
    small = Host(dataclasses_replace_cfg(CFG, max_nc=swing.nc - 1))
    assert small.load(data)[0][0] == "SET_TOO_BIG"  # at CTRL_BEGIN: longer than any set it holds
    nine = bytearray(data)
    nine[24] = 9  # nc = 9 in a set short enough to begin: refused at the commit
    assert h.load(bytes(nine))[-1][0] == "SET_TOO_BIG"
    # no CTRL_BEGIN; a part past the end; a part leaving a gap; a commit with nothing begun
    h.send(Msg.CTRL_PART, b"\x01", offset=0)
    assert h.answers()[-1][0] == "SET_BAD"
    h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
    h.send(Msg.CTRL_PART, b"\x01\x02", offset=total - 1)
    h.send(Msg.CTRL_PART, b"\x01", offset=10)
    h.send(Msg.CTRL_COMMIT)
    h.send(Msg.CTRL_COMMIT)
    assert [a[0] for a in h.answers()] == ["ACK", "SET_BAD", "SET_BAD", "SET_CRC", "SET_BAD"]
    nan = bytearray(data)
    nan[28:32] = struct.pack("<f", float("inf"))  # Ac[0][0]
    assert h.load(bytes(nan))[-1][0] == "SET_BAD"
    wide = bytearray(data)
    wide[16:20] = struct.pack("<f", 1.0)  # catch_enter > catch_exit
    assert h.load(bytes(wide))[-1][0] == "SET_BAD"
    assert not h.dev.loaded and h.dev.counters.naks == 11


@pytest.mark.parametrize(
    ("writes", "answer"),
    [
        ([(0, 64), (0, 64), (64, 264), (264, None)], "ACK"),  # a part sent again: the same bytes
        ([(0, 100), (50, 200), (200, None)], "ACK"),  # parts overlapping what came
        ([(0, -64), (0, 64), (64, 264), (264, None)], "ACK"),  # a wrong part written again right
        ([(0, 200), (200, None), (10, -20)], "SET_CRC"),  # right, then bytes inside changed
    ],
)
def test_set_crc_follows_parts_written_again(swing: FirmwareSpec, writes: list, answer: str) -> None:
    """The device keeps the set's CRC up as the parts arrive (CTRL_COMMIT takes none): a part
    written again over bytes already received, the same or other bytes, gives the answer the
    CRC of the whole set would. ``(offset, end)``; a negative end: those bytes, flipped."""
    h, data = Host(), encode_set(swing)
    h.send(Msg.CTRL_BEGIN, total=len(data), crc=crc16(data))
    for off, end in writes:
        part = data[off : None if end is None else abs(end)]
        flipped = end is not None and end < 0
        h.send(Msg.CTRL_PART, bytes(b ^ 0x5A for b in part) if flipped else part, offset=off)
    h.send(Msg.CTRL_COMMIT)
    h.step()
    got = h.answers()
    assert [a[0] for a in got[:-1]] == ["ACK"] * (len(writes) + 1) and got[-1][0] == answer
    assert h.dev.loaded == (answer == "ACK")


def dataclasses_replace_cfg(cfg: DeviceConfig, **change: object) -> DeviceConfig:
    return DeviceConfig(**{**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}, **change})


def test_begin_discards_the_set_in_progress_and_the_active_controller_runs(
    balance: FirmwareSpec, lib64: Path
) -> None:
    h = Host(library=lib64)
    assert h.load(encode_set(balance))[-1][0] == "ACK"
    h.step(alpha=10, n=16)
    h.send(Msg.ARM, what=0)
    ref = Reference(spec32(balance))
    us = [h.step(alpha=10)]
    ref_us = [ref.step(0, 10)]
    other = encode_set(dataclasses_replace(balance, Cc=balance.Cc * 2.0))
    total, crc, parts = set_parts(other)
    h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
    h.send(Msg.CTRL_PART, parts[0][1], offset=0)
    h.send(Msg.CTRL_BEGIN, total=total, crc=crc)  # the half-sent set is gone
    h.send(Msg.CTRL_COMMIT)
    assert h.answers()[-1][0] == "SET_CRC"
    for _ in range(20):
        us.append(h.step(alpha=10))
        ref_us.append(ref.step(0, 10))
    assert us == [float(np.float32(u)) for u in ref_us]  # the old controller, untouched


# ---------------------------------------------------------------- arming


def _armed_balance(spec: FirmwareSpec, library: Path | None = None, alpha: int = 10) -> Host:
    h = Host(library=library)
    h.send(Msg.HELLO)
    assert h.load(encode_set(spec))[-1][0] == "ACK"
    h.step(alpha=alpha, n=16)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "ACK"
    return h


def test_arm_refusals_each_named(balance: FirmwareSpec, swing: FirmwareSpec) -> None:
    h = Host()
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "NO_CONTROLLER"
    h.load(encode_set(balance))
    h.step(alpha=10, n=14)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "NOT_AT_REST"  # 15 samples, not 16
    for k in range(16):
        h.step(alpha=10 + (3 if k == 8 else 0))
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "NOT_AT_REST"  # the pendulum moved by 3 counts
    h.step(theta=5, alpha=HALF, n=16)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "NOT_AT_REST"  # at rest, but hanging: balance only
    h.send(Msg.ARM, what=1)
    assert h.answers()[-1][0] == "OL_EMPTY"
    h.send(Msg.ARM, what=7)
    assert h.answers()[-1][0] == "SET_BAD"
    h.load(encode_set(swing))
    h.step(theta=5, alpha=HALF + 2, n=16)  # 2 counts of wobble is rest
    h.step(theta=5, alpha=HALF, n=1)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "ACK"  # a swing-up arms hanging
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "ARMED"
    h.step(theta=5000, alpha=HALF)  # past the arm-angle limit
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "FAULTED"


def test_armed_balance_runs_the_core_and_clamps(balance: FirmwareSpec, lib64: Path) -> None:
    h = _armed_balance(balance, lib64)
    ref = Reference(spec32(balance))
    for k in range(40):
        th, al = k // 4, 10 - k // 8
        u = h.step(th, al)
        assert u == float(np.float32(ref.step(th, al)))
        tel = h.telemetry()
        assert tel["volts"] == u and tel["mode"] == LinkMode.BALANCE and tel["faults"] == 0
    assert abs(h.step(0, 60)) == 10.0  # beyond the linear range: clamped to the device's vmax
    assert abs(h.telemetry()["volts"]) == 10.0


# ---------------------------------------------------------------- faults


def test_watchdog_latches_after_watchdog_ms_and_heartbeats_keep_it_off(balance: FirmwareSpec) -> None:
    h = _armed_balance(balance)
    last = h.now
    for k in range(1000):  # 1 s of heartbeats every 20 ms
        if k % 20 == 0:
            h.send(Msg.HEARTBEAT)
            last = h.now
        h.step(alpha=10)
    assert h.dev.faults == 0 and h.dev.mode == LinkMode.BALANCE
    while h.dev.faults == 0:
        u = h.step(alpha=10)
    assert h.now - last == 101_000  # the first sample more than 100 ms after the last frame
    assert u == 0.0 and h.dev.faults == Fault.WATCHDOG and h.dev.mode == LinkMode.FAULT
    assert h.telemetry()["faults"] == Fault.WATCHDOG
    idle = Host()
    idle.step(n=500)
    idle.step(theta=5000)
    assert idle.dev.faults == 0  # not armed: no watchdog, and the arm limit is the armed output's


def test_faults_latch_until_disarm(balance: FirmwareSpec) -> None:
    h = _armed_balance(balance)
    assert h.step(theta=1100, alpha=10) == 0.0  # 1100 counts = 1.69 rad > 1.5
    assert h.dev.faults == Fault.THETA_LIMIT
    h.step(alpha=10, n=20)
    h.send(Msg.HELLO)  # neither a reconnect, nor a new controller, nor STOP clears it
    assert h.load(encode_set(balance))[-1][0] == "ACK"
    h.send(Msg.STOP)
    h.step(alpha=10, n=20)
    tel = h.telemetry()
    assert (tel["mode"], tel["faults"], tel["volts"]) == (LinkMode.FAULT, Fault.THETA_LIMIT, 0.0)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "FAULTED"
    h.send(Msg.DISARM)
    assert h.answers()[-1][0] == "ACK"
    h.step(alpha=10)
    assert (h.telemetry()["mode"], h.dev.faults) == (LinkMode.OFF, 0)
    h.send(Msg.ARM, what=0)
    assert h.answers()[-1][0] == "ACK"  # rearmed only by an explicit ARM
    assert h.step(alpha=10) != 0.0


def test_missed_deadline_counted_and_faults_only_armed(balance: FirmwareSpec) -> None:
    h = Host()
    h.send(Msg.HELLO)
    h.dev.missed_deadline()
    h.step()
    assert h.dev.faults == 0 and h.telemetry()["overruns"] == 1
    h = _armed_balance(balance)
    h.step(alpha=10)
    h.dev.missed_deadline()
    assert h.step(alpha=10) == 0.0
    assert h.dev.faults == Fault.OVERRUN and h.telemetry()["overruns"] == 1


def test_nonfinite_voltage_faults(balance: FirmwareSpec) -> None:
    h = Host()
    h.send(Msg.OL_DATA, struct.pack("<3f", 1.0, float("nan"), 2.0), index=0)
    h.step(n=16)
    h.send(Msg.ARM, what=1)
    assert [h.step(), h.step(), h.step()] == [1.0, 0.0, 0.0]
    assert h.dev.faults == Fault.NONFINITE and h.dev.mode == LinkMode.FAULT


# ---------------------------------------------------------------- bumpless update


def _swap(ref: Reference, spec: FirmwareSpec) -> Reference:
    new = Reference(spec)
    new.x, new.mode, new.started, new.turns = list(ref.x), ref.mode, ref.started, ref.turns
    return new


def _padded(spec: FirmwareSpec) -> FirmwareSpec:
    """``spec`` with one more state, a decaying one nothing reads: another nc, the same law."""
    nc = spec.nc + 1
    grow = lambda a, shape: np.pad(a, [(0, s - n) for s, n in zip(shape, a.shape, strict=True)])  # noqa: E731
    ac = grow(spec.Ac, (nc, nc))
    ac[-1, -1] = 0.5
    return dataclasses_replace(
        spec, Ac=ac, Bc=grow(spec.Bc, (nc, 2)), Cc=grow(spec.Cc, (1, nc)), Ec=grow(spec.Ec, (nc,)),
        Ce=grow(spec.Ce, (4, nc)), x0_gain=grow(spec.x0_gain, (nc, 2)), wrap_gain=grow(spec.wrap_gain, (nc,)),
        reset=(*spec.reset, False), state_names=(*spec.state_names, "spare") if spec.state_names else (),
    )  # fmt: skip


def test_gain_update_while_armed_is_bumpless(balance: FirmwareSpec, lib64: Path) -> None:
    """Same nc: the new gains act on the running compensator's state (the reference with its state
    carried over); another nc: the controller restarts from rip_init."""
    h = _armed_balance(balance, lib64)
    ref = Reference(spec32(balance))
    seq = [(k // 5, 10 - k // 7) for k in range(60)]
    for th, al in seq[:30]:
        assert h.step(th, al) == float(np.float32(ref.step(th, al)))
    new = dataclasses_replace(balance, Cc=balance.Cc * 1.3, Dc=balance.Dc * 1.3)
    total, crc, parts = set_parts(encode_set(new))
    h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
    for off, part in parts:
        h.send(Msg.CTRL_PART, part, offset=off)
    h.send(Msg.CTRL_COMMIT)
    ref = _swap(ref, spec32(new))
    for th, al in seq[30:]:
        assert h.step(th, al) == float(np.float32(ref.step(th, al)))
    assert h.dev.mode == LinkMode.BALANCE
    bigger = _padded(balance)
    assert h.load(encode_set(bigger))[-1][0] == "ACK"  # applied at that sample, armed
    fresh = Reference(spec32(bigger))
    fresh.step(0, 0)  # load() steps once at (0, 0): the new controller's first sample
    for th, al in seq[:20]:
        assert h.step(th, al) == float(np.float32(fresh.step(th, al)))


# ---------------------------------------------------------------- open loop


def test_open_loop_plays_in_order_and_ends(balance: FirmwareSpec) -> None:
    h = Host(dataclasses_replace_cfg(CFG, ol_capacity=100))
    h.send(Msg.HELLO)
    volts = np.linspace(-12.0, 12.0, 130).astype(np.float32)
    for i in range(0, 96, 48):
        h.send(Msg.OL_DATA, volts[i : i + 48].tobytes(), index=i)
    h.send(Msg.OL_DATA, volts[96:101].tobytes(), index=96)  # beyond the free space
    h.send(Msg.OL_DATA, volts[100:104].tobytes(), index=97)  # not the next index
    assert [a[0] for a in h.answers()] == ["ACK", "ACK", "OL_ORDER", "OL_ORDER"]
    h.step(n=16)
    h.send(Msg.ARM, what=1)
    played = []
    for k in range(96):
        played.append(h.step())
        if k == 40:  # streamed ahead while playing
            h.send(Msg.OL_DATA, volts[96:130].tobytes(), index=96)
        assert h.telemetry()["mode"] == LinkMode.OPEN_LOOP
    played += [h.step() for _ in range(34)]
    assert played == [float(np.clip(v, -10.0, 10.0)) for v in volts]  # in order, clamped
    assert h.telemetry()["ol_left"] == 0
    assert h.step() == 0.0 and h.telemetry()["mode"] == LinkMode.OFF  # the experiment is over
    h.send(Msg.OL_DATA, volts[:4].tobytes(), index=0)  # the index starts again at 0
    assert h.answers()[-1][0] == "ACK"


def test_stop_and_disarm_clear_the_open_loop_buffer() -> None:
    h = Host()
    h.send(Msg.OL_DATA, np.full(40, 2.0, np.float32).tobytes(), index=0)
    h.step(n=16)
    h.send(Msg.ARM, what=1)
    assert h.step() == 2.0
    h.send(Msg.STOP)
    assert h.step() == 0.0 and h.dev.ol_left == 0 and h.dev.mode == LinkMode.OFF
    h.send(Msg.OL_DATA, np.full(4, 1.0, np.float32).tobytes(), index=0)
    h.send(Msg.DISARM)
    assert h.dev.ol_left == 0
    h.send(Msg.ARM, what=1)
    assert [a[0] for a in h.answers()][-3:] == ["ACK", "ACK", "OL_EMPTY"]


# ---------------------------------------------------------------- hostile bytes


def test_hostile_bytes_refused_counted_and_never_acted_on(balance: FirmwareSpec) -> None:
    h = Host()
    h.step(n=16)
    rng = np.random.default_rng(1)
    h.raw(rng.integers(0, 256, 20000, dtype=np.uint8).tobytes())
    h.raw(b"\x00")
    c = h.dev.counters
    assert c.bad_frames + c.crc_errors > 50 and c.frames == 0
    h.raw(bytes([9] * 400) + b"\x00")  # oversized
    assert h.dev.counters.bad_frames == c.bad_frames + 1
    arm = encode_frame(Frame(Msg.OL_DATA, 99, 0, pack_body(Msg.OL_DATA, struct.pack("<f", 1.0), index=0)))
    h.raw(arm[:-4] + b"\x00")  # truncated
    wrong_crc = bytearray(arm)
    wrong_crc[-2] ^= 0x5A
    h.raw(bytes(wrong_crc))
    assert h.dev.ol_left == 0  # neither acted on
    after = h.dev.counters
    assert after.bad_frames + after.crc_errors == c.bad_frames + c.crc_errors + 3
    h.raw(encode_frame(Frame(Msg.HELLO, 5, 0, b"", version=2)))
    h.raw(encode_frame(Frame(0x77, 6, 0)))
    h.raw(encode_frame(Frame(Msg.ARM, 7, 0, b"\x00\x00")))
    h.raw(encode_frame(Frame(Msg.INFO, 8, 0, bytes(30))))  # a device's message, not a host's
    assert h.answers() == [("VERSION", Msg.HELLO, 5), ("TYPE", 0x77, 6), ("LENGTH", Msg.ARM, 7),
                           ("TYPE", Msg.INFO, 8)]  # fmt: skip
    c = h.dev.counters
    assert (c.version_errors, c.type_errors, c.length_errors, c.frames) == (1, 2, 1, 0)
    h.step()
    assert h.dev.tx() == b""  # the version-2 HELLO started no telemetry
    assert h.info()["ts_us"] == 1000  # a good frame after all that is answered
    h.seq += 5
    h.send(Msg.HEARTBEAT)
    assert h.dev.counters.lost == 5 and h.dev.counters.frames == 2


def test_full_transmit_queue_drops_whole_frames() -> None:
    h = Host()
    h.send(Msg.HELLO)
    for k in range(200):  # 200 telemetry frames, never drained: the queue holds 2048 bytes
        h.dev.step(0, 0, 1000 * k)
    got = h.frames()
    assert 60 <= len(got) <= 64 and h.dec.bad_frames == 0 and h.dec.crc_errors == 0
    assert h.dev.counters.tx_dropped == 201 - len(got)
    h.step()
    h.frames()
    assert h.dec.lost == h.dev.counters.tx_dropped  # the host sees the drops as seq gaps


# ---------------------------------------------------------------- in the loop


def test_device_swings_up_and_balances_the_plant_in_the_loop(designs: Designs, swing: FirmwareSpec) -> None:
    """The float32 device, armed over the link with heartbeats every 20 ms, closed on rip_dash's
    plant (software in the loop): it swings the pendulum up, catches and holds it."""
    h = Host(dataclasses_replace_cfg(CFG, theta_limit=60.0))
    assert h.load(encode_set(swing))[-1][0] == "ACK"
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=8.0)
    state = {"k": 0}

    def step(ct: int, ca: int) -> float:
        k = state["k"]
        state["k"] += 1
        if k == 16:
            state["arm"] = h.send(Msg.ARM, what=0)
        elif k % 20 == 0:
            h.send(Msg.HEARTBEAT)
        return h.step(ct, ca)

    run = run_sil(step, lambda: h.dev.mode, designs, sim, swing.ts)
    assert ("ACK", Msg.ARM, state["arm"]) in h.answers()
    assert h.dev.faults == 0
    assert run.mode[-1] == LinkMode.BALANCE
    tail = run.x[-1000:]
    assert np.abs(tail[:, 1]).max() < math.radians(3.0)  # upright for the last second


def test_device_load_is_the_commit_at_once(swing: FirmwareSpec) -> None:
    """A board's boot controller: loaded before sampling, refused with the NAK a commit gets."""
    h = Host()
    with pytest.raises(DeviceError, match="SET_VMAX"):
        h.dev.load(encode_set(dataclasses_replace(swing, vmax=5.0)))
    assert not h.dev.loaded
    h.dev.load(encode_set(swing))
    assert h.dev.loaded and h.info()["flags"] == 1


# ---------------------------------------------------------------- the boards


@pytest.mark.parametrize("target", ["cm4f", "avr"])
def test_device_cross_compiles_with_werror(tmp_path: Path, target: str) -> None:
    size = device_cross(target, tmp_path)
    print(f"device firmware {target}: {size}")
    assert 3000 < size["text"] < 20000
    if target == "avr":
        assert size["ram"] < 1600  # of the Uno's 2048 bytes: the Arduino core and the stack need the rest


def test_atmega328p_device_answers_as_the_host_build(balance: FirmwareSpec, tmp_path: Path) -> None:
    """The same script of host frames and encoder counts through the device on an ATmega328P
    (simavr) and on the host's float build: the same bytes back, sample for sample (a balance
    controller: no cosf, whose last bit differs between avr-libc and glibc)."""
    small = dataclasses_replace_cfg(CFG, max_nc=4, ol_capacity=32)
    seq = [0]

    def frame(msg: Msg, tail: bytes = b"", **fields: int) -> bytes:
        seq[0] += 1
        return encode_frame(Frame(msg, seq[0], 0, pack_body(msg, tail, **fields)))

    total, crc, parts = set_parts(encode_set(balance))
    rx = [frame(Msg.HELLO), frame(Msg.CTRL_BEGIN, total=total, crc=crc)]
    rx += [frame(Msg.CTRL_PART, part, offset=off) for off, part in parts] + [frame(Msg.CTRL_COMMIT)]
    script = [(chunk, 0, 10) for chunk in rx] + [(b"", 0, 10)] * 14
    script += [(frame(Msg.ARM, what=0), 0, 10)]
    script += [(frame(Msg.HEARTBEAT) if k % 20 == 0 else b"", k // 4, 10 - k // 3) for k in range(60)]
    script += [(frame(Msg.HELLO, tail=b"") + b"\x00garbage\x00" + frame(Msg.DISARM), 0, 0)]
    avr = avr_device_run(script, {f: getattr(small, f) for f in small.__dataclass_fields__}, tmp_path)
    dev = Device(small)
    host = []
    for k, (chunk, th, al) in enumerate(script):
        dev.rx(chunk, k * 1000)
        dev.step(th, al, (k + 1) * 1000)
        host.append(dev.tx())
    assert avr.tx == host
    tel = [unpack_body(f)[1] for f in FrameDecoder().feed(b"".join(host)) if f.type == Msg.TELEMETRY]
    assert sum(t["mode"] == LinkMode.BALANCE for t in tel) >= 55 and len({t["volts"] for t in tel}) > 20
    idle, armed = avr.cycles[len(rx) : len(rx) + 14], avr.cycles[len(rx) + 16 : -1]
    print(f"ATmega328P rip_device_step, disarmed (telemetry only): {min(idle)}..{max(idle)} cycles")
    print(f"ATmega328P rip_device_step, balancing (nc {balance.nc}): {min(armed)}..{max(armed)} cycles, "
          f"{max(armed) / 16:.0f} us at 16 MHz")  # fmt: skip
    assert max(armed) < 16000  # within a 1 ms sample at 16 MHz


def test_export_arduino_link_sketch_compiles_for_uno_and_fits(tmp_path: Path) -> None:
    """``export --format arduino --link``: the link device on an Uno, the exported controller
    built in; its static RAM leaves the stack at least 200 of the 2048 bytes."""
    out = tmp_path / "rip_link_uno"
    cmd = [sys.executable, "-m", "rip_dash", "export", "--format", "arduino", "--link", "--controller", "lqr",
           "--quantize", "--swingup", "--x0", "0,3.14159,0,0", "--theta-limit-deg", "3600",
           "--ts-fb", "0.002", "-o", str(out)]  # fmt: skip
    ok = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert ok.returncode == 0, ok.stderr
    sources = {f"rip_{m}.{e}" for m in ("link", "core", "device") for e in "ch"}
    names = {"rip_link_uno.ino", "rip_boot.h", *sources}
    assert {p.name for p in out.iterdir()} == names
    boot = (out / "rip_boot.h").read_text()
    assert "#define RIP_TS_US 2000UL" in boot and "RIP_BOOT_SET_LEN 356u" in boot
    size = compile_arduino_sketch(out, tmp_path / "build")
    print(f"Uno link sketch: {size}, stack {2048 - size['data'] - size['bss']} bytes")
    assert size["text"] + size["data"] < 32256 and size["data"] + size["bss"] < 2048 - 200


@pytest.mark.parametrize(
    ("args", "msg"),
    [(["--format", "arduino", "--link"], "at least 2 ms"), (["--format", "c", "--link"], "--format arduino"),
     (["--format", "arduino", "--link", "--ts-fb", "0.002", "--estimator", "observer", "--swingup",
       "--x0", "0,3.14159,0,0", "--theta-limit-deg", "3600"], "at most 4 states")],
)  # fmt: skip
def test_export_link_refusals(tmp_path: Path, args: list[str], msg: str) -> None:
    cmd = [sys.executable, "-m", "rip_dash", "export", "--controller", "lqr", "--quantize", *args,
           "-o", str(tmp_path / "rip_sk")]  # fmt: skip
    bad = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert bad.returncode == 2 and msg in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_device_survives_random_frames_under_sanitizers(tmp_path: Path) -> None:
    """A C fuzz driver (tests/data/device_fuzz.c) under -fsanitize=address,undefined, both
    precisions: random valid-CRC frames of every type, junk, random controllers armed."""
    for flag in ([], ["-DRIP_F64"]):
        exe = tmp_path / f"fuzz{len(flag)}"
        san = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
        srcs = [str(ROOT / "tests" / "data" / "device_fuzz.c"), *(str(C_DIR / s) for s in C_SOURCES)]
        cmd = ["gcc", "-std=gnu99", *flag, "-g", "-O1", *san, f"-I{C_DIR}", *srcs, "-lm", "-o", str(exe)]
        subprocess.run(cmd, check=True, capture_output=True)
        run = subprocess.run([str(exe), "300000"], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        armed = int(run.stdout.split()[1])
        frames, bad, crc = (int(run.stdout.split()[i]) for i in (4, 6, 8))
        assert armed > 30 and frames > 10000 and bad > 1000 and crc > 10, run.stdout


class PtyHost:
    """The host's side of a pty: frames out with a seq, frames in collected."""

    def __init__(self, port: str) -> None:
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.dec, self.seq, self.got = FrameDecoder(), 0, []

    def send(self, msg: Msg, tail: bytes = b"", **fields: int) -> int:
        self.seq += 1
        os.write(self.fd, encode_frame(Frame(msg, self.seq, 0, pack_body(msg, tail, **fields))))
        return self.seq

    def until(self, pred, timeout: float = 10.0, heartbeat: bool = False) -> list[tuple[Msg, dict, Frame]]:
        """Read until ``pred(msg, fields)`` holds for a frame; every frame read since the call."""
        start, t_hb, seen = time.monotonic(), 0.0, []
        while time.monotonic() - start < timeout:
            if heartbeat and time.monotonic() - t_hb > 0.02:
                self.send(Msg.HEARTBEAT)
                t_hb = time.monotonic()
            r, _, _ = select.select([self.fd], [], [], 0.01)
            if r:
                for f in self.dec.feed(os.read(self.fd, 4096)):
                    msg, fields, _ = unpack_body(f)
                    seen.append((msg, fields, f))
                    if pred(msg, fields):
                        return seen
        raise AssertionError(f"no such frame within {timeout} s ({len(seen)} frames)")


def _uno_spec(designs_2ms: Designs) -> FirmwareSpec:
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING)
    return firmware_spec(designs_2ms, sim, "lqr", theta_limit_deg=3600.0)


@contextlib.contextmanager
def _uno_on_a_pty(spec: FirmwareSpec, tmp_path: Path) -> Iterator[tuple[str, PtyHost, dict]]:
    """The Uno link sketch of ``spec`` in simavr: its pty, a host on it and the INFO of its HELLO."""
    elf, runner = uno_link_elf(spec, tmp_path / "uno"), simavr_runner(tmp_path / "runner")
    with simavr_serve(elf, runner) as port:
        h = PtyHost(port)
        h.send(Msg.HELLO)
        yield port, h, h.until(lambda m, f: m is Msg.INFO)[-1][1]


def test_uno_link_firmware_in_simavr_over_a_pty(designs_2ms: Designs, tmp_path: Path) -> None:
    """The Uno link sketch (Arduino core and all) on a simulated ATmega328P, its UART on a pty:
    INFO with the built-in controller, a set loaded, armed (swing-up from hanging), the watchdog
    at 100 ms of device time after the host falls silent, DISARM; ``rig info`` when present."""
    spec = _uno_spec(designs_2ms)
    with _uno_on_a_pty(spec, tmp_path) as (port, h, info):
        assert (info["ts_us"], info["flags"], info["max_nc"], info["ol_capacity"]) == (2000, 1, 4, 32)
        total, crc, parts = set_parts(encode_set(spec))
        h.send(Msg.CTRL_BEGIN, total=total, crc=crc)
        for off, part in parts:  # a 212-byte frame through the Uno's 64-byte serial buffer
            h.send(Msg.CTRL_PART, part, offset=off)
            h.until(lambda m, f: m is Msg.ACK and f["of_type"] == Msg.CTRL_PART)
        commit = h.send(Msg.CTRL_COMMIT)
        h.until(lambda m, f: m is Msg.ACK and f["of_seq"] == commit)
        h.until(lambda m, f: m is Msg.TELEMETRY and f["ack_seq"] == commit)
        arm = h.send(Msg.ARM, what=0)
        assert h.until(lambda m, f: m in (Msg.ACK, Msg.NAK) and f["of_seq"] == arm)[-1][0] is Msg.ACK
        seen = h.until(lambda m, f: m is Msg.TELEMETRY and f["mode"] == LinkMode.SWING and f["volts"] != 0,
                       heartbeat=True)  # fmt: skip
        last = h.send(Msg.HEARTBEAT)  # then silence
        seen = h.until(lambda m, f: m is Msg.TELEMETRY and f["faults"] != 0, timeout=20.0)
        tel = [(f, fr.t_us) for m, f, fr in seen if m is Msg.TELEMETRY]
        heard = next(t for f, t in tel if f["ack_seq"] == last)  # the first sample after it arrived
        fault, t_fault = tel[-1]
        assert fault["faults"] == Fault.WATCHDOG and fault["mode"] == LinkMode.FAULT and fault["volts"] == 0.0
        assert 100_000 - 2000 <= t_fault - heard <= 100_000 + 2 * 2000  # device time, sample-quantised
        dis = h.send(Msg.DISARM)
        h.until(lambda m, f: m is Msg.TELEMETRY and f["ack_seq"] == dis and f["faults"] == 0)
        assert h.dec.crc_errors == 0 and h.dec.bad_frames == 0
        os.close(h.fd)
        if importlib.util.find_spec("rip_dash.cli.rig") is not None:  # the hostlink branch's command
            cmd = [sys.executable, "-m", "rip_dash", "rig", "info", "--port", port, "--json"]
            env = {**os.environ, "PYTHONPATH": str(ROOT)}
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
            assert out.returncode == 0 and '"ts_us": 2000' in out.stdout, out.stderr


def test_uno_takes_a_controller_while_swinging_up(designs_2ms: Designs, tmp_path: Path) -> None:
    """The Uno link sketch in simavr, armed and swinging up (a 1 ms step of its 2 ms period): a
    controller sent in 64-byte parts (as rip_dash's host sends them) is acknowledged part by
    part and committed, and the device keeps running through it: no OVERRUN latched, no overrun
    counted, the samples after it still swinging. (Before: the commit's CRC and the load at the
    boundary took 4.8 ms together and the Uno latched OVERRUN. Parts of 128 bytes and more are
    still lost while swinging up: the step and the serial interrupts leave too little of the
    period to empty the 64-byte receive buffer.)"""
    part_bytes, spec = 64, _uno_spec(designs_2ms)
    with _uno_on_a_pty(spec, tmp_path) as (_, h, _):
        for _ in range(20):  # at rest for 16 samples, then armed with the built-in controller
            h.until(lambda m, f: m is Msg.TELEMETRY)
        arm = h.send(Msg.ARM, what=0)
        assert h.until(lambda m, f: m in (Msg.ACK, Msg.NAK) and f["of_seq"] == arm)[-1][0] is Msg.ACK
        h.until(lambda m, f: m is Msg.TELEMETRY and f["mode"] == LinkMode.SWING and f["volts"] != 0,
                heartbeat=True)  # fmt: skip
        data, seen = encode_set(spec), []

        def answered(seq: int) -> None:
            seen.extend(h.until(lambda m, f: m in (Msg.ACK, Msg.NAK) and f["of_seq"] == seq, heartbeat=True))

        answered(h.send(Msg.CTRL_BEGIN, total=len(data), crc=crc16(data)))
        for off in range(0, len(data), part_bytes):
            answered(h.send(Msg.CTRL_PART, data[off : off + part_bytes], offset=off))
        answered(h.send(Msg.CTRL_COMMIT))
        t_commit = seen[-1][2].t_us
        answers = [(m, f["of_seq"]) for m, f, _ in seen if m in (Msg.ACK, Msg.NAK)]
        assert all(m is Msg.ACK for m, _ in answers), answers
        tail = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and len(tail) < 50:
            tail += [f for m, f, fr in h.until(lambda m, f: m is Msg.TELEMETRY, heartbeat=True)
                     if m is Msg.TELEMETRY and fr.t_us > t_commit]  # fmt: skip
        tel = [f for m, f, fr in seen if m is Msg.TELEMETRY] + tail
        assert len(tail) >= 50
        assert all(f["faults"] == 0 and f["overruns"] == 0 for f in tel), [
            (f["faults"], f["overruns"]) for f in tel if f["faults"] or f["overruns"]
        ][:5]
        assert tail[-1]["mode"] == LinkMode.SWING and tail[-1]["volts"] != 0.0
        assert h.dec.crc_errors == 0 and h.dec.bad_frames == 0
        os.close(h.fd)
