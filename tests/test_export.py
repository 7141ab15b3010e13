"""Exports (JSON, MATLAB, C, Python) and loading a JSON export back."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.export import (
    EXPORT_FORMATS,
    SELFTEST_TOL,
    SELFTEST_U_PAST,
    SELFTEST_X,
    ExportError,
    LoadedState,
    default_filename,
    export_text,
    load_json,
)
from rip_dash.plant.params import OPTIONAL_PARAMS, PARAM_INFO, PlantParams, load_preset
from rip_dash.sim.simulate import SimSpec

PAPER_FSF = [-8.9144, 32.6339, -5.1506, 5.7392]
PAPER_LQR = [-2.4495, 27.5815, -2.5505, 3.9197]
NASTY_PRESET = 'my */ /* "preset" \'x\' """ \\ %\nline'


def _no_nan(text: str) -> Any:
    def reject(name: str) -> None:
        raise AssertionError(f"non-JSON constant {name} in output")

    return json.loads(text, parse_constant=reject)


@pytest.fixture(scope="module")
def custom() -> tuple[Designs, SimSpec]:
    """Non-default inputs everywhere, negative numbers and complex poles included."""
    params = load_preset("paper").replace(m=0.13, Beq=0.0035)
    spec = DesignSpec(
        poles=(-5.0, -6.0, complex(-3, 4), complex(-3, -4)),
        q=(2.0, 1.5, 0.5, 0.1),
        R=0.7,
        pid_outer=(-12.0, 0.9),
        zeta=0.7,
        ts_fb=0.01,
        delay_samples=1,
    )
    sim = SimSpec(
        controller="fsf",
        model="full",
        x0=(-0.1, 0.05, 0.0, -0.2),
        duration=2.0,
        impulse_time=1.0,
        delay=0.01,
        counts=2048,
        discrete=True,
    )
    return design_all(params, spec), sim


# --- API basics ------------------------------------------------------------------


def test_formats_and_default_filenames() -> None:
    assert EXPORT_FORMATS == ("json", "m", "h", "py")
    assert [default_filename(f) for f in EXPORT_FORMATS] == [
        "rip_gains.json",
        "rip_gains.m",
        "rip_gains.h",
        "rip_gains.py",
    ]


@pytest.mark.parametrize("fmt", ["xls", "", "JSON", ".m"])
def test_unknown_format_raises(designs: Designs, fmt: str) -> None:
    with pytest.raises(ExportError, match="unknown export format") as info:
        export_text(fmt, designs)
    assert "json, m, h, py" in str(info.value)
    with pytest.raises(ExportError):
        default_filename(fmt)
    assert issubclass(ExportError, ValueError)


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_every_format_is_text_ending_in_newline(designs: Designs, fmt: str) -> None:
    text = export_text(fmt, designs, SimSpec(), "paper")
    assert text.endswith("\n")
    assert "nan" not in text.lower().replace("nonlinear", "")


# --- JSON --------------------------------------------------------------------------


def test_json_contents(designs: Designs) -> None:
    sim = SimSpec(model="full")
    data = _no_nan(export_text("json", designs, sim, "paper"))
    assert data["preset"] == "paper"
    assert data["model"] == "full"
    assert data["params"] == designs.params.to_dict()
    assert set(data["params"]) == set(PARAM_INFO) - set(OPTIONAL_PARAMS)  # absent lp, Jp: the rod
    assert data["design"] == designs.spec.to_dict()
    assert data["sim"] == sim.to_dict()
    assert isinstance(data["rip_dash_version"], str)
    np.testing.assert_allclose(data["A"], designs.A, rtol=0, atol=0)
    assert np.shape(data["B"]) == (4, 1)
    np.testing.assert_allclose(np.ravel(data["B"]), np.ravel(designs.B), rtol=0, atol=0)
    np.testing.assert_allclose(data["fsf"]["K"], PAPER_FSF, rtol=5e-4)
    np.testing.assert_allclose(data["lqr"]["K"], PAPER_LQR, rtol=5e-4)
    for tag in ("fsf", "lqr"):
        pairs = np.array(data[tag]["poles"])
        assert pairs.shape == (4, 2)
        np.testing.assert_allclose(pairs[:, 0] + 1j * pairs[:, 1], getattr(designs, tag).poles)
    assert data["swingup"]["Kp"] == pytest.approx(designs.swingup.Kp, rel=1e-15)
    assert data["swingup"]["Kd"] == pytest.approx(designs.swingup.Kd, rel=1e-15)
    pid = data["pid"]
    assert (pid["ts"], pid["Ki"], pid["za"], pid["zb"], pid["Ko"], pid["zc"]) == (
        0.01,
        80.0,
        0.8,
        0.9,
        -15.0,
        0.94,
    )
    cl = np.array(pid["closed_loop_poles"])
    assert cl.shape == (8, 2)
    np.testing.assert_allclose(cl[:, 0] + 1j * cl[:, 1], designs.pid.closed_loop_poles)


def test_json_without_sim_has_null_sim_and_model(designs: Designs) -> None:
    data = _no_nan(export_text("json", designs))
    assert data["sim"] is None and data["model"] is None
    state = load_json(export_text("json", designs))
    assert state.sim == SimSpec()


def test_json_writes_nan_as_null(designs: Designs) -> None:
    # the PID margins are NaN when the outer loop never crosses; force it
    d = dataclasses.replace(designs, pid=dataclasses.replace(designs.pid, gain_margin_db=math.nan))
    data = _no_nan(export_text("json", d))
    assert data["pid"]["gain_margin_db"] is None


