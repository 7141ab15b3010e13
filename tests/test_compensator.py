"""One discrete controller form (issue 16): the separation principle, the PID and the filtered
derivative against the kernel, saturation, the wrap of alpha, and what is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rip_dash.design import (
    Compensator,
    CompensatorError,
    DesignSpec,
    EstimatorSpec,
    c2d_delay,
    c2d_zoh,
    design_all,
)
from rip_dash.design.compensator import compensator
from rip_dash.plant.params import load_preset
from rip_dash.sim.angles import wrap_array
from rip_dash.sim.kernel import pid_law
from rip_dash.sim.simulate import SimSpec, simulate


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two pole sets, paired optimally."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


def _closed_loop(c: Compensator, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The discrete plant (with its own delay line of ``c.delay`` samples) closed by ``c``."""
    Ad, Bd = c2d_delay(A, B, c.ts, c.delay)
    Ca = np.zeros((2, Ad.shape[0]))
    Ca[:, :2] = np.eye(2)
    return np.block([[Ad + Bd @ c.Dc @ Ca, Bd @ c.Cc], [c.Bc @ Ca, c.Ac]])


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize("discrete", [False, True])
@pytest.mark.parametrize("controller", ["fsf", "lqr"])
@pytest.mark.parametrize("name", ["observer", "kalman"])
def test_separation_principle(name, controller, discrete, delay):
    """Closed-loop eigenvalues = the controller's poles, the estimator's, and the delay lines' zeros.

    The continuous gain, held, is given the same delay as the discrete one: the compensator
    carries the voltages on their way so that its estimator hears the one applied now.
    """
    d = design_all(load_preset("qube-servo-2"), DesignSpec(ts_fb=0.005, delay_samples=delay))
    c = compensator(d, controller, EstimatorSpec(name), discrete=discrete, delay=delay, counts=2048)
    assert c.ts == 0.005 and c.estimator == name and c.delay == delay and c.K.size == 4 + delay
    if discrete:
        ctrl = getattr(d.discrete, controller).poles
    else:
        assert np.all(c.K[4:] == 0.0)
        Ad, Bd = c2d_delay(d.A, d.B, c.ts, delay)
        ctrl = np.linalg.eigvals(Ad - Bd @ c.K[None, :])
    # the plant's delay line and the compensator's copy of it differ by a shift register: c.delay zeros
    want = np.concatenate([ctrl, c.design.poles, np.zeros(c.delay)])
    got = np.linalg.eigvals(_closed_loop(c, d.A, d.B))
    assert got.size == want.size == 8 + 2 * c.delay
    # simple eigenvalues: measured at most 8.3e-13. With two samples of delay the delay lines
    # (and the discrete FSF's deadbeat poles) put three or four eigenvalues at z = 0 in Jordan
    # blocks, which rounding moves by (eps |A|)^(1/4) in theory, 3e-7 measured
    tol = 1e-9 if c.delay < 2 else 1e-5
    assert _match(got, want) < tol
    if discrete or delay == 0:
        assert np.max(np.abs(got)) < 1.0


def test_the_paper_preset_lqr_with_each_estimator_is_stable_on_the_linear_plant(designs):
    for name in ("derivative", "observer", "kalman"):
        c = compensator(designs, "lqr", EstimatorSpec(name), counts=4096)
        assert c.n_states == 4 and c.states[1].startswith("alpha")
        assert not c.Ac.flags.writeable  # immutable, as the frozen record
        assert (c.design.L is None) == (name == "derivative")
        assert np.max(np.abs(np.linalg.eigvals(_closed_loop(c, designs.A, designs.B)))) < 1.0


def test_true_and_missing_estimators_and_unknown_controllers_are_refused(designs):
    with pytest.raises(CompensatorError, match="simulation-only"):
        compensator(designs, "lqr", EstimatorSpec("true"))
    with pytest.raises(CompensatorError, match="needs an estimator"):
        compensator(designs, "fsf")
    with pytest.raises(CompensatorError, match="made for 0 sample"):
        compensator(designs, "lqr", EstimatorSpec("kalman"), discrete=True, delay=1, counts=4096)
    with pytest.raises(CompensatorError, match="delay must be a whole number"):
        compensator(designs, "lqr", EstimatorSpec("kalman"), delay=9, counts=4096)
    with pytest.raises(CompensatorError, match="unknown controller 'lqg'"):
        compensator(designs, "lqg", EstimatorSpec("kalman"))
    pid = compensator(designs, "pid", EstimatorSpec("true"))  # the PID needs no estimator
    assert pid.estimator is None and pid.ts == designs.pid.ts
    with pytest.raises(CompensatorError, match="estimates no state"):
        pid.estimate(pid.initial_state(), np.zeros(2))


# --- the PID: exactly the kernel's law ------------------------------------------------------


def test_the_pid_compensator_is_the_kernels_pid_law(designs):
    c = compensator(designs, "pid")
    assert c.states == ("u1[k-1]", "alpha[k-1]", "alpha[k-2]", "theta[k-1]")
    pd = designs.pid
    Y = np.cumsum(np.random.default_rng(1).normal(0.0, 0.01, (600, 2)), axis=0)
    V, u1p, a1, a2, t1, phase, kern = 0.0, 0.0, 0.0, 0.0, 0.0, 0, []
    for th, al in Y:
        gains = (pd.Ki, pd.za + pd.zb, pd.za * pd.zb, pd.Ko, pd.zc, 1)
        V, u1p, a1, a2, t1, phase = pid_law(V, al, th, u1p, a1, a2, t1, phase, *gains)
        kern.append(V)
    U = c.simulate(Y, c.initial_state())
    # the same sums grouped differently; the integrator in u1 carries their rounding: 2.7e-13 V measured
    np.testing.assert_allclose(U, kern, rtol=0, atol=1e-10)
    assert np.max(np.abs(U)) > 10.0  # a sequence that exercises the law


