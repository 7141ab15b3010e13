"""Hostile input over the network: each may close its own connection, nothing more.

Black-box: the dashboard runs on a free port and is driven only through viser's
websocket protocol (:class:`benchmarks.bench_load.ViserClient`), finding widgets by their
labels. After every hostile message a *bystander* tab changes ``q22`` and must receive
the gains of a fresh design of its value, and a new tab must still be able to connect.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import random
import socket
import sys
import time
import uuid as uuidlib

import msgspec
import pytest

from benchmarks.bench_load import Q22_LABEL, ViserClient, encode, expected_gains, gui_update
from rip_dash.ui import DashApp

UPLOAD_LABEL = "Load a saved JSON"
OMEGA0_LABEL = "ω0 (ITAE) [rad/s]"  # a slider: its value must be a number
STATUS_ERROR = "✖"
MB = 1024 * 1024


# one q22 value per check, each with its own gains text (a fresh design, rip_dash.design)
_VALUES = [round(3.0 + 0.25 * i, 4) for i in range(40)]
_EXPECTED = {v: t for t, v in expected_gains(_VALUES).items()}
_next_value = itertools.cycle(_VALUES)  # consecutive values always differ


async def _connected(app: DashApp) -> ViserClient:
    c = await ViserClient(app.url).connect()
    assert await c.ready(30), "a new tab got no widgets or results"
    return c


async def _works(c: ViserClient) -> None:
    """The tab ``c`` changes q22 and receives the gains of a fresh design of that value."""
    v = next(_next_value)
    await c.set_value(Q22_LABEL, str(v))  # a text box: the browser sends text
    assert await c.wait_for(lambda: c.gains[-1].text == _EXPECTED[v], 30), f"no results for q22 = {v}"


async def _handled(c: ViserClient) -> bool:
    """Wait until the server has handled everything ``c`` sent so far, without sleeping: it closed
    ``c``, or a later q22 change sent on ``c`` got its results (the server handles one connection's
    messages in order). True if ``c`` is still open, and then its gains are a fresh design's of q22."""
    if c.closed:
        return False
    v = next(_next_value)
    try:
        await c.set_value(Q22_LABEL, str(v))
    except Exception:  # closed between the check and the send
        assert c.closed
        return False
    assert await c.wait_for(lambda: c.closed or c.gains[-1].text == _EXPECTED[v], 30), f"q22 = {v} unanswered"
    return not c.closed


async def _settled_count(c: ViserClient, quiet: float = 0.5) -> int:
    """How many gains texts ``c`` has received once none has come for ``quiet`` seconds: a tab's
    first results can still be on their way (a busy machine) when its widgets are known."""
    n, since = len(c.gains), time.monotonic()
    while time.monotonic() - since < quiet:
        await asyncio.sleep(0.05)
        if len(c.gains) != n:
            n, since = len(c.gains), time.monotonic()
    return n


def _run(coro) -> None:
    asyncio.run(asyncio.wait_for(coro, 120))


def _errors_in_page(c: ViserClient) -> list[str]:
    return [t for t in c.markdown.values() if t.startswith(STATUS_ERROR)]


# --- raw sockets: port probes -------------------------------------------------------


def test_port_probe_logs_one_line_without_traceback(app: DashApp, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="websockets.server"):
        s = socket.create_connection(("127.0.0.1", app.port))
        s.close()  # connect and close: a port probe
        s = socket.create_connection(("127.0.0.1", app.port))
        s.sendall(b"\x16\x03\x01 not http at all\r\n\r\n")  # garbage (e.g. TLS to a plain port)
        # no sleep: the server closes it once it has read the garbage (end of stream), and the line it
        # logs quotes what it read (checked below)
        s.settimeout(10)
        while s.recv(4096):
            pass
        s.close()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if sum("closed before a valid HTTP request" in r.getMessage() for r in caplog.records) >= 2:
                break
            time.sleep(0.05)
    probes = [r for r in caplog.records if r.name == "websockets.server" and "handshake" in r.getMessage()]
    lines = [r for r in caplog.records if "closed before a valid HTTP request" in r.getMessage()]
    assert len(lines) == 2 and not probes, [r.getMessage() for r in caplog.records]
    for r in lines:
        assert r.exc_info is None and r.levelno == logging.INFO and "127.0.0.1:" in r.getMessage()
    assert sum("not http at all" in r.getMessage() for r in lines) == 1  # the garbage was read, as sent
    text = caplog.text
    assert "Traceback" not in text
    assert len([line for line in text.splitlines() if "HTTP request" in line]) == 2

    async def still_serving() -> None:
        c = await _connected(app)
        await _works(c)
        await c.close()

    _run(still_serving())


