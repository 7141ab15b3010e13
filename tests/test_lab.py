"""The lab engine (rip_dash.lab) and its command line: expressions, checking, grading, compare."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from rip_dash.lab.expr import EvalError, ExprError, compile_expr
from rip_dash.lab.grade import expected_answers, grade, step_tables
from rip_dash.lab.model import MAX_BYTES, LabError, load_lab, parse_lab, shipped_labs
from rip_dash.lab.results import LabInputError, step_specs

ROOT = Path(__file__).resolve().parent.parent
TABLE = {
    "lqr": {"K": (-2.45, 27.58, -2.55, 3.92), "poles": (-30.6, complex(-4.5, 17.4), complex(-4.5, -17.4))},
    "metrics": {"fsf": {"a": 1.2}, "lqr": {"a": 1.6}, "pid": {"a": 0.6}},
}


def run_cli(*argv: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "rip_dash", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        input=stdin,
    )


# --- the expression language ---------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("__import__('os')", "call to __import__"),
        ("().__class__", "'__class__'"),
        ("lqr.__class__.__bases__", "'__bases__'"),
        ("open('x')", "call to open"),
        ("eval('1')", "call to eval"),
        ("lambda: 1", "lambda"),
        ("[x for x in lqr.K]", "comprehension"),
        ("lqr._x", "'_x'"),
        ("_secret", "'_secret'"),
        ("lqr.K[1:2]", "index must be a whole-number literal"),
        ("lqr.K[lqr.K[0]]", "index must be a whole-number literal"),
        ("lqr.K[1.0]", "index must be a whole-number literal"),
        ("1 < 2", "comparison"),
        ("a and b", "and/or"),
        ("1 if a else 2", "if-expression"),
        ("(x := 1)", "assignment"),
        ("f'{a}'", "f-string"),
        ("{1: 2}", "dict"),
        ("7 % 2", "Mod"),
        ("7 // 2", "FloorDiv"),
        ("~1", "Invert"),
        ("lqr.K.copy()", "call to"),
        ("round(1.5, ndigits=1)", "keyword"),
        ("abs", "is a function"),
        ("True", "literal True"),
        ("", "empty"),
        ("1 +", "syntax error"),
        ("x = 1", "syntax error"),
        ("1" + "+1" * 300, "longer than"),
        ("abs(" * 40 + "1" + ")" * 40, "nested too deeply"),
        ("min(" + ",".join(["1"] * 201) + ")", "more than 200 parts"),
        ("-" * 100 + "1", "nested too deeply"),
        ("10**100", None),  # allowed to parse: 10**100 is fine
    ],
)
def test_the_whitelist_refuses_everything_else(text: str, says: str | None) -> None:
    if says is None:
        assert compile_expr(text)(TABLE) == 10**100
        return
    with pytest.raises(ExprError, match=re.escape(says)):
        compile_expr(text)


def test_a_non_string_expression_is_refused() -> None:
    with pytest.raises(ExprError, match="must be a string"):
        compile_expr(3)


@pytest.mark.parametrize("text", ["9**9**9", "2**2000", "10.0**400", "(-10)**301"])
def test_huge_powers_are_refused_at_evaluation_not_computed(text: str) -> None:
    fn = compile_expr(text)
    with pytest.raises(EvalError, match="too large"):
        fn(TABLE)


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("lqr.K[1]", 27.58),
        ("lqr.K[-1]", 3.92),
        ("-lqr.K[0] * 2 + 1", 5.9),
        ("lqr.K[1] / 2 - 1", 12.79),
        ("abs(lqr.K[0])", 2.45),
        ("max(lqr.K[1], 30)", 30),
        ("min(lqr.K)", -2.55),
        ("round(lqr.K[1], 1)", 27.6),
        ("lqr.poles[1].imag", 17.4),
        ("abs(lqr.poles[2])", abs(complex(-4.5, 17.4))),
        ("argmin(metrics.fsf.a, metrics.lqr.a, metrics.pid.a)", 2),
        ("argmax(metrics.fsf.a, metrics.lqr.a, metrics.pid.a)", 1),
        ("argmax(lqr.K)", 1),
        ("argmin(1, 1, 0.5, 0.5)", 2),  # the first on a tie
        ("2 ** -1", 0.5),
        ("'FSF'", "FSF"),
    ],
)
def test_expressions_evaluate_on_a_table(text: str, value: object) -> None:
    got = compile_expr(text)(TABLE)
    assert got == (pytest.approx(value) if not isinstance(value, str) else value)


def test_parse_once_evaluate_many() -> None:
    fn = compile_expr("lqr.K[1] * 2")
    assert fn({"lqr": {"K": (0, 1)}}) == 2
    assert fn({"lqr": {"K": (0, 5)}}) == 10
    assert fn.names == frozenset({"lqr"})


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("nothing", "unknown name 'nothing'"),
        ("lqr.G", "no name 'G'"),
        ("lqr.K[9]", "out of range"),
        ("lqr.K[1].x", "has no attribute"),
        ("lqr[0]", "cannot be indexed"),
        ("lqr.K + 1", "needs numbers"),
        ("1 / 0", "division by zero"),
        ("min()", "of nothing"),
        ("round(1.5, 99)", "digits"),
        ("abs(1, 2)", "abs"),
    ],
)
def test_evaluation_errors_are_typed(text: str, says: str) -> None:
    with pytest.raises(EvalError, match=says):
        compile_expr(text)(TABLE)


# --- lab check -------------------------------------------------------------------------

GOOD = """title = "T"
preset = "paper"

[[step]]
title = "S1"
set = { q = [6, 1, 1, 0], r = 1, scenario = "balance", alpha0_deg = 5 }
show = "Responses"
lock = ["q", "r"]

[[step.question]]
id = "k"
ask = "gain?"
kind = "number"
answer = "lqr.K[1]"
tolerance = "1%"

[[step.question]]
id = "fastest"
ask = "first?"
kind = "choice"
options = ["FSF", "LQR", "PID"]
answer = "argmin(metrics.fsf.alpha_settling, metrics.lqr.alpha_settling, metrics.pid.alpha_settling)"

[[step.question]]
id = "word"
ask = "say"
kind = "text"
answer = "Upright"
"""

BAD = """title = "T"
preset = "nope"
colour = "red"

