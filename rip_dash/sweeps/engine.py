"""The sweep engine: many independent closed-loop runs, in chunks, on every core or on a Dask cluster.

A sweep is a *recipe* (:class:`Recipe`): a length and a function ``run(i)`` giving run
``i`` as a :class:`Run` (plant, designs, scenario). :class:`RunList` is the plain list of
triples; :mod:`rip_dash.sweeps.robustness`, :mod:`rip_dash.sweeps.roa` and :mod:`rip_dash.sweeps.qmap` build
theirs. Run ``i`` depends only on the recipe and ``i`` (a Monte Carlo sample only on
``(seed, i)``), and each run is integrated by the same compiled kernel
(:func:`rip_dash.sim.kernel.closed_loop`, on the record of
:func:`rip_dash.sim.kernel_constants.kernel_constants`), so the outcome of a sweep is bitwise the
same for any number of workers, any chunk size, and locally or on Dask
(``tests/test_sweep.py``, ``tests/test_sweep_dask.py``).

Success (the one definition, used by every sweep)
-------------------------------------------------
* Without swing-up the stabiliser is on from ``t = 0`` and stays on: there is no catch
  logic (the run's designs get a catch window that never closes, :func:`stabiliser_on`).
  With swing-up the catch controller of docs/model.md §8 runs as designed.
* A run succeeds when it ends (at ``duration``, not diverged) with
  ``|alpha wrapped to (-180, 180] deg| < 1 deg`` and ``|alpha_dot| < 10 deg/s``.
* A diverged run (``|theta_dot|`` or ``|alpha_dot|`` beyond 200 rad/s, or a non-finite
  state) is a failure.

Each run also reports its final state, peak ``|V|`` [V], first catch time [s] and the
alpha settling time [s] of :func:`rip_dash.results.metrics.step_metrics` (2 % band, on alpha in
degrees wrapped to (-180, 180], from the first balance sample), computed in the compiled
loop so no trajectory leaves the worker.

Where the runs go
-----------------
``backend='local'`` (the default) runs each chunk in a numba ``parallel=True`` loop over
its records, one thread per core (``workers``); ``'processes'`` sends chunks to a pool of
processes (spawned), each running its chunk on one core; ``'dask'`` sends them to a
``distributed`` cluster: ``dask='local'`` starts a ``LocalCluster`` of ``workers``
single-threaded processes on 127.0.0.1, ``dask='tcp://HOST:PORT'`` connects to a running
scheduler (it must answer within 8 s). ``dask`` is imported only then.

Measured on this 2-core machine (``benchmarks/bench_sweep.py``, 10,000 Monte Carlo runs of
5 s, ratios to the single-run kernel time of the same run, which was 0.54 ms on a loaded
machine): numba threads 0.76 x kernel time per run with 2 workers and 1.76 x faster than
with 1 (the next chunk's records are built while the compiled loop runs); a process pool
1.24 x and 1.15 x faster than 1 (its spawned workers import numpy, scipy and numba: about
3 s per sweep); a running Dask ``LocalCluster`` of 2 processes 0.69 x (its start-up 2.4 s
and the first task on each worker 0.5 s, measured apart). The numba threads start nothing
and are the default; Dask is for more cores than one machine has.

How long a sweep may be
-----------------------
The chunks are made as they are needed (a lazy range of starts) and at most
:data:`IN_FLIGHT` per worker are submitted ahead on processes or Dask, so starting a sweep
costs the same for any length. :func:`run_sweep` keeps every run's outcome (66 bytes a
run); :func:`stream_sweep` hands each chunk to a reduction and keeps none, which is how
:mod:`rip_dash.sweeps.robustness`, :mod:`rip_dash.sweeps.roa` and
:mod:`rip_dash.sweeps.qmap` run sweeps longer than can be held. The sizes each study
accepts, locally and on Dask, are :mod:`rip_dash.sweeps.limits`'s, checked before any run.

A cluster of several machines (10^6 runs)
-----------------------------------------
Install the same rip_dash (and ``dask[distributed]``) on every machine. On one::

    dask scheduler --host 0.0.0.0 --port 8786

on each machine (one single-threaded worker process per core)::

    dask worker tcp://SCHEDULER:8786 --nworkers auto --nthreads 1

and, anywhere that reaches the scheduler::

    rip-dash robustness --controllers fsf,lqr,pid --samples 1000000 --tolerance 20 \\
        --dask tcp://SCHEDULER:8786 --json

The recipe (a few kB) is broadcast once; chunks (default up to 2048 runs) go out as
tasks and only per-run summaries (about 80 bytes a run) come back. Each worker process
compiles the kernel once, or loads it from numba's on-disk cache (the package's
``__pycache__``; set ``NUMBA_CACHE_DIR`` if that is not writable), so run ``rip-dash
simulate`` once per machine beforehand to fill it.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace
from typing import Any

import numba
import numpy as np

from rip_dash.design import Designs
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimResult, kernel_constants, run_kernel
from rip_dash.sweeps import dask_engine
from rip_dash.sweeps.base import (
    Cancel,
    Chunk,
    Progress,
    Recipe,
    Run,
    SweepCancelled,
    SweepError,
    chunk_bounds,
    is_cancelled,
)
from rip_dash.sweeps.kernel import SUCCESS_ALPHA_DEG, SUCCESS_ALPHA_DOT_DEG, Outcomes, summarise_batch

__all__ = [
    "BACKENDS",
    "IN_FLIGHT",
    "SUCCESS_ALPHA_DEG",
    "SUCCESS_ALPHA_DOT_DEG",
    "Chunk",
    "Outcomes",
    "Progress",
    "Recipe",
    "Run",
    "RunList",
    "SweepCancelled",
    "SweepError",
    "iter_sweep",
    "kernel_record",
    "run_chunk",
    "run_sweep",
    "simulate_run",
    "stabiliser_on",
    "stream_sweep",
]

BACKENDS = ("local", "processes", "dask")
LOCAL_CHUNK = 256  # runs per chunk on the local threads: ~50 ms of work, progress at ~20 Hz


@dataclass(frozen=True)
class RunList:
    """A recipe that is an explicit tuple of :class:`Run` s."""

    runs: tuple[Run, ...]

    def __len__(self) -> int:
        return len(self.runs)

    def run(self, i: int) -> Run:
        return self.runs[i]


def stabiliser_on(designs: Designs) -> Designs:
    """``designs`` with a catch window that never closes (exit at infinity).

    Without swing-up the kernel starts in balance when ``|alpha| < exit`` and leaves it
    when ``|alpha| > exit``; with ``exit = inf`` the stabiliser is on from ``t = 0`` and
    stays on, whatever the state: the sweeps' success definition.
    """
    return replace(designs, swingup=replace(designs.swingup, catch_exit=math.inf))


def kernel_record(run: Run) -> np.ndarray:
    """The kernel record of ``run`` as a sweep runs it
    (:func:`rip_dash.sim.kernel_constants.kernel_constants`).

    The designs are applied to ``run.params`` unchanged, and without swing-up through
    :func:`stabiliser_on`.
    """
    designs = run.designs
    if designs is not None:
        if not run.spec.swingup:
            designs = _stabiliser_on_cached(designs)
        if designs.params is not run.params:  # gains designed on another plant, applied to this one
            designs = _rebind(designs, run.params)
    return kernel_constants(run.params, run.spec, designs)


_ON: dict[int, tuple[Designs, Designs]] = {}  # id(designs) -> (designs, stabiliser_on(designs))


def _stabiliser_on_cached(designs: Designs) -> Designs:
    hit = _ON.get(id(designs))
    if hit is None or hit[0] is not designs:  # the designs held in the entry keep its id unique
        if len(_ON) > 64:
            _ON.clear()
        hit = _ON[id(designs)] = (designs, stabiliser_on(designs))
    return hit[1]


def _rebind(designs: Designs, params: PlantParams) -> Designs:
    """``replace(designs, params=params)`` without the dataclass machinery (4 us, not 30).

    ``Designs`` is a frozen dataclass without ``__post_init__``: a copy of its fields with
    ``params`` changed is the object ``replace`` would build.
    """
    new = object.__new__(type(designs))
    for name in _DESIGN_FIELDS:
        object.__setattr__(new, name, getattr(designs, name))
    object.__setattr__(new, "params", params)
    return new


_DESIGN_FIELDS = tuple(f.name for f in fields(Designs))


def simulate_run(run: Run) -> SimResult:
    """The whole trajectory of one run of a sweep, exactly as the sweep ran it.

    For a dashboard to play a sample (a failed Monte Carlo plant, a clicked ROA cell):
    ``simulate_run(recipe.run(i))``.
    """
    return run_kernel(kernel_record(run), run.spec)


# --- chunks ----------------------------------------------------------------------------------


_PARALLEL_LOCK = threading.Lock()  # one parallel launch at a time (numba's thread pool)


def run_chunk(recipe: Recipe, start: int, stop: int, threads: int = 1) -> Chunk:
    """Run runs ``start .. stop - 1`` of ``recipe`` and summarise them.

    Parameters
    ----------
    recipe : Recipe
    start, stop : int
        The half-open range of run indices.
    threads : int
        1: on the calling thread (what a process or Dask worker does); more: numba's
        parallel loop on that many threads.

    Returns
    -------
    Chunk
    """
    return _execute(_prepare(recipe, start, stop), threads)


@dataclass(frozen=True)
class _Prepared:
    """A chunk's records and buffers, ready for the compiled loop."""

    start: int
    stop: int
    args: tuple[Any, ...]


