"""The firmware's toolchains: the cross builds (Cortex-M4F, ATmega328P) with their code sizes and
an Uno sketch linked against the Arduino core (:mod:`rip_dash.firmware.device_board` builds the
boards with them). The test harness of the generated controller (its host build through ctypes,
its self-test in simavr) is ``tests/firmware_harness.py``.

The toolchains are Debian's ``gcc``, ``gcc-arm-none-eabi``, ``gcc-avr`` + ``avr-libc``,
``simavr`` and ``arduino-core-avr`` (``scripts/test.sh`` installs them); each helper raises
:class:`BuildError` with the compiler's message when a build fails.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from rip_dash.firmware.spec import FirmwareError

__all__ = [
    "ARDUINO_AVR",
    "AVR_FLAGS",
    "CM4F_FLAGS",
    "HOST_FLAGS",
    "WARN_FLAGS",
    "BuildError",
    "code_size",
    "compile_arduino_sketch",
    "cross_compile",
    "run_tool",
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


def run_tool(cmd: list[str], cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run a tool; its output, or BuildError with the first lines of its message."""
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if out.returncode != 0:
        msg = (out.stderr or out.stdout).strip().splitlines()
        raise BuildError(f"{Path(cmd[0]).name} failed: {' | '.join(msg[:6])}")
    return out


def cross_compile(src: Path, out: Path, target: str) -> Path:
    """Compile the controller to an object file: ``target`` 'cm4f' (arm-none-eabi) or 'avr'."""
    if target == "cm4f":
        cc, flags = tool("arm-none-eabi-gcc"), CM4F_FLAGS
    elif target == "avr":
        cc, flags = tool("avr-gcc"), AVR_FLAGS
    else:
        raise BuildError(f"unknown target {target!r}: cm4f or avr")
    run_tool([cc, *WARN_FLAGS, *flags, "-c", "-o", str(out), str(src / "rip_controller.c")])
    return out


def code_size(obj: Path, target: str) -> dict[str, int]:
    """``text``, ``data``, ``bss`` [bytes] by arm-none-eabi-size / avr-size (Berkeley format)."""
    size = tool("arm-none-eabi-size" if target == "cm4f" else "avr-size")
    line = run_tool([size, str(obj)]).stdout.strip().splitlines()[-1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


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
        run_tool([cc, *common, *extra, "-c", "-o", str(obj), str(src)])
        objs.append(obj)
    main_cpp = work / "sketch_main.cpp"
    ino = next(sketch.glob("*.ino"))
    main_cpp.write_text(f'#include <Arduino.h>\n#line 1 "{ino.name}"\n' + ino.read_text(encoding="utf-8"))
    warn = ["-Wall", "-Wextra", "-Werror"]
    run_tool([tool("avr-g++"), *common, *warn, "-std=gnu++11", "-fno-exceptions", "-c", "-o",
          str(work / "sketch.o"), str(main_cpp)])  # fmt: skip
    c_objs = []
    for csrc in sorted(sketch.glob("*.c")):  # rip_controller.c, or the link firmware's sources
        c_objs.append(work / f"sketch_{csrc.stem}.o")
        run_tool([tool("avr-gcc"), *common, *WARN_FLAGS, "-c", "-o", str(c_objs[-1]), str(csrc)])
    run_tool(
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
    run_tool([tool("avr-gcc"), *AVR_FLAGS, "-Wl,--gc-sections", "-o", str(elf), str(work / "sketch.o"),
          *map(str, c_objs), str(work / "main.o"), *map(str, objs), "-lm"])  # fmt: skip
    return code_size(elf, "avr")
