"""Designs against the paper's printed numbers and against python-control.

Reference values: Kumar & Rao, section III-A (FSF and LQR gains) and section C
(transfer functions), with the errata of docs/model.md §7.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
from scipy.optimize import linear_sum_assignment

from rip_dash.design import (
    DesignError,
    DesignSpec,
    acker,
    controllable,
    design_all,
    dominant_pole_z,
    fsf,
    itae_poles,
    lqr,
)
from rip_dash.design.statefbk import ackermann_gain
from rip_dash.plant.model import linearize
from rip_dash.plant.params import PlantParams, load_preset

PAPER_K_FSF = np.array([-8.9144, 32.6339, -5.1506, 5.7392])  # section III-A-1
PAPER_K_LQR = np.array([-2.4495, 27.5815, -2.5505, 3.9197])  # section III-A-2
# the printed gains have 4-5 significant digits and the fitted Jeq, eta reproduce them to ~1e-4
GAIN_RTOL = 5e-4


def assert_poly(coeffs: np.ndarray, expected: list[float], rtol: float) -> None:
    """Polynomial coefficients equal ``expected`` power by power.

    The nonzero ones to ``rtol``; the zero ones below 1e-9 of the largest coefficient
    (python-control's ``ss2tf`` leaves round-off of ~1e-15 relative there, while any real
    term of the paper's 4-digit polynomials would be at least ~1e-4 relative).
    """
    coeffs, expected_a = np.asarray(coeffs, dtype=float), np.asarray(expected, dtype=float)
    assert coeffs.shape == expected_a.shape, (coeffs, expected)
    nonzero = expected_a != 0
    np.testing.assert_allclose(coeffs[nonzero], expected_a[nonzero], rtol=rtol)
    assert np.all(np.abs(coeffs[~nonzero]) <= 1e-9 * np.max(np.abs(coeffs))), (coeffs, expected)


def test_fsf_reproduces_the_papers_gains(designs):
    np.testing.assert_allclose(designs.fsf.K, PAPER_K_FSF, rtol=GAIN_RTOL)


def test_lqr_reproduces_the_papers_gains(designs):
    np.testing.assert_allclose(designs.lqr.K, PAPER_K_LQR, rtol=GAIN_RTOL)


def test_itae_order_4_is_the_papers_polynomial():
    # paper: s^4 + 24.1 s^3 + 493 s^2 + 5140 s + 10000 at omega0 = 10 rad/s
    np.testing.assert_allclose(np.poly(itae_poles(4, 10.0)).real, [1, 24.1, 493, 5140, 10000], rtol=1e-12)


def step_itae_zero_velocity_error(coeffs: np.ndarray) -> float:
    """ITAE, the integral of t |e(t)| [s^2], of the unit step response of the zero-velocity-error
    loop T(s) = (a1 s + a0) / (s^n + ... + a1 s + a0) of the monic ``coeffs`` (the forms of the
    paper's Fig. 5 are Graham & Lathrop's for zero velocity error, rip_dash.design.ITAE_TABLE).

    Independent of rip_dash: e = 1 - y has E(s) = (s^(n-1) + ... + a2 s) / D(s), integrated as
    that transfer function's impulse response (scipy.signal) on a 0.1 ms grid over 60 s, where
    it has decayed to nothing for omega0 = 1 rad/s.
    """
    c = np.asarray(coeffs, dtype=float)
    t = np.linspace(0.0, 60.0, 600_001)
    _, e = scipy.signal.impulse((np.r_[c[:-2], 0.0], c), T=t)
    return float(scipy.integrate.trapezoid(t * np.abs(e), t))


def test_itae_order_4_poles_minimise_the_itae_criterion():
    """The 4th-order ITAE poles (the FSF's) are the ITAE optimum, found from the criterion itself
    rather than from a copy of the table: changing any free coefficient of their polynomial by
    +-10 % raises the ITAE of the step response (measured: by 0.8 % to 8.7 %).

    (The table's other orders, as printed, are not all local optima of this criterion to +-10 %:
    the printed forms are rounded from analog-computer studies. Only order 4 is used.)
    """
    coeffs = np.poly(itae_poles(4, 1.0)).real
    best = step_itae_zero_velocity_error(coeffs)
    for k in (1, 2, 3):
        for factor in (0.9, 1.1):
            moved = coeffs.copy()
            moved[k] *= factor
            assert step_itae_zero_velocity_error(moved) > 1.005 * best, (k, factor)


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_itae_poles_scale_with_omega0_and_are_stable(order):
    """itae_poles(n, w) is w times the normalised prototype's poles: its polynomial is monic with
    constant term w^n, and every pole is in the open left half-plane."""
    w = 7.0
    poles = itae_poles(order, w)
    np.testing.assert_allclose(poles, w * itae_poles(order, 1.0), rtol=1e-10)
    coeffs = np.poly(poles).real
    assert coeffs[0] == 1.0 and coeffs[-1] == pytest.approx(w**order, rel=1e-10)
    assert poles.size == order and np.all(poles.real < 0)


@pytest.mark.parametrize("omega0", [3.0, 10.0, 25.0])
def test_closed_loop_poles_equal_the_requested_itae_poles(paper, omega0):
    d = design_all(paper, DesignSpec(omega0=omega0))
    # eigenvalues of a 4x4 are accurate to ~1e-9 relative for these well-separated poles
    np.testing.assert_allclose(d.fsf.poles, itae_poles(4, omega0), rtol=1e-7)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(d.A - d.B @ d.fsf.K[None])), d.fsf.poles, rtol=1e-7
    )


def test_user_poles_match_python_control_acker_and_place(designs):
    A, B = designs.A, designs.B
    poles = np.array([-2.0, -3.0, -4 + 1j, -4 - 1j])
    K = acker(A, B, poles)
    np.testing.assert_allclose(K, np.asarray(ct.acker(A, B, poles)).ravel(), rtol=1e-9)
    np.testing.assert_allclose(K, np.asarray(ct.place(A, B, poles)).ravel(), rtol=1e-6)
    sf = fsf(A, B, DesignSpec(poles=tuple(poles)))
    np.testing.assert_allclose(sf.poles, np.sort_complex(poles), rtol=1e-8)


@pytest.mark.parametrize("preset", ["paper", "paper-pid", "qube-servo-2", "rotpen-srv02"])
@pytest.mark.parametrize("omega0", [2.0, 10.0, 40.0])
def test_ackermann_gain_is_python_controls_acker(preset: str, omega0: float) -> None:
    """The hand-written formula (the designs do not import python-control, 2.5 s) against
    ``control.acker``: equal to 1e-9 relative, and to 1e-9 of the largest gain entry."""
    A, B = linearize(load_preset(preset))
    poles = itae_poles(4, omega0)
    K = ackermann_gain(A, B, poles)
    ref = np.ravel(ct.acker(A, B, poles))
    np.testing.assert_allclose(K, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
    assert np.allclose(np.poly(A - B @ K[None, :]), np.poly(poles).real, rtol=1e-8)


def test_ackermann_gain_refuses_a_rank_deficient_controllability_matrix_as_control_does() -> None:
    A, _ = linearize(load_preset("paper"))
    B = np.array([[1.0], [0.0], [0.0], [0.0]])  # only theta, which no other state feeds
    with pytest.raises(np.linalg.LinAlgError, match="rank-deficient"):
        ackermann_gain(A, B, itae_poles(4, 10.0))
    with pytest.raises(ValueError, match="not reachable"):
        ct.acker(A, B, itae_poles(4, 10.0))
    with pytest.raises(ValueError, match="single input"):
        ackermann_gain(A, np.eye(4)[:, :2], itae_poles(4, 10.0))


def test_lqr_matches_scipy_riccati_and_python_control(designs):
    A, B = designs.A, designs.B
    Q, R = np.diag([6.0, 1.0, 1.0, 0.0]), np.array([[1.0]])
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    # the ARE residual is zero at the solution
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.max(np.abs(res)) < 1e-9
    np.testing.assert_allclose(designs.lqr.K, (np.linalg.solve(R, B.T @ P)).ravel(), rtol=1e-12)
    Kc, _, Ec = ct.lqr(A, B, Q, R)
    np.testing.assert_allclose(designs.lqr.K, np.asarray(Kc).ravel(), rtol=1e-8)
    np.testing.assert_allclose(designs.lqr.poles, np.sort_complex(Ec), rtol=1e-8)
    assert np.all(designs.lqr.poles.real < 0)


def test_lqr_weights_change_the_gain_as_expected(paper):
    base = design_all(paper).lqr.K
    heavier = design_all(paper, DesignSpec(q=(6, 20, 1, 0))).lqr.K
    assert abs(heavier[1]) > abs(base[1])  # more weight on alpha -> stiffer alpha feedback
    cheaper = design_all(paper, DesignSpec(R=0.1)).lqr.K
    assert np.linalg.norm(cheaper) > np.linalg.norm(base)


def test_uncontrollable_plant_is_a_clear_error():
    with pytest.raises(DesignError, match="not controllable"):
        design_all(PlantParams(eta=0.0))


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"omega0": 0.0}, "omega0"),
        ({"omega0": -3.0}, "omega0"),
        ({"omega0": math.nan}, "omega0"),
        ({"R": 0.0}, "R must be > 0"),
        ({"q": (1, -1, 1, 1)}, "Q weights"),
        ({"q": (1, 1, 1)}, "q must have 4"),
        ({"pid_inner": (80, 0.8)}, "pid_inner"),
        ({"ts": 0.0}, "ts"),
        ({"zeta": 1.2}, "zeta"),
        ({"catch_enter_deg": 30.0}, "catch angles"),
    ],
)
def test_bad_design_inputs_raise(changes, match):
    with pytest.raises(DesignError, match=match):
        DesignSpec().replace(**changes)


def test_impossible_pole_requests_raise(designs):
    with pytest.raises(DesignError, match="exactly 4"):
        acker(designs.A, designs.B, [-1.0, -2.0])
    with pytest.raises(DesignError, match="conjugate"):
        acker(designs.A, designs.B, [-1.0, -2.0, -3 + 1j, -3 + 2j])
    with pytest.raises(DesignError, match="ITAE order"):
        itae_poles(7, 10.0)


def test_lqr_without_stabilisability_or_detectability_is_an_error(designs):
    with pytest.raises(DesignError, match="no stabilising solution"):
        lqr(designs.A, np.zeros((4, 1)), np.eye(4), 1.0)
    # Q = 0 leaves the arm's integrator (a pole at s = 0) unweighted: not detectable
    with pytest.raises(DesignError, match="no stabilising solution"):
        lqr(designs.A, designs.B, np.zeros((4, 4)), 1.0)


@pytest.mark.parametrize("q", [(1, 1, 1, 1), (1e4, 1e-4, 0, 0), (0.01, 100, 0, 5)])
def test_care_agrees_with_scipy_over_decades_of_weights(designs, q):
    from rip_dash.design import care

    Q, R = np.diag(q).astype(float), np.array([[0.5]])
    P = care(designs.A, designs.B, Q, R)
    np.testing.assert_allclose(
        P, scipy.linalg.solve_continuous_are(designs.A, designs.B, Q, R), rtol=1e-8, atol=1e-10
    )


def test_swingup_pd_meets_zeta_and_peak_time(designs, paper):
    su = designs.swingup
    zeta, tp = 0.8, 0.115
    wn = math.pi / (tp * math.sqrt(1 - zeta**2))
    assert su.wn == pytest.approx(wn)
    a_m = paper.eta * paper.Km * paper.Kg / (paper.Rm * paper.Jeq)
    b_m = paper.Beq / paper.Jeq + paper.eta * paper.Km**2 * paper.Kg**2 / (paper.Rm * paper.Jeq)
    assert su.Kp == pytest.approx(wn**2 / a_m, rel=1e-12)
    assert su.Kd == pytest.approx((2 * zeta * wn - b_m) / a_m, rel=1e-12)
    # the closed position loop, built here from eq. 22's arm model theta'' = -b_m theta' + a_m V
    # and V = Kp (theta_i - theta) - Kd theta', is the reported poles' loop
    loop = ct.tf([su.Kp * a_m], [1.0, b_m + su.Kd * a_m, su.Kp * a_m])
    np.testing.assert_allclose(np.sort_complex(loop.poles()), su.poles, rtol=1e-12)
    # and its step response peaks at tp with the overshoot of zeta (eq. 23): read off a
    # simulated response on a 1e-5 s grid, so the peak time is good to one grid step
    step = ct.step_info(loop, T=np.linspace(0.0, 0.5, 50_001))
    assert step["PeakTime"] == pytest.approx(tp, abs=1e-5)
    overshoot = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))  # 1.52 %
    assert step["Overshoot"] == pytest.approx(overshoot, rel=1e-4)


# --- section C ----------------------------------------------------------------


def test_section_c_continuous_transfer_function(designs_pid):
    """G_alpha,V(s) = 33.51 s^2 / (s^4 + 22.52 s^3 - 91.17 s^2 - 945.6 s), fit to 3e-4 (docs/model.md §5)."""
    sys = ct.ss2tf(ct.ss(designs_pid.A, designs_pid.B, [[0, 1, 0, 0]], 0))
    num = np.asarray(sys.num[0][0])
    den = np.asarray(sys.den[0][0])
    num = num / den[0]
    den = den / den[0]
    assert_poly(num, [0, 33.51, 0, 0], rtol=3e-4)  # s^3 .. s^0
    assert_poly(den, [1, 22.52, -91.17, -945.6, 0], rtol=4e-4)


def test_section_c_theta_alpha_ratio(designs_pid):
    """G_theta,alpha(s) = (39.15 s^2 - 1642) / (33.51 s^2): theta/V over alpha/V (paper eq. 24)."""
    C = np.eye(4)[:2]
    tf = ct.ss2tf(ct.ss(designs_pid.A, designs_pid.B, C, 0))
    # both over the same monic denominator, so the ratio is the ratio of the numerators
    np.testing.assert_array_equal(tf.den[0][0], tf.den[1][0])
    assert tf.den[0][0][0] == 1.0
    num_t, num_a = np.asarray(tf.num[0][0]), np.asarray(tf.num[1][0])
    assert_poly(num_t, [0, 39.15, 0, -1642], rtol=3e-4)  # s^3 .. s^0
    assert_poly(num_a, [0, 33.51, 0, 0], rtol=3e-4)


def test_section_c_dominant_pole_target():
    """Mp < 5 %, Ts < 0.5 s at T = 0.01 s: the paper's z = 0.9199 +- 0.0774 (printed to 4 decimals)."""
    z = dominant_pole_z(5.0, 0.5, 0.01)
    assert z.real == pytest.approx(0.9199, abs=5e-5)
    assert z.imag == pytest.approx(0.0774, abs=5e-5)


def test_section_c_zoh_discretisation_matches_the_corrected_coefficients(designs_pid):
    """docs/model.md §7: (0.001558 z^2 - 0.0001126 z - 0.001445) / (z^3 - 2.807 z^2 + 2.604 z - 0.7984)."""
    num, den = designs_pid.pid.G_alpha
    # printed with 4 significant digits
    np.testing.assert_allclose(num, [0.001558, -0.0001126, -0.001445], rtol=1e-3)
    np.testing.assert_allclose(den, [1, -2.807, 2.604, -0.7984], rtol=5e-4)
    # and python-control's own ZOH of the same plant agrees
    dsys = ct.c2d(ct.ss(designs_pid.A, designs_pid.B, [[0, 1, 0, 0]], 0), 0.01, method="zoh")
    np.testing.assert_allclose(designs_pid.pid.Ad, dsys.A, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(designs_pid.pid.Bd, dsys.B, rtol=1e-10, atol=1e-14)


def test_pid_closed_loop_poles_solve_the_characteristic_equation(designs_pid):
    """Independent check: 1 + C1 G_alpha + C2 G_theta = 0, with python-control's discrete TFs."""
    pid = designs_pid.pid
    dsys = ct.c2d(ct.ss(designs_pid.A, designs_pid.B, np.eye(4)[:2], 0), pid.ts, method="zoh")
    tf = ct.ss2tf(dsys)
    Nt, D = np.asarray(tf.num[0][0]), np.asarray(tf.den[0][0])
    Na = np.asarray(tf.num[1][0])
    nc = np.polymul([1, -pid.za], [1, -pid.zb])
    char = np.polyadd(
        np.polyadd(np.polymul([1, -1, 0], D), pid.Ki * np.polymul(nc, Na)),
        pid.Ko * np.polymul(np.polymul([1, -pid.zc], [1, -1]), Nt),
    )
    # The 8-state loop (x, u1_{k-1}, alpha_{k-1}, alpha_{k-2}, theta_{k-1}) realises a loop of order 7
    # (plant 4, C1 2, C2 1) with one delay state to spare; over the common denominator
    # z (z - 1) D the characteristic polynomial loses C2's own pole at z = 0 too. So
    # det(zI - A_cl) = z^2 char(z): the 6 roots of char and z = 0 twice, each pole matched once.
    expected = np.concatenate([np.roots(char), [0.0, 0.0]])
    assert expected.size == pid.closed_loop_poles.size == 8
    dist = np.abs(pid.closed_loop_poles[:, None] - expected[None, :])
    rows, cols = linear_sum_assignment(dist)
    # the double pole at z = 0 is perturbed by ~sqrt(eps) (2e-8); the rest agree to ~1e-10
    assert np.max(dist[rows, cols]) < 1e-5


def test_pid_closed_loop_has_the_documented_poles(designs_pid):
    """docs/model.md §6: one pole at z = 1 (theta drifts) and another at |z| ~ 0.997."""
    mags = np.abs(designs_pid.pid.closed_loop_poles)
    assert mags[0] == pytest.approx(1.0, abs=1e-9)
    assert mags[1] == pytest.approx(0.997, abs=1e-3)
    assert designs_pid.pid.stability == "marginal" and designs_pid.pid.stable


def test_pid_stability_classes(paper_pid):
    """C1's pole at z = 1 meets the (z - 1) zero of alpha/V: a pole at z = 1 in every tuning."""
    for outer in [(-15.0, 0.9), (-5.0, 0.94), (-30.0, 0.97)]:
        pid = design_all(paper_pid, DesignSpec(pid_outer=outer)).pid
        assert pid.stability == "marginal"
        assert np.abs(pid.closed_loop_poles[0]) == pytest.approx(1.0, abs=1e-9)
    assert design_all(paper_pid, DesignSpec(pid_inner=(-80.0, 0.8, 0.9))).pid.stability == "unstable"


def test_design_spec_round_trip_and_bad_poles():
    spec = DesignSpec(poles=(-1, -2, -3 + 1j, -3 - 1j), q=(1, 2, 3, 4))
    assert DesignSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(DesignError, match="poles"):
        DesignSpec.from_dict({"poles": [[1, 2, 3]]})


def test_root_locus_starts_at_open_loop_poles_and_passes_the_design_gain(designs_pid):
    pid = designs_pid.pid
    assert pid.locus_gains[0] == 0.0
    open_poles = np.concatenate([[0.0, 1.0], np.roots(pid.G_alpha[1])])
    for p in open_poles:
        assert np.min(np.abs(pid.locus_poles[0] - p)) < 1e-6
    # the inner loop at the design gain Ki is stable
    assert np.all(np.abs(pid.inner_poles) <= 1 + 1e-9)
    assert pid.locus_gains.max() > pid.Ki


def test_root_locus_matches_python_controls_root_locus_map(designs_pid):
    """The same inner loop k (z - za)(z - zb) / (z (z - 1)) G_alpha(z), the same gains."""
    pid = designs_pid.pid
    num, den = pid.G_alpha
    loop = ct.tf(np.polymul([1.0, -pid.za], [1.0, -pid.zb]), [1.0, -1.0, 0.0], pid.ts) * ct.tf(
        num, den, pid.ts
    )
    ref = ct.root_locus_map(loop, pid.locus_gains)
    assert ref.loci.shape == pid.locus_poles.shape
    for k, (mine, theirs) in enumerate(zip(pid.locus_poles, ref.loci, strict=True)):
        dist = np.abs(mine[:, None] - theirs[None, :])
        rows, cols = linear_sum_assignment(dist)
        # roots of a degree-5 polynomial, two ways; near a breakaway point (a double root) they
        # are good to ~sqrt(eps) = 1.5e-8 only: 1e-6
        assert np.max(dist[rows, cols]) < 1e-6, (k, pid.locus_gains[k])


def test_outer_loop_margins_agree_with_the_frequency_response(designs_pid):
    pid = designs_pid.pid
    w, mag, ph = pid.bode_omega, pid.bode_mag_db, pid.bode_phase_deg
    # the paper's tuning crosses both 0 dB and -180 deg (GM 13.2 dB, PM 90.3 deg, see the next test)
    assert math.isfinite(pid.phase_margin_deg) and math.isfinite(pid.w_gain_cross)
    assert math.isfinite(pid.gain_margin_db) and math.isfinite(pid.w_phase_cross)

    def wrapped(deg: float) -> float:  # into [-180, 180)
        return (deg + 180.0) % 360.0 - 180.0

    # interpolating the 400-point curves again: 0.05 dB and 0.5 deg
    # at the gain crossover |L| = 1 and the phase is PM - 180 (mod 360)
    assert np.interp(pid.w_gain_cross, w, mag) == pytest.approx(0.0, abs=0.05)
    assert abs(wrapped(np.interp(pid.w_gain_cross, w, ph) - pid.phase_margin_deg + 180.0)) < 0.5
    # at the phase crossover the phase is -180 (mod 360) and |L| = -GM
    assert abs(wrapped(np.interp(pid.w_phase_cross, w, ph) + 180.0)) < 0.5
    assert np.interp(pid.w_phase_cross, w, mag) == pytest.approx(-pid.gain_margin_db, abs=0.05)


def test_phase_margin_is_nan_when_the_loop_gain_never_reaches_0_db(paper_pid):
    """A weak outer loop (Ko = -0.001 V/rad): |L| stays far below 1, so there is no phase margin."""
    pid = design_all(paper_pid, DesignSpec(pid_outer=(-0.001, 0.94))).pid
    assert np.max(pid.bode_mag_db) < -20.0  # the reason: no gain crossover anywhere
    assert math.isnan(pid.phase_margin_deg) and math.isnan(pid.w_gain_cross)
    # the phase still crosses -180 deg: a finite (large) gain margin
    assert math.isfinite(pid.gain_margin_db) and pid.gain_margin_db > 20.0


# python-control itself falls back from polynomial to frequency-sampled margins here
@pytest.mark.filterwarnings("ignore:stability_margins:UserWarning")
def test_outer_loop_bode_and_margins_agree_with_python_control(designs_pid):
    """The same loop built from python-control state-space blocks: C2 * theta/r, V = r - C1 alpha."""
    pid = designs_pid.pid
    P = ct.c2d(ct.ss(designs_pid.A, designs_pid.B, np.eye(4)[:2], 0), pid.ts, method="zoh")
    C1 = ct.tf2ss(ct.tf(pid.Ki * np.polymul([1, -pid.za], [1, -pid.zb]), [1, -1, 0], pid.ts))
    pick_alpha = np.array([[0.0, 1.0]])
    inner = ct.feedback(P, ct.ss(C1.A, C1.B @ pick_alpha, C1.C, C1.D @ pick_alpha, pid.ts))
    L = ct.series(inner[0, 0], ct.tf2ss(ct.tf([pid.Ko, -pid.Ko * pid.zc], [1, 0], pid.ts)))
    w = pid.bode_omega[::20]
    resp = L(np.exp(1j * w * pid.ts))
    np.testing.assert_allclose(20 * np.log10(np.abs(resp)), pid.bode_mag_db[::20], atol=1e-6)
    # python-control's polynomial margins find spurious crossings near w = 1e-5 rad/s, where the loop's
    # pole at z = 1 nearly cancels (which ones depends on the numpy release): take its margins of the
    # frequency response from 0.01 rad/s to Nyquist, 4000 log-spaced points, instead
    w_frd = np.logspace(-2, np.log10(np.pi / pid.ts) - 1e-6, 4000)
    gm, pm, w_pc, w_gc = ct.margin(ct.frd(L, w_frd))
    # ours are interpolated on a 400-point grid: 0.01 dB, 0.01 deg, 0.1 % in frequency
    assert pid.gain_margin_db == pytest.approx(20 * np.log10(gm), abs=0.01)
    assert pid.phase_margin_deg == pytest.approx(pm, abs=0.01)
    assert pid.w_gain_cross == pytest.approx(w_gc, rel=1e-3)
    assert pid.w_phase_cross == pytest.approx(w_pc, rel=1e-3)


# --- extreme inputs: one-line DesignErrors, never numpy's (issue 8) ---------------------------


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"omega0": 1e308}, "omega0 must be at most"),
        ({"R": 1e-308}, "R must be in"),
        ({"R": 1e300}, "R must be in"),
        ({"q": (1e300, 1, 1, 1)}, "Q weights"),
        ({"q": (1e-300, 1, 1, 1)}, "Q weights"),
        ({"poles": (1e308, -1, -2, -3)}, "poles must be at most"),
        ({"pid_inner": (1e308, 1, 1)}, "PID gains"),
        ({"pid_outer": (1, 1e308)}, "PID zeros"),
    ],
)
def test_extreme_design_inputs_are_bounded(changes, match):
    with pytest.raises(DesignError, match=match) as info:
        DesignSpec().replace(**changes)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "spec",
    [
        DesignSpec(omega0=1e6),
        DesignSpec(poles=(-1e6, -1, -2, -3)),
        DesignSpec(R=1e-12),
        DesignSpec(R=1e12),
        DesignSpec(q=(1e12, 1e12, 1e12, 1e12)),
        DesignSpec(pid_inner=(1e6, 1e3, 1e3), pid_outer=(-1e6, 1e3)),
        DesignSpec(ts=1e-9),
        DesignSpec(ts_fb=1.0, delay_samples=4),
    ],
)
def test_inputs_at_their_bounds_design_or_raise_a_design_error(spec):
    """At the bounds every design either succeeds with finite gains or says in one line why not."""
    try:
        d = design_all(PlantParams(), spec)
    except DesignError as exc:
        assert "\n" not in str(exc)
    else:
        for K in (d.fsf.K, d.lqr.K, d.discrete.fsf.K, d.discrete.lqr.K):
            assert np.all(np.isfinite(K))


