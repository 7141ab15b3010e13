#!/usr/bin/env bash
# The whole test set-up and run on a fresh Debian machine, in one command:
#   bash scripts/test.sh [pytest arguments]
# 1. Debian's chromium (the browser tests drive it through Playwright, which never downloads
#    a browser of its own), gcc (the export tests compile the C header) and the firmware
#    toolchains (gcc-arm-none-eabi, gcc-avr, avr-libc, simavr, arduino-core-avr), when missing;
# 2. the package with its test extra;
# 3. ruff lint and format checks;
# 4. the whole suite: unit, slow and real-browser tests (none is skipped).
# .ci/run calls exactly this script.
set -euo pipefail
cd "$(dirname "$0")/.."
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore DEBIAN_FRONTEND=noninteractive

missing=()
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
command -v gcc >/dev/null 2>&1 || missing+=(gcc)
command -v nginx >/dev/null 2>&1 || missing+=(nginx)  # tests/test_nginx.py: rip-dash behind nginx
# tests/test_firmware.py: the exported controller on a Cortex-M4F, an ATmega328P in simavr, an Uno
command -v arm-none-eabi-gcc >/dev/null 2>&1 || missing+=(gcc-arm-none-eabi)
command -v avr-gcc >/dev/null 2>&1 || missing+=(gcc-avr)
[ -f /usr/lib/avr/include/avr/io.h ] || missing+=(avr-libc)
command -v simavr >/dev/null 2>&1 || missing+=(simavr)
[ -d /usr/share/arduino/hardware/arduino/avr/cores/arduino ] || missing+=(arduino-core-avr)
# tests/test_device.py: the Uno link sketch on a simulated ATmega328P with its UART on a pty
[ -f /usr/include/simavr/parts/uart_pty.h ] || missing+=(libsimavr-dev)
if [ ${#missing[@]} -gt 0 ]; then
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    echo "installing ${missing[*]} from Debian's packages"
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi
chromium --version 2>/dev/null
gcc --version | head -1

python -m pip install -q ".[test]"
python -m ruff check .
python -m ruff format --check .
python -m pytest "$@"
