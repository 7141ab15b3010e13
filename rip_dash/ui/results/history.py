"""Which runs the page shows: the last good one of each controller, and the previous setting's.

No viser and no clock of its own: :meth:`RunHistory.record` is given the time,
so its rules are tested with plain numbers.
"""

from __future__ import annotations

from rip_dash.sim.simulate import SimResult

__all__ = ["GESTURE_GAP", "RunHistory"]

GESTURE_GAP = 0.6
"""A pause between two results at least this long [s] starts a new gesture: the runs shown
before it become the "previous setting" (the dashed, faded traces). Results closer together
belong to one drag of a slider, whose start stays the previous setting."""


class RunHistory:
    """Good, shown and previous runs, keyed by controller (``"fsf"``, ``"lqr"``, ``"pid"``).

    Attributes
    ----------
    good : dict
        The last run of each controller whose status was ``"ok"``.
    shown : dict
        The runs on screen: the newest run, or the last good one when the newest
        failed (diverged, non-finite).
    previous : dict
        The runs that were shown before the current gesture began.
    """

    def __init__(self) -> None:
        self.good: dict[str, SimResult] = {}
        self.shown: dict[str, SimResult] = {}
        self.previous: dict[str, SimResult] = {}
        self._last = -float("inf")

    def record(self, runs: dict[str, SimResult], now: float) -> list[str]:
        """Take new runs computed at ``now`` [s, monotonic].

        Returns
        -------
        list of str
            Controllers whose new run failed and whose last good run is shown instead.
        """
        shown: dict[str, SimResult] = {}
        kept: list[str] = []
        for key, run in runs.items():
            if run.status == "ok":
                self.good[key] = run
                shown[key] = run
            elif key in self.good:
                shown[key] = self.good[key]
                kept.append(key)
            else:
                shown[key] = run
        if now - self._last > GESTURE_GAP and self.shown:
            self.previous = dict(self.shown)
        self._last = now
        self.shown = shown
        return kept
