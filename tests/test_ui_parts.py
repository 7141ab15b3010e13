"""The dashboard's viser-free parts, each through its public seam, with plain Python.

The recompute worker, the run history, the sent-value cache of the results
view, the action table and the parsing of typed weights. No server, no
browser, no sleeping on fixed times (threads are synchronised with events).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from contextlib import nullcontext
from types import SimpleNamespace

import pytest

from rip_dash.errors import RipDashError
from rip_dash.plant.params import load_preset
from rip_dash.ui.panel.actions import ActionId, ActionTable
from rip_dash.ui.panel.controls import CONTROL_BY_NAME
from rip_dash.ui.panel.numtext import NumberTextError, format_number, is_settled_text, parse_number
from rip_dash.ui.panel.values import default_values
from rip_dash.ui.results.history import GESTURE_GAP, RunHistory
from rip_dash.ui.results.pipeline import Pipeline
from rip_dash.ui.results.results_view import SentCache
from rip_dash.ui.web.tabs import NestedTabs, TabSpec
from rip_dash.ui.web.upload import UploadSlot
from rip_dash.ui.web.worker import Worker

# --- the worker ---------------------------------------------------------------------------


def test_worker_burst_gives_at_most_two_runs_and_the_last_values_win() -> None:
    latest = {"value": 0}
    seen: list[int] = []
    running, release = threading.Event(), threading.Event()

    def job() -> None:
        seen.append(latest["value"])  # a run reads the latest inputs when it starts
        running.set()
        release.wait(10)

    worker = Worker(job)
    try:
        worker.request()
        assert running.wait(10)  # the first run is under way (and held there)
        for i in range(1, 101):  # a burst of 100 changes meanwhile
            latest["value"] = i
            worker.request()
        assert not worker.idle
        release.set()
        assert worker.wait_idle(10)
        assert seen == [0, 100]  # one more run, with the last values
        assert worker.cycles == 2 and worker.idle
    finally:
        release.set()
        worker.stop()


def test_worker_survives_a_failing_job_and_reports_it(caplog: pytest.LogCaptureFixture) -> None:
    calls: list[int] = []
    errors: list[BaseException] = []

    def job() -> None:
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")

    worker = Worker(job, on_error=errors.append)
    try:
        with caplog.at_level(logging.ERROR, logger="rip_dash.ui"):
            worker.request()
            assert worker.wait_idle(10)
        assert len(errors) == 1 and str(errors[0]) == "boom"
        assert any("recompute failed" in r.message for r in caplog.records)
        worker.request()  # still alive
        assert worker.wait_idle(10) and len(calls) == 2
    finally:
        worker.stop()


def test_worker_stop_joins_the_thread_and_drops_pending_requests() -> None:
    running, release = threading.Event(), threading.Event()
    calls: list[int] = []

    def job() -> None:
        calls.append(1)
        running.set()
        release.wait(10)

    worker = Worker(job)
    worker.request()
    assert running.wait(10)
    worker.request()  # pending
    threading.Timer(0.05, release.set).start()  # the run in progress may finish
    worker.stop()
    assert not worker.alive and worker.stopped
    assert calls == [1]  # the pending request was dropped
    worker.request()  # after stop: nothing runs, nothing raises
    assert not worker.alive


def test_worker_last_request_uses_its_clock() -> None:
    now = {"t": 12.5}
    worker = Worker(lambda: None, clock=lambda: now["t"])
    try:
        assert worker.last_request == -math.inf
        worker.request()
        assert worker.last_request == 12.5
    finally:
        worker.stop()


# --- the run history ----------------------------------------------------------------------


def _run(status: str = "ok") -> SimpleNamespace:
    return SimpleNamespace(status=status)


def test_history_previous_setting_follows_the_gesture_gap() -> None:
    h = RunHistory()
    a, b, c, d = _run(), _run(), _run(), _run()
    assert h.record({"lqr": a}, 0.0) == []
    assert h.shown == {"lqr": a} and h.previous == {}
    h.record({"lqr": b}, 0.3)  # the same drag: a stays the setting before it
    assert h.previous == {}
    h.record({"lqr": c}, 0.3 + GESTURE_GAP + 0.01)  # a pause: a new gesture
    assert h.previous == {"lqr": b} and h.shown == {"lqr": c}
    h.record({"lqr": d}, 0.3 + GESTURE_GAP + 0.01 + GESTURE_GAP)  # exactly the gap: same gesture
    assert h.previous == {"lqr": b}


def test_history_keeps_the_last_good_run_when_a_run_fails() -> None:
    h = RunHistory()
    good, bad, never = _run(), _run("diverged"), _run("diverged")
    h.record({"fsf": good, "pid": never}, 0.0)
    assert h.shown["pid"] is never  # no good one to keep: the failed run is shown
    kept = h.record({"fsf": bad, "pid": never}, 0.1)
    assert kept == ["fsf"]
    assert h.shown["fsf"] is good and h.good["fsf"] is good
    fresh = _run()
    assert h.record({"fsf": fresh}, 0.2) == [] and h.shown["fsf"] is fresh


# --- the sent-value cache -----------------------------------------------------------------


class _Handle:
    """Stands in for a viser handle: counts the assignments (each one a message)."""

    def __init__(self) -> None:
        object.__setattr__(self, "assigned", [])

    def __setattr__(self, name: str, value: object) -> None:
        self.assigned.append((name, value))
        object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:  # like a dataclass handle: equal, yet distinct widgets
        return isinstance(other, _Handle)

    __hash__ = None  # type: ignore[assignment]  # unhashable, as dataclass handles are


def test_sent_cache_sends_only_what_changed_per_handle_and_attribute() -> None:
    import numpy as np

    cache = SentCache()
    a, b = _Handle(), _Handle()
    assert cache.put(a, "content", "x")
    assert not cache.put(a, "content", "x")  # same value: nothing sent
    assert cache.put(b, "content", "x")  # another handle (equal, but not the same object)
    assert cache.put(a, "data", (np.array([1.0, np.nan]),))
    assert not cache.put(a, "data", (np.array([1.0, np.nan]),))  # arrays compare by value, NaN == NaN
    assert cache.put(a, "data", (np.array([1.0, 2.0]),))
    assert cache.put(a, "scales", None)  # None is a value like any other
    assert not cache.put(a, "scales", None)
    assert cache.put(a, "content", "y")
    assert [n for n, _ in a.assigned] == ["content", "data", "data", "scales", "content"]
    assert [n for n, _ in b.assigned] == ["content"]
    assert cache.sent == 6 and cache.skipped == 3
    cache.close()
    assert not cache.put(a, "content", "z") and a.content == "y"  # closed: nothing more is sent


def test_sent_cache_sends_in_the_order_it_records_across_threads() -> None:
    # thread A's assignment is slow (it waits up to 0.5 s for thread B to finish); B puts a newer
    # value meanwhile. The page must end on B's value, the one the cache holds as sent.
    b_done = threading.Event()

    class Slow:
        def __init__(self) -> None:
            self.values: list[str] = []

        def __setattr__(self, name: str, value: object) -> None:
            if name == "content":
                if value == "a":
                    b_done.wait(0.5)
                self.values.append(value)  # type: ignore[arg-type]
            object.__setattr__(self, name, value)

    cache, handle = SentCache(), Slow()
    a = threading.Thread(target=cache.put, args=(handle, "content", "a"))
    a.start()
    while not cache.sent:  # A has recorded "a" and is assigning it
        pass
    b = threading.Thread(target=lambda: (cache.put(handle, "content", "b"), b_done.set()))
    b.start()
    a.join(5)
    b.join(5)
    assert handle.values == ["a", "b"] and handle.content == "b"
    assert not cache.put(handle, "content", "b")  # what the cache holds is what the page shows


# --- the action table ---------------------------------------------------------------------


def test_action_table_dispatches_by_id_not_label(caplog: pytest.LogCaptureFixture) -> None:
    called: list[tuple[str, object]] = []
    table = ActionTable({ActionId.RESTART: lambda e: called.append(("restart", e))})
    table.register(ActionId.PAUSE, lambda e: called.append(("pause", e)))
    assert ActionId.PAUSE in table and ActionId.TAP not in table
    assert table.dispatch("restart", "event")
    assert table.dispatch(ActionId.PAUSE)
    assert called == [("restart", "event"), ("pause", None)]
    with caplog.at_level(logging.WARNING, logger="rip_dash.ui"):
        assert not table.dispatch("Restart")  # a label is not an id
        assert not table.dispatch("tap")  # an id without a handler
        assert not table.dispatch("")
    assert called == [("restart", "event"), ("pause", None)]
    assert sum("no handler" in r.message for r in caplog.records) == 3


# --- typed weights ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [("1e-3", 0.001), ("1E-3", 0.001), (" 2.5 ", 2.5), (".5", 0.5), ("0", 0.0), ("1e3", 1000.0), ("+7", 7.0)],
)
def test_parse_number_reads_scientific_notation(text: str, value: float) -> None:
    assert parse_number(text, CONTROL_BY_NAME["q22"]) == value


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("q22", "abc", "q22: 'abc' is not a number"),
        ("q22", "", "is not a number"),
        ("q22", "1e", "is not a number"),
        ("q22", "1_000", "is not a number"),
        ("q22", "nan", "q22 must be finite"),
        ("q22", "-inf", "q22 must be finite"),
        ("q22", "1e309", "q22 must be finite"),  # overflows to inf
        ("q22", "-1", "q22 must be >= 0, got -1"),
        ("R", "0", "R must be > 0, got 0"),
        ("R", "-1e-3", "R must be > 0, got -1e-3"),
        ("q11", "9" * 100, "…"),  # 10 MB of text gets a short message too
    ],
)
def test_parse_number_rejects_with_a_one_line_message(name: str, text: str, message: str) -> None:
    with pytest.raises(NumberTextError) as info:
        parse_number(text, CONTROL_BY_NAME[name])
    assert message in str(info.value) and "\n" not in str(info.value)
    assert len(str(info.value)) < 160
    assert isinstance(info.value, RipDashError)


def test_limits_come_from_the_controls() -> None:
    for name in ("q11", "q22", "q33", "q44"):
        ctl = CONTROL_BY_NAME[name]
        assert ctl.kind == "log" and ctl.minimum == 0.0 and not ctl.exclusive_minimum
    R = CONTROL_BY_NAME["R"]
    assert R.kind == "log" and R.minimum == 0.0 and R.exclusive_minimum
    assert parse_number("1e-300", R) == 1e-300  # > 0 is all R needs


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.001, "0.001"), (1e-5, "1e-5"), (12.0, "12"), (2.5e16, "2.5e16"), (0.0, "0"), (-0.0, "0"), (1.0, "1")],
)
def test_format_number_is_canonical_and_reads_back(value: float, text: str) -> None:
    assert format_number(value) == text
    assert float(format_number(value)) == value


def test_half_typed_text_is_not_rewritten() -> None:
    for text in ("0.", "0.00", "1e", "1e-", "-", "0.10", ""):
        assert not is_settled_text(text), text
    for text in ("1e-3", "10", "0.5", "1E3", " 2 "):
        assert is_settled_text(text), text


# ---------------------------------------------------------------------- the upload slot
class _FakeButton:
    def __init__(self, n: int) -> None:
        self.n, self.removed = n, False

    def remove(self) -> None:
        self.removed = True


def _slot(delay: float) -> tuple[UploadSlot, list[_FakeButton]]:
    built: list[_FakeButton] = []

    def build() -> _FakeButton:
        built.append(_FakeButton(len(built)))
        return built[-1]

    return UploadSlot(nullcontext(), build, delay=delay), built


def test_an_upload_slot_keeps_its_button_until_the_delay_then_renews_it_once() -> None:
    slot, built = _slot(0.2)
    first = slot.button
    slot.renew_later()
    slot.renew_later()  # a second upload meanwhile: the same renewal covers it
    assert slot.button is first and not first.removed and slot.pending
    deadline = time.monotonic() + 10
    while slot.pending and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not slot.pending
    assert len(built) == 2 and slot.button is built[1] and first.removed and not built[1].removed


def test_a_closed_upload_slot_renews_nothing() -> None:
    slot, built = _slot(0.05)
    slot.renew_later()
    slot.close()
    assert not slot.pending
    slot.renew()
    slot.renew_later()
    assert len(built) == 1 and not built[0].removed and not slot.pending


def test_an_upload_slot_refuses_a_negative_delay() -> None:
    with pytest.raises(RipDashError, match="delay"):
        _slot(-1.0)


# ---------------------------------------------------------------------- the recompute pipeline
class _FakeInputs:
    def __init__(self) -> None:
        self._values = default_values(load_preset("paper"))

    def problem(self) -> str | None:
        return None

    def values(self) -> dict:
        return dict(self._values)


class _FakeView:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def show_main(self, results, shown, previous, note="", overlays=()) -> None:
        self.calls.append("main")

    def show_details(self, results) -> None:
        self.calls.append("details")

    def show_error(self, message: str) -> None:
        self.calls.append(f"error: {message}")


class _FakeFollower:
    def __init__(self, last: float) -> None:
        self.last_scene_message = last
        self.followed: list[dict] = []

    def follow(self, runs: dict) -> None:
        self.followed.append(runs)

    def set_max_time(self, duration: float) -> None:
        pass


def test_the_pipeline_publishes_urgent_views_then_details_then_the_scene() -> None:
    view, follower = _FakeView(), _FakeFollower(0.0)
    pipeline = Pipeline(_FakeInputs(), lambda: (load_preset("paper"), None), view, lambda: follower)
    try:
        pipeline.request()
        assert pipeline.worker.wait_idle(30)
        assert view.calls == ["main", "details"] and pipeline.error is None
        assert pipeline.results is not None and set(follower.followed[-1]) == set(pipeline.results.runs)
    finally:
        pipeline.stop()


def test_a_stopped_pipeline_ends_its_wait_for_a_quiet_scene_and_publishes_nothing() -> None:
    """The wait for a quiet scene is a wait on the stop event: a sleep would outlive stop()'s join."""
    view, follower = _FakeView(), _FakeFollower(time.perf_counter() + 1e9)  # the scene never goes quiet
    computed = threading.Event()

    def compute(*args, **kwargs):
        computed.set()
        return SimpleNamespace(runs={}, problems={})  # what a cycle reads before its wait

    pipeline = Pipeline(
        _FakeInputs(),
        lambda: (load_preset("paper"), None),
        view,
        lambda: follower,
        compute=compute,
        quiet=1000.0,
    )
    pipeline.request()
    assert computed.wait(30)
    pipeline.stop()
    assert not pipeline.worker.alive and view.calls == [] and pipeline.results is None