[[step]]
title = "S1"
set = { q = [6, 1, 1, 0], bogus = 3 }
show = "Nowhere"
lock = ["q", "zz"]
sweep = { kind = "robustness", samples = 9999 }

[[step.question]]
id = "a"
ask = "?"
kind = "number"
answer = "__import__('os')"
tolerance = "x%"

[[step.question]]
id = "a"
ask = "?"
kind = "choice"
options = ["A", "B"]
answer = "5"

[[step.question]]
id = "c"
ask = "?"
kind = "weird"
answer = "lqr.K[1]"

[[step.question]]
id = "d"
ask = "?"
kind = "choice"
options = ["A", "B"]
answer = "argmin(1, 2, 3)"

[[step.question]]
id = "e"
kind = "number"
tolerance = -1
"""


def test_a_good_lab_parses() -> None:
    lab = parse_lab(GOOD, "good.toml")
    assert lab.title == "T" and lab.preset == "paper" and len(lab.steps) == 1
    step = lab.steps[0]
    assert step.show == "Responses" and step.lock == ("q", "R")  # the CLI's r is the LQR's R
    assert [q.id for q in step.questions] == ["k", "fastest", "word"]
    assert step.questions[0].relative and step.questions[0].tolerance == pytest.approx(0.01)
    assert lab.reveal == 2  # the default


def test_every_error_is_reported_with_its_line() -> None:
    with pytest.raises(LabError) as info:
        parse_lab(BAD, "bad.toml")
    got = [(i.line, i.message) for i in info.value.issues]
    expected = [
        (2, "unknown preset 'nope'"),
        (3, "unknown field 'colour'"),
        (7, "unknown set name 'bogus'"),
        (8, "unknown tab 'Nowhere'"),
        (9, "unknown lock name 'zz'"),
        (10, "sweep samples must be a whole number from 1 to 200"),
        (16, "bad answer expression: a call to __import__ is not allowed"),
        (17, "tolerance must be a number or a percentage"),
        (20, "duplicate question id 'a' (first on line 13)"),
        (24, "choice answer 5 is out of range of the 2 options"),
        (29, "kind must be number, choice or text"),
        (37, "picks among 3 values but there are 2 options"),
        (39, "missing field 'ask'"),
        (39, "missing field 'answer'"),
        (42, "tolerance must be a finite number >= 0"),
    ]
    for line, text in expected:
        assert any(g_line == line and text in msg for g_line, msg in got), (line, text, got)
    assert len(got) == len(expected)
    assert all(str(i).startswith(f"bad.toml:{i.line}: ") for i in info.value.issues)
    assert [i.line for i in info.value.issues] == sorted(i.line for i in info.value.issues)


@pytest.mark.parametrize(
    ("text", "line", "says"),
    [
        ('title = "x"\n\n[[step]]\ntitle = \n', 4, "TOML syntax"),
        ('title = "x"\ntitle = "y"\n', 2, "TOML syntax"),
        ('title = "x"\n', 1, "no steps"),
        ('title = "x"\nstep = []\n', 1, "no steps"),
        ("[[step]]\ntitle = 's'\n", 1, "missing field 'title'"),
        ('title = "x"\n[[step]]\ntext = "t"\n', 2, "missing field 'title'"),
        ('title = "x"\nstep = [1]\n', 1, "a step must be a table"),
        ('title = "x"\nreveal = -1\n[[step]]\ntitle = "s"\n', 2, "reveal"),
        ('title = "x"\n[[step]]\ntitle = "s"\nset = { preset = "zzz" }\n', 4, "unknown preset 'zzz'"),
        ('title = "x"\n[[step]]\ntitle = "s"\nset = 3\n', 4, "'set' must be a table"),
        ('title = 7\n[[step]]\ntitle = "s"\n', 1, "'title' must be a string"),
    ],
)
def test_each_error_kind_and_its_line(text: str, line: int, says: str) -> None:
    with pytest.raises(LabError) as info:
        parse_lab(text, "f.toml")
    assert any(i.line == line and says in i.message for i in info.value.issues), info.value.issues


def test_hostile_files_get_a_clear_message(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (10 * 1024 * 1024))
    with pytest.raises(LabError, match=f"larger than {MAX_BYTES}"):
        load_lab(str(big))
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00title")
    with pytest.raises(LabError, match="not a UTF-8"):
        load_lab(str(binary))
    with pytest.raises(LabError, match="cannot read"):
        load_lab(str(tmp_path / "missing.toml"))
    deep = "a = " + "[" * 5000 + "]" * 5000 + "\n"
    with pytest.raises(LabError):
        parse_lab(deep, "deep.toml")
    with pytest.raises(LabError, match="larger than"):
        parse_lab("#" * (MAX_BYTES + 1))


@pytest.mark.parametrize(
    ("compare", "line", "says"),
    [
        ("compare = 3", 4, "'compare' must be a list of tables"),
        ("compare = []", 4, "'compare' must be a list of tables"),
        ("compare = [{ q = [1, 1, 1, 1] }, { zz = 1 }]", 4, "unknown compare name 'zz'"),
        ("compare = [" + ", ".join(["{ R = 1 }"] * 9) + "]", 4, "compare has 9 designs, more than 8"),
    ],
)
def test_bad_compare_lists(compare: str, line: int, says: str) -> None:
    text = f'title = "x"\n[[step]]\ntitle = "s"\n{compare}\n'
    with pytest.raises(LabError) as info:
        parse_lab(text, "c.toml")
    assert [(i.line, says in i.message) for i in info.value.issues] == [(line, True)], info.value.issues


def test_compared_designs_are_each_a_results_table() -> None:
    text = GOOD.replace(
        'show = "Responses"', 'show = "Responses"\ncompare = [{ R = 4 }, { q = [1, 1, 1, 1] }]'
    ).replace('"lqr.K[1]"', '"compare[0].lqr.K[1] - compare[1].lqr.K[1]"')
    lab = parse_lab(text, "c.toml")
    e = expected_answers(lab)
    assert e["k"] == pytest.approx(
        _lqr_gain((6, 1, 1, 0), 4.0)[1] - _lqr_gain((1, 1, 1, 1), 1.0)[1], rel=1e-8
    )
    with pytest.raises(LabError, match="out of range"):
        expected_answers(parse_lab(text.replace("compare[1]", "compare[2]"), "c.toml"))


def test_more_than_50_steps_are_refused() -> None:
    text = 'title = "x"\n' + '[[step]]\ntitle = "s"\n' * 51
    with pytest.raises(LabError, match="51 steps, more than 50"):
        parse_lab(text, "many.toml")


def test_the_step_inputs_take_the_export_and_cli_names() -> None:
    preset, params, design, sim = step_specs(
        "paper", {"q": [5, 20, 1, 0], "r": 2, "duration": 3, "noise": 0.001, "alpha0_deg": 10, "omega0": 12}
    )
    assert preset == "paper" and design.q == (5, 20, 1, 0) and design.R == 2 and design.omega0 == 12
    assert sim.duration == 3 and sim.noise_std == 0.001 and sim.x0[1] == pytest.approx(math.radians(10))
    _, params2, _, sim2 = step_specs("paper", {"preset": "qube-servo-2", "scenario": "swingup"})
    assert sim2.swingup and sim2.counts == 2048 and params2 != params
    _, params3, _, _ = step_specs("paper", {"params": {"m": 0.2}})
    assert params3.m == 0.2
    from rip_dash.lab.results import LabInputError

    for bad in ({"zz": 1}, {"R": -1}, {"scenario": "fly"}, {"params": {"nope": 1}}, {"r": 1, "R": 2}):
        with pytest.raises(LabInputError):
            step_specs("paper", bad)


# --- grading ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_lab():
    return parse_lab(GOOD, "good.toml")


EXPECTED = {"k": 27.5834, "fastest": "PID", "word": "Upright"}


@pytest.mark.parametrize(
    ("answers", "right"),
    [
        ({"k": 27.5834, "fastest": "PID", "word": "Upright"}, {"k", "fastest", "word"}),
        ({"k": 27.5834 * 1.009, "fastest": " pid ", "word": "  UPRIGHT "}, {"k", "fastest", "word"}),
        ({"k": 27.5834 * 1.011, "fastest": "LQR", "word": "upright!"}, set()),
        ({"k": "27.6", "fastest": 2}, {"k", "fastest"}),  # a numeric string; an option's index
        ({"k": 27.5834 * 0.991, "fastest": 1}, {"k"}),
        ({}, set()),
    ],
)
def test_grading_with_tolerances(good_lab, answers: dict, right: set) -> None:
    result = grade(good_lab, answers, EXPECTED)
    assert {r.id for r in result.rows if r.correct} == right
    assert result.score == len(right) and result.of == 3
    assert [(r.id, r.step) for r in result.rows] == [("k", 1), ("fastest", 1), ("word", 1)]


@pytest.mark.parametrize(
    "hostile",
    [
        math.nan,
        math.inf,
        -math.inf,
        "nan",
        "inf",
        "1e309",
        "x" * 10_000,
        "<script>alert(1)</script>",
        None,
        True,
        [27.5834],
        {"a": 1},
        10**400,
        "",
    ],
)
def test_hostile_answers_are_wrong_not_crashes(good_lab, hostile: object) -> None:
    result = grade(good_lab, {"k": hostile, "fastest": hostile, "word": hostile}, EXPECTED)
    assert result.score == 0
    json.dumps([r.to_dict() for r in result.rows])  # every row can be written out


def test_an_absolute_tolerance() -> None:
    lab = parse_lab(GOOD.replace('tolerance = "1%"', "tolerance = 0.5"), "abs.toml")
    assert grade(lab, {"k": 28.08}, EXPECTED).rows[0].correct
    assert not grade(lab, {"k": 28.09}, EXPECTED).rows[0].correct


def test_grading_is_deterministic_and_uses_the_engine(good_lab) -> None:
    expected = expected_answers(good_lab)
    assert expected["k"] == pytest.approx(27.5815, rel=1e-3)  # the paper's printed gain
    assert expected["fastest"] in ("FSF", "LQR", "PID") and expected["word"] == "Upright"
    answers = {"k": 27.6, "fastest": expected["fastest"], "word": "upright"}
    assert grade(good_lab, answers) == grade(good_lab, answers)
    assert grade(good_lab, answers).score == 3


def test_an_answer_that_cannot_be_evaluated_names_its_line() -> None:
    lab = parse_lab(GOOD.replace('"lqr.K[1]"', '"lqr.K[7]"'), "oops.toml")
    with pytest.raises(LabError) as info:
        expected_answers(lab)
    assert [(i.line, "out of range" in i.message) for i in info.value.issues] == [(14, True)]
    lab = parse_lab(GOOD.replace('"lqr.K[1]"', '"nothing.K"'), "oops.toml")
    with pytest.raises(LabError, match=r"oops.toml:14: .*unknown name 'nothing'"):
        expected_answers(lab)
    lab = parse_lab(GOOD.replace('"lqr.K[1]"', '"fsf.poles[1]"'), "c.toml")  # a complex pole
    with pytest.raises(LabError, match=re.escape("c.toml:14: step 1, question 'k': the answer is a complex")):
        expected_answers(lab)
    lab = parse_lab(GOOD.replace('"lqr.K[1]"', '"fsf.poles[1].imag"'), "c.toml")
    assert isinstance(expected_answers(lab)["k"], float) and expected_answers(lab)["k"] != 0
    lab = parse_lab(GOOD.replace("alpha0_deg = 5", "R = -1"), "r.toml")
    with pytest.raises(LabError, match=re.escape("r.toml:4: step 1:")):
        step_tables(lab)


# --- the shipped lab ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper():
    lab = load_lab("paper")
    return lab, expected_answers(lab)


def test_the_shipped_labs(paper) -> None:
    assert "paper" in shipped_labs()
    lab, expected = paper
    assert len(lab.steps) >= 7 and len(expected) == len(lab.questions) >= 15
    result = grade(lab, expected)
    assert result.score == result.of == len(lab.questions)
    wrong = {qid: ("nope" if isinstance(v, str) else v * 1.5 + 1) for qid, v in expected.items()}
    assert grade(lab, wrong).score == 0


def _lqr_gain(q: tuple[float, ...], r: float = 1.0) -> np.ndarray:
    from rip_dash.plant.linearization import linearize
    from rip_dash.plant.params import load_preset

    A, B = linearize(load_preset("paper"))
    P = scipy.linalg.solve_continuous_are(A, B.reshape(4, 1), np.diag(q), np.array([[r]]))
    return (B.reshape(1, 4) @ P / r).ravel()


def test_the_shipped_answers_against_independent_computations(paper) -> None:
    from rip_dash.design import itae_poles
    from rip_dash.plant.linearization import linearize
    from rip_dash.plant.params import load_preset

    lab, e = paper
    A, B = linearize(load_preset("paper"))
    ol = np.linalg.eigvals(A)
    assert e["unstable_pole"] == pytest.approx(max(ol.real), rel=1e-9)
    assert e["n_unstable"] == ["none", "one", "two"][int(np.sum(ol.real > 1e-9))]
    K = np.array(step_tables(lab)[1]["fsf"]["K"])
    cl = np.sort_complex(np.linalg.eigvals(A - np.outer(B, K)))
    assert cl == pytest.approx(np.sort_complex(itae_poles(4, 10.0)), rel=1e-6)
    assert e["fsf_k_alpha"] == K[1]
    assert e["fsf_slowest"] == pytest.approx(max(itae_poles(4, 10.0).real), rel=1e-6)
    assert e["q1_k_alpha"] == pytest.approx(27.5815, rel=2e-4)  # the paper's printed gain
    for name, q in (("q1", (6, 1, 1, 0)), ("q2", (1, 1, 1, 1)), ("q3", (6, 10, 1, 0)), ("q4", (5, 20, 1, 0))):
        assert e[f"{name}_k_alpha"] == pytest.approx(_lqr_gain(q)[1], rel=1e-8)


def test_the_shipped_run_answers_against_direct_runs(paper) -> None:
    from rip_dash.design import default_design, design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.results.metrics import table1
    from rip_dash.sim.simulate import SimSpec, simulate

    _, e = paper
    params = load_preset("paper")
    designs = design_all(params, default_design(params))
    runs = {c: table1(simulate(designs, SimSpec(controller=c))) for c in ("fsf", "lqr", "pid")}
    assert e["q1_theta_settling"] == pytest.approx(runs["lqr"].theta.settling_time, abs=1e-12)
    settle = [runs[c].alpha.settling_time for c in ("fsf", "lqr", "pid")]
    assert e["fastest_alpha"] == ["FSF", "LQR", "PID"][int(np.argmin(settle))]
    peaks = [runs[c].peak_voltage for c in ("fsf", "lqr", "pid")]
    assert e["least_voltage"] == ["FSF", "LQR", "PID"][int(np.argmin(peaks))]
    assert e["pid_peak_V"] == pytest.approx(peaks[2], abs=1e-12)
    qs = ((6, 1, 1, 0), (1, 1, 1, 1), (6, 10, 1, 0), (5, 20, 1, 0))  # the comparison step
    lqr = [table1(simulate(design_all(params, default_design(params).replace(q=q)), SimSpec())) for q in qs]
    names = ["Q1", "Q2", "Q3", "Q4"]
    assert e["least_alpha_overshoot"] == names[int(np.argmin([m.alpha.overshoot for m in lqr]))]
    assert e["slowest_theta"] == names[int(np.argmax([m.theta.settling_time for m in lqr]))]
    assert e["largest_k_alpha"] == names[int(np.argmax([_lqr_gain(q)[1] for q in qs]))]


def test_the_shipped_pid_margins_against_python_control(paper) -> None:
    """Gain and phase margin of L = C2 G_theta / (1 + C1 G_alpha) on the paper-pid plant."""
    import control  # a dependency of rip_dash: installed wherever the tests run

    from rip_dash.plant.linearization import linearize
    from rip_dash.plant.params import load_preset

    _, e = paper
    A, B = linearize(load_preset("paper-pid"))
    ts, (ki, za, zb), (ko, zc) = 0.01, (80.0, 0.8, 0.9), (-15.0, 0.94)
    plant = control.c2d(control.ss(A, B.reshape(4, 1), np.eye(4), np.zeros((4, 1))), ts, "zoh")
    w = np.geomspace(0.05, math.pi / ts, 20000)
    zs = np.exp(1j * w * ts)
    # each transfer function evaluated point by point: no polynomial cancellation at z = 1
    g = np.array([np.linalg.solve(z * np.eye(4) - plant.A, plant.B).ravel() for z in zs])
    g_theta, g_alpha = g[:, 0], g[:, 1]
    c1 = ki * (zs - za) * (zs - zb) / (zs * (zs - 1))
    c2 = ko * (zs - zc) / zs
    resp = c2 * g_theta / (1 + c1 * g_alpha)
    mag, phase = np.abs(resp), np.degrees(np.unwrap(np.angle(resp)))
    i = np.nonzero(np.diff(np.sign(mag - 1.0)))[0][0]  # gain crossover
    pm = 180.0 + phase[i] - 360.0 * round((180.0 + phase[i]) / 360.0)
    assert e["pid_phase_margin"] == pytest.approx(abs(pm), abs=1.0)
    j = np.nonzero(np.diff(np.floor((phase + 180.0) / 360.0)))[0][0]  # phase crossover
    assert e["pid_gain_margin"] == pytest.approx(-20.0 * np.log10(mag[j]), abs=0.2)


# --- the command line --------------------------------------------------------------------


def test_lab_list_and_check() -> None:
    proc = run_cli("lab", "list")
    assert proc.returncode == 0 and proc.stdout.split()[0] == "paper" and "30 minutes" in proc.stdout
    assert [line.split()[0] for line in proc.stdout.splitlines()] == ["paper", "swing-up", "your-rig"]
    proc = run_cli("lab", "check", "paper")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("paper: ok, 9 steps")


def test_lab_check_prints_file_line_per_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BAD, encoding="utf-8")
    proc = run_cli("lab", "check", str(path))
    assert proc.returncode == 2
    lines = proc.stdout.splitlines()
    assert len(lines) == 15 and all(line.startswith(f"{path}:") for line in lines)
    assert (
        lines[0]
        == f"{path}:2: unknown preset 'nope'; the presets: paper, paper-pid, qube-servo-2, rotpen-srv02"
    )
    path.write_text(GOOD.replace('"lqr.K[1]"', '"lqr.Kx"'), encoding="utf-8")
    proc = run_cli("lab", "check", str(path))  # parses, but the name is not in the results table
    assert proc.returncode == 2 and proc.stdout.startswith(f"{path}:14: step 1, question 'k': no name 'Kx'")
    proc = run_cli("lab", "check", str(tmp_path / "none.toml"))
    assert proc.returncode == 2 and "none.toml:1: cannot read the file" in proc.stdout
    big = tmp_path / "big.toml"
    big.write_bytes(b"title = 'x'\n" + b"#" * (10 * 1024 * 1024))
    proc = run_cli("lab", "check", str(big))
    assert (
        proc.returncode == 2
        and proc.stdout
        == f"{big}:1: the file is {big.stat().st_size} bytes, larger than 1000000: not a lab\n"
    )


def test_lab_grade(tmp_path: Path, paper) -> None:
    _, expected = paper
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps({**expected, "q1_k_alpha": "nan", "zzz": 1}), encoding="utf-8")
    proc = run_cli("lab", "grade", "paper", "--answers", str(answers), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["of"] == len(expected) and out["score"] == len(expected) - 1
    assert out["unknown_ids"] == ["zzz"]
    rows = {r["id"]: r for r in out["rows"]}
    assert set(rows["q1_k_alpha"]) == {"id", "step", "expected", "given", "correct"}
    assert rows["q1_k_alpha"] == {
        "id": "q1_k_alpha",
        "step": 3,
        "expected": pytest.approx(expected["q1_k_alpha"]),
        "given": "nan",
        "correct": False,
    }
    proc = run_cli("lab", "grade", "paper", "--answers", str(answers))
    assert (
        proc.returncode == 0
        and proc.stdout.splitlines()[-2] == f"score {len(expected) - 1} of {len(expected)}"
    )


@pytest.mark.parametrize(
    ("content", "says"),
    [("{not json", "not valid JSON"), ("[1, 2]", "must be a JSON object"), (None, "cannot read")],
)
def test_lab_grade_bad_answers_exit_2_with_one_line(tmp_path: Path, content: str | None, says: str) -> None:
    path = tmp_path / "a.json"
    if content is not None:
        path.write_text(content, encoding="utf-8")
    proc = run_cli("lab", "grade", "paper", "--answers", str(path))
    assert proc.returncode == 2 and proc.stdout == ""
    assert (
        proc.stderr.count("\n") == 1 and proc.stderr.startswith("rip-dash: error: ") and says in proc.stderr
    )


def test_lab_grade_of_a_bad_lab_exits_2(tmp_path: Path) -> None:
    lab, answers = tmp_path / "bad.toml", tmp_path / "a.json"
    lab.write_text(BAD, encoding="utf-8")
    answers.write_text("{}", encoding="utf-8")
    proc = run_cli("lab", "grade", str(lab), "--answers", str(answers))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert f"{lab}:2: unknown preset" in proc.stderr and "(and 14 more)" in proc.stderr


def test_lab_without_a_subcommand_and_its_help_do_not_load_numpy() -> None:
    proc = run_cli("lab")
    assert proc.returncode == 2 and "choose a lab command" in proc.stderr
    code = (
        "import sys, contextlib, io; from rip_dash.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    s = [main(['lab', '--help']), main(['compare', '--help'])]\n"
        "print(s, 'numpy' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert proc.stdout == "[0, 0] False\n", proc.stderr


def test_compare_json_against_direct_designs() -> None:
    from rip_dash.design import default_design, design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.results.metrics import table1
    from rip_dash.sim.simulate import SimSpec, simulate

    qs = ["6,1,1,0", "1,1,1,1", "6,10,1,0", "5,20,1,0"]
    argv = ["compare", *(a for q in qs for a in ("--q", q)), "--duration", "3", "--json"]
    proc = run_cli(*argv)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [r["q"] for r in rows] == [[float(x) for x in q.split(",")] for q in qs]
    params = load_preset("paper")
    for row in rows:
        designs = design_all(params, default_design(params).replace(q=tuple(row["q"]), R=1.0))
        assert row["r"] == 1.0
        assert row["K"] == pytest.approx(designs.lqr.K.tolist(), rel=1e-12)
        assert [complex(*p) for p in row["poles"]] == pytest.approx(list(designs.lqr.poles), rel=1e-12)
        m = table1(simulate(designs, SimSpec(controller="lqr", duration=3.0)))
        assert row["metrics"]["theta_settling"] == pytest.approx(m.theta.settling_time)
        assert row["metrics"]["alpha_settling"] == pytest.approx(m.alpha.settling_time)
        assert row["metrics"]["alpha_overshoot"] == pytest.approx(m.alpha.overshoot)
        assert row["metrics"]["peak_V"] == pytest.approx(m.peak_voltage)
    assert rows[0]["K"][1] == pytest.approx(27.5815, rel=2e-4)


def test_compare_r_per_q_and_bad_counts() -> None:
    proc = run_cli(
        "compare", "--q", "6,1,1,0", "--q", "6,1,1,0", "--r", "1", "--r", "4", "--json", "--duration", "1"
    )
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [r["r"] for r in rows] == [1.0, 4.0]
    assert rows[1]["K"][1] == pytest.approx(_lqr_gain((6, 1, 1, 0), 4.0)[1], rel=1e-8)
    proc = run_cli("compare", "--q", "1,1,1,1", "--q", "1,1,1,1", "--q", "1,1,1,1", "--r", "1", "--r", "2")
    assert proc.returncode == 2 and "one --r for all or one per --q" in proc.stderr
    proc = run_cli("compare", "--r", "1")
    assert proc.returncode == 2 and "--q" in proc.stderr
    proc = run_cli("compare", "--q", "1,2")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


# --- sweeps ------------------------------------------------------------------------------

SWEEP_LAB = """title = "Sweeps"

