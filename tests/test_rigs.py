"""Real rigs: the Quanser presets, Coulomb friction with stiction on the arm, swing-up on every preset."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rip_dash.design import DesignSpec, default_design, design_all
from rip_dash.plant.model import PlantCoefficients, holding_torque, rk4_step, stick_slip_step
from rip_dash.plant.params import (
    PARAM_INFO,
    PRESETS,
    ParamError,
    PlantParams,
    load_preset,
    preset_info,
    suggested_range,
)
from rip_dash.sim.simulate import SimSpec, simulate, simulate_plant

RIGS = ("rotpen-srv02", "qube-servo-2")
H = 1e-3  # the simulator's default step [s]


# --- presets ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", RIGS)
def test_rig_presets_cite_their_sources(name):
    info = preset_info(name)
    assert info.name == name and info.description
    assert info.source, "a rig preset must say where its values come from"
    for src in info.source:
        assert {"title", "document", "section", "gives"} <= set(src) and all(src.values())


def test_rotpen_srv02_values_follow_quanser_config_scripts():
    """config_servo.m (HIGH gear, no tachometer, ROTPEN load) and config_sp.m (MEDIUM_12IN)."""
    p = load_preset("rotpen-srv02")
    assert (p.Rm, p.Kt, p.Km, p.Kg) == (2.6, 7.68e-3, 7.68e-3, 70.0)
    assert p.eta == pytest.approx(0.90 * 0.69, rel=1e-12)  # eta_g eta_m: K1 = eta_g Kg eta_m kt / Rm
    inch = 0.0254
    gears = (
        0.005 * (0.25 * inch) ** 2 / 2 + 2 * 0.030 * (0.75 * inch) ** 2 / 2 + 0.083 * (1.25 * inch) ** 2 / 2
    )
    assert p.Jeq == pytest.approx(70**2 * 3.9e-7 * 0.90 + gears + 0.0015, rel=1e-6)
    assert p.r == pytest.approx(8.5 * inch) and p.L == pytest.approx(13.25 * inch)
    assert p.lp == pytest.approx(6.125 * inch) and p.m == 0.127
    assert p.Jp == pytest.approx(p.m * p.L**2 / 12, rel=1e-5)  # about the centre of mass
    assert p.Bp == p.Beq == 0.0024 and p.Vmax == 10.0
    assert preset_info("rotpen-srv02").encoder_counts == 4096


def test_qube_servo_2_values_follow_the_courseware_and_manual():
    p = load_preset("qube-servo-2")
    assert (p.Rm, p.Kt, p.Km, p.Kg, p.eta) == (8.4, 0.042, 0.042, 1.0, 1.0)
    rotor, hub, arm = 4.0e-6, 0.0106 * 0.0111**2 / 2, 0.095 * 0.085**2 / 3  # arm pivoted at its end
    assert p.Jeq == pytest.approx(rotor + hub + arm, rel=1e-5)
    assert (p.r, p.L, p.m, p.Beq, p.Bp) == (0.085, 0.129, 0.024, 0.0015, 0.0005)
    assert p.lp is None and p.Jp is None  # the courseware's uniform rod
    assert p.Vmax == 15.0  # the amplifier's maximum (docs/model.md §5.3)
    assert preset_info("qube-servo-2").encoder_counts == 2048


def test_paper_presets_keep_their_encoders_and_have_no_new_effects():
    for name in ("paper", "paper-pid"):
        info = preset_info(name)
        assert info.encoder_counts == 4096
        assert (info.params.lp, info.params.Jp, info.params.Bp, info.params.Tc) == (None, None, 0.0, 0.0)


def test_absent_lp_and_jp_are_the_uniform_rod_bit_for_bit(paper):
    rod = paper.replace(lp=paper.L / 2, Jp=paper.m * paper.L**2 / 12)
    assert (paper.l_com, paper.J_com) == (rod.lp, rod.Jp)
    assert paper.b == rod.b and paper.d == rod.d
    assert paper.c == pytest.approx(rod.c, rel=1e-15)
    assert paper.c == paper.m * paper.L**2 / 3  # the paper's expression itself
    assert PlantParams.from_dict(paper.to_dict()) == paper and "lp" not in paper.to_dict()
    assert PlantParams.from_dict(rod.to_dict()) == rod


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"lp": -0.1}, "lp"),
        ({"lp": 0.0}, "lp"),
        ({"lp": 0.5}, "must lie on the pendulum"),
        ({"Jp": -1e-4}, "Jp"),
        ({"Jp": math.nan}, "Jp"),
        ({"Bp": -0.001}, "Bp"),
        ({"Tc": math.inf}, "Tc"),
        ({"Tc": "x"}, "Tc"),
    ],
)
def test_bad_model_effects_name_the_parameter(change, match, paper):
    with pytest.raises(ParamError, match=match):
        paper.replace(**change)


@pytest.mark.parametrize("name", PRESETS)
def test_suggested_ranges_cover_every_preset_value(name):
    p = load_preset(name)
    for key, (_, _, lo_ok, hi_ok, _) in PARAM_INFO.items():
        lo, hi = suggested_range(p, key)
        assert lo_ok <= lo < hi <= hi_ok, key
        value = {"lp": p.l_com, "Jp": p.J_com}.get(key, getattr(p, key))
        assert lo <= value <= hi, key
    assert suggested_range(p, "Tc")[1] >= p.K1 * p.Vmax / 5 * 0.999  # friction up to a fifth of stall


# --- Coulomb friction with stiction (Karnopp), docs/model.md §3.1 ----------------------


def step_many(params: PlantParams, x0, volts, Tc: float):
    """Step stick_slip_step with the voltage volts[k] at step k; returns the states (n + 1, 4)."""
    pc = PlantCoefficients.of(params)
    th, al, thd, ald = x0
    s, co = math.sin(al), math.cos(al)
    X = [(th, al, thd, ald)]
    for V in volts:
        dth, dal, s, co, thd, ald = stick_slip_step(0, thd, ald, s, co, float(V), H, pc, Tc)
        th, al = th + dth, al + dal
        X.append((th, al, thd, ald))
    return np.array(X)


HANG = (0.0, math.pi, 0.0, 0.0)


def max_reaction(params: PlantParams, X: np.ndarray) -> float:
    """The largest torque the pendulum alone puts on a held arm along ``X`` [N m]."""
    pc = PlantCoefficients.of(params)
    return max(abs(holding_torque(math.sin(al), math.cos(al), ald, 0.0, pc)) for al, ald in X[:, 1::2])


def test_stick_a_torque_below_tc_never_moves_the_arm(paper):
    Tc = 0.2
    V = 0.7 * Tc / paper.K1  # 70 % of the break-away torque, both signs, with the pendulum swinging
    X = step_many(paper, (0.3, math.pi - 0.2, 0.0, 0.0), np.r_[np.full(1000, V), np.full(1000, -V)], Tc)
    assert 0.7 * Tc + max_reaction(paper, X) < Tc  # so the whole torque on the arm stays below Tc
    assert np.all(X[:, 2] == 0.0) and np.all(X[:, 0] == 0.3)  # exactly still
    assert np.ptp(X[:, 1]) > 0.3  # while the pendulum swings, on a fixed pivot


def test_slip_above_tc_is_the_motor_torque_less_tc(paper):
    """While slipping forwards, friction is exactly the torque -Tc: the same step as without friction."""
    Tc, V = 0.05, 2.0
    paper = paper.replace(Beq=0.0, Km=1e-6)  # p = Beq + K2 ~ 1e-5 N m s/rad: the torque is K1 V - Tc alone
    pc = PlantCoefficients.of(paper)
    X = step_many(paper, HANG, np.full(300, V), Tc)
    th, al, thd, ald = HANG
    s, co = math.sin(al), math.cos(al)
    for k in range(300):
        dth, dal, s, co, thd, ald = rk4_step(0, thd, ald, s, co, paper.K1 * V - Tc, H, pc)
        th, al = th + dth, al + dal
        np.testing.assert_allclose(X[k + 1], [th, al, thd, ald], rtol=1e-13, atol=1e-15)
    # small-angle check: from rest with the pendulum hanging (cos al = -1, sin al = 0),
    # th'' = (K1 V - Tc) c / (a c - b^2); after 5 ms the pendulum has turned 5e-4 rad, whose
    # restoring torque changes th'' by (w0 t)^2 / 6 ~ 2e-4
    acc = (paper.K1 * V - Tc) * paper.c / paper.e
    assert X[5, 2] / (5 * H) == pytest.approx(acc, rel=1e-3)


def test_break_away_happens_within_one_step_of_the_torque_crossing_tc(paper):
    Tc = 0.05
    volts = np.linspace(0.0, 2.0 * Tc / paper.K1, 2001)  # a slow ramp through Tc
    X = step_many(paper, HANG, volts, Tc)
    first_move = int(np.argmax(X[1:, 2] != 0.0))  # the step whose voltage first moved the arm
    first_above = int(np.argmax(paper.K1 * volts > Tc))
    assert first_move == first_above
    assert np.all(X[: first_move + 1, 2] == 0.0) and np.all(X[first_move + 1 :, 2] > 0.0)


@pytest.mark.parametrize("model", ["paper", "full"])
def test_a_spinning_arm_comes_to_rest_and_stays_without_chatter(model, paper):
    params = paper.replace(Tc=0.3)
    r = simulate_plant(
        params, SimSpec(controller="none", model=model, x0=(0.0, math.pi, 6.0, 0.0), duration=5.0)
    )
    thd = r.x[:, 2]
    stop = int(np.argmax(thd == 0.0))
    assert 0 < stop and r.t[stop] < 0.5  # a = 9.3e-3 kg m^2 against Tc + p th': about 0.15 s
    assert max_reaction(params, r.x[stop:]) < params.Tc  # the swinging pendulum cannot break it loose
    assert np.all(thd[stop:] == 0.0)  # so it stays exactly at rest, no creep
    assert np.count_nonzero(np.diff(np.sign(thd[:stop])) != 0) == 0  # no sign change: no chatter
    assert np.ptp(r.x[stop:, 1]) > 0.01  # while the pendulum still swings on the held arm


def test_a_pendulum_reaction_above_tc_breaks_the_arm_loose_again(paper):
    """The converse: with Tc below the swinging pendulum's reaction the arm sticks and slips in turn."""
    params = paper.replace(Tc=0.1)
    r = simulate_plant(params, SimSpec(controller="none", x0=(0.0, math.pi, 6.0, 0.0), duration=5.0))
    stuck = r.x[:, 2] == 0.0
    assert stuck.any() and not stuck[-1000:].all()
    assert max_reaction(params, r.x) > params.Tc


