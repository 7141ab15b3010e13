"""The rig link's device firmware: code and RAM sizes, ATmega328P cycles per sample, host cost.

Run: ``PYTHONPATH=$PWD python benchmarks/bench_device.py`` from the checkout root (the toolchains
of ``scripts/test.sh``: gcc, gcc-arm-none-eabi, gcc-avr + avr-libc, simavr, arduino-core-avr).
Prints a Markdown table per part and the figures as JSON on the last line:

* sizes: the three device objects for a Cortex-M4F (``-O2``) and an ATmega328P (``-Os``), one
  ``rip_device_t`` on each, and the Uno link sketch linked with the Arduino core (its static RAM
  and what is left of 2048 bytes for the stack);
* ATmega328P cycles (simavr, 16 MHz, Timer1 overhead removed) of ``rip_device_step`` disarmed
  (telemetry only), balancing and swinging up (nc 4), against the generated controller's
  ``rip_step`` on the same plant measured in the same run (the baseline: the cost of the link
  and of the table-driven core is the ratio);
* a controller sent while swinging up on the Uno's 2 ms set: the cycles of a part's and of the
  commit's frame and of the sample that applies the set, against the swing-up sample (the
  baseline, same run);
* host: microseconds per sample of ``Device.step`` + ``Device.tx`` through ctypes, armed and
  balancing, against the generated controller's ``rip_step`` through ctypes (the baseline),
  in the same run, the median of 5 repeats of 20,000 samples: the emulator's share of a 1 ms
  period.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # tests/firmware_harness.py
from firmware_harness import HostController, avr_selftest_run, build_host

from rip_dash.design import design_all
from rip_dash.design.spec import DesignSpec
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.arduino_link import link_sketch_files
from rip_dash.firmware.build import compile_arduino_sketch
from rip_dash.firmware.device import Device, DeviceConfig
from rip_dash.firmware.device_board import avr_device_run, device_cross
from rip_dash.firmware.emit_c import c_files
from rip_dash.link.controller_set import encode_set, set_parts
from rip_dash.link.protocol import Frame, Msg, encode_frame, pack_body
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec

HANGING = (0.0, math.pi, 0.0, 0.0)


def _frames(spec) -> list[bytes]:
    seq = iter(range(1, 1000))

    def f(msg: Msg, tail: bytes = b"", **kw: int) -> bytes:
        return encode_frame(Frame(msg, next(seq), 0, pack_body(msg, tail, **kw)))

    total, crc, parts = set_parts(encode_set(spec))
    out = [f(Msg.HELLO), f(Msg.CTRL_BEGIN, total=total, crc=crc)]
    out += [f(Msg.CTRL_PART, p, offset=o) for o, p in parts] + [f(Msg.CTRL_COMMIT)]
    return out + [b""] * 16 + [f(Msg.ARM, what=0)]


def _avr_cycles(balance, swing, tmp: Path) -> dict:
    cfg = {"ts_us": 1000, "counts_theta": 4096, "counts_alpha": 4096, "vmax": 10.0, "theta_limit": 60.0,
           "watchdog_ms": 60000, "ol_capacity": 32, "max_nc": 4, "fw_major": 1, "fw_minor": 0}  # fmt: skip
    out = {}
    for label, spec, al0 in (("balance", balance, 10), ("swing", swing, 2048)):
        rx = _frames(spec)
        script = [(c, 0, al0) for c in rx] + [(b"", k // 5, al0 + (k % 7) - 3) for k in range(40)]
        run = avr_device_run(script, cfg, tmp / label)
        armed = run.cycles[len(rx) :]
        out[label] = max(armed)
        out["disarmed"] = max(run.cycles[len(rx) - 16 : len(rx) - 1])
    for label, spec in (("generated_balance", balance), ("generated_swing", swing)):
        src = tmp / f"gen_{label}"
        src.mkdir(parents=True, exist_ok=True)
        for name, text in c_files(spec, f32=True).items():
            (src / name).write_text(text, encoding="utf-8")
        cyc = avr_selftest_run(src, tmp / f"gen_{label}_run").cycles
        out[label] = int(cyc[:20].max()) if label.endswith("balance") else int(cyc[20:34].max())
    return out


def _avr_commit(uno, tmp: Path) -> dict:
    """A controller sent while swinging up (the Uno's 2 ms set, parts of 64 and of 200 bytes):
    the most cycles a received byte took for a part (it completes the frame) and for the commit,
    and the sample that applies the set, against the swing-up samples around it (the baseline,
    same run)."""
    cfg = {"ts_us": 2000, "counts_theta": 4096, "counts_alpha": 4096, "vmax": float(uno.vmax),
           "theta_limit": 60.0, "watchdog_ms": 60000, "ol_capacity": 32, "max_nc": 4, "fw_major": 1,
           "fw_minor": 0}  # fmt: skip
    out = {}
    for size in (64, 200):
        seqs = iter(range(1, 1000))

        def f(msg: Msg, tail: bytes = b"", seq=seqs, **kw: int) -> bytes:
            return encode_frame(Frame(msg, next(seq), 0, pack_body(msg, tail, **kw)))

        data = encode_set(uno)
        _, crc, _ = set_parts(data)
        load = [f(Msg.CTRL_BEGIN, total=len(data), crc=crc)]
        load += [f(Msg.CTRL_PART, data[o : o + size], offset=o) for o in range(0, len(data), size)]
        script = [(b"", 0, 2048)] * 16 + [(f(Msg.ARM, what=0), 0, 2048)] + [(b"", 0, 2048)] * 8
        start = len(script)
        script += [(c, 0, 2048) for c in load] + [(f(Msg.CTRL_COMMIT), 0, 2048)] + [(b"", 0, 2048)] * 8
        boot = [(f(Msg.HELLO), 0, 2048)] + [(c, 0, 2048) for c in load] + [(f(Msg.CTRL_COMMIT), 0, 2048)]
        run = avr_device_run(boot + script, cfg, tmp / f"commit{size}")
        rx, steps = run.rx_cycles[len(boot) :], run.cycles[len(boot) :]
        commit = start + len(load)
        out[f"part{size}_rx"] = max(rx[start + 1 : commit])
        out[f"commit{size}_rx"] = rx[commit]
        out[f"apply{size}_step"] = steps[commit]
        out[f"swing{size}_step"] = int(statistics.median(steps[start:commit] + steps[commit + 1 :]))
    return out


def _host_cost(balance, tmp: Path) -> dict:
    src = tmp / "gen_host"
    src.mkdir(parents=True, exist_ok=True)
    for name, text in c_files(balance, f32=True).items():
        (src / name).write_text(text, encoding="utf-8")
    gen = HostController(build_host(src, tmp / "libgen.so"), True)
    n, dev_t, gen_t = 20000, [], []
    for _ in range(5):
        dev = Device(DeviceConfig(1000, 4096, 4096, 10.0, 60.0, watchdog_ms=65535))
        for k, chunk in enumerate(_frames(balance)):
            dev.rx(chunk, 1000 * k)
            dev.step(0, 10, 1000 * (k + 1))
        dev.tx()
        t0 = time.perf_counter()
        for k in range(n):
            dev.step(k % 5, 10 - k % 3, 1000 * k)
            dev.tx()
        dev_t.append((time.perf_counter() - t0) / n)
        gen.init()
        t0 = time.perf_counter()
        for k in range(n):
            gen.step(k % 5, 10 - k % 3)
        gen_t.append((time.perf_counter() - t0) / n)
    d, g = statistics.median(dev_t), statistics.median(gen_t)
    return {"device_us": d * 1e6, "generated_us": g * 1e6, "ratio": d / g, "share_of_1ms": d / 1e-3}


def main() -> None:
    designs = design_all(load_preset("paper"))
    d2 = design_all(load_preset("paper"), DesignSpec(ts_fb=0.002))
    balance = firmware_spec(designs, SimSpec(controller="lqr", quantize=True, x0=(0, 0.08, 0, 0)), "lqr",
                            theta_limit_deg=3600.0)  # fmt: skip
    swing = firmware_spec(designs, SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING), "lqr",
                          theta_limit_deg=3600.0)  # fmt: skip
    uno = firmware_spec(d2, SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING), "lqr",
                        theta_limit_deg=3600.0)  # fmt: skip
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        sizes = {t: device_cross(t, tmp / t) for t in ("cm4f", "avr")}
        sk = tmp / "rip_link_uno"
        sk.mkdir()
        for name, text in link_sketch_files(uno, "rip_link_uno").items():
            (sk / name).write_text(text, encoding="utf-8")
        sizes["uno_sketch"] = compile_arduino_sketch(sk, tmp / "uno_build")
        cycles = _avr_cycles(balance, swing, tmp)
        commit = _avr_commit(uno, tmp)
        host = _host_cost(balance, tmp)
    print("| target | code [B] | rip_device_t [B] |\n|---|---:|---:|")
    for t in ("cm4f", "avr"):
        print(f"| {t} | {sizes[t]['text']} | {sizes[t]['ram']} |")
    u = sizes["uno_sketch"]
    print(f"\nUno link sketch: flash {u['text'] + u['data']} B of 32256, static RAM {u['data'] + u['bss']} B "
          f"of 2048 ({2048 - u['data'] - u['bss']} B left for the stack)")  # fmt: skip
    print("\n| ATmega328P, 16 MHz | cycles | us | generated rip_step (baseline) | ratio |")
    print("|---|---:|---:|---:|---:|")
    print(f"| disarmed (telemetry) | {cycles['disarmed']} | {cycles['disarmed'] / 16:.0f} | | |")
    for label in ("balance", "swing"):
        c, g = cycles[label], cycles[f"generated_{label}"]
        print(f"| {label} (nc 4) | {c} | {c / 16:.0f} | {g} | {c / g:.2f} |")
    print("\n| a controller sent while swinging up (2 ms, nc 4) | part [cycles] | CTRL_COMMIT [cycles] | "
          "applying sample [cycles] | swing-up sample (baseline) | applying / baseline |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    for size in (64, 200):
        keys = ("part{}_rx", "commit{}_rx", "apply{}_step", "swing{}_step")
        part, com, app, base = (commit[k.format(size)] for k in keys)
        print(f"| parts of {size} B | {part} | {com} | {app} | {base} | {app / base:.2f} |")
    print(f"\nhost: Device.step + tx {host['device_us']:.2f} us/sample, generated rip_step through ctypes "
          f"{host['generated_us']:.2f} us (ratio {host['ratio']:.2f}); "
          f"{100 * host['share_of_1ms']:.2f} % of 1 ms")  # fmt: skip
    print(json.dumps({"sizes": sizes, "avr_cycles": cycles, "commit_while_swinging": commit, "host": host}))


if __name__ == "__main__":
    main()
