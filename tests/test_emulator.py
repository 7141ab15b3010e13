"""rip-dash emulate: the plant against the simulator's, the log, the transports, the CLI."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from link_host import RawHost, heartbeat_for, load_controller, request

from rip_dash.emulator import EmulatorError, spawn
from rip_dash.emulator.log import LOG_COLUMNS
from rip_dash.emulator.plant import NOISE_BLOCK, Plant, PlantConfig
from rip_dash.emulator.rig import Emulator, EmulatorConfig
from rip_dash.emulator.serve import Corruptor
from rip_dash.link.protocol import Msg
from rip_dash.plant.params import load_preset
from rip_dash.recording import read_recording

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(autouse=True)
def _worktree_first(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", _env()["PYTHONPATH"])  # spawn's subprocess imports this tree


def _voltages(n: int, seed: int = 3) -> np.ndarray:
    """Piecewise-constant voltages of a few volts, changing every 50 samples."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-3.0, 3.0, size=n // 50 + 1), 50)[:n]


def _drive(plant: Plant, volts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X, U, C = np.zeros((volts.size, 4)), np.zeros(volts.size), np.zeros((volts.size, 2), dtype=np.int64)
    for k, v in enumerate(volts):
        X[k], C[k] = plant.state, plant.counts()
        U[k] = plant.step(v)
    return X, U, C


@pytest.mark.parametrize(
    ("preset", "model", "tc"),
    [("paper", "paper", 0.0), ("qube-servo-2", "full", 0.0), ("paper", "full", 0.02)],
)
def test_the_plant_is_software_in_the_loop_bit_for_bit(preset, model, tc):
    """Noise (past one block of draws), quantisation, delay and friction: run_sil's own loop."""
    from rip_dash.design import design_all
    from rip_dash.firmware.sil import run_sil
    from rip_dash.sim.simulate import SimSpec

    params = load_preset(preset).replace(Tc=tc)
    n = NOISE_BLOCK + 904
    volts = _voltages(n)
    x0 = (0.1, math.pi - 0.3, 0.0, 1.0)
    cfg = PlantConfig(params=params, model=model, ts=0.001, counts_theta=2048, counts_alpha=2048,
                      noise_std=2e-3, delay=2, seed=11, x0=x0)  # fmt: skip
    X, U, C = _drive(Plant(cfg), volts)
    seen: list[tuple[int, int]] = []

    def step(ct: int, ca: int) -> float:
        seen.append((ct, ca))
        return float(volts[len(seen) - 1])

    sim = SimSpec(controller="none", model=model, x0=x0, duration=(n - 1) * 0.001, quantize=True,
                  counts=2048, noise_std=2e-3, seed=11, delay=0.002)  # fmt: skip
    run = run_sil(step, lambda: 0, design_all(params), sim, 0.001)
    assert run.samples == n
    assert np.array_equal(run.x, X)
    assert np.array_equal(run.u, U)
    assert np.array_equal(np.array(seen), C)
    assert U[0] == U[1] == 0.0 and U[2] == volts[0]  # the delay line


def test_the_plant_follows_the_simulator_and_the_replay():
    """V = 0 against the compiled closed loop, and voltages against identify's replay, to 1e-12."""
    from rip_dash.identify import replay
    from rip_dash.recording import Recording
    from rip_dash.sim.simulate import SimSpec, simulate_plant

    params = load_preset("paper")
    x0 = (0.0, 2.0, 0.5, -1.0)
    res = simulate_plant(params, SimSpec(controller="none", x0=x0, duration=2.0))
    X, _, _ = _drive(Plant(PlantConfig(params=params, x0=x0)), np.zeros(res.x.shape[0]))
    assert np.max(np.abs(X - res.x)) < 1e-12
    volts = _voltages(3000)
    X, U, _ = _drive(Plant(PlantConfig(params=params, x0=x0)), volts)
    rec = Recording(t=np.arange(volts.size) * 0.001, theta=X[:, 0], alpha=X[:, 1], u=U)
    assert np.max(np.abs(replay(params, rec, x0) - X)) < 1e-12


def test_the_log_is_a_recording_of_the_plant(tmp_path):
    log = tmp_path / "run.csv"
    x0 = (0.0, math.pi - 0.2, 0.0, 0.0)
    cfg = EmulatorConfig(
        plant=PlantConfig(params=load_preset("paper"), x0=x0, noise_std=1e-3, seed=4),
        port="tcp://127.0.0.1:0", log=log, duration=0.3, realtime=False,
    )  # fmt: skip
    stats = Emulator(cfg).run()
    assert stats.samples == 300
    rec = read_recording(log)
    assert rec.n == 300 and np.allclose(np.diff(rec.t), 0.001, atol=1e-12)
    header = log.read_text().splitlines()[0].split(",")
    assert tuple(header) == LOG_COLUMNS
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(LOG_COLUMNS)}
    X, _, C = _drive(Plant(cfg.plant), np.zeros(300))  # nobody armed it: 0 V
    assert np.array_equal(col["theta_true"], X[:, 0]) and np.array_equal(col["alpha_dot"], X[:, 3])
    assert np.array_equal(col["alpha"], C[:, 1] * (2 * math.pi / 4096))
    assert np.all(col["u"] == 0) and np.all(col["host"] == 0) and np.all(col["mode"] == 0)
    assert np.ptp(col["alpha_true"]) > 0.01  # it swings: the log is of a moving plant


