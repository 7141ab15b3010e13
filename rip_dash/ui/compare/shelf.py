"""The session's stored designs and their latest evaluation: the state behind the compare panel.

No viser. A :class:`Shelf` holds at most :data:`rip_dash.results.stored.MAX_STORED` stored designs
(:class:`rip_dash.results.stored.StoredDesign`), each with a line-style slot that stays its own while it
is stored (:data:`rip_dash.figures.data.STORED_STYLES`). :meth:`Shelf.refresh` evaluates them
through :func:`rip_dash.results.stored.compare` on the current plant and scenario, and only when the
designs or that plant and scenario changed: a slider that moves a design input of the current
design costs the stored designs nothing. It runs on the session's recompute worker; the
callbacks that store, rename or delete only change the list (under a lock) and ask for a cycle.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.figures.data import STORED_STYLES
from rip_dash.plant.params import PlantParams
from rip_dash.results.stored import (
    MAX_STORED,
    ComparisonRow,
    StoredDesign,
    StoredDesignError,
    check_name,
    check_stored,
    compare,
)
from rip_dash.sim.simulate import SimResult, SimSpec

__all__ = ["Overlay", "Shelf"]


@dataclass(frozen=True)
class Overlay:
    """One stored design's run drawn over the current responses."""

    label: str  #: the legend's text: the design's name
    color: str  #: CSS colour
    dash: tuple[int, ...]  #: uPlot dash pattern [px on, px off, ...]
    run: SimResult


class Shelf:
    """Stored designs of one session, their style slots and their latest comparison rows.

    Parameters
    ----------
    compute : callable, optional
        The engine (``compute(params, design, sim, controllers) -> Results``); the session's seam.
    """

    def __init__(self, compute: Callable[..., Any] | None = None) -> None:
        self._compute = compute
        self._lock = threading.Lock()
        self._items: list[tuple[StoredDesign, int]] = []  # (design, style slot), in stored order
        self._version = 0  # bumped by every change of the list
        self._evaluated: tuple[int, Any] | None = None  # (version, (params, sim)) of the rows held
        self.rows: list[ComparisonRow] = []  #: the latest evaluation, in stored order
        self.problems: list[str] = []  #: designs that could not be evaluated, one line each
        self.evaluations = 0  #: how many times the stored designs were evaluated

    # ------------------------------------------------------------------ the list
    @property
    def designs(self) -> tuple[StoredDesign, ...]:
        """The stored designs, in stored order."""
        with self._lock:
            return tuple(d for d, _ in self._items)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.designs)

    def get(self, name: str) -> StoredDesign:
        """The stored design called ``name``.

        Raises
        ------
        StoredDesignError
            If there is none.
        """
        for d in self.designs:
            if d.name == name:
                return d
        raise StoredDesignError(f"no stored design named {str(name)[:40]!r}")

    def add(self, designs: Sequence[StoredDesign]) -> None:
        """Store ``designs`` after the ones already stored (all or none).

        Raises
        ------
        StoredDesignError
            A name already stored or repeated, or more than
            :data:`~rip_dash.results.stored.MAX_STORED` in all.
        """
        with self._lock:
            have = [d for d, _ in self._items]
            if len(have) + len(designs) > MAX_STORED:
                free = MAX_STORED - len(have)
                raise StoredDesignError(
                    f"at most {MAX_STORED} designs can be stored: {len(have)} are, room for {free} more"
                    + ("; delete one first" if free == 0 else f", not {len(designs)}")
                )
            check_stored([*have, *designs])
            used = {slot for _, slot in self._items}
            free_slots = [s for s in range(MAX_STORED) if s not in used]
            self._items += list(zip(designs, free_slots, strict=False))
            self._version += 1

    def replace_all(self, designs: Sequence[StoredDesign]) -> None:
        """The stored designs become ``designs`` (a loaded file's)."""
        items = check_stored(designs)
        with self._lock:
            self._items = [(d, i) for i, d in enumerate(items)]
            self._version += 1

    def rename(self, old: str, new: str) -> str:
        """Rename a stored design; returns the new name (trimmed).

        Raises
        ------
        StoredDesignError
            No design ``old``, or ``new`` is not a valid free name.
        """
        with self._lock:
            at = next((i for i, (d, _) in enumerate(self._items) if d.name == old), None)
            if at is None:
                raise StoredDesignError(f"no stored design named {str(old)[:40]!r}")
            others = [d.name for i, (d, _) in enumerate(self._items) if i != at]
            name = check_name(new, others)
            design, slot = self._items[at]
            self._items[at] = (design.renamed(name), slot)
            self._version += 1
            return name

    def delete(self, name: str) -> None:
        """Forget the stored design ``name`` (no error if there is none)."""
        with self._lock:
            self._items = [(d, s) for d, s in self._items if d.name != name]
            self._version += 1

    # ------------------------------------------------------------------ evaluation
    def refresh(self, params: PlantParams, sim: SimSpec) -> bool:
        """Evaluate the stored designs on this plant and scenario unless that was done already.

        Each design is evaluated by :func:`rip_dash.results.stored.compare` alone, so one that fails on
        this plant (named in :attr:`problems`) leaves the others compared. True if evaluated now.
        """
        with self._lock:
            version, items = self._version, list(self._items)
        key = (version, (params, sim))
        if self._evaluated == key:
            return False
        rows: list[ComparisonRow] = []
        problems: list[str] = []
        for design, _ in items:
            try:
                rows += compare([design], params=params, sim=sim, compute=self._compute)
            except RipDashError as exc:
                problems.append(str(exc))
        self.rows, self.problems, self._evaluated = rows, problems, key
        self.evaluations += 1
        return True

    def overlays(self, controller: str) -> list[Overlay]:
        """The latest rows' runs of ``controller``, each with its design's line style."""
        with self._lock:
            slots = {d.name: slot for d, slot in self._items}
        out = []
        for row in self.rows:
            run = row.results.runs.get(controller)
            if run is None or row.name not in slots:
                continue
            color, dash = STORED_STYLES[slots[row.name] % len(STORED_STYLES)]
            out.append(Overlay(row.name, color, dash, run))
        return out
