"""Numpy-only dense solvers for the designs: the matrix exponential and the two Riccati equations.

The command line's designs would otherwise import ``scipy.linalg`` (``expm``, ``schur``,
``ordqz``) for about a millisecond of numerics: that import takes 0.41 s of the 1.8 s
``rip-dash simulate`` took (0.26 s of it scipy's array_api_compat; ``python -X importtime``).

* :func:`expm` -- Higham's scaling and squaring with Padé approximants of degree 3 to 13
  (SIAM J. Matrix Anal. Appl. 26(4), 2005), what ``scipy.linalg.expm`` refines;
* :func:`solve_care` -- the stabilising solution of the continuous algebraic Riccati
  equation by the matrix sign function of the Hamiltonian (Roberts 1971, with Byers'
  determinant scaling), refined by Newton (Kleinman) steps;
* :func:`solve_dare` -- the stabilising solution of the discrete one by the
  structure-preserving doubling algorithm (Chu, Fan & Lin, Linear Algebra Appl. 396,
  2005), refined by Newton (Hewer) steps.

The Riccati solvers return ``None`` where their iteration does not converge, or its
answer does not solve the equation to the accepted residual or does not stabilise: the
caller then falls back on the Schur methods of ``scipy.linalg``, which also tell an
unstabilisable plant from an ill-conditioned one. The tests compare all three with
``scipy.linalg`` and python-control.
"""

from __future__ import annotations

import numpy as np

#: Padé coefficients ``b_0 .. b_m`` of ``exp`` (Higham 2005, eq. 2.2 ff.), by degree m.
_PADE: dict[int, tuple[float, ...]] = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (
        17643225600.0,
        8821612800.0,
        2075673600.0,
        302702400.0,
        30270240.0,
        2162160.0,
        110880.0,
        3960.0,
        90.0,
        1.0,
    ),
    13: (
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ),
}
#: Largest 1-norm for which the degree-m approximant is accurate to double precision
#: (Higham 2005, Table 2.3): ``theta_m``.
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1, 9: 2.097847961257068e0}
_THETA13 = 5.371920351148152

#: Relative residual below which a Riccati solution is accepted (the Schur methods reach
#: 1e-15 to 1e-13 on the presets; the Newton steps bring these solvers there too).
RICCATI_RTOL = 1e-10
_STOP = 1e-14  # Newton stops at this relative residual (the rounding's, about n eps)
_NEWTON_STEPS = 4


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Padé approximant (Higham 2005).

    The degree (3, 5, 7, 9 or 13) is the lowest accurate to double precision for the
    1-norm of ``M``; above ``theta_13`` the matrix is scaled by ``2^-s`` and the result
    squared ``s`` times.

    Parameters
    ----------
    M : ndarray, shape (n, n)
        Real square matrix (e.g. ``A ts`` [-]).

    Returns
    -------
    ndarray, shape (n, n)
        ``exp(M)``.
    """
    A = np.asarray(M, dtype=float)
    n = A.shape[0]
    norm = float(np.linalg.norm(A, 1)) if n else 0.0
    if not np.isfinite(norm):
        return np.full_like(A, np.nan)
    for m, theta in _THETA.items():
        if norm <= theta:
            U, V = _pade_low(A, m)
            return np.linalg.solve(V - U, V + U)
    s = max(0, int(np.ceil(np.log2(norm / _THETA13))))
    A = A * 2.0**-s  # a power of two: exact
    U, V = _pade13(A)
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E


def _pade_low(A: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Odd and even parts ``U, V`` of the degree-m Padé numerator, m <= 9."""
    b = _PADE[m]
    eye = np.eye(A.shape[0])
    A2 = A @ A
    power = eye
    u, v = b[1] * eye, b[0] * eye
    for k in range(2, m + 1, 2):
        power = power @ A2
        u = u + b[k + 1] * power
        v = v + b[k] * power
    return A @ u, v