def test_the_pid_compensator_reproduces_a_simulated_run(designs_pid):
    """A closed-loop run: the voltage the kernel applied at each PID sample, from the angles alone."""
    spec = SimSpec(controller="pid", duration=3.0, x0=(0.0, math.radians(8.0), 0.0, 0.0))
    run = simulate(designs_pid, spec)
    assert run.status == "ok"
    c = compensator(designs_pid, "pid")
    every = int(round(c.ts / spec.dt))
    X = run.x[::every]
    Y = np.column_stack([X[:, 0], wrap_array(X[:, 1])])
    U = np.clip(c.simulate(Y, c.initial_state()), -designs_pid.params.Vmax, designs_pid.params.Vmax)
    np.testing.assert_allclose(U, run.u[::every], rtol=0, atol=1e-9)
    assert np.max(np.abs(U)) > 1.0


# --- the filtered derivative: exactly the kernel's ------------------------------------------


def _quantised(X: np.ndarray, counts: int) -> np.ndarray:
    q = 2.0 * math.pi / counts
    Y = q * np.floor(X[:, :2] / q + 0.5)
    Y[:, 1] = wrap_array(Y[:, 1])
    return Y


@pytest.mark.parametrize(
    ("controller", "discrete", "delay"), [("lqr", False, 0), ("fsf", False, 0), ("lqr", True, 1)]
)
def test_the_derivative_compensator_reproduces_a_quantised_run(paper, controller, discrete, delay):
    """The kernel's run with quantised encoders is this compensator on the quantised angles."""
    d = design_all(paper, DesignSpec(delay_samples=delay))
    spec = SimSpec(
        controller=controller,
        duration=2.0,
        quantize=True,
        counts=4096,
        discrete=discrete,
        delay=delay * 0.001,
    )
    run = simulate(d, spec)
    assert run.status == "ok"
    c = compensator(d, controller, EstimatorSpec("derivative"), discrete=discrete)
    assert c.ts == spec.dt and c.delay == delay
    Y = _quantised(run.x, spec.counts)
    x = c.initial_state(
        Y[0], np.concatenate([Y[0], run.x[0, 2:]])
    )  # the kernel's filter starts at x0's rates
    vmax = paper.Vmax
    U = np.empty(len(Y))
    for k, y in enumerate(Y):
        u = c.output(x, y)
        U[k] = min(max(u, -vmax), vmax)
        x, _ = c.step(x, y, applied=U[k])
    # U[k] is made at k and applied at k + delay; measured 1e-13 V apart (fastmath sums)
    np.testing.assert_allclose(U[: len(U) - delay], run.u[delay:], rtol=0, atol=1e-9)


def test_a_wrap_of_alpha_with_its_shift_leaves_the_rates_unchanged(designs):
    c = compensator(designs, "lqr", EstimatorSpec("derivative"))
    t = np.arange(400) * c.ts
    alpha = 3.0 + 2.0 * t  # passes pi at t = 0.07 s
    Y = np.column_stack([0.1 * np.sin(t), alpha])
    x_un, x_w = c.initial_state(Y[0]), c.initial_state(Y[0])
    prev = Y[0, 1]
    for y in Y:
        yw = np.array([y[0], float(wrap_array(np.array([y[1]]))[0])])
        x_w = x_w + round((yw[1] - prev) / (2 * math.pi)) * c.alpha_shift  # the caller's unwrap
        prev = yw[1]
        est_un, est_w = c.estimate(x_un, y), c.estimate(x_w, yw)
        np.testing.assert_allclose(est_w[2:], est_un[2:], rtol=0, atol=1e-9)
        x_un, _ = c.step(x_un, y)
        x_w, _ = c.step(x_w, yw)
    assert est_un[3] == pytest.approx(2.0, rel=1e-3)  # the filter's rate is the angle's


# --- saturation: the estimator hears what was applied ---------------------------------------


def test_the_estimate_follows_the_plant_through_saturation(designs):
    """With ``applied`` the observer is driven by the saturated voltage and keeps the state."""
    c = compensator(designs, "lqr", EstimatorSpec("observer"))
    Phi, Gamma = c2d_zoh(designs.A, designs.B, c.ts)
    vmax = 2.0  # saturates from 10 deg
    results = {}
    for told in (True, False):
        x = np.array([0.0, math.radians(10.0), 0.0, 0.0])
        xc = c.initial_state(x[:2], x)
        worst = 0.0
        for _ in range(3000):
            y = x[:2]
            u = c.output(xc, y)
            v = min(max(u, -vmax), vmax)
            worst = max(worst, float(np.max(np.abs(c.estimate(xc, y) - x))))
            xc, _ = c.step(xc, y, applied=v if told else None)
            x = Phi @ x + Gamma[:, 0] * v
        results[told] = worst
    assert results[True] < 1e-9  # started right, told the truth: the estimate is the state
    assert results[False] > 1e-2  # told the unsaturated voltage, it drifts
