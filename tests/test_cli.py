"""The ``rip-dash`` command line: design, simulate, export, serve and bad input."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rip_dash.cli import main
from rip_dash.design import DesignSpec, default_design, design_all
from rip_dash.export import load_json
from rip_dash.plant.params import OPTIONAL_PARAMS, PARAM_INFO, load_preset
from rip_dash.sim.simulate import MODE_NAMES, SimSpec, simulate

PAPER_FSF = [-8.9144, 32.6339, -5.1506, 5.7392]
PAPER_LQR = [-2.4495, 27.5815, -2.5505, 3.9197]
REPO = Path(__file__).resolve().parents[1]


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``main(args)`` -> (exit status, stdout, stderr)."""
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def strict_json(text: str) -> Any:
    def reject(name: str) -> None:
        raise AssertionError(f"{name} in JSON output")

    return json.loads(text, parse_constant=reject)


def design_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, Any]:
    rc, out, err = run(capsys, "design", *args, "--json")
    assert rc == 0, err
    return strict_json(out)


def cplx(pairs: list[list[float]]) -> np.ndarray:
    a = np.array(pairs, dtype=float)
    assert a.ndim == 2 and a.shape[1] == 2
    return a[:, 0] + 1j * a[:, 1]


# --- design ----------------------------------------------------------------------------


def test_design_json_reproduces_the_paper(capsys: pytest.CaptureFixture[str]) -> None:
    data = design_json(capsys)
    np.testing.assert_allclose(data["fsf"]["K"], PAPER_FSF, rtol=5e-4)
    np.testing.assert_allclose(data["lqr"]["K"], PAPER_LQR, rtol=5e-4)
    assert data["params"] == load_preset("paper").to_dict()
    assert set(data["params"]) == set(PARAM_INFO) - set(OPTIONAL_PARAMS)  # absent lp, Jp: the rod
    A, B = np.array(data["A"]), np.array(data["B"])
    assert A.shape == (4, 4) and B.shape == (4, 1)
    for tag, K in (("fsf", data["fsf"]["K"]), ("lqr", data["lqr"]["K"])):
        poles = cplx(data[tag]["poles"])
        assert poles.shape == (4,)
        np.testing.assert_allclose(
            np.sort_complex(np.linalg.eigvals(A - B @ np.array([K]))), np.sort_complex(poles)
        )
    # the FSF poles are the ITAE 4th-order poles at 10 rad/s: s^4 + 24.1 s^3 + 493 s^2 + 5140 s + 10000
    np.testing.assert_allclose(
        np.poly(cplx(data["fsf"]["poles"])).real, [1, 24.1, 493, 5140, 10000], rtol=1e-9
    )
    assert data["swingup"]["Kp"] > 0 and math.isfinite(data["swingup"]["Kd"])
    assert data["pid"]["ts"] == 0.01
    assert cplx(data["pid"]["closed_loop_poles"]).shape == (8,)
    assert data["preset"] == "paper"


def test_design_human_summary_has_gains_to_4_decimals(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "design")
    assert rc == 0 and err == ""
    assert "K     = [-8.9151, 32.6294, -5.1507, 5.7393]" in out  # FSF
    assert "K     = [-2.4495, 27.5834, -2.5505, 3.9198]" in out  # LQR
    assert "Kp = 57.5687 V/rad" in out
    assert "closed loop: marginal" in out and "Ts = 0.01 s" in out


def test_design_paper_pid_preset(capsys: pytest.CaptureFixture[str]) -> None:
    data = design_json(capsys, "--preset", "paper-pid")
    assert data["preset"] == "paper-pid"
    assert data["params"] == load_preset("paper-pid").to_dict()
    assert data["pid"]["stable"] is True
    assert data["pid"]["stability"] == "marginal"  # the pole at z = 1 (docs/model.md §6)


@pytest.mark.parametrize(
    "args",
    [
        ["--pid-outer=-12,0.9", "--pid-inner=70,0.7,0.85"],
        ["--pid-outer", "-12,0.9", "--pid-inner", "70,0.7,0.85"],
        ["--pid-outer", "-12, 0.9", "--pid-inner", "70,0.7,0.85"],
    ],
)
def test_negative_vector_values(capsys: pytest.CaptureFixture[str], args: list[str]) -> None:
    data = design_json(capsys, *args)
    assert data["design"]["pid_outer"] == [-12.0, 0.9]
    assert (data["pid"]["Ko"], data["pid"]["zc"]) == (-12.0, 0.9)
    assert (data["pid"]["Ki"], data["pid"]["za"], data["pid"]["zb"]) == (70.0, 0.7, 0.85)


