"""viser's cast of assigned props, without rebuilding its type hints on every call.

viser 1.1.1 casts every value assigned to a handle's props in
``AssignablePropsBase._cast_value_recursive``; for each array it builds the aliases
``npt.NDArray[np.float16]``, ``[np.float32]`` and ``[np.float64]`` anew to compare the hint
with (about 40 µs each), so one assignment of a 7-series uPlot ``data`` tuple costs about
1 ms, three times per change (the response plots). :func:`install` replaces the method with
the same comparisons against aliases built once: the same results, the same casts.

The hints themselves (``AssignablePropsBase._prop_hints``) are ``get_type_hints`` of the
props class, evaluated once per HANDLE on its first assignment: a new tab's few hundred
widgets spent about 12 % of the tab's connect CPU there (py-spy), under one lock shared by
every thread. :func:`install` evaluates them once per props class.

:func:`warm_icons` reads the dashboard's icons into viser's icon cache at start: otherwise
the first tabs opened together each open viser's 1.9 MB icon zip (the cache fills only when
a first read has finished), which was 15 % of the CPU of 20 tabs opened at once.

Every slider and number box works out its display precision from its value, bounds and step
(``_compute_precision_digits_covering``: a loop of ``round`` calls over numpy views of each
value, about 0.1 ms a widget); a new tab's 42 such widgets repeat the same sums each time.
:func:`precision_digits_covering` remembers them (a pure function of the values).

It changes nothing unless viser is the version it was written for.
"""

from __future__ import annotations

import functools
import logging
import threading
from typing import Any, get_type_hints

import numpy as np
import numpy.typing as npt
import viser
from viser import _assignable_props_api as props_api
from viser import _gui_api as gui_api
from viser import _icons

__all__ = [
    "VISER_CAST",
    "VISER_PRECISION",
    "cast_value_recursive",
    "install",
    "precision_digits_covering",
    "prop_hints",
    "warm_icons",
]

#: The icons the dashboard's widgets use (rip_dash.ui.panel, rip_dash.ui.files).
ICONS = (viser.Icon.REFRESH, viser.Icon.UPLOAD)

log = logging.getLogger("rip_dash.ui")

_F16 = npt.NDArray[np.float16]
_F32 = npt.NDArray[np.float32]
_F64 = npt.NDArray[np.float64]
_U8 = npt.NDArray[np.uint8]
VISER_CAST = props_api.AssignablePropsBase._cast_value_recursive
VISER_PRECISION = getattr(gui_api, "_compute_precision_digits_covering", None)


def cast_value_recursive(self: Any, hint: Any, value: Any, prop_name: str) -> Any:
    """viser 1.1.1's ``_cast_value_recursive``, comparing against prebuilt aliases."""
    if hint == _F16:
        return np.asarray(value).astype(np.float16)
    elif hint == _F32:
        return np.asarray(value).astype(np.float32)
    elif hint == _F64:
        return np.asarray(value).astype(np.float64)
    elif hint == _U8 and "color" in prop_name:
        return props_api.colors_to_uint8(value)
    if isinstance(value, np.ndarray):
        return value
    args = getattr(hint, "__args__", None)
    if (
        isinstance(value, tuple)
        and getattr(hint, "__origin__", None) is tuple
        and args is not None
        and len(args) == 2
        and args[1] is ...
    ):
        return tuple(self._cast_value_recursive(args[0], item, prop_name) for item in value)
    return value


_HINTS: dict[type, dict[str, Any]] = {}
_HINTS_LOCK = threading.Lock()


def prop_hints(self: Any) -> dict[str, Any]:
    """``get_type_hints`` of a handle's props class, evaluated once per class (read-only)."""
    kind = type(self._impl.props)
    hints = _HINTS.get(kind)
    if hints is None:
        hints = get_type_hints(kind)
        with _HINTS_LOCK:
            hints = _HINTS.setdefault(kind, hints)
    return hints


@functools.lru_cache(maxsize=1024)
def _precision(*values: Any) -> int:
    return VISER_PRECISION(*values)


def precision_digits_covering(*values: Any) -> int:
    """viser 1.1.1's ``_compute_precision_digits_covering``, remembered for hashable values.

    It depends on the values only (equal values give equal digits), so numbers and tuples
    of numbers are looked up; arrays (not hashable) are worked out as viser does.
    """
    try:
        return _precision(*values)
    except TypeError:  # an array among the values
        return VISER_PRECISION(*values)


def warm_icons(icons: tuple[str, ...] = ICONS) -> None:
    """Read ``icons`` into viser's icon cache now (once, before any tab connects)."""
    for icon in icons:
        _icons.svg_from_icon(icon)


def install() -> bool:
    """Use the prebuilt aliases in viser's cast; True if installed (viser 1.1.1 only)."""
    if viser.__version__ != "1.1.1" or not hasattr(props_api, "colors_to_uint8") or VISER_PRECISION is None:
        log.info("viser %s: its prop casts are left as they are", viser.__version__)
        return False
    base = props_api.AssignablePropsBase
    base._cast_value_recursive = cast_value_recursive  # type: ignore[method-assign]
    if isinstance(base.__dict__.get("_prop_hints"), functools.cached_property):
        hints = functools.cached_property(prop_hints)
        hints.__set_name__(base, "_prop_hints")
        base._prop_hints = hints  # type: ignore[assignment]
    gui_api._compute_precision_digits_covering = precision_digits_covering
    warm_icons()
    return True