@pytest.mark.parametrize(
    "changes", [{"Rm": 1e-100}, {"Rm": 1e-12}, {"L": 1e-300}, {"r": 1e-300}, {"Kg": 1e-300}]
)
def test_extreme_plants_are_a_design_error(changes):
    with pytest.raises(DesignError) as info:
        design_all(PlantParams().replace(**changes))
    assert "\n" not in str(info.value)


def test_a_stiff_but_controllable_plant_is_designed():
    """Rm = 1e-3 ohm: open-loop poles -3.6e4 and +-6.6 rad/s; controllable, and the designs work.

    The old rank test of [B, AB, A^2 B, A^3 B] saw a singular-value ratio of 4e-19 and called it
    uncontrollable; python-control's acker calls it "not reachable".
    """
    p = PlantParams().replace(Rm=1e-3)
    d = design_all(p)
    assert controllable(d.A, d.B)
    got = np.linalg.eigvals(d.A - d.B @ d.fsf.K[None, :])
    cost = np.abs(got[:, None] - itae_poles(4, 10.0)[None, :])
    i, j = linear_sum_assignment(cost)
    assert np.max(cost[i, j]) < 1e-6 * 20  # the ITAE poles, |p| <= 20 rad/s
    assert np.max(d.lqr.poles.real) < 0 and np.max(np.abs(d.discrete.lqr.poles)) < 1