def test_bad_input_reaches_the_status_line_and_keeps_no_results() -> None:
    view, follower = _FakeView(), _FakeFollower(0.0)
    inputs = _FakeInputs()
    inputs._values["duration"] = -1.0
    pipeline = Pipeline(inputs, lambda: (load_preset("paper"), None), view, lambda: follower)
    try:
        pipeline.request()
        assert pipeline.worker.wait_idle(30)
        assert pipeline.error is not None and view.calls == [f"error: {pipeline.error}"]
        assert pipeline.results is None and follower.followed == []
    finally:
        pipeline.stop()


# ---------------------------------------------------------------------- nested tabs
class _FakeTabGroup:
    def __init__(self, log: list[str], prefix: str = "") -> None:
        self.log, self.prefix = log, prefix

    def add_tab(self, label: str) -> nullcontext:
        self.log.append(self.prefix + label)
        return nullcontext(self.prefix + label)


class _FakeGui:
    def __init__(self, log: list[str]) -> None:
        self.log = log

    def add_tab_group(self) -> _FakeTabGroup:
        return _FakeTabGroup(self.log, prefix="  ")


def test_nested_tabs_are_made_in_layout_order_and_found_by_view_key() -> None:
    log: list[str] = []
    layout = (TabSpec("A"), TabSpec("G", (("long view name", "short"), ("b", "b"))), TabSpec("C"))
    tabs = NestedTabs(_FakeGui(log), _FakeTabGroup(log), layout)
    assert log == ["A", "G", "  short", "  b", "C"]
    assert tabs.keys() == ["A", "long view name", "b", "C"]
    assert tabs.label("long view name") == "short" and "G" not in tabs and "b" in tabs
    with pytest.raises(RipDashError, match="no tab for the view 'G'"):
        tabs["G"]
    with pytest.raises(RipDashError, match="two tabs"):
        NestedTabs(_FakeGui([]), _FakeTabGroup([]), (TabSpec("A"), TabSpec("G", (("A", "a"),))))


def test_the_page_layout_fits_every_results_view_in_four_top_tabs() -> None:
    from rip_dash.ui.analysis.analysis_views import TABS as ANALYSIS_TABS
    from rip_dash.ui.page import RESULTS_LAYOUT

    tabs = NestedTabs(_FakeGui([]), _FakeTabGroup([]), RESULTS_LAYOUT)
    assert [spec.label for spec in RESULTS_LAYOUT] == ["Responses", "Poles", "Rig", "Analysis"]
    for key in ("Responses", "Poles & analysis", "Table 1", "Rig", *ANALYSIS_TABS):
        assert key in tabs