def test_the_kernel_steps_exactly_as_the_model(paper):
    """The simulator passes Tc and Bp to the same stick/slip step (the record's plumbing)."""
    params = paper.replace(Tc=0.03, Bp=0.002, lp=0.2, Jp=3e-4)
    x0 = (0.0, math.pi - 1.0, 3.0, 0.0)
    r = simulate_plant(params, SimSpec(controller="none", x0=x0, duration=2.0))
    X = step_many(params, x0, np.zeros(2000), params.Tc)
    np.testing.assert_allclose(r.x, X, rtol=1e-12, atol=1e-12)
    assert np.any(r.x[:, 2] == 0.0) and np.any(r.x[:, 2] != 0.0)  # it both slipped and stuck


def test_holding_torque_is_the_pendulum_reaction_plus_the_motor(paper):
    pc = PlantCoefficients.of(paper)
    al, ald, V = 2.0, 1.5, 3.0
    s, co = math.sin(al), math.cos(al)
    aldd = paper.d * s / paper.c  # the pendulum on a fixed pivot (Bp = 0)
    expected = paper.K1 * V + paper.b * co * aldd - paper.b * s * ald**2
    assert holding_torque(s, co, ald, V, pc) == pytest.approx(expected, rel=1e-14)


# --- swing-up defaults on every preset ---------------------------------------------------


