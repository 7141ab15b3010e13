"""The rig link's device firmware, built for the host and driven through ctypes: :class:`Device`.

The C is fixed source in ``rip_dash/firmware/c/`` (``rip_link``: frames, ``rip_core``: the
table-driven controller of the :mod:`rip_dash.firmware.spec` contract, ``rip_device``: the
behaviour of ``docs/protocol.md``), the same files a board compiles. :func:`device_library`
compiles them into a shared library (cached by a hash of the sources and the flags);
:class:`Device` holds one ``rip_device_t`` of it, so ``rip-dash emulate`` and the tests run the
firmware's own code, not a Python imitation of it. :class:`Core` is the bare controller core
(a controller set in, voltages out), for checking it against
:class:`rip_dash.firmware.reference.Reference`.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rip_dash.firmware.spec import FirmwareError
from rip_dash.link.protocol import Nak

__all__ = [
    "C_DIR",
    "C_SOURCES",
    "Core",
    "Device",
    "DeviceConfig",
    "DeviceCounters",
    "DeviceError",
    "device_library",
]

#: The firmware's C sources (package data).
C_DIR = Path(__file__).resolve().parent / "c"
C_SOURCES = ("rip_link.c", "rip_core.c", "rip_device.c")
_HEADERS = ("rip_link.h", "rip_core.h", "rip_device.h")
_FLAGS = ["-std=c99", "-O2", "-shared", "-fPIC", "-Wall", "-Wextra", "-Werror", "-pedantic"]


class DeviceError(FirmwareError):
    """A device configuration or its build is invalid (one-line message)."""


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """The device's own constants, what its ``INFO`` reports (docs/protocol.md).

    Parameters
    ----------
    ts_us : int
        Sample period [µs].
    counts_theta, counts_alpha : int
        Encoder counts per revolution of the arm and the pendulum (count 0 of alpha upright).
    vmax : float
        The voltage clamp [V], > 0.
    theta_limit : float
        The arm-angle limit [rad], > 0: past it the device latches ``THETA_LIMIT``.
    watchdog_ms : int
        Armed with no valid frame from the host this long [ms]: the ``WATCHDOG`` fault.
    max_nc : int
        Most compensator states a controller set may have (1..8, the C's ``RIP_MAX_NC``).
    ol_capacity : int
        The open-loop buffer [samples] (1..4096, the C's ``RIP_OL_MAX``).
    fw_major, fw_minor : int
        Firmware version reported in ``INFO``.
    """

    ts_us: int
    counts_theta: int
    counts_alpha: int
    vmax: float
    theta_limit: float
    watchdog_ms: int = 100
    max_nc: int = 8
    ol_capacity: int = 256
    fw_major: int = 1
    fw_minor: int = 0

    def __post_init__(self) -> None:
        ranges = {
            "ts_us": (1, 2**32 - 1), "counts_theta": (2, 2**30), "counts_alpha": (2, 2**30),
            "watchdog_ms": (1, 65535), "max_nc": (1, 8), "ol_capacity": (1, 4096),
            "fw_major": (0, 255), "fw_minor": (0, 255),
        }  # fmt: skip
        for name, (lo, hi) in ranges.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise DeviceError(f"device {name} must be a whole number in [{lo}, {hi}], not {v!r}")
        for name in ("vmax", "theta_limit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise DeviceError(f"device {name} must be a finite number > 0, not {v!r}")
            object.__setattr__(self, name, float(v))


class _Config(ctypes.Structure):
    _fields_ = [
        ("ts_us", ctypes.c_uint32), ("counts_theta", ctypes.c_uint32),
        ("counts_alpha", ctypes.c_uint32), ("vmax", ctypes.c_float),
        ("theta_limit", ctypes.c_float), ("watchdog_ms", ctypes.c_uint16),
        ("ol_capacity", ctypes.c_uint16), ("max_nc", ctypes.c_uint8), ("fw_major", ctypes.c_uint8),
        ("fw_minor", ctypes.c_uint8), ("reserved", ctypes.c_uint8),
    ]  # fmt: skip


_COUNTERS = ("frames", "bad_frames", "crc_errors", "version_errors", "type_errors", "length_errors",
             "lost", "overruns", "tx_dropped", "naks")  # fmt: skip


class _Counters(ctypes.Structure):
    _fields_ = [(name, ctypes.c_uint32) for name in _COUNTERS]


@dataclass(frozen=True, slots=True)
class DeviceCounters:
    """What the device counted: valid frames acted on, frames dropped by kind (bad, CRC,
    version, type, length), host frames lost (seq gaps), missed deadlines, telemetry it had no
    room to queue, NAKs sent."""

    frames: int
    bad_frames: int
    crc_errors: int
    version_errors: int
    type_errors: int
    length_errors: int
    lost: int
    overruns: int
    tx_dropped: int
    naks: int


def _sources_hash(f32: bool) -> str:
    h = hashlib.sha256(("f32" if f32 else "f64").encode() + " ".join(_FLAGS).encode())
    for name in (*C_SOURCES, *_HEADERS):
        h.update(name.encode() + b"\0" + (C_DIR / name).read_bytes())
    return h.hexdigest()[:16]


def device_library(f32: bool = True, out_dir: Path | None = None) -> Path:
    """The device firmware as a host shared library, compiled once per source hash.

    Parameters
    ----------
    f32 : bool
        Single-precision controller arithmetic (``rip_real`` is ``float``, as on the boards);
        False builds with ``-DRIP_F64`` (double, bit for bit the Python reference).
    out_dir : Path, optional
        Where the library is kept (default: a per-user folder in the system's temporary one).

    Returns
    -------
    Path
        ``librip_device_<f32|f64>_<hash>.so``; gcc ``-std=c99 -O2 -Wall -Wextra -Werror``.
    """
    if out_dir is None:
        out_dir = Path(tempfile.gettempdir()) / f"rip_dash_device_{os.getuid()}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"librip_device_{'f32' if f32 else 'f64'}_{_sources_hash(f32)}.so"
    if lib.exists():
        return lib
    tmp = out_dir / f".{lib.name}.{os.getpid()}.tmp"
    cmd = ["gcc", *_FLAGS, *([] if f32 else ["-DRIP_F64"]), f"-I{C_DIR}", "-o", str(tmp)]
    cmd += [str(C_DIR / s) for s in C_SOURCES] + ["-lm"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except FileNotFoundError:
        raise DeviceError("gcc not found: the device firmware is C (apt-get install gcc)") from None
    if out.returncode != 0:
        msg = " | ".join(out.stderr.strip().splitlines()[:4])
        raise DeviceError(f"building the device firmware failed: {msg}")
    os.replace(tmp, lib)  # atomic: concurrent builders (emulator subprocesses) see a whole file
    return lib


_LIBS: dict[str, ctypes.CDLL] = {}


def _load(library: Path) -> ctypes.CDLL:
    key = str(library)
    if key in _LIBS:
        return _LIBS[key]
    lib = ctypes.CDLL(key)
    vp, u32, i32 = ctypes.c_void_p, ctypes.c_uint32, ctypes.c_int32
    sigs = {
        "rip_device_init": ([vp, ctypes.POINTER(_Config)], None),
        "rip_device_rx": ([vp, ctypes.c_char_p, u32, u32], None),
        "rip_device_step": ([vp, i32, i32, u32], ctypes.c_float),
        "rip_device_missed_deadline": ([vp], None),
        "rip_device_tx": ([vp, vp, u32], u32),
        "rip_device_mode": ([vp], ctypes.c_int),
        "rip_device_faults": ([vp], ctypes.c_int),
        "rip_device_size": ([], u32),
        "rip_device_config_size": ([], u32),
        "rip_device_counters": ([vp, ctypes.POINTER(_Counters)], None),
        "rip_device_ol_left": ([vp], u32),
        "rip_device_loaded": ([vp], ctypes.c_int),
        "rip_device_load": ([vp, ctypes.c_char_p, u32], ctypes.c_int),
        "rip_core_check": ([ctypes.c_char_p, u32, u32], ctypes.c_int),
        "rip_core_load": ([vp, ctypes.c_char_p, ctypes.c_float], None),
        "rip_core_init": ([vp], None),
        "rip_core_mode": ([vp], ctypes.c_int),
        "rip_core_params_size": ([], u32),
        "rip_core_state_size": ([], u32),
        "rip_core_is_f32": ([], ctypes.c_int),
    }
    for name, (args, res) in sigs.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    real = ctypes.c_float if lib.rip_core_is_f32() else ctypes.c_double
    lib.rip_core_step.argtypes, lib.rip_core_step.restype = [vp, vp, i32, i32], real
    if lib.rip_device_config_size() != ctypes.sizeof(_Config):
        raise DeviceError("the device library's rip_device_config_t does not match device.py")
    _LIBS[key] = lib
    return lib


def _buffer(nbytes: int) -> tuple[ctypes.Array, ctypes.c_void_p]:
    buf = (ctypes.c_uint64 * ((nbytes + 7) // 8))()  # 8-byte aligned
    return buf, ctypes.cast(buf, ctypes.c_void_p)


class Device:
    """One ``rip_device_t`` of the host-built firmware (``rip_dash/firmware/c/rip_device.h``).

    Parameters
    ----------
    config : DeviceConfig
        The device's constants.
    library : Path, optional
        A library from :func:`device_library` (default: the float32 build, as on the boards).

    Notes
    -----
    ``now_us`` is the device's clock [µs] (wraps at 2^32); ``rx`` and ``step`` must be given the
    same clock (the watchdog compares them). Not thread-safe: one caller at a time.
    """

    def __init__(self, config: DeviceConfig, library: Path | None = None) -> None:
        if not isinstance(config, DeviceConfig):
            raise DeviceError("config must be a DeviceConfig")
        self.config = config
        self._lib = _load(Path(library) if library is not None else device_library(True))
        self._mem, self._d = _buffer(int(self._lib.rip_device_size()))
        cfg = _Config(config.ts_us, config.counts_theta, config.counts_alpha, config.vmax,
                      config.theta_limit, config.watchdog_ms, config.ol_capacity, config.max_nc,
                      config.fw_major, config.fw_minor, 0)  # fmt: skip
        self._lib.rip_device_init(self._d, ctypes.byref(cfg))
        self._out = ctypes.create_string_buffer(4096)

    def rx(self, data: bytes, now_us: int) -> None:
        """Feed bytes the host sent (any chunk of the stream) at device time ``now_us`` [µs]."""
        data = bytes(data)
        self._lib.rip_device_rx(self._d, data, len(data), int(now_us) & 0xFFFFFFFF)

    def step(self, theta_counts: int, alpha_counts: int, now_us: int) -> float:
        """One sample at ``now_us`` [µs] with the encoders' counts: the voltage to drive [V]."""
        return float(
            self._lib.rip_device_step(self._d, int(theta_counts), int(alpha_counts), int(now_us) & 0xFFFFFFFF)
        )

    def missed_deadline(self) -> None:
        """A sample came late: counted; while armed, the OVERRUN fault."""
        self._lib.rip_device_missed_deadline(self._d)

    def tx(self) -> bytes:
        """Drain the bytes the device queued for the host."""
        chunks = []
        while True:
            n = int(self._lib.rip_device_tx(self._d, self._out, len(self._out)))
            if n == 0:
                return b"".join(chunks)
            chunks.append(self._out.raw[:n])

    def load(self, set_bytes: bytes) -> None:
        """Load a controller set at once, as a board loads its boot controller (before sampling).

        Raises
        ------
        DeviceError
            The set is refused; the message names the NAK reason a CTRL_COMMIT would get.
        """
        data = bytes(set_bytes)
        r = int(self._lib.rip_device_load(self._d, data, len(data)))
        if r:
            raise DeviceError(f"the device refuses the controller set: {Nak(r).name}")

    @property
    def mode(self) -> int:
        """The mode telemetry reports (:class:`rip_dash.link.protocol.LinkMode`)."""
        return int(self._lib.rip_device_mode(self._d))

    @property
    def faults(self) -> int:
        """The latched fault bits (:class:`rip_dash.link.protocol.Fault`)."""
        return int(self._lib.rip_device_faults(self._d))

    @property
    def ol_left(self) -> int:
        """Open-loop samples still buffered."""
        return int(self._lib.rip_device_ol_left(self._d))

    @property
    def loaded(self) -> bool:
        """A controller is loaded."""
        return bool(self._lib.rip_device_loaded(self._d))

    @property
    def counters(self) -> DeviceCounters:
        """What the device counted (dropped frames by kind, lost, overruns...)."""
        c = _Counters()
        self._lib.rip_device_counters(self._d, ctypes.byref(c))
        return DeviceCounters(*(int(getattr(c, n)) for n in _COUNTERS))


class Core:
    """The bare controller core (``rip_core.h``) of a library, loaded with one controller set.

    Parameters
    ----------
    set_bytes : bytes
        A controller set (:func:`rip_dash.link.controller_set.encode_set`).
    theta_limit : float
        The arm-angle limit [rad] (on a device, the device's own).
    library : Path, optional
        A library from :func:`device_library` (default: the float32 build).
    max_nc : int
        Most states accepted (the C's ``RIP_MAX_NC`` at most).
    """

    def __init__(
        self, set_bytes: bytes, theta_limit: float, library: Path | None = None, max_nc: int = 8
    ) -> None:
        self._lib = _load(Path(library) if library is not None else device_library(True))
        data = bytes(set_bytes)
        check = int(self._lib.rip_core_check(data, len(data), int(max_nc)))
        if check != 0:
            raise DeviceError(f"the controller set is {'too big' if check == 2 else 'malformed'}")
        self._pmem, self._p = _buffer(int(self._lib.rip_core_params_size()))
        self._smem, self._s = _buffer(int(self._lib.rip_core_state_size()))
        self._lib.rip_core_load(self._p, data, float(theta_limit))
        self.init()

    def init(self) -> None:
        """``rip_init``: mode OFF, not started, states zero."""
        self._lib.rip_core_init(self._s)

    def step(self, theta_counts: int, alpha_counts: int) -> float:
        """One sample: the voltage [V] in the build's precision."""
        return float(self._lib.rip_core_step(self._p, self._s, int(theta_counts), int(alpha_counts)))

    @property
    def mode(self) -> int:
        """``RIP_MODE_*`` (OFF, SWING, BALANCE, FAULT)."""
        return int(self._lib.rip_core_mode(self._s))
