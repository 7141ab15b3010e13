"""The device firmware on the boards: cross builds with their sizes, an ATmega328P run in simavr,
and the Arduino Uno sketch of the link.

The sources are :data:`rip_dash.firmware.device.C_SOURCES`, unchanged; the headers pick the
small-RAM sizes on AVR (``RIP_MAX_NC`` 4, ``RIP_OL_MAX`` 32, ``RIP_TXQ`` 160).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from rip_dash.firmware.build import AVR_FLAGS, CM4F_FLAGS, WARN_FLAGS, BuildError, code_size, tool
from rip_dash.firmware.device import C_DIR, C_SOURCES

__all__ = ["device_cross"]


def device_cross(target: str, work: Path) -> dict[str, int]:
    """Cross-compile the device sources for a board; their sizes [bytes].

    Parameters
    ----------
    target : {'cm4f', 'avr'}
        Cortex-M4F (arm-none-eabi-gcc, hard float) or ATmega328P (avr-gcc ``-Os``; the headers'
        small-RAM sizes: ``RIP_MAX_NC`` 4, ``RIP_OL_MAX`` 32, ``RIP_TXQ`` 160), with ``-std=c99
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
