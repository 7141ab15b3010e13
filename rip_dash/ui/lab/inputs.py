"""What a lab step does to the dashboard's inputs: its ``set`` applied, its ``lock`` disabled,
and the results tab its ``show`` names opened in the page.

:func:`step_state` turns a step's ``set`` into engine inputs with
:func:`rip_dash.lab.grade.step_inputs` (the grader's own call); the session shows them the
way it shows a loaded JSON export. :func:`lock_inputs` disables the widgets of ``lock``'s
names (a ``set`` name can be a tuple such as ``q``: every one of its widgets).
:func:`open_tab_html` is ``gui.add_html`` content that clicks a tab in the page:
viser 1.1.1 keeps which tab is active in the browser only (``TabGroup.tsx``,
``useStableTabSelection``; no message selects one), so the page clicks it itself, the
way :mod:`rip_dash.ui.analysis.plot_clicks` installs its script (an ``<img>`` whose
``onerror`` runs once per new content; its ``src`` is the empty ``data:,`` image, which
fails to decode without any request: an empty ``src`` fired no error in Chromium 156).
The dock's tabs select on a pointer press (``DockManager.tsx``), not on ``click()``, so
the script sends the press's pointer and mouse events.
"""

from __future__ import annotations

import html
import json
from collections.abc import Iterable, Sequence
from typing import Any

from rip_dash.errors import RipDashError
from rip_dash.lab.grade import step_inputs
from rip_dash.lab.model import Lab
from rip_dash.lab.results import ALIASES
from rip_dash.ui.panel.controls import PLANT_CONTROLS, TUPLE_FIELDS
from rip_dash.ui.panel.values import specs_from_values
from rip_dash.ui.web.tabs import TabSpec

__all__ = [
    "input_names",
    "is_locked",
    "lock_inputs",
    "open_tab_html",
    "shown_already",
    "step_state",
    "tab_path",
]

_X0 = ("theta0", "alpha0", "thetadot0", "alphadot0")
#: set names -> the panel's widget names, where they differ.
_WIDGETS: dict[str, tuple[str, ...]] = {
    **TUPLE_FIELDS,
    "x0": _X0,
    "alpha0_deg": ("alpha0",),
    "swingup": ("scenario",),
    "params": (*PLANT_CONTROLS, "uniform_rod", "preset"),
}
_CHOICES = ("scenario", "preset", "model", "estimator", "quantize", "discrete", "uniform_rod")


def step_state(lab: Lab, k: int) -> tuple[str, Any, Any, Any]:
    """``(preset, params, design, sim)`` of step ``k`` (0-based): the grader's own
    :func:`rip_dash.lab.grade.step_inputs`, so ``params = "identified"`` is the plant the
    lab's identify step fitted.

    Raises
    ------
    LabInputError
        A ``set`` the engine refuses.
    """
    return step_inputs(lab, k)


def shown_already(panel: Any, plant: Any, preset: str, params: Any, design: Any, sim: Any) -> bool:
    """Whether ``panel`` (:class:`~rip_dash.ui.panel.panel.ControlPanel`) on the session's
    ``plant`` already makes these engine inputs, under the same preset name (applying them
    would only resend every widget's value: a tab's connect in a lab's first step)."""
    if panel.preset_name != preset:
        return False
    if sim.estimator is None:  # the panel names the estimator None resolves to: the same run
        sim = sim.replace(estimator=sim.estimator_name)
    try:
        return specs_from_values(panel.values(), plant) == (params, design, sim)
    except RipDashError:  # a value the engine refuses: apply the step's
        return False


def input_names(names: Iterable[str]) -> tuple[str, ...]:
    """The panel's widget names for ``set`` / ``lock`` names (``q`` -> ``q11 .. q44``)."""
    out: list[str] = []
    for name in names:
        name = ALIASES.get(name, name)
        for widget in _WIDGETS.get(name, (name,)):
            if widget not in out:
                out.append(widget)
    return tuple(out)


def _handle(panel: Any, name: str) -> Any:
    if name in panel.weights:
        return panel.weights[name]
    if name in panel.inputs:
        return panel.inputs[name]
    if name in _CHOICES:
        return getattr(panel, name)
    return None  # a set name without a widget (dt, seed, controller, ...)


def lock_inputs(panel: Any, names: Iterable[str], locked: bool) -> tuple[str, ...]:
    """Disable (``locked``) or enable the widgets of ``names`` in ``panel``
    (:class:`~rip_dash.ui.panel.panel.ControlPanel`); the names that had a widget.

    ``lp`` and ``Jp`` stay disabled when enabled again while "uniform rod" is ticked.
    """
    done: list[str] = []
    rod = bool(panel.uniform_rod.value)
    for name in input_names(names):
        handle = _handle(panel, name)
        if handle is None:
            continue
        handle.disabled = locked or (name in ("lp", "Jp") and rod)
        done.append(name)
    return tuple(done)


def is_locked(panel: Any, name: str) -> bool:
    """Whether widget ``name`` is disabled now."""
    handle = _handle(panel, name)
    return bool(handle is not None and handle.disabled)


def tab_path(key: str, layout: Sequence[TabSpec]) -> tuple[str, ...]:
    """The labels to click to show the results view ``key``: ``("Poles", "Table 1")``."""
    for spec in layout:
        if not spec.inner and spec.label == key:
            return (spec.label,)
        for inner_key, shown in spec.inner:
            if inner_key == key:
                return (spec.label, shown)
    return ()


_SCRIPT = r"""
(function () {
  var nonce = NONCE, path = PATH, i = 0, tries = 0;
  if (window.__ripDashLabTab === nonce) { return; }
  window.__ripDashLabTab = nonce;
  function press(t) {
    var r = t.getBoundingClientRect();
    var o = { bubbles: true, cancelable: true, composed: true, button: 0, buttons: 1, pointerId: 1,
              pointerType: 'mouse', isPrimary: true,
              clientX: r.x + r.width / 2, clientY: r.y + r.height / 2 };
    var u = Object.assign({}, o, { buttons: 0 });
    t.dispatchEvent(new PointerEvent('pointerdown', o));
    t.dispatchEvent(new MouseEvent('mousedown', o));
    t.dispatchEvent(new PointerEvent('pointerup', u));
    window.dispatchEvent(new PointerEvent('pointerup', u));
    t.dispatchEvent(new MouseEvent('mouseup', u));
    t.dispatchEvent(new MouseEvent('click', u));
  }
  function next() {
    if (i >= path.length || window.__ripDashLabTab !== nonce) { return; }
    var tabs = document.querySelectorAll('[role=tab]');
    for (var j = 0; j < tabs.length; j++) {
      if (tabs[j].textContent.trim() === path[i]) {
        if (tabs[j].getAttribute('aria-selected') !== 'true') { press(tabs[j]); }
        i++; tries = 0; window.setTimeout(next, 80); return;
      }
    }
    if (++tries < 100) { window.setTimeout(next, 100); }
  }
  next();
})();
"""


def open_tab_html(path: Sequence[str], nonce: str) -> str:
    """``gui.add_html`` content that clicks the tabs ``path`` (top row, then inner) once per
    ``nonce`` in the page (a tab switched back to re-mounts it: the nonce keeps it from
    clicking again)."""
    script = _SCRIPT.replace("NONCE", json.dumps(nonce)).replace("PATH", json.dumps(list(path)))
    script = " ".join(line.strip() for line in script.strip().splitlines())
    return f'<img src="data:," alt="" style="display:none" onerror="{html.escape(script, quote=True)}">'
