"""The host's link client (rip_dash.link.client) against a stand-in device (tests/fake_rig.py).

The stand-in speaks docs/protocol.md over TCP in Python, so these tests pin the client's own
logic (requests and answers, refusals in words, the open-loop stream, telemetry, statistics,
reconnects) without the firmware; tests/test_rig.py runs the same client on ``rip-dash emulate``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from fake_rig import PATIENT_MS, FakeConfig, FakeRig
from waiting import until

from rip_dash.design import Designs
from rip_dash.firmware.adapter import firmware_spec
from rip_dash.link.client import LinkError, LinkRefused, RigLink, serial_url
from rip_dash.link.controller_upload import BEGIN_TRIES
from rip_dash.link.protocol import Fault, LinkMode, Msg, Nak
from rip_dash.recording import read_recording
from rip_dash.sim.simulate import SimSpec


@pytest.fixture
def rig() -> Iterator[FakeRig]:
    r = FakeRig(FakeConfig(watchdog_ms=PATIENT_MS))  # the watchdog's own tests set theirs
    yield r
    r.close()


@pytest.fixture
def link(rig: FakeRig) -> Iterator[RigLink]:
    with RigLink(rig.url) as lk:
        yield lk


def test_serial_url() -> None:
    assert serial_url("tcp://127.0.0.1:5000") == "socket://127.0.0.1:5000"
    assert serial_url("/dev/pts/3") == "/dev/pts/3"
    with pytest.raises(LinkError, match="give the rig's port"):
        serial_url("  ")


def test_info_and_telemetry(rig: FakeRig, link: RigLink) -> None:
    info = link.info
    assert info is not None and info.ts_us == 1000 and info.ts == pytest.approx(1e-3)
    assert info.counts_theta == info.counts_alpha == 4096 and info.vmax == 10.0
    assert not info.controller_loaded and info.to_dict()["protocol_version"] == 1
    tel = link.wait_telemetry()
    assert tel.mode is LinkMode.OFF and tel.faults == Fault(0)
    assert tel.alpha == pytest.approx(math.pi) and tel.theta == 0.0  # 2048 of 4096 counts: hanging
    first = link.telemetry_count
    later = link.wait_telemetry(after=first + 20)
    assert later.t > tel.t and later.seq != tel.seq
    # heartbeats every 20 ms come back in ack_seq: round trips are measured
    assert until(lambda: link.stats.rtt_count >= 5)
    s = link.stats
    assert 0 < s.rtt_p50 <= s.rtt_p99 < 1.0
    assert s.telemetry >= 20 and s.crc_errors == s.bad_frames == s.lost == 0
    assert int(Msg.HEARTBEAT) in rig.cfg.received


def test_subscribe_unsubscribe_and_callback_errors(link: RigLink) -> None:
    got = []

    def bad(tel) -> None:
        raise RuntimeError("a subscriber's bug")

    link.subscribe(got.append)
    link.subscribe(bad)
    assert until(lambda: len(got) >= 10)
    link.unsubscribe(got.append)
    link.unsubscribe(bad)
    link.unsubscribe(bad)  # twice: no error
    n = len(got)
    link.wait_telemetry(after=link.telemetry_count + 5)
    assert len(got) <= n + 1  # at most one in flight when it was removed
    assert link.stats.callback_errors >= 10  # counted, and the reader went on
    assert link.latest is not None and link.latest.seq != got[0].seq


def test_open_loop_plays_every_voltage_in_order(rig: FakeRig, link: RigLink, tmp_path) -> None:
    """1000 samples through a 256-sample buffer: the device plays exactly the float32 voltages."""
    v = 3.0 * np.sin(np.arange(1000) * 0.013)
    with link.recorder() as rec:
        link.play_open_loop(v)
    np.testing.assert_array_equal(np.array(rig.played), v.astype(np.float32))
    a = rec.arrays()
    played = a["mode"] == int(LinkMode.OPEN_LOOP)
    assert played.sum() >= 0.9 * v.size  # telemetry of (nearly) every played sample
    assert np.all(np.isin(a["volts"][played], v.astype(np.float32)))
    assert link.latest is not None and link.latest.mode is LinkMode.OFF
    # the CSV is a recording rip-dash identify reads
    path = tmp_path / "rec.csv"
    rows = rec.write_csv(path)
    r = read_recording(path)
    assert r.n == rows == len(rec) and r.t[0] == 0.0
    assert r.alpha[0] == pytest.approx(math.pi)
    assert r.u.max() == pytest.approx(v.max(), rel=1e-6)


def test_open_loop_refusals(rig: FakeRig, link: RigLink) -> None:
    with pytest.raises(LinkError, match="finite"):
        link.play_open_loop([0.0, math.nan])
    with pytest.raises(LinkError, match="non-empty"):
        link.play_open_loop([])
    rig.cfg.refuse_arm = Nak.NOT_AT_REST
    with pytest.raises(LinkRefused, match="not at rest") as exc:
        link.play_open_loop(np.ones(300))
    assert exc.value.reason == Nak.NOT_AT_REST


def test_arm_refusals_in_words(rig: FakeRig, link: RigLink) -> None:
    with pytest.raises(LinkError, match=r"^the rig refused to arm: no controller is loaded"):
        link.arm()
    rig.loaded = True
    rig.cfg.refuse_arm = Nak.NOT_AT_REST
    with pytest.raises(LinkError, match=r"not at rest .* catch window"):
        link.arm()
    rig.cfg.refuse_arm = 0
    link.arm()
    with pytest.raises(LinkError, match="already armed"):
        link.arm()
    link.disarm()
    assert link.wait_telemetry(after=link.telemetry_count + 2).mode is LinkMode.OFF


def test_heartbeats_hold_the_watchdog_off_and_closing_trips_it() -> None:
    rig = FakeRig(FakeConfig(watchdog_ms=250))  # 12 heartbeats: a starved process is not the test
    rig.loaded = True
    link = RigLink(rig.url)
    link.arm()
    time.sleep(1.0)  # four watchdog periods: the heartbeats keep the device armed
    assert link.latest is not None and link.latest.mode is LinkMode.BALANCE and not link.latest.faults
    link.close()
    assert until(lambda: rig.mode == LinkMode.FAULT and rig.faults & Fault.WATCHDOG)
    rig.close()


@pytest.fixture(scope="module")
def spec(designs: Designs):
    sim = SimSpec(controller="lqr", quantize=True, swingup=True, x0=(0.0, math.pi, 0.0, 0.0))
    return firmware_spec(designs, sim, "lqr")


def test_send_controller_then_arm(rig: FakeRig, link: RigLink, spec) -> None:
    link.send_controller(spec)
    assert rig.loaded
    types = rig.cfg.received
    parts = types.count(int(Msg.CTRL_PART))
    assert types.count(int(Msg.CTRL_BEGIN)) == 1 and parts >= 2 and int(Msg.CTRL_COMMIT) in types
    link.arm()
    assert link.wait_telemetry(after=link.telemetry_count + 1).mode is LinkMode.BALANCE


def test_a_begin_refused_while_the_last_set_is_pending_is_retried(rig: FakeRig, link: RigLink, spec) -> None:
    """A second controller right after a commit whose ACK was lost: the device still holds the
    first set until its sample boundary and refuses the BEGIN (SET_BAD); the host tries again a
    sample later, and gives up in words after BEGIN_TRIES."""
    rig.cfg.busy_begins = BEGIN_TRIES - 1
    link.send_controller(spec)
    assert rig.loaded and rig.cfg.busy_begins == 0
    assert rig.cfg.received.count(int(Msg.CTRL_BEGIN)) >= BEGIN_TRIES  # four refused, one taken
    rig.loaded, rig.cfg.busy_begins = False, BEGIN_TRIES
    with pytest.raises(LinkError, match="refused the controller"):
        link.send_controller(spec)
    assert not rig.loaded and rig.cfg.busy_begins == 0


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"ts": 2e-3}, "its sample period is 2000 µs, the device's 1000 µs"),
        (
            {"counts_theta": 2048},
            r"its encoder counts per rev are 2048 \(arm\) and 4096 \(pendulum\), the device's 4096",
        ),
        ({"vmax": 12.0}, "its Vmax is 12 V, the device's 10 V"),
    ],
    ids=["ts", "counts", "vmax"],
)
@pytest.mark.parametrize("check", [True, False], ids=["host-check", "device-check"])
def test_refused_controller_names_the_field(rig: FakeRig, link: RigLink, spec, change, words, check) -> None:
    """The same words whether the host's check or the device's NAK refuses it."""
    with pytest.raises(LinkError, match=r"^the rig refused the controller 'lqr': " + words):
        link.send_controller(dataclasses.replace(spec, **change), check=check)
    assert (int(Msg.CTRL_COMMIT) in rig.cfg.received) is not check  # the device was asked, or not
    assert not rig.loaded


def test_missing_port() -> None:
    with pytest.raises(LinkError, match=r"^cannot open the rig's port /nonexistent/tty0: "):
        RigLink("/nonexistent/tty0")
    free = FakeRig()
    url = free.url
    free.close()  # nothing listens there now
    with pytest.raises(LinkError, match="cannot open the rig's port tcp://"):
        RigLink(url)


def test_silent_device_and_version_mismatch() -> None:
    silent = FakeRig(FakeConfig(silent=True))
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=r"^no answer from the rig at tcp://.* within 0.3 s to HELLO$"):
        RigLink(silent.url, timeout=0.3)
    assert time.monotonic() - t0 < 2.0
    silent.close()
    other = FakeRig(FakeConfig(version=2))
    with pytest.raises(LinkError, match=r"^version mismatch: the device .* speaks protocol version 2, "):
        RigLink(other.url, timeout=0.5)
    other.close()
    with pytest.raises(LinkError, match="timeout"):
        RigLink("tcp://127.0.0.1:1", timeout=0)


def test_reconnect_says_hello_and_never_rearms() -> None:
    """The port goes away while armed: the host reopens it, says HELLO, and sends no ARM; the
    device, whose watchdog fired meanwhile, stays faulted until the user disarms."""
    rig = FakeRig()  # the firmware's 100 ms watchdog: it must fire while the host is away
    rig.loaded = True
    link = RigLink(rig.url)
    try:
        link.arm()
        rig.drop_client()
        time.sleep(0.3)  # the fake accepts again; the watchdog (100 ms) fires meanwhile
        n = len(rig.cfg.received)
        assert until(lambda: link.stats.reconnects == 1 and link.connected)
        tel = link.wait_telemetry(after=link.telemetry_count + 5)
        assert tel.mode is LinkMode.FAULT and tel.faults & Fault.WATCHDOG
        after = rig.cfg.received[n:]
        assert int(Msg.HELLO) in after and int(Msg.ARM) not in after
        link.disarm()  # still usable
        assert link.wait_telemetry(after=link.telemetry_count + 1).mode is LinkMode.OFF
    finally:
        link.close()
        rig.close()
    with pytest.raises(LinkError, match="closed"):
        link.arm()


def test_a_pty_serves_like_tcp() -> None:
    """A pseudo-terminal (the emulator's default, and what a USB serial port looks like)."""
    rig = FakeRig(pty=True)
    try:
        with RigLink(rig.url) as link:
            assert link.info is not None and link.info.ts_us == 1000
            link.play_open_loop(np.linspace(-1.0, 1.0, 300))
            np.testing.assert_array_equal(rig.played, np.linspace(-1.0, 1.0, 300).astype(np.float32))
            assert until(lambda: link.stats.rtt_count >= 3)
            with pytest.raises(LinkError, match=r"^the rig's port .* is in use by another program"):
                RigLink(rig.url)  # a second host cannot drive the same rig
    finally:
        rig.close()
