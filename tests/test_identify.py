"""Identification from a recording: the replay, the fit, the CLI, and bad recordings.

Synthetic recordings: the plant with a secret parameter set is driven open loop, pendulum
hanging, by a chirp, a PRBS or a step sequence (the replay generates them, so the model is the
fitted one, as on a rig it never quite is); the angles are then quantised to the encoder's
counts (2 pi/4096, the QUBE's 2 pi/2048) after white noise of 5e-4 rad. One recording is
a ``rip-dash simulate --csv`` file of a closed-loop swing-up and LQR balance, made by the
simulator's own kernel, not by the replay.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from rip_dash import cli
from rip_dash.export import load_json
from rip_dash.identify import (
    FITTABLE,
    FitCancelled,
    FitProgress,
    IdentifyError,
    check_fit_names,
    default_horizon,
    identify,
    replay,
    rmse,
)
from rip_dash.plant.params import PlantParams, load_preset, preset_info
from rip_dash.recording import MIN_ROWS, Recording, RecordingError, parse_recording, read_recording
from rip_dash.sim.simulate import SimSpec, simulate, simulate_plant

DT = 1e-3
HANGING = (0.0, math.pi, 0.0, 0.0)


def _time(duration: float) -> np.ndarray:
    return np.arange(int(round(duration / DT)) + 1) * DT


def excitation(kind: str, t: np.ndarray, seed: int = 1) -> np.ndarray:
    """Open-loop test voltages [V]: a 0.2-4 Hz chirp of 3 V, a 2.5 V PRBS held 50 ms, random steps."""
    rng = np.random.default_rng(seed)
    T = t[-1]
    if kind == "chirp":
        return 3.0 * np.sin(2 * np.pi * (0.2 * t + (4.0 - 0.2) / (2 * T) * t**2))
    if kind == "prbs":
        hold = int(round(0.05 / DT))
        return np.repeat(rng.choice([-2.5, 2.5], t.size // hold + 1), hold)[: t.size]
    out = np.zeros(t.size)
    k = 0
    while k < t.size:  # steps of -4 to 4 V held 0.3 to 1.2 s
        m = int(rng.uniform(0.3, 1.2) / DT)
        out[k : k + m] = rng.uniform(-4.0, 4.0)
        k += m
    return out


def recording(
    plant: PlantParams,
    u: np.ndarray,
    t: np.ndarray,
    *,
    counts: int | None = None,
    noise: float = 0.0,
    seed: int = 7,
    x0: tuple[float, ...] = HANGING,
) -> Recording:
    """The plant's response to ``u``, measured with noise and quantised to ``counts`` per turn."""
    X = replay(plant, Recording(t=t, theta=np.zeros_like(t), alpha=np.zeros_like(t), u=u), x0=x0)
    rng = np.random.default_rng(seed)
    th = X[:, 0] + rng.normal(0.0, noise, t.size) if noise else X[:, 0]
    al = X[:, 1] + rng.normal(0.0, noise, t.size) if noise else X[:, 1]
    if counts is not None:
        q = 2 * math.pi / counts
        th, al = q * np.round(th / q), q * np.round(al / q)
    return Recording(t=t, theta=th, alpha=al, u=u, name="synthetic")


def _relative_errors(res, secret: PlantParams) -> dict[str, float]:
    return {k: v / getattr(secret, k) - 1.0 for k, v in res.fitted.items()}


# --- the replay -----------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["paper", "full"])
def test_replay_retraces_the_simulator(model: str) -> None:
    """Driven by a simulated run's applied voltage, the replay retraces the run's states.

    The simulator's kernel (LQR balance from 5 deg, 1 ms) and the replay take the same RK4
    steps with the same held voltage, so they agree to rounding; the balanced run is unstable
    open loop (+7.5 rad/s), so 2 s amplify a 1e-16 difference about e^15 = 3e6 times: 1e-8 rad.
    """
    params = load_preset("rotpen-srv02").replace(Bp=0.002)
    from rip_dash.design import design_all

    res = simulate(design_all(params), SimSpec(model=model, duration=2.0))
    rec = Recording(t=res.t, theta=res.x[:, 0], alpha=res.x[:, 1], u=res.u)
    X = replay(params, rec, x0=res.x[0], model=model)
    assert np.max(np.abs(X - res.x)) < 1e-8


