"""rip_dash: model, design, simulate and tune a rotary inverted pendulum.

Reproduces Kumar & Rao, "Modeling and Controller Designing of Rotary Inverted
Pendulum (RIP) - Comparison by Using Various Design Methods", and serves a
browser dashboard (``rip-dash serve``) to tune its controllers live.

Modules, in import order: :mod:`params`, :mod:`model`, :mod:`design`,
:mod:`simulate`, :mod:`metrics`, :mod:`export`, :mod:`cli`, and the UI in
:mod:`rip_dash.ui` (the only one that imports viser).
"""

__version__ = "0.1.0"
