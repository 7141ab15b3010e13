"""Loading a controller onto the rig: the set in parts, checked, committed (docs/protocol.md).

:func:`send_controller` is what :meth:`rip_dash.link.client.RigLink.send_controller` runs. The
controller set (:func:`rip_dash.link.controller_set.encode_set`) goes as ``CTRL_BEGIN`` (its
size and CRC), ``CTRL_PART`` s of :data:`PART_BYTES` and ``CTRL_COMMIT``; the device checks the
set against its own INFO and applies it at a sample boundary, then acknowledges. A refusal is
one line that names the field that does not match, with both values.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.link.controller_set import encode_set
from rip_dash.link.protocol import Msg, Nak, ProtocolError, crc16, pack_body
from rip_dash.link.readings import NAK_WORDS, DeviceInfo, LinkError, LinkRefused

if TYPE_CHECKING:
    from rip_dash.link.client import RigLink

__all__ = ["BEGIN_TRIES", "PART_BYTES", "send_controller", "set_refusal"]

#: Bytes of the controller set per CTRL_PART (the protocol allows 1 to 200). Smaller than the
#: most, so a part gets through a noisy line: with 1 % of bytes flipped a 200-byte part and its
#: ACK arrive intact 1 time in 9, a 64-byte one 2 times in 5 (measured: 200 failed within 2 s).
PART_BYTES = 64
#: Times a CTRL_BEGIN refused with ``SET_BAD`` is sent again, a device sample apart: the device
#: refuses a new set while the last one waits for its sample boundary, and a commit whose ACK was
#: lost is taken as applied when its repeat is refused (``done_if``), up to a sample early.
BEGIN_TRIES = 5


def send_controller(link: RigLink, spec: Any, *, check: bool = True) -> None:
    """Load the controller of a :class:`~rip_dash.firmware.spec.FirmwareSpec` through ``link``.

    The set goes in parts; the commit is acknowledged once the device applied it at a sample
    boundary (while armed, bumpless when the number of states is unchanged). ``check`` first
    compares the set's sample period, counts, Vmax and size with ``link.info`` (the device
    checks them again, whatever the host says; ``False`` leaves it to the device alone).

    On a noisy line every part and the commit are sent again after
    :data:`~rip_dash.link.transport.RESEND_S` without an answer (parts are idempotent). A
    repeated commit that the device answers with ``SET_BAD`` means the first one arrived and its
    ACK was lost (the device takes one commit per set): with ``check`` the set matches the
    device, so that is taken as applied.

    Raises
    ------
    LinkError
        The device (or ``check``) refused it: the field that does not match its INFO, named
        with both values; too many states; a malformed set; or no answer.
    """
    try:
        data = encode_set(spec)
    except ProtocolError as exc:
        raise LinkError(f"cannot send the controller: {exc}") from None
    if check:
        _check_set(link.info, spec)
    total, crc = len(data), crc16(data)
    try:
        _begin(link, pack_body(Msg.CTRL_BEGIN, total=total, crc=crc))
        for offset in range(0, total, PART_BYTES):
            body = pack_body(Msg.CTRL_PART, data[offset : offset + PART_BYTES], offset=offset)
            link.request(Msg.CTRL_PART, body, "the controller", resend=True)
        link.request(Msg.CTRL_COMMIT, b"", "the controller", resend=check, done_if=Nak.SET_BAD)
    except LinkRefused as exc:
        raise LinkError(set_refusal(link.info, exc.reason, spec)) from None


def _begin(link: RigLink, body: bytes) -> None:
    """CTRL_BEGIN, sent again while the device still holds the last set (:data:`BEGIN_TRIES`)."""
    period = max(1e-3, link.info.ts_us * 1e-6) if link.info is not None else 1e-3
    for attempt in range(BEGIN_TRIES):
        try:
            link.request(Msg.CTRL_BEGIN, body, "the controller", resend=True)
            return
        except LinkRefused as exc:
            if exc.reason != Nak.SET_BAD or attempt == BEGIN_TRIES - 1:
                raise
        time.sleep(period)


def _check_set(info: DeviceInfo | None, spec: Any) -> None:
    if info is None:
        return
    reason = None
    if round(spec.ts * 1e6) != info.ts_us:
        reason = Nak.SET_TS
    elif (spec.counts_theta, spec.counts_alpha) != (info.counts_theta, info.counts_alpha):
        reason = Nak.SET_COUNTS
    elif np.float32(spec.vmax) != np.float32(info.vmax):
        reason = Nak.SET_VMAX
    elif spec.nc > info.max_nc:
        reason = Nak.SET_TOO_BIG
    if reason is not None:
        raise LinkError(set_refusal(info, reason, spec))


def set_refusal(info: DeviceInfo | None, reason: int, spec: Any) -> str:
    """A refused controller in words: the field that does not match ``info``, with both values."""
    head = f"the rig refused the controller {getattr(spec, 'name', '')!r}"
    if info is not None and reason == Nak.SET_TS:
        return f"{head}: its sample period is {spec.ts * 1e6:g} µs, the device's {info.ts_us} µs"
    if info is not None and reason == Nak.SET_COUNTS:
        return (
            f"{head}: its encoder counts per rev are {spec.counts_theta} (arm) and {spec.counts_alpha} "
            f"(pendulum), the device's {info.counts_theta} and {info.counts_alpha}"
        )
    if info is not None and reason == Nak.SET_VMAX:
        return f"{head}: its Vmax is {spec.vmax:g} V, the device's {info.vmax:g} V"
    if info is not None and reason == Nak.SET_TOO_BIG:
        return f"{head}: it has {spec.nc} states, the device holds at most {info.max_nc}"
    return f"{head}: {NAK_WORDS.get(reason, f'reason {reason}')}"
