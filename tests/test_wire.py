"""rip_dash.ui.web.wire: viser's message serialization with a fast path, byte for byte the same."""

from __future__ import annotations

import asyncio
from collections import OrderedDict, namedtuple
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from viser import _messages as vm
from viser.infra import _messages as infra_messages

from rip_dash.ui import DashApp
from rip_dash.ui.web import wire
from tests.tabs import change_and_check, open_tabs

pytestmark = pytest.mark.skipif(viser.__version__ != "1.1.1", reason="written for viser 1.1.1")


def _both(message: Any) -> tuple[tuple[bytes, list[bytes]], tuple[bytes, list[bytes]]]:
    """(msgpack, binary buffers) of ``message`` by viser's serializer and by the fast one."""
    out = []
    for serialize in (wire.VISER_SERIALIZE, wire.as_serializable_dict):
        buffers: list[memoryview] = []
        packed = msgspec.msgpack.encode(serialize(message, buffers))
        out.append((packed, [bytes(b) for b in buffers]))
    return out[0], out[1]


def test_install_replaces_viser_serializer() -> None:
    assert wire.install()
    assert infra_messages.Message.as_serializable_dict is wire.as_serializable_dict


Pair = namedtuple("Pair", "a b")


@pytest.mark.parametrize(
    "message",
    [
        vm.SetPositionMessage("/a", (1, 2, 3)),  # ints under Tuple[float, ...]: viser casts them
        vm.SetOrientationMessage("/a", (np.float32(1.0), 0, 0.0, np.float64(0.5))),
        vm.GuiUpdateMessage(
            "u",
            {
                "value": np.float32(1.5),
                "n": np.int64(3),
                "flag": np.bool_(True),
                "label": np.str_("x"),
                "pair": (1, np.int16(2), "s", None),
                "named": Pair(1, np.float64(2.0)),
                "list": [np.zeros(2), {"k": np.uint8(7)}],
                "ordered": OrderedDict(x=np.float32(2.0)),
                "data": (np.arange(5.0), np.arange(3, dtype=np.float32)[::-1], np.ones((2, 2), np.uint8)),
                "plain": {"a": 1, "b": 2.5, "c": True, "d": b"\x00", "e": None},
            },
        ),
        vm.GuiUpdateMessage("u", {"value": True}),
    ],
    ids=["position", "orientation", "mixed-update", "bool-update"],
)
def test_fast_serializer_matches_viser_on_odd_values(message: Any) -> None:
    """numpy scalars and arrays, casts, named tuples and dict subclasses: the same bytes and buffers."""
    viser_out, fast_out = _both(message)
    assert fast_out == viser_out


def test_fast_serializer_matches_viser_on_every_message_of_a_tab() -> None:
    """Every message a real tab receives (its connect, its first results, a change), byte for byte."""
    sent: list[Any] = []
    fast = wire.as_serializable_dict

    def recording(self: Any, binary_buffers: list[memoryview] | None = None) -> dict[str, Any]:
        sent.append(self)
        return fast(self, binary_buffers)

    app = DashApp(port=0).start()
    try:
        infra_messages.Message.as_serializable_dict = recording  # type: ignore[method-assign]

        async def run() -> None:
            conns = await open_tabs(app.url, 1)
            await change_and_check(conns, [3.5])
            await asyncio.gather(*(c.close() for c in conns))

        asyncio.run(run())
    finally:
        infra_messages.Message.as_serializable_dict = fast  # type: ignore[method-assign]
        app.stop()
    kinds = {type(m).__name__ for m in sent}
    assert {"GuiSliderMessage", "GuiUplotMessage", "GuiUpdateMessage", "GlbMessage"} <= kinds, kinds
    for message in sent:
        viser_out, fast_out = _both(message)
        assert fast_out == viser_out, type(message).__name__


def test_remembered_precision_digits_equal_visers_own() -> None:
    """casts.precision_digits_covering: viser's digits for numbers, tuples, Nones and arrays."""
    from rip_dash.ui.web import casts

    cases = [
        (0.5, 0.0, 1.0, 0.01),
        (1, 0, 10, 1),
        (0.25, None, None, 0.5),
        ((0.1, 0.25), (0.0, 0.0), None, None),
        (np.float32(0.3), 0.0, np.float64(1.5), 0.05),
        (np.array([0.125, 2.0]), 0.0, 3.0, 0.001),
        (float("nan"), 0.0, 1.0, 0.1),
        (1e-9, 0.0, 1.0, 1e-9),
    ]
    for values in cases:
        want = casts.VISER_PRECISION(*values)
        assert casts.precision_digits_covering(*values) == want, values
        assert casts.precision_digits_covering(*values) == want, values  # from the memory
