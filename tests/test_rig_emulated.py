"""The host link on ``rip-dash emulate``: the firmware's own C behind the protocol, a plant in real
time (issue 17, "Proven on the emulator").

* The whole workflow: a secret plant, ``rig record`` of steps, ``identify`` within the
  identification tests' tolerances, then ``rig run --controller lqr --swingup`` designed on the
  identified plant catches and balances the emulated rig.
* The port closed and reopened: the host reconnects and the rig stays disarmed (faulted by its
  watchdog if it was armed; never re-armed).
* A gain update while balancing: the device's voltage after the update is the new gains' own
  output on the kept compensator state (replayed sample by sample with
  rip_dash.firmware.reference), so nothing steps beyond what the new gains produce.
* 1 % of the bytes corrupted: CRC errors counted, the set still sent, control continues.
* A refused arm over the real firmware exits 2 in one line.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from waiting import until

from rip_dash import cli
from rip_dash.design import design_all
from rip_dash.emulator import spawn
from rip_dash.emulator.log import LOG_COLUMNS
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.reference import Reference
from rip_dash.link.client import RigLink
from rip_dash.link.experiments import prbs
from rip_dash.link.protocol import Fault, FrameDecoder, LinkMode, Msg
from rip_dash.plant.params import load_preset
from rip_dash.sim.simulate import SimSpec

HANGING = (0.0, math.pi, 0.0, 0.0)
#: A sample up to 250 ms late is not a missed deadline (the emulator's default now; explicit, as
#: these tests are about the link, not the shared 2-core machine's scheduling, which with a 10 ms
#: limit faulted armed runs as OVERRUN).
TOLERANT = ("--late-limit", "0.25")
#: The tests not about the watchdog give it 250 ms (12 heartbeats, not 5): a host process starved
#: for 100 ms by the machine's load (measured: 1 run in 3 faulted at a load of 12, before the
#: emulator paused through its own stalls) is not what they test.
STEADY = (*TOLERANT, "--watchdog-ms", "250")
#: The identification tests' secret rotpen-srv02 (tests/test_identify.py SECRETS).
SECRET_MULT, SECRET_BP = {"Jeq": 0.85, "eta": 0.93, "Beq": 0.6}, 3.36e-3


def _secret_file(tmp_path: Path) -> tuple[Path, dict[str, float]]:
    base = load_preset("rotpen-srv02")
    secret = base.replace(**{k: getattr(base, k) * v for k, v in SECRET_MULT.items()}, Bp=SECRET_BP)
    path = tmp_path / "secret.json"
    path.write_text(json.dumps(secret.to_dict()))
    return path, secret.to_dict()


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_record_identify_then_swing_up_and_balance(tmp_path: Path, capsys) -> None:
    """The issue's workflow, end to end on the emulator, through the command line."""
    secret_path, secret = _secret_file(tmp_path)
    rec = tmp_path / "rec.csv"
    # the identification tests' measurement: 5e-4 rad of noise on top of the 4096-count encoders
    with spawn(params_file=secret_path, seed=3, args=(*STEADY, "--noise", "5e-4")) as port:
        code, _, err = _cli(
            ["rig", "record", "--port", port, "--experiment", "steps", "--amplitude", "2",
             "--duration", "15", "-o", str(rec)],
            capsys,
        )  # fmt: skip
        assert code == 0, err
    fitted = tmp_path / "fitted.json"
    code, out, err = _cli(
        ["identify", str(rec), "--fit", "Jeq,eta,Beq,Bp", "--preset", "rotpen-srv02", "--json",
         "-o", str(fitted)],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    got = json.loads(out)["fitted"]
    e = {k: got[k] / secret[k] - 1.0 for k in got}
    # the identification tests' bounds: Jeq, eta, Beq within 2 %, Bp within 10 %
    assert abs(e["Jeq"]) < 0.02 and abs(e["eta"]) < 0.02 and abs(e["Beq"]) < 0.02, e
    assert abs(e["Bp"]) < 0.10, e
    run = tmp_path / "run.csv"
    with spawn(params_file=secret_path, seed=4, args=(*STEADY, "--noise", "5e-4")) as port:
        code, out, err = _cli(
            ["rig", "run", "--port", port, "--controller", "lqr", "--swingup", "--params", str(fitted),
             "--duration", "10", "--json", "-o", str(run)],
            capsys,
        )  # fmt: skip
        assert code == 0, err
    summary = json.loads(out)
    assert summary["caught_at"] is not None and summary["caught_at"] < 8.0, summary
    assert summary["balanced"] and summary["final_mode"] == "BALANCE", summary
    assert summary["alpha_max_last_s_deg"] < 5.0, summary
    assert summary["faults"] == 0 and summary["link"]["lost"] == 0


class Proxy:
    """A TCP relay host <-> emulator that can drop the host's connection, and logs what the host
    sent (message types) on each connection."""

    def __init__(self, upstream: str) -> None:
        host, port = upstream.removeprefix("tcp://").rsplit(":", 1)
        self.upstream = (host, int(port))
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.url = f"tcp://127.0.0.1:{self.srv.getsockname()[1]}"
        self.sent: list[list[int]] = []  # per connection
        self.pair: tuple[socket.socket, socket.socket] | None = None
        self.alive = True
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while self.alive:
            try:
                c, _ = self.srv.accept()
            except OSError:
                return
            up = socket.create_connection(self.upstream)
            for s in (c, up):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.pair = (c, up)
            log: list[int] = []
            self.sent.append(log)
            threading.Thread(target=self._pump, args=(c, up, log), daemon=True).start()
            threading.Thread(target=self._pump, args=(up, c, None), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket, log: list[int] | None) -> None:
        dec = FrameDecoder()
        while True:
            try:
                data = src.recv(65536)
                if not data:
                    break
                if log is not None:
                    log.extend(f.type for f in dec.feed(data))
                dst.sendall(data)
            except OSError:
                break
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def drop(self) -> None:
        if self.pair is not None:
            for s in self.pair:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()
            self.pair = None

    def close(self) -> None:
        self.alive = False
        self.drop()
        try:
            self.srv.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.srv.close()


@pytest.fixture(scope="module")
def swing_spec():
    d = design_all(load_preset("paper"))
    sim = SimSpec(controller="lqr", swingup=True, quantize=True, x0=HANGING)
    return firmware_spec(d, sim, "lqr", theta_limit_deg=3600.0)


@pytest.fixture
def proxied() -> Iterator[Proxy]:
    with spawn(preset="paper", args=TOLERANT) as port:
        proxy = Proxy(port)
        yield proxy
        proxy.close()


def test_reconnect_stays_disarmed(proxied: Proxy, swing_spec) -> None:
    with RigLink(proxied.url) as link:
        link.wait_telemetry(after=link.telemetry_count + 20)  # the device's 16 samples at rest
        link.send_controller(swing_spec)
        link.arm()
        assert link.wait_telemetry(after=link.telemetry_count + 20).mode is LinkMode.SWING
        proxied.drop()  # the port goes away while armed
        assert until(lambda: link.stats.reconnects == 1 and link.connected, 5.0)
        tel = link.wait_telemetry(after=link.telemetry_count + 5)
        # the device's watchdog fired while the host was away; it stays faulted, 0 V, not re-armed
        assert tel.mode is LinkMode.FAULT and tel.faults & Fault.WATCHDOG and tel.volts == 0.0
        time.sleep(0.5)
        assert link.latest is not None and link.latest.mode is LinkMode.FAULT
        again = proxied.sent[1]
        assert int(Msg.HELLO) in again and int(Msg.ARM) not in again
        link.disarm()
        assert link.wait_telemetry(after=link.telemetry_count + 2).mode is LinkMode.OFF
        proxied.drop()  # disarmed this time: it comes back OFF and stays there
        assert until(lambda: link.stats.reconnects == 2 and link.connected, 5.0)
        time.sleep(0.5)
        assert link.latest is not None and link.latest.mode is LinkMode.OFF and link.latest.volts == 0.0
        assert int(Msg.ARM) not in proxied.sent[2]


def _balance(link: RigLink, spec, seconds: float) -> None:
    link.wait_telemetry(after=link.telemetry_count + 20)  # the device's 16 samples at rest
    link.send_controller(spec)
    link.arm()
    end = time.monotonic() + 15.0
    while (tel := link.wait_telemetry()).mode is not LinkMode.BALANCE:
        assert time.monotonic() < end, f"the swing-up did not catch within 15 s: {tel}, {link.stats}"
    time.sleep(seconds)


def test_gain_update_while_balancing_is_bumpless(swing_spec) -> None:
    """q22 from 1 to 20 while balancing: up to the update the device's voltage is the old
    controller's (a Reference replay of the recorded counts), from it on the new gains' on the
    kept state, to float32 precision: no step beyond what the new gains produce."""
    d = design_all(load_preset("paper"))
    new = firmware_spec(
        design_all(d.params, d.spec.replace(q=(6.0, 20.0, 1.0, 0.0))),
        SimSpec(controller="lqr", swingup=True, quantize=True, x0=HANGING),
        "lqr",
        theta_limit_deg=3600.0,
    )
    assert new.nc == swing_spec.nc and not np.allclose(new.Cc, swing_spec.Cc)
    with spawn(preset="paper", args=STEADY) as port, RigLink(port) as link:
        with link.recorder() as rec:
            _balance(link, swing_spec, 1.0)
            link.send_controller(new)  # acknowledged once applied
            time.sleep(1.0)
        link.disarm()
    a = rec.arrays()
    armed = np.flatnonzero(a["mode"] != int(LinkMode.OFF))
    k0 = int(armed[0])
    a = {k: v[k0:] for k, v in a.items()}
    assert np.all(np.round(np.diff(a["t"]) * 1e6) == 1000), "a telemetry frame was lost"
    assert np.all(a["mode"][-1000:] == int(LinkMode.BALANCE))
    counts = list(zip(a["theta_counts"].tolist(), a["alpha_counts"].tolist(), strict=True))
    # the filtered derivative hears no voltage (Ec = 0): its state follows the counts alone, so
    # the float32 device and the double replay agree in balance whatever the swing-up's sign
    # flips did (at |alpha' cos alpha| near 0 a last-bit difference flips a full acceleration)
    assert not np.any(swing_spec.Ec) and not np.any(new.Ec)
    bal = a["mode"] == int(LinkMode.BALANCE)
    ref_old = Reference(swing_spec)
    u_old = np.array([ref_old.step(c, d_) for c, d_ in counts])
    tol = 1e-3 + 1e-4 * np.abs(a["volts"])
    off = np.flatnonzero(bal & (np.abs(u_old - a["volts"]) > tol))
    assert off.size, "the new gains never took effect"
    k = int(off[0])
    assert np.all(bal[k - 200 : k]), "the update came while balancing"
    # replay: the old controller up to k, then the new matrices on its state
    ref = Reference(swing_spec)
    u = [ref.step(c, d_) for c, d_ in counts[:k]]
    switched = Reference(new)
    switched.x, switched.mode, switched.started, switched.turns = ref.x, ref.mode, ref.started, ref.turns
    u += [switched.step(c, d_) for c, d_ in counts[k:]]
    u = np.array(u)
    np.testing.assert_allclose(u[bal], a["volts"][bal], atol=1e-3, rtol=1e-4)
    # the update is visible (the two laws differ there), and bumpless: the voltage's step at the
    # update is the new law's own, within the spread of the steps of the balance around it
    assert abs(u_old[k] - u[k]) > 1e-3
    steps = np.abs(np.diff(a["volts"][k - 200 : k + 200]))
    assert abs(a["volts"][k] - a["volts"][k - 1]) <= steps.max()


def test_one_percent_of_bytes_corrupted_control_continues(swing_spec) -> None:
    """1 % of the bytes flipped both ways: the host counts CRC errors and bad frames, the
    controller set still goes through (parts and commit sent again when an answer is lost), and
    the rig swings up, catches and balances with no fault (the heartbeats get through)."""
    with spawn(preset="paper", corrupt=0.01, seed=5, args=STEADY) as port, RigLink(port) as link:
        _balance(link, swing_spec, 2.0)
        s = link.stats
        tel = link.wait_telemetry()
        assert tel.mode is LinkMode.BALANCE and not tel.faults
        assert s.crc_errors + s.bad_frames > 50 and s.lost > 0  # about a quarter of 32-byte frames
        assert s.telemetry > 1000
        link.disarm()


def test_open_loop_stream_through_a_noisy_line(tmp_path: Path) -> None:
    """0.2 % of the bytes flipped: lost OL_DATA answers are repeated, the device plays every voltage
    in order to the end (its own per-sample log says), and each telemetry frame that arrives shows
    the voltage played at its sample (a frame lost on the line is a gap, never a wrong value)."""
    volts = prbs(2.0, 1.5, 1e-3, seed=1)
    log = tmp_path / "ol.csv"
    with spawn(preset="paper", corrupt=0.002, seed=2, log=log, args=STEADY) as port, RigLink(port) as link:
        link.wait_telemetry(after=link.telemetry_count + 20)
        with link.recorder() as rec:
            link.play_open_loop(volts)
        s = link.stats
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(LOG_COLUMNS)}
    played = col["mode"] == int(LinkMode.OPEN_LOOP)
    np.testing.assert_array_equal(col["v_cmd"][played], volts.astype(np.float32))
    assert np.all(np.diff(np.flatnonzero(played)) == 1)  # one run, no sample skipped
    a = rec.arrays()
    ol = a["mode"] == int(LinkMode.OPEN_LOOP)
    sample = np.round(a["t"][ol] / 1e-3).astype(int)  # the device's clock: k ts
    v_at = dict(zip(np.round(col["t"] / 1e-3).astype(int), col["v_cmd"], strict=True))
    assert [v_at[k] for k in sample] == a["volts"][ol].tolist()
    assert ol.sum() > 0.9 * volts.size  # most frames arrive
    assert s.crc_errors + s.bad_frames > 0


def test_refused_arm_on_the_firmware_exits_2(capsys) -> None:
    """Balance only, the pendulum hanging: the firmware refuses to arm (not within the catch
    window), and ``rig run`` says so in one line."""
    with spawn(preset="paper", args=TOLERANT) as port:
        code, _, err = _cli(["rig", "run", "--port", port, "--controller", "lqr", "--duration", "1"], capsys)
    assert code == 2
    assert err.strip().splitlines() == [err.strip()]
    assert err.startswith("rip-dash: error: the rig refused to arm: the rig is not at rest")
