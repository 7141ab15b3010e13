"""Speed of the sweep engine against the single-run kernel, measured in the same run.

Run: ``python benchmarks/bench_sweep.py [--repeat N] [--runs N] [--dask]``. Prints a
Markdown table and the same figures as JSON on the last line.

Workloads (all 5 s runs at 1 kHz on the ``paper`` preset, no redesign per sample):

``mc10k``
    a Monte Carlo of ``--runs`` (10,000) perturbed plants, LQR, +-20 %, from 5 deg;
``mc500``
    the dashboard's Monte Carlo: 500 samples x (fsf, lqr, pid) = 1500 runs;
``roa21``
    a 21 x 21 region-of-attraction map of the LQR (441 runs).

Baseline: the kernel alone, ``run_kernel`` on records built beforehand, one after the
other on one core, over the first 500 runs of ``mc10k`` (so the same mix of runs).
``overhead/run`` is ``wall * workers / runs - kernel``: the CPU time a run costs beyond
its kernel (record building, scheduling, result transfer; negative when the two cores
also share the GIL-free part unevenly). Each figure is the median of ``--repeat`` runs;
the machine is shared, so compare ratios within one run. The speed-up from 1 to 2 workers is
the median over ``--repeat`` pairs of sweeps timed back to back.

``local`` is numba's parallel loop (one thread per core), ``processes`` a spawned pool
(its start-up included: a pool is made per sweep), ``dask`` (with ``--dask``) a
``LocalCluster`` of single-threaded worker processes started beforehand (its start-up
and the first task on each worker, which loads the compiled kernel from numba's cache,
are reported apart).
"""

from __future__ import annotations

import rip_dash  # noqa: F401  (first: it sets single-threaded BLAS before numpy loads)

# isort: split
import argparse
import json
import math
import statistics
import time

from rip_dash.design import design_all
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec, run_kernel
from rip_dash.sweeps.engine import kernel_record, run_chunk, run_sweep
from rip_dash.sweeps.roa import RegionRecipe
from rip_dash.sweeps.robustness import MonteCarlo


def _median_time(fn, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--dask", action="store_true", help="also time a distributed LocalCluster")
    ap.add_argument("--no-processes", action="store_true", help="skip the process pool")
    args = ap.parse_args()

    designs = design_all(load_preset("paper"))
    spec = SimSpec(controller="lqr", duration=5.0)
    mc10k = MonteCarlo(designs, spec, ("lqr",), args.runs, 20.0, seed=1)
    mc500 = MonteCarlo(designs, spec, ("fsf", "lqr", "pid"), 500, 20.0, seed=1)
    axis_a = tuple(-40.0 + 4.0 * i for i in range(21))
    axis_ad = tuple(-400.0 + 40.0 * i for i in range(21))
    roa21 = RegionRecipe(designs, spec, axis_a, axis_ad)
    run_chunk(mc500, 0, 8, threads=2)  # compile or load both batch loops
    run_chunk(mc500, 0, 8, threads=1)

    base = [(mc10k.run(i).spec, kernel_record(mc10k.run(i))) for i in range(500)]

    def kernel_only() -> None:
        for s, r in base:
            run_kernel(r, s)

    kernel = _median_time(kernel_only, args.repeat) / len(base)
    rows: list[dict[str, object]] = []

    def measure(name: str, recipe, backend: str, workers: int, **kw) -> float:
        wall = _median_time(lambda: run_sweep(recipe, backend=backend, workers=workers, **kw), args.repeat)
        n = len(recipe)
        rows.append(
            {
                "workload": name,
                "backend": backend,
                "workers": workers,
                "runs": n,
                "wall_s": wall,
                "runs_per_s": n / wall,
                "vs_kernel": wall / (n * kernel),
                "overhead_us_per_run": (wall * workers / n - kernel) * 1e6,
            }
        )
        return wall

    def paired(backend: str) -> float:
        """Median over repeats of (1 worker / 2 workers), each pair timed back to back (shared machine)."""
        ratios = []
        for _ in range(args.repeat):
            a = _median_time(lambda: run_sweep(mc10k, backend=backend, workers=1), 1)
            b = _median_time(lambda: run_sweep(mc10k, backend=backend, workers=2), 1)
            ratios.append(a / b)
        return statistics.median(ratios)

    t2 = measure("mc10k", mc10k, "local", 2)
    measure("mc10k", mc10k, "local", 1)
    measure("mc500", mc500, "local", 2)
    measure("roa21", roa21, "local", 2)
    speedups = {"local": paired("local")}
    if not args.no_processes:
        measure("mc10k", mc10k, "processes", 2)
        speedups["processes"] = paired("processes")
    extra: dict[str, float] = {}
    if args.dask:
        import distributed

        t = time.perf_counter()
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )
        client = distributed.Client(cluster)
        extra["dask_cluster_start_s"] = time.perf_counter() - t
        t = time.perf_counter()
        futs = [
            client.submit(run_chunk, mc500, i, i + 1, pure=False, workers=[w])
            for i, w in enumerate(client.scheduler_info()["workers"])
        ]
        client.gather(futs)
        extra["dask_first_task_s"] = (
            time.perf_counter() - t
        )  # import + load the kernel on each worker, in parallel
        t = time.perf_counter()
        client.gather([client.submit(run_chunk, mc500, i, i + 1, pure=False) for i in range(2)])
        extra["dask_warm_task_s"] = time.perf_counter() - t
        d2 = measure("mc10k", mc10k, "dask", 2, dask=client)
        speedups["dask_vs_local2"] = t2 / d2
        client.close()
        cluster.close()

    print(f"kernel alone: {kernel * 1e3:.3f} ms per 5 s run (median of {args.repeat} x 500 runs, one core)")
    print(
        "| workload | backend | workers | runs | wall [s] | runs/s | wall / (runs x kernel) | overhead/run [us] |"  # noqa: E501
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['workload']} | {r['backend']} | {r['workers']} | {r['runs']} | {r['wall_s']:.3f} | "
            f"{r['runs_per_s']:.0f} | {r['vs_kernel']:.3f} | {r['overhead_us_per_run']:.0f} |"
        )
    print("speed-up 1 -> 2 workers: " + ", ".join(f"{k} {v:.2f}x" for k, v in speedups.items()))
    for k, v in extra.items():
        print(f"{k}: {v:.2f}")
    print(json.dumps({"kernel_s": kernel, "rows": rows, "speedups": speedups, **extra}, default=float))
    assert math.isfinite(kernel)


if __name__ == "__main__":
    main()
