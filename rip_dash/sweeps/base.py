"""What every part of the sweep engine shares: a run, a recipe, a chunk, progress, cancel.

:mod:`rip_dash.sweeps.engine` (chunks on numba threads or a process pool) and
:mod:`rip_dash.sweeps.dask_engine` (chunks on a Dask cluster) both build on this module;
the engine imports the Dask back end, never the other way round, and hands it the
function that runs a chunk.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from rip_dash.errors import RipDashError

if TYPE_CHECKING:  # annotations only: the size checks (rip_dash.sweeps.limits) load no numba
    from rip_dash.design import Designs
    from rip_dash.plant.params import PlantParams
    from rip_dash.sim.simulate import SimSpec
    from rip_dash.sweeps.kernel import Outcomes

__all__ = [
    "Cancel",
    "Chunk",
    "ChunkRunner",
    "Progress",
    "Recipe",
    "Run",
    "SweepCancelled",
    "SweepError",
    "chunk_bounds",
    "is_cancelled",
]


class SweepError(RipDashError):
    """A sweep request is invalid (workers, chunk size, backend, scheduler address, size)."""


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
class Chunk:
    """The outcomes of runs ``start .. stop - 1`` of a sweep."""

    start: int
    stop: int
    outcomes: Outcomes


@dataclass(frozen=True)
class Progress:
    """One chunk done: ``done`` of ``total`` runs finished so far."""

    done: int
    total: int
    chunk: Chunk

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0


#: A cancel hook: an event, or a callable that returns True once the sweep must stop.
Cancel = Callable[[], bool] | threading.Event | None

#: ``run(recipe, start, stop) -> Chunk``: what a worker does with one chunk.
ChunkRunner = Callable[[Recipe, int, int], Chunk]


def is_cancelled(cancel: Cancel) -> bool:
    """True once ``cancel`` (an event, a callable or None) says the sweep must stop."""
    if cancel is None:
        return False
    if isinstance(cancel, threading.Event):
        return cancel.is_set()
    return bool(cancel())


def chunk_bounds(total: int, chunk_size: int) -> range:
    """The starts of the chunks of a sweep of ``total`` runs (a lazy range: never a list of them).

    Chunk ``start`` covers runs ``start .. min(start + chunk_size, total) - 1``.
    """
    return range(0, total, chunk_size)
