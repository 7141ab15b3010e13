"""The linearisation of the pendulum at upright: :func:`linearize` (numpy only).

It lives apart from :mod:`rip_dash.plant.model`, which re-exports it, because that module
compiles its equations of motion with numba, and importing numba takes 0.2-0.35 s: the
designs (``rip-dash design``, ``export``) need the linear model and none of the numba
code (``benchmarks/bench_startup.py``).
"""

from __future__ import annotations

import numpy as np

from rip_dash.plant.params import PlantParams

__all__ = ["linearize"]


def linearize(params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """Analytic linearisation at upright, the paper's section II.

    Returns
    -------
    A : ndarray, shape (4, 4)
        ``[[0,0,1,0],[0,0,0,1],[0,bd/e,-pc/e,-Bp b/e],[0,ad/e,-pb/e,-Bp a/e]]``
        [1/s, 1/s^2]; with ``Bp = 0`` (the paper) the last column is the paper's.
    B : ndarray, shape (4, 1)
        ``[0, 0, c K1/e, b K1/e]^T`` [rad/(s^2 V)].

    The Coulomb friction ``Tc`` has no linearisation (it is not differentiable at
    ``th' = 0``) and is left out, as every design leaves it out.
    """
    a, b, c, d, K1, p, e = (params.a, params.b, params.c, params.d, params.K1, params.p, params.e)
    Bp = params.Bp
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, b * d / e, -p * c / e, -Bp * b / e],
            [0.0, a * d / e, -p * b / e, -Bp * a / e],
        ]
    )
    B = np.array([[0.0], [0.0], [c * K1 / e], [b * K1 / e]])
    return A, B
