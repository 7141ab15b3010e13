"""Discrete state feedback at the rig's sample period ``ts_fb``, optionally with delay.

* :func:`c2d_zoh` -- the zero-order-hold discretisation (one matrix exponential);
* :func:`c2d_delay` -- the ZOH model, augmented by ``delay_samples`` samples of
  measurement-to-actuation delay;
* :func:`dare`, :func:`dlqr` -- the discrete LQR (discrete Riccati equation: doubling
  and Newton on numpy, the generalised Schur method of ``scipy.linalg`` as the fallback);
* :func:`dfsf` -- the discrete FSF: the continuous poles mapped by ``z = exp(s T)``,
  Ackermann on the ZOH model in delta form;
* :func:`discrete_designs` -- both, for one :class:`DesignSpec` (:func:`discrete_lqr` the
  LQR's weights).

Each hand-written step cites its figure against python-control from
``benchmarks/bench_discrete.py``; the tests compare each with python-control.
"""

from __future__ import annotations

import numpy as np

from rip_dash.design.numeric import expm, solve_dare
from rip_dash.design.results import DiscreteDesigns, StateFeedback
from rip_dash.design.spec import DesignError, DesignSpec
from rip_dash.design.statefbk import acker, sorted_eigvals


def c2d_zoh(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: one matrix exponential of ``[[A, B], [0, 0]] ts``.

    ``expm([[A, B], [0, 0]] ts) = [[Phi, Gamma], [0, I]]`` with ``Phi = exp(A ts)`` and
    ``Gamma = integral_0^ts exp(A s) ds B``, what ``control.c2d(sys, ts, 'zoh')`` computes
    (through ``scipy.signal.cont2discrete``, the same exponential); the tests compare the
    two to 1e-10 relative.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Continuous state matrix ``x' = A x + B u`` [1/s, ...].
    B : ndarray, shape (n, m)
        Input matrix.
    ts : float
        Sample period [s], > 0.

    Returns
    -------
    Phi : ndarray, shape (n, n)
    Gamma : ndarray, shape (n, m)
        ``x[k+1] = Phi x[k] + Gamma u[k]`` with ``u`` held over each sample.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    # hand-written, not control.c2d: importing python-control takes 2.5 s (benchmarks/bench_startup.py)
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * ts)  # numpy only: scipy.linalg takes 0.41 s to import (bench_startup.py)
    return E[:n, :n], E[:n, n:]