# --- websocket frames that are not viser messages -----------------------------------


@pytest.mark.parametrize(
    "frame",
    [
        pytest.param(random.Random(7).randbytes(4096), id="random-bytes"),
        pytest.param("a text frame", id="text-frame"),
        pytest.param(encode({"type": "NoSuchMessage", "x": 1}), id="unknown-type"),
        pytest.param(encode([1, 2, 3]), id="not-a-map"),
        pytest.param(encode({"type": "GuiUpdateMessage"}), id="missing-fields"),
        pytest.param(b"", id="empty"),
    ],
)
def test_malformed_frames_close_at_most_their_own_connection(
    app: DashApp, frame: bytes | str, caplog
) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        await hostile.send(frame)
        await hostile.wait_for(lambda: hostile.closed, 1.0)  # viser may close it
        await _works(bystander)
        if not hostile.closed:  # if it stayed open, it must still work
            await _works(hostile)
        newcomer = await _connected(app)
        await _works(newcomer)
        for c in (bystander, hostile, newcomer):
            await c.close()

    with caplog.at_level(logging.INFO):
        _run(go())
    assert "Traceback" not in caplog.text  # at most one line (rip_dash.ui.web.netlog)


def test_frame_over_the_size_limit_closes_only_that_connection(app: DashApp) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        await hostile.send(b"\x00" * (51 * MB))  # viser accepts frames up to 50 MB
        assert await hostile.wait_for(lambda: hostile.closed, 20), "a 51 MB frame was accepted"
        assert hostile.close_code == 1009  # "message too big"
        await _works(bystander)
        await bystander.close()

    _run(go())


# --- GUI updates with bad values ----------------------------------------------------


_NOT_NUMBERS = [
    pytest.param("abc", id="string"),
    pytest.param([1.0, 2.0], id="list"),
    pytest.param(None, id="none"),
    pytest.param({"a": 1}, id="map"),
    pytest.param("x" * (10 * MB), id="10MB-string"),
]
_NOT_FINITE = [
    pytest.param(math.nan, id="nan"),
    pytest.param(math.inf, id="inf"),
    pytest.param(-math.inf, id="-inf"),
]


@pytest.mark.parametrize("value", _NOT_NUMBERS)
def test_wrong_types_for_a_number_are_dropped(app: DashApp, value: object, caplog) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        n = await _settled_count(hostile)  # its first results may still be on their way
        await hostile.send(gui_update(await hostile.uuid(OMEGA0_LABEL), value=value))
        if await _handled(hostile):  # the tab that sent it still works, and nothing came of the value:
            assert len(hostile.gains) == n + 1  # one recompute (the later q22 change's), whose gains are
            assert not _errors_in_page(hostile)  # those of the default omega0 (_handled), and no error
        await _works(bystander)
        for c in (bystander, hostile):
            await c.close()

    with caplog.at_level(logging.WARNING):
        _run(go())
    # viser refuses the value in its message handler; the log says so in one line
    assert any("ignored a malformed message from a client" in r.getMessage() for r in caplog.records)
    assert "Traceback" not in caplog.text
    assert all(len(r.getMessage()) < 1000 for r in caplog.records)  # a 10 MB value is not logged


@pytest.mark.parametrize("value", _NOT_FINITE)
def test_non_finite_numbers_show_a_message_and_never_reach_the_engine(app: DashApp, value: float) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        n = await _settled_count(hostile)  # its first results may still be on their way
        await hostile.send(gui_update(await hostile.uuid(OMEGA0_LABEL), value=value))
        # the page says which control is wrong, in one line (rip_dash.ui.panel.values.check_value)
        assert await hostile.wait_for(
            lambda: any("ω0 (ITAE) [rad/s] must be a finite number" in t for t in _errors_in_page(hostile)),
            20,
        ), hostile.markdown
        assert len(hostile.gains) == n  # the last good gains stay
        await _works(bystander)
        await hostile.set_value(OMEGA0_LABEL, 10.0)  # the user puts a good value back
        await _works(hostile)
        assert not _errors_in_page(hostile)  # a good value clears the message
        for c in (bystander, hostile):
            await c.close()

    _run(go())


