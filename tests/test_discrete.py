"""Discrete designs at the rig's sample rate, and the loop that runs them (issue 8).

References: python-control's ``dlqr`` and ``acker`` (the same problems solved by another
implementation), SciPy's ``solve_discrete_are``, and the ZOH model written out by hand.
"""

from __future__ import annotations

import math
import re

import control as ct
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from rip_dash.design import (
    MAX_DELAY_SAMPLES,
    DesignError,
    DesignSpec,
    c2d_delay,
    c2d_zoh,
    dare,
    design_all,
    dfsf,
    dlqr,
)
from rip_dash.plant.model import linearize
from rip_dash.plant.params import PlantParams, load_preset
from rip_dash.sim.simulate import SimError, SimSpec, kernel_constants, simulate

Q_PAPER = np.diag([6.0, 1.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def paper() -> PlantParams:
    return load_preset("paper")


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two pole sets, paired optimally."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


def _augmented_q(delay: int) -> np.ndarray:
    Qa = np.zeros((4 + delay, 4 + delay))
    Qa[:4, :4] = Q_PAPER
    return Qa


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize("ts", [0.02, 0.01, 0.001])
def test_dlqr_equals_python_control_dlqr(paper, ts, delay):
    d = design_all(paper, DesignSpec(ts_fb=ts, delay_samples=delay)).discrete
    assert d.ts == ts and d.delay == delay and d.lqr.K.shape == (4 + delay,)
    K_ref, _, E_ref = ct.dlqr(d.Ad, d.Bd, _augmented_q(delay), 1.0)
    # the DARE's condition grows like 1/T; at T >= 1 ms the two solvers agree to 3e-11 (measured)
    np.testing.assert_allclose(d.lqr.K, np.ravel(K_ref), rtol=1e-9, atol=0)
    # closed loop: inside the unit circle, and python-control's eigenvalues. With two samples of
    # delay the optimal loop is deadbeat on the pipeline: a double pole at z = 0, a Jordan block
    # whose computed eigenvalues scatter by sqrt(eps kappa) (measured 3e-8); the others within 1e-9
    assert np.max(np.abs(d.lqr.poles)) < 1.0
    assert _match(d.lqr.poles, np.linalg.eigvals(d.Ad - d.Bd @ d.lqr.K[None, :])) < 1e-12
    ours, ref = d.lqr.poles, np.asarray(E_ref)
    assert _match(ours[np.abs(ours) > 1e-3], ref[np.abs(ref) > 1e-3]) < 1e-9
    assert np.sum(np.abs(ours) <= 1e-3) == np.sum(np.abs(ref) <= 1e-3)
    np.testing.assert_allclose(np.poly(ours).real, np.poly(ref).real, rtol=0, atol=1e-9)


def test_dare_equals_scipy_and_solves_the_riccati_equation(paper):
    A, B = (paper_ab := design_all(paper)).A, paper_ab.B
    for ts, delay in ((0.01, 0), (0.01, 1), (0.005, 3)):
        Ad, Bd = c2d_delay(A, B, ts, delay)
        Q, R = _augmented_q(delay), np.eye(1)
        P = dare(Ad, Bd, Q, R)
        P_ref = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
        np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(P_ref)))
        res = Ad.T @ P @ Ad - Ad.T @ P @ Bd @ np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad) + Q - P
        assert np.max(np.abs(res)) < 1e-9 * np.max(np.abs(P))


