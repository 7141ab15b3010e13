"""Speed of ``rip-dash identify``: a 4-parameter fit of a 15 s recording at 1 kHz.

Run: ``python benchmarks/bench_identify.py [--repeat N]``. The issue's target is at most
20 s on the project's 2-core machine. The machine is shared, so every figure is also
given as a ratio to one ``simulate()`` call (15 s at 1 kHz, swing-up plus LQR, ``paper``
model) timed in the same run, which is what to compare across machines and loads.

Workloads (each a fit of ``Jeq, eta, Beq, Bp`` from the base preset, the initial state fitted too):

``open loop, hanging``
    ``rotpen-srv02`` with a secret parameter set (Jeq x 0.85, eta x 0.93, Beq x 0.6,
    Bp x 1.4) driven by a 3 V chirp from 0.2 to 4 Hz, the pendulum hanging; angles with
    5e-4 rad of noise, quantised to 2 pi/4096. One replay of the whole recording.
``closed loop, swing-up + balance``
    A ``simulate()`` run of the same secret plant, swing-up from hanging and LQR balance,
    its applied voltage and angles (quantised the same way) as the recording. The
    balanced pendulum is unstable open loop, so the fit restarts its replay every
    3/lambda = 0.41 s (multiple shooting, ``rip_dash.identify.default_horizon``).

Run from the repository root with the worktree on the path:
``PYTHONPATH=. python benchmarks/bench_identify.py``. Prints a Markdown table of medians (wall
time, and this process's CPU time, which a shared machine inflates less) and the same
figures as JSON on the last line. The first fit of a fresh install also compiles the
replay (numba, cached afterwards); "compile or cache load" is that first call here.
"""

from __future__ import annotations

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np

from rip_dash.design import design_all
from rip_dash.identify import identify, replay
from rip_dash.plant.params import load_preset
from rip_dash.recording import Recording
from rip_dash.sim.simulate import SimSpec, simulate

DURATION, DT = 15.0, 1e-3
NAMES = "Jeq,eta,Beq,Bp"


def _quantise(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    q = 2 * math.pi / 4096
    return q * np.round((a + rng.normal(0.0, 5e-4, a.size)) / q)


def _secret() -> tuple:
    base = load_preset("rotpen-srv02")
    return base, base.replace(Jeq=0.85 * base.Jeq, eta=0.93 * base.eta, Beq=0.6 * base.Beq, Bp=1.4 * base.Bp)


def open_loop_recording() -> Recording:
    _, secret = _secret()
    t = np.arange(int(round(DURATION / DT)) + 1) * DT
    u = 3.0 * np.sin(2 * np.pi * (0.2 * t + (4.0 - 0.2) / (2 * DURATION) * t**2))
    X = replay(secret, Recording(t=t, theta=0 * t, alpha=0 * t, u=u), x0=(0.0, math.pi, 0.0, 0.0))
    rng = np.random.default_rng(7)
    return Recording(t=t, theta=_quantise(X[:, 0], rng), alpha=_quantise(X[:, 1], rng), u=u, name="open loop")


def closed_loop_recording() -> Recording:
    _, secret = _secret()
    res = simulate(design_all(secret), SimSpec(swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=DURATION))
    rng = np.random.default_rng(7)
    return Recording(
        t=res.t,
        theta=_quantise(res.x[:, 0], rng),
        alpha=_quantise(res.x[:, 1], rng),
        u=res.u,
        name="closed loop",
    )


def _median_time(fn, repeat: int) -> tuple[float, float, object]:
    """Median wall and CPU (this process) seconds of ``fn()``, and its last result."""
    times, cpu, out = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(times), statistics.median(cpu), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats of each workload (median)")
    args = ap.parse_args()
    base, secret = _secret()
    t0 = time.perf_counter()
    first = identify(open_loop_recording(), "Jeq", base, max_iterations=2)  # compile or load the replay
    compile_s = time.perf_counter() - t0
    assert first.samples == int(round(DURATION / DT)) + 1

    d = design_all(load_preset("paper"))
    spec = SimSpec(swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=DURATION)
    simulate(d, spec)  # warm
    sim_s, _, _ = _median_time(lambda: simulate(d, spec), max(5, args.repeat))

    rows = []
    for rec in (open_loop_recording(), closed_loop_recording()):
        fit_s, fit_cpu, res = _median_time(lambda rec=rec: identify(rec, NAMES, base), args.repeat)
        err = {k: v / getattr(secret, k) - 1 for k, v in res.fitted.items()}
        rows.append(
            {
                "workload": rec.name,
                "samples": res.samples,
                "segments": res.segments,
                "iterations": res.iterations,
                "model_runs": res.evaluations,
                "fit_s": fit_s,
                "fit_cpu_s": fit_cpu,
                "ratio_to_simulate": fit_s / sim_s,
                "worst_error_pct": 100 * max(abs(e) for e in err.values()),
            }
        )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"# identify: fit of {NAMES} to a {DURATION:g} s recording at {1 / DT:g} Hz")
    print(
        f"command: PYTHONPATH=. python benchmarks/bench_identify.py --repeat {args.repeat}; load {load:.2f}"
    )
    print(
        f"one simulate() (15 s, swing-up + LQR): {1e3 * sim_s:.2f} ms; "
        f"compile or cache load: {compile_s:.2f} s\n"
    )
    print(
        "| workload | segments | iterations | model runs | fit [s] | CPU [s] | fit / simulate() |"
        " worst error |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['workload']} | {r['segments']} | {r['iterations']} | {r['model_runs']} |"
            f" {r['fit_s']:.2f} | {r['fit_cpu_s']:.2f} | {r['ratio_to_simulate']:.0f} |"
            f" {r['worst_error_pct']:.3f} % |"
        )
    print(json.dumps({"simulate_s": sim_s, "compile_s": compile_s, "load": load, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
