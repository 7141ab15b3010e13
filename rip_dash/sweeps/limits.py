"""How big a sweep may be: refused before any work starts, with the estimate in one line.

A sweep is checked against two limits before its grids are made or any run starts:

* **locally** (numba threads or a process pool, every row kept in memory): at most
  :data:`LOCAL_MAX_RUNS` runs (memory: :data:`ROW_BYTES` bytes per run, about 2 GB at the
  limit) and at most :data:`LOCAL_MAX_SECONDS` of estimated work on this machine's cores;
* **on Dask** (results reduced chunk by chunk, no row kept): at most
  :data:`DASK_MAX_RUNS` runs (the chunks a scheduler is given: 10^9 / 2048 = 5 x 10^5
  tasks), whatever the cluster.

Maps (a region of attraction, a Q landscape) hold one value per cell whatever the
back end: at most :data:`MAX_MAP_CELLS` cells; a Q landscape designs every cell on the
calling machine (:data:`DESIGN_SECONDS` each): at most :data:`QMAP_MAX_CELLS` cells.

The estimate is :data:`RUN_SECONDS` per 5 s run at ``dt = 1 ms`` on one core, scaled by
the run's samples (``duration / dt``) and divided by ``os.cpu_count()``.
"""

from __future__ import annotations

import math
import os

from rip_dash.sweeps.base import SweepError

__all__ = [
    "DASK_MAX_RUNS",
    "DESIGN_SECONDS",
    "LOCAL_MAX_RUNS",
    "LOCAL_MAX_SECONDS",
    "MAX_MAP_CELLS",
    "QMAP_MAX_CELLS",
    "ROW_BYTES",
    "RUN_SECONDS",
    "SweepTooLarge",
    "check_cells",
    "check_options",
    "check_sweep",
    "estimate_seconds",
    "fmt_count",
    "fmt_duration",
    "on_dask",
]

#: Wall time of one 5 s run at dt = 1 ms on one core [s]: benchmarks/bench_sweep.py,
#: 10,000 Monte Carlo runs on 1 numba worker in 4.20 s (kernel 0.387 ms + 33 us overhead).
RUN_SECONDS = 0.42e-3
RUN_SAMPLES = 5000  # the samples of that run (5 s / 1 ms)
#: Memory of one run's result kept locally [bytes]: 66 B of Outcomes, held twice while
#: the chunks are joined, plus the Monte Carlo summary's per-sample temporaries.
ROW_BYTES = 200
LOCAL_MAX_RUNS = 10**7  # x ROW_BYTES = 2 GB
LOCAL_MAX_SECONDS = 3600.0  # one hour of estimated work on this machine
DASK_MAX_RUNS = 10**9
MAX_MAP_CELLS = 10**7  # 9 B a cell (success, settling time): 90 MB, printed whole
#: One design_all of a Q landscape's cell [s] (3.9 ms measured on the paper preset).
DESIGN_SECONDS = 3.9e-3
QMAP_MAX_CELLS = 10**5  # 6.5 min of designs on the calling machine


class SweepTooLarge(SweepError):
    """A sweep too large to fit in memory or to finish in reasonable time; nothing was started."""


def fmt_count(n: float) -> str:
    """``n`` as ``10^k`` (or ``3×10^11``) from a million up, else with thousands separators."""
    n = float(n)
    if n >= 1e6:
        k = math.log10(n)
        if abs(k - round(k)) < 1e-9:
            return f"10^{round(k)}"
        e = math.floor(k)
        return f"{n / 10**e:.2g}×10^{e}"
    return f"{round(n):,}"


def fmt_duration(seconds: float) -> str:
    """``seconds`` in the largest unit that keeps it above 1 (s, min, h, days, years)."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def cores() -> int:
    """The cores of this machine (``os.cpu_count()``)."""
    return os.cpu_count() or 1


def estimate_seconds(runs: float, duration: float, dt: float, designs: float = 0) -> float:
    """Estimated wall time of a sweep on this machine's cores [s].

    Parameters
    ----------
    runs : float
        Runs of the sweep.
    duration, dt : float
        Simulated time of each run and its sample period [s].
    designs : float
        Controller designs made on the calling thread beforehand (a Q landscape's cells).
    """
    per_run = RUN_SECONDS * max(duration / dt, 1.0) / RUN_SAMPLES
    return runs * per_run / cores() + designs * DESIGN_SECONDS


def _refuse(what: str, size: float, seconds: float, limit: str) -> SweepTooLarge:
    return SweepTooLarge(f"{fmt_count(size)} {what} ≈ {fmt_duration(seconds)} on {cores()} cores; {limit}")


def check_sweep(
    runs: float,
    duration: float,
    dt: float,
    *,
    dask: bool = False,
    max_runs: float | None = None,
    max_seconds: float | None = None,
    designs: float = 0,
    where: str = "locally",
) -> float:
    """Refuse a sweep too large for where it runs; return its estimated time [s].

    Parameters
    ----------
    runs : float
        Runs of the sweep (a float: a product of sizes is checked before it is made).
    duration, dt : float
        Of each run [s].
    dask : bool
        The runs go to a Dask cluster (reduced chunk by chunk): only :data:`DASK_MAX_RUNS`.
    max_runs, max_seconds : float, optional
        Tighter limits than :data:`LOCAL_MAX_RUNS` and :data:`LOCAL_MAX_SECONDS` (the
        dashboard's), named by ``where``.
    designs : float
        Designs made on this machine first (:func:`estimate_seconds`).

    Raises
    ------
    SweepTooLarge
        One line: the size, its estimate and the limit.
    """
    seconds = estimate_seconds(runs, duration, dt, designs)
    if dask:
        if runs > DASK_MAX_RUNS:
            raise _refuse("runs", runs, seconds, f"at most {fmt_count(DASK_MAX_RUNS)} with --dask")
        return seconds
    top_runs = LOCAL_MAX_RUNS if max_runs is None else max_runs
    top_seconds = LOCAL_MAX_SECONDS if max_seconds is None else max_seconds
    more = ", use --dask for more" if where == "locally" and runs <= DASK_MAX_RUNS else ""
    if where == "locally" and runs > DASK_MAX_RUNS:
        more = f" and {fmt_count(DASK_MAX_RUNS)} with --dask"
    if runs > top_runs:
        raise _refuse("runs", runs, seconds, f"at most {fmt_count(top_runs)} {where}{more}")
    if seconds > top_seconds:
        raise _refuse("runs", runs, seconds, f"at most {fmt_duration(top_seconds)} of work {where}{more}")
    return seconds


def check_cells(
    cells: float, what: str = "cells", limit: float = MAX_MAP_CELLS, seconds: float = 0.0
) -> None:
    """Refuse a map of more than ``limit`` cells (held and printed whole wherever it runs).

    Raises
    ------
    SweepTooLarge
    """
    if cells > limit:
        raise SweepTooLarge(
            f"{fmt_count(cells)} {what} ≈ {fmt_duration(seconds)} on {cores()} cores; "
            f"at most {fmt_count(limit)} {what} in one map"
        )


def on_dask(options: dict[str, object]) -> bool:
    """True when the sweep options of :func:`rip_dash.sweeps.engine.run_sweep` send the runs to Dask."""
    return options.get("dask") is not None or options.get("backend") == "dask"


def check_options(
    runs: float, duration: float, dt: float, options: dict[str, object], designs: float = 0
) -> float:
    """:func:`check_sweep` for a sweep run with the engine options ``options`` (Dask or not)."""
    return check_sweep(runs, duration, dt, dask=on_dask(options), designs=designs)
