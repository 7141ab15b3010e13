"""The Live rig tab's words: the device, its mode and faults, the link's statistics (markdown).

Display work only. The statistics object is :attr:`RigLink.stats <rip_dash.link.client.RigLink.stats>`;
:func:`stat` reads one figure by name from it (an attribute, or a key of a mapping), so a figure the
link does not report shows as "–" rather than failing the page.
"""

from __future__ import annotations

import math
from typing import Any

from rip_dash.link.protocol import Fault, LinkMode
from rip_dash.ui.rig.rig_texts import escape

__all__ = ["MODE_TEXT", "fault_text", "info_markdown", "mode_text", "stat", "stats_markdown"]

#: What each device mode is called on the page.
MODE_TEXT: dict[int, str] = {
    LinkMode.OFF: "off (disarmed)",
    LinkMode.SWING: "swinging up",
    LinkMode.BALANCE: "balancing",
    LinkMode.FAULT: "FAULT",
    LinkMode.OPEN_LOOP: "open-loop experiment",
}

_FAULT_TEXT: dict[Fault, str] = {
    Fault.THETA_LIMIT: "the arm passed the rig's angle limit",
    Fault.WATCHDOG: "the host fell silent (watchdog)",
    Fault.NONFINITE: "the controller produced NaN or infinity",
    Fault.OVERRUN: "the loop missed a sample deadline while armed",
}


def mode_text(mode: int) -> str:
    """The device mode in words."""
    return MODE_TEXT.get(int(mode), f"mode {int(mode)}")


def fault_text(faults: int) -> str:
    """The latched fault bits in words ("" for none)."""
    words = [text for bit, text in _FAULT_TEXT.items() if int(faults) & int(bit)]
    unknown = int(faults) & ~sum(int(b) for b in _FAULT_TEXT)
    if unknown:
        words.append(f"unknown fault bits 0x{unknown:02x}")
    return "; ".join(words)


def info_markdown(port: str, info: Any, role: str) -> str:
    """One line on the device: its port, firmware, period, counts, limits, and this tab's role."""
    ts_ms = int(info.ts_us) * 1e-3
    limit = math.degrees(float(info.theta_limit))
    return (
        f"**{escape(port)}**: firmware {int(info.fw_major)}.{int(info.fw_minor)}, every {ts_ms:g} ms "
        f"({1e3 / ts_ms:.0f} Hz), {int(info.counts_theta)}/{int(info.counts_alpha)} counts/rev, "
        f"Vmax {float(info.vmax):g} V, arm limit {limit:.0f}°, watchdog {int(info.watchdog_ms)} ms. "
        f"{role}"
    )


def stat(stats: Any, name: str) -> float | None:
    """The figure ``name`` of a link's statistics, or None if it has none (or it is not a number)."""
    value = stats.get(name) if isinstance(stats, dict) else getattr(stats, name, None)
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def _fmt(value: float | None, spec: str = ".0f", unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value:{spec}}{unit}"


def stats_markdown(stats: Any, overruns: int | None) -> str:
    """The link's statistics on two short lines (a 300 px panel): frames/s, CRC errors, bad frames,
    lost sequence numbers, the device's loop overruns, and the round trip p50 / p99."""
    rtt50, rtt99 = stat(stats, "rtt_p50"), stat(stats, "rtt_p99")
    ms = None if rtt50 is None else rtt50 * 1e3
    ms99 = None if rtt99 is None else rtt99 * 1e3
    over = stat(stats, "overruns")
    if over is None and overruns is not None:
        over = float(overruns)
    fps, crc = _fmt(stat(stats, "frames_per_s")), _fmt(stat(stats, "crc_errors"))
    return (
        f"Link: **{fps}** frames/s · CRC errors **{crc}**"
        f" · bad frames **{_fmt(stat(stats, 'bad_frames'))}** · lost **{_fmt(stat(stats, 'lost'))}**"
        f" · overruns **{_fmt(over)}** · round trip p50 / p99 **{_fmt(ms, '.2f')} / {_fmt(ms99, '.2f')}** ms"
    )