def _hello(host: RawHost) -> dict:
    host.send(Msg.HELLO)
    return host.wait_for(Msg.INFO)


@pytest.mark.parametrize("port", ["pty", "tcp://127.0.0.1:0"])
def test_pty_and_tcp_serve_info_telemetry_and_a_second_host(port):
    with spawn(preset="qube-servo-2", port=port) as served:
        assert served.startswith("/dev/") if port == "pty" else served.startswith("tcp://127.0.0.1:")
        assert not served.endswith(":0")
        if port == "pty":  # raw: a host that sets nothing gets no echo, no line editing, no CR/LF mapping
            import termios

            fd = os.open(served, os.O_RDWR | os.O_NOCTTY)
            iflag, oflag, _, lflag = termios.tcgetattr(fd)[:4]
            os.close(fd)
            assert lflag & (termios.ECHO | termios.ICANON | termios.ISIG) == 0
            assert iflag & (termios.ICRNL | termios.IXON) == 0 and oflag & termios.OPOST == 0
        last_t = None
        for _ in range(2):  # the second host comes after the first has left
            host = RawHost(served)
            try:
                first = host.read(0.05) or host.read(0.5)
                if last_t is not None:  # nothing the first host left unread: all sent after it left
                    assert first and (first[0].t_us - last_t) & 0xFFFFFFFF > 250_000
                info = _hello(host)
                assert (info["ts_us"], info["counts_theta"], info["counts_alpha"]) == (1000, 2048, 2048)
                assert info["vmax"] == 15.0 and info["watchdog_ms"] == 100
                tel = [f for f in host.read(0.3) if f.type == Msg.TELEMETRY]
                assert len(tel) > 150  # about 300 at 1 kHz
                assert host.decoder.crc_errors == 0 and host.decoder.bad_frames == 0
                last_t = tel[-1].t_us
                time.sleep(0.1)  # then leaves with 0.1 s of telemetry unread
            finally:
                host.close()
            time.sleep(0.3)


def test_a_params_file_is_the_plant_and_the_device(tmp_path):
    import json

    params = load_preset("paper").replace(Vmax=7.0, Jeq=0.004).to_dict()
    path = tmp_path / "secret.json"
    path.write_text(json.dumps({"name": "secret", "encoder_counts": 1024, "params": params}))
    with spawn(params_file=path, port="pty", args=("--ts", "0.002", "--watchdog-ms", "50")) as served:
        host = RawHost(served)
        info = _hello(host)
        host.close()
    assert (info["vmax"], info["counts_theta"], info["ts_us"], info["watchdog_ms"]) == (7.0, 1024, 2000, 50)


