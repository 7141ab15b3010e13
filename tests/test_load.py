"""A classroom on one server, at CI scale: nothing lost, no cross-talk, no leaks.

The server runs in its own process and is driven only through viser's websocket
protocol (``benchmarks/bench_load.py``); the soak is ``scripts/soak.py`` at a smaller
scale. Latency figures belong to the benchmark; the one timing assertion here is the
issue's requirement for a lecture (``--shared``): one change reaches 30 viewers with a
95th percentile of at most 300 ms (measured 22 ms median, 43 ms p95 on a loaded 2-core
machine, so the bound has a wide margin).
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from benchmarks.bench_load import ServerProcess, run_load, summary
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import simulate
from rip_dash.ui.panel import controls as ct
from rip_dash.ui.panel import values as cv
from rip_dash.ui.results import state as st
from scripts.soak import POOL_MAX, soak


def test_shared_runs_equal_fresh_simulations() -> None:
    """compute() reuses runs across calls: each must equal a fresh simulation of its own designs."""
    base = load_preset("paper")
    values = cv.default_values(base)
    steps = [
        {"q22": 7.0},  # LQR only: the FSF and PID runs are reused
        {"omega0": 12.0},  # FSF only
        {"Ki": 95.0},
        {"ts": 0.02},
        {"Vmax": 6.0},  # the plant: every run changes
        {"q22": 1.0, "omega0": 10.0, "Ki": 80.0, "ts": 0.01, "Vmax": 10.0},  # back: reused from earlier
        {"scenario": "swingup", "alpha0": 180.0, "duration": 10.0},
        {"energy_gain": 40.0},  # swing-up constants reach every run
        {"model": "full"},
    ]
    for change in steps:
        values.update(change)
        params, design, sim = cv.specs_from_values(values, base)
        for tap in (None, (1.0, 3.0)):
            res = st.compute(params, design, sim, tap=tap)
            for key, run in res.runs.items():
                fresh = simulate(res.designs, res.sim.replace(controller=key))
                assert run.spec == fresh.spec, (change, key)
                assert np.array_equal(run.x, fresh.x) and np.array_equal(run.u, fresh.u), (change, key)
                assert np.array_equal(run.mode, fresh.mode) and run.status == fresh.status, (change, key)


def test_check_value_refuses_non_numbers_with_the_controls_label() -> None:
    ctl = ct.CONTROL_BY_NAME["q22"]
    assert cv.check_value(ctl, 3) == 3.0
    for bad, text in ((float("nan"), "finite"), (float("inf"), "finite"), ("1", "number"), (True, "number")):
        with pytest.raises(cv.ControlValueError, match=r"q22 \(α\)") as info:
            cv.check_value(ctl, bad)
        assert text in str(info.value)
    values = cv.default_values()
    values["R"] = float("-inf")
    with pytest.raises(cv.ControlValueError, match="R"):
        cv.specs_from_values(values, load_preset("paper"))


@pytest.mark.slow
def test_ten_tabs_get_their_own_results_and_nothing_is_lost() -> None:
    server = ServerProcess()
    try:
        res = asyncio.run(run_load(server.url, clients=10, rate=2.0, duration=15.0))
    finally:
        server.stop()
    assert res["lost"] == [] and res["settled"], res["lost"]  # final gains = fresh design of final value
    assert res["crosstalk_count"] == 0, res["crosstalk"]
    assert res["closed"] == [] and res["unresolved"] == 0
    assert res["changes_sent"] == 300


@pytest.mark.slow
def test_ten_tabs_through_the_front_and_two_workers_get_their_own_results() -> None:
    server = ServerProcess(workers=2)
    try:
        assert len(server.children()) == 2  # the front's two worker processes
        res = asyncio.run(run_load(server.url, clients=10, rate=2.0, duration=10.0))
    finally:
        server.stop()
    assert res["lost"] == [] and res["settled"], res["lost"]
    assert res["crosstalk_count"] == 0, res["crosstalk"]
    assert res["closed"] == [] and res["unresolved"] == 0
    assert len(res["first_results"]) == 10 and res["changes_sent"] == 200


@pytest.mark.slow
def test_shared_session_one_change_reaches_30_viewers_quickly() -> None:
    server = ServerProcess(shared=True)
    try:
        res = asyncio.run(run_load(server.url, clients=30, rate=2.0, duration=10.0, shared=True))
    finally:
        server.stop()
    assert res["lost"] == [] and res["crosstalk_count"] == 0 and res["closed"] == []
    lat = summary(res["server_latency"])
    assert lat["n"] == 30 * 20  # every viewer saw every change (or a later one)
    assert lat["p95"] <= 300.0, lat  # the bound for a lecture


@pytest.mark.slow
def test_small_soak_leaves_nothing_behind() -> None:
    res = soak(minutes=1.5, warmup=0.5, clients=3, changes=3, sample=2.0, log=None)
    assert res["waves"] >= 5 and res["wrong_results"] == 0
    assert res["sessions_end"] == 0  # DashApp.sessions is empty
    assert res["session_threads_end"] == 0  # every worker and animation thread ended
    assert res["live_sessions_end"] == 0  # no Session object survives a full gc
    idle_non_pool = res["threads_start"] - res["pool_threads_start"]
    assert res["threads_end"] - res["pool_threads_end"] == idle_non_pool, res["thread_names_end"]
    assert res["pool_threads_end"] <= POOL_MAX
    assert res["rss_growth"] <= 0.10, res["curve"]  # the bound, after the warm-up
