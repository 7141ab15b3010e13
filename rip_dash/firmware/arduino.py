"""An Arduino (Uno, ATmega328P at 16 MHz) sketch around the generated controller: :func:`sketch_ino`.

The loop reads two quadrature encoders (x4 decoding on pin-change interrupts), keeps the
sample period with Timer1 in CTC mode, calls ``rip_step`` once per tick and drives a
PWM + direction motor driver. It stops the motor for good (until reset) when the self-test
fails at boot, when the controller faults (arm limit) or when a tick arrives before the last
step was done (a missed deadline).
"""

from __future__ import annotations

import re
from pathlib import Path

from rip_dash.firmware.spec import FirmwareError, FirmwareSpec

__all__ = ["sketch_ino", "sketch_name", "timer1_prescale", "uno_rig_c"]

_RIG = r"""/* ---------------- the rig: pins, directions and PWM scale (edit here only) ---------------- */
/* Encoders on port C (pin-change interrupt PCINT1), x4 decoding: counts per rev must equal the
 * controller's (4 x the encoder's lines per rev). */
#define ENC_THETA_A_BIT 0 /* A0 = PC0: arm encoder channel A */
#define ENC_THETA_B_BIT 1 /* A1 = PC1: arm encoder channel B */
#define ENC_ALPHA_A_BIT 2 /* A2 = PC2: pendulum encoder channel A */
#define ENC_ALPHA_B_BIT 3 /* A3 = PC3: pendulum encoder channel B */
#define THETA_DIRECTION 1 /* -1 if turning the arm towards +theta counts down */
#define ALPHA_DIRECTION 1 /* -1 if the pendulum's count decreases for alpha increasing */
#define MOTOR_PWM_PIN 11  /* OC2A (Timer2): |V| as PWM duty */
#define MOTOR_DIR_PIN 12  /* HIGH for V > 0 */
#define MOTOR_ENABLE_PIN 8 /* HIGH enables the driver */
#define SUPPLY_VOLTS __SUPPLY__ /* driver supply [V]: PWM 255 applies this voltage */
#define PWM_PER_VOLT (255.0f / SUPPLY_VOLTS) /* [1/V] */
#define LED_PIN 13
/* ----------------------------------------------------------------------------------------- */

#define ENC_MASK ((uint8_t)((1 << ENC_THETA_A_BIT) | (1 << ENC_THETA_B_BIT) | \
                             (1 << ENC_ALPHA_A_BIT) | (1 << ENC_ALPHA_B_BIT)))
#define TIMER1_PRESCALE __PRESCALE__UL
#define TIMER1_TOP ((uint16_t)(F_CPU / TIMER1_PRESCALE * __TS_SECONDS__ + 0.5) - 1) /* the period [s] */

static volatile int32_t theta_counts = 0;
static volatile int32_t alpha_counts = __ALPHA_HALF__; /* hanging = pi */
static volatile uint8_t enc_last = 0;
static volatile uint16_t ticks = 0;
static uint16_t ticks_done = 0;
static const int8_t QUAD[16] = {0, -1, 1, 0, 1, 0, 0, -1, -1, 0, 0, 1, 0, 1, -1, 0};

ISR(PCINT1_vect)
{
    uint8_t p = PINC;
    uint8_t th = (uint8_t)((((p >> ENC_THETA_A_BIT) & 1) << 1) | ((p >> ENC_THETA_B_BIT) & 1));
    uint8_t al = (uint8_t)((((p >> ENC_ALPHA_A_BIT) & 1) << 1) | ((p >> ENC_ALPHA_B_BIT) & 1));
    theta_counts += THETA_DIRECTION * QUAD[((enc_last & 3) << 2) | th];
    alpha_counts += ALPHA_DIRECTION * QUAD[(enc_last & 12) | al];
    enc_last = (uint8_t)((al << 2) | th);
}

ISR(TIMER1_COMPA_vect) { ticks++; }

static void motor(float v)
{
    float duty = (v < 0 ? -v : v) * PWM_PER_VOLT;
    digitalWrite(MOTOR_DIR_PIN, v > 0 ? HIGH : LOW);
    analogWrite(MOTOR_PWM_PIN, duty > 255.0f ? 255 : (int)(duty + 0.5f));
}

/* The driver's pins, disabled at 0 V; the LED's. */
static void rig_pins(void)
{
    pinMode(MOTOR_ENABLE_PIN, OUTPUT);
    digitalWrite(MOTOR_ENABLE_PIN, LOW);
    pinMode(MOTOR_PWM_PIN, OUTPUT);
    pinMode(MOTOR_DIR_PIN, OUTPUT);
    pinMode(LED_PIN, OUTPUT);
    analogWrite(MOTOR_PWM_PIN, 0);
}

/* The encoders' interrupts and the sample tick (Timer1, CTC) on, then the driver enabled. */
static void rig_start(void)
{
    DDRC &= (uint8_t)~ENC_MASK;
    PORTC |= ENC_MASK;
    enc_last = 0;
    PCMSK1 = ENC_MASK;
    PCICR |= (1 << PCIE1);
    noInterrupts();
    TCCR1A = 0;
    TCCR1B = (uint8_t)((1 << WGM12) | __CS_BITS__); /* CTC, top OCR1A */
    OCR1A = TIMER1_TOP;
    TCNT1 = 0;
    TIMSK1 |= (1 << OCIE1A);
    interrupts();
    digitalWrite(MOTOR_ENABLE_PIN, HIGH);
}
"""

