"""The device firmware on the boards: cross builds with their sizes, an ATmega328P run in simavr,
and the Uno link sketch on a simulated ATmega328P with its UART on a pty (:func:`simavr_serve`).

The sources are :data:`rip_dash.firmware.device.C_SOURCES`, unchanged; the headers pick the
small-RAM sizes on AVR (``RIP_MAX_NC`` 4, ``RIP_OL_MAX`` 32, ``RIP_TXQ`` 128).
"""

from __future__ import annotations

import contextlib
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from rip_dash.firmware.build import AVR_FLAGS, CM4F_FLAGS, WARN_FLAGS, BuildError, code_size, tool
from rip_dash.firmware.device import C_DIR, C_SOURCES

if TYPE_CHECKING:
    from rip_dash.firmware.spec import FirmwareSpec

__all__ = ["AvrDeviceRun", "avr_device_run", "device_cross", "simavr_runner", "simavr_serve", "uno_link_elf"]


def device_cross(target: str, work: Path) -> dict[str, int]:
    """Cross-compile the device sources for a board; their sizes [bytes].

    Parameters
    ----------
    target : {'cm4f', 'avr'}
        Cortex-M4F (arm-none-eabi-gcc, hard float) or ATmega328P (avr-gcc ``-Os``; the headers'
        small-RAM sizes: ``RIP_MAX_NC`` 4, ``RIP_OL_MAX`` 32, ``RIP_TXQ`` 128), with ``-std=c99
        -Wall -Wextra -Werror -pedantic`` as :mod:`rip_dash.firmware.build` builds the controller.
    work : Path
        A folder for the objects.

    Returns
    -------
    dict
        ``text``, ``data``, ``bss`` of the three objects together (code and constants), and
        ``ram``: one ``rip_device_t`` (all of the device's state; the board adds its stack).
    """
    if target == "cm4f":
        cc, flags, size = tool("arm-none-eabi-gcc"), CM4F_FLAGS, "cm4f"
    elif target == "avr":
        cc, flags, size = tool("avr-gcc"), AVR_FLAGS, "avr"
    else:
        raise BuildError(f"unknown target {target!r}: cm4f or avr")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    total = {"text": 0, "data": 0, "bss": 0}
    for src in C_SOURCES:
        obj = work / f"{Path(src).stem}.{target}.o"
        _cross(cc, [*WARN_FLAGS, *flags, f"-I{C_DIR}", "-c", "-o", str(obj), str(C_DIR / src)])
        for k, v in code_size(obj, size).items():
            total[k] += v
    probe = work / "rip_device_ram.c"
    probe.write_text('#include "rip_device.h"\nrip_device_t rip_device_ram;\n', encoding="utf-8")
    obj = work / f"rip_device_ram.{target}.o"
    _cross(cc, [*WARN_FLAGS, *flags, "-fno-common", f"-I{C_DIR}", "-c", "-o", str(obj), str(probe)])
    total["ram"] = code_size(obj, size)["bss"]
    return total


