"""The rig link's transport (rip_dash.link.transport) on its own, against the stand-in device.

tests/test_link_client.py pins the session (RigLink) over it; these pin what the transport
promises its owner: answers matched to their seq, messages handed up, the telemetry count an
answer carries, round trips, reconnects, and waiters failed on close.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator

import pytest
from fake_rig import PATIENT_MS, FakeConfig, FakeRig
from waiting import until

from rip_dash.link.protocol import LinkMode, Msg, Nak, pack_body
from rip_dash.link.readings import LinkError
from rip_dash.link.transport import Transport, Waiter


class Owner:
    """What a session gives a transport: a record of the messages and reconnects."""

    def __init__(self) -> None:
        self.messages: list[Msg] = []
        self.telemetry = 0
        self.reconnects = 0
        self.transport: Transport | None = None

    def on_message(self, msg: Msg, fields, frame, now: float) -> None:
        self.messages.append(msg)
        if msg is Msg.TELEMETRY:
            assert isinstance(now, float) and fields["mode"] in (int(m) for m in LinkMode)
            self.telemetry += 1

    def on_reconnect(self) -> None:
        self.reconnects += 1
        assert self.transport is not None
        self.transport.send(Msg.HELLO)


@pytest.fixture
def rig() -> Iterator[FakeRig]:
    r = FakeRig(FakeConfig(watchdog_ms=PATIENT_MS))
    yield r
    r.close()


def _open(url: str, owner: Owner, timeout: float = 2.0) -> Transport:
    t = Transport(
        url, timeout=timeout, baudrate=921600, on_message=owner.on_message, on_reconnect=owner.on_reconnect
    )
    owner.transport = t
    t.start()
    return t


def test_hello_info_ack_and_the_telemetry_count_of_an_answer(rig: FakeRig) -> None:
    owner = Owner()
    t = _open(rig.url, owner)
    try:
        info = t.expect(Msg.INFO)
        t.send(Msg.HELLO)
        msg, fields = t.wait(info, "HELLO")
        assert msg is Msg.INFO and fields["ts_us"] == 1000
        assert Msg.INFO in owner.messages  # handed up before the waiter woke
        assert until(lambda: owner.telemetry >= 20)
        waiter = Waiter()
        seq = t.send(Msg.DISARM, b"", waiter)
        msg, fields = t.wait(waiter, "DISARM")
        assert msg is Msg.ACK and fields["of_seq"] == seq
        assert Msg.ACK not in owner.messages and Msg.NAK not in owner.messages
        # the count the answer carries: telemetry handed up before the ACK, so at most now's
        assert 20 <= waiter.telemetry_count <= owner.telemetry
        refused = Waiter()
        seq = t.send(Msg.ARM, pack_body(Msg.ARM, what=0), refused)  # nothing loaded
        msg, fields = t.wait(refused, "to arm")  # a NAK is an answer: the session words it
        assert msg is Msg.NAK and fields["of_seq"] == seq and fields["reason"] == Nak.NO_CONTROLLER
    finally:
        t.close()


def test_round_trips_and_counts(rig: FakeRig) -> None:
    owner = Owner()
    t = _open(rig.url, owner)
    try:
        t.wait(t.expect(Msg.INFO), "HELLO", lambda: t.send(Msg.HELLO))  # silence until resent
        assert until(lambda: t.counts()["rtt_count"] >= 10)  # heartbeats, 50 a second
        c = t.counts()
        assert 0 < c["rtt_p50"] <= c["rtt_p99"] < 1.0
        assert c["frames"] >= owner.telemetry > 0 and c["crc_errors"] == 0 and c["reconnects"] == 0
        assert 0 < c["frames_per_s"] <= 1100
        got = t.rtt_samples(clear=True)
        assert len(got) >= 10 and all(0 < r < 1.0 for r in got)
        assert len(t.rtt_samples()) < len(got)  # cleared: only what arrived since
    finally:
        t.close()


def test_reconnect_calls_the_owner_and_close_fails_what_waits(rig: FakeRig) -> None:
    owner = Owner()
    t = _open(rig.url, owner)
    try:
        t.wait(t.expect(Msg.INFO), "HELLO", lambda: t.send(Msg.HELLO))
        rig.drop_client()
        assert until(lambda: owner.reconnects == 1 and t.connected and t.reconnects == 1)
        assert until(lambda: owner.messages.count(Msg.INFO) == 2)  # the owner's HELLO answered
        waiter = t.expect(Msg.OL_DATA)  # a type the device never sends
        errors: list[BaseException] = []

        def waiting() -> None:
            try:
                t.wait(waiter, "nothing")
            except LinkError as exc:
                errors.append(exc)

        th = threading.Thread(target=waiting)
        th.start()
        t.close()  # before or while it waits: either way the waiter fails
        th.join(2.0)
        assert len(errors) == 1 and "closed" in str(errors[0])
        assert t.closed and not t.connected
        with pytest.raises(LinkError, match="down"):
            t.send(Msg.HEARTBEAT)
    finally:
        t.close()


def test_a_silent_device_times_out_and_nothing_is_handed_up() -> None:
    silent = FakeRig(FakeConfig(silent=True))
    owner = Owner()
    t = _open(silent.url, owner, timeout=0.2)
    try:
        with pytest.raises(LinkError, match=r"^no answer from the rig at tcp://.* within 0.2 s to HELLO$"):
            t.wait(t.expect(Msg.INFO), "HELLO", lambda: t.send(Msg.HELLO))
        assert owner.messages == [] and math.isnan(t.counts()["rtt_p50"])
    finally:
        t.close()
        silent.close()