@pytest.mark.parametrize("preset", ["paper", "paper-pid", "qube-servo-2", "rotpen-srv02"])
@pytest.mark.parametrize("ts", [1e-4, 1e-3, 0.01, 0.05])
def test_c2d_zoh_is_python_controls_c2d(preset: str, ts: float) -> None:
    """One expm of the augmented matrix (the designs do not import python-control, 2.5 s)
    against ``control.c2d(..., 'zoh')``: 1e-10 relative, 1e-14 absolute, one or two inputs."""
    A, B = linearize(load_preset(preset))
    for Bm in (B, np.hstack([B, A[:, 2:3]])):
        Phi, Gamma = c2d_zoh(A, Bm, ts)
        ref = ct.c2d(ct.ss(A, Bm, np.eye(4), 0.0), ts, method="zoh")
        np.testing.assert_allclose(Phi, ref.A, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(Gamma, ref.B, rtol=1e-10, atol=1e-14)
        assert Gamma.shape == Bm.shape


def test_delay_augmented_model_is_the_zoh_model_with_a_shift_register(paper):
    d = design_all(paper)
    Phi, Gamma = c2d_zoh(d.A, d.B, 0.01)
    for delay in (1, 2, 3):
        Ad, Bd = c2d_delay(d.A, d.B, 0.01, delay)
        # drive both with the same inputs: the augmented model applies u[k] at sample k + delay
        rng = np.random.default_rng(delay)
        u = rng.normal(size=40)
        x, xa = np.array([0.1, -0.05, 0.2, 0.3]), np.zeros(4 + delay)
        xa[:4] = x
        for k in range(40):
            applied = u[k - delay] if k >= delay else 0.0
            x = Phi @ x + Gamma[:, 0] * applied
            xa = Ad @ xa + Bd[:, 0] * u[k]
            assert np.allclose(xa[:4], x, rtol=1e-12, atol=1e-12)
            assert np.array_equal(xa[4:], [u[j] if j >= 0 else 0.0 for j in range(k + 1 - delay, k + 1)])


def test_dlqr_of_an_unstabilisable_sampled_plant_is_a_design_error(paper):
    d = design_all(paper)
    Ad, _ = c2d_zoh(d.A, d.B, 0.01)
    with pytest.raises(DesignError, match="no stabilising solution"):
        dlqr(Ad, np.zeros((4, 1)), np.eye(4), 1.0)


def test_discrete_fsf_places_the_mapped_itae_poles_like_python_control(paper):
    base = design_all(paper)
    for ts, delay in ((0.01, 0), (0.01, 1), (0.02, 2)):
        d = design_all(paper, DesignSpec(ts_fb=ts, delay_samples=delay)).discrete
        wanted = np.concatenate([np.exp(base.fsf.requested * ts), np.zeros(delay)])
        K_ref = np.ravel(ct.acker(d.Ad, d.Bd, wanted))
        np.testing.assert_allclose(d.fsf.K, K_ref, rtol=1e-9, atol=1e-12)
        # the deadbeat poles at z = 0 form a Jordan block: a pole requested m times moves by
        # (eps kappa)^(1/m) under rounding (measured 3.3e-7 for m = 2 at 20 ms), while the
        # characteristic polynomial, a symmetric function of the roots, stays within 1e-9
        assert _match(d.fsf.poles[np.abs(d.fsf.poles) > 0.1], wanted[:4]) < 1e-9
        assert np.all(np.abs(d.fsf.poles[np.abs(d.fsf.poles) <= 0.1]) < 1e-6)
        np.testing.assert_allclose(
            np.poly(d.Ad - d.Bd @ d.fsf.K[None, :]).real, np.poly(wanted).real, atol=1e-9
        )
        assert np.max(np.abs(d.fsf.poles)) < 1.0
    # and on its own, from explicit poles
    sf = dfsf(*c2d_delay(base.A, base.B, 0.01), [-5, -6, -3 + 4j, -3 - 4j], 0.01)
    assert _match(sf.poles, np.exp(np.array([-5, -6, -3 + 4j, -3 - 4j]) * 0.01)) < 1e-10


def test_discrete_gains_approach_the_continuous_ones_as_the_sample_period_shrinks(paper):
    """O(T): measured |Kd - K| / |K| = 11.7 T (LQR) and 1.52 T (FSF) from T = 10 ms to 10 us."""
    base = design_all(paper)
    errors = {"lqr": [], "fsf": []}
    periods = (1e-2, 1e-3, 1e-4)
    for ts in periods:
        d = design_all(paper, DesignSpec(ts_fb=ts)).discrete
        for name, cont in (("lqr", base.lqr.K), ("fsf", base.fsf.K)):
            errors[name].append(np.linalg.norm(getattr(d, name).K - cont) / np.linalg.norm(cont))
    for name, bound in (("lqr", 12.0), ("fsf", 1.8)):
        err = np.array(errors[name])
        assert np.all(err <= bound * np.array(periods)), (name, err)  # within the measured constant
        assert np.all(err[1:] < err[:-1] / 8), (name, err)  # first order: each decade cuts it ~10x
    assert errors["lqr"][-1] < 2e-3 and errors["fsf"][-1] < 2e-4


def test_the_default_discrete_design_is_at_1_khz_without_delay(paper):
    d = design_all(paper)
    assert d.spec.ts_fb == 0.001 and d.spec.delay_samples == 0
    assert d.discrete.ts == 0.001 and d.discrete.delay == 0 and d.discrete.lqr.K.shape == (4,)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"ts_fb": 0.0}, "ts_fb"),
        ({"ts_fb": 2.0}, "ts_fb"),
        ({"ts_fb": math.inf}, "ts_fb"),
        ({"delay_samples": -1}, "delay_samples"),
        ({"delay_samples": MAX_DELAY_SAMPLES + 1}, "delay_samples"),
        ({"delay_samples": 1.5}, "delay_samples"),
        ({"delay_samples": True}, "delay_samples"),
    ],
)
def test_bad_discrete_design_inputs_raise(changes, match):
    with pytest.raises(DesignError, match=match):
        DesignSpec().replace(**changes)


