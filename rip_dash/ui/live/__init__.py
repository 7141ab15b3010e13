"""The dashboard's *Live rig* tab: a rig (or ``rip-dash emulate``) over the serial link, live.

:mod:`~rip_dash.ui.live.live_view` (the tab), :mod:`~rip_dash.ui.live.hub` (which tab holds
which rig), :mod:`~rip_dash.ui.live.feed` (the telemetry store), :mod:`~rip_dash.ui.live.twin`
(the dashboard's design at the rig's figures; a gain change simulated),
:mod:`~rip_dash.ui.live.experiment` (an identification experiment into the Rig tab) and
:mod:`~rip_dash.ui.live.experiment_folder` (its widgets), :mod:`~rip_dash.ui.live.refresh`
(the refresh thread),
:mod:`~rip_dash.ui.live.live_plots` and :mod:`~rip_dash.ui.live.texts` (display).
"""
