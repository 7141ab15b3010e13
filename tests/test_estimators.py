"""Estimators of the state from the measured angles (issue 16): the Kalman filter against
python-control's ``dlqe``, the observer's poles, the filtered derivative against the kernel's,
the errors, and ``rip-dash design --estimator``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rip_dash.cli import main
from rip_dash.design import (
    ESTIMATORS,
    Designs,
    EstimatorError,
    EstimatorSpec,
    c2d_zoh,
    design_all,
    estimator,
)
from rip_dash.design.compensator import closed_loop_poles_s
from rip_dash.design.estimators import C_ANGLES, measurement_variance, observer_poles, place_observer
from rip_dash.plant.params import load_preset
from rip_dash.sim.kernel import measure
from rip_dash.sim.kernel_record import VELOCITY_FILTER_WC


@pytest.fixture(scope="module", params=["paper", "qube-servo-2"])
def rig(request: pytest.FixtureRequest) -> Designs:
    return design_all(load_preset(request.param))


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two pole sets, paired optimally."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# --- kalman ----------------------------------------------------------------------------


@pytest.mark.parametrize("ts", [0.001, 0.005, 0.01])
@pytest.mark.parametrize(("counts", "noise", "q"), [(2048, 0.0, 0.01), (4096, 1e-3, 1.0), (None, 5e-4, 0.1)])
def test_kalman_gain_and_covariance_equal_python_controls_dlqe(rig, ts, counts, noise, q):
    est = estimator(
        EstimatorSpec("kalman", process_noise=q),
        rig.A,
        rig.B,
        ts,
        rig.lqr.poles,
        counts=counts,
        noise_std=noise,
    )
    r = (0.0 if counts is None else (2 * math.pi / counts) ** 2 / 12) + noise**2
    np.testing.assert_allclose(est.R, r * np.eye(2), rtol=1e-15)
    assert est.Q == q
    Phi, Gamma = c2d_zoh(rig.A, rig.B, ts)
    L, P, E = ct.dlqe(Phi, Gamma, C_ANGLES, q, r * np.eye(2))
    # two DARE solvers (QZ here, scipy's balanced one there): measured at most 8.5e-11 relative
    # at 1 ms; the filter Riccati equation's condition grows like 1/ts, so 1e-8 leaves 100x
    assert _rel(est.L, L) < 1e-8
    assert _rel(est.P, P) < 1e-8
    np.testing.assert_allclose(est.poles, np.sort_complex(E), atol=1e-9)
    # the current form's gain: L = Phi M, and x_hat = x_pred + M (y - C x_pred)
    np.testing.assert_allclose(Phi @ est.M, est.L, rtol=1e-12, atol=1e-15)


def test_kalman_refuses_negative_or_missing_noise(designs):
    with pytest.raises(EstimatorError, match="measurement noise must be >= 0"):
        estimator(EstimatorSpec("kalman"), designs.A, designs.B, 0.001, designs.lqr.poles, noise_std=-1e-3)
    with pytest.raises(EstimatorError, match="process_noise must be in"):
        EstimatorSpec("kalman", process_noise=-0.1)
    with pytest.raises(EstimatorError, match="needs measurement noise"):
        estimator(EstimatorSpec("kalman"), designs.A, designs.B, 0.001, designs.lqr.poles)  # R = 0
    assert measurement_variance(None, 0.0) == 0.0


# --- observer --------------------------------------------------------------------------


@pytest.mark.parametrize("ts", [0.001, 0.005, 0.01])
@pytest.mark.parametrize("speed", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("design", ["fsf", "lqr"])
def test_observer_poles_are_the_closed_loops_speed_times_faster(rig, ts, speed, design):
    poles_s = getattr(rig, design).poles
    est = estimator(EstimatorSpec("observer", observer_speed=speed), rig.A, rig.B, ts, poles_s)
    # z_obs = z_cl ** speed with z_cl = exp(s ts)
    want = np.sort_complex(np.exp(poles_s * ts) ** speed)
    np.testing.assert_allclose(est.poles, want, rtol=1e-12)
    Phi, _ = c2d_zoh(rig.A, rig.B, ts)
    got = np.sort_complex(np.linalg.eigvals(Phi - est.L @ C_ANGLES))
    # the placed poles are simple and at least 1e-3 apart here, so the eigenvalues of
    # Phi - L C are as accurate as the gain (measured at most 3.2e-13); 1e-9 leaves 3000x
    np.testing.assert_allclose(got, est.poles, atol=1e-9)
    assert np.all(np.isreal(est.L))


@pytest.mark.parametrize(
    "poles_s",
    [(-5, -5, -5, -5), (-3 + 4j, -3 - 4j, -3 + 4j, -3 - 4j), (-20, -20, -2 + 1j, -2 - 1j), (-5, -6, -7, -8)],
)
def test_observer_places_repeated_and_real_poles(designs, poles_s):
    ts = 0.001
    Phi, _ = c2d_zoh(designs.A, designs.B, ts)
    want = np.exp(2.0 * np.array(poles_s) * ts)
    L = place_observer(Phi, C_ANGLES, want)
    got = np.linalg.eigvals(Phi - L @ C_ANGLES)
    # a double eigenvalue moves by sqrt(eps |Phi|) ~ 1e-8 under rounding; 1e-6 leaves 100x
    assert _match(got, want) < 1e-6
    assert np.all(np.isreal(L))


def test_the_observer_estimate_converges_to_the_linear_plants_state(designs):
    """The current form: after the error poles have decayed, x_hat[k] is x[k] (it uses y[k])."""
    ts = 0.001
    est = estimator(
        EstimatorSpec("observer", observer_speed=8.0), designs.A, designs.B, ts, designs.lqr.poles
    )
    Phi, Gamma = c2d_zoh(designs.A, designs.B, ts)
    x = np.array([0.1, 0.05, -0.3, 0.2])
    e = est.initial_state(np.zeros(2))  # a wrong start: zero
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(1500):
        u = rng.normal(0.0, 1.0)
        y = C_ANGLES @ x
        x_hat = est.Ce @ e + est.Dy @ y
        errors.append(np.max(np.abs(x_hat - x)) / np.max(np.abs(x)))
        e = est.Ae @ e + est.By @ y + est.Bu[:, 0] * u
        x = Phi @ x + Gamma[:, 0] * u
    assert errors[0] > 0.5  # it started wrong
    # the slowest error pole is exp(-8 * 2.15 * 1 ms) = 0.983, and 0.983^1500 = 7e-12, while the
    # open-loop plant grows: the error relative to the state must have gone
    assert max(errors[-100:]) < 1e-9


def test_observer_refuses_an_unobservable_plant():
    # a plant whose rates never reach its angles: y = [theta, alpha] sees two of four states
    A = np.zeros((4, 4))
    B = np.array([[0.0], [0.0], [1.0], [1.0]])
    for name in ("observer", "kalman"):
        with pytest.raises(EstimatorError, match="not observable from the angles"):
            estimator(EstimatorSpec(name), A, B, 0.001, [-1.0, -2.0, -3.0, -4.0], counts=4096)


def test_a_sample_period_above_the_nyquist_limit_is_refused(designs):
    wmax = float(np.max(np.abs(designs.fsf.poles)))
    for name in ESTIMATORS:
        with pytest.raises(EstimatorError, match="above the Nyquist limit"):
            estimator(EstimatorSpec(name), designs.A, designs.B, 1.01 * math.pi / wmax, designs.fsf.poles)
        slow = EstimatorSpec(name, filter_hz=1.0, observer_speed=1.0)
        est = estimator(slow, designs.A, designs.B, 0.9 * math.pi / wmax, designs.fsf.poles, counts=4096)
        assert est.name == name  # just below the limit: designed
    with pytest.raises(EstimatorError, match="Nyquist frequency"):
        observer_poles(designs.fsf.poles, 40.0, 0.9 * math.pi / wmax)


def test_unknown_estimator_and_bad_inputs_are_one_line_errors():
    for kwargs in (
        {"name": "luenberger"},
        {"filter_hz": 0.0},
        {"observer_speed": -2.0},
        {"process_noise": math.nan},
        {"filter_hz": "fast"},
    ):
        with pytest.raises(EstimatorError) as info:
            EstimatorSpec(**kwargs)
        assert "\n" not in str(info.value)


# --- derivative ------------------------------------------------------------------------


@pytest.mark.parametrize(("dt", "counts"), [(0.001, 4096), (0.002, 2048)])
def test_the_derivative_estimator_is_the_kernels_filtered_derivative(designs, dt, counts):
    """Fed the kernel's quantised angles, it gives the kernel's rates, sample for sample."""
    est = estimator(EstimatorSpec("derivative", filter_hz=10.0), designs.A, designs.B, dt, designs.lqr.poles)
    q = 2 * math.pi / counts
    beta = math.exp(-VELOCITY_FILTER_WC * dt)
    rng = np.random.default_rng(3)
    X = np.cumsum(rng.normal(0.0, 0.003, (800, 4)), axis=0)
    thp, alp, vth, val = X[0, 0], X[0, 1], X[0, 2], X[0, 3]
    kern, Y = [], []
    for k, (th, al, thd, ald) in enumerate(X):
        thm, alm, vth, val, thp, alp = measure(
            k, th, al, thd, ald, 0.0, 0.0, False, q, beta, dt, thp, alp, vth, val
        )
        kern.append([thm, alm, vth, val])
        Y.append([thm, alm])
    kern, Y = np.array(kern), np.array(Y)
    e = est.initial_state(Y[0], np.concatenate([Y[0], X[0, 2:]]))  # the kernel starts at the true rates
    mine = []
    for y in Y:
        mine.append(est.Ce @ e + est.Dy @ y)
        e = est.Ae @ e + est.By @ y
    # the same recursion; (1 - beta) / dt is folded into one constant here: measured 2.2e-15 rad/s
    np.testing.assert_allclose(np.array(mine), kern, rtol=0, atol=1e-12)
    assert est.L is None and est.P is None
    np.testing.assert_allclose(est.poles, np.sort_complex([0, 0, beta, beta]), rtol=1e-15)


# --- command line ----------------------------------------------------------------------


def _design(capsys, *args):
    rc = main(["design", *args])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("name", ESTIMATORS)
def test_design_json_has_the_estimator_section(capsys, name):
    rc, out, err = _design(capsys, "--preset", "qube-servo-2", "--estimator", name, "--json")
    assert rc == 0, err
    data = json.loads(out)
    sec = data["estimator"]
    assert sec["name"] == name and sec["counts"] == 2048 and sec["noise_std"] == 0.0
    d = design_all(load_preset("qube-servo-2"))
    for ctl in ("fsf", "lqr"):
        ref = estimator(EstimatorSpec(name), d.A, d.B, d.spec.ts_fb, closed_loop_poles_s(d, ctl), counts=2048)
        got = sec[ctl]
        poles = np.array(got["poles_z"], dtype=float).reshape(-1, 2)
        np.testing.assert_allclose(poles[:, 0] + 1j * poles[:, 1], ref.poles, rtol=1e-12)
        if name in ("observer", "kalman"):
            np.testing.assert_allclose(got["L"], ref.L, rtol=1e-12)
        else:
            assert got["L"] is None
        if name == "kalman":
            np.testing.assert_allclose(got["R"], (2 * math.pi / 2048) ** 2 / 12 * np.eye(2), rtol=1e-12)
            assert got["Q"] == EstimatorSpec().process_noise
            np.testing.assert_allclose(got["P"], ref.P, rtol=1e-12)


def test_design_estimator_options_reach_the_design(capsys):
    rc, out, _ = _design(capsys, "--estimator", "observer", "--observer-speed", "2.5", "--json")
    assert rc == 0
    sec = json.loads(out)["estimator"]
    assert sec["lqr"]["observer_speed"] == 2.5
    d = design_all(load_preset("paper"))
    want = np.sort_complex(np.exp(2.5 * d.lqr.poles * d.spec.ts_fb))  # the LQR's closed-loop poles
    poles = np.array(sec["lqr"]["poles_z"])
    np.testing.assert_allclose(poles[:, 0] + 1j * poles[:, 1], want, rtol=1e-12)
    rc, out, _ = _design(capsys, "--estimator", "derivative", "--filter-hz", "5")
    assert rc == 0 and "estimator 'derivative'" in out
    beta = math.exp(-2 * math.pi * 5 * 0.001)
    assert f"{beta:.4f}" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--estimator", "bogus"], "unknown estimator 'bogus'"),
        (["--estimator", "kalman", "--process-noise", "-1"], "process_noise must be in"),
        (["--filter-hz", "5"], "--filter-hz needs --estimator"),
        (["--estimator", "observer", "--observer-speed", "0"], "observer_speed must be in"),
        (["--estimator", "observer", "--ts-fb", "0.2"], "above the Nyquist limit"),
        (["--estimator", "derivative", "--filter-hz", "600"], "Nyquist frequency"),
    ],
)
def test_design_estimator_bad_input_is_one_line_and_exit_2(capsys, args, message):
    rc, out, err = _design(capsys, *args, "--json")
    assert rc == 2 and out == ""
    assert err.startswith("rip-dash: error: ") and message in err
    assert err.count("\n") == 1


def test_design_with_an_estimator_stays_light():
    """No python-control, scipy.signal or numba on ``design --estimator kalman --json``."""
    banned = ("control", "scipy.signal", "numba", "matplotlib")
    code = (
        "import contextlib, io, sys; from rip_dash.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    status = main(['design', '--estimator', 'kalman', '--json'])\n"
        f"print(status, [m for m in {banned!r} if m in sys.modules])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "0 []\n"
