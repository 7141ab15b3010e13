"""The HTML report (rip_dash.report.build, ``rip-dash report``, the Export tab's button).

Expected values come from the engine, computed here independently of the report
(:func:`rip_dash.design.design_all`, :func:`rip_dash.sim.simulate.simulate`,
:func:`rip_dash.results.metrics.table1`, :func:`rip_dash.sweeps.robustness.robustness`,
:func:`rip_dash.sweeps.roa.region_of_attraction`), and are read back from the page: from the two
JSON blocks it embeds and from the tables it shows.
"""

from __future__ import annotations

import html
import json
import re
import time
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import viser

from rip_dash import figures
from rip_dash.cli import main
from rip_dash.design import Designs, default_design, design_all
from rip_dash.export import export_text, load_json
from rip_dash.figures import data as fdata
from rip_dash.figures.design import locus_figure, poles_figure
from rip_dash.plant.params import PlantParams
from rip_dash.report.build import INPUTS_FILENAME, SweepOptions, build_report
from rip_dash.results.metrics import PAPER_TABLE1, table1
from rip_dash.sim.simulate import SimSpec, simulate
from rip_dash.sweeps.roa import region_of_attraction
from rip_dash.sweeps.robustness import robustness
from rip_dash.ui.panel.actions import ActionId
from rip_dash.ui.results import plots
from rip_dash.ui.session import Session

#: Small sweeps: the tests check the report's numbers, not the sweeps' sizes.
SWEEPS = SweepOptions(samples=30, tolerance=15.0, seed=3, alpha_deg="-30:30:7", alpha_dot_deg="-300:300:5")
#: Figures of a report with sweeps: responses, poles, locus, Bode; robustness success,
#: histograms, scatter (rip_dash.figures.analysis); the region of attraction.
FIGURES_WITH_SWEEPS = 8
FIGURES_WITHOUT_SWEEPS = 4


class _Tags(HTMLParser):
    """Every start tag of a page with its attributes, and the text of its <style> elements."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.css = ""
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, {k: v or "" for k, v in attrs}))
        self._in_style = tag == "style"

    def handle_endtag(self, tag: str) -> None:
        self._in_style = False

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.css += data


def json_block(page: str, element_id: str) -> Any:
    m = re.search(rf'<script type="application/json" id="{element_id}">(.*?)</script>', page, re.S)
    assert m is not None, element_id
    return json.loads(m.group(1))


def inputs_text(page: str) -> str:
    """The reproduce JSON exactly as the page's <pre> shows it (what a student saves)."""
    blocks = re.findall(r"<pre>(.*?)</pre>", page, re.S)
    return html.unescape(blocks[-1])


def cplx(pairs: list[list[float]]) -> np.ndarray:
    a = np.asarray(pairs, dtype=float)
    return a[:, 0] + 1j * a[:, 1]


