"""The discrete designs of ``rip_dash.design`` against python-control, side by side.

Run: ``python benchmarks/bench_discrete.py [--repeat N]`` from the checkout root. Prints a
Markdown table of medians and ratios (every figure from this one run, the implementations
interleaved round by round so load from other processes hits them alike) and the same
figures as JSON on the last line.

Why it exists: :func:`rip_dash.design.design_all` now also makes the discrete FSF and LQR at
``ts_fb``, and the dashboard redesigns on every slider event (budget: well under ~3 ms). A
step uses python-control unless this shows it too slow; the hand-written DARE's comment in
``design.py`` cites the figure measured here. Each pair is first checked to compute the
same gain (relative 1e-9). The rows, on the ``paper`` plant, ``ts_fb`` = 10 ms, one sample
of delay (a 5-state augmented model):

``ZOH``
    ``rip_dash.design.c2d_delay`` (one ``expm``, then the shift register) against
    ``control.c2d(..., 'zoh')`` and the same augmentation.
``dlqr``
    ``rip_dash.design.dlqr`` (numpy DARE: pencil eigenvectors, Newton steps) against
    ``control.dlqr`` (``scipy.linalg.solve_discrete_are``).
``discrete FSF``
    ``rip_dash.design.dfsf`` (Ackermann in delta form, checked) against ``control.acker`` on
    the ZOH model.
``design_all``
    The whole function, against the same designs without the discrete ones.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import statistics
import time
from collections.abc import Callable

import control as ct
import numpy as np

from rip_dash import design
from rip_dash.plant.params import load_preset

TS, DELAY = 0.01, 1


def interleaved(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Median wall time of each function [s], the functions called in turn each round."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=300)
    args = ap.parse_args()
    params = load_preset("paper")
    spec = design.DesignSpec(ts_fb=TS, delay_samples=DELAY)
    d = design.design_all(params, spec)
    Ad, Bd = design.c2d_delay(d.A, d.B, TS, DELAY)
    Qa = np.zeros((4 + DELAY, 4 + DELAY))
    Qa[:4, :4] = np.diag(spec.q)
    wanted = np.concatenate([np.exp(d.fsf.requested * TS), np.zeros(DELAY)])

    ours = design.dlqr(Ad, Bd, Qa, spec.R).K
    ref = np.ravel(ct.dlqr(Ad, Bd, Qa, spec.R)[0])
    np.testing.assert_allclose(ours, ref, rtol=1e-9)
    np.testing.assert_allclose(
        design.dfsf(Ad, Bd, d.fsf.requested, TS).K, np.ravel(ct.acker(Ad, Bd, wanted)), rtol=1e-9
    )

    def without_discrete() -> None:
        design.fsf(d.A, d.B, spec)
        design.lqr(d.A, d.B, np.diag(spec.q), spec.R)
        design.swingup_pd(params, spec)
        design.pid_cascade(d.A, d.B, spec)

    def ct_zoh() -> None:
        sysd = ct.c2d(ct.ss(d.A, d.B, np.eye(4), 0.0), TS, method="zoh")
        Aa = np.zeros((4 + DELAY, 4 + DELAY))
        Aa[:4, :4], Aa[:4, 4:5] = sysd.A, sysd.B

    Phi, Gamma = design.c2d_zoh(d.A, d.B, TS)
    np.testing.assert_allclose(Ad[:4, :4], Phi, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Ad[:4, 4:5], Gamma, rtol=1e-12, atol=1e-15)
    rows = [
        ("ZOH", lambda: design.c2d_delay(d.A, d.B, TS, DELAY), ct_zoh),
        ("dlqr", lambda: design.dlqr(Ad, Bd, Qa, spec.R), lambda: ct.dlqr(Ad, Bd, Qa, spec.R)),
        ("discrete FSF", lambda: design.dfsf(Ad, Bd, d.fsf.requested, TS), lambda: ct.acker(Ad, Bd, wanted)),
        ("design_all", lambda: design.design_all(params, spec, cache=False), without_discrete),
    ]
    result = {}
    print("| step | rip_dash [ms] | reference [ms] | ratio |")
    print("|---|---|---|---|")
    for name, mine, theirs in rows:
        t = interleaved({"ours": mine, "ref": theirs}, args.repeat)
        result[name] = {"ours_ms": t["ours"] * 1e3, "ref_ms": t["ref"] * 1e3}
        ref_name = "without discrete" if name == "design_all" else "python-control"
        ms, ref_ms = t["ours"] * 1e3, t["ref"] * 1e3
        print(f"| {name} | {ms:.3f} | {ref_ms:.3f} ({ref_name}) | {ms / ref_ms:.2f} |")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