@pytest.mark.parametrize("value", [1e308, -1e308])
def test_huge_numbers_give_a_message_not_a_crash(app: DashApp, value: float) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        await hostile.send(gui_update(await hostile.uuid(OMEGA0_LABEL), value=value))
        assert await hostile.wait_for(lambda: bool(_errors_in_page(hostile)), 20), hostile.markdown
        assert "internal error" not in " ".join(_errors_in_page(hostile))  # the engine's own message
        await _works(bystander)
        await hostile.set_value(OMEGA0_LABEL, 10.0)  # the user puts a good value back
        await _works(hostile)
        for c in (bystander, hostile):
            await c.close()

    _run(go())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        pytest.param("nan", "q22 must be finite", id="nan"),
        pytest.param("-inf", "q22 must be finite", id="-inf"),
        pytest.param("1e308000", "q22 must be finite", id="overflow"),
        pytest.param("-1", "q22 must be >= 0", id="negative"),
        pytest.param("z" * (10 * MB), "is not a number", id="10MB-string"),
    ],
)
def test_bad_text_in_a_weight_box_shows_one_line(app: DashApp, text: str, message: str) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        n = await _settled_count(hostile)  # its first results may still be on their way
        await hostile.send(gui_update(await hostile.uuid(Q22_LABEL), value=text))
        assert await hostile.wait_for(lambda: any(message in t for t in _errors_in_page(hostile)), 20), (
            hostile.markdown
        )
        assert all(len(t) < 500 for t in _errors_in_page(hostile))  # the text is cut, not echoed whole
        assert len(hostile.gains) == n  # the last good gains stay
        await _works(bystander)
        await _works(hostile)
        assert not _errors_in_page(hostile)  # a good value clears the message
        for c in (bystander, hostile):
            await c.close()

    _run(go())


@pytest.mark.parametrize(
    "message",
    [
        pytest.param(
            {"type": "GuiUpdateMessage", "uuid": "no-such-uuid", "updates": {"value": 1.0}}, id="uuid"
        ),
        pytest.param(None, id="unknown-property"),
    ],
)
def test_unknown_uuid_or_property_is_ignored(app: DashApp, message: dict | None, caplog) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        msg = message or {"type": "GuiUpdateMessage", "uuid": hostile.labels[Q22_LABEL], "updates": {"x": 1}}
        await hostile.send(msgspec.msgpack.encode(msg))
        await _handled(hostile)  # handled (so logged, if at all) before the log is read
        await _works(bystander)
        for c in (bystander, hostile):
            await c.close()

    with caplog.at_level(logging.WARNING):
        _run(go())
    assert "Traceback" not in caplog.text


def test_10mb_string_for_a_dropdown_leaves_other_tabs_alone(app: DashApp) -> None:
    huge = "y" * (10 * MB)

    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        await hostile.send(gui_update(await hostile.uuid("scenario"), value=huge))
        await _handled(hostile)  # the server is done with the string: anything it sent on is sent
        await _works(bystander)
        assert bystander.bytes_in < 5 * MB  # the string was not sent to another tab
        newcomer = await _connected(app)
        await _works(newcomer)
        for c in (bystander, hostile, newcomer):
            await c.close()

    _run(go())


# --- uploads (viser's FileTransferStartUpload / FileTransferPart) -------------------


async def _upload(
    c: ViserClient, name: str, content: bytes, part: int = MB, button: str | None = None
) -> None:
    transfer = str(uuidlib.uuid4())
    parts = [content[i : i + part] for i in range(0, len(content), part)]
    button = await c.uuid(UPLOAD_LABEL) if button is None else button
    start = {
        "type": "FileTransferStartUpload",
        "source_component_uuid": button,
        "transfer_uuid": transfer,
        "filename": name,
        "mime_type": "application/json",
        "part_count": len(parts),
        "size_bytes": len(content),
    }
    await c.send(encode(start))
    for i, p in enumerate(parts):
        msg = {
            "type": "FileTransferPart",
            "source_component_uuid": button,
            "transfer_uuid": transfer,
            "part_index": i,
            "content": p,
        }
        await c.send(encode(msg))


