"""rip_dash: model, design, simulate and tune a rotary inverted pendulum.

Reproduces Kumar & Rao, "Modeling and Controller Designing of Rotary Inverted
Pendulum (RIP) - Comparison by Using Various Design Methods", and serves a
browser dashboard (``rip-dash serve``) to tune its controllers live.

Packages, in import order: :mod:`~rip_dash.plant` (parameters, model, linearisation),
:mod:`~rip_dash.design`, :mod:`~rip_dash.sim` (the scenario and the compiled closed loop),
:mod:`~rip_dash.results` (metrics, evaluation, stored designs), then :mod:`~rip_dash.export`,
:mod:`~rip_dash.figures`, :mod:`~rip_dash.report`, the rig's :mod:`~rip_dash.link` and
:mod:`~rip_dash.firmware`, the lessons in :mod:`~rip_dash.lab`, :mod:`~rip_dash.cli`, and the
UI in :mod:`rip_dash.ui` (the only one that imports viser). :mod:`rip_dash.controllers` (the
registry) and :mod:`rip_dash.errors` sit at the bottom, beside the plant.
"""

import os

# Every matrix here is 4x4 to 8x8: BLAS threads only add synchronisation, and on a
# busy 2-core machine they made design_all 4x slower (median 20.7 ms against 4.8 ms).
# Takes effect when rip_dash is imported before numpy; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