def jsonable(value: Any) -> Any:
    """NaN as None, as in JSON."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and value != value:
        return None
    return value


@pytest.fixture(scope="module")
def sim() -> SimSpec:
    return SimSpec(duration=4.0)


@pytest.fixture(scope="module")
def page(paper: PlantParams, sim: SimSpec) -> str:
    return build_report(paper, None, sim, sweeps=SWEEPS, preset="paper")


# --- what the page holds ------------------------------------------------------------------


def test_the_gains_in_the_page_are_design_alls(page: str, designs: Designs) -> None:
    data = json_block(page, "rip-dash-inputs")
    # JSON numbers are the shortest round-trip reprs: equal to the bit
    for key in ("fsf", "lqr"):
        assert np.array_equal(data[key]["K"], getattr(designs, key).K), key
        assert np.allclose(cplx(data[key]["poles"]), getattr(designs, key).poles, rtol=0, atol=0)
        assert np.array_equal(data["discrete"][key]["K"], getattr(designs.discrete, key).K), key
    pid = designs.pid
    assert [data["pid"][k] for k in ("ts", "Ki", "za", "zb", "Ko", "zc")] == [
        pid.ts,
        pid.Ki,
        pid.za,
        pid.zb,
        pid.Ko,
        pid.zc,
    ]
    assert np.array_equal(cplx(data["pid"]["closed_loop_poles"]), pid.closed_loop_poles)
    # and the table a reader sees shows them to 4 decimals
    for key, name in (("fsf", "FSF"), ("lqr", "LQR")):
        row = re.search(rf"<tr><td class=l>{name}</td>(.*?)</tr>", page).group(1)
        shown = re.findall(r"<td>(-?\d+\.\d{4})</td>", row)
        assert shown == [f"{k:.4f}" for k in getattr(designs, key).K], key


def test_every_plant_parameter_is_listed_with_its_unit(page: str, paper: PlantParams) -> None:
    from rip_dash.plant.params import PARAM_INFO

    for name, (unit, *_) in PARAM_INFO.items():
        value = getattr(paper, name)
        cell = "absent: uniform rod" if value is None else f"{value:.6g}"
        pattern = rf"<td class=l><code>{name}</code></td><td class=l>[^<]*</td><td>{cell}[^<]*</td><td>"
        assert re.search(pattern + re.escape(html.escape(unit)), page), name


def test_table1_is_metrics_table1_of_each_run_beside_the_papers(
    page: str, designs: Designs, sim: SimSpec
) -> None:
    results = json_block(page, "rip-dash-results")
    for key in ("fsf", "lqr", "pid"):
        want = table1(simulate(designs, sim.replace(controller=key))).to_dict()
        got = results["table1"][key]
        assert got["alpha"] == jsonable(want["alpha"]) and got["theta"] == jsonable(want["theta"]), key
        assert got["peak_voltage"] == want["peak_voltage"]
    assert results["paper_table1"] == PAPER_TABLE1
    for key, name in (("fsf", "FSF"), ("lqr", "LQR"), ("pid", "PID")):  # the printed values, as printed
        row = re.search(rf"<tr class=paper><td class=l>{name} \(paper\)</td>(.*?)</tr>", page).group(1)
        cells = re.findall(r"<td>(.*?)</td>", row)
        assert cells[:4] == [
            str(PAPER_TABLE1[key][c]) for c in ("rise_time", "settling_time", "overshoot", "ss_error")
        ]
    assert "Kumar &amp; Rao, section IV, Table 1" in page  # the source, as rip_dash.results.metrics cites it


def test_the_sweeps_in_the_page_are_the_engines(page: str, designs: Designs, sim: SimSpec) -> None:
    sweeps = json_block(page, "rip-dash-results")["sweeps"]
    want = robustness(
        designs, sim, samples=SWEEPS.samples, tolerance=SWEEPS.tolerance, seed=SWEEPS.seed, workers=1
    )
    assert sweeps["robustness"] == jsonable(want)  # any worker count gives the same runs
    for key in ("fsf", "lqr", "pid"):
        m = region_of_attraction(designs, key, *SWEEPS.grids(), spec=sim, workers=1)
        assert sweeps["roa"][key] == {"fraction": m.fraction, "area_deg2_per_s": m.area}, key


def test_everything_is_inline_and_every_figure_is_plotted(
    page: str, paper: PlantParams, sim: SimSpec
) -> None:
    # no element loads anything: no src at all, no <link>, every href in-page or data:, no CSS url()
    tags = _Tags()
    tags.feed(page)
    assert [t for t, _ in tags.tags if t == "script"] and not [a for _, a in tags.tags if "src" in a]
    assert not {t for t, _ in tags.tags} & {"link", "img", "iframe", "object", "embed", "video", "audio"}
    hrefs = [a["href"] for _, a in tags.tags if "href" in a]
    assert hrefs and all(h.startswith(("#", "data:")) for h in hrefs), hrefs
    assert "url(" not in tags.css and "@import" not in tags.css and "MathJax.js" not in page
    assert page.count("Plotly.newPlot(") == FIGURES_WITH_SWEEPS
    bare = build_report(paper, None, sim, sweeps=False)
    assert bare.count("Plotly.newPlot(") == FIGURES_WITHOUT_SWEEPS
    assert json_block(bare, "rip-dash-results")["sweeps"] is None


def test_the_report_draws_the_dashboards_data(designs: Designs) -> None:
    """The moved data functions are the dashboard's (imported back) and the report's figures plot them."""
    for name in ("COLORS", "bode_data", "locus_data", "s_plane_data", "signal_of"):
        assert getattr(plots, name) is getattr(fdata, name), name
    assert figures.data.__name__ == "rip_dash.figures.data"
    x, _upper, _lower, locus, _inner, closed = plots.locus_data(designs)
    fig = locus_figure(designs)
    by_name = {t.name: t for t in fig.data}
    keep = np.isfinite(locus)
    assert np.array_equal(by_name["locus (k from 0)"].x, x[keep])
    assert np.array_equal(by_name["locus (k from 0)"].y, locus[keep])
    assert np.array_equal(by_name["cascade closed loop"].y, closed[np.isfinite(closed)])
    (xs, fsf, _lqr, _axis), _ = plots.s_plane_data(designs)
    poles = poles_figure(designs).data[0]
    assert np.array_equal(poles.x, xs[np.isfinite(fsf)]) and np.array_equal(poles.y, fsf[np.isfinite(fsf)])
    assert np.allclose(
        np.sort_complex(poles.x + 1j * poles.y), np.sort_complex(designs.fsf.poles), atol=1e-12
    )


# --- the command line ------------------------------------------------------------------------


def test_the_reproduce_json_rebuilds_the_same_numbers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = tmp_path / "first.html"
    args = ["report", "--no-sweeps", "--q", "6,20,1,0", "--omega0", "12", "--duration", "3", "-o", str(first)]
    assert main(args) == 0, capsys.readouterr().err
    page = first.read_text(encoding="utf-8")
    results = json_block(page, "rip-dash-results")
    assert results["command"] == "rip-dash " + " ".join(args)
    assert results["reproduce"] == f"rip-dash report --params {INPUTS_FILENAME} --no-sweeps"
    saved = tmp_path / INPUTS_FILENAME
    saved.write_text(inputs_text(page), encoding="utf-8")
    raw = re.search(r'id="rip-dash-inputs">(.*?)</script>', page, re.S).group(1)
    assert inputs_text(page) == raw  # the JSON shown is the JSON embedded, character for character
    state = load_json(saved.read_text(encoding="utf-8"))
    want = design_all(state.params, state.design)
    assert (
        state.design.q == (6.0, 20.0, 1.0, 0.0) and state.design.omega0 == 12.0 and state.sim.duration == 3.0
    )
    again = tmp_path / "again.html"
    assert main(["report", "--params", str(saved), "--no-sweeps", "-o", str(again)]) == 0
    page2 = again.read_text(encoding="utf-8")
    assert json_block(page2, "rip-dash-inputs") == json_block(page, "rip-dash-inputs")
    assert json_block(page2, "rip-dash-results")["table1"] == results["table1"]
    data = json_block(page2, "rip-dash-inputs")
    assert np.array_equal(data["lqr"]["K"], want.lqr.K) and np.array_equal(data["fsf"]["K"], want.fsf.K)


def test_the_sweep_options_reach_the_report(tmp_path: Path, paper: PlantParams) -> None:
    out = tmp_path / "r.html"
    opts = ["--samples", "12", "--tolerance", "5", "--seed", "7", "--alpha-deg", "-20:20:5"]
    assert main(["report", *opts, "--alpha-dot-deg", "-100:100:3", "--duration", "2", "-o", str(out)]) == 0
    page = out.read_text(encoding="utf-8")
    sweeps = json_block(page, "rip-dash-results")["sweeps"]
    assert (sweeps["samples"], sweeps["tolerance_pct"], sweeps["seed"]) == (12, 5.0, 7)
    assert {r["n"] for r in sweeps["robustness"].values()} == {12}
    designs = design_all(paper, default_design(paper))
    m = region_of_attraction(
        designs, "lqr", np.linspace(-20, 20, 5), np.linspace(-100, 100, 3), spec=SimSpec(duration=2.0)
    )
    assert sweeps["roa"]["lqr"]["fraction"] == m.fraction
    assert (
        "--samples=12 --tolerance=5.0 --seed=7 --alpha-deg=-20:20:5 --alpha-dot-deg=-100:100:3"
        in (json_block(page, "rip-dash-results")["reproduce"])
    )


def test_a_directory_gets_the_default_file_name(tmp_path: Path) -> None:
    assert main(["report", "--no-sweeps", "--duration", "1", "-o", str(tmp_path)]) == 0
    assert (tmp_path / "rip_dash_report.html").stat().st_size > 1_000_000  # plotly.js is inside


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-o", "/nonexistent-dir/r.html"], "cannot write '/nonexistent-dir/r.html': no directory"),
        (["--samples", "0"], "--samples must be at least 1"),
        (["--tolerance=-5"], "--tolerance must be >= 0 %"),
        (["--tolerance", "100"], "tolerance must be a percentage in [0, 100)"),
        (["--seed=-1"], "--seed: expected a whole number >= 0"),
        (["--alpha-deg", "10:-10:5"], "a grid needs finite LO < HI"),
        (["--alpha-dot-deg", "-100:100:1"], "a grid needs N >= 2 points"),
        (["--controller", "lqr"], "unrecognized arguments: --controller lqr"),
        (["--preset", "nope"], "nope"),
        (["--q", "1,2"], "--q"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.html"
    full = ["report", *args] if "-o" in args else ["report", *args, "-o", str(out)]
    assert main(full) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rip-dash: error: ") and message in err, err
    assert not out.exists()


# --- in a browser, offline -------------------------------------------------------------------


@pytest.mark.browser
def test_the_report_renders_offline_in_chromium(page: str, browser: Any, tmp_path: Path) -> None:
    path = tmp_path / "report.html"
    path.write_text(page, encoding="utf-8")
    tab = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    fetched: list[str] = []
    tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    tab.on("pageerror", lambda e: errors.append(str(e)))

    def route(r: Any) -> None:
        if r.request.url.startswith("file:"):
            r.continue_()
        else:  # the network is off: anything else would fail to load
            fetched.append(r.request.url)
            r.abort()

    tab.route("**/*", route)
    try:
        tab.goto(path.as_uri())
        tab.wait_for_function(
            f"() => document.querySelectorAll('.js-plotly-plot .main-svg').length >= {FIGURES_WITH_SWEEPS}",
            timeout=60_000,
        )
        drawn = tab.evaluate(
            "() => Array.from(document.querySelectorAll('.js-plotly-plot')).map("
            "d => d.querySelectorAll('.scatterlayer .trace, .heatmaplayer .hm, .barlayer .trace').length)"
        )
        assert len(drawn) == FIGURES_WITH_SWEEPS and all(n > 0 for n in drawn), drawn
        assert fetched == [] and errors == [], (fetched, errors)
    finally:
        tab.close()


# --- the dashboard's Export button ----------------------------------------------------------


class _Client:
    """Stands in for the clicking tab: records what send_file_download sends."""

    def __init__(self) -> None:
        self.files: list[tuple[str, bytes]] = []

    def send_file_download(self, name: str, content: bytes, save_immediately: bool = False) -> None:
        self.files.append((name, content))


@pytest.fixture(scope="module")
def server() -> Any:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture()
def session(server: viser.ViserServer) -> Any:
    s = Session(server.gui, server.scene)
    assert s.wait_idle(30)
    yield s
    s.stop()
    server.gui.reset()


def _wait(condition: Any, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_the_export_button_downloads_the_report_of_the_current_inputs(session: Session) -> None:
    session.apply_values({"q22": 12.0})
    assert session.wait_idle(30) and session.error is None
    mc, roa = session.analyses.robustness, session.analyses.roa  # the report's sweeps are the tabs'
    mc.samples.value, mc.tolerance.value, mc.seed.value = 37, 15.0, 4
    roa.alpha.value, roa.alpha_dot.value = "-20:20:5", "-100:100:3"
    res = session.results
    client = _Client()
    assert session.dispatch(ActionId.EXPORT_REPORT, SimpleNamespace(client=client))
    assert "building the HTML report" in session.export.message.content  # said at once, built off-thread
    _wait(lambda: client.files)
    ((name, content),) = client.files
    assert name == "rip_dash_report.html"
    page = content.decode("utf-8")
    data = json_block(page, "rip-dash-inputs")
    assert np.array_equal(data["lqr"]["K"], res.designs.lqr.K) and data["design"]["q"][1] == 12.0
    assert load_json(json.dumps(data)).sim == res.sim  # the dashboard's scenario, reproducible
    assert data == json.loads(export_text("json", res.designs, res.sim, session.setup.preset))
    results = json_block(page, "rip-dash-results")
    sweeps = results["sweeps"]
    assert (sweeps["samples"], sweeps["tolerance_pct"], sweeps["seed"]) == (37, 15.0, 4)
    assert {r["n"] for r in sweeps["robustness"].values()} == {37}
    assert "--alpha-deg=-20:20:5 --alpha-dot-deg=-100:100:3" in results["reproduce"]
    assert page.count("Plotly.newPlot(") == FIGURES_WITH_SWEEPS
    _wait(lambda: "downloaded" in session.export.message.content, 10)
    message = session.export.message.content
    assert "rip_dash_report.html" in message
    assert "tabs' sizes: 37 plants within ±15 %, 5 × 3 starts" in message


def test_a_report_of_sizes_the_tabs_refuse_says_why_and_sends_nothing(session: Session) -> None:
    session.analyses.roa.alpha.value = "-20:20"  # no N: the tab's own Run would refuse it too
    client = _Client()
    assert session.actions.report(SimpleNamespace(client=client)).result(timeout=60) is None
    assert session.export.message.content.startswith("✖ the HTML report failed: α0 grid: ")
    assert client.files == [] and session.export.message.content.count("\n") == 0
    session.analyses.roa.alpha.value = "-20:20:5"
    session.analyses.robustness.samples.value = 20_001  # beyond the dashboard's limit
    assert session.actions.report(SimpleNamespace(client=client)).result(timeout=60) is None
    assert "at most 20,000 samples in the dashboard" in session.export.message.content


def test_sweeps_that_cannot_run_leave_a_report_that_says_why(session: Session) -> None:
    # eta = 0.95: a +-10 % Monte Carlo would take it past 1, an illegal plant
    session.analyses.robustness.tolerance.value = 10.0
    text = export_text("json", design_all(session.plant.replace(eta=0.95)), SimSpec(), "custom")
    assert session.actions.load_file("eta.json", text.encode("utf-8"))
    assert session.wait_idle(30) and session.error is None
    page = session.actions.report(SimpleNamespace(client=_Client())).result(timeout=120)
    assert page is not None and "downloaded" in session.export.message.content
    why = json_block(page, "rip-dash-results")["sweeps_not_computed"]
    assert why.startswith("a tolerance of 10 % takes eta to 1.045") and html.escape(why) in page
    assert page.count("Plotly.newPlot(") == FIGURES_WITHOUT_SWEEPS
    assert json_block(page, "rip-dash-inputs")["params"]["eta"] == 0.95


def test_the_cli_refuses_sweeps_that_cannot_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.html"
    assert main(["report", "--set", "eta=0.95", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rip-dash: error: a tolerance of 10 % takes eta to 1.045") and err.count("\n") == 1
    assert not out.exists()
    assert main(["report", "--set", "eta=0.95", "--tolerance", "4", "--samples", "5", "-o", str(out)]) == 0


def test_a_report_that_fails_says_so_in_the_page(session: Session, monkeypatch: pytest.MonkeyPatch) -> None:
    from rip_dash.errors import RipDashError
    from rip_dash.report import build as report

    def fail(*args: Any, **kwargs: Any) -> str:
        raise RipDashError("the disk is full")

    monkeypatch.setattr(report, "build_report", fail)  # the button looks it up when clicked
    client = _Client()
    assert session.actions.report(SimpleNamespace(client=client)).result(timeout=60) is None
    assert session.export.message.content == "✖ the HTML report failed: the disk is full"
    assert client.files == []