def test_the_controllability_test_ignores_units_and_scaling():
    A, B = design_all(PlantParams()).A, design_all(PlantParams()).B
    T = np.diag([1e-3, 1e3, 1e-2, 1e4])  # angles in mrad / krad, rates alike
    for At, Bt in ((A, B), (T @ A @ np.linalg.inv(T), T @ B), (A, 1e-9 * B), (1e3 * A, 1e3 * B)):
        assert controllable(At, Bt)
    assert not controllable(A, np.zeros((4, 1)))
    # a plant with a mode the input cannot reach: two identical decoupled integrators
    assert not controllable(np.zeros((2, 2)), np.array([[1.0], [1.0]]))
    assert not controllable(np.diag([-1.0, -1.0]), np.array([[1.0], [2.0]]))
    assert controllable(np.diag([-1.0, -2.0]), np.array([[1.0], [2.0]]))


def test_every_public_name_of_the_design_package_resolves_to_its_submodules_object() -> None:
    """The package loads its names on first use (PEP 562): each one must be there, and be
    the submodule's own object (not a copy), and an unknown name an AttributeError."""
    import importlib

    import rip_dash.design as design

    for name in design.__all__:
        value = getattr(design, name)
        home = importlib.import_module(getattr(value, "__module__", None) or "rip_dash.design")
        if callable(value) and home.__name__.startswith("rip_dash.design"):
            assert getattr(home, name) is value, name
    assert set(design.__all__) <= set(dir(design))
    with pytest.raises(AttributeError, match="no_such_design"):
        design.no_such_design  # noqa: B018


