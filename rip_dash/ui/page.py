"""The dashboard's page layout: which panel holds what, and the results panel's tabs.

:func:`build_page` lays one session's page out on its GUI: the control panel docked
left (title, status line, the Playback folder and the Design ... Export tabs) and the
results panel docked right, whose tabs :data:`RESULTS_LAYOUT` groups so that the top row
fits on one line in the narrowest panel the layout rule gives (300 px on a 1024-px
projector, :mod:`rip_dash.ui.web.layout`):

    Responses | Poles (Poles & analysis, Table 1) | Rig (Recording, Live rig)
    | Analysis (Robustness, Attraction, Q landscape)

The views keep their keys ("Region of attraction" is shown as "Attraction" in the
Analysis tab's inner row); a new view is one more entry here. The parts' behaviour is
theirs; the session (:mod:`rip_dash.ui.session`) composes them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import viser

from rip_dash.plant.params import PlantParams
from rip_dash.ui.analysis.analysis_views import TABS as ANALYSIS_TABS
from rip_dash.ui.panel.dispatch import ActionId
from rip_dash.ui.panel.files import ExportPanel
from rip_dash.ui.panel.panel import ControlPanel
from rip_dash.ui.playback.player import PlaybackPanel
from rip_dash.ui.results.results_view import ResultsView
from rip_dash.ui.rig.rig_view import RigView
from rip_dash.ui.web.layout import DESKTOP_LEFT, tab_icon
from rip_dash.ui.web.tabs import TabSpec

__all__ = ["RESULTS_LAYOUT", "SHORT_LABELS", "TITLE", "Page", "build_page"]

TITLE = "### Rotary inverted pendulum\nTune FSF, LQR and PID live; every change re-simulates."

#: Shorter labels of views whose own names are too long for an inner row of a 300 px panel.
SHORT_LABELS: dict[str, str] = {"Region of attraction": "Attraction"}

#: The results panel's tabs: the top row, and the inner tabs of the grouping ones.
RESULTS_LAYOUT: tuple[TabSpec, ...] = (
    TabSpec("Responses"),
    TabSpec("Poles", (("Poles & analysis", "Poles & analysis"), ("Table 1", "Table 1"))),
    TabSpec("Rig", (("Rig", "Recording"), ("Live rig", "Live rig"))),  # Live rig: rip_dash.ui.live
    TabSpec("Analysis", tuple((key, SHORT_LABELS.get(key, key)) for key in ANALYSIS_TABS)),
)


@dataclass(frozen=True)
class Page:
    """The widgets of one page, by part.

    Attributes
    ----------
    status : viser.GuiMarkdownHandle
        The status line (under the title, above the Playback folder).
    playback : PlaybackPanel
        The Playback folder.
    tabs : viser.GuiTabGroupHandle
        The control panel's tabs (Design ... Export).
    panel : ControlPanel
        The input widgets.
    export : ExportPanel
        The Export tab.
    view : ResultsView
        The results panel (its tabs laid out from :data:`RESULTS_LAYOUT`).
    rig_view : RigView
        The Rig tab.
    lab_tab : viser.GuiTabHandle
        The Lab tab (:class:`~rip_dash.ui.lab.lab_panel.LabPanel` builds in it).
    """

    status: Any
    playback: PlaybackPanel
    tabs: Any
    panel: ControlPanel
    export: ExportPanel
    view: ResultsView
    rig_view: RigView
    lab_tab: Any = None


def build_page(
    gui: viser.GuiApi,
    *,
    defaults: Mapping[str, Any],
    preset: str,
    params: PlantParams,
    dispatch: Callable[..., Any],
    on_change: Callable[[str, bool], None],
    plant: Callable[[], tuple[PlantParams, str]],
    rig: Callable[[], tuple[str, int]],
    use: Callable[[str, PlantParams], None],
    flush: Callable[[], None],
    lab: bool = False,
) -> Page:
    """Lay the page out on ``gui`` and build the parts that live in it.

    Parameters
    ----------
    gui : viser.GuiApi
        ``client.gui`` or ``server.gui``.
    defaults : mapping
        Initial control values (displayed units), ``duration`` [s] among them.
    preset : str
        The initial preset's name.
    params : PlantParams
        The initial preset's plant.
    dispatch : callable
        ``dispatch(action_id, event=None)``: the session's actions (buttons, uploads, the
        "Reset to the preset's defaults" button).
    on_change : callable
        ``on_change(name, by_user)`` for a changed control.
    plant, rig, use : callable
        The Rig tab's view of the session (:class:`~rip_dash.ui.rig.rig_view.RigView`).
    flush : callable
        Sends buffered messages now.
    lab : bool
        A lab starts in this page (``serve --lab``): the Playback folder starts closed, so the
        Lab tab's step is in view on a projector's 1024 x 768 (it started 480 px down).

    Returns
    -------
    Page
    """
    duration = float(defaults["duration"])
    gui.main_panel.dock_left()
    gui.main_panel.set_width(DESKTOP_LEFT)
    gui.add_markdown(TITLE)
    status = gui.add_markdown("computing…")
    with gui.add_folder("Playback", expand_by_default=not lab):
        playback = PlaybackPanel(gui, duration, dispatch)
    tabs = gui.add_tab_group()
    panel = ControlPanel(
        gui, tabs, defaults, preset=preset, params=params, on_change=on_change,
        on_reset=lambda: dispatch(ActionId.RESET),
    )  # fmt: skip
    with tabs.add_tab("Export", tab_icon(viser.Icon.DOWNLOAD)):
        export = ExportPanel(gui, dispatch)
    lab_tab = tabs.add_tab("Lab", tab_icon(viser.Icon.SCHOOL))  # its panel: rip_dash.ui.lab
    view = ResultsView(gui, status, duration, layout=RESULTS_LAYOUT)
    with view.add_tab("Rig"):  # a recording of the rig and its fit
        rig_view = RigView(gui, view.cache, plant=plant, rig=rig, use=use, flush=flush)
    view.add_view("Rig", rig_view)
    return Page(status, playback, tabs, panel, export, view, rig_view, lab_tab)