# --- the loop that runs them -----------------------------------------------------------


def test_the_kernel_applies_the_augmented_gain_to_the_past_voltage(paper):
    """u[k] = -K[:4] x[k] - K[4] u[k-1] at each 100 Hz sample, applied one sample later, held."""
    d = design_all(paper, DesignSpec(ts_fb=0.01, delay_samples=1))
    K = d.discrete.lqr.K
    run = simulate(d, SimSpec(x0=(0.0, math.radians(5), 0.0, 0.0), duration=2.0, delay=0.01, discrete=True))
    assert run.status == "ok" and np.all(run.mode == 2)
    u, x, every = run.u, run.x, 10
    assert np.all(u[:every] == 0.0)  # nothing applied before the first command arrives
    for k in range(0, u.size - every, every):
        assert np.all(u[k : k + every] == u[k])  # held for ts_fb
        made = -(K[:4] @ x[k]) - K[4] * u[k]  # the voltage applied over this sample is u_{j-1}
        expected = min(max(made, -paper.Vmax), paper.Vmax)
        # the kernel sums the same five products in another order: a few ulps of the terms
        assert abs(u[k + every] - expected) <= 1e-13 * (np.sum(np.abs(K[:4] * x[k])) + abs(K[4] * u[k]) + 1)


def test_continuous_lqr_at_100_hz_with_a_delay_fails_where_the_augmented_dlqr_balances(paper):
    """A 100 Hz loop with one sample (10 ms) of delay, from alpha0 = 5 deg, R = 0.03.

    Measured: the continuous LQR held at 100 Hz has a linear sampled-and-delayed loop with
    spectral radius 1.227 (unstable); on the nonlinear model it falls into a limit cycle,
    the voltage bang-banging at +-10 V with alpha +-1.39 deg and theta +-1.45 deg for all
    of the last second. The delay-augmented dlqr (spectral radius 0.976) settles: in the
    last second |V| < 1e-4 V and |alpha| < 1e-4 deg. With the paper's R = 1 both balance
    and the continuous gain is merely worse by the cost the dlqr minimises
    (0.4924 against 0.4675, integral of x'Qx + R u^2 over 10 s).
    """
    x0 = (0.0, math.radians(5), 0.0, 0.0)
    d = design_all(paper, DesignSpec(ts_fb=0.01, delay_samples=1, R=0.03))
    K_cont = np.concatenate([d.lqr.K, [0.0]])  # the continuous gain, which ignores the pipeline
    assert np.max(np.abs(np.linalg.eigvals(d.discrete.Ad - d.discrete.Bd @ K_cont[None, :]))) > 1.2
    assert np.max(np.abs(d.discrete.lqr.poles)) < 0.98
    for model in ("paper", "full"):
        spec = SimSpec(model=model, x0=x0, duration=10.0, delay=0.01)
        cont = simulate(d, spec)
        disc = simulate(d, spec.replace(discrete=True))
        last = cont.t >= 9.0
        assert np.max(np.abs(cont.u[last])) == paper.Vmax  # still saturating after 9 s
        assert np.degrees(np.max(np.abs(cont.x[last, 1]))) > 1.0
        assert disc.balanced and np.max(np.abs(disc.u[last])) < 1e-4
        assert np.degrees(np.max(np.abs(disc.x[last, 1]))) < 1e-4

    d1 = design_all(paper, DesignSpec(ts_fb=0.01, delay_samples=1))

    def cost(run) -> float:
        q = np.einsum("ij,jk,ik->i", run.x, Q_PAPER, run.x)
        return float(np.sum(q + 1.0 * run.u**2) * run.spec.dt)

    spec = SimSpec(x0=x0, duration=10.0, delay=0.01)
    j_cont, j_disc = cost(simulate(d1, spec)), cost(simulate(d1, spec.replace(discrete=True)))
    assert j_disc < 0.96 * j_cont  # measured 0.4675 / 0.4924 = 0.949


