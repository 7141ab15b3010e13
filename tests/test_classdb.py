"""The class database (rip_dash.lab.classdb): schema, writes, reads, hostile text, restarts,
and several processes writing one file."""

from __future__ import annotations

import multiprocessing
import sqlite3
from pathlib import Path

import pytest

from rip_dash.lab.classdb import (
    DEFAULT_CLASS_DB,
    MAX_NAME,
    ClassDB,
    ClassDBError,
    default_class_db,
    lab_id,
)
from rip_dash.lab.grade import MAX_ANSWER


@pytest.fixture
def db(tmp_path: Path) -> ClassDB:
    return ClassDB(tmp_path / "sub" / "class.sqlite")


def test_schema_created_in_wal_mode(tmp_path: Path) -> None:
    path = tmp_path / "new" / "class.sqlite"
    ClassDB(path)
    assert path.exists()
    conn = sqlite3.connect(path)
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"students", "answers", "moves", "meta"} <= tables
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0] == "1"


def test_not_a_database_is_one_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(ClassDBError):
        ClassDB(bad)


def test_default_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_class_db() == tmp_path / "rip-dash" / "class.sqlite"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")
    assert default_class_db() == Path.home() / ".local" / "share" / "rip-dash" / "class.sqlite"
    assert DEFAULT_CLASS_DB.name == "class.sqlite"


def test_join_step_answer_progress_table(db: ClassDB) -> None:
    assert db.progress("paper", "s1") is None
    db.join("paper", "s1", "Ann")
    db.join("paper", "s2", "Bob")
    db.set_step("paper", "s1", 2)
    assert db.answer("paper", "s1", "k_alpha", 0, "27", False, "a1")
    assert db.answer("paper", "s1", "k_alpha", 0, "27.58", True, "a2")
    assert db.answer("paper", "s1", "fastest", 1, "LQR", True, "a3")
    assert db.answer("paper", "s2", "k_alpha", 0, "30", False, "b1")
    p = db.progress("paper", "s1")
    assert p is not None and p.name == "Ann" and p.step == 2
    assert p.answers["k_alpha"].given == "27.58" and p.answers["k_alpha"].correct
    assert p.answers["k_alpha"].tries == 2 and p.answers["fastest"].tries == 1
    rows = db.table("paper")
    assert [r.name for r in rows] == ["Ann", "Bob"]  # in the order they joined
    assert [r.score for r in rows] == [2, 0]
    assert [r.step for r in rows] == [2, 0]
    assert rows[1].answers["k_alpha"].given == "30" and not rows[1].answers["k_alpha"].correct
    assert db.table("other-lab") == [] and db.labs() == ["paper"]
    assert db.count_answers("paper") == 4


def test_score_counts_last_answers(db: ClassDB) -> None:
    db.answer("paper", "s1", "q", 0, "1", True, "a1")
    db.answer("paper", "s1", "q", 0, "2", False, "a2")
    (row,) = db.table("paper")
    assert row.score == 0 and row.answers["q"].given == "2" and row.answers["q"].tries == 2


def test_same_attempt_stored_once(db: ClassDB) -> None:
    assert db.answer("paper", "s1", "q", 0, "1", True, "same") is True
    assert db.answer("paper", "s1", "q", 0, "1", True, "same") is False
    assert db.answer("paper", "s1", "q", 0, "2", False, "same") is False  # a replay, not a new try
    assert db.count_answers("paper") == 1
    # another student's attempt id cannot suppress this student's answer
    assert db.answer("paper", "s2", "q", 0, "1", True, "same") is True


def test_a_name_cannot_overwrite_another_row(db: ClassDB) -> None:
    db.join("paper", "s1", "Ann")
    db.answer("paper", "s1", "q", 0, "1", True, "a1")
    db.join("paper", "s2", "Ann")  # the same name from another browser: its own row
    db.join("paper", "s1", "Ann B.")  # re-joining updates only the name
    rows = db.table("paper")
    assert [(r.student, r.name, r.score) for r in rows] == [("s1", "Ann B.", 1), ("s2", "Ann", 0)]


def test_names_trimmed_and_limited(db: ClassDB) -> None:
    db.join("paper", "s1", "   Ann\n\t<b>x</b>\x00  ")
    db.join("paper", "s2", "x" * 10_000)
    db.join("paper", "s3", "   ")
    names = [r.name for r in db.table("paper")]
    assert names[0] == "Ann <b>x</b>"
    assert names[1] == "x" * MAX_NAME
    assert names[2] == ""
    with pytest.raises(ClassDBError):
        db.join("paper", "s4", None)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "given",
    [
        "NaN",
        "nan",
        "1e309",
        "-inf",
        "<script>alert(1)</script>",
        "'); DROP TABLE answers; --",
        "x" * 10_000,
        "é€😀",
    ],
)
def test_hostile_answers_stored_verbatim(db: ClassDB, given: str) -> None:
    assert db.answer("paper", "s1", "q", 0, given, False, "a1")
    p = db.progress("paper", "s1")
    assert p is not None and p.answers["q"].given == given
    assert db.count_answers("paper") == 1


