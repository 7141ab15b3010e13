"""Clicks on the dashboard's plotly figures, through a visible text box the user can also type in.

viser 1.1.1 draws a plotly figure with ``Plotly.react`` and registers no event handler on
it (``client/src/components/PlotlyComponent.tsx``); a GUI handle has no click callback,
and the page's message handler runs only what the server sends
(``MessageHandler.tsx``: ``RunJavascriptMessage``, reachable only through private API).
So a click reaches the server the way typed text does:

1. Each clickable view has a real text box (``gui.add_text``), e.g. "ROA start" holding
   ``'10°, -100°/s'``. The user may type into it; the server parses it
   (:func:`parse_pair`, :func:`parse_sample`), acts, and rewrites it in a normal form
   (with units), or shows a one-line message for bad text.
2. The figure's ``layout.meta`` names that box and what a click writes
   (:func:`click_meta`): ``{'rip_dash_click': {'label': 'ROA start', 'kind': 'xy'}}``.
3. A small script (:data:`CLICK_SCRIPT`) attaches a ``plotly_click`` listener to every
   plot div of the page (``.js-plotly-plot``, looked for every 250 ms, so plots made
   later or re-mounted are covered), and on a click writes the point into the named box
   with the native ``value`` setter and an ``input`` event: React's ``onChange`` runs
   and viser sends the text like typed text. ``'xy'`` writes ``"x, y"`` (the
   heat-map cell's coordinates, JavaScript's shortest round-trip numbers); ``'sample'``
   writes ``"<trace meta> #<customdata[0]>"`` (``'fsf #12'``).
4. The script gets into the page through public API only: :func:`bridge_html` is
   ``gui.add_html`` content holding ``<img src="" onerror="...">``. React sets the HTML
   with ``innerHTML``, which runs no ``<script>`` element but does run an inline event
   handler; an ``<img>`` with an empty ``src`` fires ``error`` at once without any
   request. A flag on ``window`` makes it install once per page.

Because the server rewrites the box to its normal form (which differs from what the
script writes), clicking the same cell twice still sends a change.
"""

from __future__ import annotations

import html
import math
import re
from typing import Any

from rip_dash.errors import RipDashError

__all__ = [
    "CLICK_SCRIPT",
    "ClickTextError",
    "bridge_html",
    "click_meta",
    "parse_pair",
    "parse_sample",
]


class ClickTextError(RipDashError):
    """Text in a click box that is not what the box takes."""


CLICK_SCRIPT = r"""
(function () {
  if (window.__ripDashPlotClicks) { return; }
  window.__ripDashPlotClicks = true;
  function findBox(label) {
    var labels = document.querySelectorAll('label');
    for (var i = 0; i < labels.length; i++) {
      if (labels[i].textContent !== label) { continue; }
      var el = labels[i];
      while (el && !(el.querySelector && el.querySelector('input'))) { el = el.parentElement; }
      if (el) { return el.querySelector('input'); }
    }
    return null;
  }
  function write(input, text) {
    var setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
    setter.call(input, text);
    input.dispatchEvent(new Event('input', { bubbles: true }));
  }
  function pointText(kind, p) {
    if (kind === 'xy') { return String(p.x) + ', ' + String(p.y); }
    if (kind === 'sample') {
      var who = p.data ? p.data.meta : undefined;
      var s = Array.isArray(p.customdata) ? p.customdata[0] : p.customdata;
      if (who === undefined || who === null || s === undefined || s === null) { return null; }
      return String(who) + ' #' + String(s);
    }
    return null;
  }
  function attach(gd) {
    if (gd.__ripDashClick || typeof gd.on !== 'function') { return; }
    gd.__ripDashClick = true;
    gd.on('plotly_click', function (ev) {
      var meta = gd.layout && gd.layout.meta ? gd.layout.meta.rip_dash_click : null;
      if (!meta || !ev || !ev.points || !ev.points.length) { return; }
      var text = pointText(meta.kind, ev.points[0]);
      var box = findBox(meta.label);
      if (text !== null && box) { write(box, text); }
    });
  }
  window.setInterval(function () {
    document.querySelectorAll('.js-plotly-plot').forEach(attach);
  }, 250);
})();
"""


def bridge_html() -> str:
    """``gui.add_html`` content that installs :data:`CLICK_SCRIPT` once in the page (hidden)."""
    script = " ".join(line.strip() for line in CLICK_SCRIPT.strip().splitlines())
    return f'<img src="" alt="" style="display:none" onerror="{html.escape(script, quote=True)}">'


def click_meta(label: str, kind: str) -> dict[str, Any]:
    """The ``layout.meta`` that makes a figure's clicks write into the box labelled ``label``.

    ``kind``: ``'xy'`` (the point's coordinates) or ``'sample'`` (trace ``meta`` and
    ``customdata[0]``).
    """
    if kind not in ("xy", "sample"):
        raise ValueError(f"unknown click kind {kind!r}")
    return {"rip_dash_click": {"label": label, "kind": kind}}


_NAME = re.compile(r"^\s*[A-Za-z_][\w()]*\s*=\s*")  # an optional 'q11 =' before a number


def _number(part: str, units: tuple[str, ...], what: str) -> float:
    text = _NAME.sub("", part).strip()
    for unit in sorted(units, key=len, reverse=True):
        if text.endswith(unit):
            text = text[: -len(unit)].strip()
            break
    try:
        x = float(text)
    except ValueError:
        raise ClickTextError(f"{what}: {part.strip()[:30]!r} is not a number") from None
    if not math.isfinite(x):
        raise ClickTextError(f"{what}: {part.strip()[:30]!r} is not a finite number")
    return x


def parse_pair(
    text: str, what: str, units: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())
) -> tuple[float, float]:
    """Two numbers ``'a, b'`` (each optionally after ``name =`` and before one of its ``units``).

    Raises
    ------
    ClickTextError
        Not two comma-separated finite numbers; the message starts with ``what``.
    """
    parts = str(text).split(",")
    if len(parts) != 2:
        raise ClickTextError(f"{what}: expected two numbers 'a, b', got {str(text)[:40]!r}")
    return _number(parts[0], units[0], what), _number(parts[1], units[1], what)


_SAMPLE = re.compile(r"^\s*([A-Za-z]+)\s*#?\s*(\d+)\s*$")


def parse_sample(text: str, controllers: tuple[str, ...], samples: int) -> tuple[str, int]:
    """``'fsf #12'`` (or ``'FSF 12'``) as ``('fsf', 12)``, checked against a sweep's controllers and size.

    Raises
    ------
    ClickTextError
        Not a controller name and a sample number of the sweep.
    """
    m = _SAMPLE.match(str(text))
    if m is None:
        raise ClickTextError(
            f"sample: expected a controller and a sample number, e.g. 'lqr #3', got {text!r:.40}"
        )
    name, sample = m.group(1).lower(), int(m.group(2))
    if name not in controllers:
        raise ClickTextError(f"sample: {name!r} was not in this Monte Carlo; it ran {', '.join(controllers)}")
    if sample >= samples:
        raise ClickTextError(f"sample: #{sample} is beyond the last sample, #{samples - 1}")
    return name, sample