def test_the_design_sample_period_must_fit_the_simulation(paper):
    d = design_all(paper, DesignSpec(ts_fb=0.0025))
    with pytest.raises(
        SimError, match=re.escape("ts_fb = 0.0025 s must be a whole multiple of dt = 0.001 s")
    ):
        simulate(d, SimSpec())
    d = design_all(paper, DesignSpec(ts_fb=0.01))
    with pytest.raises(SimError, match="whole number of controller samples"):
        simulate(d, SimSpec(delay=0.005))
    with pytest.raises(SimError, match="whole number of controller samples"):
        simulate(d, SimSpec(controller="pid", delay=0.005))  # the PID samples every 10 ms
    assert simulate(d, SimSpec(delay=0.02, duration=0.5)).status == "ok"


def test_fsf_and_lqr_run_at_the_design_sample_period(paper):
    """With ts_fb = 20 ms the continuous gains are held 20 samples of dt, as a 50 Hz rig holds them."""
    d = design_all(paper, DesignSpec(ts_fb=0.02))
    for controller in ("fsf", "lqr"):
        run = simulate(d, SimSpec(controller=controller, duration=1.0, x0=(0.0, 0.05, 0.0, 0.0)))
        K = getattr(d, controller).K
        for k in range(0, run.t.size - 20, 20):
            assert np.all(run.u[k : k + 20] == run.u[k])
            assert run.u[k] == pytest.approx(
                max(-10.0, min(10.0, float(-(K @ run.x[k])))), rel=1e-12, abs=1e-12
            )


def test_the_kernel_record_carries_the_discrete_gains_by_name(paper):
    d = design_all(paper, DesignSpec(ts_fb=0.01, delay_samples=2))
    r = kernel_constants(d.params, SimSpec(delay=0.02, discrete=True, controller="fsf"), d)[0]
    assert r["fb_every"] == 10 and r["n_past"] == 2 and r["delay_steps"] == 20
    np.testing.assert_array_equal(r["K"], d.discrete.fsf.K[:4])
    np.testing.assert_array_equal(r["K_past"], [*d.discrete.fsf.K[4:], 0.0, 0.0])
    r = kernel_constants(d.params, SimSpec(delay=0.02, controller="lqr"), d)[0]  # continuous: no past gains
    assert r["n_past"] == 0 and np.all(r["K_past"] == 0) and r["fb_every"] == 10
    np.testing.assert_array_equal(r["K"], d.lqr.K)


# --- the numpy-only DARE and expm (rip_dash.design.numeric) -------------------------------------
# The command line's designs import no scipy.linalg (0.41 s): solve_dare and expm must give
# scipy's and python-control's answers.


def dare_residual(A, B, Q, R, P) -> float:
    """``max |A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q - P|`` relative to its terms."""
    PB = P @ B
    AtPA = A.T @ P @ A
    res = AtPA - (A.T @ PB) @ np.linalg.solve(R + B.T @ PB, PB.T @ A) + Q - P
    return float(np.abs(res).max() / (np.abs(AtPA).max() + np.abs(P).max() + np.abs(Q).max()))


@pytest.mark.parametrize("preset", ["paper", "paper-pid", "qube-servo-2", "rotpen-srv02"])
def test_numpy_dare_equals_scipy_and_python_control_on_every_preset(preset):
    """Every sample period from 10 us to 50 ms and every delay. The DARE's condition grows
    like 1/T (the poles crowd at z = 1), and the solvers' answers with it: measured up to
    1.8e-7 (normwise) at 10 us, 5e-9 at 0.1 ms, 2e-10 at 1 ms, 2e-12 at 10 ms; hence 1e-11 / T.
    Our residual is the rounding's (scipy's is 3e-12 at 10 us, ours 2e-16)."""
    from rip_dash.design.numeric import solve_dare

    A, B = linearize(load_preset(preset))
    R = np.eye(1)
    for ts in (1e-5, 1e-4, 1e-3, 1e-2, 5e-2):
        for delay in range(MAX_DELAY_SAMPLES + 1):
            Ad, Bd = c2d_delay(A, B, ts, delay)
            Q = _augmented_q(delay)
            P = solve_dare(Ad, Bd, Q, R)
            assert P is not None, (ts, delay)  # no fallback to scipy on the presets
            P_ref = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
            np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-11 / ts * np.abs(P_ref).max())
            assert dare_residual(Ad, Bd, Q, R, P) < 1e-13
            if ts >= 1e-3:
                K_ref, _, _ = ct.dlqr(Ad, Bd, Q, R)
                K = dlqr(Ad, Bd, Q, R).K
                np.testing.assert_allclose(K, np.ravel(K_ref), rtol=0, atol=1e-11 / ts * np.abs(K_ref).max())


