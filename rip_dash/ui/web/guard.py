"""The server decides what a client may change: a GUI update is a value, for an enabled input.

viser 1.1.1 applies any ``GuiUpdateMessage`` a client sends: any property of any input
(``{"disabled": false}`` enables a widget the server disabled), and a value for a disabled input.
viser's own page only ever sends ``{"value": ...}`` and cannot change a disabled widget, so a
message that does anything else was written by hand. :func:`install` puts a check in front of
viser's handler that drops such a message with one INFO line:

* an update whose properties are anything but exactly ``value``;
* a value for an input that is disabled now: a lab's locked inputs
  (:func:`rip_dash.ui.lab.inputs.lock_inputs`) hold against any client, not only in the page.

Everything else goes to viser's handler unchanged.
"""

from __future__ import annotations

import logging
from typing import Any

import viser
from viser import _gui_api as gui_api

__all__ = ["VISER_HANDLER", "guarded_gui_update", "install"]

log = logging.getLogger("rip_dash.ui")

VISER_HANDLER = gui_api.GuiApi._handle_gui_updates


def _refused(api: Any, message: Any) -> str | None:
    """Why ``message`` is dropped, or None."""
    updates = getattr(message, "updates", None)
    if not isinstance(updates, dict) or set(updates) != {"value"}:
        keys = sorted(map(str, updates))[:5] if isinstance(updates, dict) else type(updates).__name__
        return f"it sets {keys}, and a page sends only a value"
    handle = api._gui_input_handle_from_uuid.get(message.uuid, None)
    if handle is not None and bool(getattr(handle._impl.props, "disabled", False)):
        return f"the input {handle.label!r} is disabled"
    return None


async def guarded_gui_update(self: Any, client_id: Any, message: Any) -> None:
    """viser's ``_handle_gui_updates``, behind the check of the module docstring."""
    why = _refused(self, message)
    if why is not None:
        log.info("dropped a GUI update from client %s: %s", client_id, why)
        return
    await VISER_HANDLER(self, client_id, message)


def install() -> bool:
    """Check every GUI update of servers made from now on; True if installed (viser 1.1.1)."""
    if viser.__version__ != "1.1.1":
        log.info("viser %s: GUI updates are not checked", viser.__version__)
        return False
    gui_api.GuiApi._handle_gui_updates = guarded_gui_update  # type: ignore[method-assign]
    return True
