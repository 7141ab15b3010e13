"""Numbers typed as text: the Q and R weights, which span decades.

Mantine's number box drops the ``e`` of ``1e-3`` (it turns it into ``13``),
so the dashboard's log-scale controls take text: :func:`parse_number` reads
it (Python's float syntax, scientific notation included) and checks it
against its :class:`~rip_dash.ui.panel.controls.Control`; :func:`format_number` writes
the value back in one canonical form so the page shows what was understood.
No viser here.
"""

from __future__ import annotations

import math
import re

from rip_dash.errors import RipDashError
from rip_dash.ui.panel.controls import Control

__all__ = ["NumberTextError", "format_number", "is_settled_text", "parse_number"]

_MAX_CHARS = 64  # longer text is not a number anyone typed


class NumberTextError(RipDashError):
    """Text in a number box that is not an acceptable value for its control."""


def parse_number(text: str, ctl: Control) -> float:
    """The value ``text`` stands for, checked against ``ctl``'s limits.

    Parameters
    ----------
    text : str
        What the user typed: ``0.001``, ``1e-3``, ``1E-3``, `` 2.5 `` ...
    ctl : Control
        The control the text belongs to (its ``minimum`` and
        ``exclusive_minimum``).

    Returns
    -------
    float
        The value, finite and within the control's limits.

    Raises
    ------
    NumberTextError
        With a one-line message naming the control, when the text is not a
        number, not finite, or below the control's minimum.
    """
    raw = str(text).strip()
    shown = raw if len(raw) <= _MAX_CHARS else raw[:_MAX_CHARS] + "…"
    try:
        if len(raw) > _MAX_CHARS or "_" in raw:  # float() accepts "1_000"; nobody types that
            raise ValueError
        value = float(raw)
    except ValueError:
        raise NumberTextError(f"{ctl.name}: {shown!r} is not a number (e.g. 0.001 or 1e-3)") from None
    if not math.isfinite(value):
        raise NumberTextError(f"{ctl.name} must be finite, got {shown}")
    if ctl.exclusive_minimum and value <= ctl.minimum:
        raise NumberTextError(f"{ctl.name} must be > {format_number(ctl.minimum)}, got {shown}")
    if value < ctl.minimum:
        raise NumberTextError(f"{ctl.name} must be >= {format_number(ctl.minimum)}, got {shown}")
    return value + 0.0  # no "-0"


def format_number(value: float) -> str:
    """Canonical text of ``value``: the shortest that reads back exactly.

    ``0.001`` -> ``"0.001"``, ``1e-05`` -> ``"1e-5"``, ``12.0`` -> ``"12"``,
    ``2.5e16`` -> ``"2.5e16"`` (Python's ``repr``, without ``.0`` and
    without the exponent's sign and leading zeros).
    """
    text = repr(float(value) + 0.0)
    mantissa, _, exponent = text.partition("e")
    if mantissa.endswith(".0"):
        mantissa = mantissa[:-2]
    return f"{mantissa}e{int(exponent)}" if exponent else mantissa


def is_settled_text(text: str) -> bool:
    """False for text that looks half-typed (``"0."``, ``"0.00"``, ``"1e"``, ``"-"``).

    Rewriting such text into its canonical form would eat what the user is
    still typing (``0.00`` would become ``0`` before the ``5`` of ``0.005``).
    """
    return re.search(r"(\.\d*0|\.|[eE][+-]?|[+-])\s*$", text) is None and bool(text.strip())