def test_long_answer_cut_and_bad_text_kept_safe(db: ClassDB) -> None:
    db.answer("paper", "s1", "q", 0, "y" * (MAX_ANSWER + 50), False, "a1")
    db.answer("paper", "s1", "r", 0, "a\ud800b", False, "a2")  # a lone surrogate (from JSON)
    p = db.progress("paper", "s1")
    assert p is not None and p.answers["q"].given == "y" * MAX_ANSWER
    assert p.answers["r"].given == "a\ufffdb"


@pytest.mark.parametrize(
    "call",
    [
        lambda db: db.join("", "s", "n"),
        lambda db: db.join("paper", "s" * 1000, "n"),
        lambda db: db.set_step("paper", "s", -1),
        lambda db: db.set_step("paper", "s", True),
        lambda db: db.answer("paper", "s", "q", 0, None, True, "a"),
        lambda db: db.answer("paper", "s", "q", 0, "1", 1, "a"),
        lambda db: db.answer("paper", "s", "q", 0, "1", True, ""),
        lambda db: db.move_everyone("paper", 1.5),
    ],
)
def test_bad_values_refused(db: ClassDB, call) -> None:
    with pytest.raises(ClassDBError):
        call(db)
    assert db.count_answers("paper") == 0


def test_move_everyone_generations(db: ClassDB) -> None:
    assert db.class_move("paper") is None
    assert db.move_everyone("paper", 2) == 1
    assert db.move_everyone("paper", 0) == 2
    assert db.move_everyone("swing-up", 4) == 1
    assert db.class_move("paper") == (2, 0)
    assert db.class_move("swing-up") == (1, 4)


def test_restart_loses_nothing(tmp_path: Path) -> None:
    path = tmp_path / "class.sqlite"
    first = ClassDB(path)
    first.join("paper", "s1", "Ann")
    first.set_step("paper", "s1", 3)
    first.answer("paper", "s1", "q", 0, "1e309", False, "a1")
    first.move_everyone("paper", 3)
    first.close()
    again = ClassDB(path)
    p = again.progress("paper", "s1")
    assert p is not None and (p.name, p.step, p.answers["q"].given) == ("Ann", 3, "1e309")
    assert again.class_move("paper") == (1, 3)
    assert again.answer("paper", "s1", "q", 0, "1e309", False, "a1") is False


def test_lab_id(tmp_path: Path) -> None:
    assert lab_id("paper") == "paper"
    f = tmp_path / "my lab.toml"
    f.write_text("title = 'x'\n")
    a = lab_id(str(f))
    assert a.startswith("my_lab-") and len(a) == len("my_lab-") + 10
    assert lab_id("my lab.toml", "title = 'x'\n") == a  # an upload with the same text
    assert lab_id("my lab.toml", "title = 'y'\n") != a
    with pytest.raises(ClassDBError):
        lab_id(str(tmp_path / "missing.toml"))


def _writer(path: str, proc: int, n: int) -> None:
    db = ClassDB(path)
    db.join("paper", f"p{proc}", f"process {proc}")
    for i in range(n):
        db.answer("paper", f"p{proc}", f"q{i % 5}", i % 3, f"{proc}:{i}", i % 2 == 0, f"p{proc}-a{i}")
        if i % 10 == 0:  # a retry of an answer already sent: must not be stored twice
            db.answer("paper", f"p{proc}", f"q{i % 5}", i % 3, f"{proc}:{i}", i % 2 == 0, f"p{proc}-a{i}")
            db.set_step("paper", f"p{proc}", i % 4)


@pytest.mark.parametrize("procs", [2, 4])
def test_processes_write_one_file(tmp_path: Path, procs: int) -> None:
    path = str(tmp_path / "shared.sqlite")  # created by the processes themselves, at once
    ctx = multiprocessing.get_context("spawn")
    workers = [ctx.Process(target=_writer, args=(path, k, 200)) for k in range(procs)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
    assert [w.exitcode for w in workers] == [0] * procs
    db = ClassDB(path)
    assert db.count_answers("paper") == 200 * procs
    for k in range(procs):
        tries = db.attempts("paper", f"p{k}")
        assert [t[0] for t in tries] == [f"p{k}-a{i}" for i in range(200)]  # each once, in order
        assert [t[2] for t in tries] == [f"{k}:{i}" for i in range(200)]
    rows = {r.student: r for r in db.table("paper")}
    assert set(rows) == {f"p{k}" for k in range(procs)}
    assert all(rows[f"p{k}"].answers["q4"].given == f"{k}:199" for k in range(procs))


def test_threads_share_one_classdb(db: ClassDB) -> None:
    import threading

    def run(k: int) -> None:
        for i in range(50):
            db.answer("paper", f"t{k}", "q", 0, str(i), True, f"t{k}-{i}")

    threads = [threading.Thread(target=run, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert db.count_answers("paper") == 200
    assert {r.student: r.answers["q"].tries for r in db.table("paper")} == {f"t{k}": 50 for k in range(4)}
