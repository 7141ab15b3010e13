"""Build helpers for the tests and benchmarks: the host library through ctypes, the cross
toolchains (Cortex-M4F, ATmega328P) with their code sizes, and ``simavr`` runs.

The toolchains are Debian's ``gcc``, ``gcc-arm-none-eabi``, ``gcc-avr`` + ``avr-libc``,
``simavr`` and ``arduino-core-avr`` (``scripts/test.sh`` installs them); each helper raises
:class:`BuildError` with the compiler's message when a build fails.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np

from rip_dash.firmware.emit_c import SELFTEST_N
from rip_dash.firmware.spec import FirmwareError

__all__ = [
    "ARDUINO_AVR",
    "AVR_FLAGS",
    "CM4F_FLAGS",
    "HOST_FLAGS",
    "WARN_FLAGS",
    "AvrRun",
    "BuildError",
    "HostController",
    "avr_selftest_run",
    "build_host",
    "code_size",
    "compile_arduino_sketch",
    "cross_compile",
    "tool",
]

WARN_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
HOST_FLAGS = [*WARN_FLAGS, "-O2", "-shared", "-fPIC"]
CM4F_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-O2"]
AVR_FLAGS = ["-mmcu=atmega328p", "-Os"]
#: Debian's Arduino AVR core (arduino-core-avr).
ARDUINO_AVR = Path("/usr/share/arduino/hardware/arduino/avr")


class BuildError(FirmwareError):
    """A compiler, a tool or a simulated program failed (its message in one line)."""


def tool(name: str) -> str:
    """The path of an installed tool, or BuildError naming the Debian package to install."""
    path = shutil.which(name)
    if path is None:
        raise BuildError(f"{name} not found: apt-get install the toolchains listed in scripts/test.sh")
    return path


def _run(cmd: list[str], cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if out.returncode != 0:
        msg = (out.stderr or out.stdout).strip().splitlines()
        raise BuildError(f"{Path(cmd[0]).name} failed: {' | '.join(msg[:6])}")
    return out


def build_host(src: Path, out: Path, extra: list[str] | None = None) -> Path:
    """Compile ``src/rip_controller.c`` into the shared library ``out`` with gcc."""
    _run([tool("gcc"), *HOST_FLAGS, *(extra or []), "-o", str(out), str(src / "rip_controller.c"), "-lm"])
    return out


class _Ctl(ctypes.Structure):
    _fields_ = [("buf", ctypes.c_uint8 * 1024)]  # larger than any rip_controller_t


class HostController:
    """The built controller through ctypes: ``init``, ``step`` (in the build's precision), ``mode``."""

    def __init__(self, lib: Path, f32: bool) -> None:
        self.lib = ctypes.CDLL(str(lib))
        real = ctypes.c_float if f32 else ctypes.c_double
        self.lib.rip_step_real.restype = real
        self.lib.rip_step_real.argtypes = [ctypes.c_void_p, ctypes.c_int32, ctypes.c_int32]
        self.lib.rip_step.restype = ctypes.c_float
        self.lib.rip_step.argtypes = [ctypes.c_void_p, ctypes.c_int32, ctypes.c_int32]
        self.lib.rip_mode.argtypes = [ctypes.c_void_p]
        self.lib.rip_init.argtypes = [ctypes.c_void_p]
        self._c = _Ctl()
        self._p = ctypes.cast(ctypes.pointer(self._c), ctypes.c_void_p)
        self.init()

    def init(self) -> None:
        self.lib.rip_init(self._p)

    def step(self, theta_counts: int, alpha_counts: int) -> float:
        """``rip_step_real``: the voltage [V] in the build's precision."""
        return float(self.lib.rip_step_real(self._p, int(theta_counts), int(alpha_counts)))

    def step_float(self, theta_counts: int, alpha_counts: int) -> float:
        """``rip_step``: the voltage [V] as the float the firmware applies."""
        return float(self.lib.rip_step(self._p, int(theta_counts), int(alpha_counts)))

    @property
    def mode(self) -> int:
        return int(self.lib.rip_mode(self._p))

    def selftest(self) -> int:
        return int(self.lib.rip_selftest())

    def run(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Voltages and modes on ``counts`` (n, 2) from ``rip_init``."""
        self.init()
        u = np.empty(len(counts))
        m = np.empty(len(counts), dtype=np.int64)
        for k, (ct, ca) in enumerate(np.asarray(counts, dtype=np.int64)):
            u[k] = self.step(int(ct), int(ca))
            m[k] = self.mode
        return u, m


def cross_compile(src: Path, out: Path, target: str) -> Path:
    """Compile the controller to an object file: ``target`` 'cm4f' (arm-none-eabi) or 'avr'."""
    if target == "cm4f":
        cc, flags = tool("arm-none-eabi-gcc"), CM4F_FLAGS
    elif target == "avr":
        cc, flags = tool("avr-gcc"), AVR_FLAGS
    else:
        raise BuildError(f"unknown target {target!r}: cm4f or avr")
    _run([cc, *WARN_FLAGS, *flags, "-c", "-o", str(out), str(src / "rip_controller.c")])
    return out


def code_size(obj: Path, target: str) -> dict[str, int]:
    """``text``, ``data``, ``bss`` [bytes] by arm-none-eabi-size / avr-size (Berkeley format)."""
    size = tool("arm-none-eabi-size" if target == "cm4f" else "avr-size")
    line = _run([size, str(obj)]).stdout.strip().splitlines()[-1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


_AVR_HARNESS = r"""
/* rip_dash's simavr harness: the self-test sequence through rip_step on an ATmega328P at
 * 16 MHz; each output's float bits and the cycles of its call (Timer1 at clk/1 with its
 * overflows counted) go out on UART0 as hex, then rip_selftest()'s result. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <string.h>
#include "rip_controller.h"
static volatile uint16_t ovf;
ISR(TIMER1_OVF_vect) { ovf++; }
static void tx(char ch) { while (!(UCSR0A & (1 << UDRE0))); UDR0 = ch; }
static void hex32(uint32_t v) { int i; for (i = 28; i >= 0; i -= 4) tx("0123456789abcdef"[(v >> i) & 15]); }
static uint32_t now(void) { uint16_t t, o; cli(); t = TCNT1; o = ovf;
    if ((TIFR1 & (1 << TOV1)) && t < 0x8000) o++; sei(); return ((uint32_t)o << 16) | t; }
int main(void)
{
    rip_controller_t c; int k; int32_t th, al; uint32_t t0, t1, bits; float u;
    UBRR0 = 0; UCSR0B = (1 << TXEN0);
    TCCR1A = 0; TCCR1B = (1 << CS10); TIMSK1 = (1 << TOIE1); sei();
    t0 = now(); t1 = now(); hex32(t1 - t0); tx('\n'); /* the timer's own overhead */
    rip_init(&c);
    for (k = 0; k < RIP_SELFTEST_N; k++) {
        rip_selftest_input(k, &th, &al);
        t0 = now(); u = rip_step(&c, th, al); t1 = now();
        memcpy(&bits, &u, 4);
        hex32(bits); tx(' '); hex32(t1 - t0); tx(' '); tx('0' + rip_mode(&c)); tx('\n');
    }
    hex32((uint32_t)rip_selftest()); tx('\n');
    cli(); sleep_cpu();
    return 0;
}
"""


class AvrRun:
    """The outputs [V], modes, cycles per call (timer overhead removed) and self-test result."""

    def __init__(
        self, u: np.ndarray, modes: np.ndarray, cycles: np.ndarray, selftest: int, size: dict
    ) -> None:
        self.u, self.modes, self.cycles, self.selftest, self.size = u, modes, cycles, selftest, size


def avr_selftest_run(src: Path, work: Path) -> AvrRun:
    """Build the harness with ``src``'s (float32) controller for the ATmega328P and run it in simavr."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "harness.c").write_text(_AVR_HARNESS, encoding="utf-8")
    elf = work / "harness.elf"
    _run([tool("avr-gcc"), "-std=gnu99", *AVR_FLAGS, "-Wall", "-Wextra", "-Werror", f"-I{src}",
          "-o", str(elf), str(work / "harness.c"), str(src / "rip_controller.c"), "-lm"])  # fmt: skip
    out = _run([tool("simavr"), "-m", "atmega328p", "-f", "16000000", str(elf)], timeout=600)
    text = re.sub(r"\x1b\[[0-9;]*m", "", out.stderr + out.stdout)
    lines = [ln.strip().rstrip(".") for ln in text.splitlines()]
    rows = [ln for ln in lines if re.fullmatch(r"[0-9a-f]{8}( [0-9a-f]{8} \d)?", ln)]
    if len(rows) != SELFTEST_N + 2:
        raise BuildError(f"simavr printed {len(rows)} result lines, not {SELFTEST_N + 2}: {text[-300:]!r}")
    overhead = int(rows[0], 16)
    u, cyc, modes = [], [], []
    for row in rows[1:-1]:
        b, c, m = row.split()
        u.append(struct.unpack("<f", bytes.fromhex(b)[::-1])[0])
        cyc.append(int(c, 16) - overhead)
        modes.append(int(m))
    size = code_size(cross_compile(src, work / "rip_controller.o", "avr"), "avr")
    return AvrRun(np.array(u), np.array(modes), np.array(cyc), int(rows[-1], 16), size)


def compile_arduino_sketch(sketch: Path, work: Path) -> dict[str, int]:
    """Compile and link a sketch folder for an Uno against Debian's arduino-core-avr; its size.

    The core's sources and the sketch are compiled with avr-g++/avr-gcc and the core's include
    paths, as arduino-builder does (``.ino`` compiled as C++ with ``Arduino.h`` included).
    """
    core, variant = ARDUINO_AVR / "cores" / "arduino", ARDUINO_AVR / "variants" / "standard"
    if not core.is_dir():
        raise BuildError(f"{core} not found: apt-get install arduino-core-avr")
    work.mkdir(parents=True, exist_ok=True)
    common = [*AVR_FLAGS, "-DF_CPU=16000000L", "-DARDUINO=10819", "-DARDUINO_AVR_UNO",
              "-DARDUINO_ARCH_AVR", f"-I{core}", f"-I{variant}", f"-I{sketch}",
              "-ffunction-sections", "-fdata-sections"]  # fmt: skip
    objs = []
    for src in sorted(core.glob("*.c")) + sorted(core.glob("*.cpp")) + sorted(core.glob("*.S")):
        if src.name in ("main.cpp",):
            continue
        cc = tool("avr-g++") if src.suffix == ".cpp" else tool("avr-gcc")
        # Debian 12's avr-gcc 5.4 defines DECIMAL_DIG for C99 only; the 1.8 core's WString.cpp
        # reads it in C++11 (the Arduino IDE's own avr-gcc 7 defines it there too)
        cxx = ["-std=gnu++11", "-fno-exceptions", "-fno-threadsafe-statics", "-DDECIMAL_DIG=__DECIMAL_DIG__"]
        extra = cxx if src.suffix == ".cpp" else []
        extra += ["-x", "assembler-with-cpp"] if src.suffix == ".S" else []
        obj = work / f"core_{src.name}.o"
        _run([cc, *common, *extra, "-c", "-o", str(obj), str(src)])
        objs.append(obj)
    main_cpp = work / "sketch_main.cpp"
    ino = next(sketch.glob("*.ino"))
    main_cpp.write_text(f'#include <Arduino.h>\n#line 1 "{ino.name}"\n' + ino.read_text(encoding="utf-8"))
    warn = ["-Wall", "-Wextra", "-Werror"]
    _run([tool("avr-g++"), *common, *warn, "-std=gnu++11", "-fno-exceptions", "-c", "-o",
          str(work / "sketch.o"), str(main_cpp)])  # fmt: skip
    c_objs = []
    for csrc in sorted(sketch.glob("*.c")):  # rip_controller.c, or the link firmware's sources
        c_objs.append(work / f"sketch_{csrc.stem}.o")
        _run([tool("avr-gcc"), *common, *WARN_FLAGS, "-c", "-o", str(c_objs[-1]), str(csrc)])
    _run(
        [
            tool("avr-g++"),
            *common,
            *warn,
            "-std=gnu++11",
            "-c",
            "-o",
            str(work / "main.o"),
            str(core / "main.cpp"),
        ]
    )
    elf = work / "sketch.elf"
    _run([tool("avr-gcc"), *AVR_FLAGS, "-Wl,--gc-sections", "-o", str(elf), str(work / "sketch.o"),
          *map(str, c_objs), str(work / "main.o"), *map(str, objs), "-lm"])  # fmt: skip
    return code_size(elf, "avr")
