"""Speed of the engine against python-control and SciPy, measured side by side.

Run: ``python benchmarks/bench_sim.py [--repeat N] [--sim-only]``. Prints a
Markdown table of medians and ratios (all timings in this one run, on this
machine) and the same figures as JSON on the last line. ``--sim-only`` times
rip_dash alone (``simulate()`` and, within it, the compiled kernel on a prebuilt
record) and skips the slow baselines.

The workload is the issue's: one 10 s closed-loop run, energy swing-up from
hanging at rest plus the LQR stabiliser, controller at 1 kHz, ``paper`` model. The kernels
before and after are also timed on it with quantised angles: the old loop's filtered
derivative against the Kalman filter run as the compensator (issue 16).

Kernel before and after (issue 16)
----------------------------------
``benchmarks/_kernel_before.py`` is the compiled loop as it was before every controller ran
as one discrete compensator (:mod:`rip_dash.sim.kernel`). Both kernels run the same workload on
the same record (the old one on its own layout, without the compensator's fields), interleaved (the order
alternating each repetition) so drift of the machine load falls on both; the medians and
their ratio are printed, with the largest difference of the two trajectories.

Baselines
---------
The same hybrid loop, exactly (each must reproduce rip_dash's trajectory):

``solve_ivp, same loop``
    The Python controller computes ``V`` at each 1 ms sample and
    ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8, atol 1e-10, about rip_dash's
    accuracy) integrates the plant over the sample with ``V`` held: 10 000 calls.
``python-control, same loop``
    The same with ``control.input_output_response`` of the plant as a
    ``control.nlsys`` over each sample (same tolerances): python-control has no
    sample-and-hold interconnection of a continuous plant and a discrete
    controller, so this is how its user gets this loop.

Cheaper, but not the same system (no sample-and-hold, and the catch window
without hysteresis, |alpha| < 25 deg), shown to be fair to both libraries:

``solve_ivp, continuous law``
    One ``solve_ivp`` call over 10 s with the control law inside the
    right-hand side, output at 1 kHz.
``python-control, continuous law``
    That closed loop as one ``control.nlsys`` and one
    ``control.input_output_response`` call, output at 1 kHz.
"""

from __future__ import annotations

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import math
import statistics
import subprocess
import sys
import time

import _kernel_before  # benchmarks/ is on the path of a script run from it
import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from rip_dash.design import design_all
from rip_dash.plant.params import load_preset
from rip_dash.sim.angles import wrap
from rip_dash.sim.kernel import MAX_CATCHES, closed_loop
from rip_dash.sim.simulate import SimSpec, kernel_constants, run_kernel, simulate, warm_up

RTOL, ATOL = 1e-8, 1e-10
DURATION, DT = 10.0, 1e-3


def timed(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def python_controller(d):
    """The rip_dash control law in plain Python (swing-up + catch + LQR), for the baselines."""
    P, su, K = d.params, d.swingup, d.lqr.K

    def law(x, balance: bool) -> float:
        th, al, thd, ald = x
        alw = wrap(al)
        if balance:
            V = -(K[0] * th + K[1] * alw + K[2] * thd + K[3] * ald)
        else:
            ca = math.cos(alw)
            E = 0.5 * P.c * ald**2 - P.b * ca * thd * ald + 0.5 * P.m * P.r**2 * thd**2 + P.d * (ca - 1)
            acc = su.energy_gain * (su.energy_target - E) * (1.0 if ald * ca >= 0 else -1.0)
            acc = min(max(acc, -su.accel_max), su.accel_max) - su.centring * th - su.centring_damping * thd
            V = (acc + su.b_m * thd) / su.a_m
        return min(max(V, -P.Vmax), P.Vmax)

    return law


def plant_rhs(d):
    P = d.params
    a, b, c, dd, K1, p = P.a, P.b, P.c, P.d, P.K1, P.p

    def f(x, V):
        s, co = math.sin(x[1]), math.cos(x[1])
        f1 = K1 * V - p * x[2] - b * s * x[3] ** 2
        f2 = dd * s
        m12 = b * co
        det = a * c - m12 * m12
        return [x[2], x[3], (c * f1 + m12 * f2) / det, (m12 * f1 + a * f2) / det]

    return f


def hybrid_loop(d, x0, integrate):
    """The sample-and-hold loop, ``integrate(x, V)`` giving the state one sample later."""
    law = python_controller(d)
    su = d.swingup
    x = np.array(x0, dtype=float)
    balance = False
    n = int(round(DURATION / DT))
    out = np.empty((n + 1, 4))
    for k in range(n + 1):
        out[k] = x
        alw = abs(wrap(x[1]))
        balance = alw < (su.catch_exit if balance else su.catch_enter)
        V = law(x, balance)
        if k == n:
            break
        x = integrate(x, V)
    return out


def scipy_hybrid(d, x0):
    f = plant_rhs(d)

    def integrate(x, V):
        return solve_ivp(lambda t, y: f(y, V), (0.0, DT), x, rtol=RTOL, atol=ATOL).y[:, -1]

    return hybrid_loop(d, x0, integrate)


def python_control_hybrid(d, x0):
    f = plant_rhs(d)
    plant = ct.nlsys(lambda t, x, u, params: f(x, u[0]), None, inputs=1, states=4, outputs=4, name="rip")
    T = np.array([0.0, DT])
    kw = {"rtol": RTOL, "atol": ATOL}

    def integrate(x, V):
        return ct.input_output_response(plant, T, V, x, solve_ivp_kwargs=kw).states[:, -1]

    return hybrid_loop(d, x0, integrate)


def continuous_rhs(d):
    law, f = python_controller(d), plant_rhs(d)
    exit_ = d.swingup.catch_exit

    def rhs(t, x):
        return f(x, law(x, abs(wrap(x[1])) < exit_))

    return rhs


def scipy_continuous(d, x0):
    t_eval = np.arange(0, DURATION + DT / 2, DT)
    return solve_ivp(continuous_rhs(d), (0, DURATION), x0, t_eval=t_eval, rtol=RTOL, atol=ATOL).y


def python_control(d, x0):
    rhs = continuous_rhs(d)
    sys_ = ct.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=4, outputs=4, name="rip")
    t_eval = np.arange(0, DURATION + DT / 2, DT)
    return ct.input_output_response(sys_, t_eval, 0, x0, solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL}).y


