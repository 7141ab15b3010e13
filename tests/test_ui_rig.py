"""The dashboard on the rigs people own: presets, plant effects, the loop and discrete designs.

A :class:`~rip_dash.ui.session.Session` runs on a real viser server (no browser) with the
real engine (:func:`rip_dash.ui.results.state.compute`), driven through its public seams
(``apply_values``, ``dispatch``, ``actions``, ``panel``). Expected values come from the
engine itself (:func:`rip_dash.design.default_design`, :func:`rip_dash.plant.params.preset_info`,
:func:`rip_dash.design.design_all`), never typed in.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
import viser

from rip_dash.design import DesignSpec, default_design, design_all
from rip_dash.export import load_json
from rip_dash.plant.params import PRESETS, PlantParams, load_preset, preset_info
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.panel import controls as ct
from rip_dash.ui.panel import values as cv
from rip_dash.ui.panel.actions import ActionId
from rip_dash.ui.results import state as st
from rip_dash.ui.results import texts as tx
from rip_dash.ui.session import Session


def _change(session: Session, values: dict[str, Any]) -> None:
    session.apply_values(values)
    assert session.wait_idle(30)


def _choose_preset(session: Session, name: str) -> None:
    _change(session, {"preset": name})


# --- presets ------------------------------------------------------------------------


def test_the_preset_dropdown_lists_every_preset(session: Session) -> None:
    assert set(session.panel.preset.options) == set(PRESETS)
    assert {"paper", "paper-pid", "rotpen-srv02", "qube-servo-2"} <= set(PRESETS)


@pytest.mark.parametrize("name", ["qube-servo-2", "rotpen-srv02"])
def test_a_rig_preset_brings_its_plant_design_defaults_vmax_and_encoders(session: Session, name: str) -> None:
    info = preset_info(name)
    _choose_preset(session, name)
    res = session.results
    assert session.error is None and res is not None
    assert res.params == info.params  # lp, Jp, Bp, Tc included
    defaults = default_design(info.params)
    assert res.designs.spec == defaults  # the swing-up scaled to the plant, not the paper's
    assert res.params.Vmax == info.params.Vmax and res.sim.counts == info.encoder_counts
    assert session.panel.quantize.label == f"encoders ({info.encoder_counts}/rev)"
    assert f"({name})" in session.panel.plant_md.content
    # every slider's range covers its new value
    values = session.values()
    for name_, handle in session.panel.inputs.items():
        if isinstance(handle, viser.GuiSliderHandle):
            assert handle.min <= values[name_] <= handle.max, name_
    for name_, slider in session.panel.log_sliders.items():
        if values[name_] > 0:
            assert slider.min <= math.log10(values[name_]) <= slider.max, name_


def test_slider_ranges_follow_the_plant(session: Session) -> None:
    _choose_preset(session, "qube-servo-2")
    params = preset_info("qube-servo-2").params
    defaults = default_design(params)
    for name in ct.SCALED_CONTROLS:
        handle = session.panel.inputs[name]
        value = getattr(defaults, name)
        # the paper's span around its default, scaled: the default is neither pinned to an edge ...
        assert handle.min < value < handle.max, name
        # ... nor lost in a range the size of the paper's magnitudes
        assert handle.max <= 4 * abs(value) and handle.step <= abs(value) / 10, name
    assert session.panel.inputs["energy_gain"].max >= 90_000  # the QUBE pumps 900 times harder
    assert session.panel.inputs["energy_target"].max < 0.05  # ... towards a 30 times smaller energy
    _choose_preset(session, "paper")
    assert session.panel.inputs["energy_gain"].max == ct.CONTROL_BY_NAME["energy_gain"].hi
    assert session.panel.inputs["energy_target"].max == ct.CONTROL_BY_NAME["energy_target"].hi


@pytest.mark.parametrize("name", ["qube-servo-2", "rotpen-srv02"])
def test_a_rig_swings_up_and_the_lqr_catches_and_balances_in_the_dashboard(
    session: Session, name: str
) -> None:
    _choose_preset(session, name)
    _change(session, {"scenario": "swingup"})
    session.dispatch(ActionId.SCENARIO)  # its initial state: hanging at rest, 10 s
    assert session.wait_idle(30)
    res = session.results
    assert session.error is None and res.sim.swingup and math.isclose(res.sim.x0[1], math.pi)
    run = res.runs["lqr"]
    assert run.status == "ok" and run.catch_times and run.catch_times[0] < 10.0
    assert run.balanced  # and holds to the end
    assert np.max(np.abs(run.u)) <= res.params.Vmax + 1e-12  # |V| never above the limit
    assert {1, 2} <= set(np.unique(run.mode))  # swing-up, then balance


def test_reset_gives_the_current_presets_defaults(session: Session) -> None:
    _choose_preset(session, "qube-servo-2")
    _change(session, {"energy_gain": 1234.0, "counts": 100.0})
    session.dispatch(ActionId.RESET)
    assert session.wait_idle(30)
    assert session.results.designs.spec == default_design(preset_info("qube-servo-2").params)
    assert session.values()["counts"] == 2048


def test_a_session_started_on_a_rig_preset_has_its_encoders(server: viser.ViserServer) -> None:
    s = Session(server.gui, server.scene, preset="qube-servo-2")
    try:
        assert s.wait_idle(30)
        assert s.results.sim.counts == 2048 and s.panel.quantize.label == "encoders (2048/rev)"
        assert s.results.designs.spec == default_design(preset_info("qube-servo-2").params)
    finally:
        s.stop()
        server.gui.reset()


# --- plant effects, the loop and discrete designs -------------------------------------


def test_uniform_rod_shows_the_rods_values_and_passes_none(session: Session) -> None:
    p = session.setup.params
    values = session.values()
    assert values["uniform_rod"] and values["lp"] == p.L / 2 and values["Jp"] == p.m * p.L**2 / 12
    assert session.panel.inputs["lp"].disabled and session.panel.inputs["Jp"].disabled
    assert session.results.params.lp is None and session.results.params.Jp is None
    _change(session, {"uniform_rod": False, "lp": 0.15, "Jp": 1.5e-3})
    assert not session.panel.inputs["lp"].disabled
    assert session.results.params.lp == 0.15 and session.results.params.Jp == 1.5e-3
    _change(session, {"uniform_rod": True})
    assert session.results.params.lp is None and session.values()["lp"] == p.L / 2


def test_bp_tc_delay_counts_and_sampling_reach_the_engine(session: Session) -> None:
    _change(
        session,
        {"Bp": 1e-3, "Tc": 2e-3, "ts_fb": 5.0, "delay_samples": 1.0, "delay": 2.0, "counts": 1024.0},
    )
    res = session.results
    assert session.error is None, session.error
    assert res.params.Bp == 1e-3 and res.params.Tc == 2e-3
    assert res.designs.spec.ts_fb == 0.005 and res.designs.spec.delay_samples == 1
    assert res.sim.delay == pytest.approx(0.010, abs=1e-15) and res.sim.counts == 1024
    assert res.designs.discrete is not None and res.designs.discrete.lqr.K.size == 5
    assert session.panel.quantize.label == "encoders (1024/rev)"


def test_gains_text_shows_continuous_and_discrete_gains_and_which_is_simulated(session: Session) -> None:
    _change(session, {"ts_fb": 10.0, "delay_samples": 2.0})
    d = session.results.designs
    text = session.view.responses.gains_md.content
    for K in (d.fsf.K, d.lqr.K, d.discrete.fsf.K, d.discrete.lqr.K):
        for k in K:
            assert f"{k:.4f}" in text
    assert "| FSF (z) |" in text and "| LQR (z) |" in text and "K_u[k−2]" in text
    assert "T_fb = 10 ms" in text and "uses the **continuous** gains" in text
    continuous = session.results.runs["lqr"]
    _change(session, {"discrete": True})
    assert session.results.sim.discrete
    assert "uses the **discrete** gains" in session.view.responses.gains_md.content
    assert not np.array_equal(session.results.runs["lqr"].u, continuous.u)  # other gains, another run


def test_a_fractional_sample_count_is_a_message_not_a_crash(session: Session) -> None:
    good = session.results
    _change(session, {"delay_samples": 1.5})
    assert session.error is not None and "must be a whole number" in session.error
    assert session.results is good


# --- round trips ------------------------------------------------------------------


def _rig_values(params: PlantParams) -> dict[str, Any]:
    values = cv.default_values(params)
    values.update(
        uniform_rod=False,
        lp=0.15,
        Jp=1.3e-3,
        Bp=2e-3,
        Tc=1e-3,
        ts_fb=5.0,
        delay_samples=2.0,
        delay=2.0,  # 10 ms: also a whole number of the PID's 10 ms samples, as the engine requires
        counts=2000.0,
        discrete=True,
        quantize=True,
    )
    return values


def test_values_round_trip_through_the_specs() -> None:
    values = _rig_values(PlantParams())
    params, design, sim = cv.specs_from_values(values, PlantParams())
    assert (params.lp, params.Jp, params.Bp, params.Tc) == (0.15, 1.3e-3, 2e-3, 1e-3)
    assert (design.ts_fb, design.delay_samples) == (0.005, 2)
    assert (sim.delay, sim.counts, sim.discrete) == (0.01, 2000, True)
    back = cv.values_from_specs(params, design, sim)
    for key, value in back.items():
        assert values[key] == value, key
    assert cv.specs_from_values(back, PlantParams()) == (params, design, sim)


def test_the_rod_round_trips_as_absent() -> None:
    params, design, sim = cv.specs_from_values(cv.default_values(), PlantParams())
    assert params.lp is None and params.Jp is None
    assert cv.values_from_specs(params, design, sim)["uniform_rod"]


def test_export_and_upload_round_trip_every_new_input(session: Session) -> None:
    _change(session, _rig_values(session.setup.params))
    res = session.results
    assert session.error is None, session.error
    text = session.actions.download("json")
    assert text is not None
    data = json.loads(text)
    # the export states the loop it was made for (export.py): period, delay, encoders
    assert data["loop"]["sample_period_s"] == 0.005 and data["loop"]["delay_assumed"]["discrete_samples"] == 2
    assert data["loop"]["simulated_delay_s"] == 0.01 and data["loop"]["encoder_counts"] == 2000
    assert data["params"]["lp"] == 0.15 and data["params"]["Tc"] == 1e-3
    assert data["sim"]["discrete"] is True
    header = session.actions.download("h")
    assert header is not None and "2000" in header
    _change(session, {"preset": "qube-servo-2"})
    assert session.results.params != res.params
    assert session.actions.load_file("saved.json", text.encode("utf-8"))
    assert session.wait_idle(30)
    again = session.results
    assert again.params == res.params and again.designs.spec == res.designs.spec
    assert again.sim == res.sim
    assert np.array_equal(again.designs.discrete.lqr.K, res.designs.discrete.lqr.K)
    assert load_json(text).sim == res.sim


def test_a_preset_file_upload_gets_the_plants_own_design_defaults(session: Session) -> None:
    info = preset_info("qube-servo-2")
    rig = {"name": "my-rig", "params": info.params.to_dict(), "encoder_counts": info.encoder_counts}
    assert session.actions.load_file("rig.json", json.dumps(rig).encode("utf-8"))
    assert session.wait_idle(30)
    res = session.results
    assert res.params == info.params and res.designs.spec == default_design(info.params)
    assert res.designs.spec != DesignSpec() and res.sim.counts == 2048


def test_default_design_is_used_for_missing_design_inputs() -> None:
    params = preset_info("qube-servo-2").params
    values = {k: v for k, v in cv.default_values(params).items() if k not in ct.SCALED_CONTROLS}
    _, design, _ = cv.specs_from_values(values, params)
    assert design == default_design(params)
    _, design, _ = cv.specs_from_values(cv.default_values(params), params)
    assert design == default_design(params)
    assert SimSpec().counts == 4096  # the paper rigs' encoders, which default_values keeps
    assert design_all(params, design).swingup.energy_target == default_design(params).energy_target


def test_a_tap_with_a_non_finite_size_is_refused_and_not_stored(session: Session) -> None:
    _change(session, {"tap": math.nan})
    session.dispatch(ActionId.TAP)
    assert session.setup.tap is None and "tap Δα̇ [rad/s] must be a finite number" in session.error
    _change(session, {"tap": 2.0})  # the slider mended: the next cycle runs
    assert session.error is None


def test_a_zero_on_a_log_slider_sits_at_the_far_left_of_its_new_range(session: Session) -> None:
    _choose_preset(session, "rotpen-srv02")  # Tc = 0
    lo, hi, _ = cv.control_ranges(preset_info("rotpen-srv02").params)["Tc"]
    slider = session.panel.log_sliders["Tc"]
    assert (slider.min, slider.max) == (lo, hi) and slider.value == lo
    assert session.values()["Tc"] == 0.0


def test_a_delay_the_pid_cannot_take_leaves_the_other_runs() -> None:
    """1 ms of delay is one FSF/LQR sample but not a whole 10 ms PID sample: the PID alone is skipped."""
    params = load_preset("paper")
    values = cv.default_values(params) | {"delay": 1}
    p, design, sim = cv.specs_from_values(values, params)
    assert math.isclose(sim.delay, 0.001)
    res = st.compute(p, design, sim)
    assert set(res.runs) == {"fsf", "lqr"} and res.runs["lqr"].balanced
    assert res.problems["pid"].startswith("PID: not simulated,")
    status = tx.status_markdown(None, res)
    assert "✔ LQR" in status and "⚠ PID: not simulated" in status
