"""The Design tab's Estimator folder: what gives the FSF/LQR its state, and the inputs it reads.

:class:`EstimatorFolder` builds the folder's widgets: the ``estimator`` dropdown
(:data:`~rip_dash.ui.panel.controls.ESTIMATOR_CHOICES`: true, derivative, observer, kalman), the
folder's controls (``f_c``, the observer's speed, the Kalman filter's ``Q_w``), of which only those
the chosen estimator reads are shown (:data:`~rip_dash.ui.panel.controls.ESTIMATOR_INPUTS`), and
the Kalman filter's measurement noise, derived from the encoders and the noise σ, as a read-only
line (:func:`~rip_dash.ui.panel.values.measurement_noise_markdown`), shown with the Kalman filter.

The dropdown and the controls are made by the panel's own builders
(:class:`~rip_dash.ui.panel.panel.ControlPanel`), so their values, checks and change callbacks are
the panel's like those of every other input.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from typing import Any

import viser

from rip_dash.ui.panel.controls import CONTROL_BY_NAME, ESTIMATOR_CHOICES, ESTIMATOR_INPUTS, Control
from rip_dash.ui.panel.values import measurement_noise_markdown

__all__ = ["ESTIMATOR_HINT", "FOLDER", "EstimatorFolder"]

#: The folder's name, and that of its controls (:attr:`Control.folder`).
FOLDER = "Estimator"
#: The dropdown's tooltip.
ESTIMATOR_HINT = (
    "What gives the FSF/LQR its state: true (the exact state, a simulation's idealisation), "
    "derivative (the angles' filtered derivatives), observer (Luenberger) or kalman (steady-state "
    "Kalman filter), each from the measured angles at T_fb."
)


class EstimatorFolder:
    """The Estimator folder's widgets (build it inside the folder).

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build (the dropdown, the controls, then the noise line).
    defaults : mapping
        Initial values: ``estimator`` (``"true"`` if absent), each control's (its ``lo`` if
        absent), and ``counts`` and ``noise_std`` for the noise line.
    add_choice : callable
        ``add_choice(name, options, initial, hint) -> dropdown handle``: the owner's dropdown,
        which refuses values not among ``options``.
    add_control : callable
        ``add_control(ctl, value) -> widget``: the owner's widget of a control (its ``visible``
        is set here): a :class:`~rip_dash.ui.panel.weight_box.WeightBox` or a viser handle.
    lock : threading.RLock, optional
        Guards the widgets' visibility and the noise line; pass the owner's lock. A new lock by
        default.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        defaults: Mapping[str, Any],
        *,
        add_choice: Callable[[str, tuple[str, ...], str, str | None], Any],
        add_control: Callable[[Control, float], Any],
        lock: threading.RLock | None = None,
    ) -> None:
        self._lock = lock if lock is not None else threading.RLock()
        initial = str(defaults.get("estimator", "true"))
        #: The ``estimator`` dropdown.
        self.choice = add_choice("estimator", ESTIMATOR_CHOICES, initial, ESTIMATOR_HINT)
        #: Control name -> its widget, in the folder's order.
        self.controls: dict[str, Any] = {
            ctl.name: add_control(ctl, float(defaults.get(ctl.name, ctl.lo)))
            for ctl in CONTROL_BY_NAME.values()
            if ctl.folder == FOLDER
        }
        #: The Kalman filter's measurement noise (read-only; shown with the Kalman filter).
        self.noise_md = gui.add_markdown(measurement_noise_markdown(defaults))
        self.show(initial)

    def show(self, estimator: str) -> None:
        """Show the inputs ``estimator`` reads, and the noise line if it is the Kalman filter;
        hide the others."""
        with self._lock:
            for control, readers in ESTIMATOR_INPUTS.items():
                widget = self.controls.get(control)
                if widget is not None:
                    widget.visible = estimator in readers
            self.noise_md.visible = estimator == "kalman"

    def show_noise(self, values: Mapping[str, Any]) -> None:
        """The noise line for ``values``' ``counts`` and ``noise_std`` [°] (the defaults for a
        missing one, a dash and the reason for an unusable one)."""
        with self._lock:
            self.noise_md.content = measurement_noise_markdown(values)