def test_a_second_tcp_client_waits_until_the_first_leaves():
    with spawn(port="tcp://127.0.0.1:0") as served:
        first = RawHost(served)
        _hello(first)
        second = RawHost(served)
        second.send(Msg.HELLO)
        assert not second.read(0.3)  # queued, not served
        first.close()
        assert second.wait_for(Msg.INFO, timeout=2.0)["ts_us"] == 1000
        second.close()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_flush_the_log_and_exit_0(tmp_path, signum):
    log = tmp_path / "log.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rip_dash", "emulate", "--port", "tcp://127.0.0.1:0", "--log", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(),
    )  # fmt: skip
    try:
        line = proc.stdout.readline().decode()
        assert line.startswith("serving tcp://127.0.0.1:")
        time.sleep(0.5)
    finally:
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    rows = log.read_text().splitlines()
    assert len(rows) - 1 > 50 and len(rows[-1].split(",")) == len(LOG_COLUMNS)  # no half row
    assert f"{len(rows) - 1} samples" in err.decode()


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--port", "tcp://10.0.0.1:5000"], "--port"),
        (["--port", "ttyS0"], "--port"),
        (["--corrupt", "2"], "--corrupt"),
        (["--ts", "0"], "sample period"),
        (["--ts", "0.0015005"], "microseconds"),
        (["--delay", "0.0015"], "--delay"),
        (["--preset", "nope"], "nope"),
        (["--params", "/nonexistent/p.json"], "cannot read"),
        (["--watchdog-ms", "0"], "--watchdog-ms"),
        (["--x0", "1,2,3"], "--x0"),
        (["--theta-limit", "-1"], "--theta-limit"),
        (["--duration", "0"], "--duration"),
        (["--noise", "-1"], "noise"),
        (["--log", "/nonexistent/dir/log.csv"], "cannot write the log"),
        (["--late-limit", "0.0001"], "--late-limit"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, says, capsys):
    from rip_dash.cli import main

    assert main(["emulate", "--port", "tcp://127.0.0.1:0", *argv]) == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1 and lines[0].startswith("rip-dash: error:") and says in lines[0]


def test_bad_input_from_the_command_line_is_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "rip_dash", "emulate", "--corrupt", "-0.5"],
        capture_output=True, text=True, env=_env(), timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "rip-dash: error: --corrupt must be a probability in [0, 1], got -0.5"
    ]


def test_a_busy_tcp_port_is_exit_2():
    with spawn(port="tcp://127.0.0.1:0") as served:
        proc = subprocess.run(
            [sys.executable, "-m", "rip_dash", "emulate", "--port", served],
            capture_output=True, text=True, env=_env(), timeout=60,
        )  # fmt: skip
    assert proc.returncode == 2 and "cannot listen" in proc.stderr


def test_spawn_says_why_the_emulator_did_not_start():
    with pytest.raises(EmulatorError, match=r"exited before it served.*--corrupt"), spawn(corrupt=5.0):
        pass


class _StallingDevice:
    """A device whose step sleeps ``stalls[k]`` seconds at sample k: the loop's timing under test."""

    def __init__(self, device, stalls: dict[int, float]) -> None:
        self.device, self.stalls, self.k = device, stalls, 0

    def step(self, ct: int, ca: int, now_us: int) -> float:
        time.sleep(self.stalls.get(self.k, 0.0))
        self.k += 1
        return self.device.step(ct, ca, now_us)

    def __getattr__(self, name: str):
        return getattr(self.device, name)


