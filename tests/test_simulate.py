"""The nonlinear closed-loop simulator: accuracy, swing-up and catch, PID, options, failure modes."""

from __future__ import annotations

import math

import kernel_reference
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from rip_dash.controllers import REGISTRY
from rip_dash.design import DesignError, DesignSpec, design_all
from rip_dash.errors import RipDashError
from rip_dash.plant.model import MODELS, Model, energy, linearize, rhs
from rip_dash.plant.params import PlantParams
from rip_dash.sim.simulate import (
    KERNEL_RECORD,
    MAX_SAMPLES,
    MODE_BALANCE,
    MODE_NAMES,
    MODE_OFF,
    MODE_SWING,
    Law,
    Mode,
    SimError,
    SimSpec,
    kernel_constants,
    run_kernel,
    simulate,
    simulate_plant,
)

HANGING_AT_REST = (0.0, math.pi, 0.0, 0.0)


def reference_window(params, model, result, k0: int, n: int) -> np.ndarray:
    """Integrate samples k0..k0+n with DOP853 at rtol 1e-12, holding the run's own voltages."""
    f = rhs(params, model)
    x = result.x[k0].copy()
    dt = result.spec.dt
    for k in range(k0, k0 + n):
        V = result.u[k]
        sol = solve_ivp(lambda t, y, V=V: f(t, y, V), (0.0, dt), x, method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
    return x


@pytest.mark.parametrize("model", MODELS)
def test_rk4_agrees_with_a_high_accuracy_integration_over_0_1_s_windows(designs, paper, model):
    """Issue requirement: better than 1e-6 rad over any 0.1 s window (measured: ~1e-10)."""
    run = simulate(
        designs, SimSpec(controller="lqr", swingup=True, model=model, duration=6, x0=HANGING_AT_REST)
    )
    n = int(round(0.1 / run.spec.dt))
    # windows during the swing (fast, saturated), around the catch, and in balance
    catch_k = int(round(run.catch_times[0] / run.spec.dt))
    for k0 in (0, 700, 1500, catch_k - 50, catch_k + 20, 5000):
        x_ref = reference_window(paper, model, run, k0, n)
        err = np.abs(run.x[k0 + n, :2] - x_ref[:2])
        assert err.max() < 1e-6, (k0, err)


def assert_balance_voltage_is_the_state_feedback(run, K: np.ndarray, vmax: float, k: int) -> None:
    """From sample ``k`` on, the recorded V is sat(-K x) of the run's own (clean) states, with
    alpha wrapped to (-pi, pi] as the kernel measures it: sample by sample, to round-off (the
    kernel wraps and sums in its own order: ~1e-14 V measured)."""
    x = run.x[k:].copy()
    x[:, 1] = np.angle(np.exp(1j * x[:, 1]))
    np.testing.assert_allclose(run.u[k:], np.clip(-(x @ K), -vmax, vmax), rtol=0, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("controller", ["fsf", "lqr"])
def test_swingup_from_exact_rest_is_caught_and_held(designs, controller, model):
    run = simulate(
        designs, SimSpec(controller=controller, swingup=True, model=model, duration=15, x0=HANGING_AT_REST)
    )
    assert run.status == "ok"
    assert run.catch_times, "never caught"
    assert run.balanced
    k = int(round(run.catch_times[-1] / run.spec.dt))
    # once caught for the last time it stays in balance, driven by the stabiliser's own law
    assert np.all(run.mode[k:] == MODE_BALANCE)
    assert_balance_voltage_is_the_state_feedback(run, getattr(designs, controller).K, designs.params.Vmax, k)
    # the catch transient dies out: within 1 deg from 1 s after the catch (measured 0.49-0.76 s)
    alpha = np.angle(np.exp(1j * run.x[:, 1]))
    assert np.max(np.abs(alpha[k + int(round(1.0 / run.spec.dt)) :])) < math.radians(1)
    assert abs(alpha[-1]) < math.radians(0.1)
    assert abs(run.x[-1, 0]) < 0.05
    # it really swung: the run started in swing mode, hanging
    assert run.mode[0] == MODE_SWING


@pytest.mark.parametrize(
    "x0", [(0.0, math.pi - 0.3, 0.0, 0.0), (0.8, math.pi, 0.0, 0.0), (0.0, -math.pi + 0.1, 0.0, 2.0)]
)
def test_swingup_from_other_starts(designs, x0):
    run = simulate(designs, SimSpec(controller="lqr", swingup=True, duration=15, x0=x0))
    assert run.balanced and abs(run.x[-1, 0]) < 0.05


@pytest.mark.parametrize("model", MODELS)
def test_paper_pid_balances_the_section_c_plant(designs_pid, model):
    """docs/model.md §6: balances the nonlinear model from 10 deg."""
    for alpha0 in (5.0, 10.0):
        run = simulate(
            designs_pid,
            SimSpec(controller="pid", model=model, duration=10, x0=(0, math.radians(alpha0), 0, 0)),
        )
        assert run.status == "ok" and run.balanced
        assert np.all(run.mode == MODE_BALANCE)
        assert abs(math.degrees(run.x[-1, 1])) < 0.05
        # the held voltage changes only at the PID's own 10 ms samples
        changes = np.nonzero(np.diff(run.u))[0] + 1
        assert changes.size > 100 and np.all(changes % 10 == 0)


def linear_pid_loop(designs, alpha0: float, n: int) -> np.ndarray:
    """The sampled closed loop of the linearised plant and the paper's C1, C2, derived apart from the kernel.

    Plant: the paper's A, B (rip_dash.plant.model.linearize) discretised exactly (ZOH, matrix
    exponential) at the PID's Ts. Controller: C1(z) = Ki (z - za)(z - zb) / (z (z - 1)) on
    alpha and C2(z) = Ko (z - zc) / z on theta as difference equations, V = -(C1 alpha +
    C2 theta), saturated at Vmax (docs/model.md §6). Returns the states at the n + 1 PID samples.
    """
    A, B = linearize(designs.params)
    pid = designs.pid
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * pid.ts)
    Ad, Bd = E[:4, :4], E[:4, 4]
    x = np.array([0.0, alpha0, 0.0, 0.0])
    u1 = alpha_1 = alpha_2 = theta_1 = 0.0
    out = [x]
    for _ in range(n):
        theta, alpha = x[0], x[1]
        u1 = u1 + pid.Ki * (alpha - (pid.za + pid.zb) * alpha_1 + pid.za * pid.zb * alpha_2)
        u2 = pid.Ko * (theta - pid.zc * theta_1)
        alpha_2, alpha_1, theta_1 = alpha_1, alpha, theta
        V = float(np.clip(-(u1 + u2), -designs.params.Vmax, designs.params.Vmax))
        x = Ad @ x + Bd * V
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("model", MODELS)
def test_paper_pid_at_small_angles_is_the_linear_sampled_loop_and_theta_drifts(designs_pid, model):
    """From 0.5 deg the nonlinear run follows the linear sampled loop; theta ends off zero.

    The deviation is the models' nonlinearity, O(alpha^2) relative: measured 0.17 % (paper)
    and 0.41 % (full) of the theta excursion from 0.5 deg, and four times that from 1 deg.
    A wrong PID coefficient, sign or sample time is an O(1) difference. The loop's pole at
    z = 1 (docs/model.md §6) leaves theta at an offset of the order of alpha0 (0.81 alpha0 here).
    """
    every = int(round(designs_pid.pid.ts / 1e-3))
    dev = {}
    for deg in (0.5, 1.0):
        run = simulate(
            designs_pid, SimSpec(controller="pid", model=model, duration=10, x0=(0, math.radians(deg), 0, 0))
        )
        nonlinear = run.x[::every, :2]
        linear = linear_pid_loop(designs_pid, math.radians(deg), nonlinear.shape[0] - 1)[:, :2]
        dev[deg] = np.max(np.abs(nonlinear - linear), axis=0) / np.max(np.abs(linear), axis=0)
        assert np.all(dev[deg] < 0.03), (deg, dev[deg])
        if deg == 0.5:
            assert np.all(dev[deg] < 0.01), dev[deg]
            # theta drifts to the linear loop's offset, not back to zero
            assert abs(linear[-1, 0]) > 0.5 * math.radians(deg)
            assert nonlinear[-1, 0] == pytest.approx(linear[-1, 0], rel=0.01)
    ratio = dev[1.0][0] / dev[0.5][0]
    assert 3.5 < ratio < 4.5, ratio  # quadratic in the amplitude: nonlinearity, not a linear-order error


def test_fsf_and_lqr_balance_from_5_deg_and_regulate_theta(designs):
    for controller in ("fsf", "lqr"):
        run = simulate(designs, SimSpec(controller=controller, duration=8))
        assert run.balanced
        assert np.max(np.abs(run.x[-1])) < 1e-4


def test_voltage_saturates_at_vmax(paper):
    d = design_all(paper.replace(Vmax=2.0))
    run = simulate(d, SimSpec(controller="lqr", swingup=True, duration=5, x0=HANGING_AT_REST))
    assert np.max(np.abs(run.u)) == pytest.approx(2.0)


def test_impulse_disturbance_kicks_and_the_controller_recovers(designs):
    base = simulate(designs, SimSpec(controller="lqr", duration=6, x0=(0, 0, 0, 0)))
    assert np.max(np.abs(base.x)) == 0.0  # upright at rest is an equilibrium
    tap = simulate(
        designs, SimSpec(controller="lqr", duration=6, x0=(0, 0, 0, 0), impulse_time=1.0, impulse=2.0)
    )
    k = int(round(1.0 / tap.spec.dt))
    assert np.all(tap.x[:k] == 0.0)
    assert tap.x[k, 3] == pytest.approx(2.0)
    assert np.max(np.abs(tap.x[:, 1])) > math.radians(2)
    assert tap.balanced and np.max(np.abs(tap.x[-1])) < 1e-3


def test_encoder_quantisation_and_noise_are_seeded_and_still_balance(designs):
    clean = simulate(designs, SimSpec(controller="lqr", duration=4))
    quant = simulate(designs, SimSpec(controller="lqr", duration=4, quantize=True))
    assert quant.balanced and not np.array_equal(quant.u, clean.u)
    a = simulate(designs, SimSpec(controller="lqr", duration=4, noise_std=1e-3, seed=7))
    b = simulate(designs, SimSpec(controller="lqr", duration=4, noise_std=1e-3, seed=7))
    c = simulate(designs, SimSpec(controller="lqr", duration=4, noise_std=1e-3, seed=8))
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(a.u, c.u)
    assert a.balanced


def test_catch_window_and_angle_wrapping(designs):
    # 20 deg is inside the 25 deg keep window: balance from the start
    assert (
        simulate(designs, SimSpec(controller="lqr", duration=3, x0=(0, math.radians(20), 0, 0))).mode[0]
        == MODE_BALANCE
    )
    # 30 deg is outside: without swing-up the controller stays off and the pendulum falls
    fell = simulate(designs, SimSpec(controller="lqr", duration=3, x0=(0, math.radians(30), 0, 0)))
    assert fell.mode[0] == MODE_OFF and not fell.balanced and np.all(fell.u == 0.0)
    # alpha = 2 pi + 3 deg is upright: angles are wrapped
    wrapped = simulate(
        designs, SimSpec(controller="fsf", duration=5, x0=(0, 2 * math.pi + math.radians(3), 0, 0))
    )
    assert wrapped.balanced
    assert math.cos(wrapped.x[-1, 1]) == pytest.approx(1.0, abs=1e-8)
    # a wider enter window catches earlier
    narrow = simulate(designs, SimSpec(controller="lqr", swingup=True, duration=10, x0=HANGING_AT_REST))
    wide_d = design_all(designs.params, DesignSpec(catch_enter_deg=15.0))
    wide = simulate(wide_d, SimSpec(controller="lqr", swingup=True, duration=10, x0=HANGING_AT_REST))
    # both swing alike until the wide window catches, at the first sample within 15 deg, which
    # the narrow run passes through still swinging (measured: 14.9 deg, 49 ms before its catch)
    k_wide, k_narrow = (int(round(r.catch_times[0] / r.spec.dt)) for r in (wide, narrow))
    np.testing.assert_array_equal(wide.x[: k_wide + 1], narrow.x[: k_wide + 1])
    narrow_alpha = np.degrees(np.abs(np.angle(np.exp(1j * narrow.x[:, 1]))))
    assert k_wide == np.flatnonzero(narrow_alpha < 15.0)[0]
    assert np.all(narrow.mode[k_wide:k_narrow] == MODE_SWING) and k_wide < k_narrow
    assert k_narrow == np.flatnonzero(narrow_alpha < 5.0)[0]


def test_no_controller_is_open_loop(designs):
    run = simulate(designs, SimSpec(controller="none", duration=2, x0=(0, math.radians(1), 0, 0)))
    assert np.all(run.u == 0.0) and np.all(run.mode == MODE_OFF)
    assert abs(run.x[-1, 1]) > math.radians(30)  # upright is unstable
    assert "open loop" in run.message


def test_a_diverging_run_ends_with_a_status_not_an_exception():
    # an absurd amplifier and pole request make the arm spin up beyond any physical rate
    d = design_all(PlantParams(Vmax=1000.0), DesignSpec(omega0=400.0))
    run = simulate(d, SimSpec(controller="fsf", duration=5, x0=(0, math.radians(20), 0, 0)))
    assert run.status == "diverged"
    assert "diverged" in run.message
    assert run.t[-1] < 5.0 and np.all(np.isfinite(run.x))


def test_output_layout_and_held_voltage(designs):
    run = simulate(designs, SimSpec(controller="lqr", duration=1.0))
    assert run.t.shape == (1001,) and run.x.shape == (1001, 4) and run.u.shape == run.mode.shape == (1001,)
    np.testing.assert_allclose(np.diff(run.t), 1e-3)
    # u[k] is -K x[k] (clean measurement) held over [t_k, t_k+1)
    np.testing.assert_allclose(run.u[:50], -(run.x[:50] @ designs.lqr.K), rtol=1e-12)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"controller": "pd"}, "unknown controller"),
        ({"model": "exact"}, "unknown model"),
        ({"duration": -1.0}, "duration"),
        ({"duration": math.nan}, "duration"),
        ({"x0": (0, 0, 0)}, "x0"),
        ({"x0": (0, math.inf, 0, 0)}, "x0"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"impulse_time": 99.0}, "impulse_time"),
        ({"impulse": 1e3}, "impulse"),
        ({"x0": (0, 1e5, 0, 0)}, "x0"),
        ({"x0": (0, 0, 300.0, 0)}, "x0"),
        ({"substeps": 0}, "substeps"),
        ({"substeps": True}, "substeps"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"swingup": "yes"}, "swingup"),
    ],
)
def test_bad_simulation_inputs_raise(changes, match):
    with pytest.raises(SimError, match=match):
        SimSpec().replace(**changes)