def test_design_options_reach_the_designs(capsys: pytest.CaptureFixture[str]) -> None:
    data = design_json(
        capsys, "--omega0", "12", "--q", "2,1,0.5,0", "--r", "0.5", "--ts", "0.005", "--set", "m=0.2",
        "--set", "zeta=0.7", "--set", "catch_exit_deg=20",
    )  # fmt: skip
    params = load_preset("paper").replace(m=0.2)
    spec = DesignSpec(omega0=12, q=(2, 1, 0.5, 0), R=0.5, ts=0.005, zeta=0.7, catch_exit_deg=20)
    d = design_all(params, spec)
    assert data["params"]["m"] == 0.2
    assert data["design"] == spec.to_dict()
    np.testing.assert_allclose(data["fsf"]["K"], d.fsf.K, rtol=1e-12)
    np.testing.assert_allclose(data["lqr"]["K"], d.lqr.K, rtol=1e-12)
    assert data["swingup"]["Kp"] == pytest.approx(d.swingup.Kp, rel=1e-12)
    assert data["pid"]["ts"] == 0.005


def test_user_poles_with_negative_and_complex_values(capsys: pytest.CaptureFixture[str]) -> None:
    data = design_json(capsys, "--poles", "-5,-6,-3+4j,-3-4j")
    A, B = np.array(data["A"]), np.array(data["B"])
    K = np.array([data["fsf"]["K"]])
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A - B @ K)), np.sort_complex([-5, -6, -3 + 4j, -3 - 4j])
    )


def test_params_from_a_preset_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "heavy.json"
    f.write_text(json.dumps({"params": {"m": 0.2, "Vmax": 12}}))
    data = design_json(capsys, "--params", str(f))
    assert data["params"] == load_preset("paper").replace(m=0.2, Vmax=12).to_dict()
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"m": 0.15}))
    assert design_json(capsys, "--params", str(bare))["params"]["m"] == 0.15


# --- bad input -----------------------------------------------------------------------------

BAD_INPUTS = [
    ["design", "--preset", "nope"],
    ["design", "--set", "foo=1"],
    ["design", "--set", "m=-0.1"],
    ["design", "--set", "m=abc"],
    ["design", "--set", "m=nan"],
    ["design", "--set", "m"],
    ["design", "--set", "L=0"],
    ["design", "--set", "eta=0"],  # no motor: uncontrollable
    ["design", "--set", "zeta=1.5"],
    ["design", "--omega0", "0"],
    ["design", "--omega0", "-3"],
    ["design", "--omega0", "abc"],
    ["design", "--omega0", "nan"],
    ["design", "--omega0", "inf"],
    ["design", "--omega0"],
    ["design", "--r", "0"],
    ["design", "--r", "-1"],
    ["design", "--q", "1,2,3"],
    ["design", "--q", "1,2,3,4,5"],
    ["design", "--q", "1,x,3,4"],
    ["design", "--q", "-1,1,1,0"],
    ["design", "--pid-inner", "80,0.8"],
    ["design", "--pid-outer=-15"],
    ["design", "--pid-outer", "-15,0.9,1"],
    ["design", "--ts", "0"],
    ["design", "--ts", "-0.01"],
    ["design", "--poles", "-1,-2,-3"],
    ["design", "--poles", "-1,-2,-3+1j,-4"],
    ["design", "--poles", "a,b,c,d"],
    ["design", "--params", "/nonexistent/file.json"],
    ["design", "--preset", "paper", "--params", "x.json"],
    ["design", "--bogus"],
    ["design", "extra"],
    ["simulate", "--controller", "magic"],
    ["simulate", "--model", "toy"],
    ["simulate", "--duration", "-1"],
    ["simulate", "--duration", "0"],
    ["simulate", "--duration", "ten"],
    ["simulate", "--x0", "0,0.1"],
    ["simulate", "--x0", "0,nan,0,0"],
    ["simulate", "--dt", "0"],
    ["simulate", "--noise", "-0.1"],
    ["simulate", "--seed", "-1"],
    ["simulate", "--seed", "1.5"],
    ["simulate", "--impulse-time", "99"],
    ["simulate", "--controller", "pid", "--ts", "0.0015"],
    ["simulate", "--csv", "-", "--json"],
    ["simulate", "--csv", "/nonexistent/dir/run.csv"],
    # issue 8: the loop as a rig runs it, and extreme design inputs
    ["simulate", "--delay", "0.0015"],
    ["simulate", "--delay", "-0.01"],
    ["simulate", "--delay", "5"],
    ["simulate", "--counts", "1", "--quantize"],
    ["simulate", "--counts", "2.5"],
    ["simulate", "--ts-fb", "0.0025"],
    ["simulate", "--ts-fb", "0.01", "--delay", "0.005"],
    ["design", "--ts-fb", "0"],
    ["design", "--delay-samples", "9"],
    ["simulate", "--omega0", "1e308"],
    ["simulate", "--r", "1e-308"],
    ["simulate", "--poles", "1e308,-1,-2,-3"],
    ["simulate", "--pid-inner", "1e308,1,1"],
    ["simulate", "--set", "Rm=1e-100"],
    ["simulate", "--set", "L=1e-300"],
    ["export"],
    ["export", "--format", "xls"],
    ["export", "--format", "json", "-o", "/nonexistent/dir/x.json"],
    ["serve", "--preset", "nope"],
    ["serve", "--port", "70000"],
    ["serve", "--port", "-1"],
    ["frobnicate"],
    [],
]


