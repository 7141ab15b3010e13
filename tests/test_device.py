"""The rig link's device firmware (rip_dash/firmware/c, through rip_dash.firmware.device), driven
with frames made by rip_dash.link.protocol: the C link against the Python link, the table-driven
core against the Python reference and the generated C, and docs/protocol.md's Behaviour, rule by
rule."""

from __future__ import annotations

import ctypes
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest

from rip_dash.design import Designs, EstimatorSpec
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.build import HostController, build_host
from rip_dash.firmware.device import Core, Device, DeviceConfig, DeviceError, device_library
from rip_dash.firmware.emit_c import c_files, selftest_counts
from rip_dash.firmware.reference import Reference
from rip_dash.firmware.spec import FirmwareSpec, SwingUp
from rip_dash.link.controller_set import encode_set, set_parts
from rip_dash.link.protocol import (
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
from rip_dash.simulate import SimSpec

HANGING = (0.0, math.pi, 0.0, 0.0)
FIVE_DEG = (0.0, math.radians(5.0), 0.0, 0.0)
LIMIT = 1.5  # the device's arm-angle limit [rad]
CFG = DeviceConfig(ts_us=1000, counts_theta=4096, counts_alpha=4096, vmax=10.0, theta_limit=LIMIT)
HALF = 2048  # alpha counts of the pendulum hanging


@pytest.fixture(scope="module")
def lib64() -> Path:
    return device_library(f32=False)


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
        return u

    def frames(self) -> list[tuple[Msg, dict, Frame]]:
        out = [(*unpack_body(f)[:2], f) for f in self.dec.feed(self.dev.tx())]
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
        off = (255 + 255 + 2 + 1 + 3) // 4  # buf, raw, len (u16), overflow (u8), padded to u32
        return tuple(int(v) for v in words[off : off + 3])  # frames, bad_frames, crc_errors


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
