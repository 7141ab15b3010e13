"""Table 1 metrics on responses with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rip_dash.metrics import PAPER_TABLE1, step_metrics, table1
from rip_dash.simulate import SimSpec, simulate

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
    # an excursion that returns to zero: amplitude is the peak, overshoot the opposite swing
    y = np.exp(-t) * np.sin(2 * t)
    m = step_metrics(t, y)
    assert m.peak == pytest.approx(np.max(np.abs(y)))
    assert 0 < m.overshoot < 100
    assert m.rise_time < 0.5


def test_table1_of_a_balancing_run(designs):
    run = simulate(designs, SimSpec(controller="lqr", duration=6))
    tab = table1(run).to_dict()
    assert set(tab) == {"alpha", "theta", "peak_voltage", "catch_time"}
    assert tab["catch_time"] == 0.0
    assert 0 < tab["alpha"]["rise_time"] < tab["alpha"]["settling_time"] < 3
    assert abs(tab["alpha"]["ss_error"]) < 1e-3
    assert tab["peak_voltage"] == pytest.approx(np.max(np.abs(run.u)))


def test_table1_of_a_swingup_run_starts_at_the_catch(designs):
    run = simulate(designs, SimSpec(controller="lqr", swingup=True, duration=12, x0=(0, math.pi, 0, 0)))
    tab = table1(run)
    assert tab.catch_time == pytest.approx(run.catch_times[0])
    assert tab.alpha.peak <= 25.0  # only the balance phase counts


def test_paper_table1_is_kept_as_printed():
    assert PAPER_TABLE1["fsf"]["rise_time"] == 0.16 and PAPER_TABLE1["fsf"]["settling_time"] == 1.24
    assert PAPER_TABLE1["lqr"]["settling_time"] == 0.39 and PAPER_TABLE1["lqr"]["ss_error"] == -0.0003
    assert PAPER_TABLE1["pid"]["rise_time"] == 0.04 and PAPER_TABLE1["pid"]["settling_time"] == 0.491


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