_TEMPLATE = r"""/* __NAME__.ino: rip-dash's controller '__CTRL__' on an Arduino Uno (ATmega328P, 16 MHz).
 * rip_controller.h states the controller: sample period, units, state order, sign convention.
 * Boot: the pendulum hanging at rest, the arm at theta = 0. The self-test runs first; the
 * built-in LED blinks fast if it fails (the motor is never enabled), stays on while running,
 * blinks slowly after a stop (fault or missed deadline). Reset to start again. */
#include "rip_controller.h"

__RIG__
static rip_controller_t ctl;

static void stop_forever(unsigned long blink_ms)
{
    analogWrite(MOTOR_PWM_PIN, 0);
    digitalWrite(MOTOR_ENABLE_PIN, LOW);
    for (;;) {
        digitalWrite(LED_PIN, !digitalRead(LED_PIN));
        delay(blink_ms);
    }
}

void setup()
{
    rig_pins();
    if (rip_selftest() != 0) stop_forever(100);
    rip_init(&ctl);
    rig_start();
    digitalWrite(LED_PIN, HIGH);
}

void loop()
{
    uint16_t now;
    int32_t th, al;
    float v;
    do {
        noInterrupts();
        now = ticks;
        interrupts();
    } while (now == ticks_done);
    if ((uint16_t)(now - ticks_done) > 1) stop_forever(500); /* a sample was missed */
    noInterrupts();
    th = theta_counts;
    al = alpha_counts;
    interrupts();
    v = rip_step(&ctl, th, al);
    if (rip_mode(&ctl) == RIP_MODE_FAULT) stop_forever(500);
    noInterrupts();
    now = ticks;
    interrupts();
    if (now != (uint16_t)(ticks_done + 1)) stop_forever(500); /* the step overran its period */
    motor(v);
    ticks_done = now;
}
"""


def sketch_name(directory: Path) -> str:
    """The sketch's name, the folder's (Arduino requires ``NAME/NAME.ino``)."""
    name = directory.resolve().name
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_]{0,62}", name):
        raise FirmwareError(f"an Arduino sketch folder needs a name of letters, digits and _, not {name!r}")
    return name


def timer1_prescale(ts: float) -> tuple[int, str]:
    """Timer1's smallest prescaler (8, 64 or 256) that counts the period ``ts`` [s] at 16 MHz,
    and its ``TCCR1B`` clock-select bits as C.

    Raises
    ------
    FirmwareError
        A period longer than Timer1 counts (1.04 s).
    """
    for prescale, bits in ((8, "(1 << CS11)"), (64, "(1 << CS11) | (1 << CS10)"), (256, "(1 << CS12)")):
        if 16e6 / prescale * ts <= 65536:
            return prescale, bits
    raise FirmwareError(f"the sample period {ts:g} s is too long for Timer1 (at most 1.04 s)")


def uno_rig_c(ts: float, supply_volts: float, ts_seconds: str, alpha_half: str) -> str:
    """The C both Uno sketches share (the plain one and the link's): the rig's pins (the block a
    user edits), the x4 encoder decoding on PCINT1, the Timer1 sample tick, ``motor()``,
    ``rig_pins()`` and ``rig_start()``.

    Parameters
    ----------
    ts : float
        Sample period [s] (Timer1's prescaler).
    supply_volts : float
        The driver's supply [V]: PWM 255 applies it.
    ts_seconds, alpha_half : str
        C expressions of the sketch's header: the period [s], and the pendulum's count hanging
        (half its counts per rev).
    """
    prescale, bits = timer1_prescale(ts)
    subs = {"__SUPPLY__": f"{float(supply_volts)!r}f", "__PRESCALE__": str(prescale), "__CS_BITS__": bits,
            "__TS_SECONDS__": ts_seconds, "__ALPHA_HALF__": alpha_half}  # fmt: skip
    text = _RIG
    for key, value in subs.items():
        text = text.replace(key, value)
    return text


def sketch_ino(spec: FirmwareSpec, name: str, supply_volts: float | None = None) -> str:
    """The ``.ino`` text for ``spec``; ``supply_volts`` (default ``spec.vmax``) scales the PWM."""
    supply = spec.vmax if supply_volts is None else float(supply_volts)
    prescale, _ = timer1_prescale(spec.ts)
    if 16e6 / prescale * spec.ts < 100:
        raise FirmwareError(f"the sample period {spec.ts:g} s is too short for an Uno")
    rig = uno_rig_c(spec.ts, supply, "RIP_TS", "RIP_ALPHA_COUNTS_PER_REV / 2")
    return _TEMPLATE.replace("__RIG__", rig).replace("__NAME__", name).replace("__CTRL__", spec.name)