def _cross(cc: str, args: list[str]) -> None:
    out = subprocess.run([cc, *args], capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        msg = " | ".join((out.stderr or out.stdout).strip().splitlines()[:6])
        raise BuildError(f"{Path(cc).name} failed: {msg}")


_AVR_DEVICE_HARNESS = r"""
/* rip_dash's simavr harness of the device: a script of host bytes and encoder counts, one
 * entry per sample, through rip_device_rx and rip_device_step on an ATmega328P at 16 MHz; per
 * sample the most cycles one received byte took (the frame it completed acted on), the cycles
 * of the step (Timer1 at clk/1, overflows counted) and the bytes the device queued, in hex on
 * UART0. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/pgmspace.h>
#include <avr/sleep.h>
#include <stdint.h>
#include "rip_device.h"
#include "script.h"
static volatile uint16_t ovf;
ISR(TIMER1_OVF_vect) { ovf++; }
static void tx(char ch) { while (!(UCSR0A & (1 << UDRE0))); UDR0 = ch; }
static void hex8(uint8_t v) { tx("0123456789abcdef"[v >> 4]); tx("0123456789abcdef"[v & 15]); }
static void hex32(uint32_t v) { hex8(v >> 24); hex8(v >> 16); hex8(v >> 8); hex8(v); }
static uint32_t now(void) { uint16_t t, o; cli(); t = TCNT1; o = ovf;
    if ((TIFR1 & (1 << TOV1)) && t < 0x8000) o++; sei(); return ((uint32_t)o << 16) | t; }
static rip_device_t dev;
int main(void)
{
    static const rip_device_config_t cfg = CONFIG;
    uint16_t k, i;
    uint8_t b[16], n, j;
    uint32_t t0, t1, over, rx;
    UBRR0 = 0; UCSR0B = (1 << TXEN0);
    TCCR1A = 0; TCCR1B = (1 << CS10); TIMSK1 = (1 << TOIE1); sei();
    t0 = now(); t1 = now(); over = t1 - t0;
    rip_device_init(&dev, &cfg);
    for (k = 0; k < SCRIPT_N; k++) {
        rx = 0;
        for (i = pgm_read_word(&rx_off[k]); i < pgm_read_word(&rx_off[k + 1]); i++) {
            b[0] = pgm_read_byte(&rx_data[i]);
            t0 = now();
            rip_device_rx(&dev, b, 1, (uint32_t)k * TS_US);
            t1 = now();
            if (t1 - t0 - over > rx) rx = t1 - t0 - over;
        }
        tx('R'); tx(' '); hex32(rx); tx('\n');
        t0 = now();
        rip_device_step(&dev, (int16_t)pgm_read_word(&th[k]), (int16_t)pgm_read_word(&al[k]),
                        (uint32_t)(k + 1) * TS_US);
        t1 = now();
        tx('S'); tx(' '); hex32(t1 - t0 - over); tx('\n');
        while ((n = (uint8_t)rip_device_tx(&dev, b, sizeof b)) != 0) {
            tx('T'); tx(' ');
            for (j = 0; j < n; j++) hex8(b[j]);
            tx('\n');
        }
    }
    tx('E'); tx('\n');
    cli(); sleep_cpu();
    return 0;
}
"""


class AvrDeviceRun:
    """Per sample of the script: the bytes the device sent, the cycles of its step and the most
    cycles one of the sample's received bytes took (``rx_cycles``: the byte that completes a
    frame pays for acting on it)."""

    def __init__(self, tx: list[bytes], cycles: list[int], rx_cycles: list[int] | None = None) -> None:
        self.tx, self.cycles = tx, cycles
        self.rx_cycles = [0] * len(cycles) if rx_cycles is None else rx_cycles


def _c_array(name: str, ctype: str, values: list[int]) -> str:
    body = ", ".join(str(v) for v in values) or "0"
    return f"static const {ctype} {name}[] PROGMEM = {{{body}}};"


def avr_device_run(
    script: list[tuple[bytes, int, int]], config: dict[str, float | int], work: Path
) -> AvrDeviceRun:
    """Run the device on an ATmega328P in simavr through ``script``.

    Parameters
    ----------
    script : list of (bytes, int, int)
        Per sample ``k``: the host's bytes fed at ``k * ts_us`` [µs], then the encoders' counts
        (int16 range) of the step at ``(k + 1) * ts_us``.
    config : dict
        ``rip_device_config_t``'s fields (:class:`rip_dash.firmware.device.DeviceConfig`'s).
    work : Path
        A folder for the harness and its build.
    """
    import re

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    data = b"".join(s[0] for s in script)
    offs = [0]
    for chunk, _, _ in script:
        offs.append(offs[-1] + len(chunk))
    names = ("ts_us", "counts_theta", "counts_alpha", "vmax", "theta_limit", "watchdog_ms",
             "ol_capacity", "max_nc", "fw_major", "fw_minor")  # fmt: skip
    init = ", ".join(
        f"{float(config[n])!r}f" if n in ("vmax", "theta_limit") else f"{int(config[n])}u" for n in names
    )
    header = [
        f"#define SCRIPT_N {len(script)}u",
        f"#define TS_US {int(config['ts_us'])}ul",
        f"#define CONFIG {{{init}, 0}}",
        _c_array("rx_data", "uint8_t", list(data)),
        _c_array("rx_off", "uint16_t", offs),
        _c_array("th", "int16_t", [s[1] for s in script]),
        _c_array("al", "int16_t", [s[2] for s in script]),
    ]
    (work / "script.h").write_text("\n".join(header) + "\n", encoding="utf-8")
    (work / "harness.c").write_text(_AVR_DEVICE_HARNESS, encoding="utf-8")
    elf = work / "device.elf"
    srcs = [str(work / "harness.c"), *(str(C_DIR / s) for s in C_SOURCES)]
    flags = ["-std=gnu99", *AVR_FLAGS, "-Wall", "-Wextra", "-Werror", f"-I{C_DIR}", f"-I{work}"]
    _cross(tool("avr-gcc"), [*flags, "-o", str(elf), *srcs, "-lm"])
    out = subprocess.run([tool("simavr"), "-m", "atmega328p", "-f", "16000000", str(elf)],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    text = re.sub(r"\x1b\[[0-9;]*m", "", out.stderr + out.stdout)
    tx: list[bytes] = []
    cycles: list[int] = []
    lines = [ln.strip().rstrip(".") for ln in text.splitlines()]
    rx_cycles: list[int] = []
    for line in lines:
        if re.fullmatch(r"R [0-9a-f]{8}", line):
            rx_cycles.append(int(line[2:], 16))
        elif re.fullmatch(r"S [0-9a-f]{8}", line):
            cycles.append(int(line[2:], 16))
            tx.append(b"")
        elif re.fullmatch(r"T (?:[0-9a-f]{2})+", line) and tx:
            tx[-1] += bytes.fromhex(line[2:])
    if len(cycles) != len(script) or len(rx_cycles) != len(script) or "E" not in lines:
        raise BuildError(f"simavr printed {len(cycles)} samples, not {len(script)}: {text[-300:]!r}")
    return AvrDeviceRun(tx, cycles, rx_cycles)


_SIMAVR_RUNNER = r"""
/* rip_dash's simavr runner: an ATmega328P at 16 MHz running an ELF, its UART0 on a pty
 * (simavr's uart_pty part); prints 'serving PTY' and runs until SIGTERM or the program ends. */
#include <signal.h>
#include <stdio.h>
#include "sim_avr.h"
#include "sim_elf.h"
#include "uart_pty.h"
static volatile sig_atomic_t stop = 0;
static void on_signal(int s) { (void)s; stop = 1; }
int main(int argc, char **argv)
{
    elf_firmware_t f = {{0}};
    avr_t *avr;
    uart_pty_t pty;
    int state;
    if (argc < 2 || elf_read_firmware(argv[1], &f) != 0) return 2;
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) return 2;
    avr_init(avr);
    f.frequency = 16000000;
    avr_load_firmware(avr, &f);
    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    printf("serving %s\n", pty.pty.slavename);
    fflush(stdout);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    do state = avr_run(avr); while (!stop && state != cpu_Done && state != cpu_Crashed);
    uart_pty_stop(&pty);
    return 0;
}
"""
_SIMAVR_INCLUDE = Path("/usr/include/simavr")


def simavr_runner(work: Path) -> Path:
    """Build the simavr runner (the ATmega328P with its UART on a pty) into ``work``.

    Needs Debian's ``libsimavr-dev`` (headers, ``libsimavr``, ``libsimavrparts``).
    """
    if not (_SIMAVR_INCLUDE / "parts" / "uart_pty.h").exists():
        raise BuildError("simavr's headers not found: apt-get install libsimavr-dev")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    (work / "runner.c").write_text(_SIMAVR_RUNNER, encoding="utf-8")
    exe = work / "rip_simavr_runner"
    inc = [f"-I{_SIMAVR_INCLUDE}", f"-I{_SIMAVR_INCLUDE / 'parts'}"]
    libs = ["-lsimavrparts", "-lsimavr", "-lpthread", "-lutil"]
    _cross(tool("gcc"), ["-O2", *inc, str(work / "runner.c"), *libs, "-o", str(exe)])
    return exe


def uno_link_elf(spec: FirmwareSpec, work: Path) -> Path:
    """The Uno link sketch of ``spec`` (``export --format arduino --link``) built into an ELF."""
    from rip_dash.firmware.arduino_link import link_sketch_files
    from rip_dash.firmware.build import compile_arduino_sketch

    sketch = Path(work) / "rip_link_uno"
    sketch.mkdir(parents=True, exist_ok=True)
    for name, text in link_sketch_files(spec, sketch.name).items():
        (sketch / name).write_text(text, encoding="utf-8")
    compile_arduino_sketch(sketch, Path(work) / "build")
    return Path(work) / "build" / "sketch.elf"


@contextlib.contextmanager
def simavr_serve(elf: Path, runner: Path, timeout: float = 20.0) -> Iterator[str]:
    """Run ``elf`` on a simulated ATmega328P with its UART on a pty; yield the pty's path.

    The simulation runs slower than real time (about a fifth on one core): the device's clock
    is the simulated one, so its watchdog and sample period are in simulated time.
    """
    proc = subprocess.Popen([str(runner), str(elf)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + timeout
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                raise BuildError("the simavr runner ended before serving its UART")
            if line.startswith("serving "):
                yield line.split()[1]
                return
        raise BuildError(f"the simavr runner served no pty within {timeout:g} s")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