def test_replay_retraces_stick_slip() -> None:
    """With Coulomb friction the replay takes the simulator's Karnopp step (a free arm under V = 0)."""
    params = load_preset("rotpen-srv02").replace(Tc=0.01)
    res = simulate_plant(params, SimSpec(controller="none", x0=(0.0, 2.5, 3.0, 0.0), duration=3.0))
    assert np.any(res.x[:, 2] == 0.0)  # the arm sticks: the test exercises the stick branch
    rec = Recording(t=res.t, theta=res.x[:, 0], alpha=res.x[:, 1], u=res.u)
    assert np.max(np.abs(replay(params, rec, x0=res.x[0]) - res.x)) < 1e-9


def test_default_horizon() -> None:
    """One replay of a hanging recording; restarts every 3/lambda s when the pendulum is ever upright."""
    params = load_preset("paper")
    t = _time(1.0)
    hanging = Recording(t=t, theta=0 * t, alpha=np.full(t.size, math.pi), u=0 * t)
    assert default_horizon(params, hanging) == math.inf
    upright = Recording(t=t, theta=0 * t, alpha=np.full(t.size, 0.1), u=0 * t)
    assert default_horizon(params, upright) == pytest.approx(3.0 / 7.545601, rel=1e-6)  # docs/model.md §2


# --- the fit --------------------------------------------------------------------------------

SECRETS = {
    # preset, multipliers of its values, the secret Bp [N m s/rad], encoder counts/rev
    "paper": ("paper", {"Jeq": 1.2, "eta": 0.9, "Beq": 1.5}, 1.2e-3, 4096),
    "rotpen-srv02": ("rotpen-srv02", {"Jeq": 0.85, "eta": 0.93, "Beq": 0.6}, 3.36e-3, 4096),
    "qube-servo-2": ("qube-servo-2", {"Jeq": 1.1, "eta": 0.92, "Beq": 0.7}, 3.5e-4, 2048),
}


def _secret(name: str) -> tuple[PlantParams, PlantParams, int]:
    preset, mult, Bp, counts = SECRETS[name]
    base = load_preset(preset)
    return base, base.replace(**{k: getattr(base, k) * v for k, v in mult.items()}, Bp=Bp), counts


def test_noise_free_recording_is_fitted_exactly() -> None:
    """A noise-free recording made with the same model: all four parameters to 1e-6 relative.

    The issue expects about 0.01 % (1e-4) of a plain least-squares fit on a compiled RK4; with
    nothing but rounding in the data, only the optimiser's tolerances (1e-10) limit the fit, so
    1e-6 still leaves a factor 100 of room. The start is 15-50 % off, and Bp starts at 0.
    """
    base, secret, _ = _secret("paper")
    t = _time(15.0)
    res = identify(recording(secret, excitation("chirp", t), t), "Jeq,eta,Beq,Bp", base)
    errors = _relative_errors(res, secret)
    assert max(abs(e) for e in errors.values()) < 1e-6, errors
    assert res.rmse_theta < 1e-9 and res.rmse_alpha < 1e-9
    assert not res.warnings


def _check_recovery(name: str, kind: str) -> None:
    base, secret, counts = _secret(name)
    t = _time(15.0)
    rec = recording(secret, excitation(kind, t), t, counts=counts, noise=5e-4)
    res = identify(rec, "Jeq,eta,Beq,Bp", base)
    e = _relative_errors(res, secret)
    # the bounds: Jeq, eta, Beq within 2 %, Bp within 10 % (measured: below 0.1 %)
    assert abs(e["Jeq"]) < 0.02 and abs(e["eta"]) < 0.02 and abs(e["Beq"]) < 0.02, e
    assert abs(e["Bp"]) < 0.10, e
    # the intervals are honest: the truth within 5 standard errors of each value (measured <= 2.7)
    for k in res.names:
        assert abs(res.fitted[k] - getattr(secret, k)) < 5 * res.std[k], (k, res.fitted[k], res.std[k])
        lo, hi = res.ci95[k]
        assert lo < res.fitted[k] < hi
    # the residual is the measurement's: noise 5e-4 plus quantisation q/sqrt(12) (q = 2 pi/counts)
    floor = math.hypot(5e-4, 2 * math.pi / counts / math.sqrt(12))
    assert res.rmse_theta < 1.1 * floor and res.rmse_alpha < 1.1 * floor


