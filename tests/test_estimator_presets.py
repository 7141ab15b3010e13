"""The presets' estimator defaults: qube-servo-2's derivative filter is fast enough to swing it up.

Measured (paper model, swing-up from hanging at rest, 10 s, LQR and FSF, ts_fb 1 and 5 ms, the
2048-count encoders quantised or not; filter 10, 15, 20, 25, 30, 40, 50 Hz): with the
derivative, the observer or the Kalman filter (whose swing-up reads the filter) no case
catches at 10 Hz; 15 Hz catches only at 5 ms and 20 Hz loses the FSF on the observer at 1 ms
(quantised); from 25 Hz every one of the 24 cases catches and balances. The 'true' estimator
(exact rates) swings up at any cutoff. So the preset says 25 Hz.
"""

from __future__ import annotations

import json
import math

import pytest

from rip_dash.cli import main
from rip_dash.design import default_design, design_all
from rip_dash.plant.params import load_preset, preset_info
from rip_dash.sim.simulate import SimSpec, simulate

HANGING = (0.0, math.pi, 0.0, 0.0)


@pytest.fixture(scope="module")
def qube():
    params = load_preset("qube-servo-2")
    return {ts: design_all(params, default_design(params).replace(ts_fb=ts)) for ts in (0.001, 0.005)}


def _swing(designs, controller: str, estimator: str, filter_hz: float):
    spec = SimSpec(
        controller=controller,
        swingup=True,
        x0=HANGING,
        duration=10.0,
        quantize=True,
        counts=2048,
        estimator=estimator,
        filter_hz=filter_hz,
    )
    return simulate(designs, spec)


def test_the_rig_presets_name_their_filter() -> None:
    assert preset_info("qube-servo-2").filter_hz == 25.0
    assert preset_info("rotpen-srv02").filter_hz == 10.0  # Quanser's, where it swings up already
    assert preset_info("paper").filter_hz == 10.0


@pytest.mark.parametrize("ts_fb", [0.001, 0.005])
@pytest.mark.parametrize("controller", ["lqr", "fsf"])
@pytest.mark.parametrize("estimator", ["true", "derivative", "observer", "kalman"])
def test_qube_swings_up_with_every_estimator_at_its_filter(qube, ts_fb, controller, estimator) -> None:
    run = _swing(qube[ts_fb], controller, estimator, preset_info("qube-servo-2").filter_hz)
    assert run.status == "ok" and run.catch_times and run.balanced, run.message


@pytest.mark.parametrize("estimator", ["derivative", "observer", "kalman"])
def test_qube_does_not_swing_up_at_quansers_10_hz(qube, estimator) -> None:
    """Why the preset's filter is not Quanser's 10 Hz: it lags too much for the small pendulum."""
    run = _swing(qube[0.001], "lqr", estimator, 10.0)
    assert not run.balanced


def test_the_command_line_takes_the_presets_filter(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", "--preset", "qube-servo-2", "--controller", "lqr", "--swingup"]
    assert main([*argv, "--x0", "0,3.14159265,0,0", "--duration", "10", "--quantize", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["balanced"] and out["catch_times"]
