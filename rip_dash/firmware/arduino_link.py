"""The Arduino Uno sketch of the rig link (``rip-dash export --format arduino --link``).

The sketch is the link's device (``rip_dash/firmware/c``, the same C the emulator runs) on an
Uno: it samples both encoders every ``ts``, runs ``rip_device_step``, drives the motor with its
voltage and streams telemetry; the host (``rip-dash rig``, the dashboard's *Live rig* tab) loads
controllers, arms and disarms it over the serial port. The exported controller is built in as
the boot controller (``INFO`` flags bit 0), so a host may arm it without sending one.

Why a flag and not always: the link device arms only on a host's ``ARM`` and faults when the
host's heartbeats stop, so it cannot run on its own; the plain sketch (issue 16) still balances
a rig with no computer attached.

Why 250,000 baud: the Uno's UART divides its 16 MHz clock, ``16 MHz / (8 (UBRR + 1))`` with
U2X, so 921,600 baud is not reachable (the nearest, 1,000,000, is 8.5 % off: beyond a UART's
tolerance of about 2 %); 1,000,000, 500,000 and 250,000 are exact. Measured on the simulated
Uno (simavr, tests/test_device.py), its 64-byte serial receive buffer overflows at 1,000,000
baud on a 200-byte CTRL_PART even when disarmed, and at 500,000 while a swing-up step runs
(1.2 ms, with the serial interrupts taking their share); at 250,000 the parts arrive disarmed.
The 500 Hz telemetry (32 bytes a sample) is then 64 % of the line. A controller may be sent
while swinging up in the 64-byte parts rip_dash's host sends (tests/test_device.py: no overrun):
the set's CRC is kept up as the parts arrive, the commit checks the set in integer work and the
sample that applies it takes 1.6 ms of cycles instead of 2.5 ms (benchmarks/bench_device.py).
Parts of 128 bytes and more are still lost while swinging up (measured): the step and the serial
interrupts leave too little of each period to empty the 64-byte receive buffer as they arrive.
The Uno's USB bridge (ATmega16U2) and pyserial take 250,000 baud.

Why at least 2 ms: measured in simavr (tests/test_device.py), a balancing step with its
telemetry takes about 0.65 ms at 16 MHz with 4 states, a swing-up step 1.2 ms, and the serial
interrupts take their share; at 1 kHz a step would overrun (the device then latches OVERRUN,
which is safe, but the rig cannot run). The Uno holds controllers of at most 4 states and 32
open-loop samples (its 2 KB of RAM).
"""

from __future__ import annotations

import math

from rip_dash.firmware.arduino import uno_rig_c
from rip_dash.firmware.device import C_DIR, C_SOURCES
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec
from rip_dash.link.controller_set import encode_set

__all__ = ["UNO_BAUD", "UNO_MAX_NC", "UNO_MIN_TS", "link_sketch_files", "link_sketch_ino"]

#: The Uno's link speed [baud] (module docstring: why not 921,600, nor 1,000,000).
UNO_BAUD = 250_000
#: The shortest sample period the Uno runs the link at [s], and the most states it holds.
UNO_MIN_TS = 0.002
UNO_MAX_NC = 4
_HEADERS = ("rip_link.h", "rip_core.h", "rip_device.h")

_TEMPLATE = r"""/* __NAME__.ino: rip-dash's rig-link firmware on an Arduino Uno (ATmega328P, 16 MHz).
 * The device of rip-dash's docs/protocol.md: every RIP_TS_US it reads both encoders, runs the
 * loaded controller when a host has armed it (0 V otherwise), drives the motor and sends
 * telemetry at __BAUD__ baud 8N1. Safety is the device's: the clamp at RIP_VMAX, the arm-angle
 * limit, the heartbeat watchdog, faults latched until the host's DISARM; it never arms by itself.
 * Built-in controller: '__CTRL__' (rip_boot.h). Boot with the pendulum hanging at rest and the
 * arm at theta = 0. LED: on while armed, off otherwise; blinking while a fault is latched. */
#include <avr/pgmspace.h>
#include <string.h>
#include "rip_device.h"
#include "rip_boot.h"

__RIG__
#define LINK_BAUD __BAUD__UL /* exact from 16 MHz (921600 is not): see rip_dash/firmware/arduino_link.py */

static rip_device_t dev;
static const rip_device_config_t cfg = {RIP_TS_US, RIP_COUNTS_THETA, RIP_COUNTS_ALPHA, RIP_VMAX,
    RIP_THETA_LIMIT, RIP_WATCHDOG_MS, RIP_OL_MAX, RIP_MAX_NC, RIP_FW_MAJOR, RIP_FW_MINOR, 0};

/* The host's bytes into the device, the device's out to the host, as the UART allows. */
static void link_io(void)
{
    uint8_t buf[16]; /* on the stack: the Uno has about 240 bytes of it */
    uint8_t n = 0;
    int room;
    while (n < sizeof buf && Serial.available() > 0) buf[n++] = (uint8_t)Serial.read();
    if (n) rip_device_rx(&dev, buf, n, micros());
    while ((room = Serial.availableForWrite()) > 0) {
        uint32_t k = rip_device_tx(&dev, buf, room < (int)sizeof buf ? (uint32_t)room : sizeof buf);
        if (k == 0) break;
        Serial.write(buf, k);
    }
}

void setup()
{
    rig_pins();
    Serial.begin(LINK_BAUD);
    rip_device_init(&dev, &cfg);
    memcpy_P(dev.set, RIP_BOOT_SET, RIP_BOOT_SET_LEN); /* the built-in controller, from flash */
    (void)rip_device_load(&dev, dev.set, RIP_BOOT_SET_LEN); /* refused: INFO says none loaded */
    rig_start();
}

void loop()
{
    uint16_t now;
    int32_t th, al;
    float v;
    int mode;
    do { /* serve the link while waiting for the tick */
        link_io();
        noInterrupts();
        now = ticks;
        interrupts();
    } while (now == ticks_done);
    if ((uint16_t)(now - ticks_done) > 1) rip_device_missed_deadline(&dev); /* a sample was missed */
    noInterrupts();
    th = theta_counts;
    al = alpha_counts;
    interrupts();
    v = rip_device_step(&dev, th, al, micros());
    motor(v);
    mode = rip_device_mode(&dev);
    digitalWrite(LED_PIN, mode == RIP_MODE_FAULT ? ((now >> 7) & 1) : (mode != RIP_MODE_OFF));
    ticks_done = now;
}
"""


