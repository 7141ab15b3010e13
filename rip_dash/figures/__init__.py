"""Plotly figures of the analyses: below the UI (no viser), shared by the dashboard and the report.

* :mod:`rip_dash.figures.analysis`: robustness, region-of-attraction and Q-landscape figures;
* :mod:`rip_dash.figures.design`: responses, root locus, Bode and pole figures of a design.

Each builder is a pure function from engine results to a ``plotly.graph_objects.Figure``
(hover values and zoom come with plotly). plotly is imported only by these modules, so a
process that never draws an analysis figure never loads it.
"""
