"""The analysis figures (rip_dash.figures.analysis) carry exactly the engine's numbers.

Each figure is built from a small real sweep and its data read back: heat-map z equal to
the map's success (transposed to plotly's z[row = y][col = x]), titles carrying
RegionMap.area, histogram x equal to the samples, scatter points equal to the recipe's
deviations, and robustness_run equal to robustness() called apart.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rip_dash.figures.analysis import influential_parameters, qmap_figure, roa_figure, robustness_figures
from rip_dash.sim.simulate import SimSpec
from rip_dash.sweeps.engine import run_sweep
from rip_dash.sweeps.qmap import QMap
from rip_dash.sweeps.roa import GridSpec, region_of_attraction
from rip_dash.sweeps.robustness import RobustnessRun, robustness, robustness_run

SPEC = SimSpec(duration=2.0, x0=(0.0, math.radians(8.0), 0.0, 0.0))


@pytest.fixture(scope="module")
def maps(designs):
    return [
        region_of_attraction(
            designs, c, GridSpec(-40, 40, 7), GridSpec(-400, 400, 5), spec=SimSpec(duration=3.0)
        )
        for c in ("fsf", "lqr", "pid")
    ]


@pytest.fixture(scope="module")
def run(designs) -> RobustnessRun:
    return robustness_run(designs, SPEC, ("fsf", "lqr"), samples=60, tolerance=40.0, seed=3)


def test_roa_figure_data_equal_the_maps(maps):
    fig = roa_figure(maps, x0=(8.0, -100.0))
    heat = [t for t in fig.data if t.type == "heatmap"]
    marks = [t for t in fig.data if t.type == "scatter"]
    assert len(heat) == 3 and len(marks) == 3
    titles = [a.text for a in fig.layout.annotations]
    for k, (h, m) in enumerate(zip(heat, maps, strict=True)):
        assert np.array_equal(np.asarray(h.z), m.success.T.astype(int))
        assert np.array_equal(np.asarray(h.x), m.alpha_deg) and np.array_equal(
            np.asarray(h.y), m.alpha_dot_deg
        )
        assert h.name == m.controller
        assert f"{m.area:,.0f} °²/s" in titles[k] and m.controller.upper() in titles[k]
        # z[row][col] is the start (x[col], y[row]): the cell a click reports
        i, j = 2, 4
        assert h.z[j][i] == int(m.success[i, j])
        # each heat map and its marker share one pair of axes
        assert marks[k].xaxis == h.xaxis and marks[k].yaxis == h.yaxis
        assert tuple(marks[k].x) == (8.0,) and tuple(marks[k].y) == (-100.0,)
    assert len({h.xaxis for h in heat}) == 3  # side by side
    assert maps[1].fraction != maps[0].fraction  # LQR and FSF differ, so the titles test something
    assert not [t for t in roa_figure(maps).data if t.type == "scatter"]  # no x0, no marker
    with pytest.raises(ValueError):
        roa_figure([])


def test_robustness_run_equals_robustness(designs, run):
    apart = robustness(designs, SPEC, ("fsf", "lqr"), samples=60, tolerance=40.0, seed=3)
    # json text, not ==: a failed sample's settling time is NaN, and NaN != NaN
    assert json.dumps(run.summary, sort_keys=True) == json.dumps(apart, sort_keys=True)
    again = run_sweep(run.mc)
    assert np.array_equal(again.success, run.outcomes.success)
    assert len(run.outcomes) == 120


def test_robustness_figures_data_equal_the_outcomes(run):
    mc, out, summary = run.mc, run.outcomes, run.summary
    figs = robustness_figures(mc, out, summary)
    assert set(figs) >= {"success", "histograms", "scatter"}

    bar = figs["success"].data[0]
    assert list(bar.x) == ["FSF", "LQR"]
    assert list(bar.y) == [summary["fsf"]["success_rate"], summary["lqr"]["success_rate"]]

    hists = figs["histograms"].data
    assert len(hists) == 4  # (settling, peak) per controller
    for c, name in enumerate(("fsf", "lqr")):
        ok = out.success[c::2]
        settle = out.settling_time[c::2][ok]
        assert np.array_equal(np.asarray(hists[2 * c].x), settle[np.isfinite(settle)])
        assert np.array_equal(np.asarray(hists[2 * c + 1].x), out.peak_voltage[c::2])
        assert hists[2 * c].name == name.upper()

    top = influential_parameters(summary, 2)
    assert len(top) == 2
    best = max(abs(e["correlation"] or 0) for s in summary.values() for e in s["influence"])
    first = max(
        abs(e["correlation"] or 0)
        for s in summary.values()
        for e in s["influence"]
        if e["parameter"] == top[0]
    )
    assert first == best
    dev = mc.deviations()
    jx, jy = list(mc.vary).index(top[0]), list(mc.vary).index(top[1])
    pts = figs["scatter"].data
    assert len(pts) == 4  # (success, failure) per controller
    assert 0 < summary["fsf"]["successes"] < 60  # 40 % off: both traces of the FSF hold points
    for c in range(2):
        ok = out.success[c::2]
        for trace, mask in ((pts[2 * c], ok), (pts[2 * c + 1], ~ok)):
            assert trace.meta == ("fsf", "lqr")[c]
            samples = np.asarray(trace.customdata)[:, 0]
            assert np.array_equal(samples, np.flatnonzero(mask))
            assert np.array_equal(np.asarray(trace.x), dev[mask, jx])
            assert np.array_equal(np.asarray(trace.y), dev[mask, jy])
    assert top[0] in figs["scatter"].layout.xaxis.title.text


def test_robustness_figures_reject_mismatched_outcomes(run, designs):
    other = robustness_run(designs, SPEC, ("lqr",), samples=5, tolerance=10.0)
    with pytest.raises(ValueError):
        robustness_figures(run.mc, other.outcomes, run.summary)


def test_qmap_figure_log_axes_and_values():
    values = np.array([[1.0, 2.0, np.nan], [3.0, 4.0, 5.0]])
    qm = QMap(("q11", "q22"), "settling_time", np.array([1.0, 10.0]), np.array([1.0, 3.0, 9.0]), values)
    fig = qmap_figure(qm, current=(6.0, 1.0))
    h = fig.data[0]
    assert np.array_equal(np.asarray(h.z), values.T, equal_nan=True)
    assert np.array_equal(np.asarray(h.x), qm.x) and np.array_equal(np.asarray(h.y), qm.y)
    assert fig.layout.xaxis.type == "log" and fig.layout.yaxis.type == "log"
    assert fig.layout.xaxis.title.text == "q11" and fig.layout.yaxis.title.text == "q22"
    assert tuple(fig.data[1].x) == (6.0,) and tuple(fig.data[1].y) == (1.0,)
    assert "settling time" in fig.data[0].colorbar.title.text
    assert len(qmap_figure(qm).data) == 1


# --- one colour per controller in every figure -------------------------------------------------


def _hex(colour: str) -> str:
    return colour.lower()


def test_every_figure_builder_colours_a_controller_with_the_registry_colour(designs, maps, run):
    """The plotly analysis figures, the report's design figures and the dashboard's uPlot series
    draw each controller's traces (lines, bars, histograms, heat maps, pole markers) in
    rip_dash.controllers.COLOURS, so FSF, LQR and PID look the same everywhere."""
    from rip_dash.controllers import COLOURS, LABELS, REGISTRY, STATE_FEEDBACK
    from rip_dash.figures.design import locus_figure, poles_figure, responses_figure
    from rip_dash.sim.simulate import simulate
    from rip_dash.ui.results import plots

    assert len(set(COLOURS.values())) == len(COLOURS)  # each controller its own colour
    seen: dict[str, set[str]] = {k: set() for k in REGISTRY}

    def saw(key: str, colour: str) -> None:
        assert _hex(colour) == _hex(COLOURS[key]), (key, colour)
        seen[key].add(colour)

    # region-of-attraction maps: the caught starts of each map in its controller's colour
    for h, m in zip([t for t in roa_figure(maps).data if t.type == "heatmap"], maps, strict=True):
        saw(m.controller, h.colorscale[-1][1])
    # robustness: the bars and the histograms
    figs = robustness_figures(run.mc, run.outcomes, run.summary)
    bar = figs["success"].data[0]
    for label, colour in zip(bar.x, bar.marker.color, strict=True):
        saw(next(k for k, v in LABELS.items() if v == label), colour)
    for h in figs["histograms"].data:
        saw(h.legendgroup, h.marker.color)
    # the report's responses and pole map
    runs = {k: simulate(designs, SPEC.replace(controller=k, duration=0.2)) for k in REGISTRY}
    for t in responses_figure(runs).data:
        saw(t.legendgroup, t.line.color)
    by_label = {v: k for k, v in LABELS.items()}
    poles = [t for t in poles_figure(designs).data if t.name in by_label]
    assert [by_label[t.name] for t in poles] == list(STATE_FEEDBACK)
    for t in poles:
        saw(by_label[t.name], t.marker.color)
    pid_markers = [t for t in locus_figure(designs).data if t.name.startswith("inner loop")]
    assert len(pid_markers) == 1
    saw("pid", pid_markers[0].marker.color)
    # the dashboard's uPlot series: responses and s-plane markers
    for s in plots.time_series("alpha")[1:]:
        key = by_label[s["label"].removesuffix(" (previous)")]
        if s["label"].endswith("(previous)"):
            rgb = ",".join(str(int(COLOURS[key][i : i + 2], 16)) for i in (1, 3, 5))
            assert s["stroke"].startswith(f"rgba({rgb},")  # the registry colour, faded
        else:
            saw(key, s["stroke"])
    sp = [s for s in plots.s_plane_series() if s.get("label") in by_label]
    assert [by_label[s["label"]] for s in sp] == list(STATE_FEEDBACK)
    for s in sp:
        saw(by_label[s["label"]], s["points"]["stroke"])
    saw("pid", next(s for s in plots.locus_series() if s["label"] == "inner loop at Ki")["points"]["stroke"])
    assert all(seen.values()), seen  # every controller was drawn somewhere
