"""What the estimators buy on a rig's loop, on the nonlinear simulation (issue 16, "Show what it buys").

Run: ``python benchmarks/estimators_on_the_rig.py [--samples N] [--duration S]`` from the
checkout root.

The ``qube-servo-2`` preset as its rig runs: 2048-count encoders (``quantize``), the
controller at ``ts_fb = 5 ms`` with one sample (5 ms) of delay, the discrete LQR augmented
for that delay (``--discrete``). Each estimator (and ``true``, the exact state, for scale)
closes the nonlinear loop in the compiled kernel:

* **alpha jitter**: the standard deviation of alpha over the last half of a balance run
  from alpha = 5 deg [deg];
* **V RMS**: the voltage's RMS over the same half [V];
* **robust**: the success rate of :mod:`rip_dash.sweeps.robustness` (every varied plant
  parameter within +-20 % of nominal but the efficiency ``eta``, 1 on this direct drive; the
  gains and the estimator designed on the nominal plant; the sweeps' success: |alpha| < 1 deg
  and |alpha_dot| < 10 deg/s at the end of 5 s);
* **swing-up**: the time of the first catch of a swing-up from hanging at rest, and whether
  it still balances at the end of 10 s, with the filtered derivative at 10 Hz (the default)
  and 25 Hz (the derivative's own, and the one the observer and the Kalman filter swing up on).

Prints a Markdown table, and the figures as JSON on the last line.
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

import numpy as np

from rip_dash.design import default_design, design_all
from rip_dash.plant.params import preset_info
from rip_dash.sim.simulate import SimSpec, simulate
from rip_dash.sweeps.robustness import robustness, variable_parameters

ESTIMATORS = ("true", "derivative", "observer", "kalman")
TS, DELAY_SAMPLES = 0.005, 1
SWING_FILTER_HZ = (10.0, 25.0)  # the swing-up's filtered derivative (simulate.SWING_ON_FILTER)


def scenario(estimator: str, duration: float) -> tuple[object, SimSpec]:
    """The designs and the balance scenario of the rig's loop with ``estimator``."""
    info = preset_info("qube-servo-2")
    design = default_design(info.params).replace(ts_fb=TS, delay_samples=DELAY_SAMPLES)
    designs = design_all(info.params, design)
    spec = SimSpec(
        controller="lqr",
        duration=duration,
        quantize=True,
        counts=info.encoder_counts,
        delay=TS * DELAY_SAMPLES,
        discrete=True,
        estimator=estimator,
    )
    return designs, spec


def row(estimator: str, duration: float, samples: int) -> dict[str, object]:
    designs, spec = scenario(estimator, duration)
    run = simulate(designs, spec)
    half = run.t >= duration / 2
    alpha = np.degrees(run.x[half, 1])
    out: dict[str, object] = {
        "estimator": estimator,
        "balanced": run.balanced,
        "alpha_jitter_deg": float(np.std(alpha)),
        "v_rms": float(np.sqrt(np.mean(run.u[half] ** 2))),
    }
    vary = tuple(p for p in variable_parameters(designs.params) if p != "eta")  # eta = 1 cannot grow
    summary = robustness(
        designs, spec.replace(duration=5.0), ("lqr",), samples=samples, tolerance=20.0, vary=vary
    )
    out["robust_success"] = float(summary["lqr"]["success_rate"])
    for hz in SWING_FILTER_HZ:
        swing = simulate(
            designs, spec.replace(swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=10.0, filter_hz=hz)
        )
        out[f"swing_catch_s_{hz:g}hz"] = swing.catch_times[0] if swing.catch_times else None
        out[f"swing_balanced_{hz:g}hz"] = swing.balanced
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=500, help="Monte Carlo samples of the robustness sweep")
    ap.add_argument("--duration", type=float, default=20.0, help="length of the balance run [s]")
    args = ap.parse_args()
    rows = [row(name, args.duration, args.samples) for name in ESTIMATORS]
    print(
        f"qube-servo-2, 2048 counts, ts_fb = {TS * 1e3:g} ms, {DELAY_SAMPLES} sample of delay, discrete LQR; "
        f"balance from 5 deg for {args.duration:g} s (statistics over its last half), "
        f"robustness {args.samples} samples at +-20 %"
    )
    print()
    print(
        "| estimator | alpha jitter [deg] | V RMS [V] | robust at +-20 % "
        + "".join(f"| swing-up, filter {hz:g} Hz: caught, balanced at 10 s " for hz in SWING_FILTER_HZ)
        + "|"
    )
    print("|---|---|---|---|" + "---|" * len(SWING_FILTER_HZ))
    for r in rows:
        swings = ""
        for hz in SWING_FILTER_HZ:
            t = r[f"swing_catch_s_{hz:g}hz"]
            ok = "yes" if r[f"swing_balanced_{hz:g}hz"] else "no"
            swings += f"| {'never' if t is None else f'{t:.2f} s'}, {ok} "
        print(
            f"| `{r['estimator']}` | {r['alpha_jitter_deg']:.4f} | {r['v_rms']:.3f} | "
            f"{100 * r['robust_success']:.1f} % {swings}|"
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
