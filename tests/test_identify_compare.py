"""The engine's seams for the dashboard's Rig tab: compare(), Identification.compare() and
Identification.to_preset_json() (rip_dash/identify/).

Synthetic recordings as in tests/test_identify.py: the plant with a secret parameter set driven
open loop by a chirp, pendulum hanging (the replay makes them), plus one ``rip-dash simulate
--csv`` file of a swing-up and LQR balance (the simulator's kernel), which the replay restarts
in segments.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rip_dash import cli
from rip_dash.export import load_json
from rip_dash.identify import (
    FitProgress,
    IdentifyError,
    compare,
    default_horizon,
    identify,
    replay,
    rmse,
)
from rip_dash.plant.params import load_preset, preset_info
from rip_dash.recording import Recording, read_recording

DT = 1e-3
HANGING = (0.0, math.pi, 0.0, 0.0)


def _chirp_recording(params, duration: float = 3.0, noise: float = 2e-4) -> Recording:
    t = np.arange(int(round(duration / DT)) + 1) * DT
    u = 3.0 * np.sin(2 * np.pi * (0.2 * t + (4.0 - 0.2) / (2 * t[-1]) * t**2))
    X = replay(params, Recording(t=t, theta=0 * t, alpha=0 * t, u=u), x0=HANGING)
    rng = np.random.default_rng(11)
    return Recording(
        t=t,
        theta=X[:, 0] + rng.normal(0, noise, t.size),
        alpha=X[:, 1] + rng.normal(0, noise, t.size),
        u=u,
        name="chirp.csv",
    )


@pytest.fixture(scope="module")
def closed_loop_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A swing-up and LQR balance of a perturbed SRV02 + ROTPEN, written by ``rip-dash simulate --csv``."""
    path = tmp_path_factory.mktemp("rec") / "balance.csv"
    sets = ["--set", "Jeq=0.0029", "--set", "eta=0.66", "--set", "Beq=0.004", "--set", "Bp=0.0015"]
    argv = ["simulate", "--preset", "rotpen-srv02", *sets, "--swingup", "--x0", "0,3.14159,0,0"]
    assert cli.main([*argv, "--duration", "4", "--csv", str(path)]) == 0
    return path


def test_compare_is_the_replay_and_its_rmse_with_the_fits_default_horizon(closed_loop_csv: Path) -> None:
    """Segments exactly as identify() would cut them, and the misfit its first iteration reports."""
    rec = read_recording(closed_loop_csv)
    base = load_preset("rotpen-srv02")
    cmp = compare(base, rec)
    horizon = default_horizon(base, rec)
    assert math.isfinite(horizon) and cmp.horizon == horizon and cmp.segments > 1  # upright: segments
    X = replay(base, rec, horizon=horizon)
    assert np.array_equal(cmp.X, X)
    assert (cmp.rmse_theta, cmp.rmse_alpha) == rmse(rec, X)
    seen: list[FitProgress] = []
    identify(rec, "Jeq", base, progress=seen.append, max_iterations=1)
    # the fit's start point: the same replay (its initial states start at their estimates)
    assert (seen[0].rmse_theta, seen[0].rmse_alpha) == pytest.approx(
        (cmp.rmse_theta, cmp.rmse_alpha), rel=1e-12
    )
    assert cmp.model == "paper" and compare(base, rec, model="full").model == "full"


def test_compare_of_a_hanging_recording_is_one_replay() -> None:
    base = load_preset("paper")
    rec = _chirp_recording(base.replace(Jeq=1.2 * base.Jeq))
    cmp = compare(base, rec)
    assert cmp.segments == 1 and math.isinf(cmp.horizon)
    assert np.array_equal(cmp.X, replay(base, rec))
    assert min(cmp.rmse_theta, cmp.rmse_alpha) > 1e-3  # a 20 % wrong inertia shows


def test_compare_checks_its_inputs() -> None:
    base = load_preset("paper")
    rec = _chirp_recording(base, duration=0.5)
    with pytest.raises(IdentifyError, match="unknown model"):
        compare(base, rec, model="fancy")
    with pytest.raises(IdentifyError, match="PlantParams"):
        compare({"Jeq": 1.0}, rec)  # type: ignore[arg-type]
    with pytest.raises(IdentifyError, match="Recording"):
        compare(base, "rec.csv")  # type: ignore[arg-type]


def test_the_fitted_replay_reproduces_the_fits_rmse(closed_loop_csv: Path) -> None:
    """Identification.compare replays from the fitted segment starts: the fit's own RMSE, to the bit."""
    rec = read_recording(closed_loop_csv)
    res = identify(rec, "Jeq,Beq", load_preset("rotpen-srv02"))
    assert len(res.segment_x0) == res.segments > 1 and res.segment_x0[0] == res.x0
    fitted = res.compare(rec)
    assert (fitted.rmse_theta, fitted.rmse_alpha) == (res.rmse_theta, res.rmse_alpha)
    assert fitted.segments == res.segments and fitted.horizon == res.horizon
    other = _chirp_recording(load_preset("paper"), duration=0.5)
    with pytest.raises(IdentifyError, match="not the recording this fit was made on"):
        res.compare(other)


def _masked(data: dict) -> dict:
    """A preset file without what changes from one run to the next: the time stamp and the time taken."""
    data = json.loads(json.dumps(data))
    data["identified"].pop("when")
    data["identified"].pop("elapsed")
    data["source"][0].pop("section")  # ends with the time stamp
    return data


def test_to_preset_json_is_the_file_identify_o_writes(closed_loop_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "rig.json"
    argv = ["identify", str(closed_loop_csv), "--fit", "Jeq,eta", "--preset", "rotpen-srv02", "-o", str(out)]
    assert cli.main(argv) == 0
    rec = read_recording(closed_loop_csv)
    res = identify(rec, "Jeq,eta", load_preset("rotpen-srv02"))
    counts = preset_info("rotpen-srv02").encoder_counts
    text = res.to_preset_json("rig", base_label="rotpen-srv02", encoder_counts=counts)
    assert text.endswith("}\n")
    assert _masked(json.loads(text)) == _masked(json.loads(out.read_text()))
    path = tmp_path / "mine.json"
    path.write_text(text)
    assert load_preset(path) == res.params and load_json(text).params == res.params


def test_an_undetermined_interval_is_null_in_the_preset_file(tmp_path: Path) -> None:
    """eta and Kt enter only as their product: infinite intervals, written as JSON null; the file loads."""
    base = load_preset("paper")
    res = identify(_chirp_recording(base.replace(eta=0.5)), "eta,Kt", base)
    assert math.isinf(res.std["eta"])
    text = res.to_preset_json("rig")
    data = json.loads(text)
    assert data["identified"]["std"]["eta"] is None and data["identified"]["ci95"]["eta"] == [None, None]
    path = tmp_path / "rig.json"
    path.write_text(text)
    assert load_preset(path) == res.params
