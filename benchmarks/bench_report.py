"""Build time and size of the HTML report, against one 5 s simulation measured in the same run.

Run: ``python benchmarks/bench_report.py [--repeat N] [--preset NAME]``. Prints a Markdown
table of medians (warm: imports, numba compilation and the first design done once before
timing) with each figure's ratio to the single-run baseline, and the same figures as JSON
on the last line. The variants are interleaved repeat by repeat, so load from other
processes hits them alike.

Rows:

``one simulate()``
    The baseline: one 5 s closed-loop LQR run through the public API.
``report, --no-sweeps``
    Designs, three runs, Table 1, the four design figures and the page (plotly.js inlined).
``report, default sweeps``
    The same plus the default sweeps: 200 samples x 3 stabilisers at +-10 % and a
    21 x 21 region-of-attraction map per stabiliser (600 + 1323 runs of 5 s).
``cold CLI``
    ``python -m rip_dash report -o FILE`` in a fresh interpreter (imports included), once.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an installed copy

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

from rip_dash.design import design_all
from rip_dash.plant.params import load_preset
from rip_dash.report.build import SweepOptions, build_report
from rip_dash.sim.simulate import SimSpec, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--preset", default="paper")
    args = ap.parse_args()
    params = load_preset(args.preset)
    sim = SimSpec()
    variants = {
        "one simulate()": lambda: simulate(design_all(params), sim),
        "report, --no-sweeps": lambda: build_report(params, None, sim, sweeps=None, preset=args.preset),
        "report, default sweeps": lambda: build_report(params, None, sim, preset=args.preset),
    }
    sizes = {}
    for name, f in variants.items():  # warm: imports, numba, caches
        out = f()
        if isinstance(out, str):
            sizes[name] = len(out.encode("utf-8"))
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.repeat):
        for name, f in variants.items():
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as tmp:
        root = str(Path(__file__).resolve().parents[1])
        env = {**os.environ, "PYTHONPATH": root}
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "rip_dash", "report", "--preset", args.preset, "-o", f"{tmp}/r.html"]
        subprocess.run(cmd, check=True, env=env, cwd=tmp, capture_output=True)
        cold = time.perf_counter() - t0
    med = {name: statistics.median(v) for name, v in times.items()}
    base = med["one simulate()"]
    print(f"{args.repeat} repeats, preset {args.preset!r}, medians (warm)\n")
    print("| | time [s] | x one simulate() | size [MB] |\n|---|---:|---:|---:|")
    for name, t in med.items():
        size = f"{sizes[name] / 1e6:.2f}" if name in sizes else ""
        print(f"| {name} | {t:.3f} | {t / base:.1f} | {size} |")
    print(f"| cold CLI (once) | {cold:.2f} | {cold / base:.0f} | |")
    print(json.dumps({"median_s": med, "cold_cli_s": cold, "bytes": sizes, "sweeps": repr(SweepOptions())}))


if __name__ == "__main__":
    main()
