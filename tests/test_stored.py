"""Stored designs compared side by side: the engine (rip_dash.results.stored), ``compare`` and
``report --q``, the JSON export's ``stored`` list, and the dashboard's compare panel through the
session's public seams (rip_dash.ui.compare)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from rip_dash.cli import main
from rip_dash.design import DesignSpec, default_design
from rip_dash.export import ExportError, export_text, load_json
from rip_dash.plant.params import load_preset
from rip_dash.results.evaluation import compute
from rip_dash.results.metrics import metric_row
from rip_dash.results.stored import (
    MAX_NAME,
    MAX_STORED,
    PAPER_Q,
    PAPER_R,
    StoredDesign,
    StoredDesignError,
    check_name,
    compare,
    paper_designs,
)
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.compare.compare_panel import NONE
from rip_dash.ui.panel import values as cv
from rip_dash.ui.session import Session

PARAMS = load_preset("paper")
SIM = SimSpec(duration=3.0)


def _stored(name: str, **design: object) -> StoredDesign:
    return StoredDesign(name, default_design(PARAMS).replace(**design), SIM, PARAMS, "paper")


# --- engine -------------------------------------------------------------------------------


def test_rows_are_the_separate_compute_calls_in_the_order_given() -> None:
    items = [_stored("b", q=(1.0, 1.0, 1.0, 1.0)), _stored("a", R=4.0), _stored("c", omega0=12.0)]
    rows = compare(items)
    assert [r.name for r in rows] == ["b", "a", "c"]
    for item, row in zip(items, rows, strict=True):
        alone = compute(item.params, item.design, item.sim)
        assert row.gains["lqr"] == pytest.approx(alone.designs.lqr.K.tolist(), rel=1e-12)
        assert row.gains["fsf"] == pytest.approx(alone.designs.fsf.K.tolist(), rel=1e-12)
        assert row.gains["pid"] == pytest.approx([alone.designs.pid.Ki, *row.gains["pid"][1:]])
        assert np.allclose(row.poles["lqr"], alone.designs.lqr.poles)
        assert np.allclose(row.poles["pid"], alone.designs.pid.closed_loop_poles)
        assert set(row.metrics) == {"fsf", "lqr", "pid"}
        for key, run in alone.runs.items():
            assert row.metrics[key] == pytest.approx(metric_row(alone.tables[key], run), nan_ok=True)
    assert rows[1].gains["lqr"] != pytest.approx(rows[0].gains["lqr"])  # R = 4 is another design


def test_compare_on_a_common_plant_and_scenario() -> None:
    row = compare([_stored("x")], sim=SIM.replace(duration=2.0), controllers=("lqr",))[0]
    assert row.stored.sim.duration == 2.0 and set(row.metrics) == {"lqr"}
    assert row.results.runs["lqr"].t[-1] == pytest.approx(2.0, abs=2e-3)


def test_at_most_eight_stored_designs_with_distinct_names() -> None:
    assert MAX_STORED == 8
    with pytest.raises(StoredDesignError, match="at most 8"):
        compare([_stored(f"d{i}") for i in range(9)])
    with pytest.raises(StoredDesignError, match="already stored"):
        compare([_stored("Same"), _stored("same")])


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("", "give the design a name"),
        ("   ", "give the design a name"),
        ("x" * (MAX_NAME + 1), "at most"),
        ("a\x00b", "control characters"),
        (3, "must be text"),
    ],
)
def test_bad_names_are_refused(name: object, says: str) -> None:
    with pytest.raises(StoredDesignError, match=says):
        check_name(name)


def test_names_are_trimmed_and_a_design_that_fails_is_named() -> None:
    assert _stored("  my   design ").name == "my design"
    bad = StoredDesign("broken", DesignSpec(), SIM, PARAMS.replace(eta=0.0), "paper")  # no input: B = 0
    with pytest.raises(StoredDesignError, match="design 'broken'"):
        compare([bad])


def test_the_papers_four_q_matrices_as_fig_13_compares_them() -> None:
    """Section IV: Q1 settles theta fastest; Q2 has less alpha overshoot (and settles alpha sooner).

    Our simulation agrees (paper preset, balance from alpha0 = 5 deg, 5 s, LQR run), measured
    2026-12-21: theta settling Q1 2.313 s, Q2 4.203, Q3 2.315, Q4 2.498; alpha overshoot Q1 34.1 %,
    Q2 25.8, Q3 33.7, Q4 32.4; alpha settling Q1 1.587 s, Q2 0.859. Q1 beats Q3 on theta by only
    2 ms: the paper's "clearly identified" is a close call here.
    """
    assert [q for _, q in PAPER_Q] == [(6, 1, 1, 0), (1, 1, 1, 1), (6, 10, 1, 0), (5, 20, 1, 0)]
    assert PAPER_R == 1.0
    stored = paper_designs(PARAMS, default_design(PARAMS), SimSpec(), "paper")
    assert [s.name for s in stored] == ["Q1", "Q2", "Q3", "Q4"]
    rows = compare(stored, controllers=("lqr",))
    m = {r.name: r.metrics["lqr"] for r in rows}
    assert min(m, key=lambda k: m[k]["theta_settling"]) == "Q1"
    assert min(m, key=lambda k: m[k]["alpha_overshoot"]) == "Q2"
    assert m["Q2"]["alpha_settling"] < m["Q1"]["alpha_settling"]
    assert rows[0].gains["lqr"][1] == pytest.approx(27.5815, rel=2e-4)  # the paper's K for Q1


# --- command line ---------------------------------------------------------------------------


def test_compare_json_keeps_its_shape(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "--q", "6,1,1,0", "--q", "1,1,1,1", "--duration", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["q"] for r in rows] == [[6, 1, 1, 0], [1, 1, 1, 1]]
    for row in rows:
        assert set(row) == {"q", "r", "K", "poles", "metrics", "status"}
        assert len(row["K"]) == 4 and len(row["poles"]) == 4 and all(len(p) == 2 for p in row["poles"])
        assert {"theta_settling", "alpha_settling", "alpha_overshoot", "peak_V"} <= set(row["metrics"])


def test_compare_refuses_a_ninth_q(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", *(["--q", "1,1,1,1"] * 9)]) == 2
    assert "at most 8" in capsys.readouterr().err


def test_report_with_several_q_has_a_comparison_of_each(tmp_path: Path) -> None:
    out = tmp_path / "r.html"
    argv = ["report", "--no-sweeps", "--duration", "2", "-o", str(out)]
    qs = ["6,1,1,0", "1,1,1,1", "6,10,1,0", "5,20,1,0"]
    assert main([*argv, *(a for q in qs for a in ("--q", q)), "--r", "2"]) == 0
    page = out.read_text(encoding="utf-8")
    assert "<h2 id=compare>" in page and "<a href=#compare>" in page and 'id="fig-compare"' in page
    section = page[page.index("<h2 id=compare>") : page.index("<h2 id=analysis>")]
    for q in qs:
        assert f"Q = diag({q.replace(',', ', ')}), R = 2" in section
    results = json.loads(re.search(r'id="rip-dash-results">(.*?)</script>', page, re.S).group(1))
    assert [r["q"] for r in results["comparison"]] == [[float(x) for x in q.split(",")] for q in qs]
    inputs = json.loads(re.search(r'id="rip-dash-inputs">(.*?)</script>', page, re.S).group(1))
    assert inputs["design"]["q"] == [6, 1, 1, 0] and inputs["design"]["R"] == 2  # the first, shown
    assert len(inputs["stored"]) == 4
    saved = tmp_path / "inputs.json"
    saved.write_text(json.dumps(inputs), encoding="utf-8")
    again = tmp_path / "again.html"
    assert main(["report", "--no-sweeps", "--params", str(saved), "-o", str(again)]) == 0  # its inputs
    text = again.read_text(encoding="utf-8")
    redone = json.loads(re.search(r'id="rip-dash-results">(.*?)</script>', text, re.S).group(1))
    assert redone["comparison"] == results["comparison"]
    one = tmp_path / "one.html"
    assert main([*argv[:-1], str(one), "--q", "6,20,1,0"]) == 0  # one --q: the design, no comparison
    assert "id=compare" not in one.read_text(encoding="utf-8")


# --- export ------------------------------------------------------------------------------------


def test_the_json_export_carries_stored_designs_and_loads_them_back() -> None:
    items = [
        _stored("Q1"),
        _stored("low R", R=0.25),
        _stored("swing", omega0=8.0).on(PARAMS, SIM.replace(swingup=True)),
    ]
    designs = compute(PARAMS, default_design(PARAMS), SIM).designs
    text = export_text("json", designs, SIM, "paper", stored=items)
    assert [s["name"] for s in json.loads(text)["stored"]] == ["Q1", "low R", "swing"]
    assert load_json(text).stored == tuple(items)
    old = export_text("json", designs, SIM, "paper")
    assert "stored" not in json.loads(old) and load_json(old).stored == ()


@pytest.mark.parametrize(
    ("stored", "says"),
    [
        (3, "must be a list"),
        ([{"name": ""}], "give the design a name"),
        ([{"name": "a", "zz": 1}], "unknown"),
        ([{"name": "a", "params": {}, "design": {"R": -1}, "sim": {}}], "stored design 'a'"),
    ],
)
def test_a_bad_stored_list_is_one_line(stored: object, says: str) -> None:
    data = json.loads(export_text("json", compute(PARAMS, default_design(PARAMS), SIM).designs, SIM))
    data["stored"] = stored
    with pytest.raises(ExportError, match=says):
        load_json(json.dumps(data))


# --- the dashboard ---------------------------------------------------------------------------


def _legend(session: Session) -> list[str]:
    return [s["label"] for s in session.view.responses.plots["alpha"].series]


def test_papers_q1_q4_draws_four_named_overlays_and_a_table(session: Session) -> None:
    c = session.compare
    assert c.store_paper()
    assert session.wait_idle(60)
    assert _legend(session)[-4:] == ["Q1", "Q2", "Q3", "Q4"]
    dashes = [tuple(s["dash"]) for s in session.view.responses.plots["alpha"].series[-4:]]
    assert len(set(dashes)) == 4  # each its own line style
    data = session.view.responses.plots["theta"].data
    assert len(data) == 11
    lqr_q1 = c.shelf.rows[0].results.runs["lqr"]
    assert np.nanmax(np.abs(data[7])) == pytest.approx(np.degrees(np.abs(lqr_q1.x[:, 0])).max(), rel=0.05)
    table = c.table.content
    for name in ("Q1", "Q2", "Q3", "Q4"):
        assert f"| {name} | FSF |" in table
    assert "27.5834" in table and "θ settling" in table
    assert c.chosen.options == ("Q1", "Q2", "Q3", "Q4")


def test_bad_names_and_a_ninth_design_are_messages(session: Session) -> None:
    c = session.compare
    assert not c.store("") and "give the design a name" in c.message.content
    assert not c.store("y" * 40) and "at most 32" in c.message.content
    assert c.store_paper() and not c.store("q1") and "already stored" in c.message.content
    for i in range(4):
        assert c.store(f"mine {i}")
    assert not c.store("ninth") and "at most 8" in c.message.content
    assert not c.store_paper() and len(c.designs) == 8
    assert session.wait_idle(60) and session.error is None


def test_stored_designs_evaluate_when_stored_and_when_the_scenario_changes_only(session: Session) -> None:
    c = session.compare
    c.store_paper()
    assert session.wait_idle(60)
    before = c.shelf.evaluations
    session.apply_values({"q22": 3.0})
    assert session.wait_idle(30)
    session.apply_values({"omega0": 11.0})
    assert session.wait_idle(30)
    assert c.shelf.evaluations == before  # a design slider costs the stored designs nothing
    session.apply_values({"duration": 4.0})
    assert session.wait_idle(30)
    assert c.shelf.evaluations == before + 1
    assert c.shelf.rows[0].results.sim.duration == 4.0  # compared on the current scenario
    session.apply_values({"Vmax": 8.0})
    assert session.wait_idle(30)
    assert c.shelf.evaluations == before + 2


def test_recall_rename_delete(session: Session) -> None:
    c = session.compare
    session.apply_values({"q22": 20.0, "R": 0.5})
    assert session.wait_idle(30)
    assert c.store("heavy alpha")
    session.apply_values(cv.default_values(session.setup.params))
    assert session.wait_idle(30) and session.values()["q22"] == 1.0
    assert c.recall("heavy alpha")
    assert session.wait_idle(30)
    assert session.values()["q22"] == 20.0 and session.values()["R"] == 0.5
    assert session.results.designs.spec.q[1] == 20.0
    assert c.rename("heavy alpha", "  big q22 ")
    assert session.wait_idle(30)
    assert c.shelf.names == ("big q22",) and _legend(session)[-1] == "big q22"
    assert not c.rename("nope", "x") and "no stored design" in c.message.content
    assert c.delete("big q22")
    assert session.wait_idle(30)
    assert c.designs == () and len(_legend(session)) == 7 and c.chosen.options == (NONE,)
    assert c.table.content == ""


def test_the_dashboards_json_export_round_trips_stored_designs(session: Session) -> None:
    c = session.compare
    c.store_paper()
    assert session.wait_idle(60)
    text = session.actions.download("json")
    assert text is not None and [s["name"] for s in json.loads(text)["stored"]] == ["Q1", "Q2", "Q3", "Q4"]
    for name in ("Q1", "Q2", "Q3", "Q4"):
        c.delete(name)
    old = json.loads(text)
    del old["stored"]
    assert session.actions.load_file("old.json", json.dumps(old).encode())  # an old file: still loads
    assert c.designs == ()
    assert session.actions.load_file("saved.json", text.encode())
    assert session.wait_idle(60)
    assert c.shelf.names == ("Q1", "Q2", "Q3", "Q4") and _legend(session)[-4:] == ["Q1", "Q2", "Q3", "Q4"]


def test_a_name_with_markup_is_shown_as_typed(session: Session) -> None:
    c = session.compare
    assert c.store("<img src=x> *bold*")
    assert session.wait_idle(60)
    unescaped = re.compile(r"(?<!\\)[<>]")  # markdown would take these for HTML
    assert not unescaped.search(c.table.content) and "\\<img src=x\\> \\*bold\\*" in c.table.content
    assert not unescaped.search(c.message.content)
    assert _legend(session)[-1] == "<img src=x> *bold*"  # uPlot sets a legend label as textContent