def old_record(record: np.ndarray, controller: str) -> np.ndarray:
    """The record of ``_kernel_before``: the same constants, without the compensator's fields."""
    old = np.zeros(1, dtype=_kernel_before.KERNEL_RECORD)
    for name in old.dtype.names:
        old[name] = record[name]
    return old


def kernel_before_after(record: np.ndarray, controller: str, repeat: int) -> dict[str, float]:
    """Median times [s] of the old and the new kernel on one record, interleaved, and their difference."""
    n = int(record["n"][0])
    old = old_record(record, controller)
    noise = np.zeros((1, 2))

    def buffers():
        return np.empty((n + 1, 4)), np.empty(n + 1), np.empty(n + 1, dtype=np.int8), np.empty(MAX_CATCHES)

    R = np.empty((n + 1, 2))  # the new kernel also records the estimated rates

    def after(rec, noise, X, U, M, C, friction):
        return closed_loop(rec, noise, X, U, M, R, C, friction)

    outs = {}
    for name, fn, rec in (("before", _kernel_before.closed_loop, old), ("after", after, record)):
        X, U, M, C = buffers()
        m, _, _ = fn(rec, noise, X, U, M, C, None)  # compiles (or loads from numba's cache)
        outs[name] = (X[:m], U[:m])
    diff = max(float(np.max(np.abs(outs["before"][i] - outs["after"][i]))) for i in (0, 1))
    times: dict[str, list[float]] = {"before": [], "after": []}
    X, U, M, C = buffers()
    runs = (("before", _kernel_before.closed_loop, old), ("after", after, record))
    for i in range(repeat):
        for name, fn, rec in runs if i % 2 == 0 else runs[::-1]:
            t0 = time.perf_counter()
            fn(rec, noise, X, U, M, C, None)
            times[name].append(time.perf_counter() - t0)
    before, after = statistics.median(times["before"]), statistics.median(times["after"])
    # the minima too: the least disturbed runs, the figure to read on a loaded (shared) machine
    low = min(times["after"]) / min(times["before"])
    return {"before": before, "after": after, "ratio": after / before, "min_ratio": low, "max_diff": diff}


def print_before_after(ba: dict[str, float], repeat: int) -> None:
    print(
        f"kernel before issue 16 {ba['before'] * 1e3:.3f} ms, after {ba['after'] * 1e3:.3f} ms"
        f" (after/before {ba['ratio']:.3f}, medians of {repeat} interleaved; of the minima"
        f" {ba['min_ratio']:.3f});"
        f" trajectories differ by at most {ba['max_diff']:.1e}"
    )


