"""The least-squares fit of plant parameters to a recording (:func:`identify`; the method
and its decisions are in the package's docstring, :mod:`rip_dash.identify`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from rip_dash.identify.replay import (
    IdentifyError,
    Steps,
    check_model_and_step,
    default_horizon,
    initial_state,
    run_segments,
    sample_steps,
    segment_starts,
)
from rip_dash.identify.result import (
    X0_NAMES,
    FitCancelled,
    FitProgress,
    Identification,
    check_fit_names,
    param_value,
)
from rip_dash.plant.params import PARAM_INFO, ParamError, PlantParams, suggested_range
from rip_dash.recording import Recording
from rip_dash.sim.angles import wrap_array

__all__ = ["identify"]

_X0_SCALE = np.array([1e-3, 1e-3, 0.1, 0.1])  # rad, rad, rad/s, rad/s: one unit of the fit
_FD_STEP = 1e-7  # forward-difference step of the scaled unknowns
_BAD_RESIDUAL = 10.0  # rad: every residual of a trial plant that is not a plant (lp > L)
_POOR_FIT_RMSE = 0.3  # rad: an RMSE above this gets a warning (units? signs? model?)
_DENSE_MAX = 6_000_000  # entries of a segmented Jacobian solved densely (48 MB); above: sparse, LSMR


def _scale_and_bounds(base: PlantParams, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale ``s`` [unit], and lower and upper bounds of ``P / s``, of each fitted parameter."""
    s, lb, ub = np.empty(len(names)), np.empty(len(names)), np.empty(len(names))
    for i, name in enumerate(names):
        value = param_value(base, name)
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
        steps: Steps,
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
        z = np.array([param_value(self.base, n) for n in self.names]) / self.scale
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
        return run_segments(self.plant(z), self.mid, self.X0(z), self.starts, self.steps, self.u)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        if self.cancel is not None and self.cancel():
            raise FitCancelled("the fit was cancelled")
        self.evaluations += 1
        try:
            X = self.states(z)
        except ParamError:  # a trial that is no plant (lp > L while fitting both)
            r = np.full(2 * self.recording.n, _BAD_RESIDUAL)
        else:
            r = np.concatenate([X[:, 0] - self.recording.theta, wrap_array(X[:, 1] - self.recording.alpha)])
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
    mid = _check_inputs(recording, base, model, max_step, max_iterations)
    steps = sample_steps(recording, max_step)
    horizon = default_horizon(base, recording) if horizon is None else horizon
    starts = segment_starts(recording, horizon)
    prob = _Problem(recording, base, names, mid, steps, starts, bool(fit_x0), progress, cancel)
    sol = _solve(prob, max_iterations)
    return _identification(prob, sol, model, float(horizon))


def _check_inputs(
    recording: Recording, base: PlantParams, model: str, max_step: float, max_iterations: int
) -> int:
    """:func:`identify`'s arguments checked; the model's id."""
    if not isinstance(base, PlantParams):
        raise IdentifyError(f"base must be a PlantParams, got {type(base).__name__}")
    if not isinstance(recording, Recording):
        raise IdentifyError(f"recording must be a Recording, got {type(recording).__name__}")
    mid = check_model_and_step(model, max_step)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise IdentifyError(f"max_iterations must be a whole number >= 1, got {max_iterations!r}")
    return mid


def _solve(prob: _Problem, max_iterations: int) -> Any:
    """SciPy's trust-region least squares on the problem, from its start (the optimiser's result)."""
    return least_squares(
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


def _identification(prob: _Problem, sol: Any, model: str, horizon: float) -> Identification:
    """The fit's result: the parameters, their standard deviations and 95 % intervals, the fit's quality."""
    names, recording = prob.names, prob.recording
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
        v = param_value(params, name)
        std[name] = sd
        ci[name] = (v - tq * sd, v + tq * sd)
    warnings = _warnings(names, null, sol, rmse_theta, rmse_alpha, prob, z)
    return Identification(
        names=names,
        base=prob.base,
        params=params,
        std=std,
        ci95=ci,
        x0=tuple(float(v) for v in prob.X0(z)[0]),
        horizon=horizon,
        segments=int(prob.starts.size),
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
    all_names = names + (X0_NAMES * prob.starts.size if prob.fit_x0 else ())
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