@pytest.mark.parametrize("args", BAD_INPUTS, ids=lambda a: " ".join(a) or "(nothing)")
def test_bad_input_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], args: list[str]) -> None:
    rc, out, err = run(capsys, *args)
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rip-dash: error: ") and len(lines[0]) > len("rip-dash: error: ") + 5
    assert "Traceback" not in err


def test_bad_messages_say_what_is_wrong(capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        ("design", "--preset", "nope"): "unknown preset 'nope'",
        ("design", "--set", "foo=1"): "unknown --set key 'foo'",
        ("design", "--set", "m=-0.1"): "parameter m",
        ("design", "--set", "eta=0"): "not controllable",
        ("design", "--r", "0"): "R must be > 0",
        ("design", "--omega0", "0"): "omega0 must be > 0",
        ("design", "--omega0", "nan"): "finite",
        ("design", "--q", "1,2,3"): "expected 4 comma-separated numbers",
        ("simulate", "--duration", "-1"): "duration",
        ("simulate", "--controller", "magic"): "unknown controller 'magic'",
        ("simulate", "--model", "toy"): "unknown model 'toy'",
        ("design", "--params", "/nonexistent/file.json"): "cannot read",
    }
    for args, text in cases.items():
        rc, _, err = run(capsys, *args)
        assert rc == 2 and text in err, (args, err)