def test_recovers_parameters_from_a_quantised_noisy_recording() -> None:
    _check_recovery("rotpen-srv02", "chirp")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["chirp", "prbs", "steps"])
@pytest.mark.parametrize("name", list(SECRETS))
def test_recovers_parameters_for_each_secret_and_excitation(name: str, kind: str) -> None:
    _check_recovery(name, kind)


def test_wrapped_alpha_fits_like_continuous_alpha() -> None:
    """A recording whose alpha is wrapped to (-pi, pi] (jumping at hanging) gives the same fit."""
    base, secret, _ = _secret("rotpen-srv02")
    t = _time(5.0)
    rec = recording(secret, excitation("prbs", t), t, noise=2e-4)
    wrapped = Recording(
        t=rec.t, theta=rec.theta, alpha=(rec.alpha + math.pi) % (2 * math.pi) - math.pi, u=rec.u
    )
    assert np.any(wrapped.alpha > 3.0) and np.any(wrapped.alpha < -3.0)
    a, b = identify(rec, "Jeq,eta", base), identify(wrapped, "Jeq,eta", base)
    for k in a.names:
        assert b.fitted[k] == pytest.approx(a.fitted[k], rel=1e-6)
    assert b.rmse_alpha == pytest.approx(a.rmse_alpha, rel=1e-6)


def test_inseparable_parameters_get_infinite_intervals() -> None:
    """eta and Kt enter only as their product: a singular Jacobian, infinite intervals, a warning."""
    base = load_preset("paper")
    secret = base.replace(eta=0.5)
    t = _time(3.0)
    res = identify(recording(secret, excitation("chirp", t), t, noise=2e-4), "eta,Kt", base)
    assert math.isinf(res.std["eta"]) and math.isinf(res.std["Kt"])
    assert any("eta and Kt" in w for w in res.warnings)
    # the product is determined all the same
    assert res.params.K1 == pytest.approx(secret.K1, rel=1e-3)


def test_progress_and_cancel() -> None:
    """``progress`` sees every iteration; ``cancel`` stops the fit before the next model run."""
    base = load_preset("paper")
    secret = base.replace(Jeq=1.2 * base.Jeq, Beq=1.5 * base.Beq)
    t = _time(3.0)
    rec = recording(secret, excitation("chirp", t), t, noise=2e-4)
    seen: list[FitProgress] = []
    res = identify(rec, "Jeq,Beq", base, progress=seen.append)
    assert [p.iteration for p in seen] == list(range(1, len(seen) + 1))
    assert len(seen) >= 2 and seen[-1].evaluations <= res.evaluations
    assert seen[0].rmse_alpha > 10 * seen[-1].rmse_alpha  # the fit improves as it reports
    assert set(seen[-1].values) == {"Jeq", "Beq"}

    stop = threading.Event()
    reports: list[FitProgress] = []

    def on_progress(p: FitProgress) -> None:
        reports.append(p)
        if p.iteration == 2:
            stop.set()

    with pytest.raises(FitCancelled):
        identify(rec, "Jeq,Beq", base, progress=on_progress, cancel=stop.is_set)
    assert len(reports) == 2


def test_fit_names_are_checked() -> None:
    assert check_fit_names(" Jeq, eta ,Bp") == ("Jeq", "eta", "Bp")
    assert "g" not in FITTABLE and "Vmax" not in FITTABLE and "Tc" in FITTABLE
    for bad, words in [("Jeq,foo", "unknown parameter 'foo'"), ("g", "gravity"), ("", "at least one"),
                       ("Jeq,Jeq", "twice"), ("Vmax", "Vmax is not fitted")]:  # fmt: skip
        with pytest.raises(IdentifyError, match=words):
            check_fit_names(bad)


