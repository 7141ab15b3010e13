"""Monte Carlo robustness: gains designed once on the nominal plant, run on perturbed plants.

Sampling
--------
Sample ``s`` uses its own generator, ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(s,)))``, so it depends only on ``(seed, s)``. It draws one ``u ~ U[-1, 1)``
for every field of :class:`rip_dash.params.PlantParams`, in declaration order, whether
or not that field is varied (so a parameter's value in sample ``s`` does not depend on
``vary``), then one integer, the seed of the sample's measurement noise (used only when
the scenario has noise; every controller of a sample sees the same noise). A varied
parameter takes ``nominal * (1 + tolerance/100 * u)``, uniform in
``nominal * [1 - tolerance/100, 1 + tolerance/100]``.

Varied by default: every field except ``g`` whose nominal value is a finite, non-zero
number. A zero nominal (``Beq = 0``, or a friction term switched off) stays zero under a
relative tolerance and a ``None`` (a value not set) is not a number: both are skipped,
and naming them in ``vary`` is an error. The whole interval of every varied parameter
must be legal (e.g. ``eta <= 1``), checked before any run.

Each sample runs every controller on its plant under the sweeps' success definition
(:mod:`rip_dash.sweeps.engine`); run ``i`` is sample ``i // len(controllers)``, controller
``i % len(controllers)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from rip_dash.controllers import STABILISERS as REGISTERED_STABILISERS
from rip_dash.design import Designs
from rip_dash.errors import RipDashError
from rip_dash.params import PlantParams
from rip_dash.simulate import SimSpec
from rip_dash.sweeps.engine import SUCCESS_ALPHA_DEG, SUCCESS_ALPHA_DOT_DEG, Outcomes, Run, run_sweep

__all__ = [
    "STABILISERS",
    "MonteCarlo",
    "RobustnessError",
    "RobustnessRun",
    "robustness",
    "robustness_run",
    "summarise",
    "variable_parameters",
]

STABILISERS = REGISTERED_STABILISERS  # every registered stabiliser (rip_dash.controllers)
NOT_VARIED = ("g",)  # gravity is known


class RobustnessError(RipDashError):
    """A Monte Carlo request is invalid."""


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def variable_parameters(params: PlantParams) -> tuple[str, ...]:
    """The fields varied by default: all but ``g`` with a finite, non-zero nominal."""
    return tuple(
        f.name
        for f in fields(params)
        if f.name not in NOT_VARIED and _is_number(getattr(params, f.name)) and getattr(params, f.name) != 0
    )


def check_controllers(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The stabiliser names, checked: each one of :data:`STABILISERS`, no repeats."""
    out = tuple(names)
    if not out:
        raise RobustnessError(f"name at least one controller: {', '.join(STABILISERS)}")
    for n in out:
        if n not in STABILISERS:
            raise RobustnessError(f"unknown controller {n!r}; choose from: {', '.join(STABILISERS)}")
    if len(set(out)) != len(out):
        raise RobustnessError(f"controllers named twice in {','.join(out)}")
    return out


