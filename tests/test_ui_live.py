"""The Live rig tab (rip_dash.ui.live) on a fake rig link.

The fake has :class:`~rip_dash.link.client.RigLink`'s interface (``info``, ``subscribe``,
``send_controller``, ``arm``, ``disarm``, ``stop``, ``play_open_loop``, ``stats``, ``close``);
the test pushes its telemetry by hand, so every step is deterministic. Sessions run on a real
viser server without a browser, with the real engine (the designs, the firmware set, the
simulation of a gain change). The browser test on the emulator is in test_browser_live.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np
import pytest
import viser

from rip_dash.errors import RipDashError
from rip_dash.firmware.spec import FirmwareSpec
from rip_dash.link.protocol import Fault, LinkMode
from rip_dash.recording import parse_recording
from rip_dash.ui.live import experiment_folder, live_view
from rip_dash.ui.live import live_plots as lp
from rip_dash.ui.live.experiment_folder import recording_csv
from rip_dash.ui.live.feed import TelemetryFeed
from rip_dash.ui.live.hub import LiveError, RigHub, Seat
from rip_dash.ui.live.live_view import LiveView
from rip_dash.ui.live.twin import rig_inputs
from rip_dash.ui.session import Session

TS_US = 2000
#: The emulator's limits in these tests: a loaded 2-core machine (other tests) may hold the emulator's
#: loop for more than its default 10 ms or the host's heartbeat for more than 100 ms, and an armed
#: device then faults (OVERRUN, WATCHDOG), as a real board should; these tests are not about that.
LATE = ("--late-limit", "0.1", "--watchdog-ms", "1000")
INFO = SimpleNamespace(
    fw_major=1, fw_minor=0, flags=0, ts_us=TS_US, counts_theta=4096, counts_alpha=4096, vmax=10.0,
    theta_limit=math.radians(90.0), watchdog_ms=100, max_nc=8, ol_capacity=256,
)  # fmt: skip


class FakeLink:
    """RigLink's interface; telemetry only when the test calls :meth:`emit`."""

    def __init__(self, port: str) -> None:
        self.port, self.info = port, INFO
        self.subscribers: list = []
        self.sent: list[FirmwareSpec] = []
        self.calls: list[str] = []
        self.mode, self.faults, self.t = int(LinkMode.OFF), 0, 0.0
        self.refuse_arm: str | None = None
        self.stats = {"frames_per_s": 500.0, "crc_errors": 3, "bad_frames": 1, "lost": 2, "overruns": 0}
        self.closed = False

    def subscribe(self, cb) -> None:
        self.subscribers.append(cb)

    def unsubscribe(self, cb) -> None:
        self.subscribers.remove(cb)

    def emit(self, theta: float, alpha: float, volts: float = 0.0, n: int = 1) -> None:
        for _ in range(n):
            self.t += TS_US * 1e-6
            tel = SimpleNamespace(
                t=self.t, theta=theta, alpha=alpha, volts=volts, mode=self.mode, faults=self.faults
            )
            for cb in list(self.subscribers):
                cb(tel)

    def send_controller(self, spec: FirmwareSpec) -> None:
        if round(spec.ts * 1e6) != self.info.ts_us:
            raise RipDashError(f"refused controller: ts {spec.ts} is not the device's")
        self.sent.append(spec)

    def arm(self) -> None:
        self.calls.append("arm")
        if self.refuse_arm:
            raise RipDashError(f"refused arm: {self.refuse_arm}")
        self.mode = int(LinkMode.BALANCE)

    def disarm(self) -> None:
        self.calls.append("disarm")
        self.mode, self.faults = int(LinkMode.OFF), 0

    def stop(self) -> None:
        self.calls.append("stop")
        self.mode = int(LinkMode.OFF)

    def play_open_loop(self, volts: np.ndarray) -> None:
        self.calls.append(f"play {len(volts)}")
        self.mode = int(LinkMode.OPEN_LOOP)
        for k, v in enumerate(volts):
            self.emit(0.01 * k, math.pi, float(v))
        self.mode = int(LinkMode.OFF)
        self.emit(0.01 * len(volts), math.pi, 0.0, n=3)

    def close(self) -> None:
        self.closed = True


@pytest.fixture()
def hub() -> tuple[RigHub, dict[str, FakeLink]]:
    links: dict[str, FakeLink] = {}

    def opener(port: str) -> FakeLink:
        if port == "missing":
            raise RipDashError("no such port: missing")
        links[port] = FakeLink(port)
        return links[port]

    return RigHub(opener), links


