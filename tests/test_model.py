"""Equations of motion: linearisation, the paper's explicit form, energy conservation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rip_dash.plant.model import MODELS, energy, linearize, rhs
from rip_dash.plant.params import PlantParams, load_preset
from rip_dash.sim.angles import wrap, wrap_array, wrap_deg


def numerical_jacobian(f, x0: np.ndarray, u0: float, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians of f(t, x, u) at (x0, u0)."""
    A = np.zeros((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = h
        A[:, j] = (f(0.0, x0 + dx, u0) - f(0.0, x0 - dx, u0)) / (2 * h)
    B = ((f(0.0, x0, u0 + h) - f(0.0, x0, u0 - h)) / (2 * h))[:, None]
    return A, B


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("preset", ["paper", "paper_pid"])
def test_analytic_linearisation_matches_numerical_jacobian(model, preset, request):
    params = request.getfixturevalue(preset)
    A, B = linearize(params)
    An, Bn = numerical_jacobian(rhs(params, model), np.zeros(4), 0.0)
    # central differences with h = 1e-6 are accurate to ~1e-9 here
    np.testing.assert_allclose(An, A, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(Bn, B, rtol=1e-7, atol=1e-9)


def test_upright_is_an_unstable_equilibrium(paper):
    A, _ = linearize(paper)
    for model in MODELS:
        np.testing.assert_array_equal(rhs(paper, model)(0.0, np.zeros(4), 0.0), np.zeros(4))
    assert np.max(np.linalg.eigvals(A).real) > 0


def test_paper_model_equals_the_papers_explicit_equation_19(paper):
    """Eq. 19 with its typos mended (docs/model.md §2): f(u) = a c - b^2 cos^2."""
    a, b, c, d, K1, p = paper.a, paper.b, paper.c, paper.d, paper.K1, paper.p
    f = rhs(paper, "paper")
    rng = np.random.default_rng(1)
    for _ in range(20):
        th, al, w, v = rng.uniform(-3, 3, 4)
        V = rng.uniform(-10, 10)
        s, co = math.sin(al), math.cos(al)
        fu = a * c - b**2 * co**2
        vdot = (a * d * s - p * b * co * w - b**2 * co * s * v**2 + b * K1 * co * V) / fu
        wdot = (b * d * co * s - c * p * w - c * b * s * v**2 + c * K1 * V) / fu
        np.testing.assert_allclose(
            f(0.0, np.array([th, al, w, v]), V), [w, v, wdot, vdot], rtol=1e-12, atol=1e-12
        )


def test_full_model_adds_only_the_pendulum_inertia_about_the_vertical(paper):
    """At alpha = 0 (sin = 0) both models coincide for any velocities."""
    x = np.array([0.3, 0.0, 2.0, -1.5])
    np.testing.assert_allclose(rhs(paper, "full")(0, x, 3.0), rhs(paper, "paper")(0, x, 3.0), rtol=1e-14)
    x[1] = 1.0
    assert not np.allclose(rhs(paper, "full")(0, x, 3.0), rhs(paper, "paper")(0, x, 3.0))


@pytest.mark.parametrize("model", MODELS)
def test_energy_is_conserved_without_friction_and_motor_coupling(model):
    """Beq = 0 and eta = 0 leave a conservative system (docs/model.md §4)."""
    params = PlantParams(Beq=0.0, eta=0.0)
    f = rhs(params, model)
    x0 = np.array([0.0, 2.5, 3.0, -2.0])  # large swing and a spinning arm
    sol = solve_ivp(
        lambda t, x: f(t, x, 0.0), (0, 5), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True
    )
    E = energy(params, sol.sol(np.linspace(0, 5, 200)).T, model)
    # DOP853 at rtol 1e-12 keeps E to ~1e-11 J over 5 s; a wrong term drifts by > 1e-3 J
    assert np.ptp(E) < 1e-9
    assert np.ptp(E) < 1e-6 * abs(E[0])


def test_energy_of_hanging_and_upright_rest(paper):
    assert energy(paper, np.array([0, 0, 0, 0.0])) == pytest.approx(paper.d)
    assert energy(paper, np.array([0, math.pi, 0, 0.0])) == pytest.approx(-paper.d)


def test_energy_of_malformed_states_is_a_model_error(paper):
    from rip_dash.plant.model import ModelError

    for x in (np.zeros(3), np.zeros((5, 3)), np.zeros((2, 2, 4)), ["a", "b", "c", "d"]):
        with pytest.raises(ModelError, match="x must be"):
            energy(paper, x)
    with pytest.raises(ModelError, match="unknown model"):
        energy(paper, np.zeros(4), "exact")


# --- model effects: lp, Jp, Bp (docs/model.md §2-§4) ----------------------------------

#: A pendulum that is not a uniform rod (centre of mass nearer the tip, a heavy bob), with
#: pivot damping: every generalised term differs from the rod's.
NON_ROD = {"lp": 0.21, "Jp": 4.0e-4, "Bp": 0.003}


@pytest.mark.parametrize("model", MODELS)
def test_linearisation_with_pivot_damping_and_a_non_uniform_pendulum(model, paper):
    params = paper.replace(**NON_ROD)
    assert (params.b, params.c, params.d) == (
        params.m * 0.21 * params.r,
        4.0e-4 + params.m * 0.21**2,
        params.m * params.g * 0.21,
    )
    A, B = linearize(params)
    An, Bn = numerical_jacobian(rhs(params, model), np.zeros(4), 0.0)
    np.testing.assert_allclose(An, A, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(Bn, B, rtol=1e-7, atol=1e-9)
    assert A[2, 3] < 0 and A[3, 3] < 0  # Bp damps the pendulum and, through the coupling, the arm


def test_linearisation_matches_quanser_rotpen_state_space_model():
    """Quanser's ROTPEN_ABCD_eqns.m (2020), with its Jr the arm's inertia about the pivot
    (here ``Jeq``), its Jp about the pendulum's centre of mass, its ``Lp/2`` the centre-of-mass
    distance ``lp``, and no efficiencies (``eta = 1``)."""
    P = load_preset("rotpen-srv02").replace(eta=1.0)
    Jr, Jp, Mp, lp, Lr, g, Dr, Dp = P.Jeq, P.Jp, P.m, P.lp, P.r, P.g, P.Beq, P.Bp
    Jt = Jr * Jp + Mp * lp**2 * Jr + Jp * Mp * Lr**2
    Aq = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [0, Mp**2 * lp**2 * Lr * g / Jt, -Dr * (Jp + Mp * lp**2) / Jt, -Mp * lp * Lr * Dp / Jt],
            [0, Mp * g * lp * (Jr + Mp * Lr**2) / Jt, -Mp * lp * Lr * Dr / Jt, -Dp * (Jr + Mp * Lr**2) / Jt],
        ]
    )
    Bq = np.array([[0], [0], [(Jp + Mp * lp**2) / Jt], [Mp * lp * Lr / Jt]])
    back_emf = P.Kg**2 * P.Kt * P.Km / P.Rm
    Aq[2, 2] -= back_emf * Bq[2, 0]
    Aq[3, 2] -= back_emf * Bq[3, 0]
    Bq = P.Kg * P.Kt * Bq / P.Rm
    A, B = linearize(P)
    np.testing.assert_allclose(A, Aq, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, Bq, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_energy_is_conserved_for_a_non_uniform_pendulum(model, paper):
    params = paper.replace(Beq=0.0, eta=0.0, lp=0.21, Jp=4.0e-4, Bp=0.0, Tc=0.0)
    f = rhs(params, model)
    x0 = np.array([0.0, 2.5, 3.0, -2.0])
    sol = solve_ivp(
        lambda t, x: f(t, x, 0.0), (0, 5), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True
    )
    E = energy(params, sol.sol(np.linspace(0, 5, 200)).T, model)
    # the same bound as for the rod: a term still written for the rod drifts by > 1e-3 J
    assert np.ptp(E) < 1e-9


@pytest.mark.parametrize("model", MODELS)
def test_pivot_damping_only_ever_removes_energy(model, paper):
    """dE/dt = -Bp al'^2 <= 0 with V = 0, Beq = eta = 0: E never rises and falls overall."""
    params = paper.replace(Beq=0.0, eta=0.0, **NON_ROD)
    f = rhs(params, model)
    sol = solve_ivp(
        lambda t, x: f(t, x, 0.0),
        (0, 5),
        [0.0, 2.5, 3.0, -2.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )
    t = np.linspace(0, 5, 2001)
    X = sol.sol(t).T
    E = energy(params, X, model)
    # integration error ~1e-11 J; a sign error in Bp's term would make E rise by ~1e-2 J
    assert np.max(np.diff(E)) < 1e-10
    lost = E[0] - E[-1]
    dissipated = np.trapezoid(params.Bp * X[:, 3] ** 2, t)
    assert lost > 0.05
    assert lost == pytest.approx(dissipated, rel=1e-5)  # trapezoid on 2001 points


# --- angle wrapping (rip_dash.sim.angles) ----------------------------------------------------------


def test_wrap_is_into_minus_pi_exclusive_pi_inclusive():
    assert wrap(math.pi) == math.pi and wrap(-math.pi) == math.pi
    assert wrap(3 * math.pi) == pytest.approx(math.pi, abs=1e-15) and wrap(3 * math.pi) > 0
    assert wrap(-3 * math.pi) == pytest.approx(math.pi, abs=1e-15) and wrap(-3 * math.pi) > 0
    assert wrap(2 * math.pi) == 0.0 and wrap(0.0) == 0.0
    assert wrap(7.0) == pytest.approx(7.0 - 2 * math.pi, abs=1e-15)
    assert wrap(-7.0) == pytest.approx(-7.0 + 2 * math.pi, abs=1e-15)
    assert wrap_deg(-math.pi) == 180.0 and wrap_deg(math.radians(190.0)) == pytest.approx(-170.0)
    np.testing.assert_array_equal(wrap_array([math.pi, -math.pi, 0.0]), [math.pi, math.pi, 0.0])
    assert np.isnan(wrap_array(np.nan)) and np.isnan(wrap(math.nan)) and wrap_array(7.0).shape == ()
    np.testing.assert_array_equal(wrap_array([[7.0, -7.0], [math.inf, -math.inf]])[1], [math.inf, -math.inf])
    np.testing.assert_array_equal(wrap_array(np.arange(10.0)[::3]), [wrap(x) for x in (0.0, 3.0, 6.0, 9.0)])


def test_wrap_leaves_angles_in_range_alone_and_numpy_equals_numba_to_the_bit():
    rng = np.random.default_rng(0)
    inside = rng.uniform(-math.pi, math.pi, 2000)
    assert np.array_equal(wrap_array(inside), inside)  # unchanged, bit for bit
    a = np.concatenate(
        [rng.uniform(-60.0, 60.0, 5000), rng.uniform(-1e4, 1e4, 5000), np.arange(-9, 10) * math.pi]
    )
    w = wrap_array(a)
    assert np.array_equal(w.view(np.int64), np.array([wrap(x) for x in a]).view(np.int64))
    turns = (a - w) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-11)  # a whole number of turns off
    assert np.all(w > -math.pi - 1e-12) and np.all(w <= math.pi + 1e-12)
    assert np.all(w[np.abs(w) < 3.1] > -math.pi)
