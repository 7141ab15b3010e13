"""The sweep engine: many independent closed-loop runs, in chunks, on every core or on a Dask cluster.

A sweep is a *recipe* (:class:`Recipe`): a length and a function ``run(i)`` giving run
``i`` as a :class:`Run` (plant, designs, scenario). :class:`RunList` is the plain list of
triples; :mod:`rip_dash.sweeps.robustness`, :mod:`rip_dash.sweeps.roa` and :mod:`rip_dash.sweeps.qmap` build
theirs. Run ``i`` depends only on the recipe and ``i`` (a Monte Carlo sample only on
``(seed, i)``), and each run is integrated by the same compiled kernel
(:func:`rip_dash.kernel.closed_loop`, on the record of
:func:`rip_dash.simulate.kernel_constants`), so the outcome of a sweep is bitwise the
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
alpha settling time [s] of :func:`rip_dash.metrics.step_metrics` (2 % band, on alpha in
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
from typing import Any, Protocol

import numba
import numpy as np

from rip_dash.design import Designs
from rip_dash.errors import RipDashError
from rip_dash.params import PlantParams
from rip_dash.simulate import SimResult, SimSpec, kernel_constants, run_kernel
from rip_dash.sweeps.kernel import SUCCESS_ALPHA_DEG, SUCCESS_ALPHA_DOT_DEG, Outcomes, summarise_batch

__all__ = [
    "BACKENDS",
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
]

BACKENDS = ("local", "processes", "dask")
LOCAL_CHUNK = 256  # runs per chunk on the local threads: ~50 ms of work, progress at ~20 Hz


class SweepError(RipDashError):
    """A sweep request is invalid (workers, chunk size, backend, scheduler address)."""


class SweepCancelled(Exception):
    """A sweep was cancelled in flight (by its cancel hook)."""


@dataclass(frozen=True, slots=True)
class Run:
    """One run of a sweep.

    Parameters
    ----------
    params : PlantParams
        The plant simulated.
    spec : SimSpec
        The scenario.
    designs : Designs, optional
        The gains; they may have been designed on another plant (the nominal one of a
        Monte Carlo): they are applied unchanged to ``params``. Needed unless
        ``spec.controller`` is ``'none'``.
    """

    params: PlantParams
    spec: SimSpec
    designs: Designs | None = None


class Recipe(Protocol):
    """Anything with a length and ``run(i)`` for ``0 <= i < len``; picklable to go to workers.

    A recipe may also have ``runs(start, stop)`` returning runs ``start .. stop - 1`` as a
    list (built at once, e.g. a chunk's Monte Carlo samples in one draw); it must equal
    ``[run(i) for i in range(start, stop)]``.
    """

    def __len__(self) -> int: ...

    def run(self, i: int) -> Run: ...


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
    """The kernel record of ``run`` as a sweep runs it (:func:`rip_dash.simulate.kernel_constants`).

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


@dataclass(frozen=True)
class Chunk:
    """The outcomes of runs ``start .. stop - 1`` of a sweep."""

    start: int
    stop: int
    outcomes: Outcomes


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


@dataclass(frozen=True)
class Progress:
    """One chunk done: ``done`` of ``total`` runs finished so far."""

    done: int
    total: int
    chunk: Chunk

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0


Cancel = Callable[[], bool] | threading.Event | None


def _cancelled(cancel: Cancel) -> bool:
    if cancel is None:
        return False
    if isinstance(cancel, threading.Event):
        return cancel.is_set()
    return bool(cancel())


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
        Locally in run order; on processes and Dask in order of completion.

    Raises
    ------
    SweepError
        Bad workers, chunk size, backend, or an unreachable scheduler.
    """
    if dask is not None:
        backend = "dask"
    total = len(recipe)
    workers, chunk_size = _check(total, backend, workers, chunk_size)
    bounds = [(s, min(s + chunk_size, total)) for s in range(0, total, chunk_size)]
    if backend == "local":
        yield from _iter_local(recipe, bounds, workers, cancel, total)
        return
    if backend == "processes":
        yield from _iter_processes(recipe, bounds, workers, cancel, total)
    else:
        from rip_dash.sweeps.dask_engine import iter_dask  # distributed: only now

        yield from iter_dask(recipe, bounds, workers, dask, cancel, total)


def _iter_local(
    recipe: Recipe, bounds: list[tuple[int, int]], workers: int, cancel: Cancel, total: int
) -> Iterator[Progress]:
    """Chunks in order on numba's threads. With 2 or more workers the next chunk's records
    are built (Python, this thread) while the compiled loop runs the current one (no GIL)."""
    done = 0
    if workers == 1:
        for start, stop in bounds:
            if _cancelled(cancel):
                return
            chunk = run_chunk(recipe, start, stop)
            done += stop - start
            yield Progress(done, total, chunk)
        return
    import concurrent.futures as cf

    with cf.ThreadPoolExecutor(1, thread_name_prefix="rip-dash-sweep") as pool:
        if _cancelled(cancel):
            return
        ready = _prepare(recipe, *bounds[0])
        for k in range(len(bounds)):
            running = pool.submit(_execute, ready, workers)
            if k + 1 < len(bounds) and not _cancelled(cancel):
                ready = _prepare(recipe, *bounds[k + 1])
            chunk = running.result()
            done += chunk.stop - chunk.start
            yield Progress(done, total, chunk)
            if _cancelled(cancel):
                return


def _iter_processes(
    recipe: Recipe, bounds: list[tuple[int, int]], workers: int, cancel: Cancel, total: int
) -> Iterator[Progress]:
    import concurrent.futures as cf
    import multiprocessing

    done = 0
    # spawn, not fork: numba's OpenMP threads do not survive a fork
    with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(run_chunk, recipe, s, e) for s, e in bounds]
        try:
            for fut in cf.as_completed(futures):
                if _cancelled(cancel):
                    return
                chunk = fut.result()
                done += chunk.stop - chunk.start
                yield Progress(done, total, chunk)
        finally:
            for fut in futures:
                fut.cancel()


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
    for p in iter_sweep(recipe, cancel=cancel, **options):
        chunks.append(p.chunk)
        if progress is not None:
            progress(p)
    if sum(c.stop - c.start for c in chunks) < len(recipe):
        raise SweepCancelled("the sweep was cancelled")
    chunks.sort(key=lambda c: c.start)
    return Outcomes.concatenate([c.outcomes for c in chunks])
