"""The emulator's error (a leaf module: :mod:`rip_dash.emulator.spawn` needs it without numba)."""

from __future__ import annotations

from rip_dash.errors import RipDashError

__all__ = ["EmulatorError"]


class EmulatorError(RipDashError):
    """An emulator input is invalid, or the emulator did not start (one-line message)."""
