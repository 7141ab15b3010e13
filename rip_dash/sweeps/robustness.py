"""Monte Carlo robustness: gains designed once on the nominal plant, run on perturbed plants.

Sampling
--------
Sample ``s`` uses its own generator, ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(s,)))``, so it depends only on ``(seed, s)``. It draws one ``u ~ U[-1, 1)``
for every field of :class:`rip_dash.plant.params.PlantParams`, in declaration order, whether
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
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import (
    SUCCESS_ALPHA_DEG,
    SUCCESS_ALPHA_DOT_DEG,
    Chunk,
    Outcomes,
    Run,
    run_sweep,
    stream_sweep,
)
from rip_dash.sweeps.limits import LOCAL_MAX_RUNS, check_options, check_sweep

__all__ = [
    "STABILISERS",
    "MonteCarlo",
    "RobustnessError",
    "RobustnessRun",
    "RobustnessStream",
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

    @property
    def slots(self) -> tuple[int, ...]:
        """The columns of :meth:`draws`'s ``u`` that the varied parameters take, in ``vary`` order."""
        return self._slots

    def deviations(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """``(stop - start, len(vary))`` relative deviations of the varied parameters of samples
        ``start .. stop - 1`` (default all) [%]."""
        stop = self.samples if stop is None else stop
        return self.draws(start, stop)[0][:, list(self._slots)] * self.tolerance


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p95": None}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95))}


def _badness(ok: np.ndarray, diverged: np.ndarray, fs: np.ndarray, settle: np.ndarray) -> np.ndarray:
    """How bad each sample is: its settling time if it succeeds, else inf if it diverged, else
    how far outside the success box it ended (in multiples of the box)."""
    miss = np.maximum(
        np.abs(np.degrees(np.angle(np.exp(1j * fs[:, 1])))) / SUCCESS_ALPHA_DEG,
        np.abs(np.degrees(fs[:, 3])) / SUCCESS_ALPHA_DOT_DEG,
    )
    return np.where(ok, np.nan_to_num(settle, nan=0.0), np.where(diverged, np.inf, miss))


def _worst_entry(mc: MonteCarlo, sample: int, row: dict[str, Any]) -> dict[str, Any]:
    dev = mc.draws(sample, sample + 1)[0][0, list(mc.slots)] * mc.tolerance
    return {
        "sample": sample,
        **row,
        "deviation_pct": dict(zip(mc.vary or (), dev.tolist(), strict=True)),
        "params": mc.plant(sample).to_dict(),
    }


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
        settle = outcomes.settling_time[idx]
        bad = _badness(ok, outcomes.diverged[idx], fs, settle)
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


HIST_BINS = 8192  # bins of a streamed summary's histograms


class _Histogram:
    """Counts of values in fixed bins, for quantiles of a stream (linear or log-spaced bins)."""

    def __init__(self, lo: float, hi: float, log: bool) -> None:
        self.log = log
        self.lo, self.hi = (math.log(lo), math.log(hi)) if log else (lo, hi)
        self.counts = np.zeros(HIST_BINS, dtype=np.int64)

    def add(self, x: np.ndarray) -> None:
        x = x[np.isfinite(x)]
        if self.log:
            x = np.log(np.maximum(x, 1e-300))
        k = np.clip(((x - self.lo) / (self.hi - self.lo) * HIST_BINS).astype(np.int64), 0, HIST_BINS - 1)
        self.counts += np.bincount(k, minlength=HIST_BINS)

    def quantile(self, q: float) -> float | None:
        """numpy's linear ``q``-quantile, each order statistic to within its bin."""
        n = int(self.counts.sum())
        if n == 0:
            return None
        rank = q * (n - 1)
        lo, frac = int(math.floor(rank)), rank - math.floor(rank)
        a, b = self._order(lo), self._order(min(lo + 1, n - 1))
        return float(a + frac * (b - a))

    def _order(self, k: int) -> float:
        """Where the ``k``-th smallest value lies (its bin's values spread evenly)."""
        cum = np.cumsum(self.counts)
        b = int(np.searchsorted(cum, k, side="right"))
        below = int(cum[b - 1]) if b else 0
        inside = (k - below + 0.5) / self.counts[b]
        v = self.lo + (b + inside) / HIST_BINS * (self.hi - self.lo)
        return math.exp(v) if self.log else v

    def stats(self) -> dict[str, float | None]:
        return {"median": self.quantile(0.5), "p95": self.quantile(0.95)}


class _Correlation:
    """Running sums for the correlation of each varied parameter's deviation with success."""

    def __init__(self, k: int) -> None:
        self.n = 0
        self.sx, self.sxx, self.sxy = np.zeros(k), np.zeros(k), np.zeros(k)
        self.sy = 0.0
        self.xmin, self.xmax = np.full(k, np.inf), np.full(k, -np.inf)

    def add(self, x: np.ndarray, ok: np.ndarray) -> None:
        y = ok.astype(float)
        self.n += y.size
        self.sx += x.sum(axis=0)
        self.sxx += (x * x).sum(axis=0)
        self.sxy += (x * y[:, None]).sum(axis=0)
        self.sy += float(y.sum())
        if y.size:
            self.xmin = np.minimum(self.xmin, x.min(axis=0))
            self.xmax = np.maximum(self.xmax, x.max(axis=0))

    def r(self, j: int) -> float | None:
        n, sy = self.n, self.sy
        if sy in (0.0, float(n)) or not self.xmax[j] > self.xmin[j]:
            return None  # success does not vary, or the parameter does not
        cov = n * self.sxy[j] - self.sx[j] * sy
        var = (n * self.sxx[j] - self.sx[j] ** 2) * (n * sy - sy**2)
        return float(cov / math.sqrt(var)) if var > 0 else None


class RobustnessStream:
    """The summary of a Monte Carlo reduced chunk by chunk: no run's row is kept.

    For a sweep too long to hold (more than :data:`rip_dash.sweeps.limits.LOCAL_MAX_RUNS`
    runs, on Dask). :meth:`summary` has the keys of :func:`summarise` with the same
    counts, success rates, worst samples and (to rounding) correlations; the medians and
    95th percentiles come from histograms of :data:`HIST_BINS` bins (settling time:
    linear over ``[0, duration]``; peak ``|V|``: log-spaced over ``[1e-4, 1e4]`` V), so
    they are within one bin of :func:`summarise`'s, and ``"approximate": True`` says so.

    Parameters
    ----------
    mc : MonteCarlo
    worst : int
        Worst samples kept per controller.
    """

    def __init__(self, mc: MonteCarlo, worst: int = 5) -> None:
        self.mc, self.worst = mc, worst
        nc, k = len(mc.controllers), len(mc.vary or ())
        self.counts = np.zeros((nc, 2), dtype=np.int64)  # runs, successes
        self.settle = [_Histogram(0.0, mc.spec.duration, log=False) for _ in range(nc)]
        self.peak = [_Histogram(1e-4, 1e4, log=True) for _ in range(nc)]
        self.corr = [_Correlation(k) for _ in range(nc)]
        self.held: list[list[tuple[tuple[bool, float, int], dict[str, Any]]]] = [[] for _ in range(nc)]
        self.chunks = 0  #: chunks consumed
        self.most_rows = 0  #: the most runs' rows held at once (one chunk's)

    def add(self, chunk: Chunk) -> None:
        """Reduce one chunk of the sweep into the summary (then the chunk may go)."""
        mc, o = self.mc, chunk.outcomes
        nc = len(mc.controllers)
        self.chunks += 1
        self.most_rows = max(self.most_rows, len(o))
        idx = np.arange(chunk.start, chunk.stop)
        sample, ctrl = idx // nc, idx % nc
        first = int(sample[0])
        dev = mc.deviations(first, int(sample[-1]) + 1)[sample - first]
        for c in range(nc):
            m = ctrl == c
            ok, settle, samples = o.success[m], o.settling_time[m], sample[m]
            self.counts[c] += (ok.size, int(ok.sum()))
            self.settle[c].add(settle[ok])
            self.peak[c].add(o.peak_voltage[m])
            self.corr[c].add(dev[m], ok)
            self._keep_worst(c, m, o, _badness(ok, o.diverged[m], o.final_state[m], settle), samples)

    def _keep_worst(self, c: int, m: np.ndarray, o: Outcomes, bad: np.ndarray, samples: np.ndarray) -> None:
        ok = o.success[m]
        keys = [(bool(ok[j]), -float(bad[j]), int(samples[j])) for j in range(ok.size)]
        rows = self.held[c]
        for j in sorted(range(ok.size), key=keys.__getitem__)[: self.worst]:
            row = {
                "success": bool(ok[j]),
                "diverged": bool(o.diverged[m][j]),
                "settling_time": float(o.settling_time[m][j]),
                "peak_voltage": float(o.peak_voltage[m][j]),
                "final_state": o.final_state[m][j].tolist(),
            }
            rows.append((keys[j], row))
        rows.sort(key=lambda e: e[0])
        del rows[self.worst :]

    def summary(self) -> dict[str, dict[str, Any]]:
        """The result object (:func:`summarise`'s keys, and ``approximate``)."""
        mc = self.mc
        out: dict[str, dict[str, Any]] = {}
        for c, name in enumerate(mc.controllers):
            n, ok = (int(v) for v in self.counts[c])
            influence = [
                {"parameter": p, "correlation": self.corr[c].r(j)} for j, p in enumerate(mc.vary or ())
            ]
            influence.sort(key=lambda e: -abs(e["correlation"] or 0.0))
            out[name] = {
                "n": n,
                "successes": ok,
                "success_rate": ok / n if n else 0.0,
                "settling_time": self.settle[c].stats(),
                "peak_voltage": self.peak[c].stats(),
                "worst": [_worst_entry(mc, key[2], row) for key, row in self.held[c]],
                "influence": influence,
                "tolerance_pct": mc.tolerance,
                "seed": mc.seed,
                "varied": list(mc.vary or ()),
                "approximate": True,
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
    Every run's row is kept: at most :data:`rip_dash.sweeps.limits.LOCAL_MAX_RUNS` runs
    (:func:`robustness` streams longer sweeps).

    Raises
    ------
    RobustnessError
        Bad inputs.
    SweepTooLarge
        More than :data:`rip_dash.sweeps.limits.LOCAL_MAX_RUNS` runs (checked first).
    """
    if isinstance(samples, int) and not isinstance(samples, bool):
        runs = samples * max(len(tuple(controllers)), 1)
        check_sweep(runs, spec.duration, spec.dt, max_seconds=math.inf, where="with every run kept")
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
    stream: bool | None = None,
    **sweep: Any,
) -> dict[str, dict[str, Any]]:
    """Run a Monte Carlo robustness sweep and summarise it (:func:`summarise`).

    ``sweep`` takes the options of :func:`rip_dash.sweeps.engine.run_sweep` (``backend``,
    ``workers``, ``chunk_size``, ``dask``, ``progress``, ``cancel``). ``stream``: reduce the
    sweep chunk by chunk (:class:`RobustnessStream`) instead of keeping every run's row;
    default: when it has more than :data:`rip_dash.sweeps.limits.LOCAL_MAX_RUNS` runs.

    Raises
    ------
    RobustnessError
        Bad inputs.
    SweepTooLarge
        More runs than :mod:`rip_dash.sweeps.limits` allows where they go (checked first).
    """
    controllers = check_controllers(controllers)
    if isinstance(samples, int) and not isinstance(samples, bool):
        check_options(samples * len(controllers), spec.duration, spec.dt, sweep)
    if stream or (
        stream is None and isinstance(samples, int) and samples * len(controllers) > LOCAL_MAX_RUNS
    ):
        mc = MonteCarlo(designs, spec, tuple(controllers), samples, tolerance, seed, vary)
        reduced = RobustnessStream(mc, worst)
        stream_sweep(mc, reduced.add, **sweep)
        return reduced.summary()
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
