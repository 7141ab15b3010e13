"""Regions of attraction: which starts ``(alpha0, alpha_dot0)`` each stabiliser recovers from.

Cell ``(i, j)`` of a map starts at ``theta = 0``, ``alpha = alpha_deg[i]``,
``theta_dot = theta_dot_deg``, ``alpha_dot = alpha_dot_deg[j]`` with the stabiliser on
from ``t = 0`` and is judged by the sweeps' success definition (:mod:`rip_dash.sweeps.engine`);
run ``i * len(alpha_dot_deg) + j`` of the recipe is that cell. The basin's area is the
fraction of cells that succeed times the area of the rectangle the grid spans
[deg * deg/s].

The model is odd in the state (docs/model.md §2, §3), so with ``theta_dot = 0`` a map on
a grid symmetric about 0 is point-symmetric: ``success[i][j] == success[N-1-i][M-1-j]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rip_dash.design import Designs
from rip_dash.errors import RipDashError
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import Chunk, Outcomes, Run, stream_sweep
from rip_dash.sweeps.limits import MAX_MAP_CELLS, check_cells, check_options, estimate_seconds

__all__ = [
    "GridSpec",
    "RegionFill",
    "RegionMap",
    "RegionRecipe",
    "RoaError",
    "check_region",
    "parse_grid",
    "region_of_attraction",
]


class RoaError(RipDashError):
    """A region-of-attraction request is invalid."""


@dataclass(frozen=True, slots=True)
class GridSpec:
    """``n`` points from ``lo`` to ``hi`` inclusive, ``hi > lo``, ``n >= 2``."""

    lo: float
    hi: float
    n: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)) or not self.hi > self.lo:
            raise RoaError(f"a grid needs finite LO < HI, got {self.lo:g}:{self.hi:g}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 2:
            raise RoaError(f"a grid needs N >= 2 points, got {self.n!r}")

    def linear(self) -> np.ndarray:
        return np.linspace(self.lo, self.hi, self.n)

    def log(self) -> np.ndarray:
        """Log-spaced points (``lo > 0``)."""
        if self.lo <= 0:
            raise RoaError(f"a log-spaced grid needs LO > 0, got {self.lo:g}")
        return np.geomspace(self.lo, self.hi, self.n)


def parse_grid(text: str) -> GridSpec:
    """``'LO:HI:N'`` as a :class:`GridSpec`.

    Raises
    ------
    RoaError
        Not three fields, not numbers, ``N < 2`` or ``HI <= LO``.
    """
    parts = str(text).split(":")
    if len(parts) != 3:
        raise RoaError(f"expected a grid LO:HI:N, got {text!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        n = int(parts[2])
    except ValueError:
        raise RoaError(f"expected a grid LO:HI:N of numbers (N whole), got {text!r}") from None
    return GridSpec(lo, hi, n)


@dataclass(frozen=True)
class RegionRecipe:
    """The recipe of a region-of-attraction map (a :class:`rip_dash.sweeps.engine.Recipe`).

    Parameters
    ----------
    designs : Designs
    spec : SimSpec
        Scenario; its ``x0`` is replaced per cell and it must not swing up.
    alpha_deg, alpha_dot_deg : tuple of float
        Grid axes [deg, deg/s].
    theta_dot_deg : float
        Initial arm rate of every cell [deg/s].
    """

    designs: Designs
    spec: SimSpec
    alpha_deg: tuple[float, ...]
    alpha_dot_deg: tuple[float, ...]
    theta_dot_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.spec.swingup:
            raise RoaError("a region of attraction is of a stabiliser alone: no swing-up")
        if self.spec.controller == "none":
            raise RoaError("a region of attraction needs a controller: fsf, lqr or pid")
        if len(self.alpha_deg) < 1 or len(self.alpha_dot_deg) < 1:
            raise RoaError("a region of attraction needs a grid of at least one point")
        self.spec.replace(x0=self._x0(0))  # the corners and rates within SimSpec's limits
        self.spec.replace(x0=self._x0(len(self) - 1))

    def __len__(self) -> int:
        return len(self.alpha_deg) * len(self.alpha_dot_deg)

    def cell(self, i: int) -> tuple[int, int]:
        """``(i_alpha, j_alpha_dot)`` of run ``i``."""
        return divmod(i, len(self.alpha_dot_deg))

    def _x0(self, i: int) -> tuple[float, float, float, float]:
        a, b = self.cell(i)
        return (
            0.0,
            math.radians(self.alpha_deg[a]),
            math.radians(self.theta_dot_deg),
            math.radians(self.alpha_dot_deg[b]),
        )

    def run(self, i: int) -> Run:
        return Run(self.designs.params, self.spec.replace(x0=self._x0(i)), self.designs)


@dataclass(frozen=True)
class RegionMap:
    """A region-of-attraction map: ``success[i, j]`` from ``alpha_deg[i]``, ``alpha_dot_deg[j]``."""

    controller: str
    alpha_deg: np.ndarray
    alpha_dot_deg: np.ndarray
    theta_dot_deg: float
    success: np.ndarray  # (N, M) bool
    settling_time: np.ndarray  # (N, M) [s], NaN where none

    @property
    def fraction(self) -> float:
        """Fraction of the cells that succeed."""
        return float(self.success.mean())

    @property
    def area(self) -> float:
        """Basin area: :attr:`fraction` times the grid's rectangle [deg * deg/s]."""
        span = (self.alpha_deg[-1] - self.alpha_deg[0]) * (self.alpha_dot_deg[-1] - self.alpha_dot_deg[0])
        return self.fraction * float(span)

    @classmethod
    def from_outcomes(cls, recipe: RegionRecipe, outcomes: Outcomes) -> RegionMap:
        return cls.from_cells(recipe, outcomes.success, outcomes.settling_time)

    @classmethod
    def from_cells(cls, recipe: RegionRecipe, success: np.ndarray, settling_time: np.ndarray) -> RegionMap:
        """The map of ``recipe`` from its cells' success and settling time, in run order."""
        shape = (len(recipe.alpha_deg), len(recipe.alpha_dot_deg))
        return cls(
            controller=recipe.spec.controller,
            alpha_deg=np.asarray(recipe.alpha_deg, dtype=float),
            alpha_dot_deg=np.asarray(recipe.alpha_dot_deg, dtype=float),
            theta_dot_deg=recipe.theta_dot_deg,
            success=success.reshape(shape),
            settling_time=settling_time.reshape(shape),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the axes, ``success[i][j]``, the fraction and the area."""
        return {
            "controller": self.controller,
            "alpha_deg": self.alpha_deg.tolist(),
            "alpha_dot_deg": self.alpha_dot_deg.tolist(),
            "theta_deg": 0.0,
            "theta_dot_deg": self.theta_dot_deg,
            "success": self.success.tolist(),
            "fraction": self.fraction,
            "area_deg2_per_s": self.area,
        }


class RegionFill:
    """A region-of-attraction map filled chunk by chunk: one byte and one float a cell, no run's row kept.

    ``fill.add`` is the ``consume`` of :func:`rip_dash.sweeps.engine.stream_sweep`;
    :meth:`map` is the :class:`RegionMap` (the same arrays as
    :meth:`RegionMap.from_outcomes` of the whole sweep's outcomes).
    """

    def __init__(self, recipe: RegionRecipe) -> None:
        self.recipe = recipe
        self.success = np.zeros(len(recipe), dtype=bool)
        self.settling_time = np.full(len(recipe), np.nan)
        self.filled = 0  #: runs filled in

    def add(self, chunk: Chunk) -> None:
        self.success[chunk.start : chunk.stop] = chunk.outcomes.success
        self.settling_time[chunk.start : chunk.stop] = chunk.outcomes.settling_time
        self.filled += chunk.stop - chunk.start

    def map(self) -> RegionMap:
        return RegionMap.from_cells(self.recipe, self.success, self.settling_time)


def check_region(cells: float, spec: SimSpec, sweep: dict[str, Any], maps: int = 1) -> None:
    """Refuse ``maps`` maps of ``cells`` cells too large for where they run (before any grid is made).

    Raises
    ------
    SweepTooLarge
        More than :data:`rip_dash.sweeps.limits.MAX_MAP_CELLS` cells a map, or more runs
        than the limits of :mod:`rip_dash.sweeps.limits` allow.
    """
    seconds = estimate_seconds(cells * maps, spec.duration, spec.dt)
    check_cells(cells, "cells", MAX_MAP_CELLS, seconds)
    check_options(cells * maps, spec.duration, spec.dt, sweep)


def region_of_attraction(
    designs: Designs,
    controller: str,
    alpha_deg: GridSpec | np.ndarray,
    alpha_dot_deg: GridSpec | np.ndarray,
    *,
    theta_dot_deg: float = 0.0,
    spec: SimSpec | None = None,
    **sweep: Any,
) -> RegionMap:
    """Map the region of attraction of one stabiliser.

    Parameters
    ----------
    designs : Designs
    controller : {'fsf', 'lqr', 'pid'}
    alpha_deg, alpha_dot_deg : GridSpec or array_like
        Grid axes [deg, deg/s].
    theta_dot_deg : float
        Initial arm rate [deg/s].
    spec : SimSpec, optional
        Scenario (duration, model, dt, noise ...); default ``SimSpec()`` (5 s).
    **sweep
        Options of :func:`rip_dash.sweeps.engine.run_sweep`.

    The map is filled chunk by chunk (:class:`RegionFill`): memory is the map's, not
    the runs'.

    Raises
    ------
    RoaError
        Bad inputs.
    SweepTooLarge
        A map beyond the limits of :mod:`rip_dash.sweeps.limits` (checked before the grid
        is made).
    """
    spec = (SimSpec() if spec is None else spec).replace(controller=controller)
    sizes = [a.n if isinstance(a, GridSpec) else np.size(a) for a in (alpha_deg, alpha_dot_deg)]
    check_region(float(sizes[0]) * float(sizes[1]), spec, sweep)
    axes = [
        a.linear() if isinstance(a, GridSpec) else np.asarray(a, dtype=float)
        for a in (alpha_deg, alpha_dot_deg)
    ]
    recipe = RegionRecipe(
        designs, spec, tuple(axes[0].tolist()), tuple(axes[1].tolist()), float(theta_dot_deg)
    )
    fill = RegionFill(recipe)
    stream_sweep(recipe, fill.add, **sweep)
    return fill.map()