[[step]]
title = "ROA"
set = { duration = 3 }
sweep = { kind = "roa", controller = "lqr", alpha_deg = "-40:40:7", alpha_dot_deg = "-300:300:7" }
show = "Region of attraction"

[[step.question]]
id = "area"
ask = "basin area [deg^2/s]?"
answer = "roa.area"

[[step]]
title = "Robustness"
set = { duration = 3 }
sweep = { kind = "robustness", samples = 12, tolerance = 20, controllers = ["fsf", "lqr"] }
show = "Robustness"

[[step.question]]
id = "rate"
ask = "LQR success rate?"
answer = "robustness.lqr.success_rate"
tolerance = 0.001
"""


@pytest.mark.parametrize(
    ("sweep", "says"),
    [
        ('"roa"', "sweep must be a table"),
        ('{ kind = "qmap" }', "sweep kind must be 'robustness' or 'roa'"),
        ('{ kind = "roa", size = 3 }', "unknown roa sweep key 'size'"),
        ('{ kind = "roa", alpha_deg = "-40:40:100" }', "more than 600"),
        ('{ kind = "roa", alpha_deg = "40:-40:5" }', "finite LO < HI"),
        ('{ kind = "roa", alpha_deg = "a:b" }', "must be a grid"),
        ('{ kind = "roa", controller = "none" }', "sweep controller must be one of"),
        ('{ kind = "robustness", tolerance = 100 }', "tolerance must be a percentage"),
        ('{ kind = "robustness", controllers = ["xx"] }', "controllers must be a list"),
        ('{ kind = "robustness", samples = 0 }', "samples must be a whole number"),
    ],
)
def test_bad_sweeps_are_refused_with_their_line(sweep: str, says: str) -> None:
    text = SWEEP_LAB.replace(
        '{ kind = "roa", controller = "lqr", alpha_deg = "-40:40:7", alpha_dot_deg = "-300:300:7" }', sweep
    )
    with pytest.raises(LabError) as info:
        parse_lab(text, "s.toml")
    assert [(i.line, says in i.message) for i in info.value.issues] == [(6, True)], info.value.issues


def test_sweep_answers_come_from_the_sweep_engine() -> None:
    from rip_dash.design import default_design, design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.sim.simulate import SimSpec
    from rip_dash.sweeps.roa import region_of_attraction
    from rip_dash.sweeps.robustness import robustness

    lab = parse_lab(SWEEP_LAB, "s.toml")
    e = expected_answers(lab)
    params = load_preset("paper")
    designs = design_all(params, default_design(params))
    spec = SimSpec(duration=3.0)
    region = region_of_attraction(
        designs, "lqr", np.linspace(-40, 40, 7), np.linspace(-300, 300, 7), spec=spec
    )
    assert e["area"] == pytest.approx(region.area) and 0 < e["area"] < 80 * 600
    summary = robustness(designs, spec, ("fsf", "lqr"), samples=12, tolerance=20.0, seed=0)
    assert e["rate"] == summary["lqr"]["success_rate"]
    assert grade(lab, {"area": e["area"] * 1.005, "rate": e["rate"]}).score == 2


# --- docs/labs.md ------------------------------------------------------------------------


def _docs() -> str:
    return (ROOT / "docs" / "labs.md").read_text(encoding="utf-8")


def test_the_docs_example_passes_check_and_its_answers_score_full_marks(tmp_path: Path) -> None:
    text = _docs()
    start = text.index("```toml", text.index("## A complete example")) + len("```toml\n")
    lab = parse_lab(text[start : text.index("```", start)], "example.toml")
    answers = json.loads(text[text.index("`ANSWERS.json` for it: `") + 24 :].split("`")[0])
    assert set(answers) == set(lab.questions)
    assert grade(lab, answers).score == len(answers)


@pytest.mark.parametrize("name", ["paper", "swing-up", "your-rig"])
def test_the_docs_name_every_entry_of_the_results_table(name: str) -> None:
    lab = load_lab(name)
    docs = _docs()
    tables = step_tables(lab)
    leaves: set[str] = set()

    def walk(prefix: str, node: object) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(f"{prefix}.{key}" if prefix else key, value)
        else:
            leaves.add(prefix)

    for table in tables:
        walk("", {k: v for k, v in table.items() if k != "problems"})
    for leaf in sorted(leaves):
        parts = leaf.split(".")
        if parts[0] == "metrics":
            assert f"metrics.<c>.{parts[2]}" in docs or f".{parts[2]}`" in docs, leaf
        elif parts[:2] in (["plant", "params"], ["identify", "params"]):
            assert f"`{parts[2]}` [" in docs, leaf
            assert f"`{parts[0]}.params.<name>`" in docs, leaf
        elif parts[0] == "identify" and parts[1] in ("base", "std", "ci95"):
            assert f"`identify.{parts[1]}.<name>`" in docs, leaf
        elif parts[0] == "roa" and len(parts) == 3:
            assert f"`roa.<c>.{parts[2]}`" in docs, leaf
        elif parts[0] == "robustness":
            assert f"`robustness.<c>.{parts[2]}`" in docs or f", `.{parts[2]}`" in docs, leaf
        else:
            assert f"`{leaf}`" in docs or f"`{leaf}," in docs or f", `{leaf}`" in docs, leaf


# --- the swing-up and your-rig labs ------------------------------------------------------


@pytest.fixture(scope="module")
def shipped():
    """The swing-up and your-rig labs, their step tables and expected answers (computed once)."""
    out = {}
    for name in ("swing-up", "your-rig"):
        lab = load_lab(name)
        tables = step_tables(lab)
        out[name] = (lab, tables, expected_answers(lab, tables))
    return out


def _wrong(expected: dict) -> dict:
    """An answer sheet wrong everywhere: numbers 1.5x + 1 off, other text for choices and text."""
    return {qid: ("nope" if isinstance(v, str) else v * 1.5 + 1) for qid, v in expected.items()}


@pytest.mark.parametrize("name", ["swing-up", "your-rig"])
def test_the_new_labs_have_every_kind_of_question_and_score_full_marks(shipped, name: str) -> None:
    lab, _, expected = shipped[name]
    kinds = {q.kind for _, q in lab.questions.values()}
    assert kinds == {"number", "choice", "text"}
    assert len(lab.questions) >= 15 and all(step.text.strip() for step in lab.steps)
    assert grade(lab, expected).score == len(expected)
    assert grade(lab, _wrong(expected)).score == 0
    # a number read off the page to 3 significant digits is accepted
    read = {
        qid: (float(f"{v:.3g}") if lab.questions[qid][1].kind == "number" else v)
        for qid, v in expected.items()
    }
    assert grade(lab, read).score == len(expected), [r for r in grade(lab, read).rows if not r.correct]


@pytest.mark.parametrize("name", ["swing-up", "your-rig"])
def test_lab_check_and_grade_on_the_command_line(tmp_path: Path, shipped, name: str) -> None:
    lab, _, expected = shipped[name]
    proc = run_cli("lab", "check", name)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith(f"{name}: ok, {len(lab.steps)} steps, {len(expected)} questions")
    right, wrong = tmp_path / "right.json", tmp_path / "wrong.json"
    right.write_text(json.dumps(expected), encoding="utf-8")
    half = dict(expected)
    for qid in list(expected)[::2]:
        half[qid] = _wrong(expected)[qid]
    wrong.write_text(json.dumps(half), encoding="utf-8")
    proc = run_cli("lab", "grade", name, "--answers", str(right), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["score"] == out["of"] == len(expected)
    proc = run_cli("lab", "grade", name, "--answers", str(wrong), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["score"] == len(expected) - len(list(expected)[::2])
    assert {r["id"] for r in out["rows"] if not r["correct"]} == set(list(expected)[::2])


def test_the_swing_up_answers_against_direct_runs(shipped) -> None:
    from rip_dash.design import default_design, design_all
    from rip_dash.plant.params import load_preset
    from rip_dash.sim.simulate import SimSpec, simulate
    from rip_dash.sweeps.roa import region_of_attraction

    _, _, e = shipped["swing-up"]
    params = load_preset("paper")
    spec = default_design(params)
    assert e["energy_gain"] == spec.energy_gain and e["energy_target"] == spec.energy_target
    assert e["energy_to_add"] == pytest.approx(params.m * params.g * params.L, rel=1e-12)
    assert (e["catch_enter"], e["catch_exit"]) == (spec.catch_enter_deg, spec.catch_exit_deg)
    hanging = SimSpec(swingup=True, x0=(0.0, math.pi, 0.0, 0.0), duration=10.0)

    def catch(**design) -> float:
        res = simulate(design_all(params, spec.replace(**design)), hanging)
        return res.catch_times[0] if res.catch_times else math.nan

    assert e["catch_time"] == pytest.approx(catch(), abs=1e-9)
    gains = [catch(energy_gain=g) for g in (80, 100, 150)]
    assert e["catch_time_gain_80"] == pytest.approx(gains[0], abs=1e-9)
    assert e["fastest_gain"] == ["80", "100", "150"][int(np.argmin(gains))]
    windows = [catch(catch_enter_deg=w) for w in (2, 5, 10, 20)]
    assert e["earliest_window"] == ["2°", "5°", "10°", "20°"][int(np.argmin(windows))]
    assert e["catch_time_window_20"] == pytest.approx(windows[3], abs=1e-9)
    designs = design_all(params, spec)
    tap = SimSpec(x0=(0.0, 0.0, 0.0, 0.0), duration=5.0, impulse_time=1.0, impulse=3.0)
    runs = {c: simulate(designs, tap.replace(controller=c)) for c in ("fsf", "lqr", "pid")}
    assert (
        e["tap_falls"]
        == ["FSF", "LQR", "PID"][[runs[c].balanced for c in ("fsf", "lqr", "pid")].index(False)]
    )
    assert e["tap_lqr_peak"] == pytest.approx(np.degrees(np.max(np.abs(runs["lqr"].x[:, 1]))), rel=1e-6)
    grid = (np.linspace(-40, 40, 9), np.linspace(-400, 400, 9))
    area = {
        c: region_of_attraction(designs, c, *grid, spec=SimSpec(duration=3.0)) for c in ("fsf", "lqr", "pid")
    }
    assert e["basin_lqr"] == pytest.approx(area["lqr"].fraction) and e["basin_pid"] == area["pid"].fraction
    assert e["largest_basin"] == ["FSF", "LQR", "PID"][int(np.argmax([area[c].area for c in area]))]


def test_the_shipped_recording_is_a_fresh_regeneration() -> None:
    """scripts/make_your_rig.py writes data/labs/your-rig.csv from the simulator, deterministically.

    The recording is a quantised, noisy swing-up and balance: a difference in the last bit of
    a gain (another BLAS, a new Riccati solver) never reaches the quantised law until it grows
    past a count at the upright pendulum's unstable pole (doubling every ~0.1 s), so a fresh
    run equals the shipped file to within one count only over the swing-up's first second;
    the whole file is checked by what the lab uses it for (the identification test below).
    """
    from rip_dash.lab.your_rig import COUNTS, RIG_CSV, make_recording
    from rip_dash.recording import parse_recording, read_recording

    fresh = make_recording()
    assert make_recording() == fresh  # deterministic on this machine, to the last character
    a, b = parse_recording(fresh, "fresh"), read_recording(RIG_CSV)
    assert a.n == b.n and np.array_equal(a.t, b.t)
    first = a.t <= 1.0
    q = 2 * math.pi / COUNTS
    for col in ("theta", "alpha"):
        assert np.max(np.abs(getattr(a, col) - getattr(b, col))[first]) <= q * 1.0001, col
    assert np.max(np.abs(a.u - b.u)[first]) < 1e-6
    rec = read_recording(RIG_CSV)
    assert rec.n == 6001 and rec.dt == pytest.approx(1e-3)
    q = 2 * math.pi / COUNTS
    assert np.allclose(rec.alpha / q, np.round(rec.alpha / q), atol=1e-6)  # quantised
    upright = np.abs(np.angle(np.exp(1j * rec.alpha)))  # |alpha| wrapped to [0, pi]
    assert upright[0] > 3.0 and np.all(upright[-1000:] < 0.1)  # hanging at the start, balanced at the end


def test_the_your_rig_identification_recovers_the_documented_parameters(shipped) -> None:
    from rip_dash.lab.your_rig import RIG_PARAMS

    lab, tables, e = shipped["your-rig"]
    fitted = tables[0]["identify"]["params"]
    err = {k: fitted[k] / v - 1.0 for k, v in RIG_PARAMS.items()}
    # the identification issue's bounds: Jeq, eta, Beq within 2 %, Bp within 10 % (measured: < 0.05 %)
    assert abs(err["Jeq"]) < 0.02 and abs(err["eta"]) < 0.02 and abs(err["Beq"]) < 0.02, err
    assert abs(err["Bp"]) < 0.10, err
    for k in RIG_PARAMS:
        lo, hi = tables[0]["identify"]["ci95"][k]
        assert lo < fitted[k] < hi and tables[0]["identify"]["std"][k] > 0
    assert tables[0]["identify"]["fit"]["warnings"] == 0 and tables[0]["identify"]["fit"]["segments"] > 1
    assert e["rig_Jeq"] == fitted["Jeq"] and e["rig_most_changed"] == "Beq"
    # the student's text does not give them; the teacher's docs do
    text = lab.source and (ROOT / "rip_dash" / "data" / "labs" / "your-rig.toml").read_text(encoding="utf-8")
    docs = _docs()
    section = docs[docs.index("## The your-rig lab's documented parameters") :]
    section = section[: section.index("\n## ")]
    for k, v in RIG_PARAMS.items():
        assert f"| `{k}` | {v:g}" in section, k
        assert f"{v:g}" not in text, k


def test_the_redesign_uses_the_identified_plant(shipped) -> None:
    from rip_dash.design import default_design, design_all
    from rip_dash.lab.grade import step_inputs
    from rip_dash.plant.params import load_preset

    lab, tables, e = shipped["your-rig"]
    fitted = tables[0]["identify"]["params"]
    assert tables[0]["plant"]["params"]["Jeq"] == load_preset("rotpen-srv02").Jeq  # the data sheet's
    for k in (1, 2, 3):
        assert tables[k]["plant"]["params"] == fitted
    _, plant, _, _ = step_inputs(lab, 1)
    assert plant.to_dict() == {
        **load_preset("rotpen-srv02").to_dict(),
        **{k: fitted[k] for k in lab.steps[0].identify["fit"]},
    }
    direct = design_all(plant, default_design(load_preset("rotpen-srv02")).replace(q=(6, 1, 1, 0), R=1.0))
    assert e["rig_lqr_k_alpha"] == pytest.approx(direct.lqr.K[1], rel=1e-12)
    assert e["export_k_alpha_dot"] == pytest.approx(direct.lqr.K[3], rel=1e-12)
    assert e["rig_unstable_pole"] == pytest.approx(max(np.linalg.eigvals(direct.A).real), rel=1e-9)
    with pytest.raises(LabInputError, match="out of range"):
        step_inputs(lab, 4)
    with pytest.raises(LabInputError, match="needs an identify step"):
        step_specs("paper", {"params": "identified"})


RIG_LAB = """title = "Rig"
preset = "rotpen-srv02"

