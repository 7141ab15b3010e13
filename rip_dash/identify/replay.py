"""The open-loop replay of a recording through the compiled model (:func:`replay`,
:func:`compare`), its segments and initial states, and the error of the identification.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from rip_dash.errors import RipDashError
from rip_dash.plant.model import FASTMATH, PlantCoefficients, linearize, model_id
from rip_dash.plant.params import PlantParams
from rip_dash.recording import Recording
from rip_dash.sim.angles import wrap_array
from rip_dash.sim.kernel import DIVERGENCE_RATE, RESYNC_EVERY, integrate

__all__ = [
    "Comparison",
    "IdentifyError",
    "Steps",
    "check_model_and_step",
    "compare",
    "default_horizon",
    "initial_state",
    "replay",
    "rmse",
    "run_segments",
    "sample_steps",
    "segment_starts",
]


class IdentifyError(RipDashError):
    """An identification request is invalid (an unknown or unfittable parameter name...)."""


_X0_WINDOW = 0.02  # s of the recording's start whose quadratic fit starts x0
_UNIFORM_TOL = 2e-6  # s: a time base uniform to within this is taken as exactly uniform


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True)
def _replay_kernel(mid, pc, friction, X0, starts, h, nsub, u, X):
    """Integrate the plant driven by ``u`` held over sample intervals; write states to ``X``.

    The samples are split into segments beginning at the sample indices ``starts``; segment
    ``j`` starts from the state ``X0[j]``. Interval ``k`` (sample k to k + 1) takes ``nsub[k]``
    RK4 steps of ``h[k]`` [s] with ``u[k]`` [V] held, the simulator's own sample period
    (:func:`rip_dash.sim.kernel.integrate`); ``friction`` is ``Tc`` [N m] (Karnopp's step) or
    ``None`` (numba prunes the branch, as in the simulator's kernel). A state past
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
            th, al, thd, ald, s_al, c_al = integrate(
                mid, th, al, thd, ald, s_al, c_al, u[k], h[k], nsub[k], pc, friction
            )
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
class Steps:
    """The RK4 steps of each sample interval of a recording."""

    h: np.ndarray  # (N - 1,) step [s]
    nsub: np.ndarray  # (N - 1,) steps per interval


def sample_steps(recording: Recording, max_step: float) -> Steps:
    dt = np.diff(recording.t)
    if np.ptp(dt) <= _UNIFORM_TOL:
        dt = np.full(dt.size, recording.duration / dt.size)
    nsub = np.maximum(1, np.ceil(dt / max_step - 1e-6)).astype(np.int64)
    if nsub.sum() > 10**8:
        raise IdentifyError(
            f"{recording.name}: {recording.duration:g} s in steps of at most {max_step:g} s is over "
            "10^8 integration steps; raise max_step"
        )
    return Steps(h=dt / nsub, nsub=nsub)


def check_model_and_step(model: str, max_step: float) -> int:
    try:
        mid = int(model_id(model))
    except RipDashError as exc:
        raise IdentifyError(str(exc)) from None
    if isinstance(max_step, bool) or not isinstance(max_step, int | float) or not 1e-6 <= max_step <= 0.1:
        raise IdentifyError(f"max_step must be a number of seconds in [1e-6, 0.1], got {max_step!r}")
    return mid


def run_segments(
    params: PlantParams, mid: int, X0: np.ndarray, starts: np.ndarray, steps: Steps, u: np.ndarray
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
    if not np.any(np.abs(wrap_array(np.asarray(recording.alpha))) < np.pi / 2):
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
    mid = check_model_and_step(model, max_step)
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
    return run_segments(params, mid, X0, starts, sample_steps(recording, max_step), np.asarray(recording.u))


def rmse(recording: Recording, X: np.ndarray) -> tuple[float, float]:
    """RMSE ``(theta, alpha)`` [rad] of replayed states ``X`` (N, 4) against the recording.

    The alpha error is wrapped to ``(-pi, pi]`` (:func:`rip_dash.sim.angles.wrap_array`).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] != recording.n or X.shape[1] < 2:
        raise IdentifyError(f"X must have shape ({recording.n}, 4), got {X.shape}")
    e_th = X[:, 0] - recording.theta
    e_al = wrap_array(X[:, 1] - recording.alpha)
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
