"""The emulator's per-sample log: a CSV that ``rip-dash identify`` reads (:class:`SampleLog`).

One row per plant sample (:data:`LOG_COLUMNS`):

==============  =====  ================================================================
``t``           s      the sample's time on the device's clock, ``k * ts``
``theta``       rad    the arm angle as the encoder read it (counts x 2 pi / counts)
``alpha``       rad    the pendulum angle as the encoder read it, 0 upright
``u``           V      the voltage applied from this sample to the next (after the delay)
``theta_dot``   rad/s  the arm's true rate
``alpha_dot``   rad/s  the pendulum's true rate
``theta_true``  rad    the arm's true angle
``alpha_true``  rad    the pendulum's true angle (continuous, not wrapped)
``v_cmd``       V      the voltage the device commanded at this sample
``mode``        -      the device's mode after the sample (docs/protocol.md ``mode``)
``faults``      -      the device's latched fault bits after the sample
``missed``      -      deadlines missed so far (a sample that ran more than a period late)
``host``        -      1 while a host is connected
==============  =====  ================================================================

Samples the loop skipped after a missed deadline are logged too, with the voltage the device
held and ``v_cmd`` as that held voltage: the plant went on while the device did not run.
Rows are written as they come and flushed every :data:`FLUSH_EVERY` rows and on :meth:`close`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

from rip_dash.emulator.errors import EmulatorError

__all__ = ["FLUSH_EVERY", "LOG_COLUMNS", "SampleLog"]

LOG_COLUMNS = (
    "t", "theta", "alpha", "u", "theta_dot", "alpha_dot", "theta_true", "alpha_true", "v_cmd",
    "mode", "faults", "missed", "host",
)  # fmt: skip
#: Rows between flushes (0.1 s at 1 kHz).
FLUSH_EVERY = 100


class SampleLog:
    """A CSV log of the samples, opened on ``path`` (:class:`EmulatorError` if it cannot be)."""

    def __init__(self, path: str | Path) -> None:
        try:
            self._f: TextIO | None = open(path, "w", encoding="utf-8", newline="")
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
            why = getattr(exc, "strerror", None) or exc
            raise EmulatorError(f"cannot write the log {str(path)!r}: {why}") from None
        self._f.write(",".join(LOG_COLUMNS) + "\n")
        self.rows = 0

    def row(
        self,
        t: float,
        measured: tuple[float, float],
        u: float,
        state: tuple[float, float, float, float],
        v_cmd: float,
        status: tuple[int, int, int, int],
    ) -> None:
        """One sample: ``t`` [s], the measured angles [rad], ``u`` applied [V], the true state,
        the commanded voltage [V] and ``(mode, faults, missed, host)``."""
        f = self._f
        if f is None:
            return
        th, al, thd, ald = state
        mode, faults, missed, host = status
        f.write(
            f"{t!r},{measured[0]!r},{measured[1]!r},{u!r},{thd!r},{ald!r},{th!r},{al!r},{v_cmd!r},"
            f"{mode},{faults},{missed},{host}\n"
        )
        self.rows += 1
        if self.rows % FLUSH_EVERY == 0:
            f.flush()

    def close(self) -> None:
        """Flush and close (again: nothing)."""
        if self._f is not None:
            self._f.close()
            self._f = None