def test_default_design_is_the_papers_on_the_paper_preset(paper):
    assert default_design(paper) == DesignSpec()
    assert design_all(paper).spec == DesignSpec()


@pytest.mark.parametrize("name", RIGS)
def test_default_design_scales_the_swing_up_to_the_plant(name):
    p = load_preset(name)
    s = default_design(p)
    assert s.energy_target < 2 * p.d  # below the energy from hanging to upright
    assert s.accel_max > p.d / p.b  # the arm tip beats g
    assert (s.omega0, s.q, s.R) == (DesignSpec().omega0, DesignSpec().q, DesignSpec().R)


SWING_STARTS = {
    "rotpen-srv02": [
        (0.0, math.pi, 0.0, 0.0),
        (0.5, math.pi - 0.3, 0.0, 0.0),
        (-1.0, math.pi + 0.2, 1.0, -1.0),
    ],
    "qube-servo-2": [
        (0.0, math.pi, 0.0, 0.0),
        (0.5, math.pi - 0.3, 0.0, 0.0),
        (-1.0, math.pi + 0.2, 1.0, -1.0),
    ],
}


@pytest.mark.slow
@pytest.mark.parametrize("model", ["paper", "full"])
@pytest.mark.parametrize("name", RIGS)
def test_lqr_swings_up_catches_within_10_s_and_holds_on_every_rig(name, model):
    p = load_preset(name)
    d = design_all(p)
    for x0 in SWING_STARTS[name]:
        r = simulate(d, SimSpec(controller="lqr", swingup=True, model=model, x0=x0, duration=15.0))
        assert r.status == "ok"
        assert len(r.catch_times) == 1 and r.catch_times[0] < 10.0, (x0, r.catch_times)
        assert r.balanced  # held from the catch to the end, never dropped
        alpha = np.abs((r.x[:, 1] + math.pi) % (2 * math.pi) - math.pi)
        assert np.max(alpha[r.t > r.catch_times[0] + 3.0]) < math.radians(2.0)  # settled upright
        assert np.max(np.abs(r.u)) <= p.Vmax


