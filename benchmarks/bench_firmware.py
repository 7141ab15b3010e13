"""The exported firmware's code size, its AVR cycles per step and its agreement in the loop.

Run: ``python benchmarks/bench_firmware.py`` from the checkout root (needs the toolchains
``scripts/test.sh`` installs: gcc, gcc-arm-none-eabi, gcc-avr + avr-libc, simavr,
arduino-core-avr). Prints Markdown tables and the same figures as JSON on the last line:

* code size (``text``/``data``/``bss`` bytes, arm-none-eabi-size / avr-size of the object file)
  of the LQR swing-up controller (on the filtered derivative, the observer, the Kalman filter)
  and of the PID, float32 and float64, for a Cortex-M4F
  (``-O2``) and an ATmega328P (``-Os``), and the whole Uno sketch linked with the core;
* the ATmega328P's cycles per ``rip_step`` in simavr at 16 MHz on the self-test sequence
  (Timer1 at clk/1, its read overhead removed), against the 80,000 cycles of a 5 ms step;
* software in the loop: the largest |theta|, |alpha| difference [rad] between the C controller
  (float64) on rip_dash's plant and ``rip-dash simulate`` of the same law, over the first
  1, 2, 5 and 10 s, and float32 against float64.

Cycles are counted by the simulated timer, so they do not depend on the machine's load.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # tests/firmware_harness.py
from firmware_harness import HostController, avr_selftest_run, build_host

from rip_dash.design import EstimatorSpec, design_all
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.arduino import sketch_ino
from rip_dash.firmware.build import code_size, compile_arduino_sketch, cross_compile
from rip_dash.firmware.emit_c import c_files
from rip_dash.firmware.sil import run_sil
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec, simulate

HANGING = (0.0, math.pi, 0.0, 0.0)
FIVE_DEG = (0.0, math.radians(5.0), 0.0, 0.0)


def _write(spec, out: Path, f32: bool) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in c_files(spec, f32=f32).items():
        (out / name).write_text(text, encoding="utf-8")
    return out


def _sizes(specs: dict, tmp: Path) -> list[dict]:
    rows = []
    for label, spec in specs.items():
        for f32 in (True, False):
            src = _write(spec, tmp / f"{label}{int(f32)}", f32)
            for target in ("cm4f", "avr"):
                size = code_size(cross_compile(src, src / f"{target}.o", target), target)
                rows.append(
                    {"controller": label, "real": "float32" if f32 else "float64", "target": target, **size}
                )
    return rows


def _sil(designs, sim: SimSpec, tmp: Path, f32: bool = False):
    spec = firmware_spec(designs, sim, sim.controller, theta_limit_deg=3600.0)
    host = HostController(build_host(_write(spec, tmp, f32), tmp / "lib.so"), f32)
    return run_sil(host.step, lambda: host.mode, designs, sim, spec.ts)


def _agreement(tmp: Path) -> list[dict]:
    paper = design_all(load_preset("paper"))
    pid = design_all(load_preset("paper-pid"))
    cases = [
        (
            "LQR swing-up",
            paper,
            SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=10.0),
        ),
        (
            "FSF swing-up",
            paper,
            SimSpec(controller="fsf", quantize=True, swingup=True, x0=HANGING, duration=10.0),
        ),
        ("LQR from 5 deg", paper, SimSpec(controller="lqr", quantize=True, x0=FIVE_DEG, duration=10.0)),
        ("PID from 5 deg", pid, SimSpec(controller="pid", quantize=True, x0=FIVE_DEG, duration=10.0)),
    ]
    rows = []
    for i, (label, designs, sim) in enumerate(cases):
        sil = _sil(designs, sim, tmp / f"sil{i}")
        run = simulate(designs, sim)
        err = np.abs(sil.x[:, :2] - run.x[:, :2]).max(axis=1)
        row = {"case": label, **{f"{t} s": float(err[: int(t / sim.dt) + 1].max()) for t in (1, 2, 5, 10)}}
        row["modes equal"] = bool(np.array_equal(sil.mode, run.mode))
        if "5 deg" in label:
            s32 = _sil(designs, sim, tmp / f"sil{i}f", f32=True)
            row["float32 vs float64, 10 s"] = float(np.abs(s32.x[:, :2] - sil.x[:, :2]).max())
        rows.append(row)
    return rows


def main() -> None:
    paper = design_all(load_preset("paper"))
    pid = design_all(load_preset("paper-pid"))
    lqr = firmware_spec(paper, SimSpec(quantize=True, swingup=True, x0=HANGING), "lqr", theta_limit_deg=150)
    pspec = firmware_spec(pid, SimSpec(controller="pid", quantize=True), "pid")
    specs = {"lqr swing-up": lqr, "pid": pspec}
    for est in ("observer", "kalman"):  # the model-based estimators: four dense states
        specs[f"lqr swing-up {est}"] = firmware_spec(
            paper, SimSpec(quantize=True, swingup=True, x0=HANGING), "lqr",
            estimator=EstimatorSpec(est), theta_limit_deg=150,
        )  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sizes = _sizes({k.replace(" ", "_"): v for k, v in specs.items()}, tmp)
        avr = {}
        for i, (label, spec) in enumerate(specs.items()):
            run = avr_selftest_run(_write(spec, tmp / f"avr{i}", True), tmp / f"avr{i}" / "b")
            active = run.cycles[run.modes != 3]  # FAULT returns at once
            avr[label] = {
                "median": int(np.median(active)),
                "max": int(active.max()),
                "selftest": run.selftest,
            }
        sketch = _write(lqr, tmp / "rip_uno", True)
        (sketch / "rip_uno.ino").write_text(sketch_ino(lqr, "rip_uno"), encoding="utf-8")
        uno = compile_arduino_sketch(sketch, tmp / "uno")
        agree = _agreement(tmp)
    print("| controller | real | target | text | data | bss |\n|---|---|---|---|---|---|")
    for r in sizes:
        print(f"| {r['controller']} | {r['real']} | {r['target']} | {r['text']} | {r['data']} | {r['bss']} |")
    print(f"\nUno sketch (LQR swing-up, linked with arduino-core-avr): {uno}")
    print("\n| ATmega328P 16 MHz, float32 | cycles/step median | max | of a 5 ms step | self-test |")
    print("|---|---|---|---|---|")
    for label, a in avr.items():
        share = 100.0 * a["max"] / 80000
        print(
            f"| {label} | {a['median']} | {a['max']} | {share:.1f} % | "
            f"{'pass' if a['selftest'] == 0 else 'FAIL'} |"
        )
    print(
        "\n| software in the loop vs simulate [rad] | 1 s | 2 s | 5 s | 10 s | modes equal | float32 vs 64 |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in agree:
        f32 = r.get("float32 vs float64, 10 s")
        print(
            f"| {r['case']} | {r['1 s']:.1e} | {r['2 s']:.1e} | {r['5 s']:.1e} | {r['10 s']:.1e} | "
            f"{r['modes equal']} | {'' if f32 is None else f'{f32:.1e}'} |"
        )
    print(json.dumps({"sizes": sizes, "uno": uno, "avr_cycles": avr, "sil": agree}))


if __name__ == "__main__":
    main()
