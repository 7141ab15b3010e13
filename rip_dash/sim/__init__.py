"""The simulation: a scenario, the compiled closed loop that runs it, and its result.

:mod:`~rip_dash.sim.simulate` is the public entry (:class:`~rip_dash.sim.simulate.SimSpec`,
:func:`~rip_dash.sim.simulate.simulate`, :class:`~rip_dash.sim.simulate.SimResult`); the
scenario and its checks are in :mod:`~rip_dash.sim.spec`, the record the kernel reads is filled
in :mod:`~rip_dash.sim.kernel_constants`;
:mod:`~rip_dash.sim.kernel` is the numba kernel it fills and calls, its record's contract in
:mod:`~rip_dash.sim.kernel_record` and its ahead-of-time export in
:mod:`~rip_dash.sim.kernel_aot`. :mod:`~rip_dash.sim.angles` wraps
angles, once, for the kernel and everything that reads its output. Imports the plant and the
designs; never the UI.
"""
