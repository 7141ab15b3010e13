"""An open-loop experiment on the rig: voltages streamed into the device's buffer and played.

:func:`play_open_loop` is what :meth:`rip_dash.link.client.RigLink.play_open_loop` runs. The
device plays one voltage per sample from a buffer of ``ol_capacity`` (INFO); the host fills it,
arms open loop, then sends the rest as the device consumes it (its telemetry's ``ol_left``), a
frame of :data:`OL_CHUNK` voltages as soon as one fits, until the device is back to ``OFF``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rip_dash.link.protocol import LinkMode, Msg, Nak, pack_body
from rip_dash.link.readings import LinkError, LinkRefused, Telemetry, fault_names

if TYPE_CHECKING:
    from rip_dash.link.client import RigLink

__all__ = ["OL_CHUNK", "OL_RESEND_S", "play_open_loop"]

#: Voltages per OL_DATA (the protocol allows 1 to 48), and how soon one without an answer is sent
#: again [s]: the device plays a sample per period from a buffer of a few hundred, so a lost frame
#: must cost milliseconds, not tens (measured at 0.2 % flipped bytes: 48 voltages repeated after
#: 50 ms ran the 256-sample buffer dry in most 1.5 s experiments).
OL_CHUNK = 24
OL_RESEND_S = 0.01


def play_open_loop(link: RigLink, volts: Sequence[float]) -> None:
    """Play ``volts`` [V], one per sample, open loop, and return when the device is done.

    The device must be disarmed (``OFF``; a latched fault is refused by the device) and at
    rest. The sequence goes in ``OL_DATA`` frames of :data:`OL_CHUNK` (24) voltages: the
    buffer is filled, the device armed open loop, then the rest is streamed as the device
    consumes it, a frame as soon as one fits, so ``ol_left`` stays within a frame of the buffer's
    capacity. A frame without an answer is sent again after :data:`OL_RESEND_S` (on a
    noisy line). Returns once the device is back to ``OFF``.

    Raises
    ------
    LinkError
        Non-finite or empty voltages; the rig armed, not at rest, faulted; the buffer ran dry
        (the host fell behind); a fault during the experiment; no answer.
    """
    v = np.asarray(volts, dtype=float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise LinkError("the open-loop voltages must be a non-empty sequence of finite numbers [V]")
    info = link.info
    assert info is not None
    now = link.latest if link.latest is not None else link.wait_telemetry()
    if now.mode not in (LinkMode.OFF, LinkMode.FAULT):
        mode = getattr(now.mode, "name", now.mode)
        raise LinkError(f"the rig is armed ({mode}): disarm it before an open-loop experiment")
    link.stop()  # the buffer empty, the next index 0
    cap, n = info.ol_capacity, v.size
    sent, left, seen = 0, 0, False
    count: int | None = None  # the telemetry seen last, once armed
    deadline = time.monotonic() + n * info.ts + 10.0 * link.timeout
    while time.monotonic() < deadline:
        while sent < n and cap - left >= min(OL_CHUNK, n - sent):
            k = min(OL_CHUNK, n - sent, cap - left)
            tail = v[sent : sent + k].astype("<f4").tobytes()
            body = pack_body(Msg.OL_DATA, tail, index=sent)
            # a repeat answered OL_ORDER: the first copy arrived (the index moved on); the
            # space cannot be short, k fits what the last telemetry after the last ACK left
            try:
                w = link.request(
                    Msg.OL_DATA, body, "open-loop data", resend=True, done_if=Nak.OL_ORDER,
                    every=OL_RESEND_S,
                )  # fmt: skip
            except LinkRefused as exc:
                if count is not None and exc.reason == Nak.OL_ORDER:  # armed: the buffer ran dry
                    _check_end(link.wait_telemetry(), sent, n)
                raise
            sent += k
            tel, count_now = link.next_telemetry(w.telemetry_count)
            left = tel.ol_left
            if count is not None:
                count = count_now
        if count is None:
            count = link.arm_open_loop()
        tel, count = link.next_telemetry(count)
        left = tel.ol_left
        if tel.mode is LinkMode.OPEN_LOOP:
            seen = True
        elif seen or tel.faults:
            _check_end(tel, sent, n)
            return
    raise LinkError(f"the open-loop experiment on {link.port} did not end in time")


def _check_end(tel: Telemetry, sent: int, n: int) -> None:
    if tel.faults:
        raise LinkError(f"the open-loop experiment stopped on a fault: {fault_names(tel.faults)}")
    if sent < n:
        raise LinkError(
            f"the open-loop buffer ran dry after {sent} of {n} samples: the host fell behind the rig "
            "(or the rig's own loop stalled and caught up)"
        )
