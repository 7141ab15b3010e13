"""The dashboard's Estimator folder, without a browser: values, the panel, the plot, bad input.

Sessions run on a real viser server (the ``server`` fixture) and are driven through their
public seams, as in ``tests/test_ui.py``; the engine is the real one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser

from rip_dash.design.estimators import measurement_variance
from rip_dash.export import load_json
from rip_dash.lab.results import LabInputError, set_names, step_specs
from rip_dash.plant.params import PRESETS, load_preset, preset_info
from rip_dash.sim.simulate import SimSpec
from rip_dash.ui.lab.inputs import input_names, is_locked, lock_inputs
from rip_dash.ui.panel import values as cv
from rip_dash.ui.panel.controls import ESTIMATOR_INPUTS
from rip_dash.ui.panel.dispatch import ActionId
from rip_dash.ui.results import plots
from rip_dash.ui.results.pipeline import refused_loop
from rip_dash.ui.results.state import compute
from rip_dash.ui.session import Session

ESTIMATOR_NAMES = ("estimator", "filter_hz", "observer_speed", "process_noise")


def _change(session: Session, values: dict) -> None:
    session.apply_values(values)
    assert session.wait_idle(60)


def _choose_preset(session: Session, name: str) -> None:
    session.panel.preset.value = name  # as the dropdown does: its callback dispatches PRESET
    assert session.wait_idle(60)


def _shown(session: Session, name: str) -> bool:
    panel = session.panel
    return panel.weights[name].visible if name in panel.weights else panel.inputs[name].visible


# --- values and presets (no server) ------------------------------------------------------


def test_the_estimator_values_become_the_sim_spec_and_come_back() -> None:
    params = load_preset("paper")
    values = cv.default_values(params) | {
        "estimator": "observer",
        "filter_hz": 30.0,
        "observer_speed": 3.5,
        "process_noise": 0.2,
    }
    _, design, sim = cv.specs_from_values(values, params)
    assert (sim.estimator, sim.filter_hz, sim.observer_speed, sim.process_noise) == (
        "observer",
        30.0,
        3.5,
        0.2,
    )
    back = cv.values_from_specs(params, design, sim)
    assert {k: back[k] for k in ESTIMATOR_NAMES} == {k: values[k] for k in ESTIMATOR_NAMES}


def test_values_without_an_estimator_keep_the_loop_before_estimators() -> None:
    params = load_preset("paper")
    values = {k: v for k, v in cv.default_values(params).items() if k not in ESTIMATOR_NAMES}
    assert cv.specs_from_values(values, params)[2].estimator is None
    # and a spec with None comes back as the estimator it resolves to: the same run
    sim = SimSpec(quantize=True)
    assert (
        cv.values_from_specs(params, cv.specs_from_values(values, params)[1], sim)["estimator"]
        == "derivative"
    )


@pytest.mark.parametrize("name", PRESETS)
def test_each_preset_gives_its_estimator_and_filter(name: str) -> None:
    info = preset_info(name)
    values = cv.default_values(
        info.params, info.encoder_counts, estimator=info.estimator, filter_hz=info.filter_hz
    )
    sim = cv.specs_from_values(values, info.params)[2]
    assert (sim.estimator, sim.filter_hz) == (info.estimator, info.filter_hz)
    assert info.estimator == ("kalman" if name in ("qube-servo-2", "rotpen-srv02") else "true")
    changed = cv.preset_values(
        info.params, info.encoder_counts, estimator=info.estimator, filter_hz=info.filter_hz
    )
    assert (changed["estimator"], changed["filter_hz"]) == (info.estimator, info.filter_hz)
    # a fitted or loaded plant (no estimator given) leaves the estimator as it is
    assert not set(ESTIMATOR_NAMES) & set(cv.preset_values(info.params, info.encoder_counts))


def test_the_measurement_noise_line_is_the_engines_figure() -> None:
    text = cv.measurement_noise_markdown({"counts": 2048.0, "noise_std": 0.1})
    r = measurement_variance(2048, math.radians(0.1))
    assert f"r = {r:.3g} rad²" in text and "2048/rev" in text
    assert "—" in cv.measurement_noise_markdown({"counts": float("nan"), "noise_std": 0.0})


# --- the plot's data ------------------------------------------------------------------------


def test_the_estimate_plot_holds_true_and_estimated_alpha_dot(designs) -> None:
    from rip_dash.sim.simulate import simulate

    spec = SimSpec(controller="lqr", quantize=True, estimator="kalman")
    run = simulate(designs, spec)
    t = plots.time_grid(spec.duration)
    (tt, fsf, fsf_hat, lqr, lqr_hat), (lo, hi) = plots.estimate_data(t, {"lqr": run})
    assert tt is t and np.isnan(fsf).all() and np.isnan(fsf_hat).all()  # FSF not given: empty
    assert np.allclose(lqr, np.interp(t, run.t, run.x[:, 3]))
    assert np.allclose(lqr_hat, np.interp(t, run.t, run.rate_estimate[:, 1]))
    assert not np.allclose(lqr, lqr_hat)  # a Kalman filter on 4096 counts is not the exact rate
    assert lo <= min(lqr.min(), lqr_hat.min()) and hi >= max(lqr.max(), lqr_hat.max())
    labels = [s["label"] for s in plots.estimate_series()]
    assert labels == ["t [s]", "FSF α̇", "FSF α̇ estimate", "LQR α̇", "LQR α̇ estimate"]


def test_a_refused_fsf_or_lqr_loop_is_bad_input_but_a_refused_pid_is_not() -> None:
    params = load_preset("paper")
    values = cv.default_values(params) | {"estimator": "observer", "observer_speed": 10.0, "ts_fb": 20.0}
    res = compute(*cv.specs_from_values(values, params))
    message = refused_loop(res)
    assert message is not None and "Nyquist" in message and message.startswith("FSF: not simulated")
    pid_only = compute(*cv.specs_from_values(cv.default_values(params) | {"delay": 1}, params))
    assert "pid" in pid_only.problems and refused_loop(pid_only) is None


# --- a session ------------------------------------------------------------------------------


def test_the_folder_shows_the_inputs_of_the_chosen_estimator(session: Session) -> None:
    panel = session.panel
    assert session.values()["estimator"] == "true" and session.results.sim.estimator == "true"
    assert not session.view.responses.estimate.visible  # no estimate to show: nothing sent
    for choice in ("true", "derivative", "observer", "kalman"):
        panel.estimator.value = choice  # as the dropdown does
        for name, readers in ESTIMATOR_INPUTS.items():
            assert _shown(session, name) == (choice in readers), (choice, name)
        assert panel.noise_md.visible == (choice == "kalman")
    assert session.wait_idle(60)
    assert session.results.sim.estimator == "kalman" and session.view.responses.estimate.visible
    _change(session, {"noise_std": 0.2})
    r = measurement_variance(int(session.values()["counts"]), math.radians(0.2))
    assert f"r = {r:.3g} rad²" in panel.noise_md.content


def test_a_rig_preset_brings_its_estimator_and_a_reset_brings_it_back(session: Session) -> None:
    _choose_preset(session, "qube-servo-2")
    sim = session.results.sim
    assert (sim.estimator, sim.filter_hz) == ("kalman", 25.0)
    assert session.values()["estimator"] == "kalman" and _shown(session, "process_noise")
    estimate = session.view.responses.estimate.data
    lqr = session.results.runs["lqr"]
    assert np.allclose(estimate[4], np.interp(estimate[0], lqr.t, lqr.rate_estimate[:, 1]), equal_nan=True)
    _change(session, {"estimator": "derivative", "filter_hz": 40.0})
    assert session.results.sim.estimator == "derivative"
    session.dispatch(ActionId.RESET)
    assert session.wait_idle(60)
    assert (session.results.sim.estimator, session.results.sim.filter_hz) == ("kalman", 25.0)
    _choose_preset(session, "paper")
    assert (session.results.sim.estimator, session.results.sim.filter_hz) == ("true", 10.0)


def test_an_estimator_the_engine_refuses_shows_a_message_and_keeps_the_last_good(session: Session) -> None:
    _change(session, {"estimator": "observer", "ts_fb": 20.0})
    good = session.results
    assert session.error is None and good.sim.estimator == "observer"
    plot = session.view.responses.estimate.data
    _change(session, {"observer_speed": 10.0})  # 10 times the FSF's poles: past Nyquist at 20 ms
    assert session.error is not None and "Nyquist" in session.error
    assert "Nyquist" in session.view.status_md.content and "last good" in session.view.status_md.content
    assert session.results is good and session.view.responses.estimate.data is plot
    assert session.values()["observer_speed"] == 10.0  # the user's input stays as typed
    _change(session, {"observer_speed": 2.0})
    assert session.error is None and session.results is not good


def test_the_json_export_carries_the_estimator_and_loads_it_back(session: Session) -> None:
    _change(session, {"estimator": "kalman", "process_noise": 0.5})
    text = session.actions.download("json")
    assert text is not None
    sim = load_json(text).sim
    assert (sim.estimator, sim.process_noise) == ("kalman", 0.5)
    _change(session, {"estimator": "true"})
    assert session.actions.load_file("saved.json", text.encode("utf-8"))
    assert session.wait_idle(60)
    assert session.values()["estimator"] == "kalman" and session.values()["process_noise"] == 0.5
    assert session.results.sim.estimator == "kalman" and _shown(session, "process_noise")


def test_a_session_started_on_a_rig_preset_uses_its_estimator(server: viser.ViserServer) -> None:
    s = Session(server.gui, server.scene, preset="rotpen-srv02")
    try:
        assert s.wait_idle(60)
        assert s.results.sim.estimator == "kalman" and s.values()["filter_hz"] == 10.0
    finally:
        s.stop()
        server.gui.reset()


# --- labs ------------------------------------------------------------------------------------


def test_a_lab_step_may_set_and_lock_the_estimator(session: Session) -> None:
    assert set(ESTIMATOR_NAMES) <= set(set_names())
    _, _, _, sim = step_specs("qube-servo-2", {"estimator": "observer", "observer_speed": 3, "filter_hz": 25})
    assert (sim.estimator, sim.observer_speed, sim.filter_hz) == ("observer", 3.0, 25.0)
    with pytest.raises(LabInputError, match="unknown estimator"):
        step_specs("paper", {"estimator": "magic"})
    with pytest.raises(LabInputError, match="process_noise"):
        step_specs("paper", {"process_noise": -1})
    assert input_names(["estimator", "process_noise"]) == ("estimator", "process_noise")
    done = lock_inputs(session.panel, ESTIMATOR_NAMES, True)
    assert done == ESTIMATOR_NAMES and all(is_locked(session.panel, n) for n in ESTIMATOR_NAMES)
    lock_inputs(session.panel, ESTIMATOR_NAMES, False)
    assert not any(is_locked(session.panel, n) for n in ESTIMATOR_NAMES)


def test_the_estimate_plot_follows_each_cycle(session: Session) -> None:
    """The estimate plot is published with the other response plots, from the shown runs."""
    before = session.view.responses.estimate.data
    _change(session, {"estimator": "derivative", "quantize": True})
    after = session.view.responses.estimate.data
    assert after is not before
    lqr = session.results.runs["lqr"]
    assert np.allclose(after[4], np.interp(after[0], lqr.t, lqr.rate_estimate[:, 1]), equal_nan=True)
    assert not np.allclose(after[3], after[4])  # the derivative of quantised angles is not the rate


def test_a_run_at_another_sample_period_is_not_served_from_the_cache() -> None:
    """The run cache's key holds ``ts_fb`` and the discrete gains: the continuous FSF gains are the
    same at 10 and 20 ms, their runs are not (the observer at 10x is refused at 20 ms only)."""
    from rip_dash.design import design_all
    from rip_dash.sim.simulate import simulate

    params = load_preset("paper")
    base = cv.default_values(params) | {"estimator": "observer", "observer_speed": 10.0}
    at_10 = compute(*cv.specs_from_values(base | {"ts_fb": 10.0}, params))
    assert "fsf" in at_10.runs
    at_20 = compute(*cv.specs_from_values(base | {"ts_fb": 20.0}, params))
    assert "fsf" not in at_20.runs and "Nyquist" in at_20.problems["fsf"]
    for discrete in (False, True):
        values = cv.default_values(params) | {"discrete": discrete, "delay_samples": 1.0}
        for ts in (10.0, 20.0):
            plant, design, sim = cv.specs_from_values(values | {"ts_fb": ts}, params)
            fresh = simulate(design_all(plant, design), sim.replace(controller="lqr"))
            assert np.array_equal(compute(plant, design, sim).runs["lqr"].x, fresh.x), (discrete, ts)


def test_the_report_draws_the_estimate_when_there_is_one() -> None:
    from rip_dash.report.build import build_report

    params = load_preset("paper")
    kalman = build_report(params, None, SimSpec(estimator="kalman", quantize=True), sweeps=False)
    assert 'id="fig-estimate"' in kalman or "id=fig-estimate" in kalman
    assert "<code>kalman</code> estimator" in kalman
    exact = build_report(params, None, SimSpec(estimator="true"), sweeps=False)
    assert "fig-estimate" not in exact and "estimator" not in exact.split("id=responses")[1].split("<ul>")[0]


def test_the_estimator_folder_alone_builds_through_its_owners_builders(server: viser.ViserServer) -> None:
    """EstimatorFolder makes its dropdown and controls with the builders it is given (the panel's),
    in the folder's order, and shows only what the chosen estimator reads."""
    from rip_dash.ui.panel.controls import CONTROL_BY_NAME
    from rip_dash.ui.panel.estimator import FOLDER, EstimatorFolder

    made: list[str] = []

    def add_choice(name, options, initial, hint):
        made.append(name)
        return server.gui.add_dropdown(name, options, initial_value=initial, hint=hint)

    def add_control(ctl, value):
        made.append(ctl.name)
        return server.gui.add_number(ctl.label, value)

    try:
        defaults = {"estimator": "observer", "observer_speed": 3.0, "counts": 2048, "noise_std": 0.1}
        folder = EstimatorFolder(server.gui, defaults, add_choice=add_choice, add_control=add_control)
        names = [c.name for c in CONTROL_BY_NAME.values() if c.folder == FOLDER]
        assert made == ["estimator", *names] and set(names) == set(ESTIMATOR_INPUTS)
        assert folder.choice.value == "observer" and folder.controls["observer_speed"].value == 3.0
        assert folder.controls["filter_hz"].value == CONTROL_BY_NAME["filter_hz"].lo  # absent: lo
        for choice in ("true", "derivative", "observer", "kalman", "observer"):
            folder.show(choice)
            shown = {n for n, w in folder.controls.items() if w.visible}
            assert shown == {n for n, readers in ESTIMATOR_INPUTS.items() if choice in readers}
            assert folder.noise_md.visible == (choice == "kalman")
        r = measurement_variance(2048, math.radians(0.1))
        assert f"r = {r:.3g} rad²" in folder.noise_md.content
        folder.show_noise({"counts": 1024, "noise_std": 0.0})
        assert f"r = {measurement_variance(1024, 0.0):.3g} rad²" in folder.noise_md.content
    finally:
        server.gui.reset()