def test_numpy_dare_equals_scipy_on_random_stabilisable_systems():
    """30 random systems (2-6 states, 1-2 inputs, spectral radius 0.5-1.5, full Q, R > 0):
    measured agreement 4e-12 (200 systems), hence 1e-9."""
    from rip_dash.design.numeric import solve_dare

    rng = np.random.default_rng(14)
    for _ in range(30):
        n, m = int(rng.integers(2, 7)), int(rng.integers(1, 3))
        A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, m)), rng.standard_normal((n, n))
        A *= rng.uniform(0.5, 1.5) / np.max(np.abs(np.linalg.eigvals(A)))
        Rm = rng.standard_normal((m, m))
        Q, R = C.T @ C, Rm @ Rm.T + 0.1 * np.eye(m)
        P = solve_dare(A, B, Q, R)
        assert P is not None
        P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
        np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max())
        assert dare_residual(A, B, Q, R, P) < 1e-13


def test_the_qz_fallback_gives_the_numpy_dares_answer(paper):
    from rip_dash.design.discrete import dare_qz
    from rip_dash.design.numeric import solve_dare

    A, B = linearize(paper)
    Ad, Bd = c2d_delay(A, B, 0.01, 2)
    Q, R = _augmented_q(2), np.eye(1)
    P = dare(Ad, Bd, Q, R)
    np.testing.assert_allclose(dare_qz(Ad, Bd, Q, R), P, rtol=0, atol=1e-11 * np.abs(P).max())
    # no stabilising solution: None, and dare's fallback raises the DesignError
    assert solve_dare(Ad, np.zeros_like(Bd), Q, R) is None
    with pytest.raises(DesignError, match="no stabilising solution"):
        dare(Ad, np.zeros_like(Bd), Q, R)


@pytest.mark.parametrize("preset", ["paper", "paper-pid", "qube-servo-2", "rotpen-srv02"])
def test_numpy_expm_equals_scipy_on_the_zoh_matrices(preset):
    """``[[A, B], [0, 0]] T`` for T from 10 us to 1 s: every Padé degree and 0-12 squarings.
    Normwise relative 1e-13 (measured 6e-14 at most, at T = 1 s: 10 squarings)."""
    from rip_dash.design.numeric import expm

    A, B = linearize(load_preset(preset))
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    for ts in (1e-5, 1e-4, 1e-3, 1e-2, 5e-2, 0.2, 1.0):
        E, E_ref = expm(M * ts), scipy.linalg.expm(M * ts)
        assert np.abs(E - E_ref).max() <= 1e-13 * np.abs(E_ref).max(), ts


def test_numpy_expm_on_random_and_known_matrices():
    """Random matrices of 1-norm 1e-4 to 60 against scipy (normwise 1e-11: exp's condition grows
    with the norm; measured 5e-13 at most over 200), and two exact exponentials."""
    from rip_dash.design.numeric import expm

    rng = np.random.default_rng(14)
    for _ in range(50):
        n = int(rng.integers(1, 8))
        M = rng.standard_normal((n, n)) * 10 ** rng.uniform(-4, 1.3)
        E_ref = scipy.linalg.expm(M)
        assert np.linalg.norm(expm(M) - E_ref, 1) <= 1e-11 * np.linalg.norm(E_ref, 1)
    d = np.array([-30.0, -1.0, 0.0, 2.0, 7.0])
    np.testing.assert_allclose(expm(np.diag(d)), np.diag(np.exp(d)), rtol=1e-13, atol=0)
    nilpotent = expm(np.array([[0.0, 3.0], [0.0, 0.0]]))
    np.testing.assert_allclose(nilpotent, [[1.0, 3.0], [0.0, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(expm(np.zeros((3, 3))), np.eye(3))
