"""Each numerical step of ``rip_dash.design`` against its python-control equivalent, side by side.

Run: ``python benchmarks/bench_design.py [--repeat N]``. Prints a Markdown table
of medians and ratios (every figure measured in this one run, on this machine,
the two implementations interleaved round by round so load from other
processes hits both alike) and the same figures as JSON on the last line.

Why it exists: the dashboard recomputes every design on each slider event, so
the whole of :func:`rip_dash.design.design_all` must stay well under ~3 ms. A
step uses python-control unless this benchmark shows the library too slow for
that budget; where the hand-written step stays, a one-line comment at it cites
the figure measured here.

Each pair is first checked to compute the same numbers (the tolerance is given
per row), so the table compares equal work. The steps, on the ``paper-pid``
plant with the default design inputs:

``ZOH``
    ``(Ad, Bd)`` by one matrix exponential of ``[[A, B], [0, 0]] T`` against
    ``control.c2d(control.ss(A, B, C, 0), T, 'zoh')``.
``Ackermann``
    The FSF gain for the ITAE poles, hand-written Horner form against
    ``control.acker``.
``LQR``
    ``rip_dash.design.lqr`` (numpy CARE: Hamiltonian eigenvectors, Newton steps) against ``control.lqr``.
``transfer functions``
    The discrete ``alpha/V`` and ``theta/V`` from ``det(zI - A + B C) - det(zI - A)``
    against ``control.ss2tf`` of the two-output discrete system.
``margins``
    Gain and phase margins read off the 400-point sampled outer loop (which
    the Bode plot needs anyway) against ``control.stability_margins`` of the
    loop's transfer function.
``root locus``
    Closed inner-loop poles for 150 gains, one batched eigenvalue call on
    companion matrices, against ``control.root_locus_map`` at the same gains.

Then the whole ``design_all`` as shipped (every step hand-written) and with
python-control's ``c2d`` and ``acker`` put in, and the cost of importing
python-control on top of the package (fresh interpreters, median wall time): the
ZOH and Ackermann stay hand-written for that import (issue 14), not for speed.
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
import warnings
from collections.abc import Callable

import control as ct
import numpy as np

import rip_dash.design.discrete as rd_discrete
import rip_dash.design.pid as rd_pid
import rip_dash.design.statefbk as rd_statefbk
from rip_dash.design import DesignSpec, design_all, itae_poles, lqr, pid_cascade
from rip_dash.design.discrete import c2d_zoh
from rip_dash.design.pid import companion_roots, sampled_margins, ss2tf_siso
from rip_dash.design.statefbk import ackermann_gain
from rip_dash.plant.model import linearize
from rip_dash.plant.params import load_preset

BUDGET_MS = 3.0  # the whole design_all, per slider event


# --- python-control's ZOH and Ackermann, for the design_all comparison -------------------


def control_c2d(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    sysd = ct.c2d(ct.ss(A, B, np.eye(A.shape[0]), 0), ts, method="zoh")
    return sysd.A, sysd.B


# --- timing ------------------------------------------------------------------------------


def interleaved(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Median wall time [ms] of each callable, the callables alternating call by call."""
    for fn in fns.values():  # warm caches and lazy imports
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for key, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def import_ms(code: str, repeat: int) -> float:
    """Median wall time [ms] of a fresh interpreter running ``code``."""
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        out.append(time.perf_counter() - t)
    return 1e3 * statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=300, help="calls per implementation (default 300)")
    ap.add_argument("--imports", type=int, default=5, help="fresh interpreters per import figure")
    args = ap.parse_args()

    params = load_preset("paper-pid")
    spec = DesignSpec()
    A, B = linearize(params)
    T = spec.ts
    Ki, za, zb = spec.pid_inner
    Ko, zc = spec.pid_outer
    pid = pid_cascade(A, B, spec)
    C2 = np.eye(4)[:2]
    Ad, Bd = pid.Ad, pid.Bd
    C_al, C_th = C2[1:2], C2[0:1]

    # the loops the analysis steps work on, built once (shared by both implementations)
    num_a, den_a = pid.G_alpha
    num_t = pid.G_theta[0]
    nc = np.polymul([1.0, -za], [1.0, -zb])
    open_den = np.polymul([1.0, -1.0, 0.0], den_a)
    open_num = np.polymul(nc, num_a)
    inner_char = np.polyadd(open_den, Ki * open_num)
    Lnum = Ko * np.polymul([1.0, -zc], num_t)
    w = pid.bode_omega
    zw = np.exp(1j * w * T)
    Lw = np.polyval(Lnum, zw) / np.polyval(inner_char, zw)
    gains = pid.locus_gains
    padded = np.concatenate([np.zeros(open_den.size - open_num.size), open_num])
    Q, R = np.diag(spec.q), spec.R
    poles4 = itae_poles(4, spec.omega0)

    def ct_margins() -> tuple[float, ...]:
        with warnings.catch_warnings():  # python-control's own note that it falls back to sampling
            warnings.simplefilter("ignore", UserWarning)
            return ct.stability_margins(ct.tf(Lnum, inner_char, T))

    def ct_ss2tf() -> ct.TransferFunction:
        return ct.ss2tf(ct.ss(Ad, Bd, C2, 0, T))

    def hand_ss2tf() -> tuple[np.ndarray, ...]:
        na, d = ss2tf_siso(Ad, Bd, C_al)
        nt, _ = ss2tf_siso(Ad, Bd, C_th, d)
        return na, nt, d

    rows = [
        # name, hand, control, agreement check (raises if the two differ)
        ("ZOH", lambda: c2d_zoh(A, B, T), lambda: ct.c2d(ct.ss(A, B, C2, 0), T, "zoh")),
        ("Ackermann", lambda: ackermann_gain(A, B, poles4), lambda: ct.acker(A, B, poles4)),
        ("LQR", lambda: lqr(A, B, Q, R), lambda: ct.lqr(A, B, Q, R)),
        ("transfer functions", hand_ss2tf, ct_ss2tf),
        ("margins", lambda: sampled_margins(w, Lw), ct_margins),
        ("root locus", lambda: companion_roots(open_den[None, :] + gains[:, None] * padded[None, :]),
         lambda: ct.root_locus_map(ct.tf(open_num, open_den, T), gains)),
    ]  # fmt: skip

    # --- the pairs compute the same numbers -------------------------------------------------
    Adc = ct.c2d(ct.ss(A, B, C2, 0), T, "zoh")
    np.testing.assert_allclose(c2d_zoh(A, B, T)[0], Adc.A, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ackermann_gain(A, B, poles4), np.ravel(ct.acker(A, B, poles4)), rtol=1e-9)
    np.testing.assert_allclose(lqr(A, B, Q, R).K, np.ravel(ct.lqr(A, B, Q, R)[0]), rtol=1e-8)
    tf = ct_ss2tf()
    na, nt, d = hand_ss2tf()
    np.testing.assert_allclose(np.polydiv(na, [1.0, -1.0])[0], num_a, rtol=1e-6)
    np.testing.assert_allclose(np.trim_zeros(tf.num[1][0], "f"), na, rtol=1e-6)
    np.testing.assert_allclose(np.trim_zeros(tf.num[0][0], "f"), nt, rtol=1e-6)
    np.testing.assert_allclose(tf.den[0][0], d, rtol=1e-9)
    gm, pm, _, wpc, wgc, _ = ct_margins()
    h = sampled_margins(w, Lw)
    assert abs(h[0] - 20 * math.log10(gm)) < 0.01 and abs(h[1] - pm) < 0.01, (h, gm, pm)
    assert abs(h[2] / wgc - 1) < 1e-3 and abs(h[3] / wpc - 1) < 1e-3
    rl = ct.root_locus_map(ct.tf(open_num, open_den, T), gains)
    mine = companion_roots(open_den[None, :] + gains[:, None] * padded[None, :])
    for a, b in zip(np.sort_complex(mine), np.sort_complex(rl.loci), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)

    # --- timings ----------------------------------------------------------------------------
    results = []
    for name, hand, lib in rows:
        t = interleaved({"hand": hand, "control": lib}, args.repeat)
        results.append({"step": name, "hand_ms": t["hand"], "control_ms": t["control"]})
    shipped = {"c2d_zoh": rd_pid.c2d_zoh, "acker": rd_statefbk.acker}
    library = {"c2d_zoh": control_c2d, "acker": lambda A, B, poles: np.atleast_2d(ct.acker(A, B, poles))}

    def use(impl: dict[str, Callable]) -> None:
        # the designs look these up in their modules at each call: c2d_zoh in pid_cascade,
        # acker in fsf and dfsf
        rd_pid.c2d_zoh = rd_discrete.c2d_zoh = impl["c2d_zoh"]
        rd_statefbk.acker = rd_discrete.acker = impl["acker"]

    def design_with(impl: dict[str, Callable]) -> Callable[[], object]:
        def run() -> object:
            use(impl)
            return design_all(params, spec, cache=False)  # every call designs afresh

        return run

    totals = interleaved({"shipped": design_with(shipped), "control": design_with(library)}, args.repeat)
    use(shipped)
    total = totals["shipped"]

    pkg = "import rip_dash.design, rip_dash.export, rip_dash.sim.simulate"
    imp_pkg = import_ms(pkg, args.imports)
    imp_pkg_ct = import_ms(pkg + "; import control", args.imports)
    imp_ui = import_ms("import rip_dash.ui.app", args.imports)
    imp_ui_ct = import_ms("import rip_dash.ui.app; import control", args.imports)

    print(f"design steps, median of {args.repeat} interleaved calls each [ms]\n")
    print("| step | hand-written | python-control | control / hand |")
    print("| --- | --- | --- | --- |")
    for r in results:
        ratio = r["control_ms"] / r["hand_ms"]
        print(f"| {r['step']} | {r['hand_ms']:.3f} | {r['control_ms']:.3f} | {ratio:.1f} |")
    print(
        f"\ndesign_all as shipped: {total:.2f} ms; with python-control's ZOH and Ackermann: "
        f"{totals['control']:.2f} ms (budget: well under {BUDGET_MS:g} ms per slider event)"
    )
    print(
        "\nimport, fresh interpreter, median of "
        f"{args.imports} [ms]: rip_dash engine {imp_pkg:.0f}, + control {imp_pkg_ct:.0f} "
        f"(+{imp_pkg_ct - imp_pkg:.0f}); rip_dash.ui.app {imp_ui:.0f}, + control {imp_ui_ct:.0f} "
        f"(+{imp_ui_ct - imp_ui:.0f})"
    )
    print(
        json.dumps(
            {
                "steps": results,
                "design_all_ms": total,
                "design_all_control_zoh_acker_ms": totals["control"],
                "import_ms": {
                    "engine": imp_pkg,
                    "engine+control": imp_pkg_ct,
                    "ui": imp_ui,
                    "ui+control": imp_ui_ct,
                },
            }
        )
    )


if __name__ == "__main__":
    main()
