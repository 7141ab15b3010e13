"""How numbers read on the page: fixed decimals and poles, for the dashboard and the report.

Pure formatting, no viser: :mod:`rip_dash.ui.results.texts` (the dashboard's markdown) and
:mod:`rip_dash.report.html` (the HTML report) write gains, poles and metrics alike.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fixed", "format_complex", "pole_list"]


def fixed(x: float | None, digits: int = 3) -> str:
    """``x`` to ``digits`` decimals, ``—`` when it is not a finite number, never ``-0.000``."""
    if x is None or not math.isfinite(x):
        return "—"
    return f"{(x if abs(x) >= 0.5 * 10**-digits else 0.0):.{digits}f}"  # no "-0.000"


def format_complex(z: complex, digits: int = 4) -> str:
    """``-1.2345 ± 6.7890j`` style text of one pole (the upper one of a pair)."""
    z = complex(z)
    re = z.real + 0.0 if abs(z.real) >= 0.5 * 10**-digits else 0.0  # no "-0.0000"
    if abs(z.imag) < 10 ** (-digits - 2):
        return f"{re:.{digits}f}"
    return f"{re:.{digits}f} ± {abs(z.imag):.{digits}f}j"


def pole_list(poles: np.ndarray, digits: int = 4) -> str:
    """Poles as text, each conjugate pair once."""
    out: list[str] = []
    for p in poles:
        p = complex(p)
        if p.imag < -(10 ** (-digits - 2)):
            continue
        out.append(format_complex(p, digits))
    return ", ".join(out)
