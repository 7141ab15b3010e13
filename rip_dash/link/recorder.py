"""Telemetry collected from a rig link into arrays, a recording or a CSV: :class:`Recorder`."""

from __future__ import annotations

from typing import Any

import numpy as np

from rip_dash.link.readings import LinkError, Telemetry

__all__ = ["Recorder"]


class Recorder:
    """Telemetry collected from a :class:`RigLink`, from its creation until :meth:`stop`.

    Use it as a context manager, or call :meth:`stop`; then read :meth:`arrays`,
    :meth:`recording` or :meth:`write_csv`. ``start``/``stop`` arguments select samples by
    index (Python slice semantics).
    """

    #: The CSV columns of :meth:`write_csv`: a recording ``rip-dash identify`` reads, plus the rest.
    CSV_COLUMNS = ("t", "theta", "alpha", "u", "mode", "faults", "theta_counts", "alpha_counts")

    def __init__(self, link: Any) -> None:
        """Collect ``link``'s telemetry (a :class:`~rip_dash.link.client.RigLink`: its
        ``subscribe`` and ``unsubscribe``) from now on."""
        self._link = link
        self._samples: list[Telemetry] = []
        self._callback = self._samples.append
        self._on = True
        link.subscribe(self._callback)

    def stop(self) -> None:
        """Stop collecting (idempotent)."""
        if self._on:
            self._link.unsubscribe(self._callback)
            self._on = False

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def samples(self) -> list[Telemetry]:
        """The telemetry collected so far (a copy)."""
        return list(self._samples)

    def arrays(self, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        """The samples as arrays: ``t`` [s, device clock], ``theta``, ``alpha`` [rad], ``volts`` [V],
        ``mode``, ``faults``, ``overruns``, ``ol_left``, ``theta_counts``, ``alpha_counts``, ``seq``,
        ``received`` [s, host clock]."""
        rows = self._samples[start:stop]
        names = ("t", "theta", "alpha", "volts", "received")
        out = {k: np.array([getattr(r, k) for r in rows], dtype=float) for k in names}
        for k in ("mode", "faults", "overruns", "ol_left", "theta_counts", "alpha_counts", "seq"):
            out[k] = np.array([int(getattr(r, k)) for r in rows], dtype=np.int64)
        return out

    def recording(self, name: str = "rig", start: int = 0, stop: int | None = None) -> Any:
        """A :class:`rip_dash.recording.Recording` of the samples (``t`` from 0).

        Raises RecordingError for fewer than its minimum of rows or a clock that is not increasing.
        """
        from rip_dash.recording import Recording

        a = self.arrays(start, stop)
        t0 = a["t"][0] if a["t"].size else 0.0
        return Recording(t=a["t"] - t0, theta=a["theta"], alpha=a["alpha"], u=a["volts"], name=name)

    def write_csv(self, path: Any, start: int = 0, stop: int | None = None) -> int:
        """Write the samples as CSV (:data:`CSV_COLUMNS`; ``t`` from 0); the number of rows.

        ``u[k]`` is the voltage applied from sample ``k`` on, as :mod:`rip_dash.recording` reads it.
        Raises LinkError if the file cannot be written.
        """
        a = self.arrays(start, stop)
        t0 = a["t"][0] if a["t"].size else 0.0
        lines = [",".join(self.CSV_COLUMNS)]
        for k in range(a["t"].size):
            lines.append(
                f"{a['t'][k] - t0:.6f},{a['theta'][k]:.9g},{a['alpha'][k]:.9g},{a['volts'][k]:.7g},"
                f"{a['mode'][k]},{a['faults'][k]},{a['theta_counts'][k]},{a['alpha_counts'][k]}"
            )
        try:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write("\n".join(lines) + "\n")
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot write {str(path)!r}: {getattr(exc, 'strerror', None) or exc}") from None
        return a["t"].size