@pytest.fixture()
def session(server: viser.ViserServer, hub, monkeypatch) -> Iterator[Session]:
    monkeypatch.setattr(live_view, "HUB", hub[0])
    s = Session(server.gui, server.scene, preset="paper")
    assert s.wait_idle(60)
    yield s
    s.stop()
    server.gui.reset()


def _wait(cond, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


# ---------------------------------------------------------------------- the parts without viser
def test_feed_keeps_the_last_samples_and_captures_a_recording():
    feed = TelemetryFeed(history=50)
    assert feed.latest() is None and feed.window(1.0).n == 0
    for k in range(180):
        feed.push(SimpleNamespace(t=k * 0.01, theta=k, alpha=-k, volts=0.5, mode=2, faults=0))
        if k == 9:
            feed.start_capture()
    w = feed.window(0.1)
    assert w.n == 11 and w.t[-1] == pytest.approx(1.79) and w.theta[0] == 169
    assert feed.window(100.0).n == 50  # the ring's length
    assert feed.latest().theta == 179
    rec = feed.end_capture("x.csv")
    assert rec.n == 170 and rec.t[0] == 0.0 and rec.theta[0] == 10 and rec.name == "x.csv"
    assert not feed.capturing


def test_feed_unwraps_the_device_clock():
    feed = TelemetryFeed(history=10)
    top = 2.0**32 * 1e-6
    for t in (top - 0.002, top - 0.001, 0.0, 0.001):
        feed.push(SimpleNamespace(t=t, theta=0, alpha=0, volts=0, mode=0, faults=0))
    assert np.all(np.diff(feed.window(10.0).t) > 0)


def test_recording_csv_is_read_back_as_the_same_recording():
    feed = TelemetryFeed()
    feed.start_capture()
    for k in range(120):
        tel = SimpleNamespace(t=k * 0.002, theta=0.1 * k, alpha=3.0 - 1e-3 * k, volts=1.5, mode=4, faults=0)
        feed.push(tel)
    rec = feed.end_capture("r.csv")
    back = parse_recording(recording_csv(rec), "r.csv")
    for col in ("t", "theta", "alpha", "u"):
        assert np.array_equal(getattr(back, col), getattr(rec, col))


def test_hub_first_tab_holds_others_watch_and_the_holder_leaving_disarms(hub):
    rigs, links = hub
    a, b = Seat("tab A"), Seat("tab B")
    ra = rigs.join(" tcp://x:1 ", a)
    rb = rigs.join("tcp://x:1", b)
    assert ra is rb and ra.holds(a) and not ra.holds(b) and len(links) == 1
    with pytest.raises(LiveError, match="tab A holds it"):
        ra.require(b)
    assert not ra.take(b)
    rigs.leave(ra, a)
    assert links["tcp://x:1"].calls == ["disarm"] and ra.holder is None
    assert ra.take(b) and ra.holds(b)
    rigs.leave(ra, b)
    assert links["tcp://x:1"].closed and rigs.rigs() == {}
    with pytest.raises(LiveError, match="port"):
        rigs.join("  ", a)


def test_rig_inputs_take_the_rigs_period_counts_and_vmax(paper):
    from rip_dash.design import default_design
    from rip_dash.sim.simulate import SimSpec

    design = default_design(paper).replace(ts_fb=0.005)
    sim = SimSpec(delay=0.005)
    info = SimpleNamespace(**{**vars(INFO), "vmax": 6.0})
    params, d, s, notes = rig_inputs(paper, design, sim, info, "lqr")
    assert d.ts_fb == 0.002 and s.counts == 4096 and s.quantize and params.Vmax == 6.0
    assert s.delay == pytest.approx(0.002)  # one sample, at the rig's period
    assert any("T_fb 5 ms" in n for n in notes) and any("Vmax" in n for n in notes)
    with pytest.raises(LiveError, match="PID"):
        rig_inputs(paper, design, sim, info, "pid")
    *_, notes = rig_inputs(paper, design, sim, SimpleNamespace(**{**vars(INFO), "counts_alpha": 2048}), "lqr")
    assert any("α's encoder: 2048" in n for n in notes)


def test_change_data_draws_the_simulation_only_after_the_change():
    from rip_dash.ui.live.feed import Window

    t = np.arange(0.0, 2.0, 0.01)
    w = Window(t, np.zeros_like(t), np.full_like(t, 0.1), np.ones_like(t), np.zeros_like(t))
    sim = SimpleNamespace(t=np.arange(0.0, 0.5, 0.01), x=np.zeros((50, 4)), u=np.full(50, 2.0))
    tt, measured, simulated = lp.change_data(w, 1.0, sim, "volts")
    assert tt[0] == pytest.approx(-lp.CHANGE_BEFORE)
    assert np.all(measured == 1.0)
    assert np.all(np.isnan(simulated[tt < 0])) and np.all(simulated[(tt >= 0) & (tt <= 0.49)] == 2.0)
    assert np.all(np.isnan(simulated[tt > 0.5]))


def test_the_refresh_poses_charts_and_reads_out_what_its_tab_holds():
    """LiveRefresh on a stand-in tab, without viser: each refresh poses the 3D rig at a new
    sample only, charts and hooks every CHART_EVERY, the mode on a change, stats every STATS_EVERY."""
    from contextlib import nullcontext

    from rip_dash.ui.live.hub import SharedRig
    from rip_dash.ui.live.refresh import CHART_EVERY, STATS_EVERY, LiveRefresh

    link = FakeLink("x")
    rig = SharedRig("x", link)
    handle = SimpleNamespace
    tab = SimpleNamespace(
        rig=rig, change=None, closed=False, strips={k: handle() for k in lp.STRIPS},
        change_plots={}, change_md=handle(), mode_md=handle(), stats_md=handle(),
    )  # fmt: skip
    put: list[tuple[object, str]] = []
    poses: list[tuple[float, float, int]] = []
    calls: list[str] = []
    refresh = LiveRefresh(
        tab,
        put=lambda h, attr, value: (put.append((h, attr)), setattr(h, attr, value)),
        flush=lambda: calls.append("flush"),
        atomic=nullcontext,
        pose=lambda th, al, mode: poses.append((th, al, mode)),
        label=lambda text: calls.append(text),
        on_charts=lambda latest: calls.append(f"charts {latest is not None}"),
        on_stats=lambda: calls.append("stats"),
    )
    shown = refresh.refresh(rig, 0, (None, -1, -1))
    assert poses == [] and shown == (None, -1, -1)
    assert not hasattr(tab.mode_md, "content") and "live rig · no telemetry" not in calls  # as shown
    assert calls[:2] == ["charts False", "stats"] and "500" in tab.stats_md.content
    link.mode = int(LinkMode.BALANCE)
    link.emit(0.1, 0.02, 1.5)
    calls.clear()
    shown = refresh.refresh(rig, 1, shown)
    assert poses == [(0.1, 0.02, 2)] and shown[1:] == (int(LinkMode.BALANCE), 0)
    assert "Mode: **" in tab.mode_md.content and any(c.startswith("live rig · ") for c in calls)
    assert "charts True" not in calls and "stats" not in calls  # not the n for those
    refresh.refresh(rig, CHART_EVERY, shown)  # the same sample: no new pose, the charts again
    assert len(poses) == 1 and (tab.strips["theta"], "data") in put
    assert float(tab.strips["theta"].data[1][-1]) == pytest.approx(math.degrees(0.1))
    assert refresh.refreshes == 3 and calls.count("flush") == 2
    refresh.refresh(rig, STATS_EVERY, (None, -1, -1))  # a fresh tab: mode shown, stats
    assert calls[-3:] == ["live rig · balancing", "stats", "flush"]  # 15: not a chart's turn
    refresh.start()
    assert refresh.running and _wait(lambda: refresh.refreshes > 5)
    tab.rig = None
    refresh.wake()
    assert _wait(lambda: not refresh.running, 2)


# ---------------------------------------------------------------------- the tab on a session
def test_connect_follows_the_rig_and_shows_stats_mode_and_faults(session, hub):
    live, links = session.live, hub[1]
    assert not live.connect("missing")
    assert "no such port" in live.message.content and not live.connected
    assert live.connect("tcp://127.0.0.1:9")
    link = links["tcp://127.0.0.1:9"]
    assert session.player.held and live.stop_button.visible and "holds the rig" in live.info_md.content
    state = session.player.state
    session.player.seek(1.0, play=False)  # the playback stands aside while the tab drives the rig
    assert session.player.state is state
    assert "2 ms" in live.info_md.content and "4096/4096" in live.info_md.content
    link.emit(0.2, 0.05, 1.0, n=300)
    arm, pendulum = session.rig.arm, session.rig.pendulum  # the 3D rig's nodes, as sent to the page
    assert _wait(
        lambda: (
            np.allclose(arm.wxyz, (math.cos(0.1), 0, 0, math.sin(0.1)))
            and np.allclose(pendulum.wxyz, (math.cos(0.025), math.sin(0.025), 0, 0))
        )
    )
    expected = "**500** frames/s · CRC errors **3** · bad frames **1** · lost **2** · overruns **0**"
    assert _wait(lambda: expected in live.stats_md.content), live.stats_md.content
    assert _wait(lambda: float(live.strips["theta"].data[1][-1]) == pytest.approx(math.degrees(0.2)))
    link.faults = int(Fault.WATCHDOG)
    link.mode = int(LinkMode.FAULT)
    link.emit(0.2, 0.05)
    assert _wait(lambda: "host fell silent" in live.mode_md.content), live.mode_md.content
    live.disconnect()
    assert not session.player.held and not live.stop_button.visible and link.closed
    session.player.seek(1.0, play=False)
    assert session.player.state is not state and session.player.playback_time == pytest.approx(1.0)
    assert link.calls == ["disarm"]  # the holder left


def test_send_arm_change_gains_while_armed_and_stop(session, hub):
    live, links = session.live, hub[1]
    assert live.connect("pty")
    link = links["pty"]
    link.emit(0.0, 0.01, n=20)
    link.refuse_arm = "the pendulum is not near rest"
    assert not live.arm() and "not near rest" in live.message.content
    link.refuse_arm = None
    sent = live.send()
    assert sent is not None and link.sent[-1] is sent.spec and sent.spec.ts == 0.002
    assert sent.spec.counts_theta == 4096 and sent.spec.vmax == 10.0
    assert "T_fb 1 ms → the rig's 2 ms" in live.sent_md.content  # the note says what differs
    assert live.arm() and link.mode == LinkMode.BALANCE
    link.emit(0.0, 0.01, n=5)  # telemetry says balancing
    k_before = np.asarray(sent.designs.lqr.K).copy()
    session.apply_values({"q22": 20.0})
    assert session.wait_idle(60)
    second = live.send()
    assert second is not None and len(link.sent) == 2
    assert not np.allclose(np.asarray(second.designs.lqr.K), k_before)
    change = live.change
    assert change is not None and change.sent is second
    for k in range(150):  # the rig after the change: a small decaying swing
        link.emit(0.0, 0.02 * math.exp(-k * 0.02), -0.5)
    assert _wait(lambda: change.sim is not None), live.change_md.content
    assert change.sim.t[-1] == pytest.approx(3.0)
    assert "simulation of the same change" in live.change_md.content
    assert _wait(lambda: np.isfinite(np.asarray(live.change_plots["alpha"].data[2], dtype=float)).any())
    assert live.stop_rig() and link.calls[-1] == "stop" and "stopped" in live.message.content


def test_a_second_tab_watches_cannot_arm_and_takes_over_when_the_holder_leaves(server, session, hub):
    live, links = session.live, hub[1]
    with server.gui.add_folder("other tab"):

        def current():
            raise RipDashError("this tab never sends")

        link = live_view.LiveLink(current, lambda _: None, lambda *_: None, lambda *_: False, lambda: None)
        other = LiveView(server.gui, session.view.cache, link, live_view.stop_button(server.gui), hub=hub[0])
    try:
        assert live.connect("tcp://h:1") and other.connect("tcp://h:1")
        assert len(links) == 1 and live.holds and not other.holds
        assert "Watching" in other.info_md.content
        assert other.send_button.disabled and other.arm_button.disabled
        assert not other.arm() and "watches the rig" in other.message.content
        assert links["tcp://h:1"].calls == []
        assert other.stop_rig() and links["tcp://h:1"].calls == ["stop"]  # any tab may stop
        live.disconnect()
        assert _wait(lambda: other.take_button.visible)
        assert other.take() and other.holds and not other.arm_button.disabled
    finally:
        other.stop()


def test_record_an_experiment_into_the_rig_tab(session, hub, monkeypatch):
    def volts(name, amplitude, duration, ts, seed=0):
        n = int(round(duration / ts))
        return np.where(np.arange(n) % 100 < 50, amplitude, -amplitude)

    monkeypatch.setattr(experiment_folder, "experiment_volts", volts)
    live = session.live
    assert live.record() is None and "connect" in live.message.content
    assert not live.built  # a tab that never connects has only the port and Connect
    assert live.connect("pty") and live.built
    live.experiments.fit_after.value = False
    live.experiments.duration.value = 1.0
    job = live.record()
    assert job is not None
    job.thread.join(10)
    assert _wait(lambda: "✔ recorded" in live.experiments.status.content), live.experiments.status.content
    rec = session.rig_view.recording
    assert rec.name == "live-steps.csv" and rec.n >= 500
    assert set(np.unique(rec.u)) <= {0.0, 2.0, -2.0}
    live.experiments.amplitude.value = 20.0
    assert live.record() is None and "Vmax" in live.message.content
    live.experiments.amplitude.value = 2.0
    live.experiments.fit_after.value = True  # recorded, then the Rig tab fits it
    job = live.record()
    assert job is not None
    job.thread.join(10)
    assert _wait(lambda: "fitting" in live.experiments.status.content), live.experiments.status.content
    assert session.rig_view.running is not None or session.rig_view.result is not None
    session.rig_view.cancel()


def test_send_each_new_design_while_armed(session, hub):
    live, links = session.live, hub[1]
    assert live.connect("pty")
    link = links["pty"]
    assert live.send() is not None and live.arm()
    link.emit(0.0, 0.01, n=5)
    live.auto_send.value = True
    session.apply_values({"q22": 5.0})  # a design change while armed: sent without a click
    assert session.wait_idle(60)
    assert _wait(lambda: len(link.sent) == 2), live.message.content
    assert live.change is not None and live.change.sent.designs.spec.q[1] == 5.0
    live.disarm()
    link.emit(0.0, 0.01, n=5)
    session.apply_values({"q22": 7.0})  # disarmed: nothing is sent
    assert session.wait_idle(60)
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        assert len(link.sent) == 2
        time.sleep(0.05)


def test_a_closed_session_leaves_the_rig(server, hub, monkeypatch):
    monkeypatch.setattr(live_view, "HUB", hub[0])
    s = Session(server.gui, server.scene, preset="paper")
    assert s.live.connect("pty") and s.live.refreshing
    s.stop()
    assert hub[1]["pty"].closed and hub[1]["pty"].calls == ["disarm"]
    assert _wait(lambda: not s.live.refreshing, 2)
    server.gui.reset()


# ---------------------------------------------------------------------- the real RigLink, a stand-in device
@pytest.fixture()
def real_session(server: viser.ViserServer, monkeypatch) -> Iterator[Session]:
    rigs = RigHub()  # the real opener: rip_dash.link.client.RigLink
    monkeypatch.setattr(live_view, "HUB", rigs)
    s = Session(server.gui, server.scene, preset="paper")
    assert s.wait_idle(60)
    yield s
    s.stop()
    server.gui.reset()


def test_real_link_telemetry_send_arm_refusals_and_stop(real_session):
    from fake_rig import PATIENT_MS, FakeConfig, FakeRig

    rig = FakeRig(FakeConfig(ts_us=1000, vmax=12.0, alpha_counts=8, watchdog_ms=PATIENT_MS))  # near upright
    live = real_session.live
    try:
        assert live.connect(rig.url), live.message.content
        assert "firmware" in live.info_md.content and "1 ms" in live.info_md.content
        assert _wait(lambda: live.rig.feed.pushed > 200)
        assert _wait(lambda: "Link: **–**" not in live.stats_md.content and "ms" in live.stats_md.content)
        assert _wait(lambda: "off (disarmed)" in live.mode_md.content), live.mode_md.content
        assert not live.arm() and "arm refused" in live.message.content  # nothing loaded: the device's NAK
        sent = live.send()  # at the rig's Vmax of 12 V, not the dashboard's 10 V
        assert sent is not None, live.message.content
        assert sent.spec.vmax == 12.0 and "Vmax 10 V → the rig's 12 V" in live.sent_md.content
        assert live.arm() and _wait(lambda: "balancing" in live.mode_md.content), live.message.content
        live.controller.value = "PID"  # paper's PID at T = 10 ms, the rig at 1 ms: refused in words
        assert live.send() is None and "set the PID's T to 1 ms" in live.message.content
        assert live.stop_rig() and _wait(lambda: rig.mode == LinkMode.OFF)
    finally:
        live.disconnect()
        rig.close()


def test_real_link_experiment_goes_into_the_rig_tab(real_session):
    from fake_rig import PATIENT_MS, FakeConfig, FakeRig

    rig = FakeRig(FakeConfig(watchdog_ms=PATIENT_MS))
    live = real_session.live
    try:
        assert live.connect(rig.url), live.message.content
        live.experiments.fit_after.value = False
        live.experiments.duration.value = 1.0
        live.experiments.amplitude.value = 1.5
        job = live.record()
        assert job is not None, live.message.content
        job.thread.join(15)
        assert "✔ recorded" in live.experiments.status.content, live.experiments.status.content
        rec = real_session.rig_view.recording
        assert rec is not None and rec.name == "live-steps.csv"
        expected = experiment_folder.experiment_volts("steps", 1.5, 1.0, 1e-3).astype(np.float32)
        assert np.array_equal(np.asarray(rig.played, dtype=np.float32), expected)  # the device played it all
        u = rec.u.astype(np.float32)
        k = int(np.flatnonzero(u)[0])
        assert np.array_equal(u[k : k + expected.size], expected)  # and the tab recorded every sample
    finally:
        live.disconnect()
        rig.close()


# ---------------------------------------------------------------------- the emulated rig
def test_on_the_emulator_swing_up_balance_change_q22_and_stop(real_session, tmp_path):
    """The issue's live tuning on ``rip-dash emulate`` (the firmware's own C behind the link): the
    dashboard's LQR with swing-up is sent and armed, swings up and balances; q22 changed and sent
    again while balancing, the tab simulates the same change from the rig's state and draws both;
    Stop leaves 0 V."""
    from rip_dash.emulator import spawn

    s, live = real_session, real_session.live
    s.apply_values({"scenario": "swingup"})
    assert s.wait_idle(60)
    log = tmp_path / "emu.csv"
    with spawn(preset="paper", port="tcp://127.0.0.1:0", log=log, seed=1, args=LATE) as port:
        assert live.connect(port), live.message.content
        assert _wait(lambda: "off (disarmed)" in live.mode_md.content and "α +180.0°" in live.mode_md.content)
        assert live.send() is not None and live.arm(), live.message.content
        assert _wait(lambda: live.rig.feed.latest().mode == LinkMode.SWING, 5)
        assert _wait(lambda: live.rig.feed.latest().mode == LinkMode.BALANCE, 30), live.mode_md.content
        time.sleep(1.0)
        s.apply_values({"q22": 20.0})
        assert s.wait_idle(60)
        second = live.send()
        assert second is not None and live.change is not None, live.message.content
        change = live.change
        assert _wait(lambda: change.sim is not None, 10), live.change_md.content
        measured = live.rig.feed.window(1.0)
        assert np.all(measured.mode[measured.t > change.t] == LinkMode.BALANCE)  # bumpless: still balancing
        assert np.max(np.abs(np.degrees(wrap_alpha(measured.alpha)))) < 5.0
        sim_alpha = np.degrees(change.sim.x[:, 1])
        assert np.max(np.abs(sim_alpha)) < 5.0 and np.all(change.sim.mode == 2)  # the simulation balances too
        assert _wait(lambda: np.isfinite(np.asarray(live.change_plots["volts"].data[2], dtype=float)).any())
        assert "overruns" in live.stats_md.content
        assert live.stop_rig()
        latest = live.rig.feed.latest
        assert _wait(lambda: latest().volts == 0.0 and latest().mode == LinkMode.OFF)
        live.disconnect()


def wrap_alpha(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_a_lost_link_is_a_message_and_the_tab_goes_on(real_session):
    from fake_rig import FakeRig

    rig = FakeRig()
    live = real_session.live
    try:
        assert live.connect(rig.url), live.message.content
        assert _wait(lambda: live.rig.feed.pushed > 50)
        rig.close()  # the device is gone (unplugged, the emulator killed)
        assert not live.arm() and "arm refused" in live.message.content  # a LinkError in words
        assert live.send() is None and "not sent" in live.message.content
        refreshes = live.refreshes
        assert _wait(lambda: live.refreshes > refreshes + 10)  # the page still refreshes
        assert _wait(lambda: "Link: **0** frames/s" in live.stats_md.content), live.stats_md.content
    finally:
        live.disconnect()
    assert not live.connected and real_session.player.held is False
    assert not live.connect(rig.url) and "could not connect" in live.message.content


def test_reconnecting_at_once_refreshes_at_the_usual_rate(session, hub):
    live = session.live
    assert live.connect("a")
    live.disconnect()
    assert live.connect("b")  # maybe before the first refresh thread has seen the disconnect
    n0, t0 = live.refreshes, time.monotonic()
    time.sleep(1.0)
    rate = (live.refreshes - n0) / (time.monotonic() - t0)
    assert 5 < rate <= 1.0 / live_view.REFRESH + 1, rate  # not a spinning loop