def test_pid_sample_time_must_be_a_multiple_of_dt(paper):
    d = design_all(paper, DesignSpec(ts=0.0125))
    with pytest.raises(SimError, match="whole multiple"):
        simulate(d, SimSpec(controller="pid"))


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["designs", "designs_pid"])
@pytest.mark.parametrize("model", MODELS)
def test_lqr_catches_every_random_hanging_start(preset, model, request):
    """25 random starts near hanging: the LQR catches and holds all of them (README figure)."""
    d = request.getfixturevalue(preset)
    rng = np.random.default_rng(0)
    for _ in range(25):
        x0 = (rng.uniform(-1, 1), math.pi + rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(-1, 1))
        run = simulate(d, SimSpec(controller="lqr", swingup=True, model=model, duration=15, x0=x0))
        assert run.balanced and abs(run.x[-1, 0]) < 0.05, x0
        k = int(round(run.catch_times[-1] / run.spec.dt))  # balanced: caught, and held since
        assert np.all(run.mode[k:] == MODE_BALANCE), x0
        assert_balance_voltage_is_the_state_feedback(run, d.lqr.K, d.params.Vmax, k)


# --- the kernel's named contract ---------------------------------------------------------------


def test_the_kernel_record_is_filled_by_name(designs):
    """Each constant lands in the field of its name, from the spec and the designs that hold it."""
    su = designs.swingup
    spec = SimSpec(controller="lqr", swingup=True, model="full", impulse_time=1.5, impulse=0.7, quantize=True)
    rec = kernel_constants(designs.params, spec, designs)
    assert rec.dtype == KERNEL_RECORD and rec.shape == (1,)
    r = rec[0]
    for name in (
        "energy_gain",
        "energy_target",
        "accel_max",
        "centring",
        "centring_damping",
        "a_m",
        "b_m",
        "catch_enter",
        "catch_exit",
    ):
        assert r[name] == getattr(su, name), name
    # the swing-up constants are distinct numbers, so the check above sees any swap among them
    assert len({getattr(su, n) for n in ("energy_gain", "energy_target", "accel_max", "a_m", "b_m")}) == 5
    assert r["law"] == Law.STATE_FEEDBACK and r["model"] == Model.FULL and bool(r["swingup"])
    np.testing.assert_array_equal(r["K"], designs.lqr.K)
    np.testing.assert_array_equal(r["x0"], spec.x0)
    assert r["Vmax"] == designs.params.Vmax and r["K1"] == designs.params.K1 and r["p"] == designs.params.p
    assert r["impulse_sample"] == 1500 and r["impulse"] == 0.7 and r["encoder_step"] == 2 * math.pi / 4096
    assert r["n"] == 5000 and r["dt"] == spec.dt
    pid = kernel_constants(designs.params, spec.replace(controller="pid"), designs)[0]
    assert pid["law"] == Law.PID
    assert pid["pid_every"] == 10 and pid["pid_Ki"] == designs.pid.Ki
    assert pid["pid_za_zb"] == designs.pid.za * designs.pid.zb
    assert np.all(pid["K"] == 0.0)  # the PID does not use a state-feedback gain


