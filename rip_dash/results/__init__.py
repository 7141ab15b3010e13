"""Results: a run's Table 1 metrics, one evaluation of a design, and designs kept to compare.

:mod:`~rip_dash.results.metrics` computes the paper's Table 1 figures from a run,
:mod:`~rip_dash.results.evaluation` is the engine's one path from inputs to results (design every
controller, run each, measure each, with a shared run cache), and :mod:`~rip_dash.results.stored`
keeps named designs and compares them side by side (the paper's four Q matrices among them).
Imports the plant, the designs and the simulation; never the UI.
"""
