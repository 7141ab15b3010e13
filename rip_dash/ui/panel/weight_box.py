"""A weight's text box and its ``log10`` slider, kept in sync both ways.

The Q and R weights (and Jp, Bp and Tc) span decades. :class:`WeightBox` gives
one of them a text box (scientific notation welcome: Mantine's number box would
turn ``1e-3`` into ``13``; the text is read by :mod:`rip_dash.ui.panel.numtext`) above
a ``log10`` slider. Text that is not an acceptable value becomes the box's
:attr:`~WeightBox.problem` and leaves the last good value in place; half-typed
text (``1e``, ``-``) becomes one only if the typing stops there; accepted text
is rewritten into its canonical form once the typing pauses
(:data:`NORMALISE_AFTER`), so the page shows what was understood.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import viser

from rip_dash.ui.panel.controls import Control
from rip_dash.ui.panel.numtext import NumberTextError, format_number, is_settled_text, parse_number

__all__ = ["NORMALISE_AFTER", "WeightBox", "fit_slider", "log_position"]

NORMALISE_AFTER = 0.8
"""Accepted text in a weight box is rewritten into its canonical form (``1e-3`` -> ``0.001``)
once no keystroke has arrived for this long [s]: never while the user is still typing."""


class WeightBox:
    """The text box and ``log10`` slider of one log-scale control.

    Parameters
    ----------
    gui : viser.GuiApi
        Where to build (the text box, then the slider labelled ``"   log₁₀ <name>"``).
    ctl : Control
        The control (``kind == "log"``): its label, hint, limits and slider range
        ``[lo, hi]`` in ``log10`` units.
    value : float
        The initial value (displayed units; 0 and below sit at the slider's far left).
    lock : threading.RLock, optional
        Guards the box's state; pass the owner's lock when the owner reads
        :attr:`value` together with other state. A new lock by default.
    on_change : callable, optional
        ``on_change(by_user)`` after the value or the :attr:`problem` changed:
        ``by_user`` is True for a change typed or dragged in the page. Not called
        for :meth:`set`. Called without ``lock`` held.
    on_reject : callable, optional
        ``on_reject(message)`` with a one-line message when a slider position that
        is not a finite number in the slider's range arrives (a browser cannot send
        one; a hostile client can). The position is put back. Called without
        ``lock`` held.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        ctl: Control,
        value: float,
        *,
        lock: threading.RLock | None = None,
        on_change: Callable[[bool], None] = lambda by_user: None,
        on_reject: Callable[[str], None] = lambda message: None,
    ) -> None:
        self.ctl = ctl
        self._lock = lock if lock is not None else threading.RLock()
        self._on_change = on_change
        self._on_reject = on_reject
        self._good = value  # the last accepted value
        self._problem: str | None = None  # the message for the box's bad text
        self._timer: threading.Timer | None = None
        self._closed = False
        #: The text box (its ``value`` is the text shown, which may be bad text being mended).
        self.text = gui.add_text(ctl.label, format_number(value), hint=ctl.hint)
        position = math.log10(value) if value > 0 else ctl.lo
        #: The ``log10`` slider (its position rounded to its step's decimals: :func:`log_position`).
        self.slider = gui.add_slider(
            f"   log₁₀ {ctl.name}",
            ctl.lo,
            ctl.hi,
            ctl.step,
            round(min(max(position, ctl.lo), ctl.hi), _digits(ctl.step)),
            hint=ctl.hint,
        )
        self.text.on_update(self._on_text)
        self.slider.on_update(self._on_slider)

    # ------------------------------------------------------------------ public
    @property
    def value(self) -> float:
        """The last accepted value (displayed units), whatever text the box holds now."""
        with self._lock:
            return self._good

    @property
    def problem(self) -> str | None:
        """The one-line message for the box's unacceptable text, or None."""
        with self._lock:
            return self._problem

    def set(self, value: float) -> None:
        """Set the value from Python: the box shows its canonical text, the slider its position.

        Any problem is cleared; ``on_change`` is not called (the caller knows).
        """
        with self._lock:
            self._good = value
            self._problem = None
            self.text.value = format_number(value)  # its callback sees no client: ignored
            self.slider.value = log_position(self.slider, value)

    def set_range(self, lo: float, hi: float, step: float | None = None) -> None:
        """A new ``log10`` range ``[lo, hi]`` (and step) for the slider, widened to cover the value.

        A value of 0 or below sits at the far left, wherever that now is.
        """
        with self._lock:
            if step is not None:
                self.slider.step = float(step)
            good = self._good
            position = round(math.log10(good), _digits(float(self.slider.step))) if good > 0 else lo
            fit_slider(self.slider, lo, hi, position)
            self.slider.value = log_position(self.slider, good)

    @property
    def disabled(self) -> bool:
        """Whether the box and its slider are greyed out (not editable in the page)."""
        return bool(self.text.disabled)

    @disabled.setter
    def disabled(self, disabled: bool) -> None:
        self.text.disabled = disabled
        self.slider.disabled = disabled

    @property
    def visible(self) -> bool:
        """Whether the box and its slider are shown."""
        return bool(self.text.visible)

    @visible.setter
    def visible(self, visible: bool) -> None:
        self.text.visible = visible
        self.slider.visible = visible

    def close(self) -> None:
        """Cancel a pending rewrite or report (the tab has gone); later typing starts none."""
        with self._lock:
            self._closed = True
            timer, self._timer = self._timer, None
        if timer is not None:
            timer.cancel()

    # ------------------------------------------------------------------ callbacks
    def _on_text(self, event: Any) -> None:
        if event.client is None:  # our own writes
            return
        with self._lock:
            text = str(self.text.value)
            self._cancel_later()
            try:
                value = parse_number(text, self.ctl)
            except NumberTextError as exc:
                if is_settled_text(text):
                    self._problem = str(exc)
                else:  # half-typed ("1e", "-", ""): say so only if the typing stops there
                    had_problem = self._problem is not None
                    self._problem = None
                    self._later(self._report, text, str(exc))
                    if not had_problem:
                        return  # the last good value stands: nothing changed
            else:
                self._good = value
                self._problem = None
                self.slider.value = log_position(self.slider, value)
                if format_number(value) != text:
                    self._later(self._normalise, text)
        self._on_change(True)

    def _on_slider(self, event: Any) -> None:
        if event.client is None:
            return
        with self._lock:
            slider = self.slider
            position = float(slider.value)
            if not (math.isfinite(position) and slider.min <= position <= slider.max):
                # a browser's slider cannot send this; a hostile client can (10 ** 1e308 overflows)
                slider.value = log_position(slider, self._good)
                message = (
                    f"{self.ctl.label.strip()}: slider position {position:g} is not a finite "
                    f"number in [{slider.min:g}, {slider.max:g}]; kept {format_number(self._good)}"
                )
            else:
                message = None
                value = float(f"{10.0**position:.4g}")
                self._good = value
                self._problem = None
                self.text.value = format_number(value)
        if message is not None:
            self._on_reject(message)
            return
        self._on_change(True)

    def _later(self, fn: Callable[..., None], *args: Any) -> None:
        """Call ``fn(*args)`` once no keystroke arrived for :data:`NORMALISE_AFTER` (under ``_lock``)."""
        if self._closed:
            return
        timer = threading.Timer(NORMALISE_AFTER, fn, args=args)
        timer.daemon = True
        self._timer = timer
        timer.start()

    def _cancel_later(self) -> None:
        timer, self._timer = self._timer, None
        if timer is not None:
            timer.cancel()

    def _forget_timer(self) -> None:
        """Drop the running timer (not a newer one started meanwhile)."""
        if self._timer is threading.current_thread():
            self._timer = None

    def _normalise(self, text: str) -> None:
        """Rewrite accepted ``text`` in canonical form, unless typed on meanwhile or half-typed."""
        with self._lock:
            self._forget_timer()
            box = self.text
            if self._closed or box.value != text or self._problem is not None or not is_settled_text(text):
                return
            box.value = format_number(self._good)

    def _report(self, text: str, message: str) -> None:
        """Half-typed ``text`` stayed: now it is a problem."""
        with self._lock:
            self._forget_timer()
            if self._closed or self.text.value != text:
                return
            self._problem = message
        self._on_change(True)