def test_json_round_trip(custom: tuple[Designs, SimSpec]) -> None:
    d, sim = custom
    state = load_json(export_text("json", d, sim, "my-plant"))
    assert isinstance(state, LoadedState)
    assert state.preset == "my-plant"
    assert state.params == d.params
    assert state.design == d.spec
    assert state.sim == sim
    redesigned = design_all(state.params, state.design)
    np.testing.assert_array_equal(redesigned.fsf.K, d.fsf.K)
    np.testing.assert_array_equal(redesigned.lqr.K, d.lqr.K)
    with pytest.raises(AttributeError):
        state.preset = "x"  # frozen


def test_load_json_accepts_a_preset_file() -> None:
    text = (Path(__file__).parents[1] / "rip_dash" / "data" / "presets" / "paper-pid.json").read_text()
    state = load_json(text)
    assert state.preset == "paper-pid"
    assert state.params == load_preset("paper-pid")
    assert state.design == DesignSpec()
    assert state.sim == SimSpec()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", "not valid JSON"),
        ("", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"design": {}}', "no 'params' section"),
        ('{"params": [1, 2]}', "'params' must be a JSON object"),
        ('{"params": {"m": -1}}', "invalid params: parameter m"),
        ('{"params": {"m": "heavy"}}', "invalid params: parameter m must be a number"),
        ('{"params": {"mass": 1}}', "invalid params: unknown parameter 'mass'"),
        ('{"params": {}, "design": {"R": 0}}', "invalid design inputs: R must be > 0"),
        ('{"params": {}, "design": {"omega0": null}}', "invalid design inputs"),
        ('{"params": {}, "design": {"colour": 1}}', "invalid design inputs: unknown design input 'colour'"),
        ('{"params": {}, "design": {"poles": [[1, 2, 3]]}}', "invalid design inputs"),
        ('{"params": {}, "design": {"q": [1, 2]}}', "invalid design inputs: q must have 4 numbers"),
        ('{"params": {}, "design": 5}', "'design' must be a JSON object"),
        ('{"params": {}, "sim": {"controller": "magic"}}', "invalid simulation inputs: unknown controller"),
        ('{"params": {}, "sim": {"duration": -1}}', "invalid simulation inputs: duration"),
        ('{"params": {}, "sim": {"x0": [1]}}', "invalid simulation inputs: x0"),
        ('{"params": {}, "sim": {"speed": 1}}', "invalid simulation inputs: unknown simulation input"),
        ('{"params": {}, "model": "toy"}', "invalid simulation inputs: unknown model"),
        ('{"params": {}, "sim": {"seed": 1.5}}', "invalid simulation inputs: seed"),
        ('{"params": {}, "sim": {"seed": -1}}', "invalid simulation inputs: seed"),
        ('{"params": {}, "model": 3}', "'model' must be a string"),
        ('{"params": {}, "preset": 3}', "'preset' must be a string"),
    ],
)
def test_load_json_errors_are_one_line(text: str, match: str) -> None:
    with pytest.raises(ExportError, match=re.escape(match)) as info:
        load_json(text)
    msg = str(info.value)
    assert "\n" not in msg and msg.strip() == msg and msg


# --- C header ------------------------------------------------------------------------

GCC = shutil.which("gcc")


def _header_symbols(text: str) -> list[tuple[str, list[int]]]:
    """(name, dims) of every ``static const double`` in a header."""
    out = []
    for name, dims in re.findall(r"static const double (\w+)((?:\[\d+\])*) =", text):
        out.append((name, [int(n) for n in re.findall(r"\d+", dims)]))
    return out


def _c_program(symbols: list[tuple[str, list[int]]]) -> str:
    lines = [
        "#include <stdio.h>",
        '#include "rip_gains.h"',
        '#include "rip_gains.h"  /* guard */',
        "",
        "int main(void) {",
    ]
    for name, dims in symbols:
        if not dims:
            lines.append(f'    printf("{name} %.17g\\n", {name});')
        elif len(dims) == 1:
            lines.append(
                f'    for (int i = 0; i < {dims[0]}; ++i) printf("{name}[%d] %.17g\\n", i, {name}[i]);'
            )
        else:
            lines.append(
                f"    for (int i = 0; i < {dims[0]}; ++i) for (int j = 0; j < {dims[1]}; ++j)"
                f' printf("{name}[%d][%d] %.17g\\n", i, j, {name}[i][j]);'
            )
    lines += ["    return 0;", "}", ""]
    return "\n".join(lines)