def c2d_delay(A: np.ndarray, B: np.ndarray, ts: float, delay: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The ZOH model at ``ts``, augmented by ``delay`` samples of input delay.

    With ``Phi, Gamma`` the ZOH discretisation (:func:`c2d_zoh`) and a voltage computed at
    sample ``k`` applied from sample ``k + d`` on, the state
    ``x_a[k] = [x[k], u[k-d], ..., u[k-1]]`` (the voltages commanded and not yet applied,
    oldest first) obeys ``x_a[k+1] = Ad x_a[k] + Bd u[k]`` with::

        Ad = [[Phi, Gamma, 0, ..., 0],     Bd = [[0], ..., [0], [1]]
              [0,   0,     1, ..., 0],
              ...          (a shift register of the d voltages)
              [0,   0,     0, ..., 0]]

    For ``delay = 0`` it is ``(Phi, Gamma)``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    ts : float
        Sample period [s].
    delay : int
        Samples of delay, >= 0.

    Returns
    -------
    Ad : ndarray, shape (n + delay, n + delay)
    Bd : ndarray, shape (n + delay, 1)
    """
    n, d = A.shape[0], int(delay)
    Phi, Gamma = c2d_zoh(A, B, ts)  # 0.02 ms vs control.c2d 0.27 ms (benchmarks/bench_discrete.py)
    if d == 0:
        return Phi, Gamma
    Ad = np.zeros((n + d, n + d))
    Ad[:n, :n] = Phi
    Ad[:n, n : n + 1] = Gamma
    Ad[n : n + d - 1, n + 1 : n + d] = np.eye(d - 1)
    Bd = np.zeros((n + d, 1))
    Bd[-1, 0] = 1.0
    return Ad, Bd


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilising solution ``P`` of ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``.

    The structure-preserving doubling algorithm refined by Newton steps
    (:func:`~rip_dash.design.numeric.solve_dare`, numpy only); where that fails, the
    generalised Schur method (:func:`dare_qz`, which also tells an unstabilisable plant).
    The tests compare both with ``scipy.linalg.solve_discrete_are``.

    Raises
    ------
    DesignError
        When the pencil has eigenvalues on the unit circle, i.e. when ``(A, B)`` is not
        stabilisable or ``(A, Q)`` not detectable.
    """
    P = solve_dare(A, B, Q, R)  # numpy only: scipy.linalg takes 0.41 s to import (bench_startup.py)
    return dare_qz(A, B, Q, R) if P is None else P


def dare_qz(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """:func:`dare` by the generalised Schur method (``scipy.linalg``, imported here: 0.41 s).

    Pappas, Laub & Sandell (IEEE TAC 25(4), 1980): order the QZ form of the symplectic
    pencil ``[[A, 0], [-Q, I]] - z [[I, G], [0, A^T]]``, ``G = B R^-1 B^T``, with its
    eigenvalues inside the unit circle first; their deflating subspace ``[U11; U21]`` gives
    ``P = U21 U11^-1``. ``A`` may be singular (a delay's shift register): the pencil then
    has eigenvalues at 0 and infinity, which QZ handles. (``scipy.linalg.solve_discrete_are``,
    which ``control.dlqr`` calls, does the same after balancing the pencil.)

    Raises
    ------
    DesignError
        When the pencil has eigenvalues on the unit circle.
    """
    import scipy.linalg  # the fallback only: 0.41 s to import (benchmarks/bench_startup.py)

    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    Z, In = np.zeros((n, n)), np.eye(n)
    H = np.block([[A, Z], [-Q, In]])
    J = np.block([[In, G], [Z, A.T]])
    _, _, alpha, beta, _, U = scipy.linalg.ordqz(H, J, sort="iuc", output="real")
    inside = np.abs(alpha) < (1.0 - 1e-10) * np.abs(beta)  # |z| < 1, z = alpha / beta
    if int(np.count_nonzero(inside)) != n or not np.all(inside[:n]):
        raise DesignError(
            "discrete LQR failed: no stabilising solution (the sampled plant is not stabilisable, "
            "or a mode that needs control has no weight in Q)"
        )
    U11, U21 = U[:n, :n], U[n:, :n]
    P = np.linalg.solve(U11.T, U21.T).T
    return 0.5 * (P + P.T)


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float | np.ndarray) -> StateFeedback:
    """Discrete LQR: ``K = (R + B^T P B)^-1 B^T P A`` with ``P`` the stabilising DARE solution.

    Minimises ``J = sum_k x[k]^T Q x[k] + u[k]^T R u[k]`` on ``x[k+1] = A x[k] + B u[k]``
    (a discrete model: :func:`c2d_delay`), as ``control.dlqr(A, B, Q, R)`` does. With the
    continuous design's ``Q`` and ``R`` on the ZOH model at ``T`` the gain tends to the
    continuous LQR gain as ``T -> 0`` (the sum is ``1/T`` times a Riemann sum of the
    continuous cost, and scaling a cost does not change its minimiser).

    Returns
    -------
    StateFeedback
        ``K`` and the closed-loop poles in z (eigenvalues of ``A - B K``, sorted).

    Raises
    ------
    DesignError
        When the Riccati equation has no stabilising solution.
    """
    R = np.atleast_2d(np.asarray(R, dtype=float))
    # numpy DARE: 1.2 ms vs control.dlqr 5.6 ms, 0.22 x (bench_discrete.py, load average 15; was QZ 0.08 x)
    P = dare(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A).ravel()
    poles = sorted_eigvals(A - B @ K[None, :])
    if not np.all(np.isfinite(K)) or np.max(np.abs(poles)) >= 1.0:
        raise DesignError("discrete LQR failed: no stabilising solution (is (A, Q) detectable?)")
    return StateFeedback(K=K, poles=poles)


def dfsf(Ad: np.ndarray, Bd: np.ndarray, poles_s: np.ndarray, ts: float) -> StateFeedback:
    """Discrete full state feedback: the continuous poles mapped by ``z = exp(s T)``.

    The requested poles in z are ``exp(p ts)`` for each continuous pole ``p`` and, for
    the delay states of an augmented model (:func:`c2d_delay`), ``z = 0`` (deadbeat);
    the gain is Ackermann's (:func:`acker`) on the delta-operator form of ``(Ad, Bd)``,
    ``((Ad - I) / T, Bd / T)`` with the poles ``(z - 1) / T``: the same gain, since
    ``Ad - Bd K = I + T ((Ad - I) / T - (Bd / T) K)``, but as well conditioned as the
    continuous problem as ``T -> 0`` (Middleton & Goodwin, *Digital Control and
    Estimation: A Unified Approach*, 1990), where in z the poles crowd towards 1. Measured
    at ``T = 0.1 ms``: Ackermann in z is off by 3.7e-4 (relative) from the gain that
    ``scipy.signal.place_poles`` and the delta form agree on. Where the delta form fails
    (four deadbeat poles at ``-1/T`` and a 20 ms period), Ackermann in z is used.

    Parameters
    ----------
    Ad, Bd : ndarray
        The discrete model, possibly augmented (``n >= len(poles_s)`` states).
    poles_s : array_like of complex
        Continuous closed-loop poles [1/s].
    ts : float
        Sample period [s].

    Returns
    -------
    StateFeedback
        ``K``, the closed-loop poles in z and the requested ones.
    """
    poles_s = np.asarray(poles_s, dtype=complex).ravel()
    extra = Ad.shape[0] - poles_s.size
    requested = np.concatenate([np.exp(poles_s * ts), np.zeros(max(extra, 0), dtype=complex)])
    eye = np.eye(Ad.shape[0])
    try:
        K = acker((Ad - eye) / ts, Bd / ts, (requested - 1.0) / ts)
    except DesignError:
        K = acker(Ad, Bd, requested)
    return StateFeedback(
        K=K, poles=sorted_eigvals(Ad - Bd @ K[None, :]), requested=np.sort_complex(requested)
    )


def discrete_designs(
    A: np.ndarray, B: np.ndarray, spec: DesignSpec, fsf_poles: np.ndarray
) -> DiscreteDesigns:
    """FSF and LQR in discrete time at ``spec.ts_fb`` with ``spec.delay_samples`` of delay.

    The LQR weights the plant state by ``spec.q`` (the delay states not at all) and the
    input by ``spec.R``; the FSF maps ``fsf_poles`` (the continuous FSF's) by ``exp(s T)``.
    """
    ts, d = spec.ts_fb, spec.delay_samples
    Ad, Bd = c2d_delay(A, B, ts, d)
    return DiscreteDesigns(
        ts=ts, delay=d, Ad=Ad, Bd=Bd, fsf=dfsf(Ad, Bd, fsf_poles, ts), lqr=discrete_lqr(Ad, Bd, spec)
    )


def discrete_lqr(Ad: np.ndarray, Bd: np.ndarray, spec: DesignSpec) -> StateFeedback:
    """:func:`dlqr` of the model of :func:`c2d_delay` with the weights of ``spec``.

    The plant state (the first ``len(spec.q)`` states) is weighted by ``diag(spec.q)``, the
    delay states not at all, the input by ``spec.R``.
    """
    n = len(spec.q)
    Qa = np.zeros(Ad.shape)
    Qa[:n, :n] = np.diag(spec.q)
    return dlqr(Ad, Bd, Qa, spec.R)
