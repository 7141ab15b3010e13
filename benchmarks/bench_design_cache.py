"""design_all with its per-part cache against design_all afresh, for the dashboard's slider events.

Run: ``python benchmarks/bench_design_cache.py [--repeat N] [--preset NAME]``. Prints a
Markdown table of medians and the ratio to the uncached figure (each measured in this one
run, the variants interleaved call by call so load from other processes hits them alike)
and the same figures as JSON on the last line.

Why it exists: every slider event of the dashboard calls :func:`rip_dash.design.design_all`,
and in a classroom on one server that cost multiplies by the number of tabs (issue 7). A
slider moves one input, and the cache (:mod:`rip_dash.design.parts`) recomputes only the
parts that read it. The rows, each call with its own new value so no call is a repeat:

``q22 (LQR weight)``
    Only the continuous and the discrete LQR are recomputed.
``omega0 (FSF)``
    The continuous and the discrete FSF.
``Ki (PID)``
    The PID cascade, the most expensive part.
``nothing changed``
    Every part from the cache (a repeated event, or a redraw).

Each cached design is first checked equal, element for element, to a fresh one.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import itertools
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

from rip_dash.design import DesignSpec, design_all
from rip_dash.design.parts import CACHE
from rip_dash.plant.params import load_preset


def interleaved(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Median wall time of each function [ms], the functions called in turn each round."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--preset", default="paper")
    args = ap.parse_args()
    params = load_preset(args.preset)
    base = DesignSpec()
    design_all(params, base, cache=False)  # lazy imports (python-control) before timing
    design_all(params, base)

    counter = itertools.count(1)

    def moving(field: str, make: Callable[[float], object]) -> Callable[[bool], Callable[[], object]]:
        """design_all of the base spec with ``field`` at a new value on every call."""

        def variant(cache: bool) -> Callable[[], object]:
            def run() -> object:
                return design_all(params, base.replace(**{field: make(next(counter) * 1e-9)}), cache=cache)

            return run

        return variant

    rows: dict[str, Callable[[bool], Callable[[], object]]] = {
        "q22 (LQR weight)": moving("q", lambda e: (6.0, 1.0 + e, 1.0, 0.0)),
        "omega0 (FSF)": moving("omega0", lambda e: 10.0 + e),
        "Ki (PID)": moving("pid_inner", lambda e: (80.0 + e, 0.8, 0.9)),
        "nothing changed": lambda cache: lambda: design_all(params, base, cache=cache),
    }

    # the cached designs are the fresh ones (the tests check this in depth)
    for field, value in (("q", (6.0, 1.5, 1.0, 0.0)), ("omega0", 12.0), ("pid_inner", (81.0, 0.8, 0.9))):
        spec = base.replace(**{field: value})
        a, b = design_all(params, spec), design_all(params, spec, cache=False)
        assert np.array_equal(a.lqr.K, b.lqr.K) and np.array_equal(a.fsf.K, b.fsf.K)
        assert np.array_equal(a.pid.closed_loop_poles, b.pid.closed_loop_poles)
        assert np.array_equal(a.discrete.lqr.K, b.discrete.lqr.K)
        assert np.array_equal(a.discrete.fsf.K, b.discrete.fsf.K)

    result = {}
    print(f"design_all on {args.preset!r}, median of {args.repeat} interleaved calls [ms]\n")
    print("| change | uncached | cached | cached / uncached |")
    print("|---|---|---|---|")
    for name, variant in rows.items():
        t = interleaved({"uncached": variant(False), "cached": variant(True)}, args.repeat)
        result[name] = {"uncached_ms": t["uncached"], "cached_ms": t["cached"]}
        print(f"| {name} | {t['uncached']:.3f} | {t['cached']:.3f} | {t['cached'] / t['uncached']:.3f} |")
    print(f"\ncache after the run: {CACHE.info()}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