# --- the numpy-only CARE (rip_dash.design.numeric.solve_care) ---------------------------------
# The command line's designs import no scipy.linalg (0.41 s); solve_care must give scipy's and
# python-control's answer. P is compared normwise (max |dP| / max |P|): both solvers are
# backward stable, so they differ by about cond(CARE) eps; on the presets, over six decades of
# # weights, that measured 5e-12 at most, hence 1e-9. Our residual must be the rounding's.

CARE_WEIGHTS = [(6, 1, 1, 0), (1, 1, 1, 1), (1e4, 1e-4, 0, 0), (0.01, 100, 0, 5)]


def care_residual(A, B, Q, R, P) -> float:
    """``max |A^T P + P A - P B R^-1 B^T P + Q|`` relative to its terms' size."""
    PBR = P @ B @ np.linalg.solve(R, B.T) @ P
    res = A.T @ P + P @ A - PBR + Q
    return float(np.abs(res).max() / (2 * np.abs(A.T @ P).max() + np.abs(PBR).max() + np.abs(Q).max()))


@pytest.mark.parametrize("preset", ["paper", "paper-pid", "qube-servo-2", "rotpen-srv02"])
@pytest.mark.parametrize("q", CARE_WEIGHTS)
def test_numpy_care_equals_scipy_and_python_control_on_every_preset(preset, q):
    from rip_dash.design.numeric import solve_care

    A, B = linearize(load_preset(preset))
    Q, R = np.diag(q).astype(float), np.array([[0.5]])
    P = solve_care(A, B, Q, R)
    assert P is not None  # no fallback to scipy on the presets
    P_ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max())
    assert care_residual(A, B, Q, R, P) < 1e-13
    np.testing.assert_array_equal(P, P.T)
    K_ref, _, _ = ct.lqr(A, B, Q, R)
    sf = lqr(A, B, Q, R)
    np.testing.assert_allclose(sf.K, np.ravel(K_ref), rtol=0, atol=1e-9 * np.abs(K_ref).max())
    assert np.max(sf.poles.real) < 0


