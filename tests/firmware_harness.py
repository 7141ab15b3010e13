"""The test harness of the generated controller (``rip_controller.c``): its host build through
ctypes (:class:`HostController`) and its self-test sequence on an ATmega328P in simavr
(:func:`avr_selftest_run`). Used by the tests and the benchmarks only (benchmarks put ``tests/``
on ``sys.path``); the toolchains are :mod:`rip_dash.firmware.build`'s.
"""

from __future__ import annotations

import ctypes
import re
import struct
from pathlib import Path

import numpy as np

from rip_dash.firmware.build import (
    AVR_FLAGS,
    HOST_FLAGS,
    BuildError,
    code_size,
    cross_compile,
    run_tool,
    tool,
)
from rip_dash.firmware.emit_c import SELFTEST_N

__all__ = ["AvrRun", "HostController", "avr_selftest_run", "build_host"]


def build_host(src: Path, out: Path, extra: list[str] | None = None) -> Path:
    """Compile ``src/rip_controller.c`` into the shared library ``out`` with gcc."""
    run_tool([tool("gcc"), *HOST_FLAGS, *(extra or []), "-o", str(out), str(src / "rip_controller.c"), "-lm"])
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
    run_tool([tool("avr-gcc"), "-std=gnu99", *AVR_FLAGS, "-Wall", "-Wextra", "-Werror", f"-I{src}",
          "-o", str(elf), str(work / "harness.c"), str(src / "rip_controller.c"), "-lm"])  # fmt: skip
    out = run_tool([tool("simavr"), "-m", "atmega328p", "-f", "16000000", str(elf)], timeout=600)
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
