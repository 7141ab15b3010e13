"""The teacher's view (rip_dash.ui.web.teacher) and ``rip-dash lab results``: the token, the
escaping of what students typed, the CSV against the command line's, "move everyone", and
``rip-dash serve`` starting it next to the dashboard."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from rip_dash.cli import main
from rip_dash.lab.classdb import ClassDB
from rip_dash.lab.classview import JSON_ANSWER, class_table, table_csv
from rip_dash.lab.model import load_lab
from rip_dash.ui.web.teacher import TeacherError, TeacherServer, start_teacher, teacher_port

ROOT = Path(__file__).resolve().parents[1]
HOSTILE_NAME = '<img src=x onerror="alert(1)">Eve & "co"'
HOSTILE_ANSWER = "</td><script>alert('x')</script>"


def _get(url: str, data: bytes | None = None) -> tuple[int, bytes, dict[str, str]]:
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"} if data else {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), dict(exc.headers)


def _post(url: str, body: Any) -> tuple[int, Any]:
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    status, data, _ = _get(url, raw)
    try:
        return status, json.loads(data)
    except ValueError:
        return status, data


@pytest.fixture
def class_db(tmp_path: Path) -> Path:
    path = tmp_path / "class.sqlite"
    db = ClassDB(path)
    db.join("paper", "key-ann", "Ann")
    db.join("paper", "key-eve", HOSTILE_NAME)
    db.set_step("paper", "key-ann", 2)
    db.answer("paper", "key-ann", "unstable_pole", 0, "8.9", True, "a1")
    db.answer("paper", "key-ann", "fsf_k_alpha", 1, "=HYPERLINK(1)", False, "a2")
    db.answer("paper", "key-eve", "unstable_pole", 0, HOSTILE_ANSWER, False, "e1")
    db.answer("paper", "key-eve", "n_unstable", 0, "1e309", False, "e2")
    db.answer("paper", "key-eve", "fsf_slowest", 1, "z" * 10_000, False, "e3")
    return path


@pytest.fixture
def teacher(class_db: Path) -> TeacherServer:
    server = start_teacher(class_db, "paper", "127.0.0.1", 0)
    yield server
    server.stop()


def test_only_the_token_opens_the_view(teacher: TeacherServer) -> None:
    base = f"http://127.0.0.1:{teacher.port}"
    wrong = "A" * len(teacher.token)
    paths = ["/", "/table.json", f"/{wrong}/", f"/{wrong}/table.json", f"/{wrong}/results.csv"]
    paths += [f"/{teacher.token[:-1]}/", f"/x{teacher.token}/table.json", f"/{teacher.token}x/"]
    for path in paths:
        status, body, _ = _get(base + path)
        assert status == 403, path
        assert b"Ann" not in body
    status, _ = _post(f"{base}/{wrong}/move", {"lab": "paper", "step": 1})
    assert status == 403
    assert ClassDB(teacher.db.path).class_move("paper") is None
    status, body, headers = _get(teacher.url)
    assert status == 200 and b"Ann" in body
    assert "script-src 'self'" in headers["Content-Security-Policy"]
    assert headers["Referrer-Policy"] == "no-referrer" and headers["Cache-Control"] == "no-store"


def test_the_page_escapes_what_students_typed(teacher: TeacherServer) -> None:
    status, body, _ = _get(teacher.url)
    page = body.decode()
    assert status == 200
    assert HOSTILE_NAME not in page and HOSTILE_ANSWER not in page
    assert "&lt;img src=x onerror=&quot;alert(1)&quot;&gt;Eve &amp; &quot;co&quot;" in page
    assert "&lt;/td&gt;&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    assert page.count("<script") == 1 and '<script src="teacher.js"></script>' in page  # no inline script
    assert "http" not in page.split("<body>")[1]  # nothing fetched from elsewhere (no CDN)
    status, script, headers = _get(teacher.url + "teacher.js")
    assert status == 200 and headers["Content-Type"].startswith("text/javascript")
    assert b"innerHTML" not in script and b"textContent" in script  # a student's text is never HTML


def test_json_table(teacher: TeacherServer) -> None:
    status, body, headers = _get(teacher.url + "table.json")
    data = json.loads(body)
    assert status == 200 and headers["Content-Type"] == "application/json"
    lab = load_lab("paper")
    assert data["lab"] == "paper" and data["steps"] == len(lab.steps)
    assert [q["id"] for q in data["questions"]] == list(lab.questions)
    ann, eve = data["rows"]
    assert (ann["name"], ann["step"], ann["score"]) == ("Ann", 2, 1)
    assert ann["answers"]["unstable_pole"] == {"given": "8.9", "length": 3, "correct": True, "tries": 1}
    assert eve["name"] == HOSTILE_NAME and eve["answers"]["unstable_pole"]["given"] == HOSTILE_ANSWER
    assert eve["answers"]["n_unstable"]["given"] == "1e309"
    long = eve["answers"]["fsf_slowest"]
    assert long["given"] == "z" * JSON_ANSWER and long["length"] == 10_000
    status, body, _ = _get(teacher.url + "table.json?lab=nope")
    assert status == 400 and "unknown lab" in json.loads(body)["error"]


def test_csv_download_equals_lab_results_csv(teacher: TeacherServer, class_db: Path) -> None:
    status, body, headers = _get(teacher.url + "results.csv")
    assert status == 200 and headers["Content-Type"] == "text/csv; charset=utf-8"
    assert headers["Content-Disposition"] == 'attachment; filename="paper.csv"'
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "rip_dash", "lab", "results", "--class-db", str(class_db), "--csv"]
    proc = subprocess.run(cmd, capture_output=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == body
    proc = subprocess.run([*cmd, "--lab", "paper"], capture_output=True, env=env, timeout=120)
    assert proc.stdout == body
    rows = list(csv.reader(io.StringIO(body.decode())))
    assert rows[0][:6] == ["name", "step", "score", "of", "unstable_pole", "unstable_pole correct"]
    ann, eve = (dict(zip(rows[0], r, strict=True)) for r in rows[1:])
    assert (ann["name"], ann["step"], ann["score"], ann["unstable_pole correct"]) == ("Ann", "3", "1", "yes")
    assert ann["fsf_k_alpha"] == "'=HYPERLINK(1)"  # a formula is not run by a spreadsheet
    assert ann["n_unstable"] == "" and ann["n_unstable correct"] == ""
    assert eve["name"] == HOSTILE_NAME and eve["unstable_pole"] == HOSTILE_ANSWER
    assert eve["fsf_slowest"] == "z" * 10_000 and eve["n_unstable"] == "1e309"


def test_move_everyone_writes_the_database(teacher: TeacherServer, class_db: Path) -> None:
    status, data = _post(teacher.url + "move", {"lab": "paper", "step": 4})
    assert status == 200 and data == {"generation": 1, "step": 4, "lab": "paper"}
    assert ClassDB(class_db).class_move("paper") == (1, 4)
    status, data = _post(teacher.url + "move", {"lab": "paper", "step": 0})
    assert data["generation"] == 2 and ClassDB(class_db).class_move("paper") == (2, 0)
    status, body, _ = _get(teacher.url + "table.json")
    assert json.loads(body)["move"] == {"generation": 2, "step": 0}
    steps = len(load_lab("paper").steps)
    bad_bodies: list[Any] = [{"lab": "paper", "step": s} for s in (steps, -1, "1", True, 1.5)]
    bad_bodies += [{"lab": "other", "step": 1}, {"step": 1}, [1], b"{nope", b"\xff"]
    for bad in bad_bodies:
        status, data = _post(teacher.url + "move", bad)
        assert status == 400 and data["error"], bad
    status, data = _post(teacher.url + "move", b"x" * 10_000)
    assert status == 400
    assert ClassDB(class_db).class_move("paper") == (2, 0)  # nothing bad was written
    status, _, _ = _get(teacher.url + "nothing-here")
    assert status == 404


def test_other_labs_in_the_database_are_listed(class_db: Path) -> None:
    ClassDB(class_db).answer("mylab-0123456789", "k", "q9", 0, "x", True, "m1")
    server = start_teacher(class_db, None, "127.0.0.1", 0)
    try:
        data = json.loads(_get(server.url + "table.json")[1])
        assert data["labs"] == ["paper", "mylab-0123456789"] and data["lab"] == "paper"
        data = json.loads(_get(server.url + "table.json?lab=mylab-0123456789")[1])
        assert [q["id"] for q in data["questions"]] == ["q9"] and data["rows"][0]["score"] == 1
    finally:
        server.stop()


def test_teacher_port_rules() -> None:
    assert teacher_port(8080, None) == 8081
    assert teacher_port(0, None) == 0 and teacher_port(65535, None) == 0
    assert teacher_port(8080, 9000) == 9000 and teacher_port(8080, 0) == 0
    with pytest.raises(TeacherError):
        teacher_port(8080, 70000)


def test_a_port_in_use_is_one_error(teacher: TeacherServer, class_db: Path) -> None:
    with pytest.raises(TeacherError, match="cannot listen"):
        TeacherServer(class_db, None, "127.0.0.1", teacher.port)


# --------------------------------------------------------------------------- the command line
def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_lab_results_summary_and_csv(capsys: pytest.CaptureFixture[str], class_db: Path) -> None:
    rc, out, _ = _run(capsys, "lab", "results", "--class-db", str(class_db))
    assert rc == 0 and "2 students" in out and "Ann" in out
    rc, out, _ = _run(capsys, "lab", "results", "--class-db", str(class_db), "--csv")
    db = ClassDB(class_db)
    assert rc == 0 and out == table_csv(class_table(db, "paper", load_lab("paper")))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--class-db", "{tmp}/missing.sqlite"], "no class database"),
        (["--class-db", "{db}", "--lab", "no-such-lab"], "unknown lab 'no-such-lab'"),
        (["--class-db", "{garbage}"], "class database"),
        (["--class-db", "{empty}"], "no lab yet"),
        (["--class-db", "{two}"], "choose one with --lab"),
    ],
)
def test_lab_results_bad_input_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, class_db: Path, args: list[str], message: str
) -> None:
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"not a database at all" * 50)
    ClassDB(tmp_path / "empty.sqlite")
    two = ClassDB(tmp_path / "two.sqlite")
    two.join("paper", "a", "A")
    two.join("swing-up", "b", "B")
    names = {"tmp": tmp_path, "db": class_db, "garbage": garbage, "empty": tmp_path / "empty.sqlite"}
    names["two"] = tmp_path / "two.sqlite"
    rc, out, err = _run(capsys, "lab", "results", *(a.format(**names) for a in args), "--csv")
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "missing.sqlite").exists()  # reading never creates a database


def test_serve_help_documents_the_class_options(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(capsys, "serve", "--help")
    out = "".join(out.split())  # argparse wraps the path at its hyphen
    assert rc == 0 and "--class-db" in out and "~/.local/share/rip-dash/class.sqlite" in out
    assert "--teacher-port" in out


# --------------------------------------------------------------------------- rip-dash serve
def test_serve_lab_teacher_view_shows_the_tabs_of_every_worker(tmp_path: Path) -> None:
    """``serve --lab --workers 2``: real tabs (viser's protocol) on both worker processes type
    names and answer; the teacher view, on its own port, shows every one as sent, and the
    dashboard's port does not serve it."""
    import asyncio

    from tabs import open_tabs

    from benchmarks.bench_load import LOAD_LAB, STUDENT_KEY, ServeCommand, answer_lab, check_class
    from rip_dash.lab.classdb import lab_id
    from rip_dash.ui.web.restart import KEY

    lab_file, db_path = tmp_path / "load.toml", tmp_path / "class.sqlite"
    lab_file.write_text(LOAD_LAB)
    lab = lab_id(str(lab_file))
    keys = [f"student-{k}" for k in range(4)]
    serve = ServeCommand(
        *("--port", "0", "--workers", "2", "--lab", str(lab_file), "--class-db", str(db_path)),
        *("--teacher-port", "0"),
        log=tmp_path / "log",
    )
    try:
        assert serve.teacher_url is not None and serve.teacher_url.startswith("http://127.0.0.1:")

        async def run() -> tuple[dict[str, Any], set[str]]:
            conns = await open_tabs(serve.url, len(keys), storages=[{STUDENT_KEY: key} for key in keys])
            try:
                sent = await answer_lab(conns, 3, 0.3, db_path, lab)
                return sent, {c.storage[KEY] for c in conns}
            finally:
                await asyncio.gather(*(c.close() for c in conns))

        sent, servers = asyncio.run(run())
        assert len(servers) == 2  # the tabs were spread over both worker processes
        result = check_class(db_path, lab, lab_file, serve.teacher_url, sent["sent"], keys)
        assert result["problems"] == [] and result["answers_stored"] == result["answers_sent"] == 12
        token = serve.teacher_url.rstrip("/").rsplit("/", 1)[1]
        # a student's tab on the dashboard's port cannot reach the view, token or not
        dashboard = serve.url.rstrip("/")
        for path_ in (f"/{token}/", f"/{token}/table.json", f"/{token}/results.csv", "/table.json"):
            status, body, _ = _get(dashboard + path_)
            assert b"Student 0" not in body and b"rip-dash teacher" not in body, path_
        status, _, _ = _get(serve.teacher_url.replace(token, "t" * len(token)) + "table.json")
        assert status == 403
    finally:
        assert serve.stop() == 0


# --------------------------------------------------------------------------- in a browser
@pytest.mark.browser
def test_the_page_in_a_browser_shows_text_refreshes_and_moves(teacher: TeacherServer, class_db: Path) -> None:
    pytest.importorskip("playwright")
    from chromium import chromium_path, launch_chromium
    from playwright.sync_api import expect, sync_playwright

    if chromium_path() is None:
        pytest.skip("chromium is not installed")
    with sync_playwright() as pw:
        browser = launch_chromium(pw)
        try:
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("dialog", lambda d: errors.append("dialog: " + d.message))  # an alert() ran
            page.goto(teacher.url)
            # (locator waits: the page's policy allows no eval, which wait_for_function needs)
            expect(page.locator("#status")).to_contain_text("updated")
            assert page.locator("#rows tr").count() == 2
            assert page.locator("#rows img, #rows script").count() == 0
            assert page.locator("#rows tr").nth(1).locator("td").first.text_content() == HOSTILE_NAME
            ClassDB(class_db).join("paper", "key-new", "Zoe <i>late</i>")  # another process joins
            expect(page.locator("#rows tr")).to_have_count(3, timeout=10_000)
            assert page.locator("#rows tr").nth(2).locator("td").first.text_content() == "Zoe <i>late</i>"
            page.fill("#step", "3")
            page.click("#move button")
            expect(page.locator("#status")).to_contain_text("step 3")
            assert ClassDB(class_db).class_move("paper") == (1, 2)
            assert page.locator("#csv").get_attribute("href") == "results.csv?lab=paper"
            assert errors == []
        finally:
            browser.close()


def test_the_teacher_view_imports_neither_viser_nor_numba(class_db: Path) -> None:
    """It runs in the front process of ``--workers N``, which stays small."""
    code = (
        "import sys, urllib.request\n"
        "from rip_dash.ui.web.teacher import start_teacher\n"
        f"t = start_teacher({str(class_db)!r}, 'paper', '127.0.0.1', 0)\n"
        "for path in ('', 'table.json', 'results.csv'):\n"
        "    urllib.request.urlopen(t.url + path).read()\n"
        "t.stop()\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'viser', 'numba', 'numpy', 'scipy'}))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