def shuffled_layout() -> np.dtype:
    """KERNEL_RECORD's fields in a different order (so at different offsets)."""
    names = list(KERNEL_RECORD.names)
    order = np.random.default_rng(7).permutation(len(names))
    assert list(order) != list(range(len(names)))
    return np.dtype([(names[i], KERNEL_RECORD.fields[names[i]][0]) for i in order], align=True)


@pytest.mark.parametrize(
    "spec",
    [
        SimSpec(
            controller="lqr", swingup=True, duration=6, x0=HANGING_AT_REST, impulse_time=5.0, impulse=1.0
        ),
        SimSpec(controller="fsf", model="full", duration=2, quantize=True, noise_std=1e-3, seed=3),
    ],
    ids=["lqr-swingup-tap", "fsf-full-sensors"],
)
def test_reordering_the_record_fields_cannot_change_a_run(designs, spec):
    """The kernel reads its constants by field name: a record laid out in another order gives the
    same run, sample for sample (the same arithmetic on the same numbers: equal to the last bit)."""
    reference = simulate(designs, spec)
    layout = shuffled_layout()
    assert [KERNEL_RECORD.fields[n][1] for n in layout.names] != [layout.fields[n][1] for n in layout.names]
    run = run_kernel(kernel_constants(designs.params, spec, designs, dtype=layout), spec)
    np.testing.assert_array_equal(run.x, reference.x)
    np.testing.assert_array_equal(run.u, reference.u)
    np.testing.assert_array_equal(run.mode, reference.mode)
    assert run.catch_times == reference.catch_times and run.status == reference.status
    # the runs are not trivial: they use the swing-up, the catch and the stabiliser
    assert np.max(np.abs(reference.u)) > 1.0