def _pade13(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``U, V`` of the degree-13 approximant, in Higham's six-product form."""
    b = _PADE[13]
    eye = np.eye(A.shape[0])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    return U, V


def solve_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilising ``P`` of ``A^T P + P A - P B R^-1 B^T P + Q = 0``, or None.

    The stable invariant subspace ``[I; P]`` of the Hamiltonian ``H = [[A, -G], [-Q, -A^T]]``,
    ``G = B R^-1 B^T``, from its eigenvectors (``numpy.linalg.eig``), or where they are ill-conditioned (a
    defective eigenvalue) from its sign function ``W`` (Newton's iteration
    ``Z <- (Z / c + c Z^-1) / 2``, ``c = |det Z|^(1/2n)``: ``W`` is ``-I`` on that subspace,
    so ``[W12; W22 + I] P = -[W11 + I; W21]``), then Newton (Kleinman) steps
    ``Ac^T X + X Ac = -res(P)``, ``Ac = A - B K``, ``K = R^-1 B^T P``, ``P <- P + X`` (the
    Lyapunov equation by its Kronecker form, ``n^2`` unknowns) until the residual is that
    of the rounding. The residual is formed with ``K`` (``P B`` first), not ``P G P``: with
    the plant's two nearly equal input columns ``P G`` loses the cancellation in ``P B``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    Q : ndarray, shape (n, n)
        Symmetric positive semi-definite.
    R : ndarray, shape (m, m)
        Symmetric positive definite.

    Returns
    -------
    ndarray, shape (n, n) or None
        Symmetric ``P``; None if neither start refines to a residual below
        :data:`RICCATI_RTOL` (relative) with ``A - B K`` stable.
    """
    G = B @ np.linalg.solve(R, B.T)
    H = np.block([[A, -G], [-Q, -A.T]])
    for start in (_care_eig, _care_sign):
        try:
            with np.errstate(all="ignore"):  # a singular Hamiltonian (not stabilisable) diverges
                P = start(H)
            P = None if P is None else _care_newton(A, B, Q, R, P)
        except np.linalg.LinAlgError:
            P = None
        if P is not None:
            return P
    return None


def _care_eig(H: np.ndarray) -> np.ndarray | None:
    """``P = V21 V11^-1`` from the eigenvectors of the stable eigenvalues of ``H``."""
    n = H.shape[0] // 2
    lam, V = np.linalg.eig(H)
    stable = lam.real < 0.0
    if np.count_nonzero(stable) != n:
        return None
    V = V[:, stable]
    return _symmetric(np.linalg.solve(V[:n].T, V[n:].T).T.real)


def _care_sign(H: np.ndarray) -> np.ndarray | None:
    """``P`` from the sign function of ``H`` (least squares)."""
    n = H.shape[0] // 2
    W = _sign(H)
    if W is None:
        return None
    eye = np.eye(n)
    lhs = np.vstack([W[:n, n:], W[n:, n:] + eye])
    rhs = -np.vstack([W[:n, :n] + eye, W[n:, :n]])
    return _symmetric(np.linalg.lstsq(lhs, rhs, rcond=None)[0])


def _care_newton(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray
) -> np.ndarray | None:
    """Newton steps from ``P``; None unless the result is accepted (see :func:`solve_care`)."""
    n = A.shape[0]
    eye = np.eye(n)
    for step in range(_NEWTON_STEPS + 1):
        PB = P @ B
        K = np.linalg.solve(R, PB.T)
        AtP, PGP = A.T @ P, PB @ K
        res = AtP + AtP.T - PGP + Q
        scale = 2.0 * np.abs(AtP).max() + np.abs(PGP).max() + np.abs(Q).max()
        if not np.isfinite(scale):
            return None
        err = np.abs(res).max()
        if err <= _STOP * scale or step == _NEWTON_STEPS:
            break
        Ac = A - B @ K
        X = np.linalg.solve(np.kron(Ac.T, eye) + np.kron(eye, Ac.T), -res.ravel())
        P = P + _symmetric(X.reshape(n, n))
    if not (err <= RICCATI_RTOL * scale and np.max(np.linalg.eigvals(A - B @ K).real) < 0.0):
        return None
    return P


def _symmetric(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def _sign(H: np.ndarray, max_iter: int = 100) -> np.ndarray | None:
    """Matrix sign function by the determinant-scaled Newton iteration, or None."""
    Z = H
    m = H.shape[0]
    scaled = True
    for _ in range(max_iter):
        Zi = np.linalg.inv(Z)
        if scaled:
            _, logdet = np.linalg.slogdet(Z)
            c = float(np.exp(logdet / m))
            Zn = 0.5 * (Z / c + c * Zi)
        else:
            Zn = 0.5 * (Z + Zi)
        change = np.linalg.norm(Zn - Z, 1)
        Z = Zn
        if not np.isfinite(change):
            return None
        if change <= 1e-13 * np.linalg.norm(Z, 1):
            return Z
        if change <= 1e-3 * np.linalg.norm(Z, 1):
            scaled = False  # near convergence scaling no longer helps, and slows the end
    return None


def solve_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Stabilising ``P`` of ``P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q``, or None.

    The deflating subspace ``[I; P]`` of the symplectic pencil ``H - z J``,
    ``H = [[A, 0], [-Q, I]]``, ``J = [[I, G], [0, A^T]]``, ``G = B R^-1 B^T``, for its
    eigenvalues inside the unit circle, from the eigenvectors of ``(H + J)^-1 J`` (whose
    eigenvalue ``mu`` is ``1 / (z + 1)``; ``z = -1`` is never one of the pencil's, which
    come in pairs ``z, 1/z`` off the unit circle), or where they are ill-conditioned from
    the doubling iteration (SDA, Chu, Fan & Lin 2005: from ``A_0 = A``, ``G_0 = G``,
    ``H_0 = Q``, ``W = I + G_k H_k``, ``A_k+1 = A_k W^-1 A_k``,
    ``G_k+1 = G_k + A_k W^-1 G_k A_k^T``, ``H_k+1 = H_k + A_k^T H_k W^-1 A_k -> P``),
    then Newton (Hewer) steps ``X - Ac^T X Ac = res(P)``, ``P <- P + X`` (the Stein
    equation by its Kronecker form) until the residual is that of the rounding. ``A``
    may be singular (a delay's shift register).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    Q : ndarray, shape (n, n)
        Symmetric positive semi-definite.
    R : ndarray, shape (m, m)
        Symmetric positive definite.

    Returns
    -------
    ndarray, shape (n, n) or None
        Symmetric ``P``; None if neither start refines to a residual below
        :data:`RICCATI_RTOL` (relative) with ``A - B K`` stable.
    """
    G = B @ np.linalg.solve(R, B.T)
    for start in (_dare_eig, sda):
        try:
            with np.errstate(all="ignore"):  # an unstabilisable plant diverges
                P = start(A, G, Q)
            P = None if P is None else _dare_newton(A, B, Q, R, P)
        except np.linalg.LinAlgError:
            P = None
        if P is not None:
            return P
    return None


def _dare_eig(A: np.ndarray, G: np.ndarray, Q: np.ndarray) -> np.ndarray | None:
    """``P = V21 V11^-1`` from the pencil's eigenvectors inside the unit circle."""
    n = A.shape[0]
    Z, eye = np.zeros((n, n)), np.eye(n)
    H = np.block([[A, Z], [-Q, eye]])
    J = np.block([[eye, G], [Z, A.T]])
    mu, V = np.linalg.eig(np.linalg.solve(H + J, J))
    inside = np.abs(1.0 - mu) < np.abs(mu)  # |z| < 1 for z = 1 / mu - 1
    if np.count_nonzero(inside) != n:
        return None
    V = V[:, inside]
    return _symmetric(np.linalg.solve(V[:n].T, V[n:].T).T.real)


def sda(A: np.ndarray, G: np.ndarray, Q: np.ndarray, max_iter: int = 100) -> np.ndarray | None:
    """The doubling iteration of :func:`solve_dare` to convergence (``G = B R^-1 B^T``), or None.

    Also the Kalman filter's solver (:func:`rip_dash.design.estimators.dare_doubling`), whose
    badly scaled pencil the eigenvector start does not resolve.
    """
    n = A.shape[0]
    eye = np.eye(n)
    Ak, Gk, Hk = A, G, Q
    for _ in range(max_iter):
        V = np.linalg.solve(eye + Gk @ Hk, np.hstack([Ak, Gk]))
        V1, V2 = V[:, :n], V[:, n:]
        Gn = Gk + Ak @ V2 @ Ak.T
        Hn = Hk + Ak.T @ Hk @ V1
        Ak = Ak @ V1
        Gk, change, Hk = _symmetric(Gn), np.abs(Hn - Hk).max(), _symmetric(Hn)
        if not np.isfinite(change):
            return None
        if change <= 1e-14 * np.abs(Hk).max():
            return Hk
    return None


def _dare_newton(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray
) -> np.ndarray | None:
    """Newton steps from ``P``; None unless the result is accepted (see :func:`solve_dare`)."""
    n = A.shape[0]
    for step in range(_NEWTON_STEPS + 1):
        PB = P @ B
        K = np.linalg.solve(R + B.T @ PB, PB.T @ A)
        AtPA = A.T @ P @ A
        res = AtPA - (A.T @ PB) @ K + Q - P
        scale = np.abs(AtPA).max() + np.abs(P).max() + np.abs(Q).max()
        if not np.isfinite(scale):
            return None
        err = np.abs(res).max()
        if err <= _STOP * scale or step == _NEWTON_STEPS:
            break
        Ac = A - B @ K
        X = np.linalg.solve(np.eye(n * n) - np.kron(Ac.T, Ac.T), res.ravel())
        P = P + _symmetric(X.reshape(n, n))
    if not (err <= RICCATI_RTOL * scale and np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0):
        return None
    return P
