"""The Q landscape: one metric of the LQR over a log-spaced grid of two of its weights.

Cell ``(i, j)`` redesigns every controller (:func:`rip_dash.design.design_all`) with
weight ``weights[0] = x[i]`` and ``weights[1] = y[j]``, the other weights as given, and
measures the LQR by one of :data:`METRICS`:

``settling_time``
    alpha's 2 % settling time of one run from ``spec.x0`` [s] (NaN if it fails);
``peak_voltage``
    that run's peak ``|V|`` [V] (NaN if it fails);
``roa_area``
    the basin area of a region-of-attraction map (:mod:`rip_dash.sweeps.roa`) [deg * deg/s];
``success_rate``
    the success rate of a Monte Carlo robustness sweep (:mod:`rip_dash.sweeps.robustness`).

A cell whose design fails (e.g. a weight making the Riccati equation unsolvable) is NaN.
Every cell's runs form one sweep (:mod:`rip_dash.sweeps.engine`), so it streams, cancels and
runs on Dask like the others; workers redesign a cell once each (a per-process cache).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.errors import RipDashError
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import Chunk, Outcomes, Run, stream_sweep
from rip_dash.sweeps.limits import QMAP_MAX_CELLS, check_cells, check_options, estimate_seconds
from rip_dash.sweeps.roa import GridSpec, RegionRecipe
from rip_dash.sweeps.robustness import MonteCarlo

__all__ = [
    "METRICS",
    "WEIGHTS",
    "QMap",
    "QMapError",
    "QMapFill",
    "QMapRecipe",
    "check_landscape",
    "q_landscape",
]

_ROA_ALPHA = GridSpec(-40.0, 40.0, 11)  # [deg], the roa_area metric's default grid
_ROA_ALPHA_DOT = GridSpec(-400.0, 400.0, 11)  # [deg/s]
METRICS = ("settling_time", "peak_voltage", "roa_area", "success_rate")
WEIGHTS = ("q11", "q22", "q33", "q44", "R")


class QMapError(RipDashError):
    """A Q-landscape request is invalid."""


@functools.lru_cache(maxsize=4096)
def _design(params: PlantParams, spec: DesignSpec) -> Designs | None:
    try:
        return design_all(params, spec)
    except RipDashError:
        return None


def _with_weights(spec: DesignSpec, names: tuple[str, str], values: tuple[float, float]) -> DesignSpec:
    q, R = list(spec.q), spec.R
    for name, v in zip(names, values, strict=True):
        if name == "R":
            R = v
        else:
            q[int(name[1]) - 1] = v
    return spec.replace(q=tuple(q), R=R)


@dataclass(frozen=True)
class QMapRecipe:
    """The recipe of a Q landscape (a :class:`rip_dash.sweeps.engine.Recipe`): cells x inner runs."""

    params: PlantParams
    design: DesignSpec
    spec: SimSpec
    weights: tuple[str, str]
    x: tuple[float, ...]
    y: tuple[float, ...]
    metric: str
    roa_alpha: GridSpec = _ROA_ALPHA
    roa_alpha_dot: GridSpec = _ROA_ALPHA_DOT
    samples: int = 100
    tolerance: float = 20.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise QMapError(f"unknown metric {self.metric!r}; choose one of: {', '.join(METRICS)}")
        if len(self.weights) != 2 or self.weights[0] == self.weights[1]:
            raise QMapError(f"choose two different weights of: {', '.join(WEIGHTS)}")
        for w in self.weights:
            if w not in WEIGHTS:
                raise QMapError(f"unknown weight {w!r}; choose two of: {', '.join(WEIGHTS)}")
        ok = tuple(c for c in range(len(self.x) * len(self.y)) if self.designs(c) is not None)
        object.__setattr__(self, "valid", ok)  # the cells whose design succeeds

    def cell_spec(self, cell: int) -> DesignSpec:
        i, j = divmod(cell, len(self.y))
        return _with_weights(self.design, self.weights, (self.x[i], self.y[j]))

    def designs(self, cell: int) -> Designs | None:
        return _design(self.params, self.cell_spec(cell))

    @property
    def inner(self) -> int:
        """Runs per cell."""
        if self.metric == "roa_area":
            return self.roa_alpha.n * self.roa_alpha_dot.n
        return self.samples if self.metric == "success_rate" else 1

    def __len__(self) -> int:
        return len(self.valid) * self.inner

    def run(self, i: int) -> Run:
        k, j = divmod(i, self.inner)
        return _inner(self, self.valid[k]).run(j)

    def reduce(self, outcomes: Outcomes) -> np.ndarray:
        """``(len(x), len(y))`` metric values from the sweep's outcomes."""
        fill = QMapFill(self)
        fill.add(Chunk(0, len(outcomes), outcomes))
        return fill.values()