@pytest.mark.parametrize(
    ("name", "content"),
    [
        pytest.param("big.json", b"{" + b" " * (11 * MB), id="over-10MB"),
        pytest.param("latin1.json", '{"preset": "paper", "note": "Gauß"}'.encode("latin-1"), id="not-utf8"),
        pytest.param("binary.json", random.Random(3).randbytes(50_000), id="random-bytes"),
    ],
)
def test_bad_uploads_give_one_line_in_the_page(app: DashApp, name: str, content: bytes) -> None:
    async def go() -> None:
        bystander = await _connected(app)
        hostile = await _connected(app)
        await _upload(hostile, name, content)
        assert await hostile.wait_for(
            lambda: any(t.startswith(f"✖ could not load **{name}**") for t in hostile.markdown.values()), 30
        ), "no message in the page"
        message = next(t for t in hostile.markdown.values() if t.startswith("✖ could not load"))
        assert "\n" not in message and len(message) < 500
        await _works(bystander)
        await _works(hostile)
        for c in (bystander, hostile):
            await c.close()

    _run(go())


# --- the log filters themselves -------------------------------------------------------


def test_netlog_install_is_idempotent_and_leaves_other_records_alone() -> None:
    from rip_dash.ui.web import netlog

    netlog.install()
    netlog.install()
    ws = logging.getLogger(netlog.HANDSHAKE_LOGGER)
    aio = logging.getLogger("asyncio")
    assert sum(isinstance(f, netlog.HandshakeFilter) for f in ws.filters) == 1
    assert sum(isinstance(f, netlog.BadMessageFilter) for f in aio.filters) == 1
    try:
        raise RuntimeError("a real bug")
    except RuntimeError:
        info = sys.exc_info()
    for name, msg in (
        (netlog.HANDSHAKE_LOGGER, "connection handler failed"),
        ("asyncio", "Task exception was never retrieved"),
    ):
        record = logging.LogRecord(name, logging.ERROR, __file__, 1, msg, (), info)
        assert logging.getLogger(name).filter(record)
        assert record.exc_info is info and record.levelno == logging.ERROR  # not raised in viser: untouched


# --- dropdowns, log sliders and uploads: values a browser cannot send ------------------


def _session_of(app: DashApp, before: set) -> object:
    """The session of the tab that connected after ``before`` was taken (per-tab mode)."""
    new = [s for k, s in list(app.sessions.items()) if k not in before]
    assert len(new) == 1, f"{len(new)} new sessions"
    return new[0]


def test_a_path_for_the_preset_is_refused_and_no_file_is_read(app: DashApp, monkeypatch) -> None:
    import rip_dash.plant.params as params_mod

    opened: list[str] = []
    real = params_mod._read_preset_text  # the one place a preset's text is read

    def spy(name):
        opened.append(str(name))
        return real(name)

    monkeypatch.setattr(params_mod, "_read_preset_text", spy)

    async def go() -> None:
        bystander = await _connected(app)
        before = set(app.sessions)
        hostile = await _connected(app)
        session = _session_of(app, before)
        r_before = session.setup.params.r
        for value in ("/etc/passwd", "../../../etc/passwd.json", "/tmp/x.json", "paper.json"):
            await hostile.send(gui_update(await hostile.uuid("preset"), value=value))
            assert await hostile.wait_for(
                lambda v=value: any(
                    f"preset: {v!r} is not one of its choices" in t for t in _errors_in_page(hostile)
                ),
                20,
            ), hostile.markdown
        assert not [name for name in opened if name not in params_mod.PRESETS], opened
        assert session.panel.preset_name == "paper" and session.panel.preset.value == "paper"
        assert session.setup.preset == "paper" and session.setup.params.r == r_before  # the state is kept
        await _works(hostile)  # and the tab still works
        await _works(bystander)
        for c in (bystander, hostile):
            await c.close()

    _run(go())


@pytest.mark.parametrize(("label", "value"), [("scenario", "bogus"), ("model", "bogus"), ("preset", "")])
def test_a_dropdown_value_that_is_no_option_is_put_back(app: DashApp, label: str, value: str) -> None:
    async def go() -> None:
        before = set(app.sessions)
        hostile = await _connected(app)
        session = _session_of(app, before)
        good = dict(session.values())
        await hostile.send(gui_update(await hostile.uuid(label), value=value))
        assert await hostile.wait_for(
            lambda: any(
                f"{label}: {value!r} is not one of its choices" in t for t in _errors_in_page(hostile)
            ),
            20,
        ), hostile.markdown
        assert session.wait_idle(10)
        assert session.values() == good  # the last good value stays
        assert getattr(session.panel, label).value != value  # and the widget shows it again
        await _works(hostile)  # no "internal error": the next cycles run
        assert "internal error" not in " ".join(hostile.markdown.values())
        await hostile.close()

    _run(go())