@dataclass(frozen=True)
class MonteCarlo:
    """The recipe of a Monte Carlo robustness sweep (a :class:`rip_dash.sweeps.engine.Recipe`).

    Parameters
    ----------
    designs : Designs
        The gains, designed on the nominal plant ``designs.params``.
    spec : SimSpec
        The scenario; its ``controller`` is replaced by each of ``controllers``.
    controllers : tuple of str
        Stabilisers compared, from :data:`STABILISERS`.
    samples : int
        Perturbed plants, >= 1.
    tolerance : float
        Half-width of the uniform perturbation [% of nominal], in [0, 100).
    seed : int
        Seed of the samples, >= 0.
    vary : tuple of str, optional
        The parameters drawn (default :func:`variable_parameters`).
    """

    designs: Designs
    spec: SimSpec
    controllers: tuple[str, ...]
    samples: int
    tolerance: float
    seed: int = 0
    vary: tuple[str, ...] | None = None
    _specs: tuple[SimSpec, ...] = field(init=False, repr=False, compare=False)
    _slots: tuple[int, ...] = field(init=False, repr=False, compare=False)
    _nominal: tuple[tuple[str, Any], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "controllers", check_controllers(self.controllers))
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise RobustnessError(f"samples must be a whole number >= 1, got {self.samples!r}")
        t = self.tolerance
        if not _is_number(t) or not 0 <= t < 100:
            raise RobustnessError(f"tolerance must be a percentage in [0, 100), got {t!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise RobustnessError(f"seed must be a whole number >= 0, got {self.seed!r}")
        nominal = self.designs.params
        allowed = variable_parameters(nominal)
        vary = allowed if self.vary is None else tuple(self.vary)
        names = [f.name for f in fields(nominal)]
        for name in vary:
            if name not in names:
                raise RobustnessError(f"unknown plant parameter {name!r} in vary; known: {', '.join(names)}")
            if name not in allowed:
                why = "is not varied" if name in NOT_VARIED else "has no non-zero nominal value to scale"
                raise RobustnessError(f"parameter {name} {why}; vary one of: {', '.join(allowed)}")
        if len(set(vary)) != len(vary):
            raise RobustnessError("a parameter is named twice in vary")
        for name in vary:  # the whole interval must be a legal plant
            for sign in (-1.0, 1.0):
                v = getattr(nominal, name) * (1.0 + sign * t / 100.0)
                try:
                    nominal.replace(**{name: v})
                except RipDashError as exc:
                    raise RobustnessError(
                        f"a tolerance of {t:g} % takes {name} to {v:g}, outside its range: {exc}"
                    ) from None
        s(self, "vary", vary)
        s(self, "_slots", tuple(names.index(n) for n in vary))
        s(self, "_nominal", tuple((n, getattr(nominal, n)) for n in names))
        s(self, "_specs", tuple(self.spec.replace(controller=c) for c in self.controllers))

    def __len__(self) -> int:
        return self.samples * len(self.controllers)

    def draws(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """``u`` (``(stop - start, fields)``, in [-1, 1)) and noise seeds of samples ``start .. stop - 1``."""
        nf = len(fields(self.designs.params))
        blocks = -(-(nf + 1) // 4)  # 4 words a block, one word more for the noise seed
        raw = np.random.Philox(key=self.seed, counter=blocks * start).random_raw(4 * blocks * (stop - start))
        raw = raw.reshape(stop - start, 4 * blocks)
        u = (raw[:, :nf] >> np.uint64(11)).astype(float) * (2.0 * 2.0**-53) - 1.0
        return u, raw[:, -1] >> np.uint64(2)

    def plant(self, sample: int) -> PlantParams:
        """The perturbed plant of sample ``sample``."""
        return self._plant(self.draws(sample, sample + 1)[0][0])

    def _plant(self, u: np.ndarray) -> PlantParams:
        nominal, k = self.designs.params, self.tolerance / 100.0
        values = dict(self._nominal)
        for n, j in zip(self.vary or (), self._slots, strict=True):
            values[n] = values[n] * (1.0 + k * float(u[j]))
        return type(nominal)(**values)

    def run(self, i: int) -> Run:
        return self.runs(i, i + 1)[0]

    def runs(self, start: int, stop: int) -> list[Run]:
        """Runs ``start .. stop - 1``, their samples drawn in one call."""
        nc = len(self.controllers)
        first, last = start // nc, (stop - 1) // nc + 1
        u, seeds = self.draws(first, last)
        plants = [self._plant(row) for row in u]
        out = []
        for i in range(start, stop):
            s, c = divmod(i, nc)
            spec = self._specs[c]
            if spec.noise_std > 0:
                spec = spec.replace(seed=int(seeds[s - first]))
            out.append(Run(plants[s - first], spec, self.designs))
        return out

    def deviations(self) -> np.ndarray:
        """``(samples, len(vary))`` relative deviations of the varied parameters [%]."""
        return self.draws(0, self.samples)[0][:, list(self._slots)] * self.tolerance


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p95": None}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95))}


def summarise(mc: MonteCarlo, outcomes: Outcomes, worst: int = 5) -> dict[str, dict[str, Any]]:
    """The result object, keyed by controller name.

    Each entry: ``n``, ``successes``, ``success_rate``; ``settling_time`` (alpha, over
    the successful samples) and ``peak_voltage`` (over all samples), each ``median`` and
    ``p95`` (numpy's linear percentile) [s, V] of the values defined (with noise a
    balanced alpha may never settle into the 2 % band); ``worst``: up to ``worst``
    samples, failures first (diverged, then the farthest from the success box at the
    end), then successes by settling time, each with its plant; ``influence``: the
    varied parameters by the magnitude of the correlation of their deviation with
    success (None when success does not vary); and the inputs ``tolerance_pct``,
    ``seed``, ``varied``.
    """
    nc = len(mc.controllers)
    dev = mc.deviations()
    out: dict[str, dict[str, Any]] = {}
    for c, name in enumerate(mc.controllers):
        idx = np.arange(c, len(outcomes), nc)
        ok = outcomes.success[idx]
        fs = outcomes.final_state[idx]
        miss = np.maximum(
            np.abs(np.degrees(np.angle(np.exp(1j * fs[:, 1])))) / SUCCESS_ALPHA_DEG,
            np.abs(np.degrees(fs[:, 3])) / SUCCESS_ALPHA_DOT_DEG,
        )
        settle = outcomes.settling_time[idx]
        bad = np.where(ok, np.nan_to_num(settle, nan=0.0), np.where(outcomes.diverged[idx], np.inf, miss))
        order = sorted(range(idx.size), key=lambda s: (bool(ok[s]), -bad[s], s))[:worst]
        influence = []
        for j, pname in enumerate(mc.vary or ()):
            x = dev[:, j]
            r = None
            if ok.min() != ok.max() and np.ptp(x) > 0:
                r = float(np.corrcoef(x, ok.astype(float))[0, 1])
            influence.append({"parameter": pname, "correlation": r})
        influence.sort(key=lambda e: -abs(e["correlation"] or 0.0))
        out[name] = {
            "n": int(idx.size),
            "successes": int(ok.sum()),
            "success_rate": float(ok.mean()),
            "settling_time": _stats(settle[ok]),
            "peak_voltage": _stats(outcomes.peak_voltage[idx]),
            "worst": [
                {
                    "sample": int(s),
                    "success": bool(ok[s]),
                    "diverged": bool(outcomes.diverged[idx[s]]),
                    "settling_time": float(settle[s]),
                    "peak_voltage": float(outcomes.peak_voltage[idx[s]]),
                    "final_state": fs[s].tolist(),
                    "deviation_pct": dict(zip(mc.vary or (), dev[s].tolist(), strict=True)),
                    "params": mc.plant(int(s)).to_dict(),
                }
                for s in order
            ],
            "influence": influence,
            "tolerance_pct": mc.tolerance,
            "seed": mc.seed,
            "varied": list(mc.vary or ()),
        }
    return out


@dataclass(frozen=True)
class RobustnessRun:
    """A whole Monte Carlo sweep: its recipe, its per-run outcomes and their summary.

    What a figure or a dashboard needs beyond the summary: every sample's outcome
    (``outcomes``, in run order) and the recipe that replays any of them
    (``simulate_run(mc.run(i))``, :func:`rip_dash.sweeps.engine.simulate_run`).
    """

    mc: MonteCarlo
    outcomes: Outcomes
    summary: dict[str, dict[str, Any]]


def robustness_run(
    designs: Designs,
    spec: SimSpec,
    controllers: tuple[str, ...] = STABILISERS,
    *,
    samples: int,
    tolerance: float,
    seed: int = 0,
    vary: tuple[str, ...] | None = None,
    worst: int = 5,
    **sweep: Any,
) -> RobustnessRun:
    """Run a Monte Carlo robustness sweep; return recipe, outcomes and summary together.

    The arguments are those of :func:`robustness`, whose result is this one's ``summary``.
    """
    mc = MonteCarlo(designs, spec, tuple(controllers), samples, tolerance, seed, vary)
    outcomes = run_sweep(mc, **sweep)
    return RobustnessRun(mc, outcomes, summarise(mc, outcomes, worst))


def robustness(
    designs: Designs,
    spec: SimSpec,
    controllers: tuple[str, ...] = STABILISERS,
    *,
    samples: int,
    tolerance: float,
    seed: int = 0,
    vary: tuple[str, ...] | None = None,
    worst: int = 5,
    **sweep: Any,
) -> dict[str, dict[str, Any]]:
    """Run a Monte Carlo robustness sweep and summarise it (:func:`summarise`).

    ``sweep`` takes the options of :func:`rip_dash.sweeps.engine.run_sweep` (``backend``,
    ``workers``, ``chunk_size``, ``dask``, ``progress``, ``cancel``).
    """
    return robustness_run(
        designs,
        spec,
        controllers,
        samples=samples,
        tolerance=tolerance,
        seed=seed,
        vary=vary,
        worst=worst,
        **sweep,
    ).summary
