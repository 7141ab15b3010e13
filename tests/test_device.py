"""The rig link's device firmware (rip_dash/firmware/c, through rip_dash.firmware.device.Device),
driven with frames made by rip_dash.link.protocol: docs/protocol.md's Behaviour, rule by rule."""

from __future__ import annotations

import pytest

from rip_dash.firmware.device import Device, DeviceConfig, DeviceError
from rip_dash.link.protocol import Frame, FrameDecoder, LinkMode, Msg, encode_frame, pack_body, unpack_body

CFG = DeviceConfig(ts_us=1000, counts_theta=2048, counts_alpha=4096, vmax=10.0, theta_limit=1.5)


class Host:
    """A device and the host's side of its link: frames out with a seq, frames back decoded."""

    def __init__(self, config: DeviceConfig = CFG, library=None) -> None:
        self.dev = Device(config, library)
        self.dec = FrameDecoder()
        self.seq = 0
        self.now = 0

    def send(self, msg: Msg, tail: bytes = b"", **fields) -> int:
        self.seq += 1
        self.dev.rx(encode_frame(Frame(msg, self.seq, 0, pack_body(msg, tail, **fields))), self.now)
        return self.seq

    def step(self, theta: int = 0, alpha: int = 0, n: int = 1) -> float:
        u = 0.0
        for _ in range(n):
            self.now += self.dev.config.ts_us
            u = self.dev.step(theta, alpha, self.now)
        return u

    def frames(self) -> list[tuple[Msg, dict, Frame]]:
        return [(*unpack_body(f)[:2], f) for f in self.dec.feed(self.dev.tx())]


def test_hello_answers_info_then_telemetry_every_sample() -> None:
    h = Host()
    h.step(n=3)
    assert h.dev.tx() == b""  # silent until the first HELLO
    h.send(Msg.HELLO)
    ((msg, info, _),) = h.frames()
    assert msg is Msg.INFO
    assert info == {"fw_major": 1, "fw_minor": 0, "flags": 0, "ts_us": 1000, "counts_theta": 2048,
                    "counts_alpha": 4096, "vmax": 10.0, "theta_limit": 1.5, "watchdog_ms": 100,
                    "max_nc": 8, "reserved": 0, "ol_capacity": 256}  # fmt: skip
    for k in range(5):
        h.step(theta=k, alpha=-3 * k)
    tel = h.frames()
    assert [m for m, _, _ in tel] == [Msg.TELEMETRY] * 5
    assert [(f["theta_counts"], f["alpha_counts"]) for _, f, _ in tel] == [(k, -3 * k) for k in range(5)]
    assert all(f["volts"] == 0.0 and f["mode"] == LinkMode.OFF and f["ack_seq"] == 1 for _, f, _ in tel)
    assert [fr.t_us for _, _, fr in tel] == [4000 + 1000 * k for k in range(5)]
    assert h.dec.lost == 0 and h.dec.crc_errors == 0


@pytest.mark.parametrize("field,value", [("ts_us", 0), ("max_nc", 9), ("vmax", -1.0), ("ol_capacity", 0),
                                         ("theta_limit", float("nan")), ("counts_alpha", 1.5)])  # fmt: skip
def test_bad_config_refused(field: str, value) -> None:
    kwargs = {"ts_us": 1000, "counts_theta": 2048, "counts_alpha": 4096, "vmax": 10.0, "theta_limit": 1.5}
    kwargs[field] = value
    with pytest.raises(DeviceError, match=field):
        DeviceConfig(**kwargs)
