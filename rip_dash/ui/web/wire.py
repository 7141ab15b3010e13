"""viser's message serialization, with a fast path for the plain values that make up most of it.

viser 1.1.1 turns each outgoing message into a dict in ``Message.as_serializable_dict``, on
the server's event loop: ``_prepare_for_serialization`` walks every field and every prop with
about ten ``isinstance`` / ``dataclasses.is_dataclass`` tests each, to find the few numpy
values and tuples among the strings, numbers and None. A new tab gets about 270 messages (a
widget's props are 10 to 20 values), and that walk was two thirds of the event loop's CPU in
a classroom's connects (py-spy on ``benchmarks/bench_connect.py``, issue 14).

:func:`as_serializable_dict` gives the same dicts: per message class it notes once which
fields are props dataclasses and which annotations make viser cast (``float``, ``int``,
``bool``); a value whose exact type is ``str``, ``int``, ``float``, ``bool``, ``bytes`` or
None, where viser would return it unchanged, is taken as it is, and plain dicts, tuples and
lists of props are walked item by item as viser walks them; everything else (numpy values
and arrays, a field's typed tuples, other types) goes through viser's own
``_prepare_for_serialization``, in the same order, so numpy buffers are extracted as before.
``tests/test_wire.py`` checks the two against each other on every message of a session.

It changes nothing unless viser is the version it was written for.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Any

import viser
from viser.infra import _messages as infra_messages

__all__ = ["VISER_SERIALIZE", "as_serializable_dict", "install"]

log = logging.getLogger("rip_dash.ui")

#: viser's own method (kept for the tests and for :func:`install` to compare with).
VISER_SERIALIZE = infra_messages.Message.as_serializable_dict
_prepare = infra_messages._prepare_for_serialization  # viser 1.1.1's walker

#: Value types viser returns unchanged under any annotation but a cast or a dataclass.
_PLAIN = frozenset({str, int, float, bool, bytes, type(None)})
_CASTS = (float, int, bool)  # annotations under which viser converts a number
_PROPS = "props"  # a field annotated with a dataclass: its vars() are walked as a dict

_PLANS: dict[type, tuple[tuple[str, Any, Any], ...]] = {}
_PLANS_LOCK = threading.Lock()


def _plan(cls: type) -> tuple[tuple[str, Any, Any], ...]:
    """(field name, annotation, plain types taken as they are, or :data:`_PROPS`) per wire field."""
    plan = _PLANS.get(cls)
    if plan is not None:
        return plan
    hints = infra_messages.get_type_hints_cached(cls)
    rows = []
    for name in infra_messages.wire_field_names(cls):
        hint = hints[name]
        if hint is Any:
            fast: Any = _PLAIN
        elif any(hint is c for c in _CASTS):
            fast = frozenset({hint})  # viser casts: only a value already of that type is unchanged
        elif dataclasses.is_dataclass(hint):
            fast = _PROPS
        else:
            fast = _PLAIN
        rows.append((name, hint, fast))
    plan = tuple(rows)
    with _PLANS_LOCK:
        return _PLANS.setdefault(cls, plan)


def _walk(value: Any, binary_buffers: list[memoryview] | None) -> Any:
    """viser's walk of a value annotated ``Any`` (a prop, an update, an item), plain values as they are.

    viser walks a plain ``dict``, ``tuple`` or ``list`` item by item (each item ``Any``) and
    returns the others of :data:`_PLAIN` unchanged; anything else is its own walker's.
    """
    kind = type(value)
    if kind in _PLAIN:
        return value
    if kind is dict:
        return {k: _walk(v, binary_buffers) for k, v in value.items()}
    if kind is tuple:
        return tuple([_walk(v, binary_buffers) for v in value])
    if kind is list:
        return [_walk(v, binary_buffers) for v in value]
    return _prepare(value, Any, binary_buffers)


def as_serializable_dict(self: Any, binary_buffers: list[memoryview] | None = None) -> dict[str, Any]:
    """viser 1.1.1's ``Message.as_serializable_dict``, with plain values taken as they are."""
    cls = type(self)
    out: dict[str, Any] = {}
    for name, hint, fast in _plan(cls):
        value = getattr(self, name)
        if fast is _PROPS:  # viser walks the props' vars() as a dict
            out[name] = _walk(vars(value), binary_buffers)
        elif type(value) in fast:
            out[name] = value
        elif hint is Any or (type(value) is dict and fast is _PLAIN):  # e.g. a GuiUpdateMessage's updates
            out[name] = _walk(value, binary_buffers)
        else:
            out[name] = _prepare(value, hint, binary_buffers)
    out["type"] = cls.__name__
    return out


def install() -> bool:
    """Use :func:`as_serializable_dict` for viser's messages; True if installed (viser 1.1.1 only)."""
    if viser.__version__ != "1.1.1" or not hasattr(infra_messages, "wire_field_names"):
        log.info("viser %s: its message serialization is left as it is", viser.__version__)
        return False
    infra_messages.Message.as_serializable_dict = as_serializable_dict  # type: ignore[method-assign]
    return True