def test_numpy_care_equals_scipy_on_random_stabilisable_systems():
    """30 random systems (2-6 states, 1-2 inputs, full Q, random R > 0: controllable and
    observable with probability 1). Their CAREs are worse conditioned than the presets':
    the two solvers differ by up to 3e-10 (measured, 200 systems), hence 1e-8."""
    from rip_dash.design.numeric import solve_care

    rng = np.random.default_rng(14)
    for _ in range(30):
        n, m = int(rng.integers(2, 7)), int(rng.integers(1, 3))
        A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, m)), rng.standard_normal((n, n))
        Rm = rng.standard_normal((m, m))
        Q, R = C.T @ C, Rm @ Rm.T + 0.1 * np.eye(m)
        P = solve_care(A, B, Q, R)
        assert P is not None
        P_ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
        np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-8 * np.abs(P_ref).max())
        assert care_residual(A, B, Q, R, P) < 1e-13


def test_numpy_care_returns_none_where_there_is_no_stabilising_solution(designs):
    """Then :func:`care` falls back on the Schur method, which raises the DesignError."""
    from rip_dash.design.numeric import solve_care

    A, B, R = designs.A, designs.B, np.eye(1)
    assert solve_care(A, np.zeros((4, 1)), np.eye(4), R) is None  # B = 0: not stabilisable
    assert solve_care(A, B, np.zeros((4, 4)), R) is None  # the arm's integrator unweighted


def test_the_schur_fallback_gives_the_numpy_cares_answer(designs):
    from rip_dash.design.statefbk import care, care_schur

    Q, R = np.diag([6.0, 1.0, 1.0, 0.0]), np.array([[1.0]])
    P = care(designs.A, designs.B, Q, R)
    P_schur = care_schur(designs.A, designs.B, Q, R)
    np.testing.assert_allclose(P_schur, P, rtol=0, atol=1e-11 * np.abs(P).max())
    # the arm integrator's gain is sqrt(q_theta / R) exactly; the Newton-refined P is within 2e-14
    K = np.linalg.solve(R, designs.B.T @ P).ravel()
    assert abs(K[0] + math.sqrt(6.0)) < 1e-13 * math.sqrt(6.0)