def test_short_stalls_are_caught_up_and_long_ones_pause_the_rig(tmp_path):
    from rip_dash.emulator.rig import CATCH_UP, make_device

    cfg = EmulatorConfig(port="tcp://127.0.0.1:0", log=tmp_path / "l.csv", duration=0.5, realtime=False,
                         late_limit=0.06)  # fmt: skip
    dev = _StallingDevice(make_device(cfg), {100: 0.008, 200: 0.04, 300: 0.09})
    emu = Emulator(cfg, device=dev)
    emu.lateness = []
    t0 = time.perf_counter()
    stats = emu.run()
    wall = time.perf_counter() - t0
    assert stats.samples == 500 and np.allclose(np.diff(read_recording(tmp_path / "l.csv").t), 0.001)
    late = np.array(emu.lateness)
    assert 0.006 < late[101] < CATCH_UP and late[101:150].min() < 0.002  # 8 ms: caught up
    assert late[201] > CATCH_UP and late[202] < CATCH_UP  # 40 ms: paused at once
    assert late[301] > CATCH_UP and late[302] < CATCH_UP and stats.pauses >= 2
    assert stats.missed == 1 and dev.counters.overruns == 1  # only the 90 ms stall passed 60 ms
    assert wall > 0.5 + 0.035 + 0.085  # the pauses (each a stall less a period) the rig did not live


def test_the_corruption_is_seeded_and_flips_at_its_rate():
    data = bytes(range(256)) * 400
    a, b = Corruptor(0.01, 7), Corruptor(0.01, 7)
    out = a(data)
    assert out == b(data) and out != Corruptor(0.01, 8)(data)
    diff = np.frombuffer(out, np.uint8) != np.frombuffer(data, np.uint8)
    assert a.flipped == diff.sum() and 0.008 < diff.mean() < 0.012
    assert Corruptor(0.0, 7)(data) == data


def test_corrupted_bytes_are_counted_by_the_host_and_telemetry_goes_on():
    with spawn(port="tcp://127.0.0.1:0", corrupt=0.01, seed=5) as served:
        host = RawHost(served)
        for _ in range(20):  # a HELLO may be corrupted on its way in
            host.send(Msg.HELLO)
            if any(f.type == Msg.INFO for f in host.read(0.1)):
                break
        frames = host.read(1.0)
        host.close()
    tel = [f for f in frames if f.type == Msg.TELEMETRY]
    errors = host.decoder.crc_errors + host.decoder.bad_frames
    # 32 wire bytes a frame: about 27 % of frames have a flipped byte, and all of those are dropped
    assert len(tel) > 400 and errors > 0.1 * len(tel)
    assert host.decoder.lost >= errors * 0.8  # each dropped frame leaves a gap in seq


# ------------------------------------------------ with the firmware's device, armed over the link

HANGING = (0.0, math.pi, 0.0, 0.0)


@pytest.fixture(scope="module")
def swingup_set() -> bytes:
    """The paper plant's LQR with swing-up, for a 1 ms, 4096-count, 10 V device, as set bytes."""
    from rip_dash.design import design_all
    from rip_dash.firmware.adapter import firmware_spec
    from rip_dash.link.controller_set import encode_set
    from rip_dash.sim.simulate import SimSpec

    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=HANGING, duration=8.0)
    return encode_set(firmware_spec(design_all(load_preset("paper")), sim, "lqr"))


def _log_columns(path: Path) -> dict[str, np.ndarray]:
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, i] for i, name in enumerate(LOG_COLUMNS)}


def _arm_and_balance(host: RawHost, data: bytes, retries: int = 1, part: int = 200) -> None:
    """Load the set, arm it at rest, heartbeat until the device has balanced for 1 s."""
    from rip_dash.link.protocol import LinkMode, unpack_body

    assert load_controller(host, data, part=part, retries=retries)["answer"] == Msg.ACK
    heartbeat_for(host, 0.1)  # 16 samples at rest
    ans = request(host, Msg.ARM, retries=retries, what=0)
    assert ans["answer"] == Msg.ACK or ans["reason"] == 15, ans  # 15: ARMED, an earlier copy armed it
    end, balanced_since = time.monotonic() + 15.0, None
    while time.monotonic() < end:
        tel = [unpack_body(f)[1] for f in heartbeat_for(host, 0.05) if f.type == Msg.TELEMETRY]
        modes = {t["mode"] for t in tel}
        assert LinkMode.FAULT not in modes and LinkMode.OFF not in modes, tel[-1]
        if modes == {LinkMode.BALANCE}:
            balanced_since = balanced_since or time.monotonic()
            if time.monotonic() - balanced_since > 1.0:
                return
        else:
            balanced_since = None
    raise AssertionError("the emulated rig did not swing up and balance within 15 s")


