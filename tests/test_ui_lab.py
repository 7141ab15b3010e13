"""The dashboard's Lab panel (issue 15) through the session's public seams, without a browser.

A session is built on a bare viser server with a lab (:class:`rip_dash.ui.lab.lab_panel.LabOptions`)
and driven through :class:`~rip_dash.ui.lab.lab_panel.LabPanel`'s seams: ``go`` / ``next`` /
``back``, ``check``, ``bind`` (the browser's student key), ``load_upload`` and ``start``.
Expected answers come from :func:`rip_dash.lab.grade.expected_answers`, as ``rip-dash lab grade``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import viser

from rip_dash.lab.classdb import ClassDB
from rip_dash.lab.grade import expected_answers
from rip_dash.ui.lab.inputs import input_names, is_locked, open_tab_html, shown_already, step_state, tab_path
from rip_dash.ui.lab.lab_panel import LAB_TAB, LabOptions, LabPanel
from rip_dash.ui.lab.run import LabSource, format_expected, load_source
from rip_dash.ui.lab.store import MemoryStore, MovePoller
from rip_dash.ui.page import RESULTS_LAYOUT
from rip_dash.ui.session import Session

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def paper_lab() -> LabSource:
    return load_source("paper")


@pytest.fixture(scope="module")
def expected(paper_lab: LabSource) -> dict:
    return expected_answers(paper_lab.lab)


def _session(server: viser.ViserServer, **options) -> Session:
    s = Session(server.gui, server.scene, lab=LabOptions(**options))
    assert s.wait_idle(30)
    return s


@pytest.fixture()
def store(tmp_path: Path) -> ClassDB:
    return ClassDB(tmp_path / "class.sqlite")


@pytest.fixture()
def lab_session(server: viser.ViserServer, paper_lab: LabSource, store: ClassDB) -> Iterator[Session]:
    s = _session(server, start=paper_lab, store=lambda: store)
    s.lab.bind("student-a")
    yield s
    s.stop()
    server.gui.reset()


def _answer(value: object) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def test_without_a_lab_only_the_chooser_is_built(server: viser.ViserServer) -> None:
    s = _session(server)
    try:
        assert s.lab.run is None and s.lab.boxes == {}
        assert s.lab.header is None  # the step's widgets come with a lab
        assert s.lab.next() is False and s.lab.check("unstable_pole", "1") is None
    finally:
        s.stop()
        server.gui.reset()


def test_a_step_applies_its_set_and_locks_its_inputs(lab_session: Session, paper_lab: LabSource) -> None:
    lab: LabPanel = lab_session.lab
    assert lab.run is not None and lab.run.step == 0
    assert not any(is_locked(lab_session.panel, n) for n in ("q11", "R", "omega0"))
    assert lab.go(2)  # LQR with Q1 = diag(6, 1, 1, 0), lock q and r
    values = lab_session.values()
    assert [values[k] for k in ("q11", "q22", "q33", "q44")] == [6.0, 1.0, 1.0, 0.0]
    assert values["R"] == 1.0 and values["scenario"] == "balance"
    assert math.isclose(values["alpha0"], 5.0)
    assert set(lab.locked) == {"q11", "q22", "q33", "q44", "R"}
    assert all(is_locked(lab_session.panel, n) for n in lab.locked)
    state = step_state(paper_lab.lab, lab.run.step)
    assert shown_already(lab_session.panel, lab_session.setup.params, *state)  # nothing to resend
    assert not shown_already(lab_session.panel, lab_session.setup.params, *step_state(paper_lab.lab, 3))
    assert not is_locked(lab_session.panel, "omega0")
    assert lab.back()  # the FSF step: omega0 locked, q and R free again
    assert lab.locked == ("omega0",) and is_locked(lab_session.panel, "omega0")
    assert not is_locked(lab_session.panel, "q22") and not is_locked(lab_session.panel, "R")
    assert lab_session.values()["omega0"] == 10.0
    assert lab_session.wait_idle(30) and lab_session.error is None


def test_the_step_opens_its_results_tab_and_the_lab_tab() -> None:
    assert tab_path("Responses", RESULTS_LAYOUT) == ("Responses",)
    assert tab_path("Table 1", RESULTS_LAYOUT) == ("Poles", "Table 1")
    assert tab_path("Region of attraction", RESULTS_LAYOUT) == ("Analysis", "Attraction")
    html = open_tab_html((LAB_TAB, "Poles", "Table 1"), "n-1")
    assert html.startswith("<img") and "&quot;Table 1&quot;" in html and "<script" not in html
    x0 = ("theta0", "alpha0", "thetadot0", "alphadot0")
    assert input_names(["q", "r", "x0"]) == ("q11", "q22", "q33", "q44", "R", *x0)


def test_right_wrong_and_the_expected_value_after_the_reveal_rule(
    lab_session: Session, paper_lab: LabSource, expected: dict
) -> None:
    lab = lab_session.lab
    assert paper_lab.lab.reveal == 2
    assert lab.check("unstable_pole", "  ") is None  # nothing typed: not a try
    assert "answer first" in lab.feedback["unstable_pole"].content
    first = lab.check("unstable_pole", "1.0")
    assert first is not None and not first.correct and first.expected is None
    assert "try again" in lab.feedback["unstable_pole"].content
    second = lab.check("unstable_pole", "not a number")
    assert second is not None and not second.correct and second.tries == 2
    assert second.expected == format_expected(expected["unstable_pole"])
    assert second.expected in lab.feedback["unstable_pole"].content
    third = lab.check("unstable_pole", _answer(expected["unstable_pole"]))
    assert third is not None and third.correct and lab.feedback["unstable_pole"].content == "✔ correct"
    choice = lab.check("n_unstable", "one")  # a choice: its option's text
    assert choice is not None and choice.correct
    for hostile in ("nan", "1e309", "x" * 20_000, "<img src=x onerror=alert(1)>"):
        result = lab.check("unstable_pole", hostile)
        assert result is not None and not result.correct
    assert lab.run is not None and lab.run.score() == (1, len(paper_lab.lab.questions))


def test_a_reloaded_tab_resumes_from_the_store(
    server: viser.ViserServer, lab_session: Session, paper_lab: LabSource, store: ClassDB, expected: dict
) -> None:
    lab = lab_session.lab
    joined = store.progress(paper_lab.id, "student-a")
    assert joined is not None and joined.step == 0 and joined.name == ""  # a row before any name
    lab.set_name("Ada <b>L</b>")
    lab.go(3)
    assert lab.check("q2_k_alpha", _answer(expected["q2_k_alpha"])).correct
    assert not lab.check("q2_alpha_overshoot", "-1").correct
    row = store.progress(paper_lab.id, "student-a")
    assert row is not None and row.step == 3 and row.name == "Ada <b>L</b>"
    lab_session.lab.stop()
    again = Session(server.gui, server.scene, lab=LabOptions(start=paper_lab, store=lambda: store))
    try:
        assert again.lab.run is not None and again.lab.run.step == 0  # before the browser answered
        assert again.lab.bind("student-a")
        run = again.lab.run
        assert run.step == 3 and run.name == "Ada <b>L</b>" and again.lab.name_box.value == run.name
        assert again.lab.boxes["q2_k_alpha"].value == _answer(expected["q2_k_alpha"])
        assert again.lab.feedback["q2_k_alpha"].content == "✔ correct"
        assert "try again" in again.lab.feedback["q2_alpha_overshoot"].content
        assert set(again.lab.locked) == {"q11", "q22", "q33", "q44", "R"}
        assert again.values()["q11"] == 1.0  # Q2's set applied again
        other = ClassDB(store.path).progress(paper_lab.id, "student-b")
        assert other is None  # another browser's key has no row
    finally:
        again.stop()


def test_a_bad_upload_says_file_and_line_and_keeps_the_session(lab_session: Session) -> None:
    lab = lab_session.lab
    lab.go(2)
    before = lab_session.values()
    cases = [
        (b'title = "x"\n[[step]\n', "bad.toml:2"),  # TOML syntax
        (b'title = "x"\n\n[[step]]\ntitle = "s"\nset = { nosuch = 1 }\n', "bad.toml:5"),
        (b"\xff\xfe not text", "not a UTF-8 text file"),
        (b"#" * (10 * 1024 * 1024), "10.0 MB"),
    ]
    for content, message in cases:
        assert lab.load_upload("bad.toml", content) is False
        assert message in lab.message.content, lab.message.content
        assert lab.run is not None and lab.run.source.name == "paper" and lab.run.step == 2
        assert lab_session.values() == before
    hostile = (
        b'title = "<img src=x onerror=alert(1)>"\n[[step]]\n'
        b'title = "<script>x</script>"\ntext = "<b>hi</b>"\n'
    )
    assert lab.load_upload("<i>evil</i>.toml", hostile)
    assert lab.run.source.name == "<i>evil</i>.toml" and lab.run.step == 0
    assert "<img" not in lab.header.content and "<i>" not in lab.message.content
    assert "<script" not in lab.view.text.content


def test_a_class_move_moves_each_session_once_per_generation(
    server: viser.ViserServer, paper_lab: LabSource
) -> None:
    store, poller = MemoryStore(), MovePoller(every=3600.0)
    moves: list[tuple[int, int]] = []
    store.move_everyone(paper_lab.id, 1)  # a move made before: not a change
    stop = poller.listen(store, paper_lab.id, lambda g, k: moves.append((g, k)))
    assert poller.poll() == 0 and moves == []
    generation = store.move_everyone(paper_lab.id, 4)
    assert poller.poll() == 1 and poller.poll() == 0
    assert moves == [(generation, 4)]
    stop()
    store.move_everyone(paper_lab.id, 2)
    assert poller.poll() == 0 and moves == [(generation, 4)]


def test_a_session_follows_the_teachers_move(
    server: viser.ViserServer, lab_session: Session, paper_lab: LabSource, store: ClassDB
) -> None:
    from rip_dash.ui.lab.store import poller

    store.move_everyone(paper_lab.id, 5)
    poller().poll()
    assert lab_session.lab.run.step == 5
    assert store.progress(paper_lab.id, "student-a").step == 5
    box = lab_session.panel.inputs["alpha0"]  # set by the step (5 deg), not locked
    box.value = 7.0  # the student tries another start; the teacher moves the class to this step again
    store.move_everyone(paper_lab.id, 5)
    poller().poll()
    assert lab_session.lab.run.step == 5 and box.value == 7.0  # not set anew


def test_a_shared_session_stores_nothing_per_student(server: viser.ViserServer, paper_lab: LabSource) -> None:
    store = MemoryStore()
    s = _session(server, start=paper_lab, store=lambda: store, shared=True)
    try:
        assert s.lab.bind("student-a") is False and s.lab.student is None
        assert not s.lab.name_box.visible
        assert s.lab.next() and s.lab.run.step == 1
        assert s.lab.check("fsf_k_alpha", "1") is not None
        assert store.progress(paper_lab.id, "student-a") is None
    finally:
        s.stop()
        server.gui.reset()


def test_serve_refuses_a_bad_lab_with_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('title = "x"\n[[step]]\ntitle = 3\n')
    out = subprocess.run(
        [sys.executable, "-m", "rip_dash", "serve", "--lab", str(bad), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 2
    assert f"{bad}:3:" in out.stderr


def test_an_identify_step_offers_its_recording_for_download(
    server: viser.ViserServer, store: ClassDB
) -> None:
    """your-rig's identify step gives the student the rig's recording (to fit in the Rig tab):
    the very file the lab's own identification reads; a step without one offers nothing."""
    source = load_source("your-rig")
    s = _session(server, start=source, store=lambda: store)
    try:
        s.lab.bind("student-r")
        first = source.lab.steps[0]
        assert first.identify is not None and s.lab.recording == first.identify["recording"]

        class Tab:
            def __init__(self) -> None:
                self.sent: list[tuple[str, bytes, bool]] = []

            def send_file_download(self, name: str, data: bytes, save_immediately: bool = False) -> None:
                self.sent.append((name, data, save_immediately))

        tab = Tab()
        assert s.lab.send_recording(tab)
        assert tab.sent == [("your-rig.csv", first.identify["recording"].read_bytes(), True)]
        later = next(k for k, step in enumerate(source.lab.steps) if step.identify is None)
        s.lab.go(later)
        assert s.lab.recording is None and not s.lab.send_recording(tab)
    finally:
        s.stop()
        server.gui.reset()


def test_a_locked_input_holds_against_a_hand_written_client(paper_lab: LabSource, store: ClassDB) -> None:
    """The page disables a step's locked inputs; a client that writes its own websocket messages
    can still send a value (viser applies it), so rip_dash.ui.web.guard drops it on the server.
    Sent through viser's own update handler, the path of every client message."""
    import asyncio

    from viser import _messages

    from rip_dash.ui.web import guard

    assert guard.install()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    s = _session(server, start=paper_lab, store=lambda: store)
    try:
        assert s.lab.go(2)  # Q1 locked
        box = s.panel.weights["q22"].text

        def send(updates: dict) -> None:
            msg = _messages.GuiUpdateMessage(box._impl.uuid, updates)
            asyncio.run(server.gui._handle_gui_updates(0, msg))

        before = box.value
        send({"value": "9"})  # a value for a disabled input
        send({"disabled": False})  # un-disabling it
        assert box.value == before != "9" and box.disabled
        assert s.lab.go(0)  # unlocked on the FSF step: the same message is taken
        send({"value": "9"})
        assert box.value == "9"
    finally:
        s.stop()
        server.stop()
