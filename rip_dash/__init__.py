"""rip_dash: model, design, simulate and tune a rotary inverted pendulum.

Reproduces Kumar & Rao, "Modeling and Controller Designing of Rotary Inverted
Pendulum (RIP) - Comparison by Using Various Design Methods", and serves a
browser dashboard (``rip-dash serve``) to tune its controllers live.

Modules, in import order: :mod:`params`, :mod:`linearization`, :mod:`model`, :mod:`design`,
:mod:`simulate`, :mod:`metrics`, :mod:`export`, :mod:`cli`, and the UI in
:mod:`rip_dash.ui` (the only one that imports viser).
"""

import os

# Every matrix here is 4x4 to 8x8: BLAS threads only add synchronisation, and on a
# busy 2-core machine they made design_all 4x slower (median 20.7 ms against 4.8 ms).
# Takes effect when rip_dash is imported before numpy; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