def test_a_host_killed_mid_balance_leaves_0_v_within_the_watchdog_and_a_sample(tmp_path, swingup_set):
    from rip_dash.link.protocol import Fault, LinkMode

    log = tmp_path / "killed.csv"
    wd = 0.25  # the rule for any watchdog; longer than a loaded machine's stalls of the test's host
    with spawn(port="tcp://127.0.0.1:0", log=log, args=("--watchdog-ms", "250")) as served:
        host = RawHost(served)
        _hello(host)
        _arm_and_balance(host, swingup_set)
        host.close()  # the host dies: no DISARM, no more heartbeats
        time.sleep(0.5)
    col = _log_columns(log)
    t, u, mode = col["t"], col["u"], col["mode"]
    was = np.flatnonzero(col["host"] == 1)
    t_gone = t[was[-1] + 1]  # the first sample that saw the host gone (its last frame came before)
    before = (t > t_gone - 0.5) & (t < t_gone)
    assert np.all(mode[before] == LinkMode.BALANCE) and np.any(u[before] != 0)  # it was balancing
    tripped = t[np.flatnonzero(mode == LinkMode.FAULT)[0]]
    assert t_gone + wd - 0.1 <= tripped <= t_gone + wd + 0.001  # not before the watchdog
    assert np.all(u[t >= t_gone + wd + 0.001] == 0.0)
    assert np.all(col["faults"][t >= tripped].astype(int) & Fault.WATCHDOG)


def test_one_percent_corruption_is_counted_on_both_sides_and_control_goes_on(tmp_path, swingup_set):
    from rip_dash.link.protocol import LinkMode

    log, err = tmp_path / "corrupt.csv", tmp_path / "stderr.txt"
    args = ("--watchdog-ms", "1000")  # the subject is corruption: no watchdog on a stall of this host
    with spawn(port="tcp://127.0.0.1:0", log=log, corrupt=0.01, seed=2, stderr=err, args=args) as served:
        host = RawHost(served)
        for _ in range(50):  # a HELLO or its INFO may be corrupted
            host.send(Msg.HELLO)
            if any(f.type == Msg.INFO for f in host.read(0.05)):
                break
        _arm_and_balance(host, swingup_set, retries=40, part=40)
        frames = heartbeat_for(host, 2.0)
        request(host, Msg.DISARM, retries=40)
        host.close()
    tel = [f for f in frames if f.type == Msg.TELEMETRY]
    assert len(tel) > 1000  # 2 s at 1 kHz, less the corrupted ones
    assert host.decoder.crc_errors + host.decoder.bad_frames > 100
    summary = err.read_text().strip().splitlines()[-1]
    crc, bad = (int(summary.split(f" {what}")[0].rsplit(" ", 1)[1]) for what in ("CRC errors", "bad frames"))
    assert crc + bad > 10, summary  # the device counted the host's corrupted frames too
    col = _log_columns(log)
    armed = np.flatnonzero(col["mode"] != LinkMode.OFF)
    modes = col["mode"][armed[0] : armed[-1] + 1]
    assert set(modes) == {LinkMode.SWING, LinkMode.BALANCE} and np.all(col["faults"] == 0)
    caught = np.flatnonzero(modes == LinkMode.BALANCE)[0]
    assert np.all(modes[caught:] == LinkMode.BALANCE)  # no corrupted frame stopped the balance