# --- the command line ------------------------------------------------------------------


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from rip_dash.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("name", RIGS)
def test_cli_designs_and_swings_up_each_rig(capsys, name):
    rc, out, err = cli(capsys, "design", "--preset", name, "--json")
    assert rc == 0, err
    data = json.loads(out)
    p = load_preset(name)
    assert data["params"] == p.to_dict()
    assert data["design"] == default_design(p).to_dict()  # the preset's own swing-up defaults
    rc, out, err = cli(
        capsys, "simulate", "--preset", name, "--controller", "lqr", "--swingup", "--x0", f"0,{math.pi},0,0",
        "--duration", "12",
    )  # fmt: skip
    assert rc == 0, err
    assert "balanced at the end" in out


@pytest.mark.parametrize(
    ("setting", "match"),
    [
        ("lp=-0.1", "parameter lp"),
        ("lp=0.5", "must lie on the pendulum"),
        ("Jp=nan", "Jp"),
        ("Bp=-1e-3", "parameter Bp"),
        ("Tc=abc", "Tc"),
    ],
)
def test_cli_rejects_bad_model_effects_in_one_line(capsys, setting, match):
    rc, out, err = cli(capsys, "design", "--preset", "rotpen-srv02", "--set", setting)
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and match in err and "Traceback" not in err


def test_cli_sets_the_model_effects(capsys):
    rc, out, err = cli(capsys, "design", "--set", "lp=0.2", "--set", "Jp=3e-4", "--set", "Bp=0.002", "--json")
    assert rc == 0, err
    data = json.loads(out)
    p = PlantParams(lp=0.2, Jp=3e-4, Bp=0.002)
    assert (data["params"]["lp"], data["params"]["Jp"], data["params"]["Bp"]) == (0.2, 3e-4, 0.002)
    np.testing.assert_allclose(data["lqr"]["K"], design_all(p, DesignSpec()).lqr.K, rtol=1e-12)