def _prepare(recipe: Recipe, start: int, stop: int) -> _Prepared:
    batch = getattr(recipe, "runs", None)  # a recipe may build a range at once (rip_dash.sweeps.robustness)
    runs = batch(start, stop) if callable(batch) else [recipe.run(i) for i in range(start, stop)]
    recs = [kernel_record(r) for r in runs]
    records = np.frombuffer(bytearray(b"".join(r.tobytes() for r in recs)), dtype=recs[0].dtype)
    noisy = np.array([r.spec.noise_std > 0 for r in runs], dtype=np.bool_)
    width = max(int(r["n"][0]) + 1 for r in recs) if noisy.any() else 1
    noise = np.zeros((len(runs), width, 2))
    for j in np.flatnonzero(noisy):  # exactly run_kernel's noise for the spec's seed
        n1 = int(recs[j]["n"][0]) + 1
        spec = runs[j].spec
        noise[j, :n1] = np.random.default_rng(spec.seed).normal(0.0, spec.noise_std, size=(n1, 2))
    return _Prepared(start, stop, (records, noise, noisy))


def _execute(prepared: _Prepared, threads: int) -> Chunk:
    if threads <= 1:
        outcomes = summarise_batch(*prepared.args, threads=1)
    else:
        with _PARALLEL_LOCK:
            outcomes = summarise_batch(*prepared.args, threads=threads)
    return Chunk(prepared.start, prepared.stop, outcomes)


