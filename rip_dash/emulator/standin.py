"""A stand-in for the firmware's :class:`rip_dash.firmware.device.Device` until that exists.

It speaks just enough of docs/protocol.md for the emulator's loop and transports to be built and
tested: HELLO -> INFO, TELEMETRY every sample from the first HELLO, ACK for DISARM and STOP, NAK
``NO_CONTROLLER`` for ARM and ``SET_BAD`` for a controller set. It never drives the motor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rip_dash.link.protocol import Frame, FrameDecoder, LinkMode, Msg, Nak, encode_frame, pack_body

__all__ = ["StandInConfig", "StandInDevice"]


@dataclass(frozen=True)
class StandInConfig:
    """The fields of the device branch's ``DeviceConfig`` the stand-in reads."""

    ts_us: int = 1000
    counts_theta: int = 4096
    counts_alpha: int = 4096
    vmax: float = 10.0
    theta_limit: float = math.pi
    watchdog_ms: int = 100
    max_nc: int = 8
    ol_capacity: int = 256
    fw_major: int = 0
    fw_minor: int = 0


class StandInDevice:
    """Device's interface (``rx``, ``step``, ``missed_deadline``, ``tx``, ``mode``, ``faults``)."""

    def __init__(self, config: StandInConfig, library: object = None) -> None:
        self.config = config
        self._dec = FrameDecoder()
        self._out = bytearray()
        self._seq = 0
        self._talking = False
        self._ack_seq = 0
        self._overruns = 0

    def _send(self, msg: Msg, now_us: int, **fields: int | float) -> None:
        self._out += encode_frame(Frame(int(msg), self._seq, now_us, pack_body(msg, **fields)))
        self._seq = (self._seq + 1) & 0xFFFF

    def rx(self, data: bytes, now_us: int) -> None:
        c = self.config
        for f in self._dec.feed(data):
            self._ack_seq = f.seq
            if f.type == Msg.HELLO:
                self._talking = True
                self._send(
                    Msg.INFO, now_us, fw_major=c.fw_major, fw_minor=c.fw_minor, flags=0, ts_us=c.ts_us,
                    counts_theta=c.counts_theta, counts_alpha=c.counts_alpha, vmax=c.vmax,
                    theta_limit=c.theta_limit, watchdog_ms=c.watchdog_ms, max_nc=c.max_nc, reserved=0,
                    ol_capacity=c.ol_capacity,
                )  # fmt: skip
            elif f.type in (Msg.DISARM, Msg.STOP):
                self._send(Msg.ACK, now_us, of_type=f.type, of_seq=f.seq)
            elif f.type in (Msg.ARM, Msg.CTRL_BEGIN, Msg.CTRL_PART, Msg.CTRL_COMMIT, Msg.OL_DATA):
                reason = Nak.NO_CONTROLLER if f.type == Msg.ARM else Nak.SET_BAD
                self._send(Msg.NAK, now_us, of_type=f.type, of_seq=f.seq, reason=int(reason))

    def step(self, theta_counts: int, alpha_counts: int, now_us: int) -> float:
        if self._talking:
            self._send(
                Msg.TELEMETRY, now_us, theta_counts=theta_counts, alpha_counts=alpha_counts, volts=0.0,
                mode=int(LinkMode.OFF), faults=0, overruns=self._overruns & 0xFFFF, ol_left=0,
                ack_seq=self._ack_seq,
            )  # fmt: skip
        return 0.0

    def missed_deadline(self) -> None:
        self._overruns += 1

    def tx(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out

    @property
    def mode(self) -> int:
        return int(LinkMode.OFF)

    @property
    def faults(self) -> int:
        return 0