def log_position(slider: Any, value: float) -> float:
    """Where ``value`` sits on a ``log10`` slider: ``log10(value)`` clamped to the slider's range.

    Parameters
    ----------
    slider : viser.GuiSliderHandle
        The slider (its ``min`` and ``max``).
    value : float
        The value, in displayed units (0 and below: the far left).

    Returns
    -------
    float
        The slider position, in ``log10`` units, rounded to the decimals of the slider's step.
    """
    lo, hi = float(slider.min), float(slider.max)
    position = math.log10(value) if value > 0 else lo
    # to the step's decimals: the box beside the slider shows them all (log10(6) as 0.7781513,
    # cut off); the exact value is the text box's
    return round(min(max(position, lo), hi), _digits(float(slider.step)))


def _digits(x: float) -> int:
    """Decimals that show ``x`` exactly (at most 7, as viser's own rule)."""
    digits = 0
    while digits < 7 and x != round(x, digits):
        digits += 1
    return digits


def fit_slider(handle: Any, lo: float, hi: float, value: float) -> None:
    """Set a slider's range to ``[lo, hi]`` widened to cover ``value``, with the decimals to show it.

    Parameters
    ----------
    handle : viser.GuiSliderHandle
        The slider (its ``step`` is kept; its ``precision`` is raised or lowered to show
        ``value``, the ends and the step exactly, at most 7 decimals).
    lo, hi : float
        The wanted range, in the slider's units.
    value : float
        A position the range must cover (the slider's value is not set here).
    """
    handle.min, handle.max = min(lo, value), max(hi, value)
    precision = max(_digits(x) for x in (value, handle.min, handle.max, float(handle.step)))
    if precision != handle.precision:
        handle.precision = precision
