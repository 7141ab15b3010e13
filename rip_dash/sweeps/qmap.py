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
from rip_dash.params import PlantParams
from rip_dash.simulate import SimSpec
from rip_dash.sweeps.engine import Outcomes, Run, run_sweep
from rip_dash.sweeps.roa import GridSpec, RegionMap, RegionRecipe
from rip_dash.sweeps.robustness import MonteCarlo

__all__ = ["METRICS", "WEIGHTS", "QMap", "QMapError", "QMapRecipe", "q_landscape"]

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
        out = np.full(len(self.x) * len(self.y), np.nan)
        n = self.inner
        for k, cell in enumerate(self.valid):
            part = slice(k * n, (k + 1) * n)
            ok = outcomes.success[part]
            if self.metric == "settling_time":
                out[cell] = outcomes.settling_time[part][0] if ok[0] else np.nan
            elif self.metric == "peak_voltage":
                out[cell] = outcomes.peak_voltage[part][0] if ok[0] else np.nan
            elif self.metric == "success_rate":
                out[cell] = ok.mean()
            else:
                recipe = _inner(self, cell)
                sub = Outcomes(**{f: getattr(outcomes, f)[part] for f in Outcomes.__dataclass_fields__})
                out[cell] = RegionMap.from_outcomes(recipe, sub).area
        return out.reshape(len(self.x), len(self.y))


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
    :class:`QMapRecipe`, and the options of :func:`rip_dash.sweeps.engine.run_sweep`.
    """
    inner = {
        k: options.pop(k)
        for k in ("roa_alpha", "roa_alpha_dot", "samples", "tolerance", "seed")
        if k in options
    }
    recipe = QMapRecipe(
        params,
        DesignSpec() if design is None else design,
        SimSpec() if spec is None else spec,
        tuple(weights),
        tuple(x.log().tolist()),
        tuple(y.log().tolist()),
        metric,
        **inner,
    )
    outcomes = run_sweep(recipe, **options) if len(recipe) else None
    values = recipe.reduce(outcomes) if outcomes is not None else np.full((x.n, y.n), np.nan)
    return QMap(recipe.weights, metric, np.asarray(recipe.x), np.asarray(recipe.y), values)
