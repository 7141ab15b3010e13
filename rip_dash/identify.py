"""Identification of plant parameters from a recording of the rig (``rip-dash identify``).

The problem
-----------
Given a :class:`rip_dash.recording.Recording` (time ``t_k``, measured angles
``theta_k, alpha_k`` and the voltage ``u_k`` applied from ``t_k`` to ``t_{k+1}``) and a
base plant, find the named parameters ``P`` (any :class:`rip_dash.params.PlantParams`
field but ``g`` and ``Vmax``) that minimise

    S(P, x0) = sum_k (theta_sim,k - theta_k)^2 + wrap(alpha_sim,k - alpha_k)^2      [rad^2]

where ``theta_sim, alpha_sim`` is an **open-loop replay**: the nonlinear model
(``paper`` or ``full``, docs/model.md §2-3.1) driven by the recorded voltage, held
between samples (zero-order hold, as the simulator applies it), from the initial state
``x0``. The alpha residual is wrapped to ``[-pi, pi)``, so a recording whose alpha is
wrapped (jumping between ``-pi`` and ``pi`` around hanging) fits as well as a continuous
one. Both angles are weighted alike (the same encoder resolution on both axes).

The replay (:func:`replay`) is a small numba loop over the samples that calls the
simulator's own compiled RK4 step, :func:`rip_dash.model.rk4_step`, or with ``Tc > 0``
Karnopp's :func:`rip_dash.model.stick_slip_step`: the same physics and the same step as
``rip_dash.simulate``, which cannot replay a voltage array (its kernel computes the voltage
from a control law). Each sample interval is split into equal RK4 steps of at most
``max_step`` (1 ms). A time base uniform to within 2 us (what printing ``t`` to 1 us leaves)
is taken as exactly uniform. The replay of a ``simulate --csv`` file so retraces the
simulated run (``tests/test_identify.py``).

Decisions
---------
* **Initial state.** The four components of ``x0`` are fitted with the parameters, as
  nuisance unknowns, started from a quadratic least-squares fit of the first 20 ms of each
  angle (value and slope at ``t_0``). A single quantised sample cannot give a velocity
  (one count in 1 ms is 1.5 rad/s), and an error in ``x0`` would otherwise be absorbed by
  the damping parameters. ``fit_x0=False`` keeps the estimate instead.
* **Horizon (multiple shooting).** A recording of the balanced pendulum cannot be replayed
  open loop in one piece: the upright is unstable (+7.5 rad/s on the ``paper`` plant), so a
  1e-10 error grows e^60 times over 8 s. When the pendulum is ever in the upper half
  (``|alpha| < pi/2``) the replay therefore restarts every ``3/lambda`` seconds
  (:func:`default_horizon`; ``lambda`` the unstable pole of the base plant, so an error grows
  at most e^3 = 20 times within a segment), each segment from its own fitted state (estimated
  from the 20 ms that follow its start). A recording that stays hanging is replayed whole.
  ``horizon`` sets it by hand. Segments are independent given the parameters, so one replay
  with a component of every segment's start perturbed gives all those Jacobian columns: a
  Jacobian costs ``len(P) + 4`` replays however many segments there are.
* **Scaling.** Each parameter is fitted as ``z = P / s`` with ``s`` its base value (or, for a
  base value of 0, a tenth of the top of its slider range,
  :func:`rip_dash.params.suggested_range`), so every unknown is of order 1; the initial state
  as offsets from its estimate in 1e-3 rad and 0.1 rad/s. ``least_squares`` (trust-region
  reflective) runs with ``x_scale='jac'`` on top.
* **Bounds.** The physical range of each parameter (:data:`rip_dash.params.PARAM_INFO`:
  ``eta`` in ``[0, 1]``, inertias and lengths above 0, dampings and friction at least 0).
* **Jacobian.** Forward differences of the replay, step 1e-7 of each scaled unknown. With
  segments it is block-sparse; it is solved densely (exact trust-region steps) up to 6e6
  entries, and by LSMR beyond.
* **Coulomb friction.** ``Tc`` can be named, but Karnopp's switch makes the replay a
  non-smooth function of ``Tc`` (a stop moves by whole steps): in tests the fit of
  ``Tc`` with the other four stalled in local minima (errors of 5 to 50 %), a shorter
  ``horizon`` (1 s) helped only in part. Fit ``Tc`` with care and check the RMSE.
* **Confidence intervals.** From the Jacobian at the solution, ``cov = s^2 (J^T J)^-1``
  with ``s^2 = S / (2N - n)`` (N samples, n unknowns, the initial states included), each
  parameter's interval ``P +- t_0.975 sqrt(cov_ii)``. They assume independent residuals of
  equal variance: quantisation and noise nearly are; a model error is not, and then the
  intervals are too narrow. A singular ``J^T J`` (parameters the recording cannot tell
  apart, e.g. ``eta`` and ``Kt``, which enter only as their product) gives infinite
  intervals and a warning.

The API for a dashboard
-----------------------
:func:`identify` takes ``progress``, called after every iteration with a
:class:`FitProgress` (the iteration, the model runs so far, the current values and
RMSE), and ``cancel``, a callable polled before every model run (e.g.
``threading.Event().is_set``); when it returns True the fit stops with
:class:`FitCancelled`. The replay is compiled with ``nogil``, so a fit in a worker thread
leaves a server's other threads running. :func:`compare` (or :func:`replay` and :func:`rmse`)
overlays a recording on any plant without fitting, and :meth:`Identification.compare` on the
fitted one; :meth:`Identification.to_preset_json` is the preset file ``-o`` writes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from numba import njit
from scipy import sparse
from scipy.optimize import least_squares

from rip_dash.errors import RipDashError
from rip_dash.kernel import DIVERGENCE_RATE, RESYNC_EVERY
from rip_dash.model import FASTMATH, PlantCoefficients, linearize, model_id, rk4_step, stick_slip_step
from rip_dash.params import PARAM_INFO, ParamError, PlantParams, suggested_range
from rip_dash.recording import Recording

__all__ = [
    "FITTABLE",
    "Comparison",
    "FitCancelled",
    "FitProgress",
    "Identification",
    "IdentifyError",
    "check_fit_names",
    "compare",
    "default_horizon",
    "identify",
    "initial_state",
    "replay",
    "rmse",
    "segment_starts",
]

#: Parameters that are never fitted, and why.
_NOT_FITTED: dict[str, str] = {
    "g": "g is not fitted: gravity is known",
    "Vmax": "Vmax is not fitted: the replay applies the recorded voltage, so the limit never acts",
}
#: Parameters :func:`identify` can fit: every :class:`PlantParams` field but ``g`` and ``Vmax``.
FITTABLE: tuple[str, ...] = tuple(name for name in PARAM_INFO if name not in _NOT_FITTED)

_X0_NAMES = ("theta0", "alpha0", "theta_dot0", "alpha_dot0")
_X0_SCALE = np.array([1e-3, 1e-3, 0.1, 0.1])  # rad, rad, rad/s, rad/s: one unit of the fit
_X0_WINDOW = 0.02  # s of the recording's start whose quadratic fit starts x0
_UNIFORM_TOL = 2e-6  # s: a time base uniform to within this is taken as exactly uniform
_FD_STEP = 1e-7  # forward-difference step of the scaled unknowns
_BAD_RESIDUAL = 10.0  # rad: every residual of a trial plant that is not a plant (lp > L)
_POOR_FIT_RMSE = 0.3  # rad: an RMSE above this gets a warning (units? signs? model?)
_DENSE_MAX = 6_000_000  # entries of a segmented Jacobian solved densely (48 MB); above: sparse, LSMR


class IdentifyError(RipDashError):
    """An identification request is invalid (an unknown or unfittable parameter name...)."""


class FitCancelled(Exception):
    """The fit was stopped by its ``cancel`` callable."""


@dataclass(frozen=True, slots=True)
class FitProgress:
    """Where a running fit is, passed to the ``progress`` callable after each iteration.

    Attributes
    ----------
    iteration : int
        Jacobian evaluations so far (1 at the start point).
    evaluations : int
        Model runs (replays) so far.
    values : dict of str to float
        The current value of each fitted parameter, in its unit.
    rmse_theta, rmse_alpha : float
        RMSE of the current replay against the recording [rad].
    elapsed : float
        Seconds since the fit started.
    """

    iteration: int
    evaluations: int
    values: dict[str, float]
    rmse_theta: float
    rmse_alpha: float
    elapsed: float


@dataclass(frozen=True, slots=True)
class Identification:
    """The outcome of :func:`identify`.

    Attributes
    ----------
    names : tuple of str
        The fitted parameters, in the order asked.
    base, params : PlantParams
        The plant the fit started from, and the fitted plant (``base`` with the fitted values).
    std : dict of str to float
        Standard error of each fitted value, in its unit (``inf``: not identifiable).
    ci95 : dict of str to (float, float)
        95 % confidence interval of each fitted value.
    x0 : tuple of 4 float
        Initial state of the replay [rad, rad, rad/s, rad/s] (fitted unless ``x0_fitted`` is False).
    x0_fitted : bool
    horizon : float
        Replay horizon [s] (``inf``: the whole recording in one replay).
    segments : int
        Replays the recording was split into (each from its own fitted start).
    rmse_theta, rmse_alpha : float
        RMSE of the fitted replay against the recording [rad].
    model : str
    iterations, evaluations : int
        Jacobian evaluations and model runs.
    elapsed : float
        Seconds the fit took.
    message : str
        The optimiser's reason for stopping.
    warnings : tuple of str
    recording : str
        The recording's name; ``samples`` and ``duration`` [s] its size.
    segment_x0 : tuple of tuples of 4 float
        The start state of every replay segment (``x0`` is the first): with ``params``,
        ``horizon`` and ``model`` they reproduce the fitted replay (:meth:`compare`).
    """

    names: tuple[str, ...]
    base: PlantParams
    params: PlantParams
    std: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    x0: tuple[float, float, float, float]
    x0_fitted: bool
    horizon: float
    segments: int
    rmse_theta: float
    rmse_alpha: float
    model: str
    iterations: int
    evaluations: int
    elapsed: float
    message: str
    warnings: tuple[str, ...]
    recording: str
    samples: int
    duration: float
    segment_x0: tuple[tuple[float, float, float, float], ...] = ()

    @property
    def fitted(self) -> dict[str, float]:
        """Each fitted parameter's value, in its unit."""
        return {name: float(getattr(self.params, name)) for name in self.names}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping: ``fitted``, ``params`` (the whole set), ``rmse``, ``ci95``, ...

        ``fitted`` maps name to value, ``params`` is the fitted plant's
        :meth:`PlantParams.to_dict`, ``rmse`` has ``theta`` and ``alpha`` [rad]; ``ci95``
        maps name to ``[low, high]`` and ``std`` to the standard error.
        """
        return {
            "fitted": self.fitted,
            "params": self.params.to_dict(),
            "rmse": {"theta": self.rmse_theta, "alpha": self.rmse_alpha},
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "std": dict(self.std),
            "base": {name: _value(self.base, name) for name in self.names},
            "x0": dict(zip(_X0_NAMES, self.x0, strict=True)),
            "x0_fitted": self.x0_fitted,
            "horizon": self.horizon if math.isfinite(self.horizon) else None,
            "segments": self.segments,
            "model": self.model,
            "recording": {"name": self.recording, "samples": self.samples, "duration": self.duration},
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "elapsed": self.elapsed,
            "message": self.message,
            "warnings": list(self.warnings),
        }

    def to_preset(
        self, name: str, *, base_label: str = "", encoder_counts: int = 4096, when: datetime | None = None
    ) -> dict[str, Any]:
        """The fitted plant as a preset file's mapping (the format of ``rip_dash/data/presets``).

        :func:`rip_dash.params.load_preset`, ``--params`` and the dashboard's load read it. Its
        ``source`` says it was identified from which recording, when, and what the fit gave;
        ``model`` names the model it was fitted on (``--params`` simulates that model);
        ``identified`` holds :meth:`to_dict` but the parameters.

        Parameters
        ----------
        name : str
            The preset's name.
        base_label : str
            What the fit started from (a preset name or file), for the description.
        encoder_counts : int
            Encoder counts per revolution of the rig (the base preset's).
        when : datetime, optional
            When it was identified (default: now, UTC).
        """
        when = datetime.now(UTC) if when is None else when
        stamp = when.isoformat(timespec="seconds")
        names = ", ".join(self.names)
        start = f" starting from {base_label!r}" if base_label else ""
        gives = "; ".join(
            f"{k} = {v:.6g} {PARAM_INFO[k][0]} (95 % CI {lo:.6g} to {hi:.6g})"
            for k, v in self.fitted.items()
            for lo, hi in [self.ci95[k]]
        )
        info = self.to_dict()
        del info["params"]
        return {
            "name": name,
            "description": (
                f"Identified by rip-dash identify from the recording {self.recording!r} "
                f"({self.samples} samples, {self.duration:g} s) on the {self.model!r} model{start}: "
                f"fitted {names}."
            ),
            "encoder_counts": encoder_counts,
            "source": [
                {
                    "title": "rip-dash identify",
                    "document": f"recording {self.recording}",
                    "section": f"least-squares fit of {names} ({self.model} model), {stamp}",
                    "gives": f"{gives}; RMSE theta {self.rmse_theta:.3g} rad, "
                    f"alpha {self.rmse_alpha:.3g} rad",
                }
            ],
            "model": self.model,
            "identified": {"when": stamp, **info},
            "params": self.params.to_dict(),
        }

    def to_preset_json(
        self, name: str, *, base_label: str = "", encoder_counts: int = 4096, when: datetime | None = None
    ) -> str:
        """:meth:`to_preset` as the text of a JSON file (what ``rip-dash identify -o`` writes).

        Non-finite numbers (the infinite interval of a parameter the recording does not
        determine) are written as ``null``: JSON has no infinity.
        """
        preset = self.to_preset(name, base_label=base_label, encoder_counts=encoder_counts, when=when)
        return json.dumps(_json_ready(preset), indent=2, allow_nan=False) + "\n"

    def compare(self, recording: Recording) -> Comparison:
        """The fitted replay of ``recording`` and its RMSE (equal to :attr:`rmse_theta`, :attr:`rmse_alpha`).

        ``recording`` must be the one fitted (same samples); the replay restarts every
        :attr:`horizon` seconds from the fitted :attr:`segment_x0`.
        """
        if recording.n != self.samples or len(self.segment_x0) == 0:
            raise IdentifyError(
                f"{recording.name}: not the recording this fit was made on ({self.samples} samples)"
            )
        return compare(self.params, recording, x0=self.segment_x0, model=self.model, horizon=self.horizon)


def check_fit_names(names: str | Iterable[str]) -> tuple[str, ...]:
    """The parameter names to fit, checked: a comma-separated string or a sequence of names.

    Raises
    ------
    IdentifyError
        No name, an unknown name, ``g`` or ``Vmax`` (:data:`FITTABLE`), or a name twice.
    """
    if isinstance(names, str):
        names = [part.strip() for part in names.split(",")]
    try:
        out = tuple(names)
    except TypeError:
        raise IdentifyError("the parameters to fit must be names, e.g. Jeq,eta,Beq,Bp") from None
    out = tuple(n for n in out if n != "")
    if not out:
        raise IdentifyError(f"name at least one parameter to fit; fittable: {', '.join(FITTABLE)}")
    for n in out:
        if not isinstance(n, str):
            raise IdentifyError(f"parameter names must be strings, got {n!r}")
        if n in _NOT_FITTED:
            raise IdentifyError(_NOT_FITTED[n])
        if n not in PARAM_INFO:
            raise IdentifyError(f"unknown parameter {n!r} to fit; fittable: {', '.join(FITTABLE)}")
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise IdentifyError(f"parameter {dup[0]!r} is named twice in the parameters to fit")
    return out


# --- the open-loop replay -------------------------------------------------------------


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True)
def _replay_kernel(mid, pc, friction, X0, starts, h, nsub, u, X):
    """Integrate the plant driven by ``u`` held over sample intervals; write states to ``X``.

    The samples are split into segments beginning at the sample indices ``starts``; segment
    ``j`` starts from the state ``X0[j]``. Interval ``k`` (sample k to k + 1) takes ``nsub[k]``
    RK4 steps of ``h[k]`` [s] with ``u[k]`` [V] held; ``friction`` is ``Tc`` [N m] (Karnopp's
    step) or ``None`` (numba prunes the branch, as in the simulator's kernel). A state past
    ``DIVERGENCE_RATE`` or not finite ends its segment; the rest of the segment repeats the
    last good state (a large but finite misfit for the optimiser).
    """
    n = X.shape[0]
    nseg = starts.size
    for j in range(nseg):
        k0 = starts[j]
        k1 = starts[j + 1] if j + 1 < nseg else n
        th, al, thd, ald = X0[j, 0], X0[j, 1], X0[j, 2], X0[j, 3]
        X[k0, 0], X[k0, 1], X[k0, 2], X[k0, 3] = th, al, thd, ald
        s_al, c_al = math.sin(al), math.cos(al)
        for k in range(k0, k1 - 1):
            if (k - k0) % RESYNC_EVERY == 0:
                s_al, c_al = math.sin(al), math.cos(al)
            V = u[k]
            hk = h[k]
            for _ in range(nsub[k]):
                if friction is None:
                    dth, dal, s_al, c_al, thd, ald = rk4_step(mid, thd, ald, s_al, c_al, pc.K1 * V, hk, pc)
                else:
                    dth, dal, s_al, c_al, thd, ald = stick_slip_step(
                        mid, thd, ald, s_al, c_al, V, hk, pc, friction
                    )
                th += dth
                al += dal
            if (
                not (math.isfinite(th) and math.isfinite(al) and math.isfinite(thd) and math.isfinite(ald))
                or abs(thd) > DIVERGENCE_RATE
                or abs(ald) > DIVERGENCE_RATE
            ):
                for kk in range(k + 1, k1):
                    for i in range(4):
                        X[kk, i] = X[k, i]
                break
            X[k + 1, 0], X[k + 1, 1], X[k + 1, 2], X[k + 1, 3] = th, al, thd, ald


@dataclass(frozen=True, slots=True)
class _Steps:
    """The RK4 steps of each sample interval of a recording."""

    h: np.ndarray  # (N - 1,) step [s]
    nsub: np.ndarray  # (N - 1,) steps per interval


def _steps(recording: Recording, max_step: float) -> _Steps:
    dt = np.diff(recording.t)
    if np.ptp(dt) <= _UNIFORM_TOL:
        dt = np.full(dt.size, recording.duration / dt.size)
    nsub = np.maximum(1, np.ceil(dt / max_step - 1e-6)).astype(np.int64)
    if nsub.sum() > 10**8:
        raise IdentifyError(
            f"{recording.name}: {recording.duration:g} s in steps of at most {max_step:g} s is over "
            "10^8 integration steps; raise max_step"
        )
    return _Steps(h=dt / nsub, nsub=nsub)


def _check_model_and_step(model: str, max_step: float) -> int:
    try:
        mid = int(model_id(model))
    except RipDashError as exc:
        raise IdentifyError(str(exc)) from None
    if isinstance(max_step, bool) or not isinstance(max_step, int | float) or not 1e-6 <= max_step <= 0.1:
        raise IdentifyError(f"max_step must be a number of seconds in [1e-6, 0.1], got {max_step!r}")
    return mid


def _run(
    params: PlantParams, mid: int, X0: np.ndarray, starts: np.ndarray, steps: _Steps, u: np.ndarray
) -> np.ndarray:
    X = np.empty((u.size, 4))
    pc = PlantCoefficients.of(params)
    _replay_kernel(mid, pc, params.Tc if params.Tc > 0.0 else None, X0, starts, steps.h, steps.nsub, u, X)
    return X


def initial_state(recording: Recording, k: int = 0) -> np.ndarray:
    """An estimate of the state at ``t[k]`` from the 20 ms of the recording that follow it.

    A quadratic least-squares fit of each angle (alpha unwrapped) over the 20 ms from
    ``t[k]`` (at least 5 samples): its value and slope at ``t[k]``.

    Returns
    -------
    ndarray, shape (4,)
        ``[theta, alpha, theta_dot, alpha_dot]`` [rad, rad, rad/s, rad/s].
    """
    n = recording.n
    k = min(max(int(k), 0), n - 5)
    t = recording.t[k:] - recording.t[k]
    w = max(5, int(np.searchsorted(t, _X0_WINDOW, side="right")))
    tw = t[:w]
    x0 = np.empty(4)
    for i, angle in enumerate((recording.theta[k : k + w], np.unwrap(recording.alpha[k : k + w]))):
        _, c1, c0 = np.polyfit(tw, angle, 2)
        x0[i], x0[i + 2] = c0, c1
    return x0


def default_horizon(params: PlantParams, recording: Recording) -> float:
    """The replay horizon :func:`identify` uses by default [s] (module docstring).

    ``inf`` (one replay of the whole recording) unless the pendulum is ever in the upper half
    (``|alpha| < pi/2``); then ``3 / lambda``, with ``lambda`` [1/s] the unstable open-loop
    pole of the linearisation at upright: an error grows at most e^3 = 20 times in a segment.
    """
    if not np.any(np.abs(_wrap(np.asarray(recording.alpha))) < np.pi / 2):
        return math.inf
    A, _ = linearize(params)
    lam = float(np.max(np.linalg.eigvals(A).real))
    return 3.0 / lam if lam > 0 else math.inf


def segment_starts(recording: Recording, horizon: float) -> np.ndarray:
    """Sample indices at which the replay restarts: equal segments of at most ``horizon`` s."""
    if isinstance(horizon, bool) or not isinstance(horizon, int | float) or not horizon > 0:
        raise IdentifyError(f"horizon must be a positive number of seconds, got {horizon!r}")
    if horizon < 20 * recording.dt:
        raise IdentifyError(
            f"horizon must be at least 20 samples ({20 * recording.dt:g} s), got {horizon:g} s"
        )
    nseg = 1 if math.isinf(horizon) else max(1, math.ceil(recording.duration / horizon - 1e-9))
    return np.unique(
        np.searchsorted(recording.t, recording.t[0] + np.arange(nseg) * recording.duration / nseg)
    )


def replay(
    params: PlantParams,
    recording: Recording,
    x0: Sequence[float] | np.ndarray | None = None,
    *,
    model: str = "paper",
    max_step: float = 1e-3,
    horizon: float = math.inf,
) -> np.ndarray:
    """The model's states at the recording's sample times, driven open loop by its voltage.

    Parameters
    ----------
    params : PlantParams
        The plant.
    recording : Recording
        Its ``u[k]`` is held from ``t[k]`` to ``t[k+1]`` (not saturated: it is what was applied).
    x0 : array_like, shape (4,) or (segments, 4), optional
        State at the start of each segment [rad, rad, rad/s, rad/s] (default: estimated
        from the recording, :func:`initial_state`).
    model : {'paper', 'full'}
    max_step : float
        Longest RK4 step [s]; each sample interval is split into equal steps no longer.
    horizon : float
        Restart the replay every ``horizon`` seconds (:func:`segment_starts`); the default,
        ``inf``, replays the whole recording from its first state.

    Returns
    -------
    ndarray, shape (N, 4)
        ``[theta, alpha, theta_dot, alpha_dot]`` at each ``t[k]``. A segment that diverges
        (a rate beyond 200 rad/s) repeats its last good state to its end.
    """
    mid = _check_model_and_step(model, max_step)
    starts = segment_starts(recording, horizon)
    if x0 is None:
        X0 = np.array([initial_state(recording, k) for k in starts])
    else:
        try:
            X0 = np.array(x0, dtype=float).reshape(starts.size, 4)
        except (TypeError, ValueError):
            raise IdentifyError(
                f"x0 must be {starts.size} state(s) of 4 numbers [theta, alpha, theta_dot, alpha_dot]"
            ) from None
        if not np.all(np.isfinite(X0)):
            raise IdentifyError("x0 must be finite")
    return _run(params, mid, X0, starts, _steps(recording, max_step), np.asarray(recording.u))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def rmse(recording: Recording, X: np.ndarray) -> tuple[float, float]:
    """RMSE ``(theta, alpha)`` [rad] of replayed states ``X`` (N, 4) against the recording.

    The alpha error is wrapped to ``[-pi, pi)`` (module docstring).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] != recording.n or X.shape[1] < 2:
        raise IdentifyError(f"X must have shape ({recording.n}, 4), got {X.shape}")
    e_th = X[:, 0] - recording.theta
    e_al = _wrap(X[:, 1] - recording.alpha)
    return float(np.sqrt(np.mean(e_th**2))), float(np.sqrt(np.mean(e_al**2)))


@dataclass(frozen=True, slots=True, eq=False)
class Comparison:
    """A plant's open-loop replay of a recording, beside the recording (:func:`compare`).

    Attributes
    ----------
    X : ndarray, shape (N, 4)
        Replayed states at the recording's sample times [rad, rad, rad/s, rad/s].
    rmse_theta, rmse_alpha : float
        RMSE of the replayed angles against the recorded ones [rad] (:func:`rmse`).
    horizon : float
        Replay horizon [s] (``inf``: one replay of the whole recording).
    segments : int
        Replays the recording was split into, each from its own start state.
    model : str
    """

    X: np.ndarray
    rmse_theta: float
    rmse_alpha: float
    horizon: float
    segments: int
    model: str


def compare(
    params: PlantParams,
    recording: Recording,
    *,
    x0: Sequence[Any] | np.ndarray | None = None,
    model: str = "paper",
    horizon: float | None = None,
    max_step: float = 1e-3,
) -> Comparison:
    """Replay ``recording`` on ``params`` open loop and measure the misfit: sim against hardware.

    The model is driven by the recorded voltage from the recorded state (:func:`replay`);
    with the default ``horizon`` (:func:`default_horizon`, what :func:`identify` uses) a
    recording in which the pendulum is ever upright is replayed in segments, each from the
    recorded state at its start, since one open-loop replay of a balanced pendulum diverges.
    The RMSE is then the one :func:`identify` starts from.

    Parameters
    ----------
    params : PlantParams
    recording : Recording
    x0 : array_like, shape (4,) or (segments, 4), optional
        Start state of each segment (default: estimated from the recording, :func:`initial_state`).
    model : {'paper', 'full'}
    horizon : float, optional
        Replay horizon [s]; default :func:`default_horizon` of ``params``.
    max_step : float
        Longest RK4 step [s].

    Returns
    -------
    Comparison

    Raises
    ------
    IdentifyError
        A bad model, step, horizon or ``x0``.
    """
    if not isinstance(params, PlantParams):
        raise IdentifyError(f"params must be a PlantParams, got {type(params).__name__}")
    if not isinstance(recording, Recording):
        raise IdentifyError(f"recording must be a Recording, got {type(recording).__name__}")
    horizon = default_horizon(params, recording) if horizon is None else horizon
    X = replay(params, recording, x0=x0, model=model, max_step=max_step, horizon=horizon)
    rmse_theta, rmse_alpha = rmse(recording, X)
    return Comparison(
        X=X,
        rmse_theta=rmse_theta,
        rmse_alpha=rmse_alpha,
        horizon=float(horizon),
        segments=int(segment_starts(recording, horizon).size),
        model=model,
    )


def _json_ready(value: Any) -> Any:
    """Plain JSON values: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if hasattr(value, "tolist"):  # numpy array or scalar
        return _json_ready(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


# --- the fit -----------------------------------------------------------------------------


def _scale_and_bounds(base: PlantParams, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale ``s`` [unit], and lower and upper bounds of ``P / s``, of each fitted parameter."""
    s, lb, ub = np.empty(len(names)), np.empty(len(names)), np.empty(len(names))
    for i, name in enumerate(names):
        value = _value(base, name)
        scale = value if value > 0.0 else suggested_range(base, name)[1] / 10.0
        _, _, lo, hi, lo_incl = PARAM_INFO[name]
        if name == "lp" and "L" not in names:
            hi = min(hi, base.L)  # the centre of mass lies on the pendulum
        s[i] = scale
        lb[i] = lo / scale if lo_incl else (lo + 1e-6 * scale) / scale
        ub[i] = hi / scale
    return s, lb, ub


class _Problem:
    """Residuals and Jacobian of one fit, with progress reports and cancellation.

    The unknowns are ``z = [P / scale, (x0_j - x0_est_j) / _X0_SCALE for each segment j]``.
    Segments are independent given ``P``, so perturbing component ``i`` of every segment's
    start at once gives all their Jacobian columns from one replay: a Jacobian costs
    ``len(P) + 4`` replays whatever the number of segments.
    """

    def __init__(
        self,
        recording: Recording,
        base: PlantParams,
        names: tuple[str, ...],
        mid: int,
        steps: _Steps,
        starts: np.ndarray,
        fit_x0: bool,
        progress: Callable[[FitProgress], None] | None,
        cancel: Callable[[], bool] | None,
    ) -> None:
        self.recording, self.base, self.names, self.mid, self.steps = recording, base, names, mid, steps
        self.starts, self.fit_x0 = starts, fit_x0
        self.X0_est = np.array([initial_state(recording, k) for k in starts])
        self.progress, self.cancel = progress, cancel
        self.scale, lb, ub = _scale_and_bounds(base, names)
        self.np = len(names)
        nx = 4 * starts.size if fit_x0 else 0
        self.lb = np.concatenate([lb, np.full(nx, -np.inf)])
        self.ub = np.concatenate([ub, np.full(nx, np.inf)])
        self.u = np.asarray(recording.u)
        n = recording.n
        seg = np.zeros(n, dtype=np.int64)
        seg[starts[1:]] = 1
        self.seg_of = np.tile(np.cumsum(seg), 2)  # segment of each residual (theta rows, alpha rows)
        self.segmented = fit_x0 and starts.size > 1
        # dense and exact (SVD) while it fits in memory: LSMR took 8 times the iterations here
        self.sparse = self.segmented and 2 * n * (self.np + nx) > _DENSE_MAX
        self.evaluations = 0
        self.iterations = 0
        self.started = time.perf_counter()
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def start(self) -> np.ndarray:
        z = np.array([_value(self.base, n) for n in self.names]) / self.scale
        z = np.clip(z, self.lb[: self.np], self.ub[: self.np])
        return np.concatenate([z, np.zeros(self.lb.size - self.np)])

    def plant(self, z: np.ndarray) -> PlantParams:
        values = z[: self.np] * self.scale
        return self.base.replace(**{n: float(v) for n, v in zip(self.names, values, strict=True)})

    def X0(self, z: np.ndarray) -> np.ndarray:
        if not self.fit_x0:
            return self.X0_est
        return self.X0_est + z[self.np :].reshape(-1, 4) * _X0_SCALE

    def states(self, z: np.ndarray) -> np.ndarray:
        return _run(self.plant(z), self.mid, self.X0(z), self.starts, self.steps, self.u)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        if self.cancel is not None and self.cancel():
            raise FitCancelled("the fit was cancelled")
        self.evaluations += 1
        try:
            X = self.states(z)
        except ParamError:  # a trial that is no plant (lp > L while fitting both)
            r = np.full(2 * self.recording.n, _BAD_RESIDUAL)
        else:
            r = np.concatenate([X[:, 0] - self.recording.theta, _wrap(X[:, 1] - self.recording.alpha)])
        self._last = (z.copy(), r)
        return r

    def jacobian(self, z: np.ndarray) -> np.ndarray | sparse.csr_matrix:
        if self._last is not None and np.array_equal(self._last[0], z):
            r0 = self._last[1]
        else:
            r0 = self.residuals(z)
        self.iterations += 1
        self._report(z, r0)
        cols = [self._difference(z, r0, [j]) for j in range(self.np)]
        if self.fit_x0:  # component i of every segment's start at once
            nseg = self.starts.size
            cols += [self._difference(z, r0, self.np + 4 * np.arange(nseg) + i) for i in range(4)]
        self._last = (z.copy(), r0)
        D = np.column_stack(cols)  # (2N, np + 4)
        if not self.segmented:
            return D
        m = r0.size
        rows = np.repeat(np.arange(m), D.shape[1])
        idx = np.empty((m, D.shape[1]), dtype=np.int64)
        idx[:, : self.np] = np.arange(self.np)
        idx[:, self.np :] = self.np + 4 * self.seg_of[:, None] + np.arange(4)
        J = sparse.csr_matrix((D.ravel(), (rows, idx.ravel())), shape=(m, z.size))
        return J if self.sparse else J.toarray()

    def _difference(self, z: np.ndarray, r0: np.ndarray, js: Any) -> np.ndarray:
        """Forward difference of the residuals for a step in the unknowns ``js`` together."""
        js = np.atleast_1d(js)
        step = _FD_STEP * np.maximum(1.0, np.abs(z[js]))
        step = np.where(z[js] + step > self.ub[js], -step, step)
        zj = z.copy()
        zj[js] += step
        dr = self.residuals(zj) - r0
        if js.size == 1:
            return dr / step[0]
        return dr / step[self.seg_of]  # residual k belongs to segment seg_of[k] (steps may differ)

    def _report(self, z: np.ndarray, r: np.ndarray) -> None:
        if self.progress is None:
            return
        n = self.recording.n
        values = z[: self.np] * self.scale
        self.progress(
            FitProgress(
                iteration=self.iterations,
                evaluations=self.evaluations,
                values={k: float(v) for k, v in zip(self.names, values, strict=True)},
                rmse_theta=float(np.sqrt(np.mean(r[:n] ** 2))),
                rmse_alpha=float(np.sqrt(np.mean(r[n:] ** 2))),
                elapsed=time.perf_counter() - self.started,
            )
        )


def _value(params: PlantParams, name: str) -> float:
    """A parameter's value, an absent ``lp``/``Jp`` as the uniform rod's."""
    if name == "lp":
        return params.l_com
    if name == "Jp":
        return params.J_com
    return float(getattr(params, name))


def _covariance(J: Any, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``s^2 (J^T J)^-1`` by eigendecomposition (inf where singular), the null directions, the dof."""
    m, n = J.shape
    dof = max(m - n, 1)
    s2 = float(r @ r) / dof
    JtJ = J.T @ J
    JtJ = JtJ.toarray() if sparse.issparse(JtJ) else np.asarray(JtJ)
    d = np.sqrt(np.maximum(np.diag(JtJ), 1e-300))  # equilibrate, so the test of singularity is scale-free
    w, V = np.linalg.eigh(JtJ / np.outer(d, d))
    tiny = w <= max(w[-1], 0.0) * 1e-12
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, w))
    cov = (V * inv) @ V.T * s2 / np.outer(d, d)
    null = V[:, tiny].T
    if null.size:
        bad = np.any(np.abs(null) > 1e-6, axis=0)
        cov[bad, :] = np.inf
        cov[:, bad] = np.inf
    return cov, null, dof


def identify(
    recording: Recording,
    fit: str | Iterable[str],
    base: PlantParams | None = None,
    *,
    model: str = "paper",
    fit_x0: bool = True,
    max_step: float = 1e-3,
    horizon: float | None = None,
    max_iterations: int = 100,
    progress: Callable[[FitProgress], None] | None = None,
    cancel: Callable[[], bool] | None = None,
) -> Identification:
    """Fit plant parameters to a recording by nonlinear least squares (module docstring).

    Parameters
    ----------
    recording : Recording
        Time, angles and applied voltage (:mod:`rip_dash.recording`).
    fit : str or sequence of str
        The parameters to fit, e.g. ``"Jeq,eta,Beq,Bp"`` (:data:`FITTABLE`).
    base : PlantParams, optional
        The start of the fit, and every value not fitted (default: the ``paper`` preset).
    model : {'paper', 'full'}
        The nonlinear model replayed.
    fit_x0 : bool
        Fit the initial state too (default), or hold it at :func:`initial_state`.
    max_step : float
        Longest RK4 step of the replay [s].
    horizon : float, optional
        Restart the replay every ``horizon`` seconds from a fitted state (multiple shooting);
        ``inf`` replays the whole recording at once. Default :func:`default_horizon`: the
        whole recording unless the pendulum is ever upright, where an open-loop replay of a
        balanced pendulum diverges.
    max_iterations : int
        Most iterations (Jacobian evaluations) of the optimiser.
    progress : callable, optional
        ``progress(FitProgress)``, called after each Jacobian evaluation (in the fitting thread).
    cancel : callable, optional
        Polled before every model run; when it returns True the fit raises :class:`FitCancelled`.

    Returns
    -------
    Identification

    Raises
    ------
    IdentifyError
        A bad parameter name, model, step or iteration limit.
    FitCancelled
        ``cancel()`` returned True.
    """
    names = check_fit_names(fit)
    base = PlantParams() if base is None else base
    if not isinstance(base, PlantParams):
        raise IdentifyError(f"base must be a PlantParams, got {type(base).__name__}")
    if not isinstance(recording, Recording):
        raise IdentifyError(f"recording must be a Recording, got {type(recording).__name__}")
    mid = _check_model_and_step(model, max_step)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise IdentifyError(f"max_iterations must be a whole number >= 1, got {max_iterations!r}")
    steps = _steps(recording, max_step)
    horizon = default_horizon(base, recording) if horizon is None else horizon
    starts = segment_starts(recording, horizon)
    prob = _Problem(recording, base, names, mid, steps, starts, bool(fit_x0), progress, cancel)
    sol = least_squares(
        prob.residuals,
        prob.start(),
        jac=prob.jacobian,
        bounds=(prob.lb, prob.ub),
        method="trf",
        x_scale="jac",
        xtol=1e-10,
        ftol=1e-10,
        gtol=1e-10,
        max_nfev=max_iterations,
        tr_solver="lsmr" if prob.sparse else "exact",
    )
    z = sol.x
    r = prob.residuals(z)
    J = prob.jacobian(z)
    cov, null, dof = _covariance(J, r)
    params = prob.plant(z)
    n = recording.n
    rmse_theta = float(np.sqrt(np.mean(r[:n] ** 2)))
    rmse_alpha = float(np.sqrt(np.mean(r[n:] ** 2)))
    tq = _t_quantile(dof)
    std, ci = {}, {}
    for i, name in enumerate(names):
        sd = float(math.sqrt(cov[i, i]) * prob.scale[i]) if np.isfinite(cov[i, i]) else math.inf
        v = _value(params, name)
        std[name] = sd
        ci[name] = (v - tq * sd, v + tq * sd)
    warnings = _warnings(names, null, sol, rmse_theta, rmse_alpha, prob, z)
    return Identification(
        names=names,
        base=base,
        params=params,
        std=std,
        ci95=ci,
        x0=tuple(float(v) for v in prob.X0(z)[0]),
        horizon=float(horizon),
        segments=int(starts.size),
        x0_fitted=prob.fit_x0,
        rmse_theta=rmse_theta,
        rmse_alpha=rmse_alpha,
        model=model,
        iterations=prob.iterations,
        evaluations=prob.evaluations,
        elapsed=time.perf_counter() - prob.started,
        message=str(sol.message),
        warnings=warnings,
        recording=recording.name,
        samples=n,
        duration=recording.duration,
        segment_x0=tuple(tuple(float(v) for v in row) for row in prob.X0(z)),
    )


def _t_quantile(dof: int) -> float:
    """The 97.5 % quantile of Student's t with ``dof`` degrees of freedom."""
    if dof > 10_000:
        return 1.959963984540054  # the normal's, to 1e-4
    from scipy.stats import t as student_t  # scipy.stats takes a while to import

    return float(student_t.ppf(0.975, dof))


def _warnings(
    names: tuple[str, ...],
    null: np.ndarray,
    sol: Any,
    rmse_theta: float,
    rmse_alpha: float,
    prob: _Problem,
    z: np.ndarray,
) -> tuple[str, ...]:
    out = []
    all_names = names + (_X0_NAMES * prob.starts.size if prob.fit_x0 else ())
    for v in null:
        involved = list(dict.fromkeys(all_names[i] for i in np.flatnonzero(np.abs(v) > 1e-3)))
        out.append(
            "the recording does not determine "
            + (" and ".join(involved) if len(involved) > 1 else involved[0] if involved else "the fit")
            + " separately (singular Jacobian): their intervals are infinite; fit fewer of them"
        )
    if not sol.success or sol.status == 0:
        out.append(f"the optimiser stopped before converging: {sol.message}")
    at_bound = [names[i] for i in range(len(names)) if sol.active_mask[i] != 0]
    if at_bound:
        out.append(f"at a bound of its physical range: {', '.join(at_bound)}")
    if max(rmse_theta, rmse_alpha) > _POOR_FIT_RMSE:
        out.append(
            f"the fit leaves an RMSE of {max(rmse_theta, rmse_alpha):.3g} rad: check the units (rad, V), "
            "the signs (alpha = 0 upright) and the model"
        )
    return tuple(out)