def test_a_record_layout_missing_a_field_is_a_bug_not_a_user_error(designs):
    layout = np.dtype([(n, KERNEL_RECORD.fields[n][0]) for n in KERNEL_RECORD.names if n != "catch_exit"])
    with pytest.raises(TypeError, match="catch_exit") as info:
        kernel_constants(designs.params, SimSpec(), designs, dtype=layout)
    assert not isinstance(info.value, RipDashError)


def test_mode_values_are_the_enum_the_dashboard_colours_by(designs):
    """SimResult.mode holds Mode values; the dashboard's MODE_COLORS are indexed 0 off, 1 swing-up,
    2 balance, and the CSV writes MODE_NAMES[mode]."""
    assert (Mode.OFF, Mode.SWING, Mode.BALANCE) == (0, 1, 2)
    assert (MODE_OFF, MODE_SWING, MODE_BALANCE) == (Mode.OFF, Mode.SWING, Mode.BALANCE)
    assert [MODE_NAMES[m] for m in Mode] == ["off", "swing", "balance"]
    swing = simulate(designs, SimSpec(controller="lqr", swingup=True, duration=6, x0=HANGING_AT_REST))
    k = int(round(swing.catch_times[0] / swing.spec.dt))
    assert np.all(swing.mode[:k] == Mode.SWING) and np.all(swing.mode[k:] == Mode.BALANCE)
    assert swing.mode.dtype == np.int8
    off = simulate(designs, SimSpec(controller="lqr", duration=1, x0=(0, math.radians(40), 0, 0)))
    assert np.all(off.mode == Mode.OFF)
    for name in ("fsf", "lqr", "pid", "none"):
        rec = kernel_constants(designs.params, SimSpec(controller=name), designs)
        law = Law.OFF if name == "none" else REGISTRY[name].law
        assert int(rec["law"][0]) == law
    assert [
        Law(int(kernel_constants(designs.params, SimSpec(controller=n), designs)["law"][0])).name
        for n in ("fsf", "lqr", "pid")
    ] == ["STATE_FEEDBACK", "STATE_FEEDBACK", "PID"]