def test_unreadable_and_malformed_params_files(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{oops")
    neg = tmp_path / "neg.json"
    neg.write_text(json.dumps({"params": {"m": -1}}))
    export = tmp_path / "export.json"
    export.write_text(json.dumps({"params": {}, "design": {"R": -2}}))
    binary = tmp_path / "bin.json"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)  # valid JSON, deeper than Python's recursion limit
    folder = tmp_path / "folder.json"
    folder.mkdir()
    cases = {
        "--params": [
            (bad, "not valid JSON"),
            (neg, "parameter m"),
            (export, "R must be > 0"),
            (binary, "UTF-8"),
            (deep, "nested too deeply"),
            (folder, f"cannot read {str(folder)!r}"),  # a directory
        ],
        "--preset": [  # a preset may be a file too
            (bad, "not valid JSON"),
            (binary, "UTF-8"),
            (deep, "nested too deeply"),
            (folder, f"cannot read preset file {str(folder)!r}"),
        ],
    }
    for option, files in cases.items():
        for f, text in files:
            rc, out, err = run(capsys, "design", option, str(f))
            assert rc == 2 and out == "" and len(err.splitlines()) == 1, (option, f, err)
            assert err.startswith("rip-dash: error: ") and text in err, (option, f, err)


@pytest.mark.parametrize(
    "args",
    [
        ["design", "--preset", "nope"],
        ["design", "--set", "eta=0"],
        ["simulate", "--duration=-1"],
        ["design", "--pid-outer", "x,1"],
    ],
)
def test_bad_input_through_a_real_process(args: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rip_dash", *args], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("rip-dash: error: ")
    assert "Traceback" not in proc.stderr


AS_LIMIT = 1536 << 20  # 1.5 GB of address space: a grid or result rows of 10^10 runs would fail loudly


def _small_address_space() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            [
                "roa",
                "--controller",
                "lqr",
                "--alpha-deg",
                "-40:40:100000",
                "--alpha-dot-deg",
                "-400:400:100000",
            ],
            "10^10 cells ≈ ",
        ),
        (["robustness", "--samples", "100000000000"], "3×10^11 runs ≈ "),
        (["qmap", "--x", "0.1:100:100000", "--y", "0.1:100:100000"], "10^10 designs ≈ "),
        (["robustness", "--samples", "10000000"], "use --dask for more"),  # 3 x 10^7: Dask's reach
        # 6 x 10^5 runs of 3 x 10^5 samples: within the count, not within the hour
        (["robustness", "--samples", "200000", "--duration", "30", "--dt", "0.0001"], "of work locally"),
        (["report", "--samples", "1000000", "-o", "{tmp}/r.html"], "in a report"),
    ],
)
def test_sweeps_too_large_are_refused_before_any_work(args: list[str], message: str, tmp_path: Path) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    proc = subprocess.run(
        [sys.executable, "-m", "rip_dash", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=_small_address_space,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == "" and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("rip-dash: error: ") and message in proc.stderr
    assert f"on {os.cpu_count()} cores" in proc.stderr and "at most" in proc.stderr
    assert not list(tmp_path.iterdir())  # the report wrote nothing


def test_sweep_help_documents_the_size_limits(capsys: pytest.CaptureFixture[str]) -> None:
    for command in ("robustness", "roa", "qmap", "report"):
        rc, text, _ = run(capsys, command, "--help")
        out = " ".join(text.split())
        assert rc == 0
        assert "at most 10^" in out and "0.42 ms per 5 s run" in out, command
        if command != "report":
            assert "with --dask at most 10^9 runs" in out


def test_help_and_version(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "design" in out and "simulate" in out and "export" in out and "serve" in out
    rc, out, _ = run(capsys, "simulate", "--help")
    assert rc == 0 and "--controller" in out and "--csv" in out
    rc, out, _ = run(capsys, "--version")
    assert rc == 0 and out.startswith("rip-dash ")


# --- simulate ---------------------------------------------------------------------------------


def read_csv(text: str) -> tuple[list[str], np.ndarray, list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    data = np.array([[float(v) for v in r[:6]] for r in body])
    return header, data, [r[6] for r in body]


def test_simulate_csv_rows_units_and_held_voltage(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    rc, out, err = run(
        capsys,
        "simulate",
        "--controller",
        "lqr",
        "--x0",
        "-0.1,0.05,0,0",
        "--duration",
        "1",
        "--csv",
        str(path),
    )
    assert rc == 0, err
    assert "balanced" in out  # the human summary still goes to stdout
    header, data, modes = read_csv(path.read_text())
    assert header == ["t", "theta", "alpha", "theta_dot", "alpha_dot", "u", "mode"]
    assert data.shape == (1001, 6)  # one row per 1 ms controller sample, both ends included
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.001, atol=1e-9)
    np.testing.assert_allclose(data[0, 1:5], [-0.1, 0.05, 0.0, 0.0])  # radians, as given
    assert set(modes) <= set(MODE_NAMES) and modes[0] == "balance"
    # u is the voltage held from this row's t: the LQR law on this row's state, saturated
    K = design_all(load_preset("paper")).lqr.K
    np.testing.assert_allclose(data[:, 5], np.clip(-data[:, 1:5] @ K, -10, 10), rtol=1e-8, atol=1e-8)
    # and it is what the simulator applied
    ref = simulate(
        design_all(load_preset("paper")), SimSpec(controller="lqr", x0=(-0.1, 0.05, 0, 0), duration=1)
    )
    np.testing.assert_allclose(data[:, 5], ref.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(data[:, 1:5], ref.x, rtol=1e-9, atol=1e-9)


def test_simulate_pid_voltage_is_held_for_its_sample_time(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(
        capsys, "simulate", "--preset", "paper-pid", "--controller", "pid", "--duration", "0.5", "--csv", "-"
    )
    assert rc == 0, err
    _, data, modes = read_csv(out)
    u = data[:, 5]
    assert set(modes) == {"balance"}
    # the PID runs at Ts = 0.01 s = 10 rows: u changes only at rows 0, 10, 20, ...
    changes = np.nonzero(np.diff(u) != 0)[0] + 1
    assert changes.size > 10 and np.all(changes % 10 == 0)


def test_simulate_csv_to_stdout_only(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "simulate", "--duration", "0.01", "--csv", "-")
    assert rc == 0 and err == ""
    assert out.splitlines()[0] == "t,theta,alpha,theta_dot,alpha_dot,u,mode"
    assert len(out.splitlines()) == 1 + 11


def test_simulate_json_metrics_and_status(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(
        capsys, "simulate", "--controller", "fsf", "--model", "full", "--duration", "3", "--json"
    )
    assert rc == 0, err
    data = strict_json(out)
    assert data["status"] == "ok" and data["balanced"] is True
    assert isinstance(data["message"], str) and data["message"]
    assert data["catch_times"] == []
    m = data["metrics"]
    for sig in ("alpha", "theta"):
        assert set(m[sig]) >= {"rise_time", "settling_time", "overshoot", "ss_error", "peak"}
    assert 5.0 <= m["alpha"]["peak"] < 10.0  # released from 5 deg
    assert 0 < m["alpha"]["settling_time"] < 3
    assert 0 < m["peak_voltage"] <= 10
    assert m["catch_time"] == 0.0
    assert data["sim"]["controller"] == "fsf" and data["sim"]["model"] == "full"


def test_simulate_json_swingup_and_options(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(
        capsys, "simulate", "--controller", "lqr", "--swingup", "--x0", "0,3.141592653589793,0,0",
        "--duration", "10", "--impulse-time", "8", "--impulse", "-0.5", "--quantize", "--noise", "0.001",
        "--seed", "3", "--json",
    )  # fmt: skip
    assert rc == 0, err
    data = strict_json(out)
    assert data["status"] == "ok" and data["balanced"] is True
    assert len(data["catch_times"]) >= 1 and 0 < data["catch_times"][0] < 8
    assert data["metrics"]["catch_time"] == pytest.approx(data["catch_times"][0])
    assert data["metrics"]["peak_voltage"] <= 10
    sim = data["sim"]
    given = {"swingup": True, "quantize": True, "impulse_time": 8.0, "impulse": -0.5}
    given |= {"noise_std": 0.001, "seed": 3}
    assert {k: sim[k] for k in given} == given


def test_simulate_json_writes_null_not_nan(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(
        capsys, "simulate", "--controller", "none", "--x0", "0,0.3,0,0", "--duration", "0.5", "--json"
    )
    assert rc == 0
    assert "NaN" not in out
    data = strict_json(out)
    assert data["metrics"]["catch_time"] is None  # never balanced
    assert data["balanced"] is False


def test_simulate_uses_design_options(capsys: pytest.CaptureFixture[str]) -> None:
    # a much heavier R gives a slower LQR; the design options must reach the simulation
    _, out, _ = run(capsys, "simulate", "--r", "100", "--duration", "4", "--json")
    slow = strict_json(out)["metrics"]["theta"]["peak"]
    _, out, _ = run(capsys, "simulate", "--duration", "4", "--json")
    fast = strict_json(out)["metrics"]["theta"]["peak"]
    assert slow != pytest.approx(fast, rel=1e-3)


def test_simulate_without_a_controller_needs_no_design(capsys: pytest.CaptureFixture[str]) -> None:
    """eta = 0 (no motor coupling) is a legal, passive plant: uncontrollable, so no design, but
    the open loop simulates."""
    rc, _, err = run(capsys, "simulate", "--set", "eta=0")  # the LQR needs a design: it fails
    assert rc == 2 and "not controllable" in err
    rc, out, err = run(
        capsys, "simulate", "--controller", "none", "--set", "eta=0", "--duration", "1", "--json"
    )
    assert rc == 0, err
    data = strict_json(out)
    assert data["status"] == "ok" and data["message"] == "open loop (no controller)"
    assert data["params"]["eta"] == 0.0 and data["samples"] == 1001
    assert data["metrics"]["peak_voltage"] == 0.0
    rc, out, err = run(capsys, "simulate", "--controller", "none", "--set", "eta=0", "--swingup")
    assert rc == 0 and "open loop" in out, err


@pytest.mark.parametrize("model", ["paper", "full"])
def test_simulate_passive_plant_csv_conserves_energy(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, model: str
) -> None:
    """Beq = 0, eta = 0, V = 0: E = T + d cos(alpha) is constant (rip_dash.plant.model docstring;
    docs/model.md §4). The CSV keeps 10 significant digits, so E to about 1e-9 J; friction
    Beq = 0.004 loses 0.05 J over these 10 s."""
    from rip_dash.plant.model import energy
    from rip_dash.plant.params import PlantParams

    losses = {}
    for beq in ("0", "0.004"):
        path = tmp_path / f"passive-{beq}.csv"
        rc, _, err = run(
            capsys, "simulate", "--controller", "none", "--model", model, "--set", "eta=0", "--set",
            f"Beq={beq}", "--x0", "0,2.5,3,-2", "--duration", "10", "--csv", str(path),
        )  # fmt: skip
        assert rc == 0, err
        _, data, modes = read_csv(path.read_text())
        assert set(modes) == {"off"} and np.all(data[:, 5] == 0.0)
        E = energy(PlantParams(Beq=float(beq), eta=0.0), data[:, 1:5], model)
        losses[beq] = np.ptp(E)
    assert losses["0"] < 1e-7
    assert losses["0.004"] > 1e-2


def test_duration_is_limited_by_samples(capsys: pytest.CaptureFixture[str]) -> None:
    """At most 10^7 samples (duration / dt), said in one line; longer than the old 120 s is fine."""
    for args in (["--duration", "20000"], ["--duration", "101", "--dt", "1e-5"], ["--duration", "1e308"]):
        rc, out, err = run(capsys, "simulate", "--controller", "none", *args)
        assert rc == 2 and out == "" and len(err.splitlines()) == 1, err
        assert err.startswith("rip-dash: error: duration / dt = ") and "limit of 1e+07 samples" in err, err
    rc, out, err = run(
        capsys, "simulate", "--controller", "none", "--duration", "300", "--dt", "0.1", "--json"
    )
    assert rc == 0, err
    data = strict_json(out)
    assert data["samples"] == 3001 and data["final_time"] == pytest.approx(300.0)
    _, out, _ = run(capsys, "simulate", "--help")
    assert "10^7 samples" in " ".join(out.split())


def test_a_bug_is_not_reported_as_a_user_error(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Only RipDashError means "bad input": any other exception, a bare ValueError included,
    escapes main() as the bug it is, with no "rip-dash: error:" line and no exit 2."""
    import rip_dash.cli.design
    import rip_dash.sim.simulate

    def broken_design(*args: Any, **kwargs: Any) -> None:
        raise ValueError("an internal bug")

    def broken_simulate(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("another internal bug")

    monkeypatch.setattr(rip_dash.cli.design, "design_all", broken_design)
    with pytest.raises(ValueError, match="an internal bug"):
        main(["design"])
    monkeypatch.undo()
    monkeypatch.setattr(rip_dash.sim.simulate, "simulate", broken_simulate)
    with pytest.raises(RuntimeError, match="another internal bug"):
        main(["simulate", "--duration", "0.01"])
    assert "rip-dash: error" not in capsys.readouterr().err
    # a user error on the same paths still is one line and exit 2
    assert main(["simulate", "--duration", "-1"]) == 2


def test_a_bug_in_a_real_process_is_a_traceback_not_exit_2(tmp_path: Path) -> None:
    code = (
        "import sys, rip_dash.cli as cli, rip_dash.cli.design\n"
        "def boom(*a, **k):\n    raise KeyError('internal')\n"
        "rip_dash.cli.design.design_all = boom\n"
        "sys.exit(cli.main(['design']))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 1  # Python's status for an uncaught exception
    assert "Traceback" in proc.stderr and "KeyError: 'internal'" in proc.stderr
    assert "rip-dash: error" not in proc.stderr


def test_hostile_paths_and_hosts_are_user_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Inputs that reach the operating system: a NUL in a path (main() takes any string), a host
    this machine cannot listen on (192.0.2.1 is TEST-NET-1, RFC 5737, never local)."""
    cases = {
        ("simulate", "--duration", "0.01", "--csv", "a\0b.csv"): "cannot write",
        ("export", "--format", "py", "-o", "a\0b.py"): "cannot write",
        ("design", "--preset", "a\0b.json"): "cannot read preset file",
        ("design", "--params", "a\0b.json"): "cannot read",
        ("serve", "--host", "192.0.2.1", "--port", "0"): "cannot listen on --host '192.0.2.1'",
        ("serve", "--host", "x" * 300): "cannot listen on --host",
    }
    for args, text in cases.items():
        rc, _, err = run(capsys, *args)
        assert rc == 2 and len(err.splitlines()) == 1 and text in err, (args, err)
    assert not any(tmp_path.iterdir())


# --- export ----------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["json", "m", "h", "py"])
def test_export_to_stdout_and_file(capsys: pytest.CaptureFixture[str], tmp_path: Path, fmt: str) -> None:
    rc, out, err = run(capsys, "export", "--format", fmt, "--pid-outer", "-12,0.9")
    assert rc == 0 and err == ""
    assert "-12.0" in out
    target = tmp_path / f"gains.{fmt}"
    rc, out2, err = run(capsys, "export", "--format", fmt, "--pid-outer", "-12,0.9", "-o", str(target))
    assert rc == 0 and out2 == ""
    assert target.read_text() == out
    rc, _, _ = run(capsys, "export", "--format", fmt, "-o", str(tmp_path))  # a directory: default name
    assert rc == 0 and (tmp_path / f"rip_gains.{fmt}").exists()


def test_export_json_round_trip_through_design_params(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    f = tmp_path / "exported.json"
    args = [
        "--preset",
        "paper-pid",
        "--omega0",
        "12",
        "--q",
        "3,1,1,0.1",
        "--pid-outer=-12,0.9",
        "--set",
        "m=0.13",
    ]
    rc, _, err = run(
        capsys, "export", "--format", "json", *args, "--model", "full", "--controller", "pid", "-o", str(f)
    )
    assert rc == 0, err
    state = load_json(f.read_text())
    assert state.preset == "paper-pid"
    assert state.params == load_preset("paper-pid").replace(m=0.13)
    # the preset's own design defaults (docs/model.md §8.4) with the options given
    preset_defaults = default_design(load_preset("paper-pid"))
    assert state.design == preset_defaults.replace(omega0=12, q=(3, 1, 1, 0.1), pid_outer=(-12, 0.9))
    assert state.sim == SimSpec(model="full", controller="pid", estimator="true")  # the preset's estimator
    original = design_json(capsys, *args)
    again = design_json(capsys, "--params", str(f))
    for key in ("params", "design", "A", "B", "fsf", "lqr", "swingup", "pid", "preset"):
        assert again[key] == original[key], key
    # options given with --params override the file's inputs
    assert design_json(capsys, "--params", str(f), "--omega0", "9")["design"]["omega0"] == 9.0
    # and a simulation from the file uses its model and controller
    rc, out, err = run(capsys, "simulate", "--params", str(f), "--duration", "0.2", "--json")
    assert rc == 0, err
    sim = strict_json(out)["sim"]
    assert (sim["model"], sim["controller"]) == ("full", "pid")


def test_design_json_output_is_loadable(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "design.json"
    _, out, _ = run(capsys, "design", "--r", "2", "--json")
    f.write_text(out)
    assert design_json(capsys, "--params", str(f)) == strict_json(out)


# --- serve and the entry points ---------------------------------------------------------------


def test_serve_calls_the_dashboard(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from rip_dash.lab.classdb import default_class_db

    calls: list[dict[str, Any]] = []
    fake = types.ModuleType("rip_dash.ui")
    fake.serve = lambda **kw: calls.append(kw)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "rip_dash.ui", fake)
    assert run(capsys, "serve")[0] == 0
    cores = os.cpu_count() or 1  # --workers: one process per core by default
    db = str(default_class_db())  # --class-db: its default, reaching every worker
    assert calls[-1] == {"host": "127.0.0.1", "port": 8080, "preset": "paper", "shared": False} | {
        "workers": cores,
        "class_db": db,
        "lab": None,
    }
    assert (
        run(capsys, "serve", "--host", "0.0.0.0", "--port", "9001", "--preset", "paper-pid", "--shared")[0]
        == 0
    )
    assert calls[-1] == {"host": "0.0.0.0", "port": 9001, "preset": "paper-pid", "shared": True} | {
        "workers": cores,
        "class_db": db,
        "lab": None,
    }
    db = str(tmp_path / "class.sqlite")  # --lab starts the teacher view: not on the user's files
    rc, out, _ = run(capsys, "serve", "--lab", "paper", "--class-db", db, "--teacher-port", "0")
    assert rc == 0 and calls[-1]["lab"] == "paper" and calls[-1]["class_db"] == db
    assert out.startswith("rip-dash: teacher view at http://127.0.0.1:")


def test_run_dash_script_is_serve(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from rip_dash.lab.classdb import default_class_db

    calls: list[dict[str, Any]] = []
    fake = types.ModuleType("rip_dash.ui")
    fake.serve = lambda **kw: calls.append(kw)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "rip_dash.ui", fake)
    monkeypatch.setattr(sys, "argv", ["run_dash.py", "--port", "8123"])
    ns: dict[str, Any] = {"__name__": "run_dash"}
    exec(compile((REPO / "run_dash.py").read_text(), "run_dash.py", "exec"), ns)
    assert ns["main"]() == 0
    cores = os.cpu_count() or 1
    expected = {"host": "127.0.0.1", "port": 8123, "preset": "paper", "shared": False, "workers": cores}
    assert calls == [expected | {"class_db": str(default_class_db()), "lab": None}]
    proc = subprocess.run(
        [sys.executable, str(REPO / "run_dash.py"), "--preset", "nope"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.startswith("rip-dash: error: unknown preset")


def test_design_does_not_load_the_simulator_or_viser() -> None:
    code = (
        "import sys; from rip_dash.cli import main; "
        "assert main(['design', '--json']) == 0; assert main(['design']) == 0; "
        "bad = [m for m in ('rip_dash.sim.simulate', 'rip_dash.ui', 'viser', 'plotly') if m in sys.modules]; "
        "assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


#: Imported by no command of the command line that does not need them: python-control (2.5 s
#: to import, with matplotlib.pyplot and scipy.signal), the figures, the dashboard, the sweeps.
NEVER_ON_THE_COMMAND_LINE = ("control", "matplotlib", "scipy.signal", "plotly", "viser", "dask", "tqdm")


@pytest.mark.parametrize(
    ("argv", "status", "also_not"),
    [
        (["design", "--json"], 0, ("rip_dash.sim.simulate", "numba", "scipy.linalg")),
        (
            ["design", "--preset", "paper-pid", "--ts-fb", "0.01", "--delay-samples", "1"],
            0,
            ("numba", "scipy.linalg"),
        ),
        (["export", "--format", "h"], 0, ("numba", "scipy.linalg")),
        (["export", "--format", "py"], 0, ("numba", "scipy.linalg")),
        (["simulate", "--controller", "lqr", "--duration", "0.05"], 0, ("scipy.linalg",)),
        (
            ["simulate", "--controller", "pid", "--preset", "paper-pid", "--duration", "0.05", "--json"],
            0,
            ("scipy.linalg",),
        ),
        (["--help"], 0, ("numpy", "numba", "scipy", "rip_dash.design.parts")),
        (["design", "--q", "1,2"], 2, ("numba", "scipy", "rip_dash.design.parts")),
    ],
)
def test_the_command_line_imports_neither_python_control_nor_matplotlib(
    argv: list[str], status: int, also_not: tuple[str, ...]
) -> None:
    """A fresh interpreter runs one command; then none of the heavy packages may be loaded.

    ``design`` does not load numba (0.2-0.35 s; the simulator's) nor ``scipy.linalg`` (0.41 s:
    the designs' solvers are numpy's, ``rip_dash.design.numeric``), ``--help`` and a bad
    argument neither numba nor scipy (nor the designs). ``simulate`` loads numba but not the
    ``scipy.linalg`` package, only its ``cython_blas`` (``rip_dash.numba_start``).
    """
    banned = NEVER_ON_THE_COMMAND_LINE + also_not
    code = (
        "import contextlib, io, sys; from rip_dash.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        f"    status = main({argv!r})\n"
        f"print(status, [m for m in {banned!r} if m in sys.modules])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == f"{status} []\n"  # the exit status, and no banned module loaded


def test_numba_start_leaves_scipy_linalg_and_numbas_blas_working() -> None:
    """After the preload, ``scipy.linalg`` imports and works, and numba compiles BLAS code
    against the preloaded ``cython_blas`` (the same module ``scipy.linalg`` then uses)."""
    code = (
        "import sys, numpy as np; import rip_dash.numba_start as s\n"
        "assert 'scipy.linalg.cython_blas' in sys.modules and 'scipy.linalg' not in sys.modules\n"
        "blas = sys.modules['scipy.linalg.cython_blas']\n"
        "from numba import njit\n"
        "f = njit(lambda a, b: np.dot(a, b))\n"
        "a = np.arange(6.0).reshape(2, 3)\n"
        "assert np.array_equal(f(a, a.T), a @ a.T)\n"
        "import scipy.linalg\n"
        "assert np.allclose(scipy.linalg.expm(np.zeros((2, 2))), np.eye(2))\n"
        "import scipy.linalg.cython_blas as b2\n"
        "assert b2 is blas\n"
        "print('ok')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "ok\n"


def test_python_dash_m_works(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rip_dash", "design", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(strict_json(proc.stdout)["lqr"]["K"], PAPER_LQR, rtol=5e-4)


def test_console_script_works_from_another_directory(tmp_path: Path) -> None:
    exe = shutil.which("rip-dash") or str(Path(sys.executable).parent / "rip-dash")
    assert os.path.exists(exe), "the rip-dash console script is not installed (pip install -e .)"
    proc = subprocess.run([exe, "design", "--json"], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = strict_json(proc.stdout)
    np.testing.assert_allclose(data["fsf"]["K"], PAPER_FSF, rtol=5e-4)
    np.testing.assert_allclose(data["lqr"]["K"], PAPER_LQR, rtol=5e-4)
    proc = subprocess.run(
        [exe, "simulate", "--duration", "0.01", "--csv", "-"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode == 0 and proc.stdout.startswith("t,theta,alpha,theta_dot,alpha_dot,u,mode\n")


# --- issue 8: delay, encoder counts, discrete designs ---------------------------------------------


def test_loop_options_reach_the_simulation(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """--delay, --counts, --discrete, --ts-fb and --delay-samples land in the run, as the API's run."""
    args = ["--ts-fb", "0.01", "--delay-samples", "1", "--delay", "0.01", "--counts", "2048", "--quantize"]
    rc, out, err = run(capsys, "simulate", *args, "--discrete", "--duration", "2", "--json")
    assert rc == 0, err
    data = strict_json(out)
    assert data["sim"]["delay"] == 0.01 and data["sim"]["counts"] == 2048 and data["sim"]["discrete"] is True
    assert data["design"]["ts_fb"] == 0.01 and data["design"]["delay_samples"] == 1
    csv_path = tmp_path / "run.csv"
    rc, _, err = run(capsys, "simulate", *args, "--discrete", "--duration", "2", "--csv", str(csv_path))
    assert rc == 0, err
    _, rows, _ = read_csv(csv_path.read_text())
    d = design_all(load_preset("paper"), DesignSpec(ts_fb=0.01, delay_samples=1))
    # the paper preset names the exact state ('true'), the API's default None the derivative when quantised
    ref = simulate(
        d, SimSpec(duration=2.0, delay=0.01, counts=2048, quantize=True, discrete=True, estimator="true")
    )
    np.testing.assert_allclose(rows[:, 5], ref.u, rtol=1e-9, atol=1e-9)  # the CSV's 10 digits
    assert np.all(rows[:10, 5] == 0.0)  # nothing applied during the first 10 ms


def test_design_shows_continuous_and_discrete_gains_side_by_side(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(capsys, "design", "--ts-fb", "0.01", "--delay-samples", "1")
    assert rc == 0, err
    d = design_all(load_preset("paper"), DesignSpec(ts_fb=0.01, delay_samples=1))
    assert "ts_fb = 0.01 s" in out and "u[k-1]" in out
    for name, cont, disc in (("FSF", d.fsf, d.discrete.fsf), ("LQR", d.lqr, d.discrete.lqr)):
        line = next(ln for ln in out.splitlines() if ln.startswith(f"  {name}  ["))
        assert ", ".join(f"{k:.4f}" for k in cont.K) in line
        assert ", ".join(f"{k:.4f}" for k in disc.K) in line
    data = design_json(capsys, "--ts-fb", "0.01", "--delay-samples", "1")
    assert data["lqr"]["K"] == d.lqr.K.tolist() and data["discrete"]["lqr"]["K"] == d.discrete.lqr.K.tolist()


def test_a_stiff_plant_designs_from_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    """Rm = 1e-3 ohm is controllable; it used to be reported "not controllable"."""
    data = design_json(capsys, "--set", "Rm=1e-3")
    poles = np.sort_complex(cplx(data["fsf"]["poles"]))
    np.testing.assert_allclose(poles, np.sort_complex(cplx(data["fsf"]["requested_poles"])), rtol=1e-6)


def test_counts_default_to_the_presets_encoders(capsys: pytest.CaptureFixture[str]) -> None:
    """The QUBE's encoders have 2048 counts/rev (its preset file), the others 4096 (docs/hardware.md §1)."""
    for preset, counts in (("qube-servo-2", 2048), ("paper", 4096)):
        assert main(["export", "--format", "json", "--preset", preset]) == 0
        data = json.loads(capsys.readouterr().out)
        assert data["sim"]["counts"] == counts, preset
    assert main(["export", "--format", "json", "--preset", "qube-servo-2", "--counts", "1000"]) == 0
    assert json.loads(capsys.readouterr().out)["sim"]["counts"] == 1000