class QMapFill:
    """A Q landscape reduced chunk by chunk: a count or a value per cell, no run's row kept.

    ``fill.add`` is the ``consume`` of :func:`rip_dash.sweeps.engine.stream_sweep`;
    :meth:`values` equals :meth:`QMapRecipe.reduce` of the whole sweep's outcomes.
    """

    def __init__(self, recipe: QMapRecipe) -> None:
        self.recipe = recipe
        k = len(recipe.valid)
        self.successes = np.zeros(k, dtype=np.int64)  # per valid cell
        self.first = np.full(k, np.nan)  # the settling time or peak |V| of a cell's one run

    def add(self, chunk: Chunk) -> None:
        r, o = self.recipe, chunk.outcomes
        cell = np.arange(chunk.start, chunk.stop) // r.inner
        np.add.at(self.successes, cell, o.success)
        if r.metric in ("settling_time", "peak_voltage"):
            v = o.settling_time if r.metric == "settling_time" else o.peak_voltage
            self.first[cell] = np.where(o.success, v, np.nan)

    def values(self) -> np.ndarray:
        """``(len(x), len(y))`` metric values."""
        r = self.recipe
        out = np.full(len(r.x) * len(r.y), np.nan)
        valid = np.asarray(r.valid, dtype=np.int64)
        if r.metric in ("settling_time", "peak_voltage"):
            out[valid] = self.first
        elif r.metric == "success_rate":
            out[valid] = self.successes / r.inner
        else:  # RegionMap's area: the fraction of the cells that succeed times the grid's rectangle
            a, b = r.roa_alpha.linear(), r.roa_alpha_dot.linear()
            span = float((a[-1] - a[0]) * (b[-1] - b[0]))
            out[valid] = (self.successes / r.inner) * span
        return out.reshape(len(r.x), len(r.y))


def check_landscape(
    cells: float,
    metric: str,
    spec: SimSpec,
    sweep: dict[str, Any],
    inner: dict[str, Any] | None = None,
) -> None:
    """Refuse a landscape of ``cells`` cells too large (before any cell is designed).

    ``inner``: the ``roa_alpha``, ``roa_alpha_dot``, ``samples`` of :class:`QMapRecipe`
    that set the runs per cell.

    Raises
    ------
    SweepTooLarge
        More than :data:`rip_dash.sweeps.limits.QMAP_MAX_CELLS` cells (each designed on
        this machine), or more runs than :mod:`rip_dash.sweeps.limits` allows.
    """
    inner = inner or {}
    per_cell = 1.0
    if metric == "roa_area":
        per_cell = float(inner.get("roa_alpha", _ROA_ALPHA).n) * float(
            inner.get("roa_alpha_dot", _ROA_ALPHA_DOT).n
        )
    elif metric == "success_rate":
        per_cell = float(inner.get("samples", 100))
    runs = cells * per_cell
    check_cells(
        cells, "designs", QMAP_MAX_CELLS, estimate_seconds(runs, spec.duration, spec.dt, designs=cells)
    )
    check_options(runs, spec.duration, spec.dt, sweep, designs=cells)


@functools.lru_cache(maxsize=4096)
def _inner(recipe: QMapRecipe, cell: int) -> Any:
    designs = recipe.designs(cell)
    spec = recipe.spec.replace(controller="lqr")
    if recipe.metric == "roa_area":
        a, b = recipe.roa_alpha.linear(), recipe.roa_alpha_dot.linear()
        return RegionRecipe(designs, spec, tuple(a.tolist()), tuple(b.tolist()))
    if recipe.metric == "success_rate":
        return MonteCarlo(designs, spec, ("lqr",), recipe.samples, recipe.tolerance, recipe.seed)
    return _Single(Run(recipe.params, spec, designs))


@dataclass(frozen=True)
class _Single:
    one: Run

    def run(self, i: int) -> Run:
        return self.one


@dataclass(frozen=True)
class QMap:
    """``values[i, j]`` of ``metric`` at ``weights = (x[i], y[j])``."""

    weights: tuple[str, str]
    metric: str
    x: np.ndarray
    y: np.ndarray
    values: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "weights": list(self.weights),
            "metric": self.metric,
            "x": self.x.tolist(),
            "y": self.y.tolist(),
            "values": [[None if np.isnan(v) else float(v) for v in row] for row in self.values],
        }


def q_landscape(
    params: PlantParams,
    x: GridSpec,
    y: GridSpec,
    *,
    metric: str = "settling_time",
    weights: tuple[str, str] = ("q11", "q22"),
    design: DesignSpec | None = None,
    spec: SimSpec | None = None,
    **options: Any,
) -> QMap:
    """Grid two LQR weights (log-spaced :class:`rip_dash.sweeps.roa.GridSpec` s) and measure ``metric``.

    ``options``: ``roa_alpha``, ``roa_alpha_dot``, ``samples``, ``tolerance``, ``seed`` of
    :class:`QMapRecipe`, and the options of :func:`rip_dash.sweeps.engine.run_sweep`. The
    landscape is reduced chunk by chunk (:class:`QMapFill`).

    Raises
    ------
    QMapError, RoaError
        Bad inputs.
    SweepTooLarge
        A landscape beyond the limits of :mod:`rip_dash.sweeps.limits` (checked before any
        cell is designed).
    """
    inner = {
        k: options.pop(k)
        for k in ("roa_alpha", "roa_alpha_dot", "samples", "tolerance", "seed")
        if k in options
    }
    scenario = SimSpec() if spec is None else spec
    check_landscape(float(x.n) * float(y.n), metric, scenario, options, inner)
    recipe = QMapRecipe(
        params,
        DesignSpec() if design is None else design,
        scenario,
        tuple(weights),
        tuple(x.log().tolist()),
        tuple(y.log().tolist()),
        metric,
        **inner,
    )
    fill = QMapFill(recipe)
    if len(recipe):
        stream_sweep(recipe, fill.add, **options)
    values = fill.values()
    return QMap(recipe.weights, metric, np.asarray(recipe.x), np.asarray(recipe.y), values)
