"""The Live rig tab's *Identification experiment* folder: its inputs, and the recording it makes.

:class:`ExperimentFolder` holds the experiment's widgets (which sequence, its amplitude [V] and
duration [s], whether to fit), starts an :class:`~rip_dash.ui.live.experiment.ExperimentJob` on
a rig the tab holds, and hands the job's recording to the Rig tab (:func:`recording_csv`), which
fits it if asked. The tab (:class:`~rip_dash.ui.live.live_view.LiveView`) decides who may record
and says a refusal; this folder checks the experiment itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from rip_dash.recording import Recording
from rip_dash.ui.live.experiment import EXPERIMENTS, ExperimentJob, experiment_volts
from rip_dash.ui.live.hub import LiveError, SharedRig
from rip_dash.ui.rig.rig_texts import escape

__all__ = ["ExperimentFolder", "recording_csv"]


def recording_csv(rec: Recording) -> bytes:
    """A recording as the CSV ``rip-dash identify`` and the Rig tab read (``t, theta, alpha, u``)."""
    rows = np.column_stack((rec.t, rec.theta, rec.alpha, rec.u))
    lines = ["t,theta,alpha,u"] + [",".join(repr(float(v)) for v in row) for row in rows]
    return ("\n".join(lines) + "\n").encode("ascii")


class ExperimentFolder:
    """The experiment's widgets and its job (build it where the folder goes).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build.
    put : callable
        ``put(handle, attr, value)``: the page's writer.
    flush : callable
        Send buffered messages now.
    record : callable
        ``record(name, csv_bytes) -> bool``: show a recording in the Rig tab.
    fit : callable
        Start the Rig tab's fit of the recording it shows.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        *,
        put: Callable[[Any, str, Any], None],
        flush: Callable[[], None],
        record: Callable[[str, bytes], bool],
        fit: Callable[[], Any],
    ) -> None:
        self._put, self._flush, self._record, self._fit = put, flush, record, fit
        self.job: ExperimentJob | None = None  #: the last experiment started
        with gui.add_folder("Identification experiment"):
            self.kind = gui.add_dropdown("Experiment", EXPERIMENTS, initial_value="steps")
            self.amplitude = gui.add_number("Amplitude [V]", 2.0, min=0.1, max=24.0, step=0.1)
            self.duration = gui.add_number("Duration [s]", 8.0, min=1.0, max=120.0, step=1.0)
            self.fit_after = gui.add_checkbox("Fit when recorded", True, hint="start the Rig tab's fit")
            self.button = gui.add_button("Record into the Rig tab", disabled=True)
            self.status = gui.add_markdown("")  #: the experiment's progress, or why it failed

    def start(self, rig: SharedRig) -> ExperimentJob:
        """Start the chosen experiment on ``rig`` (held by the tab); LiveError if it cannot run."""
        if self.job is not None and self.job.running:
            raise LiveError("an experiment is running")
        kind = str(self.kind.value)
        ts = int(rig.info.ts_us) * 1e-6
        volts = experiment_volts(kind, float(self.amplitude.value), float(self.duration.value), ts)
        if float(np.max(np.abs(volts), initial=0.0)) > float(rig.info.vmax):
            raise LiveError(f"the amplitude exceeds the rig's Vmax {float(rig.info.vmax):g} V")
        name = f"live-{kind}.csv"
        self.job = ExperimentJob(rig, volts, name, done=self._recorded, failed=self._failed).start()
        self._put(self.status, "content", f"recording **{name}** ({volts.size * ts:g} s)…")
        return self.job

    def cancel(self) -> None:
        """Cancel the experiment if one runs (the tab stops or leaves the rig)."""
        job = self.job
        if job is not None and job.running:
            job.cancel()

    def _recorded(self, rec: Recording) -> None:
        """The experiment's recording: into the Rig tab, and fitted if asked (the job's thread)."""
        if not self._record(rec.name, recording_csv(rec)):
            self._failed("the Rig tab refused the recording (see its message)")
            return
        text = f"✔ recorded **{escape(rec.name)}** ({rec.n} samples): see the Rig tab"
        if self.fit_after.value:
            self._fit()
            text += ", fitting"
        self._put(self.status, "content", text)
        self._flush()

    def _failed(self, text: str) -> None:
        self._put(self.status, "content", f"✖ {escape(text)}")
        self._flush()