# --- the plant alone ---------------------------------------------------------------------------


def test_the_plant_alone_needs_no_design(designs):
    passive = PlantParams(eta=0.0)  # a motor with no efficiency: no torque, no back-emf
    with pytest.raises(DesignError, match="not controllable"):
        design_all(passive)
    spec = SimSpec(controller="none", duration=2, x0=(0, math.radians(1), 0, 0))
    run = simulate_plant(passive, spec)
    assert run.status == "ok" and np.all(run.u == 0.0) and np.all(run.mode == Mode.OFF)
    assert abs(run.x[-1, 1]) > math.radians(30)  # it falls
    assert "open loop" in run.message
    # on a controllable plant the open loop is the same run with or without designs
    ref = simulate(designs, spec)
    np.testing.assert_array_equal(simulate_plant(designs.params, spec).x, ref.x)
    with pytest.raises(SimError, match="needs designs"):
        kernel_constants(passive, spec.replace(controller="lqr"))
    with pytest.raises(SimError, match="without a controller"):
        simulate_plant(passive, spec.replace(controller="lqr"))
    with pytest.raises(SimError, match="another plant"):
        kernel_constants(passive, spec.replace(controller="lqr"), designs)


@pytest.mark.parametrize("model", MODELS)
def test_the_passive_plant_conserves_energy(model):
    """Beq = 0, eta = 0 and V = 0 leave each model conservative, E = T + d cos(alpha) (the
    rip_dash.plant.model docstring; docs/model.md §4). RK4 at 1 ms keeps E to 2e-11 J over 20 s
    (measured 1.5e-11 and 1.9e-11 J); friction Beq = 0.004 takes 0.07 J."""
    params = PlantParams(Beq=0.0, eta=0.0)
    spec = SimSpec(controller="none", model=model, duration=20, x0=(0.0, 2.5, 3.0, -2.0))
    run = simulate_plant(params, spec)
    assert run.status == "ok" and run.t[-1] == pytest.approx(20.0)
    E = energy(params, run.x, model)
    assert np.ptp(E) < 1e-9
    lossy = simulate_plant(params.replace(Beq=0.004), spec)
    assert np.ptp(energy(params, lossy.x, model)) > 1e-2