# --- streaming ------------------------------------------------------------------------------


def max_workers() -> int:
    """Cores available to numba's parallel loops (and the default number of workers)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def _check(total: int, backend: str, workers: int | None, chunk_size: int | None) -> tuple[int, int]:
    if total < 1:
        raise SweepError("a sweep needs at least one run")
    if backend not in BACKENDS:
        raise SweepError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
    cores = max_workers() if backend == "local" else (os.cpu_count() or 1)
    if workers is None:
        workers = cores
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SweepError(f"workers must be a whole number >= 1, got {workers!r}")
    if backend == "local" and workers > cores:
        raise SweepError(f"workers must be at most {cores} (the cores numba may use), got {workers}")
    if chunk_size is None:
        chunk_size = LOCAL_CHUNK if backend == "local" else max(64, min(2048, -(-total // (4 * workers))))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise SweepError(f"chunk_size must be a whole number >= 1, got {chunk_size!r}")
    return workers, chunk_size


def iter_sweep(
    recipe: Recipe,
    *,
    backend: str = "local",
    workers: int | None = None,
    chunk_size: int | None = None,
    dask: Any = None,
    cancel: Cancel = None,
) -> Iterator[Progress]:
    """Run a sweep, yielding each chunk as it finishes.

    Parameters
    ----------
    recipe : Recipe
        The runs.
    backend : {'local', 'processes', 'dask'}
        Where the chunks run (module docstring); ``dask`` given implies ``'dask'``.
    workers : int, optional
        Threads (local) or processes; default: every core.
    chunk_size : int, optional
        Runs per chunk (default 256 locally, else ``total / (4 workers)`` within [64, 2048]).
    dask : str or distributed.Client, optional
        ``'local'`` (a ``LocalCluster`` of ``workers`` processes on 127.0.0.1, closed
        afterwards), a scheduler address ``'tcp://HOST:PORT'``, or a connected client.
    cancel : threading.Event or callable, optional
        Checked between chunks; once set (or true) the sweep stops, pending chunks are
        cancelled and the generator ends. Closing the generator does the same.

    Yields
    ------
    Progress
        Locally in run order; on processes and Dask in order of completion. Chunks are
        made as they are needed (at most :data:`IN_FLIGHT` per worker wait on processes
        or Dask), so a sweep of any length holds a bounded number of them.

    Raises
    ------
    SweepError
        Bad workers, chunk size, backend, or an unreachable scheduler.
    """
    if dask is not None:
        backend = "dask"
    total = len(recipe)
    workers, chunk_size = _check(total, backend, workers, chunk_size)
    bounds = _Bounds(total, chunk_size)
    if backend == "local":
        yield from _iter_local(recipe, bounds, workers, cancel)
    elif backend == "processes":
        yield from _iter_processes(recipe, bounds, workers, cancel)
    else:
        window = IN_FLIGHT * workers
        yield from dask_engine.iter_dask(
            recipe, bounds.pairs(), total, workers, dask, cancel, run_chunk, window
        )


IN_FLIGHT = 4  # chunks submitted ahead per worker on processes and Dask


@dataclass(frozen=True)
class _Bounds:
    """The chunks of a sweep: ``(start, stop)`` pairs made lazily."""

    total: int
    size: int

    def pairs(self) -> Iterator[tuple[int, int]]:
        for s in chunk_bounds(self.total, self.size):
            yield s, min(s + self.size, self.total)


def _iter_local(recipe: Recipe, bounds: _Bounds, workers: int, cancel: Cancel) -> Iterator[Progress]:
    """Chunks in order on numba's threads. With 2 or more workers the next chunk's records
    are built (Python, this thread) while the compiled loop runs the current one (no GIL)."""
    done, total = 0, bounds.total
    pairs = bounds.pairs()
    if workers == 1:
        for start, stop in pairs:
            if is_cancelled(cancel):
                return
            chunk = run_chunk(recipe, start, stop)
            done += stop - start
            yield Progress(done, total, chunk)
        return
    import concurrent.futures as cf

    with cf.ThreadPoolExecutor(1, thread_name_prefix="rip-dash-sweep") as pool:
        if is_cancelled(cancel):
            return
        following = next(pairs, None)
        ready = _prepare(recipe, *following) if following is not None else None
        while ready is not None:
            running = pool.submit(_execute, ready, workers)
            following = next(pairs, None)
            ready = None
            if following is not None and not is_cancelled(cancel):
                ready = _prepare(recipe, *following)
            chunk = running.result()
            done += chunk.stop - chunk.start
            yield Progress(done, total, chunk)
            if is_cancelled(cancel):
                return


def _iter_processes(recipe: Recipe, bounds: _Bounds, workers: int, cancel: Cancel) -> Iterator[Progress]:
    import concurrent.futures as cf
    import itertools
    import multiprocessing

    done, total = 0, bounds.total
    pairs = bounds.pairs()
    # spawn, not fork: numba's OpenMP threads do not survive a fork
    with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        pending = {
            pool.submit(run_chunk, recipe, s, e) for s, e in itertools.islice(pairs, IN_FLIGHT * workers)
        }
        try:
            while pending:
                finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    if is_cancelled(cancel):
                        return
                    chunk = fut.result()
                    done += chunk.stop - chunk.start
                    yield Progress(done, total, chunk)
                    following = next(pairs, None)
                    if following is not None:
                        pending.add(pool.submit(run_chunk, recipe, *following))
        finally:
            for fut in pending:
                fut.cancel()


def stream_sweep(
    recipe: Recipe,
    consume: Callable[[Chunk], None],
    *,
    progress: Callable[[Progress], None] | None = None,
    cancel: Cancel = None,
    **options: Any,
) -> None:
    """Run a whole sweep, handing each chunk to ``consume`` and keeping none of them.

    What a sweep too long to hold runs through: ``consume`` reduces each chunk (a summary,
    a map) and the chunk is dropped, so memory is bounded by the reduction, not by the
    number of runs.

    Parameters
    ----------
    recipe : Recipe
    consume : callable
        ``consume(chunk)``, once per chunk, in order of completion.
    progress, cancel, **options
        As in :func:`run_sweep`.

    Raises
    ------
    SweepCancelled
        If ``cancel`` stopped the sweep.
    """
    done = 0
    for p in iter_sweep(recipe, cancel=cancel, **options):
        consume(p.chunk)
        done += p.chunk.stop - p.chunk.start
        if progress is not None:
            progress(p)
    if done < len(recipe):
        raise SweepCancelled("the sweep was cancelled")


def run_sweep(
    recipe: Recipe,
    *,
    progress: Callable[[Progress], None] | None = None,
    cancel: Cancel = None,
    **options: Any,
) -> Outcomes:
    """Run a whole sweep and return its outcomes in run order.

    Parameters
    ----------
    recipe : Recipe
    progress : callable, optional
        Called with each :class:`Progress`.
    cancel : threading.Event or callable, optional
        As in :func:`iter_sweep`.
    **options
        ``backend``, ``workers``, ``chunk_size``, ``dask`` of :func:`iter_sweep`.

    Returns
    -------
    Outcomes

    Raises
    ------
    SweepCancelled
        If ``cancel`` stopped the sweep.
    """
    chunks: list[Chunk] = []
    stream_sweep(recipe, chunks.append, progress=progress, cancel=cancel, **options)
    chunks.sort(key=lambda c: c.start)
    return Outcomes.concatenate([c.outcomes for c in chunks])
