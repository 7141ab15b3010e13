"""Angle wrapping, written once: into ``(-pi, pi]`` rad (``(-180, 180]`` deg).

One convention everywhere (the kernel's catch logic, the sweeps' success test and settling
time, the metrics, identification residuals and the rig plots): an angle ``a`` maps to the
``w`` in ``(-pi, pi]`` with ``a - w`` a whole number of turns; ``pi`` and ``-pi`` both map to
``pi``. An angle already in the range is returned unchanged, bit for bit; any other is
``a + 2 pi floor((pi - a) / (2 pi))`` (which lands on ``pi``, not ``-pi``, with no test
for it), the same arithmetic in the compiled and the numpy version (equal to the last bit).
Like any ``a - 2 pi n`` in floating point, a result next to ``+-pi`` may fall outside by the
rounding of ``2 pi n`` (a few units in the last place for ``|a|`` of tens of turns).

This module imports nothing from rip_dash: it sits at the bottom of the import flow.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["TURN", "wrap", "wrap_array", "wrap_deg"]

TURN = 2.0 * math.pi  # one turn [rad]


@njit(cache=True, error_model="numpy", nogil=True)
def wrap(a: float) -> float:
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad]; compiled (callable from numba and Python).

    Not inlined into its callers at numba's level, so their ``fastmath`` flags never reach it:
    the result is the same bits whichever kernel calls it.
    """
    if -math.pi < a <= math.pi:
        return a
    # 0 - ((-a) - 2 pi n) is a + 2 pi n to the bit (and +0, not -0, at a whole turn); written
    # so, LLVM keeps the multiply and the subtraction apart, where it fuses a + 2 pi n into one
    # FMA, which numpy's version cannot match
    return 0.0 - (-a - TURN * math.floor((math.pi - a) / TURN))


@njit(cache=True, error_model="numpy", nogil=True)
def wrap_deg(a: float) -> float:
    """``a`` [rad] wrapped to ``(-pi, pi]`` and given in degrees, ``(-180, 180]`` [deg]."""
    return wrap(a) * (180.0 / math.pi)


def wrap_array(a: np.ndarray | float) -> np.ndarray:
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad], elementwise (numpy; the same bits as :func:`wrap`).

    Parameters
    ----------
    a : array_like of float
        Angles [rad].

    Returns
    -------
    ndarray of float
        Same shape; NaN stays NaN and infinities become NaN.
    """
    a = np.asarray(a, dtype=float)
    with np.errstate(invalid="ignore"):
        w = 0.0 - (-a - TURN * np.floor((math.pi - a) / TURN))  # as wrap(), to the bit
        return np.where((a > -math.pi) & (a <= math.pi), a, w)
