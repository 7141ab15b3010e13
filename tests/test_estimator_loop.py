"""The estimators in the compiled loop (issue 16): the kernel runs each as the compensator of
rip_dash.design.compensator, in every mode, and the sweeps, the CLI and the presets carry it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rip_dash.design import default_design, design_all
from rip_dash.design.compensator import compensator
from rip_dash.firmware.adapter import compensator_fields
from rip_dash.plant.params import preset_info
from rip_dash.results.evaluation import RunCache
from rip_dash.sim.angles import wrap
from rip_dash.sim.kernel_record import Comp
from rip_dash.sim.simulate import SimError, SimSpec, kernel_constants, simulate
from rip_dash.sweeps.engine import simulate_run
from rip_dash.sweeps.robustness import MonteCarlo, robustness_run, variable_parameters

REPO = Path(__file__).resolve().parents[1]
ESTIMATORS = ("derivative", "observer", "kalman")


@pytest.fixture(scope="module")
def qube():
    """qube-servo-2 as its rig runs: ts_fb = 5 ms, the discrete LQR made for one sample of delay."""
    info = preset_info("qube-servo-2")
    designs = design_all(info.params, default_design(info.params).replace(ts_fb=0.005, delay_samples=1))
    spec = SimSpec(controller="lqr", discrete=True, delay=0.005, counts=info.encoder_counts, duration=3.0)
    return designs, spec


@pytest.mark.parametrize("name", ESTIMATORS)
def test_the_kernel_closes_the_loop_the_compensators_step_closes(qube, name):
    """Replaying the kernel's own trajectory through Compensator.step (numpy) gives the voltages
    the kernel applied: the same measurement (angles plus the run's noise), the compensator at
    every 5th sample, started at rest at the first measured angles (the firmware's start: the
    true x0 is not the controller's to know), saturation heard through Ec, and 5 ms between
    making and applying."""
    designs, spec = qube
    spec = spec.replace(estimator=name, noise_std=1e-3, seed=4)
    run = simulate(designs, spec)
    assert run.status == "ok" and run.balanced
    comp = compensator(designs, "lqr", spec.estimator_spec, discrete=True, counts=2048, noise_std=1e-3)
    n = run.t.size
    noise = np.random.default_rng(spec.seed).normal(0.0, spec.noise_std, size=(n, 2))
    every, delay = 5, 5
    made = np.zeros(n)
    xc = None
    for k in range(0, n, every):
        y = np.array([run.x[k, 0] + noise[k, 0], wrap(run.x[k, 1] + noise[k, 1])])
        if xc is None:
            xc = comp.initial_state(y)
        u = comp.output(xc, y)
        v = min(max(u, -designs.params.Vmax), designs.params.Vmax)
        xc, _ = comp.step(xc, y, applied=v)
        made[k : k + every] = v
    applied = np.r_[np.zeros(delay), made[:-delay]]
    np.testing.assert_allclose(run.u, applied, rtol=0, atol=1e-9)
    assert np.ptp(run.u) > 0.1  # the law did act


@pytest.mark.parametrize("name", ESTIMATORS)
def test_each_estimator_balances_the_quantised_noisy_rig_from_5_degrees(qube, name):
    designs, spec = qube
    run = simulate(designs, spec.replace(estimator=name, quantize=True, noise_std=5e-4, duration=6.0))
    assert run.status == "ok" and run.balanced
    tail = run.t >= 3.0
    assert np.max(np.abs(np.degrees(run.x[tail, 1]))) < 1.0


def test_the_estimators_differ_from_the_exact_state_and_from_each_other(qube):
    designs, spec = qube
    spec = spec.replace(quantize=True)
    u = {name: simulate(designs, spec.replace(estimator=name)).u for name in ("true", *ESTIMATORS)}
    for a in u:
        for b in u:
            if a < b:
                assert not np.allclose(u[a], u[b]), (a, b)


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("ts", [0.001, 0.005])
def test_swing_up_and_catch_with_each_estimator(name, ts):
    """rotpen-srv02, quantised: each estimator's loop pumps the pendulum up, catches and balances
    (measured: first catch 2.1-3.8 s; the observer and the Kalman filter swing up on the filtered
    derivative and start from it at the catch, simulate.SWING_ON_FILTER)."""
    info = preset_info("rotpen-srv02")
    delay = 1 if ts > 0.001 else 0
    designs = design_all(info.params, default_design(info.params).replace(ts_fb=ts, delay_samples=delay))
    spec = SimSpec(
        controller="lqr",
        swingup=True,
        x0=(0.0, math.pi, 0.0, 0.0),
        duration=10.0,
        quantize=True,
        counts=info.encoder_counts,
        discrete=bool(delay),
        delay=ts * delay,
        estimator=name,
    )
    run = simulate(designs, spec)
    assert run.catch_times and run.catch_times[0] < 6.0
    assert run.balanced and abs(math.degrees(wrap(run.x[-1, 1]))) < 2.0
    # the swing-up really ran on the estimates: not the exact-state run
    exact = simulate(designs, spec.replace(estimator="true"))
    assert exact.catch_times[0] != run.catch_times[0]


def test_the_record_carries_the_compensator(qube):
    designs, spec = qube
    rec = kernel_constants(designs.params, spec.replace(estimator="kalman"), designs)[0]
    est = spec.replace(estimator="kalman").estimator_spec
    comp = compensator(designs, "lqr", est, discrete=True, counts=2048)
    assert rec["comp"] == Comp.ALWAYS and rec["comp_every"] == 5 and rec["comp_n"] == comp.n_states == 5
    fw = compensator_fields(comp)  # the kernel's update is the firmware's: its output unfolded
    np.testing.assert_array_equal(rec["comp_A"][:5, :5], fw["Ac"])
    np.testing.assert_array_equal(rec["comp_B"][:5], fw["Bc"])
    np.testing.assert_array_equal(rec["comp_E"][:5], comp.Ec)
    assert not np.array_equal(fw["Ac"], comp.Ac)  # the delay state hears the voltage
    np.testing.assert_array_equal(rec["comp_C"][:5], comp.Cc[0])
    assert not rec["comp_A"][5:].any() and bool(rec["swing_on_filter"])
    assert kernel_constants(designs.params, spec.replace(estimator="true"), designs)[0]["comp"] == Comp.NONE
    pid = spec.replace(controller="pid", delay=0.0)
    assert kernel_constants(designs.params, pid, designs)[0]["comp"] == Comp.BALANCE


def test_the_estimator_round_trips_through_json_and_keys_the_run_cache(qube):
    designs, spec = qube
    spec = spec.replace(estimator="observer", observer_speed=3.0, process_noise=0.02, filter_hz=20.0)
    again = SimSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec and again.estimator == "observer" and again.observer_speed == 3.0
    keys = {RunCache.key(designs, spec.replace(estimator=e)) for e in ("true", *ESTIMATORS)}
    assert len(keys) == 4
    assert RunCache.key(designs, spec) != RunCache.key(designs, spec.replace(observer_speed=2.5))


def test_none_keeps_the_old_sensor_and_the_presets_name_theirs():
    assert SimSpec().estimator_name == "true" and SimSpec(quantize=True).estimator_name == "derivative"
    assert preset_info("paper").estimator == "true" and preset_info("paper-pid").estimator == "true"
    assert preset_info("qube-servo-2").estimator == "kalman"
    assert preset_info("rotpen-srv02").estimator == "kalman"


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"estimator": "luenberger"}, "unknown estimator"),
        ({"estimator": "kalman", "process_noise": -1.0}, "process_noise"),
        ({"estimator": "observer", "observer_speed": 0.0}, "observer_speed"),
        ({"filter_hz": float("nan")}, "filter_hz"),
    ],
)
def test_bad_estimator_inputs_raise_one_line(changes, match):
    with pytest.raises(SimError, match=match) as info:
        SimSpec(**changes)
    assert "\n" not in str(info.value)


def test_an_estimator_the_loop_cannot_serve_is_a_sim_error(qube):
    designs, spec = qube
    with pytest.raises(SimError, match="Nyquist"):  # 150 Hz at 5 ms: above 100 Hz
        simulate(designs, spec.replace(estimator="derivative", filter_hz=150.0))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rip_dash", *args], capture_output=True, text=True, timeout=120, cwd=REPO
    )


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "--estimator", "luenberger"],
        ["simulate", "--estimator", "kalman", "--process-noise", "-1"],
        ["simulate", "--estimator", "derivative", "--filter-hz", "600", "--duration", "0.1"],
    ],
)
def test_bad_estimator_at_the_cli_exits_2_with_one_line(args):
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("rip-dash: error:")


def test_simulate_takes_the_presets_estimator_and_the_option():
    base = ["simulate", "--preset", "qube-servo-2", "--duration", "0.5", "--json"]
    assert json.loads(_cli(*base).stdout)["sim"]["estimator"] == "kalman"
    out = json.loads(_cli(*base, "--estimator", "observer", "--observer-speed", "3").stdout)
    assert out["sim"]["estimator"] == "observer" and out["sim"]["observer_speed"] == 3.0


def test_a_sweep_runs_the_estimator_its_spec_names(qube):
    """A Monte Carlo run's outcome is the single run of the same record, Kalman filter included,
    and it is not the exact-state sweep's."""
    designs, spec = qube
    spec = spec.replace(estimator="kalman", quantize=True, duration=2.0)
    vary = tuple(p for p in variable_parameters(designs.params) if p != "eta")
    res = robustness_run(designs, spec, ("lqr",), samples=6, tolerance=20.0, vary=vary)
    mc: MonteCarlo = res.mc
    for i in (0, 5):
        single = simulate_run(mc.run(i))
        np.testing.assert_array_equal(res.outcomes.final_state[i], single.x[-1])
    exact = robustness_run(
        designs, spec.replace(estimator="true"), ("lqr",), samples=6, tolerance=20.0, vary=vary
    )
    assert not np.array_equal(exact.outcomes.final_state, res.outcomes.final_state)


def test_the_sweep_commands_take_the_estimator():
    base = ["robustness", "--preset", "qube-servo-2", "--controllers", "lqr", "--samples", "30"]
    base += ["--vary", "Rm,Jeq", "--tolerance", "40", "--json"]
    settle = {}
    for name in ("true", "observer"):
        proc = _cli(*base, "--estimator", name)
        assert proc.returncode == 0, proc.stderr
        settle[name] = json.loads(proc.stdout)["lqr"]["settling_time"]["median"]
    assert settle["true"] != settle["observer"]  # measured: 1.27 s against 1.59 s
