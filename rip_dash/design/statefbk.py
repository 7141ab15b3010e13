"""Continuous full state feedback on the linearisation at upright.

Every design uses the control law ``u = -K x`` on ``x = [theta, alpha, theta_dot,
alpha_dot]`` and reports its closed-loop poles:

* :func:`acker` / :func:`fsf` -- full state feedback by Ackermann's formula,
  ``K = [0 ... 0 1] Mc^-1 phi_d(A)`` (:func:`ackermann_gain`), with the ITAE prototype poles of
  the paper's Fig. 5 scaled by ``omega0`` (:func:`itae_poles`) or any poles;
  :func:`controllable` is the scale-invariant PBH test it falls back on;
* :func:`lqr` -- the linear quadratic regulator from ``Q = diag(q)``, ``R``, with
  :func:`care` the hand-written continuous Riccati solver (its figure against
  ``control.lqr`` is in a comment, from ``benchmarks/bench_design.py``).

Ackermann's formula is hand-written (:func:`acker`), not ``control.acker``: importing
python-control 0.10.2 takes 2.5 s (it imports matplotlib.pyplot and scipy.signal), 2.5 times
the whole ``rip-dash design`` budget (``benchmarks/bench_startup.py``). The tests check it
against ``control.acker`` to 1e-9 relative.
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash.design.numeric import solve_care
from rip_dash.design.results import StateFeedback
from rip_dash.design.spec import DesignError, DesignSpec, finite_number

CONTROLLABLE_TOL = 1e-10  # balanced PBH test: smallest relative singular value (see controllable)


#: ITAE prototype characteristic polynomials of the paper's Fig. 5, as the
#: coefficients of ``omega0^k`` from ``s^n`` down to ``s^0`` (these are the
#: Graham & Lathrop ITAE forms for zero velocity error, which the paper uses).
ITAE_TABLE: dict[int, tuple[float, ...]] = {
    2: (1.0, 3.2, 1.0),
    3: (1.0, 1.75, 3.25, 1.0),
    4: (1.0, 2.41, 4.93, 5.14, 1.0),
    5: (1.0, 2.19, 6.50, 6.30, 5.24, 1.0),
    6: (1.0, 6.12, 13.42, 17.16, 14.14, 6.76, 1.0),
}


def itae_poles(order: int, omega0: float) -> np.ndarray:
    """Roots of the ITAE prototype of the paper's Fig. 5, scaled by omega0.

    Parameters
    ----------
    order : int
        2 to 6.
    omega0 : float
        Natural frequency [rad/s], > 0.

    Returns
    -------
    ndarray of complex, shape (order,)
        Sorted poles [1/s].
    """
    if order not in ITAE_TABLE:
        raise DesignError(f"ITAE order must be one of {sorted(ITAE_TABLE)}, got {order}")
    omega0 = finite_number("omega0", omega0)
    if omega0 <= 0:
        raise DesignError(f"omega0 must be > 0 rad/s, got {omega0:g}")
    coeffs = np.array(ITAE_TABLE[order]) * omega0 ** np.arange(order + 1)
    return np.sort_complex(np.roots(coeffs))


def _char_poly_from_poles(poles: np.ndarray, n: int) -> np.ndarray:
    poles = np.asarray(poles, dtype=complex).ravel()
    if poles.size != n:
        raise DesignError(f"need exactly {n} poles for this plant, got {poles.size}")
    coeffs = np.poly(poles)
    if np.max(np.abs(coeffs.imag)) > 1e-9 * max(1.0, np.max(np.abs(coeffs.real))):
        raise DesignError("complex poles must come in conjugate pairs")
    return coeffs.real


def controllable(A: np.ndarray, B: np.ndarray, tol: float = CONTROLLABLE_TOL) -> bool:
    """Whether ``(A, B)`` is controllable, by a PBH test insensitive to units and scaling.

    ``A`` is balanced by a diagonal similarity (``scipy.linalg.matrix_balance``, so a state
    measured in other units gives the same test), ``B`` is transformed alike and scaled to
    the norm of the balanced ``A`` (so the input's unit does not matter either), and for
    every eigenvalue ``lam`` the smallest singular value of ``[A - lam I, B]`` must exceed
    ``tol`` times its largest (Popov-Belevitch-Hautus). The rank of the controllability
    matrix ``[B, AB, A^2 B, A^3 B]`` is not used: its columns grow like the eigenvalues'
    powers, so a stiff plant (``Rm = 1e-3`` ohm: poles at -3.6e4 and +-6.6 rad/s) looks
    rank-deficient to it (singular-value ratio 4e-19) though it is controllable (3.5e-7 here).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    tol : float
        Relative tolerance.

    Returns
    -------
    bool
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return False
    n = A.shape[0]
    import scipy.linalg  # 0.41 s to import (benchmarks/bench_startup.py): only where Ackermann failed

    Ab, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    Bb = B / scale[:, None]
    nb, na = np.linalg.norm(Bb, 2), np.linalg.norm(Ab, 2)
    if nb == 0.0:
        return False
    Bb = Bb * (max(na, 1.0) / nb)
    for lam in np.linalg.eigvals(Ab):
        sv = np.linalg.svd(np.hstack([Ab - lam * np.eye(n), Bb]), compute_uv=False)
        if not sv[-1] > tol * sv[0]:
            return False
    return True


def ackermann_gain(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Ackermann's formula ``K = [0 ... 0 1] Mc^-1 phi_d(A)`` for a single-input plant.

    ``Mc = [B, A B, ..., A^(n-1) B]`` is the controllability matrix and ``phi_d`` the
    monic polynomial with roots ``poles``, evaluated at ``A`` by Horner's rule. The same
    steps as ``control.acker`` (python-control 0.10.2), including its rank test of ``Mc``,
    without importing python-control (2.5 s) on the command line's path.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix [1/s, ...].
    B : ndarray, shape (n, 1)
        Input matrix.
    poles : array_like of complex, shape (n,)
        Requested closed-loop poles [1/s], complex ones in conjugate pairs.

    Returns
    -------
    ndarray, shape (n,)
        Gain ``K`` of ``u = -K x``.

    Raises
    ------
    ValueError
        If ``B`` has more than one column (Ackermann's formula is for one input).
    numpy.linalg.LinAlgError
        If ``Mc`` is rank-deficient to numpy's default tolerance (``control.acker`` raises
        ``ValueError("System not reachable")`` there).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if B.shape[1] != 1:
        raise ValueError(f"Ackermann's formula needs a single input, got B of shape {B.shape}")
    Mc = np.empty((n, n))
    col = B[:, 0]
    for k in range(n):
        Mc[:, k] = col
        col = A @ col
    if np.linalg.matrix_rank(Mc) != n:
        raise np.linalg.LinAlgError("the controllability matrix is rank-deficient")
    phi = np.poly(np.asarray(poles, dtype=complex).ravel()).real
    phi_A = np.zeros((n, n))
    for c in phi:  # Horner: phi_d(A) = (((A + c1 I) A + c2 I) A + ...) + cn I
        phi_A = phi_A @ A
        phi_A[np.diag_indices(n)] += c
    return np.linalg.solve(Mc, phi_A)[-1, :]


def acker(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Full state feedback placing ``poles``, by Ackermann's formula (:func:`ackermann_gain`).

    Where Ackermann's formula is too ill-conditioned for the plant (its controllability
    matrix is, for a stiff plant: :func:`controllable`), the same unique single-input gain
    comes from ``scipy.signal.place_poles`` (distinct poles only); either way the
    closed-loop poles are checked against the requested ones.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix [1/s, ...].
    B : ndarray, shape (n, 1)
        Input matrix.
    poles : array_like of complex, shape (n,)
        Requested closed-loop poles [1/s], complex ones in conjugate pairs.

    Returns
    -------
    ndarray, shape (n,)
        Gain ``K`` of ``u = -K x``.

    Raises
    ------
    DesignError
        Wrong number of poles, non-conjugate poles, an uncontrollable plant, or a pole
        placement that cannot be computed accurately for this plant.
    """
    n = A.shape[0]
    _char_poly_from_poles(poles, n)
    poles = np.asarray(poles, dtype=complex).ravel()
    try:  # hand-written, not control.acker: importing python-control takes 2.5 s (bench_startup.py)
        K = ackermann_gain(A, B, poles)
    except (ValueError, np.linalg.LinAlgError):  # Mc rank-deficient or singular
        K = np.full(n, np.nan)
    if not _placed(A, B, K, poles):  # placed poles prove controllability; else test it
        if not controllable(A, B):
            raise DesignError(
                "the plant is not controllable, or numerically too close to it "
                "(PBH test on the balanced model)"
            )
        import scipy.signal  # 1 s to import: only for the rare plant Ackermann fails on

        try:
            K = np.asarray(scipy.signal.place_poles(A, B, poles).gain_matrix, dtype=float).ravel()
        except (ValueError, np.linalg.LinAlgError):
            K = np.full(n, np.nan)
        if not _placed(A, B, K, poles):
            raise DesignError(
                "pole placement is numerically ill-conditioned for this plant and these poles "
                "(the closed loop would not have the requested poles)"
            )
    return K


def _placed(A: np.ndarray, B: np.ndarray, K: np.ndarray, poles: np.ndarray, rtol: float = 1e-6) -> bool:
    """Whether ``A - B K`` has the requested poles: its characteristic polynomial's, to ``rtol``.

    The coefficients are compared, not the roots: a pole requested ``m`` times (the
    deadbeat delay states of :func:`dfsf`) moves by ``eps^(1/m)`` under rounding, as any
    Jordan block's eigenvalue does, while the coefficients, symmetric functions of the
    roots, move by ``eps``. Coefficient ``k`` (of ``s^(n-k)``) is compared to
    ``rtol C(n, k) rho^k``, ``rho = max(1, max |pole|)``, the size it has for n roots of
    modulus ``rho``.
    """
    if not np.all(np.isfinite(K)):
        return False
    n = poles.size
    # np.poly does the same in 0.1 ms per pair, with checks these arrays do not need
    got, want = _poly(np.linalg.eigvals(A - B @ K[None, :])), _poly(poles)
    rho = max(1.0, float(np.max(np.abs(poles))))
    scale = np.array([math.comb(n, k) * rho**k for k in range(n + 1)])
    return bool(np.all(np.abs(got - want) <= rtol * scale))


def _poly(roots: np.ndarray) -> np.ndarray:
    """Real coefficients of the monic polynomial with these roots (conjugate pairs)."""
    c = np.zeros(roots.size + 1, dtype=complex)
    c[0] = 1.0
    for k, r in enumerate(roots):
        c[1 : k + 2] -= r * c[: k + 1]
    return c.real


def fsf(A: np.ndarray, B: np.ndarray, spec: DesignSpec) -> StateFeedback:
    """Full state feedback: ITAE poles at ``spec.omega0`` unless ``spec.poles``."""
    n = A.shape[0]
    requested = (
        np.asarray(spec.poles, dtype=complex) if spec.poles is not None else itae_poles(n, spec.omega0)
    )
    K = acker(A, B, requested)
    return StateFeedback(K=K, poles=sorted_eigvals(A - B @ K[None, :]), requested=np.sort_complex(requested))


def care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilising solution ``P`` of ``A^T P + P A - P B R^-1 B^T P + Q = 0``.

    The sign function of the Hamiltonian ``[[A, -G], [-Q, -A^T]]``, ``G = B R^-1 B^T``,
    refined by Newton steps (:func:`~rip_dash.design.numeric.solve_care`, numpy only);
    where that fails, Laub's Schur method (:func:`care_schur`, which also tells an
    unstabilisable plant). The tests compare both with ``scipy.linalg.solve_continuous_are``.

    Raises
    ------
    DesignError
        When the Hamiltonian has eigenvalues on the imaginary axis, i.e. when
        ``(A, B)`` is not stabilisable or ``(A, Q)`` not detectable.
    """
    P = solve_care(A, B, Q, R)  # numpy only: scipy.linalg takes 0.41 s to import (bench_startup.py)
    return care_schur(A, B, Q, R) if P is None else P


def care_schur(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """:func:`care` by Laub's Schur method (``scipy.linalg``, imported here: 0.41 s).

    Order the real Schur form of the Hamiltonian ``[[A, -B R^-1 B^T], [-Q, -A^T]]`` with
    its stable eigenvalues first; their invariant subspace ``[U11; U21]`` gives
    ``P = U21 U11^-1``. (What ``scipy.linalg.solve_continuous_are``, which ``control.lqr``
    calls, does too, without its balancing overhead.)

    Raises
    ------
    DesignError
        When the Hamiltonian has eigenvalues on the imaginary axis.
    """
    import scipy.linalg  # the fallback only: 0.41 s to import (benchmarks/bench_startup.py)

    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    H = np.block([[A, -G], [-Q, -A.T]])
    scale = max(1.0, float(np.max(np.abs(H))))
    _, U, sdim = scipy.linalg.schur(H, output="real", sort=lambda re, im: re < -1e-10 * scale)
    if sdim != n:
        raise DesignError(
            "LQR failed: no stabilising solution (the plant is not stabilisable, or a mode that "
            "needs control has no weight in Q)"
        )
    U11, U21 = U[:n, :n], U[n:, :n]
    P = np.linalg.solve(U11.T, U21.T).T
    return 0.5 * (P + P.T)


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float | np.ndarray) -> StateFeedback:
    """Continuous LQR: ``K = R^-1 B^T P`` with ``P`` the stabilising ARE solution.

    Minimises ``J = integral of x^T Q x + u^T R u dt`` (the paper's eq. 21).

    Raises
    ------
    DesignError
        When the Riccati equation has no stabilising solution.
    """
    R = np.atleast_2d(np.asarray(R, dtype=float))
    # numpy CARE: 0.43 ms vs control.lqr 5.5 ms (bench_design.py, load average 15; Schur was 0.41 ms)
    P = care(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P).ravel()
    poles = sorted_eigvals(A - B @ K[None, :])
    if not np.all(np.isfinite(K)) or np.max(poles.real) >= 0:
        raise DesignError("LQR failed: no stabilising solution (is (A, Q) detectable?)")
    return StateFeedback(K=K, poles=poles)


def sorted_eigvals(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of a square matrix, sorted by real part, then imaginary part.

    Parameters
    ----------
    M : ndarray, shape (n, n)
        E.g. a closed loop ``A - B K`` [1/s] or ``Ad - Bd K`` [-].

    Returns
    -------
    ndarray of complex, shape (n,)
    """
    return np.sort_complex(np.linalg.eigvals(M))