# --- the duration limit ---------------------------------------------------------------------------


def test_duration_is_limited_by_samples_not_seconds():
    """At most MAX_SAMPLES = 10^7 samples (duration / dt); checked when the spec is built."""
    assert MAX_SAMPLES == 10**7
    assert SimSpec(duration=1e4, dt=1e-3).duration == 1e4  # exactly 10^7 samples
    assert SimSpec(duration=1e6, dt=0.1).duration == 1e6  # a long run at a coarse step
    for duration, dt in ((1e4 + 1e-3, 1e-3), (2e4, 1e-3), (101.0, 1e-5), (1e308, 1e-5)):
        with pytest.raises(SimError, match=r"over the limit of 1e\+07 samples") as info:
            SimSpec(duration=duration, dt=dt)
        assert "\n" not in str(info.value)
    # past the old 120 s ceiling, a run now simply runs
    run = simulate_plant(PlantParams(), SimSpec(controller="none", duration=150, dt=0.1, x0=(0, 3.0, 0, 0)))
    assert run.t.size == 1501 and run.t[-1] == pytest.approx(150.0)


def test_simulation_inputs_from_a_mapping_are_checked():
    assert SimSpec.from_dict(SimSpec(duration=2.0).to_dict()) == SimSpec(duration=2.0)
    for data in ([("duration", 2.0)], {1: 2.0}, None):
        with pytest.raises(SimError, match="mapping of name to value"):
            SimSpec.from_dict(data)
    with pytest.raises(SimError, match="unknown simulation input 'durration'"):
        SimSpec.from_dict({"durration": 2.0})


