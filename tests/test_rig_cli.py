"""``rip-dash rig info|record|run`` on the stand-in device (tests/fake_rig.py): the output, the
recording, and each error as one line with exit status 2. The workflow on the real firmware
behind ``rip-dash emulate`` is tests/test_rig_emulated.py."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from fake_rig import PATIENT_MS, FakeConfig, FakeRig

from rip_dash import cli
from rip_dash.link.experiments import EXPERIMENTS, ExperimentError, chirp, experiment, prbs, steps
from rip_dash.link.protocol import LinkMode, Msg, Nak
from rip_dash.recording import read_recording


@pytest.fixture
def rig() -> Iterator[FakeRig]:
    r = FakeRig(FakeConfig(watchdog_ms=PATIENT_MS))  # these tests are not about the watchdog
    yield r
    r.close()


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(code: int, err: str, words: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rip-dash: error: "), err
    assert words in lines[0], lines[0]


def test_info_text_and_json(rig: FakeRig, capsys) -> None:
    code, out, err = _run(["rig", "info", "--port", rig.url], capsys)
    assert code == 0, err
    assert "sample period   1000 µs (1000 Hz)" in out and "Vmax            10 V" in out
    code, out, err = _run(["rig", "info", "--port", rig.url, "--json"], capsys)
    assert code == 0, err
    info = json.loads(out)
    assert info["ts_us"] == 1000 and info["ts"] == 0.001 and info["counts_theta"] == 4096
    assert info["protocol_version"] == 1 and info["controller_loaded"] is False


def test_record_writes_a_recording_identify_reads(rig: FakeRig, capsys, tmp_path) -> None:
    path = tmp_path / "rec.csv"
    argv = ["rig", "record", "--port", rig.url, "--experiment", "prbs", "--amplitude", "1.5",
            "--duration", "1", "--seed", "3", "-o", str(path)]  # fmt: skip
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    assert f"wrote {path}" in err and "0 frames lost" in err
    played = np.array(rig.played)
    np.testing.assert_array_equal(played, prbs(1.5, 1.0, 1e-3, 3).astype(np.float32))
    rec = read_recording(path)
    assert rec.u[0] == 0.0 and np.abs(rec.u).max() == pytest.approx(1.5)
    # about the experiment's samples plus the rest before it (the stand-in's clock is a thread)
    assert played.size < rec.n < played.size + 200
    header = path.read_text().splitlines()[0]
    assert header == "t,theta,alpha,u,mode,faults,theta_counts,alpha_counts"


def test_run_sends_the_device_shaped_controller(rig: FakeRig, capsys, tmp_path) -> None:
    """The controller is made for the device's period, counts and Vmax (the stand-in refuses any
    other), armed, run, recorded and disarmed."""
    rig.cfg.ts_us, rig.cfg.vmax = 2000, 6.0
    path = tmp_path / "run.csv"
    argv = ["rig", "run", "--port", rig.url, "--controller", "lqr", "--duration", "0.5", "-o", str(path),
            "--json"]  # fmt: skip
    code, out, err = _run(argv, capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["controller"] == "lqr" and summary["final_mode"] == "BALANCE"
    assert "designed for the device's sample period of 2 ms, not the design's 1 ms" in err
    assert rig.loaded and rig.mode == LinkMode.OFF  # disarmed at the end
    types = rig.cfg.received
    assert types.index(int(Msg.CTRL_COMMIT)) < types.index(int(Msg.ARM)) < len(types) - 1
    assert int(Msg.DISARM) in types[types.index(int(Msg.ARM)) :]
    assert read_recording(path).n >= 200  # 0.5 s at 2 ms, give or take the stand-in's clock


def test_missing_port_exits_2(capsys) -> None:
    code, _, err = _run(["rig", "info", "--port", "/nonexistent/ttyACM9"], capsys)
    _one_line_error(code, err, "cannot open the rig's port /nonexistent/ttyACM9")
    code, _, err = _run(["rig", "record", "--port", "tcp://127.0.0.1:1", "--experiment", "steps",
                         "--amplitude", "1", "--duration", "1", "-o", "x.csv"], capsys)  # fmt: skip
    _one_line_error(code, err, "cannot open the rig's port tcp://127.0.0.1:1")


def test_silent_device_exits_2_after_2_s(capsys) -> None:
    silent = FakeRig(FakeConfig(silent=True))
    try:
        code, _, err = _run(["rig", "info", "--port", silent.url], capsys)
        _one_line_error(code, err, "within 2 s to HELLO")
    finally:
        silent.close()


def test_version_mismatch_exits_2(capsys) -> None:
    other = FakeRig(FakeConfig(version=3))
    try:
        argv = ["rig", "run", "--port", other.url, "--controller", "lqr", "--duration", "1"]
        code, _, err = _run(argv, capsys)
        _one_line_error(code, err, "version mismatch: the device at tcp://")
        assert "speaks protocol version 3, rip_dash speaks version 1" in err
    finally:
        other.close()


def test_refused_arm_exits_2(rig: FakeRig, capsys) -> None:
    rig.cfg.refuse_arm = Nak.NOT_AT_REST
    code, _, err = _run(["rig", "run", "--port", rig.url, "--controller", "lqr", "--duration", "1"], capsys)
    _one_line_error(code, err, "the rig refused to arm: the rig is not at rest")
    code, _, err = _run(["rig", "record", "--port", rig.url, "--experiment", "chirp", "--amplitude", "1",
                         "--duration", "0.5", "-o", "x.csv"], capsys)  # fmt: skip
    _one_line_error(code, err, "the rig refused to arm open loop: the rig is not at rest")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["rig"], "choose a rig command: info, record or run"),
        (["rig", "info"], "--port"),
        (["rig", "record", "--port", "x", "--experiment", "sine", "--amplitude", "1", "--duration", "1",
          "-o", "r.csv"], "unknown experiment 'sine'; choose one of: steps, prbs, chirp"),
        (["rig", "record", "--port", "x", "--experiment", "steps", "--amplitude", "1", "--duration", "-1",
          "-o", "r.csv"], "--duration must be in (0, 86400] s"),
        (["rig", "run", "--port", "x", "--controller", "lqr", "--duration", "1", "--timeout", "0"],
         "--timeout must be in (0, 60] s"),
    ],
    ids=["no-subcommand", "no-port", "bad-experiment", "bad-duration", "bad-timeout"],
)  # fmt: skip
def test_bad_input_exits_2(argv, words, capsys, rig: FakeRig) -> None:
    argv = [rig.url if a == "x" else a for a in argv]
    code, _, err = _run(argv, capsys)
    _one_line_error(code, err, words)


def test_experiments() -> None:
    ts = 1e-3
    for name in EXPERIMENTS:
        v = experiment(name, 2.0, 3.0, ts, seed=1)
        assert v.shape == (3000,) and np.all(np.isfinite(v)) and np.abs(v).max() <= 2.0
    s = steps(2.0, 20.0, ts, seed=4)
    assert 1.0 <= np.abs(s).min() and np.abs(s).max() <= 2.0  # levels in [A/2, A]
    # doublets and Manchester bits: zero mean over each pair, so the arm comes back
    assert abs(np.cumsum(s)[-1]) * ts < 1.3  # at most one unfinished half-doublet (1.2 s at 2 V / 2)
    p = prbs(1.0, 10.0, ts, seed=2)
    assert set(np.unique(p)) == {-1.0, 1.0} and abs(p.sum()) <= 50
    assert np.all(p[:50] == -p[50:100])  # the first bit, then its complement
    c = chirp(3.0, 10.0, ts)
    assert c[0] == 0.0 and np.abs(c).max() == pytest.approx(3.0, rel=1e-3)
    # the instantaneous frequency sweeps 0.5 to 4 Hz: zero crossings get closer
    z = np.flatnonzero(np.diff(np.sign(c)) != 0)
    assert np.diff(z)[0] > 5 * np.diff(z)[-1]
    assert not np.array_equal(steps(1.0, 5.0, ts, 1), steps(1.0, 5.0, ts, 2))
    for bad in ({"amplitude": 0.0}, {"duration": math.inf}, {"ts": -1.0}):
        kw = {"amplitude": 1.0, "duration": 1.0, "ts": ts} | bad
        with pytest.raises(ExperimentError, match="must be a finite number > 0"):
            steps(**kw)
    with pytest.raises(ExperimentError, match="samples"):
        steps(1.0, 1e5, 1e-3)


def test_an_armed_rig_is_left_alone_and_a_fault_is_cleared_aloud(rig: FakeRig, capsys, tmp_path) -> None:
    rig.last_rx = time.monotonic() + 60.0  # the stand-in's watchdog holds off
    rig.mode = LinkMode.BALANCE  # another host's run
    argv = ["rig", "record", "--port", rig.url, "--experiment", "steps", "--amplitude", "1", "--duration",
            "0.5", "-o", str(tmp_path / "r.csv")]  # fmt: skip
    code, _, err = _run(argv, capsys)
    _one_line_error(code, err, "the rig is armed (BALANCE): disarm it first")
    assert int(Msg.DISARM) not in rig.cfg.received and int(Msg.STOP) not in rig.cfg.received
    rig.mode, rig.faults = LinkMode.FAULT, 0x02
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    assert "clearing the latched fault(s) WATCHDOG (DISARM)" in err
    assert int(Msg.DISARM) in rig.cfg.received
