"""Angle wrapping, written once: into ``(-pi, pi]`` rad (``(-180, 180]`` deg).

One convention everywhere (the kernel's catch logic, the sweeps' success test and settling
time, the metrics, identification residuals and the rig plots): an angle ``a`` maps to the
``w`` in ``(-pi, pi]`` with ``a - w`` a whole number of turns; ``pi`` and ``-pi`` both map to
``pi``. An angle already in the range is returned unchanged, bit for bit; any other is
``a + 2 pi floor((pi - a) / (2 pi))``, which lands on ``pi``, not ``-pi``, with no test for
it. Like any ``a - 2 pi n`` in floating point, a result next to ``+-pi`` may fall outside by
the rounding of ``2 pi n`` (a few units in the last place for ``|a|`` of tens of turns).

:func:`wrap` is compiled (numba fuses its multiply-add into one FMA); :func:`wrap_array` runs
the same compiled function over an array, so the two agree to the last bit. This module
imports nothing from rip_dash but ``njit`` from :mod:`rip_dash.numba_start` (which imports
nothing from rip_dash): it sits at the bottom of the import flow.
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash.numba_start import njit

__all__ = ["TURN", "wrap", "wrap_array", "wrap_deg"]

TURN = 2.0 * math.pi  # one turn [rad]


@njit(cache=True, error_model="numpy", nogil=True)
def wrap(a):
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad]; compiled (callable from numba and Python).

    Not inlined into its callers at numba's level, so their ``fastmath`` flags never reach it:
    the result is the same bits whichever kernel calls it. No type annotations: with them
    the 10 s swing-up run of ``benchmarks/bench_sim.py`` measured 7 % slower.
    """
    if -math.pi < a <= math.pi:
        return a
    return a + TURN * math.floor((math.pi - a) / TURN)


@njit(cache=True, error_model="numpy", nogil=True)
def wrap_deg(a):
    """``a`` [rad] wrapped to ``(-pi, pi]`` and given in degrees, ``(-180, 180]`` [deg]."""
    return wrap(a) * (180.0 / math.pi)


@njit(cache=True, error_model="numpy", nogil=True)
def _wrap_into(a, out):
    for i in range(a.size):
        out[i] = wrap(a[i])


def wrap_array(a: np.ndarray | float) -> np.ndarray:
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad], elementwise (the same bits as :func:`wrap`).

    Parameters
    ----------
    a : array_like of float
        Angles [rad].

    Returns
    -------
    ndarray of float
        A new array of the same shape; NaN and infinities come back as they are.
    """
    a = np.asarray(a, dtype=float)
    out = np.empty(a.shape)
    _wrap_into(np.ascontiguousarray(a).reshape(-1), out.reshape(-1))
    return out