# --- the loop as a rig runs it: delay and encoder counts (issue 8) -------------------------------


@pytest.mark.parametrize("delay_samples", [1, 5, 20])
def test_a_delay_applies_the_law_of_the_state_measured_that_much_earlier(designs, delay_samples):
    """u[k] = sat(-K x[k - D]) for k >= D and 0 V before, rebuilt from the delayed run's own states.

    From alpha0 = 15 deg, alpha_dot0 = 1 rad/s the law asks for more than 10 V at first, so
    saturation is covered too.
    """
    K, vmax = designs.lqr.K, designs.params.Vmax
    spec = SimSpec(x0=(0.1, math.radians(15), 0.0, 1.0), duration=2.0, delay=delay_samples * 0.001)
    run = simulate(designs, spec)
    assert run.status == "ok" and np.all(run.mode == MODE_BALANCE)
    D = delay_samples
    assert np.all(run.u[:D] == 0.0)
    law = np.clip(-(run.x[:-D] @ K), -vmax, vmax)  # alpha stays within +-pi: wrapping changes nothing
    # the kernel sums the four products in its own order: a few ulps of the largest term
    tol = 1e-14 * np.max(np.abs(run.x[:-D] * K), axis=1) + 1e-15
    assert np.all(np.abs(run.u[D:] - law) <= tol)
    assert np.any(np.abs(law) == vmax) and np.any(np.abs(law) < vmax)  # both regimes were exercised
    # and it is not the undelayed run's sequence
    assert not np.allclose(run.u, simulate(designs, spec.replace(delay=0.0)).u)


def test_a_long_delay_destabilises_the_lqr(designs):
    """Sanity of the physics: 60 ms between measuring and applying is too much for the 1 kHz LQR."""
    assert simulate(designs, SimSpec(duration=3.0)).balanced
    assert not simulate(designs, SimSpec(duration=3.0, delay=0.06)).balanced


def _angle_readout(designs, spec: SimSpec, gain: tuple[float, float, float, float]) -> np.ndarray:
    """Run a balance-mode controller u = -gain x through the kernel record (its public seam)."""
    record = kernel_constants(designs.params, spec, designs)
    record["K"][0] = gain
    return run_kernel(record, spec).u