def _boot_header(spec: FirmwareSpec, watchdog_ms: int) -> str:
    data = encode_set(spec)
    rows = [", ".join(f"0x{b:02x}" for b in data[i : i + 16]) for i in range(0, len(data), 16)]
    body = ",\n    ".join(rows)
    return "\n".join([
        f"/* rip_boot.h: the device constants and the built-in controller '{spec.name}' of the link",
        " * firmware (generated by rip-dash). The constants are the device's INFO: a host's controller",
        " * must match RIP_TS_US, the counts and RIP_VMAX or it is refused. */",
        "#ifndef RIP_BOOT_H",
        "#define RIP_BOOT_H",
        "#include <avr/pgmspace.h>",
        f"#define RIP_TS_US {round(spec.ts * 1e6)}UL /* sample period [us] */",
        f"#define RIP_COUNTS_THETA {spec.counts_theta}UL /* arm encoder [counts/rev] */",
        f"#define RIP_COUNTS_ALPHA {spec.counts_alpha}UL /* pendulum encoder [counts/rev], 0 upright */",
        f"#define RIP_VMAX {float(spec.vmax)!r}f /* the clamp [V] */",
        f"#define RIP_THETA_LIMIT {float(spec.theta_limit)!r}f /* arm-angle limit [rad]"
        f" ({math.degrees(spec.theta_limit):g} deg) */",
        f"#define RIP_WATCHDOG_MS {int(watchdog_ms)}u /* no valid frame this long while armed: fault [ms] */",
        "#define RIP_FW_MAJOR 1u",
        "#define RIP_FW_MINOR 0u",
        f"#define RIP_BOOT_SET_LEN {len(data)}u /* bytes of the controller set (docs/protocol.md) */",
        f"static const uint8_t RIP_BOOT_SET[RIP_BOOT_SET_LEN] PROGMEM = {{\n    {body}\n}};",
        "#endif /* RIP_BOOT_H */",
        "",
    ])  # fmt: skip


def link_sketch_ino(spec: FirmwareSpec, name: str, supply_volts: float | None = None) -> str:
    """The ``.ino`` text of the link firmware for ``spec``'s rig constants.

    Raises
    ------
    FirmwareError
        A sample period shorter than :data:`UNO_MIN_TS` or not a whole number of µs, more than
        :data:`UNO_MAX_NC` states, or a period Timer1 cannot count.
    """
    ts_us = spec.ts * 1e6
    if abs(ts_us - round(ts_us)) > 1e-6 * ts_us:
        raise FirmwareError(f"the sample period {spec.ts:g} s is not a whole number of microseconds")
    if spec.ts < UNO_MIN_TS - 1e-12:
        raise FirmwareError(
            f"the Uno runs the link at a sample period of at least {UNO_MIN_TS * 1e3:g} ms, not "
            f"{spec.ts * 1e3:g} ms (a swing-up step and its telemetry take 1.2 ms): design at --ts-fb 0.002"
        )
    if spec.nc > UNO_MAX_NC:
        raise FirmwareError(f"the Uno holds controllers of at most {UNO_MAX_NC} states, not {spec.nc}")
    supply = spec.vmax if supply_volts is None else float(supply_volts)
    rig = uno_rig_c(spec.ts, supply, "(RIP_TS_US / 1e6)", "RIP_COUNTS_ALPHA / 2")
    subs = {"__RIG__": rig, "__NAME__": name, "__CTRL__": spec.name, "__BAUD__": str(UNO_BAUD)}
    text = _TEMPLATE
    for key, value in subs.items():
        text = text.replace(key, value)
    return text


def link_sketch_files(spec: FirmwareSpec, name: str, watchdog_ms: int = 100) -> dict[str, str]:
    """The sketch folder's files: ``name.ino``, ``rip_boot.h`` and the device's C sources."""
    if not 1 <= int(watchdog_ms) <= 65535:
        raise FirmwareError(f"watchdog_ms must be in [1, 65535], not {watchdog_ms!r}")
    files = {f"{name}.ino": link_sketch_ino(spec, name), "rip_boot.h": _boot_header(spec, watchdog_ms)}
    for src in (*C_SOURCES, *_HEADERS):
        files[src] = (C_DIR / src).read_text(encoding="utf-8")
    return files
