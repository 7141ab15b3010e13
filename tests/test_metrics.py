"""Table 1 metrics on responses with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from rip_dash.plant.model import linearize
from rip_dash.results.metrics import PAPER_TABLE1, step_metrics, table1
from rip_dash.sim.simulate import SimSpec, simulate

ZETA, WN = 0.5, 10.0
WD = WN * math.sqrt(1 - ZETA**2)


def second_order_step(t):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    phi = math.acos(ZETA)
    return 1 - np.exp(-ZETA * WN * t) * np.sin(WD * t + phi) / math.sqrt(1 - ZETA**2)


@pytest.fixture(scope="module")
def t():
    return np.linspace(0, 5, 500_001)  # 10 us grid: interpolation errors below 1e-6 s


def test_second_order_step_response_has_the_textbook_metrics(t):
    m = step_metrics(t, second_order_step(t), reference=1.0)
    # overshoot: exp(-pi zeta / sqrt(1 - zeta^2)) = 16.303 %
    assert m.overshoot == pytest.approx(100 * math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2)), abs=1e-6)
    # rise time 10 -> 90 %: solve the analytic response for each level
    t10 = brentq(lambda s: second_order_step(s) - 0.1, 0, math.pi / WD)
    t90 = brentq(lambda s: second_order_step(s) - 0.9, 0, math.pi / WD)
    assert m.rise_time == pytest.approx(t90 - t10, abs=1e-5)
    # 2 % settling: the last time |y - 1| = 0.02, found from the analytic response
    ts = max(s for s in t[::50] if abs(second_order_step(s) - 1) > 0.02)
    last = brentq(lambda s: abs(second_order_step(s) - 1) - 0.02, ts, ts + 0.0005)
    assert m.settling_time == pytest.approx(last, abs=2e-5)
    assert m.ss_error == pytest.approx(0.0, abs=1e-6)


def test_first_order_response(t):
    tau = 0.2
    y = 1 - np.exp(-t / tau)
    m = step_metrics(t, y, reference=1.0)
    assert m.rise_time == pytest.approx(tau * math.log(9), rel=1e-5)
    assert m.settling_time == pytest.approx(tau * math.log(50), rel=1e-4)
    assert m.overshoot == pytest.approx(0.0, abs=1e-6)  # the 5 % tail mean sits 1e-11 below 1


def test_regulation_from_an_initial_offset_mirrors_the_step(t):
    """alpha released from 5 deg: the same shape as a step from 5 to 0."""
    y = 5 * (1 - second_order_step(t))
    m = step_metrics(t, y)
    ref = step_metrics(t, second_order_step(t), reference=1.0)
    assert m.rise_time == pytest.approx(ref.rise_time, rel=1e-9)
    assert m.settling_time == pytest.approx(ref.settling_time, rel=1e-9)
    assert m.overshoot == pytest.approx(ref.overshoot, rel=1e-9)


def test_steady_state_error_and_excursion():
    t = np.linspace(0, 10, 10001)
    m = step_metrics(t, 0.95 * (1 - np.exp(-t)), reference=1.0)
    assert m.ss_error == pytest.approx(0.05, abs=1e-4)
    # an excursion that returns to zero: amplitude is the peak, overshoot the opposite swing.
    # y = exp(-t) sin(2t) peaks where tan(2t) = 2, t1 = atan(2)/2, at exp(-t1) 2/sqrt(5), and
    # swings back half a period later to -exp(-t1 - pi/2) 2/sqrt(5): overshoot exp(-pi/2)
    # = 20.79 %, less the small tail mean y_ss (about 3e-5) taken as the final value
    y = np.exp(-t) * np.sin(2 * t)
    m = step_metrics(t, y)
    t1 = math.atan(2) / 2
    y_peak, y_back = math.exp(-t1) * 2 / math.sqrt(5), -math.exp(-t1 - math.pi / 2) * 2 / math.sqrt(5)
    y_ss = float(np.mean(y[-math.ceil(0.05 * t.size) :]))  # the mean of the last 5 % of the samples
    assert m.peak == pytest.approx(y_peak, rel=1e-6)  # a 1 ms grid misses the peak by ~1e-7
    assert m.overshoot == pytest.approx(100 * (y_ss - y_back) / (y_peak - y_ss), abs=1e-4)
    assert m.overshoot == pytest.approx(100 * math.exp(-math.pi / 2), abs=0.05)
    # rise time: 10 % to 90 % of the way to the first peak, solved on the analytic response
    t10 = brentq(lambda s: math.exp(-s) * math.sin(2 * s) - y_ss - 0.1 * (y_peak - y_ss), 0, t1)
    t90 = brentq(lambda s: math.exp(-s) * math.sin(2 * s) - y_ss - 0.9 * (y_peak - y_ss), 0, t1)
    assert m.rise_time == pytest.approx(t90 - t10, abs=1e-5)  # linear interpolation on a 1 ms grid


def linear_lqr_alpha_deg(designs, x0, n: int, dt: float) -> np.ndarray:
    """alpha [deg] of the linearised plant (rip_dash.plant.model.linearize, ZOH at dt) under u = -K x."""
    A, B = linearize(designs.params)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * dt)
    Acl = E[:4, :4] - E[:4, 4:] @ designs.lqr.K.reshape(1, 4)
    x, out = np.array(x0, dtype=float), []
    for _ in range(n):
        out.append(x[1])
        x = Acl @ x
    return np.degrees(out)


def test_table1_of_a_balancing_run(designs):
    """Released from 5 deg, the nonlinear run's metrics are those of the linear sampled loop.

    The reference is independent of the simulator: the linearised plant under the same
    1 kHz LQR, by matrix exponential. Measured: rise 0.0828 s against 0.0831 s (0.4 %),
    settling 1.587 s against 1.584 s, overshoot 34.1 % against 33.7 % (1 %); the rest is the
    nonlinearity at 5 deg (sin and cos of 5 deg are 0.1 % and 0.4 % off their linearisations).
    """
    run = simulate(designs, SimSpec(controller="lqr", duration=6))
    tab = table1(run)
    assert set(tab.to_dict()) == {"alpha", "theta", "peak_voltage", "catch_time"}
    assert tab.catch_time == 0.0
    assert np.max(np.abs(run.u)) < designs.params.Vmax  # unsaturated, as the linear loop assumes
    lin = step_metrics(run.t, linear_lqr_alpha_deg(designs, run.spec.x0, run.t.size, run.spec.dt))
    assert tab.alpha.rise_time == pytest.approx(lin.rise_time, rel=0.01)
    assert tab.alpha.settling_time == pytest.approx(lin.settling_time, abs=0.01)
    assert tab.alpha.overshoot == pytest.approx(lin.overshoot, rel=0.03)
    assert abs(tab.alpha.ss_error) < 1e-3
    # the largest |V| is the first sample's, |K_alpha alpha0|, with the paper's printed LQR gain
    # (section III-A-2: K_alpha = 27.5815 V/rad) and alpha0 = 5 deg: 2.4070 V
    assert run.spec.x0 == (0.0, math.radians(5), 0.0, 0.0)
    assert tab.peak_voltage == pytest.approx(27.5815 * math.radians(5), rel=5e-4)


def test_table1_of_a_swingup_run_starts_at_the_catch(designs):
    run = simulate(designs, SimSpec(controller="lqr", swingup=True, duration=12, x0=(0, math.pi, 0, 0)))
    tab = table1(run)
    assert tab.catch_time == pytest.approx(run.catch_times[0])
    assert tab.alpha.peak <= 25.0  # only the balance phase counts


def test_paper_table1_agrees_with_the_papers_own_text():
    """PAPER_TABLE1 against what the paper states elsewhere (Kumar & Rao, ../shared/seed/rip-paper.md),
    not against a retyping of the table: a swapped row or a mistyped digit breaks one of these.

    - section C, "Controller specification: Mp < 5 %, Settling Time < 0.5 sec": the PID row meets it;
    - section V, "the LQR controller is also faster than the FSF controller": in rise and settling;
    - every row rises before it settles, and each overshoot cell is a printed range "a to b".
    """
    assert set(PAPER_TABLE1) == {"fsf", "lqr", "pid"}
    for row in PAPER_TABLE1.values():
        assert set(row) == {"rise_time", "settling_time", "overshoot", "ss_error"}
        assert 0 < row["rise_time"] < row["settling_time"]
        low, high = (float(v) for v in str(row["overshoot"]).split(" to "))
        assert isinstance(row["ss_error"], float) and math.isfinite(low + high)
    assert PAPER_TABLE1["pid"]["settling_time"] < 0.5
    for key in ("rise_time", "settling_time"):
        assert PAPER_TABLE1["lqr"][key] < PAPER_TABLE1["fsf"][key], key


@pytest.mark.parametrize("alpha0_deg", [1.0, 3.0, 5.0])
def test_the_papers_pid_rise_time_is_reproduced(designs_pid, alpha0_deg):
    """The one Table 1 cell a simulation reproduces: the section-C PID on the section-C plant rises
    in 0.0403-0.0406 s from 1 to 5 deg (a rise time does not depend on the small initial angle the
    paper does not state), printed 0.04. It also meets the section-C spec the printed 0.491 s meets,
    settling in 0.438-0.439 s (< 0.5 s). The FSF and LQR rows are not reproduced (metrics.py)."""
    run = simulate(designs_pid, SimSpec(controller="pid", duration=6, x0=(0, math.radians(alpha0_deg), 0, 0)))
    alpha = table1(run).alpha
    assert round(alpha.rise_time, 2) == PAPER_TABLE1["pid"]["rise_time"]
    assert alpha.settling_time < 0.5


def test_the_papers_q_comparison_is_reproduced(paper):
    """Section III-A-2: of Q1..Q4, Q1 settles theta fastest, and Q2 has less alpha overshoot
    and a shorter alpha settling time than Q1 (released from alpha = 5 deg, paper model).

    Measured: theta settling 2.315 s (Q1), 5.093 (Q2), 2.317 (Q3), 2.503 (Q4); alpha
    overshoot 34.1 % (Q1) against 25.6 % (Q2), settling 1.587 s against 0.855 s.
    """
    from rip_dash.design import DesignSpec, design_all

    cases = {"Q1": (6, 1, 1, 0), "Q2": (1, 1, 1, 1), "Q3": (6, 10, 1, 0), "Q4": (5, 20, 1, 0)}
    tab = {
        name: table1(simulate(design_all(paper, DesignSpec(q=q)), SimSpec(controller="lqr", duration=10)))
        for name, q in cases.items()
    }
    q1 = tab["Q1"]
    assert all(q1.theta.settling_time < t.theta.settling_time for n, t in tab.items() if n != "Q1")
    assert tab["Q2"].alpha.overshoot < q1.alpha.overshoot
    assert tab["Q2"].alpha.settling_time < q1.alpha.settling_time


def test_malformed_signals_are_metrics_errors():
    from rip_dash.results.metrics import MetricsError

    for t, y in ((np.arange(5.0), np.arange(4.0)), (np.zeros((3, 2)), np.zeros((3, 2))), (["a"], [1.0])):
        with pytest.raises(MetricsError, match="t and y must"):
            step_metrics(t, y)