@pytest.mark.parametrize("counts", [4096, 2048, 360, 64])
def test_quantisation_puts_measured_angles_on_multiples_of_2pi_over_counts(designs, counts):
    """With u = -theta_measured (and then -alpha_measured) every voltage is a whole number of counts.

    The exact-state law (``'true'``) reads the measured angles; its gain is the record's ``K``."""
    x0 = (0.3, math.radians(10), 1.0, -0.5)
    spec = SimSpec(
        x0=x0, duration=0.5, quantize=True, counts=counts, noise_std=1e-3, seed=1, estimator="true"
    )
    step = 2 * math.pi / counts
    for gain in ((-1.0, 0.0, 0.0, 0.0), (0.0, -1.0, 0.0, 0.0)):
        u = _angle_readout(designs, spec, gain)
        n = u / step
        assert np.all(np.abs(n - np.round(n)) < 1e-9), counts
        assert np.unique(np.round(n)).size >= 2  # the angle moved across counts
    # unquantised, the same readout is not on the grid
    u = _angle_readout(designs, spec.replace(quantize=False), (-1.0, 0.0, 0.0, 0.0))
    assert np.max(np.abs(u / step - np.round(u / step))) > 0.1


def test_the_default_encoder_is_4096_counts(designs):
    record = kernel_constants(designs.params, SimSpec(quantize=True), designs)
    assert SimSpec().counts == 4096 and record["encoder_step"][0] == 2 * math.pi / 4096
    assert kernel_constants(designs.params, SimSpec(quantize=True, counts=2048), designs)["encoder_step"][
        0
    ] == (2 * math.pi / 2048)
    r = kernel_constants(designs.params, SimSpec(delay=0.003), designs)[0]
    assert r["delay_steps"] == 3 and r["fb_every"] == 1 and r["n_past"] == 0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"delay": -0.001}, "delay must be a number of seconds in"),
        ({"delay": 2.0}, "delay must be a number of seconds in"),
        ({"delay": math.nan}, "delay"),
        ({"delay": "0.01"}, "delay"),
        ({"delay": 0.0015}, "whole number of samples of dt"),
        ({"counts": 1}, "counts"),
        ({"counts": 2.5}, "counts"),
        ({"counts": True}, "counts"),
        ({"counts": 2**40}, "counts"),
        ({"discrete": 1}, "discrete"),
    ],
)
def test_bad_delay_and_counts_raise_one_line(changes, match):
    with pytest.raises(SimError, match=match) as info:
        SimSpec().replace(**changes)
    assert "\n" not in str(info.value)


#: The state's tolerance of a stored scenario against this kernel [rad, rad/s], 1e-12 unless
#: listed. ``lqr_quantised_noisy`` now runs its filtered derivative as the compensator's
#: matrix-vector products (issue 16), which round differently from the old filter's
#: ``beta v + (1 - beta) (y - y_prev) / dt``: its voltages agree to 2e-14 V at every sample
#: and no count differs, but a perturbation smaller than a count never reaches the quantised
#: law, so it grows at the upright pendulum's unstable pole (twice every 0.1 s) to 3e-9 at
#: 2 s (measured against the old kernel, benchmarks/_kernel_before.py).
REFERENCE_STATE_TOL = {"lqr_quantised_noisy": 1e-8}


@pytest.mark.parametrize("name", list(kernel_reference.SCENARIOS))
def test_runs_match_the_stored_reference_trajectories(name):
    """Each scenario's run equals the stored one (tests/kernel_reference.py) to 1e-12: the
    kernel's parts, its sensors, laws, catch logic and integrators, compute what they did."""
    ref = np.load(kernel_reference.PATH)
    r = kernel_reference.run(name)
    assert r.t.size == int(ref[f"{name}.n"])
    k = kernel_reference.kept(r.t.size)
    tol = REFERENCE_STATE_TOL.get(name, 1e-12)
    np.testing.assert_allclose(r.x[k], ref[f"{name}.x"], rtol=0, atol=tol)
    np.testing.assert_allclose(r.u[k], ref[f"{name}.u"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r.mode[k], ref[f"{name}.mode"])
    np.testing.assert_allclose(r.catch_times, ref[f"{name}.catches"], rtol=0, atol=1e-12)