[[step]]
title = "Identify"
identify = { recording = "your-rig.csv", fit = "Jeq,eta" }

[[step.question]]
id = "j"
ask = "Jeq?"
answer = "identify.params.Jeq"

[[step]]
title = "Redesign"
set = { params = "identified" }

[[step.question]]
id = "k"
ask = "K?"
answer = "lqr.K[1]"
"""


@pytest.mark.parametrize(
    ("old", "new", "line", "says"),
    [
        ('recording = "your-rig.csv"', 'recording = "nope.csv"', 6, "'nope.csv' is not next to the lab"),
        ('recording = "your-rig.csv"', 'recording = "../labs/your-rig.csv"', 6, "no folder"),
        ('recording = "your-rig.csv"', 'recording = "/etc/passwd"', 6, "no folder"),
        ('fit = "Jeq,eta"', 'fit = "Jeq,g"', 6, "gravity is known"),
        ('fit = "Jeq,eta"', 'fitt = "Jeq"', 6, "unknown identify key 'fitt'"),
        ('fit = "Jeq,eta"', 'model = "odd"', 6, "model must be 'paper' or 'full'"),
        (
            'identify = { recording = "your-rig.csv", fit = "Jeq,eta" }',
            'identify = "x.csv"',
            6,
            "must be a table",
        ),
        ('identify = { recording = "your-rig.csv", fit = "Jeq,eta" }', "", 15, "needs an identify step"),
    ],
)
def test_bad_identify_steps_are_refused_with_their_line(old: str, new: str, line: int, says: str) -> None:
    with pytest.raises(LabError) as info:
        parse_lab(RIG_LAB.replace(old, new), "rig.toml")
    assert [(i.line, says in i.message) for i in info.value.issues] == [(line, True)], info.value.issues


def test_an_identify_recording_is_looked_up_next_to_the_lab(tmp_path: Path) -> None:
    """A lab file finds its own recording; a lab from text (an upload) only the shipped ones."""
    from rip_dash.lab.your_rig import RIG_CSV

    (tmp_path / "mine.csv").write_bytes(RIG_CSV.read_bytes())
    path = tmp_path / "mine.toml"
    path.write_text(RIG_LAB.replace("your-rig.csv", "mine.csv"), encoding="utf-8")
    lab = load_lab(str(path))
    assert lab.steps[0].identify["recording"] == tmp_path / "mine.csv"
    assert lab.steps[0].identify["fit"] == ("Jeq", "eta")
    with pytest.raises(LabError, match=r"'mine\.csv' is not next to the lab"):
        parse_lab(RIG_LAB.replace("your-rig.csv", "mine.csv"), "upload.toml")
    from rip_dash.lab.your_rig import RIG_PARAMS

    e = expected_answers(parse_lab(RIG_LAB.replace(', fit = "Jeq,eta"', ""), "upload.toml"))
    assert e["j"] == pytest.approx(RIG_PARAMS["Jeq"], rel=0.02)  # the shipped recording, all four fitted


ROA3 = '{ kind = "roa", controllers = ["fsf", "lqr", "pid"]'


@pytest.mark.parametrize(
    ("sweep", "says"),
    [
        ('{ kind = "roa", controller = "lqr", controllers = ["lqr"] }', "not both"),
        ('{ kind = "roa", controllers = ["lqr", "lqr"] }', "distinct"),
        ('{ kind = "roa", controllers = [] }', "distinct"),
        (ROA3 + ', alpha_deg = "-4:4:15", alpha_dot_deg = "-1:1:15" }', "675 runs"),
    ],
)  # fmt: skip
def test_bad_roa_controllers_are_refused(sweep: str, says: str) -> None:
    text = SWEEP_LAB.replace(
        '{ kind = "roa", controller = "lqr", alpha_deg = "-40:40:7", alpha_dot_deg = "-300:300:7" }', sweep
    )
    with pytest.raises(LabError) as info:
        parse_lab(text, "s.toml")
    assert [(i.line, says in i.message) for i in info.value.issues] == [(6, True)], info.value.issues
