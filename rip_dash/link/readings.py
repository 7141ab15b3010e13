"""What the rig link reads and reports, without threads: the device's INFO, its telemetry, the
link's counters, the errors and the NAK reasons in words (:mod:`rip_dash.link.client` uses them).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.link.protocol import VERSION, Fault, LinkMode, Nak

__all__ = [
    "NAK_WORDS",
    "DeviceInfo",
    "LinkError",
    "LinkRefused",
    "LinkStats",
    "Telemetry",
    "fault_names",
    "serial_url",
]

#: Each NAK reason in words, for :class:`LinkError`.
NAK_WORDS: dict[int, str] = {
    Nak.VERSION: "the device speaks another protocol version",
    Nak.TYPE: "the device does not know the message type",
    Nak.LENGTH: "the message's length does not fit its type",
    Nak.NO_CONTROLLER: "no controller is loaded (send one first)",
    Nak.NOT_AT_REST: "the rig is not at rest (both encoders must hold still over 16 samples; to balance "
    "without a swing-up the pendulum must also be within the catch window of upright)",
    Nak.FAULTED: "a fault is latched (disarm first)",
    Nak.SET_CRC: "the controller set's CRC or length is not the one announced",
    Nak.SET_TS: "its sample period is not the device's",
    Nak.SET_COUNTS: "its encoder counts per rev are not the device's",
    Nak.SET_VMAX: "its Vmax is not the device's",
    Nak.SET_TOO_BIG: "it has more states than the device holds",
    Nak.SET_BAD: "the controller set is malformed",
    Nak.OL_ORDER: "open-loop data out of order or beyond the buffer's free space",
    Nak.OL_EMPTY: "the open-loop buffer is empty",
    Nak.ARMED: "the rig is already armed",
}


def fault_names(faults: int) -> str:
    """The latched fault bits by name, comma-separated (``'none'`` for 0): ``'WATCHDOG, LIMIT'``."""
    return ", ".join(f.name or "" for f in Fault if int(faults) & f) or "none"


class LinkError(RipDashError):
    """The link failed: a missing port, a silent device, a version mismatch, a refusal (one line)."""


class LinkRefused(LinkError):
    """The device answered a command with ``NAK``; ``reason`` is the :class:`Nak` code."""

    def __init__(self, message: str, reason: int) -> None:
        super().__init__(message)
        self.reason = int(reason)


def serial_url(port: str) -> str:
    """The pyserial URL of ``port``: ``tcp://H:P`` becomes ``socket://H:P``, anything else as is."""
    if not isinstance(port, str) or not port.strip():
        raise LinkError("give the rig's port: a device (/dev/ttyACM0, COM3), a pty path or tcp://HOST:PORT")
    port = port.strip()
    return "socket://" + port[len("tcp://") :] if port.startswith("tcp://") else port


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """The device's ``INFO``: what it is and the constants a controller must match.

    Attributes
    ----------
    fw_major, fw_minor : int
        Firmware version.
    flags : int
        Bit 0: a controller is loaded.
    ts_us : int
        Sample period [µs].
    counts_theta, counts_alpha : int
        Encoder counts per revolution of the arm and the pendulum.
    vmax : float
        The device's voltage clamp [V].
    theta_limit : float
        The device's arm-angle limit [rad].
    watchdog_ms : int
        Silence from the host after which the armed device faults [ms].
    max_nc : int
        Most compensator states a controller may have.
    ol_capacity : int
        The open-loop buffer's length [samples].
    """

    fw_major: int
    fw_minor: int
    flags: int
    ts_us: int
    counts_theta: int
    counts_alpha: int
    vmax: float
    theta_limit: float
    watchdog_ms: int
    max_nc: int
    ol_capacity: int

    @property
    def ts(self) -> float:
        """Sample period [s]."""
        return self.ts_us * 1e-6

    @property
    def controller_loaded(self) -> bool:
        """Whether the device holds a controller."""
        return bool(self.flags & 1)

    def to_dict(self) -> dict[str, Any]:
        """The fields, plus ``ts`` [s] and ``controller_loaded``, for JSON."""
        out = asdict(self)
        out.update(ts=self.ts, controller_loaded=self.controller_loaded, protocol_version=VERSION)
        return out


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One ``TELEMETRY`` frame, with the counts turned into angles.

    Attributes
    ----------
    t : float
        The device's clock at the sample [s] (unwrapped across the 2^32 µs wrap).
    theta, alpha : float
        Arm and pendulum angle [rad] (``counts * 2 pi / counts_per_rev``; alpha 0 upright, not
        wrapped: hanging is ``+-pi``).
    volts : float
        Voltage applied from this sample on [V].
    mode : LinkMode
        The device's mode.
    faults : Fault
        Latched fault bits.
    overruns : int
        Missed sample deadlines, counted by the device.
    ol_left : int
        Open-loop samples still buffered.
    ack_seq : int
        ``seq`` of the last valid frame the device received from the host.
    theta_counts, alpha_counts : int
        The raw encoder counts.
    seq : int
        The frame's own ``seq``.
    received : float
        The host's ``time.perf_counter()`` when the frame was decoded [s].
    """

    t: float
    theta: float
    alpha: float
    volts: float
    mode: LinkMode
    faults: Fault
    overruns: int
    ol_left: int
    ack_seq: int
    theta_counts: int
    alpha_counts: int
    seq: int
    received: float


@dataclass(frozen=True, slots=True)
class LinkStats:
    """The link's counters.

    Attributes
    ----------
    frames_per_s : float
        Telemetry frames received over the last second [1/s].
    frames, telemetry : int
        Valid frames, and telemetry frames, received since the link opened.
    crc_errors, bad_frames, version_errors : int
        Frames dropped by the host's decoder (wrong CRC; bad COBS or length; another version).
    lost : int
        Gaps in the device's ``seq``: frames it sent that never arrived.
    overruns : int
        The device's count of missed sample deadlines (latest telemetry).
    rtt_p50, rtt_p99 : float
        Round trip [s], command sent to the first telemetry that acknowledges it (``ack_seq``),
        over the last 20,000 commands and heartbeats (nan before the first).
    rtt_count : int
        Round trips measured.
    reconnects : int
        Times the port was lost and reopened.
    callback_errors : int
        Exceptions raised by subscribed callbacks (swallowed, so the reader goes on).
    """

    frames_per_s: float
    frames: int
    telemetry: int
    crc_errors: int
    bad_frames: int
    version_errors: int
    lost: int
    overruns: int
    rtt_p50: float
    rtt_p99: float
    rtt_count: int
    reconnects: int
    callback_errors: int
