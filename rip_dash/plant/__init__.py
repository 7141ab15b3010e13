"""The plant: the SRV02 arm and pendulum as physics, with no controller in it.

:mod:`~rip_dash.plant.params` holds :class:`~rip_dash.plant.params.PlantParams` (one immutable,
validated parameter object in SI units), :mod:`~rip_dash.plant.model` the nonlinear equations of
motion (the paper's eq. 18–19 with its typos mended, and the full Furuta model), and
:mod:`~rip_dash.plant.linearization` their analytic linearisation at upright. This is the bottom
of the import flow: nothing here imports the design, the simulation or the UI.
"""
