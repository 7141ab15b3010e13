"""Angle wrapping, written once: into ``(-pi, pi]`` rad (``(-180, 180]`` deg).

One convention everywhere (the kernel's catch logic, the sweeps' success test and settling
time, the metrics, identification residuals and the rig plots): an angle ``a`` maps to the
``w`` in ``(-pi, pi]`` with ``a - w`` a whole number of turns; ``pi`` and ``-pi`` both map to
``pi``. An angle already in the range is returned unchanged, bit for bit; any other is
``a + 2 pi floor((pi - a) / (2 pi))``, which lands on ``pi``, not ``-pi``, with no test for
it. Like any ``a - 2 pi n`` in floating point, a result next to ``+-pi`` may fall outside by
the rounding of ``2 pi n`` (a few units in the last place for ``|a|`` of tens of turns).

:func:`wrap` is compiled without fast-math (no FMA: ``a + 2 pi m`` rounds the product, as the
exported firmware's C does); :func:`wrap_array` runs the same compiled function over an
array, so the two agree to the last bit. This module
imports nothing from rip_dash but, when used, ``njit`` from :mod:`rip_dash.numba_start` and
:mod:`rip_dash.sim.kernel_aot` (which import nothing from rip_dash at their import): it sits at
the bottom of the import flow.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TURN", "wrap", "wrap_array", "wrap_deg", "wrap_into"]  # noqa: F822  (wrap*: __getattr__)

TURN = 2.0 * math.pi  # one turn [rad]
#: The compiled functions, made by numba at their first use (module ``__getattr__``): importing
#: this module costs no numba, so :func:`wrap_array` run by the ahead-of-time module
#: (:mod:`rip_dash.sim.kernel_aot`) keeps ``rip-dash simulate`` free of it.
_COMPILED = ("wrap", "wrap_deg", "wrap_into")
#: ``fastmath=False`` stated, not left unset: numba gives an unset option the fast-math flags of
#: the first compiled caller (flag inheritance), so the bits of ``wrap`` depended on which
#: function compiled it first (measured: an FMA under the old fast-math kernel, none alone).
_OPTIONS = {"cache": True, "error_model": "numpy", "nogil": True, "fastmath": False}


def _wrap(a):
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad]; compiled (callable from numba and Python).

    Not inlined into its callers at numba's level and compiled with ``fastmath=False`` stated,
    so their ``fastmath`` flags never reach it: the result is the same bits whichever kernel
    calls it. No type annotations: with them
    the 10 s swing-up run of ``benchmarks/bench_sim.py`` measured 7 % slower.
    """
    if -math.pi < a <= math.pi:
        return a
    return a + TURN * math.floor((math.pi - a) / TURN)


def _wrap_deg(a):
    """``a`` [rad] wrapped to ``(-pi, pi]`` and given in degrees, ``(-180, 180]`` [deg]."""
    return wrap(a) * (180.0 / math.pi)  # noqa: F821  (made by __getattr__)


def _wrap_into(a, out):
    """``out[i] = wrap(a[i])`` over 1-d float arrays (compiled)."""
    for i in range(a.size):
        out[i] = wrap(a[i])  # noqa: F821  (made by __getattr__)


def __getattr__(name: str):
    """Compile :data:`_COMPILED` with numba at the first access to one of them."""
    if name not in _COMPILED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from rip_dash.numba_start import njit

    g = globals()
    if "wrap" not in g:
        g["wrap"] = njit(**_OPTIONS)(_wrap)
        g["wrap_deg"] = njit(**_OPTIONS)(_wrap_deg)
        g["wrap_into"] = njit(**_OPTIONS)(_wrap_into)
    return g[name]


def wrap_array(a: np.ndarray | float) -> np.ndarray:
    """``a`` [rad] wrapped to ``(-pi, pi]`` [rad], elementwise (the same bits as :func:`wrap`).

    Runs ``wrap_into`` ahead-of-time compiled when :mod:`rip_dash.sim.kernel_aot` has it, else numba's.

    Parameters
    ----------
    a : array_like of float
        Angles [rad].

    Returns
    -------
    ndarray of float
        A new array of the same shape; NaN and infinities come back as they are.
    """
    from rip_dash.sim.kernel_aot import call

    a = np.asarray(a, dtype=float)
    out = np.empty(a.shape)
    call("wrap_into", np.ascontiguousarray(a).reshape(-1), out.reshape(-1))
    return out