def cli_time(repeat: int) -> float:
    def run():
        subprocess.run(
            [sys.executable, "-m", "rip_dash", "design", "--json"], check=True, capture_output=True
        )

    return timed(run, repeat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200, help="repetitions of the rip_dash run")
    ap.add_argument("--baseline-repeat", type=int, default=3, help="repetitions of each baseline")
    ap.add_argument("--sim-only", action="store_true", help="time rip_dash only, not the baselines")
    args = ap.parse_args()

    warm_up()
    d = design_all(load_preset("paper"))
    x0 = (0.0, math.pi, 0.0, 0.0)
    spec = SimSpec(controller="lqr", swingup=True, duration=DURATION, dt=DT, x0=x0)
    run = simulate(d, spec)
    assert run.balanced, "the benchmark run must swing up and balance"

    t_ours = timed(lambda: simulate(d, spec), args.repeat)
    record = kernel_constants(d.params, spec, d)
    t_kernel = timed(lambda: run_kernel(record, spec), args.repeat)  # without building the record
    t_record = timed(lambda: kernel_constants(d.params, spec, d), args.repeat)
    ba = kernel_before_after(record, spec.controller, args.repeat)
    split = {"kernel_before_ms": ba["before"] * 1e3, "kernel_after_ms": ba["after"] * 1e3}
    split |= {"kernel_after_over_before": ba["ratio"], "kernel_before_after_diff": ba["max_diff"]}
    # the same swing-up with quantised angles: before, the 10 Hz filtered derivative inside the
    # loop; after, the Kalman filter as the compensator (a different run: its cost, not its output)
    quant = spec.replace(quantize=True, estimator="kalman")
    assert simulate(d, quant).balanced, "the quantised Kalman run must swing up and balance"
    bq = kernel_before_after(kernel_constants(d.params, quant, d), spec.controller, args.repeat)
    split |= {"kalman_before_ms": bq["before"] * 1e3, "kalman_after_ms": bq["after"] * 1e3}
    split |= {"kalman_after_over_before": bq["ratio"], "kalman_min_ratio": bq["min_ratio"]}
    split |= {"kernel_min_ratio": ba["min_ratio"]}
    if args.sim_only:
        print(f"simulate(): {t_ours * 1e3:.3f} ms; run_kernel() on a built record: {t_kernel * 1e3:.3f} ms")
        print(f"kernel_constants() alone: {t_record * 1e6:.1f} us (medians of {args.repeat})")
        print_before_after(ba, args.repeat)
        print(
            f"quantised: before (filtered derivative in the loop) {bq['before'] * 1e3:.3f} ms, after "
            f"(the Kalman filter as the compensator) {bq['after'] * 1e3:.3f} ms "
            f"(after/before {bq['ratio']:.3f}; of the minima {bq['min_ratio']:.3f})"
        )
        sims = {"sim_ms": t_ours * 1e3, "kernel_ms": t_kernel * 1e3, "record_us": t_record * 1e6}
        print(json.dumps(sims | split))
        return
    t_design = timed(lambda: design_all(d.params, d.spec, cache=False), args.repeat)  # afresh, not cached
    t_hybrid = timed(lambda: scipy_hybrid(d, x0), args.baseline_repeat)
    t_ct_hybrid = timed(lambda: python_control_hybrid(d, x0), args.baseline_repeat)
    t_cont = timed(lambda: scipy_continuous(d, x0), args.baseline_repeat)
    t_ct = timed(lambda: python_control(d, x0), args.baseline_repeat)
    t_cli = cli_time(5)

    # the same-loop baselines must reproduce our trajectory (compared up to the catch,
    # where a 1e-8 rad difference may move the switch by one sample)
    k_catch = int(run.catch_times[0] / DT)
    agree = max(
        float(np.max(np.abs(ref[:k_catch, :2] - run.x[:k_catch, :2])))
        for ref in (scipy_hybrid(d, x0), python_control_hybrid(d, x0))
    )

    rows = [
        ("rip_dash simulate (numba RK4, sample-and-hold)", t_ours, 1.0),
        ("solve_ivp, same loop", t_hybrid, t_hybrid / t_ours),
        ("python-control input_output_response, same loop", t_ct_hybrid, t_ct_hybrid / t_ours),
        ("solve_ivp, continuous law (not the same loop)", t_cont, t_cont / t_ours),
        ("python-control, continuous law (not the same loop)", t_ct, t_ct / t_ours),
    ]
    print(f"10 s swing-up + LQR at 1 kHz ({run.t.size} samples), median wall time on this machine\n")
    print("| method | time | rip_dash is faster by |")
    print("|---|---|---|")
    for name, t, ratio in rows:
        print(f"| {name} | {t * 1e3:.3f} ms | {ratio:.0f}x |")
    print(
        f"\nof which the kernel on a prebuilt record {t_kernel * 1e3:.3f} ms,"
        f" building the record (kernel_constants) {t_record * 1e6:.1f} us"
    )
    print_before_after(ba, args.repeat)
    print(f"all designs (FSF, LQR, swing-up PD, PID with root locus and Bode): {t_design * 1e3:.2f} ms")
    print(f"`python -m rip_dash design --json`, start to finish: {t_cli:.2f} s")
    print(f"max |angle| difference of the same-loop baselines to rip_dash up to the catch: {agree:.1e} rad")
    print(
        json.dumps(
            {
                "sim_ms": t_ours * 1e3,
                "kernel_ms": t_kernel * 1e3,
                "record_us": t_record * 1e6,
                "design_ms": t_design * 1e3,
                "solve_ivp_hybrid_ratio": t_hybrid / t_ours,
                "python_control_hybrid_ratio": t_ct_hybrid / t_ours,
                "solve_ivp_continuous_ratio": t_cont / t_ours,
                "python_control_ratio": t_ct / t_ours,
                "cli_design_s": t_cli,
                "hybrid_agreement_rad": agree,
            }
            | split
        )
    )


if __name__ == "__main__":
    main()