def _play_open_loop(host: RawHost, volts: np.ndarray, capacity: int = 256) -> None:
    """Stream ``volts`` with OL_DATA (48 a frame), arm open loop, keep the buffer filled, wait the end."""
    from rip_dash.link.protocol import LinkMode, unpack_body

    sent, ol_left, armed = 0, 0, False
    end = time.monotonic() + volts.size * 0.001 + 10.0
    while time.monotonic() < end:
        while sent < volts.size and ol_left + 48 <= capacity - 16:
            chunk = volts[sent : sent + 48].astype("<f4").tobytes()
            assert request(host, Msg.OL_DATA, chunk, index=sent)["answer"] == Msg.ACK
            sent, ol_left = min(sent + 48, volts.size), ol_left + min(48, volts.size - sent)
        if not armed:
            heartbeat_for(host, 0.05)
            assert request(host, Msg.ARM, what=1)["answer"] == Msg.ACK
            armed = True
        tel = [unpack_body(f)[1] for f in heartbeat_for(host, 0.02) if f.type == Msg.TELEMETRY]
        if tel:
            ol_left = tel[-1]["ol_left"]
            if sent == volts.size and tel[-1]["mode"] == LinkMode.OFF:
                return
            assert tel[-1]["mode"] == LinkMode.OPEN_LOOP, tel[-1]
    raise AssertionError("the open-loop experiment did not end")


def test_identify_fits_the_secret_plant_from_the_emulators_log(tmp_path):
    """An open-loop experiment played over the link: the log's angles and voltages are the plant's."""
    import json

    from rip_dash.identify import identify
    from rip_dash.link.protocol import LinkMode
    from rip_dash.recording import Recording

    paper = load_preset("paper")
    secret = paper.replace(Jeq=paper.Jeq * 1.15, Beq=paper.Beq * 0.85)
    path, log = tmp_path / "secret.json", tmp_path / "ol.csv"
    path.write_text(json.dumps({"params": secret.to_dict()}))
    volts = np.repeat(np.tile([1.5, -1.5], 6), 200)  # steps of +-1.5 V, 0.2 s each: 2.4 s
    with spawn(params_file=path, log=log, args=("--watchdog-ms", "1000")) as served:
        host = RawHost(served)
        _hello(host)
        _play_open_loop(host, volts)
        host.close()
    col = _log_columns(log)
    k = np.flatnonzero(col["mode"] == LinkMode.OPEN_LOOP)
    assert k.size == volts.size and np.array_equal(col["u"][k], volts.astype(np.float32))
    rows = slice(k[0], k[-1] + 1)
    rec = Recording(t=col["t"][rows], theta=col["theta"][rows], alpha=col["alpha"][rows], u=col["u"][rows])
    res = identify(rec, ("Jeq", "Beq"), paper)
    assert abs(res.fitted["Jeq"] / secret.Jeq - 1) < 0.02 and abs(res.fitted["Beq"] / secret.Beq - 1) < 0.02


def test_an_emulator_does_not_outlive_the_process_that_spawned_it():
    code = (
        "import os; from rip_dash.emulator import spawn\n"
        "with spawn() as port:\n"
        "    print(port, flush=True); os._exit(0)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120
    )
    port = proc.stdout.strip()
    assert port.startswith("tcp://127.0.0.1:"), proc.stderr
    time.sleep(1.0)
    host, p = port[len("tcp://") :].rsplit(":", 1)
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection((host, int(p)), timeout=2).close()


def test_an_export_file_brings_its_scenarios_counts(tmp_path, capsys):
    from rip_dash.cli import main

    path = tmp_path / "export.json"
    assert main(["export", "--format", "json", "--preset", "qube-servo-2", "-o", str(path)]) == 0
    with spawn(params_file=path) as served:
        host = RawHost(served)
        info = _hello(host)
        host.close()
    assert (info["counts_theta"], info["counts_alpha"], info["vmax"]) == (2048, 2048, 15.0)
