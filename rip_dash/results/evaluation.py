"""One evaluation of a design and scenario: every design, each controller's run, its Table 1.

:func:`compute` designs every controller (:func:`rip_dash.design.design_all`), runs the
nonlinear simulations (:func:`rip_dash.sim.simulate.simulate`) and their Table 1 metrics
(:func:`rip_dash.results.metrics.table1`), sharing recent runs between callers through a small
thread-safe cache (:data:`RUNS`); :class:`Results` holds one such evaluation.

This is the engine's one path from inputs to results: the dashboard
(:mod:`rip_dash.ui.results.state`, which sessions look :func:`compute` up in, so tests may
replace it), the lab's grading (:mod:`rip_dash.lab.results`) and stored-design comparisons
all call it, so a number a student is graded on is the number the page shows.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from rip_dash.controllers import LABELS, REGISTRY, STABILISERS, Law
from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.plant.params import PlantParams
from rip_dash.results.metrics import Table1, table1
from rip_dash.sim.simulate import SimError, SimResult, SimSpec, simulate

__all__ = ["RUNS", "Results", "RunCache", "compute"]


@dataclass(slots=True)
class Results:
    """One evaluation of the dashboard: designs, runs and metrics.

    ``runs`` and ``tables`` hold every controller that was simulated;
    ``problems`` maps a controller to a one-line warning (e.g. a diverged run).
    """

    params: PlantParams
    designs: Designs
    sim: SimSpec
    runs: dict[str, SimResult]
    tables: dict[str, Table1]
    problems: dict[str, str] = field(default_factory=dict)


def compute(
    params: PlantParams,
    design: DesignSpec,
    sim: SimSpec,
    controllers: Iterable[str] = STABILISERS,
    tap: tuple[float, float] | None = None,
) -> Results:
    """Design every controller and simulate each requested one.

    Parameters
    ----------
    tap : (time, size), optional
        A tap on the pendulum: a step of ``size`` rad/s in ``alpha_dot`` at ``time``.

    Raises
    ------
    ValueError
        If the design fails or an input is invalid.
    """
    designs = design_all(params, design)
    if tap is not None:
        t_tap = min(max(tap[0], 0.0), sim.duration)
        sim = sim.replace(impulse_time=t_tap, impulse=float(tap[1]))
    runs: dict[str, SimResult] = {}
    tables: dict[str, Table1] = {}
    problems: dict[str, str] = {}
    for key in controllers:
        try:  # one controller's loop may not fit the scenario (a delay that is not whole PID samples)
            run, table = RUNS.get(designs, sim.replace(controller=key))
        except SimError as exc:
            problems[key] = f"{LABELS[key]}: not simulated, {exc}"
            continue
        runs[key] = run
        if run.status != "ok" or not run.balanced:
            problems[key] = f"{LABELS[key]}: {run.message}"
        tables[key] = table
    return Results(params=params, designs=designs, sim=sim, runs=runs, tables=tables, problems=problems)


class RunCache:
    """The last few runs and their Table 1, shared by every caller (thread-safe, LRU).

    Moving one slider changes one design: when q22 moves, the FSF and PID runs are
    the same as before, and so is every run of a tab that still shows the defaults.
    A run is a pure function of what :func:`rip_dash.sim.simulate.simulate` hands its
    kernel: the plant, the scenario (controller included), the controller's own
    gain vectors (FSF, LQR: the continuous one, whose poles an estimator is designed from,
    and the discrete one when the scenario runs it) and the sample period ``ts_fb`` they
    run at, and the PID and swing-up constants, so those are the key; no other part of
    the designs (another controller's gains, analysis data) enters.
    ``tests/test_load.py`` checks cached against fresh results.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[tuple[Any, ...], tuple[SimResult, Table1]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(designs: Designs, sim: SimSpec) -> tuple[Any, ...]:
        pid, su = designs.pid, designs.swingup
        info = REGISTRY.get(sim.controller)
        gains: tuple[Any, ...] = ()
        if info is not None and info.law is Law.STATE_FEEDBACK:
            gains = (designs.spec.ts_fb, np.asarray(getattr(designs, info.design).K, dtype=float).tobytes())
            if sim.discrete and designs.discrete is not None and info.discrete is not None:
                gains += (np.asarray(getattr(designs.discrete, info.discrete).K, dtype=float).tobytes(),)
        return (
            designs.params,
            sim,
            gains,
            (pid.ts, pid.Ki, pid.za, pid.zb, pid.Ko, pid.zc),
            tuple(getattr(su, f.name) for f in fields(su) if not isinstance(getattr(su, f.name), np.ndarray)),
        )

    def get(self, designs: Designs, sim: SimSpec) -> tuple[SimResult, Table1]:
        key = self.key(designs, sim)
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                self.hits += 1
                return hit
        run = simulate(designs, sim)
        value = (run, table1(run))
        with self._lock:
            self.misses += 1
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


#: Runs shared by every session and lab step: 24 runs of 10 s at 1 kHz are about 10 MB.
RUNS = RunCache(24)