@pytest.mark.parametrize("position", [math.nan, math.inf, -math.inf, 1e308, 400.0])
def test_a_log_slider_position_that_is_no_finite_number_in_range_is_refused(
    app: DashApp, position: float, caplog
) -> None:
    async def go() -> None:
        before = set(app.sessions)
        hostile = await _connected(app)
        session = _session_of(app, before)
        n = await _settled_count(hostile)
        await hostile.send(gui_update(await hostile.uuid("   log₁₀ q22"), value=position))
        assert await hostile.wait_for(
            lambda: any("q22 (α): slider position" in t and "kept 1" in t for t in _errors_in_page(hostile)),
            20,
        ), hostile.markdown
        assert session.values()["q22"] == 1.0 and session.panel.inputs["q22"].value == "1"
        assert session.panel.log_sliders["q22"].value == 0.0  # back at log10(1)
        assert len(hostile.gains) == n  # nothing recomputed from it
        await _works(hostile)
        await hostile.close()

    with caplog.at_level(logging.WARNING):
        _run(go())
    assert "Traceback" not in caplog.text and "OverflowError" not in caplog.text


def test_an_upload_over_1mb_is_refused_by_size_and_not_kept(app: DashApp) -> None:
    from rip_dash.ui.panel.actions import MAX_UPLOAD_BYTES

    async def go() -> None:
        bystander = await _connected(app)
        before = set(app.sessions)
        hostile = await _connected(app)
        session = _session_of(app, before)
        old_button = session.export.upload
        content = b'{"params": {}, "pad": "' + b" " * (MAX_UPLOAD_BYTES + 10) + b'"}'  # valid JSON, too big
        # forget the button's label: the fresh button that replaces it is learnt from its create message
        await _upload(hostile, "big.json", content, button=hostile.labels.pop(UPLOAD_LABEL))
        assert await hostile.wait_for(
            lambda: any(
                "could not load **big.json**" in t and "over the 1 MB limit" in t
                for t in hostile.markdown.values()
            ),
            30,
        ), hostile.markdown
        # a fresh, empty button replaces it (soon: at once, the page's upload notification never ended)
        assert await hostile.wait_for(lambda: session.export.upload is not old_button, 10)
        assert session.export.upload.value.content == b""
        assert session.setup.preset == "paper" and session.values()["q22"] == 1.0  # nothing loaded
        # a file within the limit still loads, through the new button
        assert await hostile.wait_for(lambda: UPLOAD_LABEL in hostile.labels, 10)
        ok = b'{"params": {}, "design": {"q": [6.0, 9.0, 1.0, 0.0]}}'
        await _upload(hostile, "ok.json", ok)
        assert await hostile.wait_for(lambda: session.values()["q22"] == 9.0, 30), hostile.markdown
        assert await hostile.wait_for(lambda: session.export.upload.value.content == b"", 10)  # nor kept
        await _works(bystander)
        for c in (bystander, hostile):
            await c.close()

    _run(go())


@pytest.mark.parametrize(
    ("label", "value", "message"),
    [
        # (lp is disabled while "uniform rod" is ticked: a value for it is dropped, rip_dash.ui.web.guard)
        pytest.param("noise σ [°]", math.nan, "must be a finite number", id="noise-nan"),
        pytest.param("encoder counts [/rev]", 2.5, "must be a whole number", id="counts-fraction"),
        pytest.param("encoder counts [/rev]", math.inf, "must be a finite number", id="counts-inf"),
        pytest.param("d (delay the discrete design assumes) [samples]", 1.5, "whole number", id="d-fraction"),
        pytest.param("T_fb (FSF/LQR sample period) [ms]", -math.inf, "must be a finite number", id="ts-inf"),
    ],
)
def test_bad_numbers_for_the_rig_inputs_show_one_line(
    app: DashApp, label: str, value: float, message: str
) -> None:
    async def go() -> None:
        hostile = await _connected(app)
        n = await _settled_count(hostile)  # its first results may still be on their way
        await hostile.send(gui_update(await hostile.uuid(label), value=value))
        assert await hostile.wait_for(lambda: any(message in t for t in _errors_in_page(hostile)), 20), (
            hostile.markdown
        )
        assert "internal error" not in " ".join(_errors_in_page(hostile))
        assert len(hostile.gains) == n  # the last good gains stay
        await hostile.close()

    _run(go())
