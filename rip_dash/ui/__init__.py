"""The browser dashboard (the only part of rip_dash that imports viser).

``serve(host, port, preset, shared)`` runs it; :class:`DashApp` starts it
without blocking. See :mod:`rip_dash.ui.app`.

Modules, one job each:

* :mod:`~rip_dash.ui.app`: the viser server, one session per tab or one shared;
* :mod:`~rip_dash.ui.session`: one session, the composition of the parts below;
* :mod:`~rip_dash.ui.panel`: the input widgets, ``values()`` / ``apply()``;
* :mod:`~rip_dash.ui.numtext`: the Q and R weights typed as text (no viser);
* :mod:`~rip_dash.ui.weight_box`: a weight's text box and log₁₀ slider, kept in sync;
* :mod:`~rip_dash.ui.worker`: the latest-wins recompute thread (no viser);
* :mod:`~rip_dash.ui.history`: good, shown and previous runs (no viser);
* :mod:`~rip_dash.ui.results_view`: status, gains, plots, analysis, Table 1;
* :mod:`~rip_dash.ui.playback`: the rig's playback state machine (pure, no viser);
* :mod:`~rip_dash.ui.player`: the Playback folder and the thread applying it to the rig;
* :mod:`~rip_dash.ui.actions`: what the buttons and choices do (plant, scenario, tap, reset);
* :mod:`~rip_dash.ui.dispatch`: the actions' stable ids and their dispatch table (no viser);
* :mod:`~rip_dash.ui.files`: the Export tab: downloads, the HTML report on a thread, uploads;
* :mod:`~rip_dash.ui.controls`: the controls; :mod:`~rip_dash.ui.values`: their values to specs (no viser);
* :mod:`~rip_dash.ui.state`: the engine calls and the shared run cache (no viser);
* :mod:`~rip_dash.ui.texts`: the markdown of gains, poles, Table 1 and status (no viser);
* :mod:`~rip_dash.ui.layout`: panel widths for small windows, tab icons;
* :mod:`~rip_dash.ui.netlog`: one-line network logs;
* :mod:`~rip_dash.ui.browser`: Debian's headless Chromium for the browser tests and scripts;
* :mod:`~rip_dash.ui.plots`, :mod:`~rip_dash.ui.scene`, :mod:`~rip_dash.ui.gltf`:
  chart data, the 3D rig and its animated GLB clips;
* the Rig tab: :mod:`~rip_dash.ui.rig_view` (a recording against the model),
  :mod:`~rip_dash.ui.fit_panel` (one fit run), :mod:`~rip_dash.ui.fit_job` (its thread),
  :mod:`~rip_dash.ui.rig_plots`, :mod:`~rip_dash.ui.rig_texts`;
* the analysis tabs: :mod:`~rip_dash.ui.analysis_views`, :mod:`~rip_dash.ui.robustness_view`,
  :mod:`~rip_dash.ui.roa_view`, :mod:`~rip_dash.ui.qmap_view`, :mod:`~rip_dash.ui.sweep_job`
  (one cancellable sweep thread per session), :mod:`~rip_dash.ui.sweep_widgets`,
  :mod:`~rip_dash.ui.plot_clicks` (plotly clicks into visible text boxes).
"""

from rip_dash.ui.app import DashApp, serve

__all__ = ["DashApp", "serve"]
