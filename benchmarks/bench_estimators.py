"""The estimators of ``rip_dash.design.estimators``: what a design costs, and what each buys.

Run: ``python benchmarks/bench_estimators.py [--repeat N]`` from the checkout root.

1. **Cost.** The median time of :func:`rip_dash.design.compensator.compensator` for the LQR
   with each estimator, and of ``control.dlqe`` for the same Kalman filter, against
   :func:`rip_dash.design.design_all` (uncached) measured in the same run, interleaved round
   by round: the dashboard will redesign the estimator on a slider event, so it must stay a
   fraction of the design.
2. **What it buys, on the linear plant.** The LQR's compensator with each estimator closes
   the ZOH model (with its delay line) through quantised angles, with saturation, for 20 s
   from alpha = 2 deg: the steady-state alpha jitter (std over the last 15 s) and the voltage
   RMS. A linear study, not the nonlinear kernel (which does not run the estimators yet): the
   defaults of :class:`~rip_dash.design.EstimatorSpec` were chosen from it.

Prints Markdown tables, and the figures as JSON on the last line.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import math
import statistics
import time

import control as ct
import numpy as np

from rip_dash.design import DesignSpec, EstimatorSpec, c2d_delay, c2d_zoh, design_all
from rip_dash.design.compensator import Compensator, compensator
from rip_dash.design.estimators import C_ANGLES
from rip_dash.plant.params import load_preset

CASES = {
    # name: preset, ts_fb [s], delay samples, counts
    "qube-servo-2, 5 ms, 1 sample delay, 2048 counts": ("qube-servo-2", 0.005, 1, 2048),
    "paper, 1 ms, 4096 counts": ("paper", 0.001, 0, 4096),
}
SPECS = [
    EstimatorSpec("derivative"),
    EstimatorSpec("observer", observer_speed=2.0),
    EstimatorSpec("observer", observer_speed=4.0),
    EstimatorSpec("kalman", process_noise=1e-3),
    EstimatorSpec("kalman", process_noise=1e-2),
    EstimatorSpec("kalman", process_noise=1e-1),
]


def _label(spec: EstimatorSpec) -> str:
    if spec.name == "derivative":
        return f"derivative {spec.filter_hz:g} Hz"
    if spec.name == "observer":
        return f"observer x{spec.observer_speed:g}"
    return f"kalman Q = {spec.process_noise:g} V^2"


def cost(repeat: int) -> dict[str, float]:
    params = load_preset("qube-servo-2")
    spec = DesignSpec(ts_fb=0.005, delay_samples=1)
    d = design_all(params, spec)
    Phi, Gamma = c2d_zoh(d.A, d.B, 0.005)
    r = (2 * math.pi / 2048) ** 2 / 12
    jobs = {
        "design_all (uncached)": lambda: design_all(params, spec, cache=False),
        **{
            f"compensator(lqr, {_label(s)})": (
                lambda s=s: compensator(d, "lqr", s, discrete=True, counts=2048)
            )
            for s in SPECS[::2]
        },
        "control.dlqe (the same Kalman filter)": lambda: ct.dlqe(Phi, Gamma, C_ANGLES, 0.01, r * np.eye(2)),
    }
    times: dict[str, list[float]] = {k: [] for k in jobs}
    for _ in range(repeat):
        for name, job in jobs.items():  # interleaved: load hits every job alike
            t = time.perf_counter()
            job()
            times[name].append(time.perf_counter() - t)
    return {k: statistics.median(v) * 1e3 for k, v in times.items()}


def jitter(
    c: Compensator, preset: str, delay: int, counts: int, seconds: float = 20.0
) -> tuple[float, float]:
    """(alpha std [deg], V RMS [V]) of the linear loop closed by ``c`` through quantised angles."""
    params = load_preset(preset)
    d = design_all(params, DesignSpec(ts_fb=c.ts, delay_samples=delay))
    Ad, Bd = c2d_delay(d.A, d.B, c.ts, delay)
    q = 2 * math.pi / counts
    x = np.zeros(Ad.shape[0])
    x[1] = math.radians(2.0)
    xc = c.initial_state(q * np.floor(x[:2] / q + 0.5))
    n = int(round(seconds / c.ts))
    alpha, volts = np.empty(n), np.empty(n)
    for k in range(n):
        y = q * np.floor(x[:2] / q + 0.5)
        v = min(max(c.output(xc, y), -params.Vmax), params.Vmax)
        xc, _ = c.step(xc, y, applied=v)
        x = Ad @ x + Bd[:, 0] * v
        alpha[k], volts[k] = x[1], v
    tail = slice(n // 4, n)
    return float(np.degrees(np.std(alpha[tail]))), float(np.sqrt(np.mean(volts[tail] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    args = ap.parse_args()
    out: dict[str, object] = {}
    ms = cost(args.repeat)
    base = ms["design_all (uncached)"]
    print("| job (qube-servo-2, 5 ms, 1 sample delay) | median [ms] | / design_all |\n|---|---:|---:|")
    for k, v in ms.items():
        print(f"| {k} | {v:.3f} | {v / base:.2f} |")
    out["cost_ms"] = ms
    for case, (preset, ts, delay, counts) in CASES.items():
        d = design_all(load_preset(preset), DesignSpec(ts_fb=ts, delay_samples=delay))
        print(
            f"\n{case}, LQR, linear plant, 20 s\n\n"
            "| estimator | alpha std [deg] | V RMS [V] |\n|---|---:|---:|"
        )
        rows = {}
        for s in SPECS:
            c = compensator(d, "lqr", s, discrete=delay > 0, counts=counts)
            a, v = jitter(c, preset, delay, counts)
            rows[_label(s)] = (a, v)
            print(f"| {_label(s)} | {a:.4f} | {v:.3f} |")
        out[case] = rows
    print(json.dumps(out))


if __name__ == "__main__":
    main()
