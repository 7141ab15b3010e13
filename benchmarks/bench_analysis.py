"""The dashboard's analysis tabs, end to end, against the engine and the single-run kernel.

Run: ``python benchmarks/bench_analysis.py [--repeat N]``. Prints a Markdown table and the
same figures as JSON on the last line.

A :class:`~rip_dash.ui.session.Session` runs on a real viser server (no browser) with the
real engine; each view's Run is timed from the button's handler to the figures assigned
to their handles (``view.run()`` to the sweep job idle: build the recipe, stream the
chunks with progress, reduce, build the plotly figures, send them). Issue 9's target: a
dashboard Monte Carlo of 500 samples (x FSF, LQR, PID = 1500 runs of 5 s) or a 21 x 21
ROA map in at most 1 s, with progress visible. The ROA view maps FSF, LQR and PID at
once (3 x 441 = 1323 runs); the engine row ``roa21 lqr`` is one map.

Measured in the same run:

* ``kernel``: ``run_kernel`` alone on records built beforehand, one core, over the first
  500 runs of the Monte Carlo (the baseline of benchmarks/bench_sweep.py);
* ``engine``: :func:`rip_dash.sweeps.engine.run_sweep` of the same recipe with the dashboard's
  chunks (:data:`rip_dash.ui.analysis.sweep_job.UI_CHUNK`) on both cores;
* ``view``: the dashboard, as above; ``first progress``: from Run to the first progress
  update; ``updates``: progress updates per run. The first Run of a session (importing
  plotly and queueing viser's 4.8 MB plotly.min.js) is reported apart;
* the recompute worker during a sweep: the time of its job (:func:`rip_dash.ui.results.state.compute`
  of a new q22: design + 3 runs, on this thread), idle and while a 60,000-run Monte Carlo
  streams on the session's sweep job (a change in the page would cancel that sweep; this
  measures what the sweep costs a recompute that runs beside it).

Each figure is the median of ``--repeat``; the machine is shared, so compare ratios within
one run.

Measured 2026-12-14 on the shared 2-core machine (``--repeat 5``, load average 1.4-2.5;
kernel 0.339 ms per run)::

    what              runs   wall     wall/(runs x kernel)   first progress   updates
    engine mc500      1500   0.330 s  0.65
    engine roa21 x3   1323   0.286 s  0.64
    engine roa21 lqr   441   0.107 s  0.72
    view mc500        1500   0.382 s  0.75                   0.039 s          12
    view roa21 x3     1323   0.328 s  0.73                   0.032 s          11
    first Run of a session (plotly import, plotly.min.js queued): 0.53 s
    recompute job beside a sweep: x0.93 of idle (2 ms; its runs mostly hit the run cache)

Under a load average of 3.4-4.6 the same views took 0.83 s and 1.06 s (kernel 0.391 ms).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout, not an installed copy

import rip_dash  # noqa: E402, F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import viser  # noqa: E402

from rip_dash.sim.simulate import run_kernel  # noqa: E402
from rip_dash.sweeps.engine import kernel_record, run_sweep  # noqa: E402
from rip_dash.sweeps.roa import RegionRecipe  # noqa: E402
from rip_dash.sweeps.robustness import MonteCarlo  # noqa: E402
from rip_dash.ui.analysis.roa_view import RoaView  # noqa: E402
from rip_dash.ui.analysis.sweep_job import UI_CHUNK  # noqa: E402
from rip_dash.ui.analysis.sweep_widgets import sweep_spec  # noqa: E402
from rip_dash.ui.session import Session  # noqa: E402


def _median(xs: list[float]) -> float:
    return statistics.median(xs)


def _time_view(session: Session, view, repeat: int) -> dict[str, float]:
    walls, firsts, updates = [], [], []
    for _ in range(repeat):
        stamps: list[float] = []
        advance = view.panel.advance

        def counted(p, adv=advance, stamps=stamps) -> None:
            stamps.append(time.perf_counter())
            adv(p)

        view.panel.advance = counted
        t = time.perf_counter()
        view.run()
        assert session.analyses.wait_idle(120)
        walls.append(time.perf_counter() - t)
        firsts.append(stamps[0] - t)
        updates.append(len(stamps))
        view.panel.advance = advance
        assert view.result is not None
    return {"wall_s": _median(walls), "first_progress_s": _median(firsts), "updates": _median(updates)}


def _recompute_latency(res, values: list[float]) -> float:
    """Median time of the recompute worker's job (design + 3 runs) for new q22 values [s]."""
    from rip_dash.ui.results import state

    out = []
    for v in values:
        q = list(res.designs.spec.q)
        q[1] = v
        design = res.designs.spec.replace(q=tuple(q))
        t = time.perf_counter()
        state.compute(res.params, design, res.sim)
        out.append(time.perf_counter() - t)
    return _median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server.gui, server.scene)
    assert session.wait_idle(60)
    res = session.results
    spec = sweep_spec(res)
    views = session.analyses

    mc = MonteCarlo(res.designs, spec, ("fsf", "lqr", "pid"), 500, 20.0, 0)
    roa = RoaView.recipe(res, "-40:40:21", "-400:400:21")
    roa_lqr = roa.parts[1]
    assert isinstance(roa_lqr, RegionRecipe)
    base = [(mc.run(i).spec, kernel_record(mc.run(i))) for i in range(500)]
    run_sweep(mc, chunk_size=UI_CHUNK)  # compile or load the loops

    def kernel_once() -> float:
        t = time.perf_counter()
        for s, r in base:
            run_kernel(r, s)
        return (time.perf_counter() - t) / len(base)

    kernel = _median([kernel_once() for _ in range(args.repeat)])
    rows: list[dict[str, object]] = []

    def engine(name: str, recipe) -> None:
        walls = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            run_sweep(recipe, chunk_size=UI_CHUNK)
            walls.append(time.perf_counter() - t)
        w = _median(walls)
        rows.append(
            {
                "what": f"engine {name}",
                "runs": len(recipe),
                "wall_s": w,
                "vs_kernel": w / (len(recipe) * kernel),
            }
        )

    engine("mc500", mc)
    engine("roa21 x3", roa)
    engine("roa21 lqr", roa_lqr)

    # the first Run of a session: plotly imported, plotly.min.js queued
    t = time.perf_counter()
    views.roa.run()
    assert views.wait_idle(120)
    first_run = time.perf_counter() - t

    for name, view, n in (("mc500", views.robustness, len(mc)), ("roa21 x3", views.roa, len(roa))):
        r = _time_view(session, view, args.repeat)
        rows.append({"what": f"view {name}", "runs": n, **r, "vs_kernel": r["wall_s"] / (n * kernel)})

    idle = _recompute_latency(res, [1.5 + 0.01 * i for i in range(4 * args.repeat)])
    views.robustness.samples.value = 20_000
    views.robustness.run()
    while views.robustness.panel.progress.value <= 0:
        time.sleep(0.01)
    busy = _recompute_latency(res, [3.5 + 0.01 * i for i in range(4 * args.repeat)])
    still = views.job.busy
    views.job.cancel()
    assert views.wait_idle(30)
    session.stop()
    server.stop()

    print(f"kernel alone: {kernel * 1e3:.3f} ms per 5 s run (median of {args.repeat} x 500 runs, one core)")
    print(f"first Run of a session (plotly import + plotly.min.js queued): {first_run:.3f} s")
    print("| what | runs | wall [s] | wall / (runs x kernel) | first progress [s] | progress updates |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        fp = f"{r['first_progress_s']:.3f}" if "first_progress_s" in r else ""
        up = f"{r['updates']:.0f}" if "updates" in r else ""
        print(f"| {r['what']} | {r['runs']} | {r['wall_s']:.3f} | {r['vs_kernel']:.2f} | {fp} | {up} |")
    print(
        f"recompute job (new q22: design + 3 runs): idle {idle * 1e3:.0f} ms, "
        f"during a sweep {busy * 1e3:.0f} ms (x{busy / idle:.2f}); sweep still running after: {still}"
    )
    print(
        json.dumps(
            {
                "kernel_s": kernel,
                "first_run_s": first_run,
                "rows": rows,
                "recompute_idle_s": idle,
                "recompute_during_sweep_s": busy,
            }
        )
    )


if __name__ == "__main__":
    main()