@pytest.mark.parametrize("preset", ["paper", NASTY_PRESET])
def test_c_header_compiles_and_holds_the_values(
    tmp_path: Path, custom: tuple[Designs, SimSpec], preset: str
) -> None:
    assert GCC, "gcc must be installed (apt-get install gcc; .ci/run does)"
    d, sim = custom
    header = export_text("h", d, sim, preset)
    assert "#ifndef RIP_GAINS_H" in header and "#define RIP_GAINS_H" in header and "#endif" in header
    (tmp_path / "rip_gains.h").write_text(header)
    symbols = _header_symbols(header)
    names = [n for n, _ in symbols]
    assert len(names) == len(set(names))
    for required in (
        "RIP_K_FSF", "RIP_K_LQR", "RIP_A", "RIP_B", "RIP_KP_SWING", "RIP_KD_SWING",
        "RIP_PID_TS", "RIP_PID_KI", "RIP_PID_ZA", "RIP_PID_ZB", "RIP_PID_KO", "RIP_PID_ZC",
    ):  # fmt: skip
        assert required in names
    for key in set(PARAM_INFO) - set(OPTIONAL_PARAMS):  # absent lp, Jp (the rod) are not exported
        assert f"RIP_PARAM_{key.upper()}" in names
    # a file that uses every symbol, compiled exactly as documented
    (tmp_path / "use.c").write_text(_c_program(symbols))
    flags = ["-Wall", "-Werror", "-Wextra", "-pedantic", "-std=c99"]
    for src in ("use.c",):
        proc = subprocess.run([GCC, *flags, "-c", src], cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    # a file that includes the header and uses nothing must not warn either
    (tmp_path / "bare.c").write_text('#include "rip_gains.h"\nint f(void);\nint f(void) { return 0; }\n')
    proc = subprocess.run([GCC, *flags, "-c", "bare.c"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # link, run and read every value back
    proc = subprocess.run([GCC, *flags, "use.o", "-o", "use"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "use")], capture_output=True, text=True, check=True)
    values = dict(line.rsplit(" ", 1) for line in run.stdout.splitlines())
    got = {k: float(v) for k, v in values.items()}
    # every value the C compiler reads is the design's, bit for bit: the header writes repr()
    # literals and %.17g prints a double exactly, so nothing may differ
    expected = _expected_header_values(d, sim)
    assert set(got) == set(expected)
    for name, value in expected.items():
        assert got[name] == value, name
    assert got["RIP_PID_KO"] == -12.0 and got["RIP_PARAM_M"] == 0.13  # the custom inputs


def _expected_header_values(d: Designs, sim: SimSpec) -> dict[str, float]:
    """Every ``name[i][j]`` the header should define, from the design objects themselves."""
    out: dict[str, float] = {}

    def put(name: str, value: Any) -> None:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            out[name] = float(arr)
        for idx in np.ndindex(arr.shape if arr.ndim else (0,)):
            out[name + "".join(f"[{i}]" for i in idx)] = float(arr[idx])

    for key, value in d.params.to_dict().items():
        put(f"RIP_PARAM_{key.upper()}", value)
    put("RIP_A", d.A)
    put("RIP_B", np.ravel(d.B))
    put("RIP_K_FSF", d.fsf.K)
    put("RIP_K_LQR", d.lqr.K)
    for tag, poles in (("FSF", d.fsf.poles), ("LQR", d.lqr.poles), ("PID", d.pid.closed_loop_poles)):
        put(f"RIP_POLES_{tag}_RE" if tag != "PID" else "RIP_PID_POLES_RE", poles.real)
        put(f"RIP_POLES_{tag}_IM" if tag != "PID" else "RIP_PID_POLES_IM", poles.imag)
    put("RIP_KP_SWING", d.swingup.Kp)
    put("RIP_KD_SWING", d.swingup.Kd)
    pid = d.pid
    for name, value in (("TS", pid.ts), ("KI", pid.Ki), ("ZA", pid.za), ("ZB", pid.zb), ("KO", pid.Ko)):
        put(f"RIP_PID_{name}", value)
    put("RIP_PID_ZC", pid.zc)
    # the loop (issue 8): sample period, assumed delay, discrete gains, encoder, self-test data
    n = 4 + d.spec.delay_samples
    put("RIP_TS_FB", d.spec.ts_fb)
    put("RIP_DELAY_SAMPLES", d.spec.delay_samples)
    put("RIP_N_K_D", n)
    put("RIP_K_FSF_D", d.discrete.fsf.K)
    put("RIP_K_LQR_D", d.discrete.lqr.K)
    put("RIP_ENCODER_COUNTS", sim.counts)
    put("RIP_COUNTS_TO_RAD", 2 * math.pi / sim.counts)
    x_test = [*SELFTEST_X, *SELFTEST_U_PAST[: n - 4]]
    put("RIP_SELFTEST_X", x_test)
    put("RIP_SELFTEST_U_FSF", -(d.fsf.K @ np.array(SELFTEST_X)))
    put("RIP_SELFTEST_U_LQR", -(d.lqr.K @ np.array(SELFTEST_X)))
    put("RIP_SELFTEST_U_FSF_DISCRETE", -(d.discrete.fsf.K @ np.array(x_test)))
    put("RIP_SELFTEST_U_LQR_DISCRETE", -(d.discrete.lqr.K @ np.array(x_test)))
    put("RIP_SELFTEST_TOL", SELFTEST_TOL)
    for prefix, inputs in (("RIP_DESIGN", d.spec.to_dict()), ("RIP_SIM", sim.to_dict())):
        for key, value in inputs.items():  # numbers, booleans and lists of numbers only
            if isinstance(value, bool):
                value = float(value)
            if isinstance(value, int | float) or (
                isinstance(value, list) and value and all(isinstance(x, int | float) for x in value)
            ):
                put(f"{prefix}_{key.upper()}", value)
    return out


# a documented test state x = [theta, alpha, theta_dot, alpha_dot] [rad, rad, rad/s, rad/s]
X_TEST = (0.1, -0.05, 0.3, -0.2)

U_PROGRAM = """#include <stdio.h>
#include "rip_gains.h"

/* u = -K x for the state of test_export.X_TEST, and x' = A x + B u of the LQR loop */
int main(void) {
    const double x[4] = {%s};
    double u_fsf = 0.0, u_lqr = 0.0;
    for (int i = 0; i < 4; ++i) {
        u_fsf -= RIP_K_FSF[i] * x[i];
        u_lqr -= RIP_K_LQR[i] * x[i];
    }
    printf("u_fsf %%.17g\\n", u_fsf);
    printf("u_lqr %%.17g\\n", u_lqr);
    for (int i = 0; i < 4; ++i) {
        double dx = RIP_B[i] * u_lqr;
        for (int j = 0; j < 4; ++j) dx += RIP_A[i][j] * x[j];
        printf("dx%%d %%.17g\\n", i, dx);
    }
    return 0;
}
"""


def test_c_header_computes_the_control_law_as_python_does(
    tmp_path: Path, custom: tuple[Designs, SimSpec]
) -> None:
    """A C program computes u = -K x and the LQR loop's x' = A x + B u from the header alone."""
    assert GCC, "gcc must be installed (apt-get install gcc; .ci/run does)"
    d, sim = custom
    (tmp_path / "rip_gains.h").write_text(export_text("h", d, sim, "paper"))
    (tmp_path / "u.c").write_text(U_PROGRAM % ", ".join(repr(v) for v in X_TEST))
    flags = ["-Wall", "-Werror", "-Wextra", "-pedantic", "-std=c99"]
    proc = subprocess.run([GCC, *flags, "u.c", "-o", "u"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "u")], capture_output=True, text=True, check=True)
    got = {k: float(v) for k, v in (line.split() for line in run.stdout.splitlines())}
    assert set(got) == {"u_fsf", "u_lqr", "dx0", "dx1", "dx2", "dx3"}
    x = np.array(X_TEST)
    u_lqr = -d.lqr.K @ x
    dx = d.A @ x + np.ravel(d.B) * u_lqr
    # %.17g prints each double exactly and the header's literals are exact, so C and numpy differ
    # only in how they round: a sum of n products is within n u sum|terms| of exact (u = eps/2,
    # n <= 5 here), so the two results within 2 n u = 5 eps sum|terms|; allowed: 8 eps
    eps = np.finfo(float).eps
    err_u = {}
    for name, K in (("u_fsf", d.fsf.K), ("u_lqr", d.lqr.K)):
        err_u[name] = 8 * eps * np.sum(np.abs(K * x))
        assert abs(got[name] - (-K @ x)) <= err_u[name], name
    B = np.ravel(d.B)
    for i in range(4):  # plus the error of u_lqr itself, carried by B_i
        bound = 8 * eps * (np.sum(np.abs(d.A[i] * x)) + abs(B[i] * u_lqr)) + abs(B[i]) * err_u["u_lqr"]
        assert abs(got[f"dx{i}"] - dx[i]) <= bound, i
    assert got["u_fsf"] != got["u_lqr"]  # two different gains, not one value printed twice


# --- Python module ----------------------------------------------------------------------


def _import_file(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location("rip_gains_export", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _plain(value: Any) -> bool:
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    if isinstance(value, list):
        return all(_plain(v) for v in value)
    return value is None or isinstance(value, bool | int | float | str)


CONTROL_OBJECTS = (
    "sys_ol", "G_theta", "G_alpha", "sys_cl_fsf", "sys_cl_lqr",
    "sys_ol_d", "Gd_theta", "Gd_alpha", "C1", "C2", "sys_cl_pid",
)  # fmt: skip


@pytest.mark.parametrize("preset", ["paper", NASTY_PRESET])
def test_python_module_imports_with_equal_values(
    tmp_path: Path, custom: tuple[Designs, SimSpec], preset: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    d, sim = custom
    text = export_text("py", d, sim, preset)
    path = tmp_path / "rip_gains.py"
    path.write_text(text)
    # without python-control (an import of it fails) the file still defines every plain value
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "control", None)
        mod = _import_file(path)
    assert mod.HAVE_CONTROL is False
    assert not any(hasattr(mod, name) for name in CONTROL_OBJECTS)
    assert mod.preset == preset
    assert mod.model == "full"
    assert mod.K_fsf == d.fsf.K.tolist()
    assert mod.K_lqr == d.lqr.K.tolist()
    assert mod.A == d.A.tolist()
    assert mod.B == np.asarray(d.B).reshape(4, 1).tolist()
    assert (mod.Kp_swing, mod.Kd_swing) == (d.swingup.Kp, d.swingup.Kd)
    assert (mod.Ts, mod.Ki, mod.za, mod.zb, mod.Ko, mod.zc) == (0.01, 80.0, 0.8, 0.9, -12.0, 0.9)
    assert mod.params == d.params.to_dict()
    assert mod.design == d.spec.to_dict()
    assert mod.sim == sim.to_dict()
    assert [complex(*p) for p in mod.poles_fsf] == pytest.approx(list(d.fsf.poles))
    assert len(mod.poles_pid) == 8
    public = {k: v for k, v in vars(mod).items() if not k.startswith("_")}
    assert all(_plain(v) for v in public.values()), "without control: plain Python values only"
    # and the design inputs in it rebuild the same gains
    again = design_all(PlantParams.from_dict(mod.params), DesignSpec.from_dict(mod.design))
    np.testing.assert_array_equal(again.fsf.K, d.fsf.K)


def _matched(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair each of ``a`` with a distinct one of ``b`` (Hungarian matching on |a - b|)."""
    dist = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = linear_sum_assignment(dist)
    return dist[rows, cols], cols


def test_python_module_builds_python_control_objects(tmp_path: Path, custom: tuple[Designs, SimSpec]) -> None:
    """Executed, the file hands over StateSpace / TransferFunction objects of the exported design."""
    d, sim = custom
    path = tmp_path / "rip_gains.py"
    path.write_text(export_text("py", d, sim, "paper"))
    mod = _import_file(path)
    assert mod.HAVE_CONTROL is True
    for name in ("sys_ol", "sys_cl_fsf", "sys_cl_lqr", "sys_ol_d", "sys_cl_pid"):
        assert isinstance(getattr(mod, name), ct.StateSpace), name
    for name in ("G_theta", "G_alpha", "Gd_theta", "Gd_alpha", "C1", "C2"):
        assert isinstance(getattr(mod, name), ct.TransferFunction), name
    assert mod.sys_ol.isctime() and mod.sys_ol_d.dt == mod.C1.dt == mod.C2.dt == mod.sys_cl_pid.dt == 0.01
    np.testing.assert_array_equal(mod.sys_ol.A, d.A)
    # the closed state-feedback loops: eigenvalues of the same A - B K (4x4, well separated), so
    # equal to round-off, 1e-9 of the largest pole
    for name, design in (("sys_cl_fsf", d.fsf), ("sys_cl_lqr", d.lqr)):
        poles = getattr(mod, name).poles()
        dist, _ = _matched(poles, design.poles)
        assert poles.size == 4 and np.max(dist) <= 1e-9 * np.max(np.abs(design.poles)), name
    # the PID loop: python-control's interconnection is the minimal 7th-order loop, the design's
    # 8-state loop has a spare delay state, so the design has one more pole at z = 0. Each of the
    # 7 matches one of the 8 (the double pole at 0 is perturbed by ~sqrt(eps) = 1.5e-8: 1e-6)
    cl = d.pid.closed_loop_poles
    poles = mod.sys_cl_pid.poles()
    assert poles.size == 7
    dist, cols = _matched(poles, cl)
    assert np.max(dist) < 1e-6
    (spare,) = np.setdiff1d(np.arange(8), cols)
    assert abs(cl[spare]) < 1e-6
    # the controllers and the ZOH plant: C1 = Ki (z-za)(z-zb)/(z(z-1)), C2 = Ko (z-zc)/z, evaluated
    # on the unit circle against the formulas and the design's own (z - 1)-cancelled alpha/V
    z = np.exp(1j * np.array([0.1, 0.7, 2.0]))
    pid = d.pid
    np.testing.assert_allclose(mod.C1(z), pid.Ki * (z - pid.za) * (z - pid.zb) / (z * (z - 1)), rtol=1e-12)
    np.testing.assert_allclose(mod.C2(z), pid.Ko * (z - pid.zc) / z, rtol=1e-12)
    num, den = pid.G_alpha
    np.testing.assert_allclose(mod.Gd_alpha(z), np.polyval(num, z) / np.polyval(den, z), rtol=1e-7)
    np.testing.assert_allclose(mod.sys_ol_d.A, pid.Ad, rtol=1e-12, atol=1e-15)
    # the continuous plant TFs: C (sI - A)^-1 B
    s = 2.0j
    resolvent = np.linalg.solve(s * np.eye(4) - d.A, np.ravel(d.B))
    assert mod.G_theta(s) == pytest.approx(resolvent[0], rel=1e-10)
    assert mod.G_alpha(s) == pytest.approx(resolvent[1], rel=1e-10)


# --- MATLAB / Octave ---------------------------------------------------------------------

M_VARIABLES = (
    "K_fsf", "K_lqr", "A", "B", "Kp_swing", "Kd_swing", "Ts", "Ki", "za", "zb", "Ko", "zc",
    "poles_fsf", "poles_lqr", "poles_pid", *(k for k in PARAM_INFO if k not in OPTIONAL_PARAMS),
)  # fmt: skip


def _matlab_value(rhs: str) -> Any:
    """Evaluate the restricted MATLAB literals the exporter writes."""
    rhs = rhs.strip()
    if rhs.startswith("'"):
        assert rhs.endswith("'")
        return rhs[1:-1].replace("''", "'")
    if rhs in ("true", "false"):
        return rhs == "true"
    if rhs.startswith("["):
        assert rhs.endswith("]") and rhs.count("[") == 1 and rhs.count("]") == 1
        body = rhs[1:-1].strip()
        if not body:
            return []
        rows = [row.strip() for row in body.split(";")]
        assert re.fullmatch(r"[-+0-9.e, ()complex]*", body.replace(";", ","))
        vals = [eval("[" + row + "]", {"__builtins__": {}}, {"complex": complex}) for row in rows]
        return vals[0] if len(vals) == 1 else vals
    assert re.fullmatch(r"-?[0-9.]+(e[-+]?[0-9]+)?", rhs), rhs
    return float(rhs)


def _parse_matlab(text: str) -> dict[str, Any]:
    """Check the script's syntax line by line and return its variables."""
    out: dict[str, Any] = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("%"):
            continue
        m = re.fullmatch(r"([A-Za-z]\w*(?:\.[A-Za-z]\w*)?) = (.+?);(?:  % .*)?", line)
        assert m, f"not a MATLAB assignment: {line!r}"
        rhs = m.group(2)
        if not rhs.startswith("'"):
            assert "%" not in rhs
        out[m.group(1)] = _matlab_value(rhs)
    return out


@pytest.mark.parametrize("preset", ["paper", NASTY_PRESET])
def test_matlab_script_defines_every_variable(custom: tuple[Designs, SimSpec], preset: str) -> None:
    d, sim = custom
    text = export_text("m", d, sim, preset)
    v = _parse_matlab(text)
    for name in M_VARIABLES:
        assert name in v, name
    assert v["K_fsf"] == d.fsf.K.tolist()
    assert v["K_lqr"] == d.lqr.K.tolist()
    assert v["A"] == d.A.tolist()
    assert v["B"] == [[b] for b in np.ravel(d.B)]  # a column vector
    assert (v["Kp_swing"], v["Kd_swing"]) == (d.swingup.Kp, d.swingup.Kd)
    assert (v["Ts"], v["Ki"], v["za"], v["zb"], v["Ko"], v["zc"]) == (0.01, 80.0, 0.8, 0.9, -12.0, 0.9)
    for key, value in d.params.to_dict().items():
        assert v[key] == value
    assert [p for (p,) in v["poles_fsf"]] == pytest.approx(list(d.fsf.poles))
    assert v["design_inputs.R"] == 0.7 and v["design_inputs.pid_outer"] == [-12.0, 0.9]
    assert v["sim_inputs.model"] == "full" and v["sim_inputs.impulse_time"] == 1.0
    assert v["preset"] == " ".join(preset.split())
    # units and provenance are in the comments
    assert "[V/rad, V/rad, V s/rad, V s/rad]" in text and "Ackermann" in text
    assert "% armature resistance [ohm]" in text


def test_exports_describe_how_the_gains_were_made(designs: Designs) -> None:
    for fmt in ("m", "h", "py"):
        text = export_text(fmt, designs, SimSpec(), "paper")
        assert "ITAE poles at omega0 = 10.0 rad/s" in text
        assert "Q = diag([6.0, 1.0, 1.0, 0.0]), R = 1.0" in text
        assert "Preset: paper; nonlinear model: paper." in text


# --- exports that cannot be wired wrong (issue 8) -----------------------------------------------

SELFTEST_PROGRAM = """#include <stdio.h>
%s
#include "rip_gains.h"

int main(void) {
    int fail = rip_selftest();
    printf("%%d\\n", fail);
    return fail;
}
"""

# firmware laws, each defined before the include as the header documents
LAWS = {
    "header": "",
    # the same sum in single precision, as a microcontroller without a double FPU computes it
    "float": "static double law(const double *K, const double *x, int n) {\n"
    "    float u = 0.0f; int i; for (i = 0; i < n; ++i) u -= (float)K[i] * (float)x[i]; return u; }\n"
    "#define RIP_U(K, x, n) law(K, x, n)",
    "sign": "static double law(const double *K, const double *x, int n) {\n"
    "    double u = 0.0; int i; for (i = 0; i < n; ++i) u += K[i] * x[i]; return u; }\n"
    "#define RIP_U(K, x, n) law(K, x, n)",
    # theta and alpha swapped: a wiring error
    "order": "static double law(const double *K, const double *x, int n) {\n"
    "    double u = -(K[0] * x[1] + K[1] * x[0]); int i;\n"
    "    for (i = 2; i < n; ++i) u -= K[i] * x[i];\n    return u; }\n"
    "#define RIP_U(K, x, n) law(K, x, n)",
    # the delay state ignored: the discrete gains are used as if they were 4-entry ones
    "no_past": "static double law(const double *K, const double *x, int n) {\n"
    "    double u = 0.0; int i; (void)n; for (i = 0; i < 4; ++i) u -= K[i] * x[i]; return u; }\n"
    "#define RIP_U(K, x, n) law(K, x, n)",
}
# rip_selftest's bits: 1 FSF, 2 LQR, 4 discrete FSF, 8 discrete LQR
EXPECTED_FAIL = {"header": 0, "float": 0, "sign": 15, "order": 15, "no_past": 12}


@pytest.mark.parametrize("law", list(LAWS))
def test_c_self_test_compiles_runs_and_catches_a_wrong_law(
    tmp_path: Path, custom: tuple[Designs, SimSpec], law: str
) -> None:
    assert GCC, "gcc must be installed (apt-get install gcc; .ci/run does)"
    d, sim = custom
    (tmp_path / "rip_gains.h").write_text(export_text("h", d, sim, "paper"))
    (tmp_path / "t.c").write_text(SELFTEST_PROGRAM % LAWS[law])
    flags = ["-Wall", "-Werror", "-Wextra", "-pedantic", "-std=c99"]
    proc = subprocess.run([GCC, *flags, "t.c", "-o", "t"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "t")], capture_output=True, text=True)
    assert int(run.stdout) == run.returncode == EXPECTED_FAIL[law], law


def test_self_test_values_are_minus_k_x_test(custom: tuple[Designs, SimSpec]) -> None:
    d, sim = custom
    st = _no_nan(export_text("json", d, sim))["selftest"]
    x = np.array(SELFTEST_X)
    xa = np.concatenate([x, SELFTEST_U_PAST[:1]])  # one sample of delay: u[k-1]
    assert st["x"] == list(SELFTEST_X) and st["u_past"] == [SELFTEST_U_PAST[0]]
    assert st["tolerance_V"] == SELFTEST_TOL
    expected = {
        "fsf": -(d.fsf.K @ x),
        "lqr": -(d.lqr.K @ x),
        "fsf_discrete": -(d.discrete.fsf.K @ xa),
        "lqr_discrete": -(d.discrete.lqr.K @ xa),
    }
    assert st["u"] == pytest.approx(expected, rel=1e-15, abs=1e-15)
    # the self-test tells the gains apart, and a sign error by 2 |u| >> the tolerance
    assert len({round(u, 6) for u in expected.values()}) == 4
    assert min(abs(u) for u in expected.values()) > 100 * SELFTEST_TOL


def test_json_states_the_loop_and_both_gain_sets(custom: tuple[Designs, SimSpec]) -> None:
    d, sim = custom
    data = _no_nan(export_text("json", d, sim))
    loop = data["loop"]
    assert loop["sample_period_s"] == 0.01
    assert loop["delay_assumed"] == {"continuous_samples": 0, "discrete_samples": 1, "discrete_s": 0.01}
    assert loop["simulated_delay_s"] == 0.01
    assert loop["state"] == ["theta", "alpha", "theta_dot", "alpha_dot"]
    assert loop["state_units"] == ["rad", "rad", "rad/s", "rad/s"]
    assert "u = -K x" in loop["sign_convention"] and "alpha = 0 upright" in loop["sign_convention"]
    assert loop["encoder_counts"] == 2048 and loop["counts_to_rad"] == 2 * math.pi / 2048
    disc = data["discrete"]
    assert disc["ts"] == 0.01 and disc["delay_samples"] == 1
    assert disc["state"] == ["theta", "alpha", "theta_dot", "alpha_dot", "u[k-1]"]
    assert disc["lqr"]["K"] == d.discrete.lqr.K.tolist() and disc["fsf"]["K"] == d.discrete.fsf.K.tolist()
    assert data["lqr"]["K"] == d.lqr.K.tolist()  # the continuous ones, side by side
    z = np.array(disc["lqr"]["poles_z"])
    np.testing.assert_array_equal(z[:, 0] + 1j * z[:, 1], d.discrete.lqr.poles)
    # the new inputs load back
    state = load_json(export_text("json", d, sim))
    assert (state.design.ts_fb, state.design.delay_samples) == (0.01, 1)
    assert (state.sim.delay, state.sim.counts, state.sim.discrete) == (0.01, 2048, True)
    # without simulation inputs the encoder is the default 4096 counts
    assert _no_nan(export_text("json", d))["loop"]["encoder_counts"] == 4096


@pytest.mark.parametrize("fmt", ["m", "h", "py"])
def test_every_format_states_period_delay_order_signs_and_units(
    custom: tuple[Designs, SimSpec], fmt: str
) -> None:
    d, sim = custom
    text = " ".join(export_text(fmt, d, sim, "paper").split())
    for phrase in (
        "Sample period of the FSF/LQR loop ts_fb = 0.01 s",
        "Delay assumed: none by the continuous designs",
        "1 sample(s) = 0.01 s by the discrete designs",
        "x_d = [theta, alpha, theta_dot, alpha_dot, u[k-1]]",
        "State order x = [theta, alpha, theta_dot, alpha_dot], units [rad, rad, rad/s, rad/s]",
        "Sign convention: u = -K x [V]",
        "alpha = 0 upright",
        "positive V accelerates the arm towards +theta",
        "Units: SI",
        "Encoder: 2048 counts/rev",
    ):
        assert phrase in text, (fmt, phrase)


def test_matlab_and_python_exports_carry_the_discrete_gains(
    tmp_path: Path, custom: tuple[Designs, SimSpec]
) -> None:
    d, sim = custom
    v = _parse_matlab(export_text("m", d, sim, "paper"))
    assert v["K_fsf_d"] == d.discrete.fsf.K.tolist() and v["K_lqr_d"] == d.discrete.lqr.K.tolist()
    assert v["ts_fb"] == 0.01 and v["delay_samples"] == 1.0 and v["counts_to_rad"] == 2 * math.pi / 2048
    assert v["x_test"] == list(SELFTEST_X) and v["u_past_test"] == [SELFTEST_U_PAST[0]]
    assert v["u_test_lqr_discrete"] == pytest.approx(-(d.discrete.lqr.K @ [*SELFTEST_X, SELFTEST_U_PAST[0]]))
    path = tmp_path / "rip_gains.py"
    path.write_text(export_text("py", d, sim, "paper"))
    mod = _import_file(path)
    assert mod.K_lqr_d == d.discrete.lqr.K.tolist() and mod.ts_fb == 0.01 and mod.delay_samples == 1
    assert mod.state_d[-1] == "u[k-1]" and mod.counts_to_rad == 2 * math.pi / 2048
    x = [*mod.x_test, *mod.u_past_test]
    assert (
        abs(-sum(k * xi for k, xi in zip(mod.K_lqr_d, x, strict=True)) - mod.u_test["lqr_discrete"]) < 1e-12
    )


# --- the compensator the firmware runs, in the m and py exports (issue 16) ---------------

COMP_CASES = [
    ("lqr", "kalman", False),
    ("fsf", "observer", False),
    ("lqr", "derivative", True),
    ("fsf", "kalman", True),
    ("pid", None, False),
]


def _export_comp(controller: str, est: str | None, discrete: bool):
    from rip_dash.design import EstimatorSpec
    from rip_dash.firmware.adapter import firmware_compensator

    params = load_preset("paper-pid" if controller == "pid" else "qube-servo-2")
    d = design_all(params, DesignSpec(delay_samples=1) if discrete else None)
    sim = SimSpec(controller=controller, quantize=True, counts=2048, discrete=discrete, noise_std=1e-4)
    comp = firmware_compensator(d, sim, controller, EstimatorSpec(est) if est else None)
    return d, sim, comp


def _matlab_struct(text: str, name: str) -> dict[str, Any]:
    """The fields ``name.X = ...;`` of the script (cells of strings as lists)."""
    out: dict[str, Any] = {}
    for m in re.finditer(rf"^{name}\.(\w+) = (.+?);(?:  % .*)?$", text, flags=re.M):
        rhs = m.group(2)
        if rhs.startswith("{"):
            out[m.group(1)] = re.findall(r"'((?:[^']|'')*)'", rhs)
        else:
            out[m.group(1)] = _matlab_value(rhs)
    return out


def _random_y(n: int, seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([np.cumsum(rng.normal(0, 2e-3, n)), np.cumsum(rng.normal(0, 2e-3, n))])


@pytest.mark.parametrize(("controller", "est", "discrete"), COMP_CASES)
def test_matlab_export_carries_the_compensator(controller: str, est: str | None, discrete: bool) -> None:
    """Octave is not installed here: the script's numbers are parsed back and compared with the
    design core's Compensator, bit for bit (shortest round-trip literals)."""
    d, sim, comp = _export_comp(controller, est, discrete)
    text = export_text("m", d, sim, "qube-servo-2", comp=comp)
    v = _matlab_struct(text, "comp")
    for key in ("Ac", "Bc", "Cc", "Dc"):
        np.testing.assert_array_equal(np.reshape(v[key], getattr(comp, key).shape), getattr(comp, key))
    np.testing.assert_array_equal(np.ravel(v["Ec"]), comp.Ec)
    np.testing.assert_array_equal(np.ravel(v["alpha_shift"]), comp.alpha_shift)
    assert v["ts"] == comp.ts and v["delay"] == comp.delay and v["states"] == list(comp.states)
    assert v["estimator"] == (est or "") and v["controller"] == controller
    if est is None:
        assert v["Cx"] == [] and v["L"] == [] and v["K"] == []
    else:
        np.testing.assert_array_equal(np.reshape(v["Cx"], (4, comp.n_states)), comp.Cx)
        np.testing.assert_array_equal(np.reshape(v["Dx"], (4, 2)), comp.Dx)
        np.testing.assert_array_equal(np.ravel(v["K"]), comp.K)
        if est != "derivative":
            np.testing.assert_array_equal(np.reshape(v["L"], (4, 2)), comp.design.L)
            assert [p for (p,) in v["poles_z"]] == list(comp.design.poles)
        if est == "kalman":
            assert v["Q"] == comp.design.Q and np.reshape(v["R"], (2, 2))[0, 0] == comp.design.R[0, 0]
    assert "sys_comp = ss(comp.Ac, comp.Bc, comp.Cc, comp.Dc, comp.ts, 'StateName', comp.states" in text
    assert ("sys_est = ss(" in text) and text.count("if ") == text.count("end\n") - 1  # try/end block


@pytest.mark.parametrize(("controller", "est", "discrete"), COMP_CASES)
def test_python_export_carries_the_compensator_and_its_step(
    tmp_path: Path, controller: str, est: str | None, discrete: bool
) -> None:
    d, sim, comp = _export_comp(controller, est, discrete)
    path = tmp_path / f"rip_comp_{controller}_{est}.py"
    path.write_text(export_text("py", d, sim, "qube-servo-2", comp=comp))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    np.testing.assert_array_equal(mod.compensator["Ac"], comp.Ac)
    assert mod.compensator["estimator"] == est and mod.compensator["ts"] == comp.ts
    sys_comp = mod.sys_comp  # python-control's StateSpace of the same compensator, at its ts
    assert isinstance(sys_comp, ct.StateSpace) and sys_comp.dt == comp.ts
    np.testing.assert_array_equal(sys_comp.A, comp.Ac)
    np.testing.assert_array_equal(sys_comp.D, comp.Dc)
    assert [sys_comp.state_labels[i] for i in range(comp.n_states)] == list(comp.states)
    # the plain-Python step against Compensator.step: saturated at times, through a wrap of alpha
    Y = _random_y(3000)
    step = mod.CompensatorStep()
    step.start(*Y[0])
    x = comp.initial_state(Y[0])
    assert step.x == pytest.approx(list(x), abs=0.0)
    for k, y in enumerate(Y):
        if k == 1500:
            step.wrap(1)
            x = x + comp.alpha_shift
        v = min(max(comp.output(x, y), -2.0), 2.0)
        x, u = comp.step(x, y, applied=v)
        u_py = step.step(float(y[0]), float(y[1]), v)
        assert u_py == pytest.approx(u, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(step.x, x, rtol=1e-10, atol=1e-12)
    if est is not None:
        np.testing.assert_allclose(step.estimate(*Y[-1]), comp.estimate(x, Y[-1]), rtol=1e-10, atol=1e-12)


def test_cli_m_and_py_exports_carry_the_compensator(capsys: pytest.CaptureFixture[str]) -> None:
    from rip_dash.cli import main

    assert main(["export", "--format", "m", "--estimator", "observer", "--observer-speed", "3"]) == 0
    m = capsys.readouterr().out
    assert "comp.estimator = 'observer';" in m and "sys_comp = ss(" in m
    assert main(["export", "--format", "py", "--controller", "pid", "--preset", "paper-pid"]) == 0
    py = capsys.readouterr().out
    assert "class CompensatorStep" in py and "'controller': 'pid'" in py
    assert main(["export", "--format", "h"]) == 0
    assert "compensator" not in capsys.readouterr().out.lower()  # the gains header stays as it is
