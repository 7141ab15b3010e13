"""State estimators from the measured angles, designed for the plant's ZOH model at ``ts``.

A rig measures ``y[k] = [theta, alpha]`` (the encoder angles [rad], ``C = [I 0]``) and its
state-feedback law needs ``x = [theta, alpha, theta_dot, alpha_dot]``. Every estimator here
is one discrete system from ``y[k]`` and the voltage applied to the plant ``u[k]`` to the
estimate at the same sample, ``x_hat[k]`` (it uses ``y[k]``: no sample of latency is added)::

    e[k+1]   = Ae e[k] + By y[k] + Bu u[k]
    x_hat[k] = Ce e[k] + Dy y[k]

chosen by :class:`~rip_dash.design.estimator_spec.EstimatorSpec` ``.name``:

* ``'derivative'`` -- the angles as measured and their filtered derivatives, per angle
  ``v[k] = beta v[k-1] + (1 - beta) (y[k] - y[k-1]) / ts`` with ``beta = exp(-wc ts)``,
  ``wc = 2 pi filter_hz``: exactly the discretisation of the kernel's ``measure`` (its
  ``VELOCITY_FILTER_WC``, 10 Hz, at the kernel's sample ``dt``). ``e = [theta[k-1],
  alpha[k-1], v_theta[k-1], v_alpha[k-1]]``; poles ``0, 0, beta, beta``. No model, no ``L``.
* ``'observer'`` -- a discrete Luenberger observer in the *current* form (below), its error
  poles ``z_obs = exp(speed s_cl ts)`` (``z_cl ** speed``) for the controller's continuous
  closed-loop poles ``s_cl``; the gain by :func:`place_observer`.
* ``'kalman'`` -- the steady-state Kalman filter, current form, for an input disturbance
  ``w[k]`` of variance ``Q = process_noise`` [V^2] (``x[k+1] = Phi x + Gamma (u + w)``) and
  measurement noise ``R = r I``, ``r = quantum^2 / 12 + noise^2`` [rad^2] per angle
  (``quantum = 2 pi / counts``, the uniform quantisation error's variance, plus the
  simulation's white noise). ``P`` solves the filter's DARE (:func:`dare_doubling`, numpy
  only); ``L`` and ``P`` are
  ``control.dlqe(Phi, Gamma, C, Q, R)``'s (the tests check it).
* ``'true'`` -- no estimator: the exact state, which only a simulation has. Its
  :class:`Estimator` has no realisation (:func:`rip_dash.design.compensator.compensator`
  refuses it).

The current form, for the observer and the Kalman filter: with ``e[k] = x_hat[k|k-1]`` the
prediction, ``x_hat[k] = e[k] + M (y[k] - C e[k])`` and ``e[k+1] = Phi x_hat[k] + Gamma u[k]``,
so ``Ae = Phi - L C``, ``By = L``, ``Bu = Gamma``, ``Ce = I - M C``, ``Dy = M`` with ``L = Phi M``.
Why current, not predictor (``x_hat[k] = e[k]``): the law then uses ``y[k]`` at sample ``k``,
as the simulated loop, the filtered derivative and a rig that samples and acts at once do; the
predictor form would add one sample of delay on the measurement path, a phase lag of
``omega ts`` at every frequency. Both have the same error poles, ``eig(Phi - L C)``, and the
same ``L`` (the predictor gain, as ``control.dlqe`` and ``place`` define it); ``M`` is the
gain on the innovation.

Only numpy at import; the ZOH model (:func:`~rip_dash.design.discrete.c2d_zoh`, whose module
imports scipy.linalg today) is loaded by the model-based designs that need it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rip_dash.design.estimator_spec import ESTIMATORS, EstimatorError, EstimatorSpec

__all__ = [
    "ESTIMATORS",
    "OBSERVABLE_TOL",
    "Estimator",
    "EstimatorError",
    "EstimatorSpec",
    "check_nyquist",
    "dare_doubling",
    "estimator",
    "measurement_variance",
    "observable",
    "observer_poles",
    "place_observer",
]

#: The measured outputs: y = [theta, alpha] = C x.
C_ANGLES = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
#: Smallest relative singular value of the (scaled) observability matrix of an observable pair.
OBSERVABLE_TOL = 1e-10


@dataclass(frozen=True, slots=True)
class Estimator:
    """A designed estimator: its gains, poles, noise covariances and realisation.

    Attributes
    ----------
    name : str
        One of :data:`ESTIMATORS`.
    ts : float
        Sample period [s].
    spec : EstimatorSpec
        The inputs it was designed from.
    poles : ndarray of complex
        Its poles in z, sorted (the error dynamics ``eig(Phi - L C)`` for the observer and
        the Kalman filter; ``0, 0, beta, beta`` for the derivative; none for ``'true'``).
    L : ndarray, shape (4, 2), or None
        Predictor-form gain ``[V/...]``: ``eig(Phi - L C)`` are the poles (observer, kalman).
    M : ndarray, shape (4, 2), or None
        Current-form gain on the innovation ``y[k] - C x_hat[k|k-1]``, ``L = Phi M``.
    Q : float or None
        Process-noise variance used [V^2] (kalman).
    R : ndarray, shape (2, 2), or None
        Measurement-noise covariance used [rad^2] (kalman: ``r I``).
    P : ndarray, shape (4, 4), or None
        Steady-state a priori error covariance ``E[(x - x_hat[k|k-1])(...)^T]`` (kalman;
        ``control.dlqe``'s ``P``).
    Ae, By, Bu, Ce, Dy : ndarray or None
        The realisation (module docstring): ``Ae`` (ne, ne), ``By`` (ne, 2), ``Bu`` (ne, 1),
        ``Ce`` (4, ne), ``Dy`` (4, 2); None for ``'true'``.
    states : tuple of str
        Names of the entries of ``e``, in order.
    """

    name: str
    ts: float
    spec: EstimatorSpec
    poles: np.ndarray
    L: np.ndarray | None = None
    M: np.ndarray | None = None
    Q: float | None = None
    R: np.ndarray | None = None
    P: np.ndarray | None = None
    Ae: np.ndarray | None = None
    By: np.ndarray | None = None
    Bu: np.ndarray | None = None
    Ce: np.ndarray | None = None
    Dy: np.ndarray | None = None
    states: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("poles", "L", "M", "R", "P", "Ae", "By", "Bu", "Ce", "Dy"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False  # immutable, as the frozen record holding it

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: name, ``ts``, the inputs, ``L``, ``M``, poles (``[re, im]`` pairs in z),
        the covariances ``Q``, ``R``, ``P`` (None where the estimator has none)."""

        def matrix(a: np.ndarray | None) -> list[list[float]] | None:
            return None if a is None else [[float(v) for v in row] for row in a]

        return {
            "name": self.name,
            "ts": self.ts,
            **self.spec.to_dict(),
            "L": matrix(self.L),
            "M": matrix(self.M),
            "poles_z": [[float(p.real), float(p.imag)] for p in self.poles],
            "Q": self.Q,
            "R": matrix(self.R),
            "P": matrix(self.P),
            "states": list(self.states),
        }

    def initial_state(self, y0: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """The ``e[0]`` whose estimate at the first sample, with ``y[0] = y0``, is ``x0``.

        ``x0`` defaults to ``[y0, 0, 0]`` (at rest); its angles should equal ``y0``. For the
        derivative ``e[0] = [y0, v0 / beta]`` (so the first ``v`` is ``v0``; the kernel and the
        firmware start every estimator at the default, at rest); for the observer and the Kalman filter
        ``e[0] = x0`` (then ``x_hat[0] = x0 + M (y0 - C x0) = x0``).

        Raises
        ------
        EstimatorError
            For ``'true'``, which has no state.
        """
        if self.Ae is None:
            raise EstimatorError("the 'true' estimator has no state: the simulation gives it the exact one")
        y0 = np.asarray(y0, dtype=float).reshape(2)
        x0 = np.concatenate([y0, [0.0, 0.0]]) if x0 is None else np.asarray(x0, dtype=float).reshape(4)
        if self.name == "derivative":
            beta = math.exp(-self.spec.wc * self.ts)
            return np.concatenate([y0, x0[2:] / beta])
        return x0.copy()


def measurement_variance(counts: int | None, noise_std: float) -> float:
    """Variance of one measured angle [rad^2]: ``quantum^2 / 12 + noise_std^2``.

    Parameters
    ----------
    counts : int or None
        Encoder counts per revolution (``quantum = 2 pi / counts``); None: not quantised.
    noise_std : float
        Standard deviation of the white noise on each angle [rad], >= 0.

    Raises
    ------
    EstimatorError
        A negative or non-finite ``noise_std``, or ``counts < 2``.
    """
    noise_std = _finite("noise_std", noise_std)
    if noise_std < 0:
        raise EstimatorError(f"measurement noise must be >= 0 rad, got {noise_std:g}")
    if counts is None:
        return noise_std**2
    if isinstance(counts, bool) or not isinstance(counts, int | np.integer) or counts < 2:
        raise EstimatorError(f"counts must be a whole number >= 2, got {counts!r}")
    quantum = 2.0 * math.pi / int(counts)
    return quantum**2 / 12.0 + noise_std**2


def check_nyquist(poles_s: np.ndarray, ts: float) -> None:
    """Refuse a sample period at or above the Nyquist limit of the closed-loop poles.

    Every pole's natural frequency ``|s|`` [rad/s] must be below the Nyquist frequency
    ``pi / ts``: a loop sampled more slowly cannot hold the closed loop it was designed for.

    Raises
    ------
    EstimatorError
        ``ts >= pi / max |s|``.
    """
    poles_s = np.asarray(poles_s, dtype=complex).ravel()
    if poles_s.size == 0:
        return
    wmax = float(np.max(np.abs(poles_s)))
    if wmax * ts >= math.pi:
        raise EstimatorError(
            f"sample period ts = {ts:g} s is above the Nyquist limit of the closed-loop poles "
            f"(|s| up to {wmax:.4g} rad/s): need ts < pi / {wmax:.4g} = {math.pi / wmax:.4g} s"
        )


def observer_poles(poles_s: np.ndarray, speed: float, ts: float) -> np.ndarray:
    """The observer's poles in z: ``exp(speed s ts)`` for each closed-loop pole ``s``, sorted.

    That is ``z_cl ** speed`` with ``z_cl = exp(s ts)``: the s-plane poles ``speed`` times
    further out. Real poles stay real and conjugate pairs stay conjugate (exactly, so the
    placed gain is real).

    Raises
    ------
    EstimatorError
        When ``speed |Im s| ts >= pi``: the faster poles alias past the Nyquist frequency
        (they would not be ``speed`` times faster).
    """
    poles_s = np.asarray(poles_s, dtype=complex).ravel()
    fast = speed * poles_s
    wd = float(np.max(np.abs(fast.imag))) if fast.size else 0.0
    if wd * ts >= math.pi:
        raise EstimatorError(
            f"observer poles {speed:g} times faster oscillate at {wd:.4g} rad/s, above the Nyquist "
            f"frequency pi / ts = {math.pi / ts:.4g} rad/s: lower observer_speed or ts"
        )
    z = np.exp(fast * ts)
    real = np.abs(poles_s.imag) == 0.0
    z[real] = z[real].real
    return np.sort_complex(z)


def observable(Phi: np.ndarray, C: np.ndarray, tol: float = OBSERVABLE_TOL) -> bool:
    """Whether ``(Phi, C)`` is observable: the observability matrix has full rank.

    The matrix ``[C; C Phi; ...; C Phi^(n-1)]`` has its columns scaled to unit norm (so a
    state's units do not matter) and its smallest singular value, relative to its largest,
    must exceed ``tol``.
    """
    n = Phi.shape[0]
    blocks, row = [], C
    for _ in range(n):
        blocks.append(row)
        row = row @ Phi
    O = np.vstack(blocks)  # the observability matrix
    norms = np.linalg.norm(O, axis=0)
    if np.any(norms == 0.0) or not np.all(np.isfinite(O)):
        return False
    s = np.linalg.svd(O / norms, compute_uv=False)
    return bool(s[-1] > tol * s[0])


def _pairs(poles: np.ndarray) -> list[np.ndarray]:
    """The poles grouped into real quadratics: conjugate pairs, then the reals two by two."""
    poles = np.sort_complex(np.asarray(poles, dtype=complex))
    upper = [p for p in poles if p.imag > 0]
    reals = [p.real for p in poles if p.imag == 0]
    groups = [np.array([p, p.conjugate()]) for p in upper]
    groups += [np.array(reals[i : i + 2], dtype=complex) for i in range(0, len(reals), 2)]
    return groups


def _companion(roots: np.ndarray) -> np.ndarray:
    """Controllable-canonical companion matrix of the real polynomial with these roots."""
    c = np.poly(roots).real
    m = c.size - 1
    F = np.zeros((m, m))
    if m > 1:
        F[:-1, 1:] = np.eye(m - 1)
    F[-1, :] = -c[:0:-1]
    return F


def place_observer(Phi: np.ndarray, C: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Observer gain ``L`` with ``eig(Phi - L C) = poles``, for two (or more) outputs.

    The Sylvester-equation method of pole placement (Bhattacharyya & de Souza, *Pole
    assignment via Sylvester's equation*, Systems & Control Letters 1(4), 1982), for the
    observer: pick ``F`` with the wanted eigenvalues and ``H`` with ``(F, H)`` controllable,
    solve ``T Phi - F T = H C`` for ``T``; then ``T (Phi - L C) T^-1 = F`` with
    ``L = T^-1 H``. Here ``F`` is block diagonal, one controllable-canonical companion
    block per real quadratic of the poles (conjugate pairs, then the real poles two by two),
    and each block is driven by one output in turn (``H`` has a 1 in the last row of block
    ``i``, column ``i mod p``): the observer-canonical choice, in which output ``i`` corrects
    its own block of error modes. ``T`` is nonsingular for an observable ``(Phi, C)``
    whose poles are not the observer's (generically); when a choice gives a singular ``T``
    the outputs are assigned to the blocks the other way round. The Sylvester equation is
    solved as one Kronecker-product linear system (16 unknowns here), numpy only.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
    C : ndarray, shape (p, n)
    poles : array_like of complex, shape (n,)
        Real or in conjugate pairs.

    Returns
    -------
    ndarray, shape (n, p)

    Raises
    ------
    EstimatorError
        When no ``T`` is well conditioned (the pair is unobservable, or a pole of the
        observer is one of ``Phi``'s).
    """
    n, p = Phi.shape[0], C.shape[0]
    groups = _pairs(poles)
    if sum(g.size for g in groups) != n:
        raise EstimatorError(f"need {n} observer poles, real or in conjugate pairs")
    F = np.zeros((n, n))
    i = 0
    for g in groups:
        F[i : i + g.size, i : i + g.size] = _companion(g)
        i += g.size
    eye = np.eye(n)
    # vec(T Phi - F T) = (Phi^T kron I - I kron F) vec(T), column-major vec
    S = np.kron(Phi.T, eye) - np.kron(eye, F)
    best: tuple[float, np.ndarray] | None = None
    for shift in range(p):
        H = np.zeros((n, p))
        i = 0
        for j, g in enumerate(groups):
            i += g.size
            H[i - 1, (j + shift) % p] = 1.0
        try:
            T = np.linalg.solve(S, (H @ C).reshape(-1, order="F")).reshape(n, n, order="F")
        except np.linalg.LinAlgError:
            continue
        cond = np.linalg.cond(T)
        if np.isfinite(cond) and (best is None or cond < best[0]):
            best = (cond, np.linalg.solve(T, H))
    if best is None or best[0] > 1e12:
        raise EstimatorError(
            "observer poles cannot be placed: the plant is not observable from the angles, "
            "or an observer pole is one of the plant's own"
        )
    return best[1]


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise EstimatorError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise EstimatorError(f"{name} must be finite, got {value!r}")
    return v


def estimator(
    spec: EstimatorSpec,
    A: np.ndarray,
    B: np.ndarray,
    ts: float,
    poles_s: np.ndarray,
    *,
    counts: int | None = None,
    noise_std: float = 0.0,
) -> Estimator:
    """Design the estimator ``spec.name`` for the plant ``x' = A x + B u`` sampled at ``ts``.

    Parameters
    ----------
    spec : EstimatorSpec
    A : ndarray, shape (4, 4)
        Continuous state matrix on ``x = [theta, alpha, theta_dot, alpha_dot]`` [1/s, ...].
    B : ndarray, shape (4, 1)
        Input matrix [rad/(s^2 V)].
    ts : float
        Sample period [s], > 0: the estimator's model is the ZOH discretisation
        (:func:`~rip_dash.design.discrete.c2d_zoh`) at ``ts``.
    poles_s : array_like of complex, shape (4,)
        The continuous closed-loop poles of the controller it serves [1/s]: checked
        against the Nyquist limit (:func:`check_nyquist`), and the observer's poles are
        ``speed`` times faster (:func:`observer_poles`).
    counts : int, optional
        Encoder counts per revolution of the quantised angles; None: not quantised.
    noise_std : float
        The simulation's measurement-noise standard deviation per angle [rad], >= 0.

    Returns
    -------
    Estimator

    Raises
    ------
    EstimatorError
        A sample period above the Nyquist limit, a filter cutoff above the Nyquist
        frequency, an unobservable plant (observer, kalman), negative noise or no
        measurement noise at all (kalman: its ``R`` must be positive).
    """
    if not isinstance(spec, EstimatorSpec):
        raise EstimatorError(f"expected an EstimatorSpec, got {type(spec).__name__}")
    ts = _finite("ts", ts)
    if ts <= 0:
        raise EstimatorError(f"ts must be > 0 s, got {ts:g}")
    check_nyquist(poles_s, ts)
    if spec.name == "true":
        return Estimator(name="true", ts=ts, spec=spec, poles=np.zeros(0, dtype=complex))
    if spec.name == "derivative":
        return _derivative(spec, ts)
    from rip_dash.design.discrete import c2d_zoh

    A = np.asarray(A, dtype=float)
    Phi, Gamma = c2d_zoh(A, np.asarray(B, dtype=float).reshape(A.shape[0], 1), ts)
    C = C_ANGLES
    if not (np.all(np.isfinite(Phi)) and observable(Phi, C)):
        raise EstimatorError(f"{spec.name}: the plant's state is not observable from the angles theta, alpha")
    if spec.name == "observer":
        poles = observer_poles(poles_s, spec.observer_speed, ts)
        L = place_observer(Phi, C, poles)
        return _current_form(spec, ts, Phi, Gamma, L, poles=poles)
    return _kalman(spec, ts, Phi, Gamma, measurement_variance(counts, noise_std))


def _derivative(spec: EstimatorSpec, ts: float) -> Estimator:
    """The filtered derivative (module docstring) as an estimator realisation."""
    if spec.filter_hz * ts >= 0.5:
        raise EstimatorError(
            f"derivative filter at {spec.filter_hz:g} Hz is at or above the Nyquist frequency "
            f"1 / (2 ts) = {0.5 / ts:g} Hz"
        )
    beta = math.exp(-spec.wc * ts)
    g = (1.0 - beta) / ts
    I2 = np.eye(2)
    rates = np.hstack([-g * I2, beta * I2])  # v[k] = beta v[k-1] + g (y[k] - y[k-1])
    Ae = np.vstack([np.zeros((2, 4)), rates])
    By = np.vstack([I2, g * I2])
    return Estimator(
        name="derivative",
        ts=ts,
        spec=spec,
        poles=np.sort_complex(np.array([0.0, 0.0, beta, beta], dtype=complex)),
        Ae=Ae,
        By=By,
        Bu=np.zeros((4, 1)),
        Ce=Ae.copy(),
        Dy=np.vstack([I2, g * I2]),
        states=("theta[k-1]", "alpha[k-1]", "v_theta[k-1]", "v_alpha[k-1]"),
    )


def _current_form(
    spec: EstimatorSpec,
    ts: float,
    Phi: np.ndarray,
    Gamma: np.ndarray,
    L: np.ndarray,
    *,
    poles: np.ndarray | None = None,
    Q: float | None = None,
    R: np.ndarray | None = None,
    P: np.ndarray | None = None,
) -> Estimator:
    """The current-form realisation of a predictor gain ``L`` (module docstring).

    ``poles`` are the requested ones (observer) or, None, ``eig(Phi - L C)``.
    """
    C = C_ANGLES
    M = np.linalg.solve(Phi, L)  # Phi = expm(A ts) is never singular
    Ae = Phi - L @ C
    if poles is None:
        poles = np.sort_complex(np.linalg.eigvals(Ae))
    return Estimator(
        name=spec.name,
        ts=ts,
        spec=spec,
        poles=np.asarray(poles, dtype=complex),
        L=L,
        M=M,
        Ae=Ae,
        By=L.copy(),
        Bu=Gamma.copy(),
        Ce=np.eye(4) - M @ C,
        Dy=M,
        states=("theta_pred", "alpha_pred", "theta_dot_pred", "alpha_dot_pred"),
        Q=Q,
        R=R,
        P=P,
    )


def dare_doubling(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, maxit: int = 64) -> np.ndarray:
    """Stabilising ``X`` of ``X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q``, numpy only.

    The structure-preserving doubling algorithm, :func:`rip_dash.design.numeric.sda` (Chu,
    Fan & Lin, Linear Algebra Appl. 396, 2005, its discrete form). Its ``H_k`` converges
    quadratically to ``X`` (the error falls like ``rho^(2^k)``, ``rho`` the
    closed loop's spectral radius: 12 iterations at 1 ms, 16 at ``rho = 0.9996``). ``W`` is
    never singular (``G, H >= 0``). Here for the filter's DARE, whose pencil is badly scaled
    (``R`` is ``1e-7 rad^2`` for a 2048-count encoder): the QZ solver
    (:func:`rip_dash.design.discrete.dare`) fails on it, and this agrees with
    ``control.dlqe`` (scipy's balanced solver) to 1e-9 relative over the grid of
    ``tests/test_estimators.py``.

    Raises
    ------
    EstimatorError
        If it has not converged after ``maxit`` doublings (no stabilising solution).
    """
    from rip_dash.design.numeric import sda

    X = sda(A, B @ np.linalg.solve(R, B.T), Q, max_iter=maxit)
    if X is not None:
        return X
    raise EstimatorError(
        "kalman: the filter Riccati equation has no stabilising solution "
        "(a mode the disturbance reaches is not seen by the angles)"
    )


def _kalman(spec: EstimatorSpec, ts: float, Phi: np.ndarray, Gamma: np.ndarray, r: float) -> Estimator:
    """The steady-state Kalman filter: the filter DARE, dual of the LQR's (module docstring)."""
    if r <= 0:
        raise EstimatorError(
            "kalman needs measurement noise: quantised angles (counts) or a noise std > 0, "
            "else its measurement covariance R is 0"
        )
    C = C_ANGLES
    q = spec.process_noise
    R = r * np.eye(2)
    P = dare_doubling(Phi.T, C.T, q * (Gamma @ Gamma.T), R)
    L = Phi @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    if not (np.all(np.isfinite(L)) and np.max(np.abs(np.linalg.eigvals(Phi - L @ C))) < 1.0):
        raise EstimatorError("kalman: the filter Riccati equation has no stabilising solution")
    return _current_form(spec, ts, Phi, Gamma, L, Q=q, R=R, P=P)