def test_rmse_of_a_replay() -> None:
    base, secret, _ = _secret("paper")
    t = _time(2.0)
    rec = recording(secret, excitation("chirp", t), t)
    assert rmse(rec, replay(secret, rec, x0=HANGING)) == (0.0, 0.0)
    assert min(rmse(rec, replay(base, rec, x0=HANGING))) > 1e-3


# --- recordings -------------------------------------------------------------------------------


def _csv(rows: int = MIN_ROWS, header: str = "t,theta,alpha,u") -> str:
    body = "".join(f"{k * DT:.6f},0.0,3.14159,0.5\n" for k in range(rows))
    return header + "\n" + body


def test_parse_recording_accepts_V_other_columns_and_any_order() -> None:
    rec = parse_recording(_csv(header="T, alpha ,theta,V").replace(",0.5\n", ",0.5,extra\n"), "x.csv")
    assert rec.n == MIN_ROWS and rec.dt == pytest.approx(DT)
    assert np.all(rec.theta == 3.14159) and np.all(rec.alpha == 0.0) and np.all(rec.u == 0.5)


# --- the command line -------------------------------------------------------------------------


def _run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_identifies_a_simulate_csv_file(tmp_path: Path, capsys) -> None:
    """A ``simulate --csv`` file (header t,theta,alpha,theta_dot,alpha_dot,u,mode; a closed-loop
    swing-up and LQR balance) is a recording: the secret plant is recovered to 1e-5.

    The file is made by the simulator's kernel, printed to 10 digits, so only that rounding
    separates it from the replay (measured: 2e-10 relative); the balance phase is unstable open
    loop, so the fit restarts its replay every 3/lambda s (default_horizon).
    """
    csv_path = tmp_path / "rec.csv"
    secret = {"Jeq": 0.0029, "eta": 0.66, "Beq": 0.004, "Bp": 0.0015}
    sets = [a for k, v in secret.items() for a in ("--set", f"{k}={v}")]
    code, _, err = _run_cli(
        ["simulate", "--preset", "rotpen-srv02", *sets, "--swingup", "--x0", "0,3.14159,0,0",
         "--duration", "8", "--csv", str(csv_path)],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert csv_path.read_text().splitlines()[0] == "t,theta,alpha,theta_dot,alpha_dot,u,mode"
    out_path = tmp_path / "rig.json"
    code, out, err = _run_cli(
        ["identify", str(csv_path), "--fit", "Jeq,eta,Beq,Bp", "--preset", "rotpen-srv02", "--json",
         "-o", str(out_path)],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    data = json.loads(out)
    assert set(data) >= {"fitted", "params", "rmse", "ci95"}
    for k, v in secret.items():
        assert data["fitted"][k] == pytest.approx(v, rel=1e-5)
        assert data["params"][k] == data["fitted"][k]
        lo, hi = data["ci95"][k]
        assert lo <= data["fitted"][k] <= hi
    assert data["rmse"]["theta"] < 1e-8 and data["rmse"]["alpha"] < 1e-8
    assert data["segments"] > 1
    # the preset file: load_preset, preset_info, --params and the dashboard's loader read it
    fitted = load_preset(out_path)
    assert fitted.to_dict() == data["params"]
    info = preset_info(out_path)
    assert info.encoder_counts == 4096 and "rec.csv" in info.source[0]["document"]
    assert "identify" in info.source[0]["title"]
    assert load_json(out_path.read_text()).params == fitted
    code, out, err = _run_cli(["design", "--params", str(out_path)], capsys)
    assert code == 0, err
    # the text summary
    code, out, err = _run_cli(["identify", str(csv_path), "--fit", "Jeq", "--params", str(out_path)], capsys)
    assert code == 0, err
    assert "Jeq" in out and "RMSE" in out and "95 % interval" in out


@pytest.mark.parametrize(
    ("content", "fit", "words"),
    [
        (_csv(header="t,theta,u"), "Jeq", "no column 'alpha'"),
        (_csv().replace("0.001000,", "0.000000,", 1), "Jeq", "time is not increasing at line 3"),
        (_csv().replace("0.5\n", "nan\n", 1), "Jeq", "line 2, column 'u': 'nan' is not a finite number"),
        (_csv().replace("3.14159", "abc", 1), "Jeq", "line 2, column 'alpha': 'abc' is not a finite number"),
        (
            _csv(rows=MIN_ROWS - 1),
            "Jeq",
            f"{MIN_ROWS - 1} rows of data; a recording needs at least {MIN_ROWS}",
        ),
        ("", "Jeq", "the file is empty"),
        (_csv(), "Jeq,Jeqq", "unknown parameter 'Jeqq'"),
    ],
    ids=["missing-column", "time-not-increasing", "nan", "text", "too-few-rows", "empty", "unknown-fit-name"],
)
def test_cli_bad_recordings_exit_2_in_one_line(
    tmp_path: Path, capsys, content: str, fit: str, words: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    code, out, err = _run_cli(["identify", str(path), "--fit", fit], capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rip-dash: error: ")
    assert words in lines[0]


def test_cli_missing_file_and_bad_model_exit_2(tmp_path: Path, capsys) -> None:
    code, _, err = _run_cli(["identify", str(tmp_path / "nope.csv"), "--fit", "Jeq"], capsys)
    assert code == 2 and "cannot read recording" in err and len(err.strip().splitlines()) == 1
    path = tmp_path / "ok.csv"
    path.write_text(_csv())
    code, _, err = _run_cli(["identify", str(path), "--fit", "Jeq", "--model", "fancy"], capsys)
    assert code == 2 and "unknown model 'fancy'" in err and len(err.strip().splitlines()) == 1


def test_read_recording_and_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_text("# a comment\n" + _csv() + "\n\n")
    assert read_recording(path).n == MIN_ROWS
    assert parse_recording(("\ufeff" + _csv()).encode(), "upload.csv").n == MIN_ROWS  # bytes, as uploaded
    path.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(RecordingError, match="not a UTF-8 text file"):
        read_recording(path)


@pytest.mark.slow
def test_recovers_parameters_from_a_noisy_closed_loop_recording() -> None:
    """A swing-up and LQR balance (simulator's kernel), angles quantised and noisy: the issue's bounds.

    Only multiple shooting makes this a problem at all: one open-loop replay of the balanced
    pendulum diverges. Measured: worst error 0.07 % (Beq), 25 segments.
    """
    from rip_dash.design import design_all

    base, secret, counts = _secret("rotpen-srv02")
    res = simulate(design_all(secret), SimSpec(swingup=True, x0=HANGING, duration=10.0))
    assert res.balanced
    rng = np.random.default_rng(3)
    q = 2 * math.pi / counts
    th = q * np.round((res.x[:, 0] + rng.normal(0.0, 5e-4, res.t.size)) / q)
    al = q * np.round((res.x[:, 1] + rng.normal(0.0, 5e-4, res.t.size)) / q)
    fit = identify(Recording(t=res.t, theta=th, alpha=al, u=res.u), "Jeq,eta,Beq,Bp", base)
    assert fit.segments > 1
    e = _relative_errors(fit, secret)
    assert abs(e["Jeq"]) < 0.02 and abs(e["eta"]) < 0.02 and abs(e["Beq"]) < 0.02, e
    assert abs(e["Bp"]) < 0.10, e


def test_uneven_time_base() -> None:
    """Sample times with jitter (0.8 to 1.2 ms): the replay holds each voltage over its own interval."""
    base, secret, _ = _secret("paper")
    rng = np.random.default_rng(5)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 5000))])
    rec = recording(secret, excitation("chirp", t), t)
    res = identify(rec, "Jeq,eta,Beq,Bp", base)
    assert max(abs(v) for v in _relative_errors(res, secret).values()) < 1e-6
