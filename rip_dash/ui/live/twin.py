"""The Live rig tab's seam to the engine: the dashboard's design as the rig can run it, and the
simulation of a gain change from the rig's own state.

No physics and no design math here: :func:`rig_inputs` only re-states the dashboard's inputs at
the rig's figures (its sample period, encoder counts and Vmax, from its INFO), and the engine
does the rest: :func:`rip_dash.design.design_all`, :func:`rip_dash.firmware.adapter.firmware_spec`,
:func:`rip_dash.sim.simulate.simulate` and :func:`rip_dash.identify.replay.initial_state` (the state
at the change, from the telemetry that follows it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.plant.params import PlantParams
from rip_dash.recording import Recording
from rip_dash.sim.simulate import SimResult, SimSpec
from rip_dash.ui.live.hub import LiveError

__all__ = ["CHANGE_WINDOW", "RigDesign", "rig_design", "rig_inputs", "simulate_change"]

#: How long after a gain change the simulation runs and the measurement is drawn beside it [s].
CHANGE_WINDOW = 3.0

_TOL = 1e-9


@dataclass(frozen=True)
class RigDesign:
    """The dashboard's design of one controller, at the rig's figures.

    Attributes
    ----------
    controller : str
        The stabiliser's id (``'lqr'``, ...).
    designs : Designs
        Every design on the plant at the rig's sample period and Vmax.
    sim : SimSpec
        The dashboard's scenario at the rig's counts and period (its controller ``controller``).
    spec : FirmwareSpec
        What is sent: :func:`~rip_dash.firmware.adapter.firmware_spec` of the above.
    notes : tuple of str
        What differs from the dashboard's own inputs (one line each).
    """

    controller: str
    designs: Designs
    sim: SimSpec
    spec: Any
    notes: tuple[str, ...]


def rig_inputs(
    params: PlantParams, design: DesignSpec, sim: SimSpec, info: Any, controller: str
) -> tuple[PlantParams, DesignSpec, SimSpec, tuple[str, ...]]:
    """The dashboard's inputs at the rig's sample period, encoder counts and Vmax.

    ``info`` is the device's INFO (``ts_us``, ``counts_theta``, ``counts_alpha``, ``vmax``). The
    FSF/LQR period ``ts_fb`` becomes the rig's (the delay keeps its number of samples), the
    simulation step divides it, the encoders read the rig's counts (quantised), Vmax is the rig's.

    Raises
    ------
    LiveError
        The PID at a period that is not the rig's (its zeros are placed for its own ``T``: set ``T``).
    """
    ts = int(info.ts_us) * 1e-6
    counts = int(info.counts_theta)
    if controller == "pid" and abs(design.ts - ts) > _TOL * max(ts, 1e-6):
        raise LiveError(
            f"the PID runs every T = {design.ts * 1e3:g} ms and the rig every {ts * 1e3:g} ms: "
            f"set the PID's T to {ts * 1e3:g} ms (its zeros are placed for its own T)"
        )
    notes = []
    if abs(design.ts_fb - ts) > _TOL * ts and controller != "pid":
        notes.append(f"T_fb {design.ts_fb * 1e3:g} ms → the rig's {ts * 1e3:g} ms")
    if float(info.vmax) != params.Vmax:
        notes.append(f"Vmax {params.Vmax:g} V → the rig's {float(info.vmax):g} V")
    if sim.counts != counts or not sim.quantize:
        notes.append(f"encoders: the rig's {counts} counts/rev")
    if int(info.counts_alpha) != counts:
        notes.append(f"α's encoder: {int(info.counts_alpha)} counts/rev (simulated at θ's {counts})")
    delay_samples = int(round(sim.delay / design.ts_fb))
    dt = sim.dt
    if dt > ts * (1 + _TOL) or abs(ts / dt - round(ts / dt)) > 1e-6:
        dt = ts
    params = params.replace(Vmax=float(info.vmax))
    design = design.replace(ts_fb=ts) if controller != "pid" else design
    sim = sim.replace(
        controller=controller, counts=counts, quantize=True, dt=dt, delay=delay_samples * design.ts_fb
    )
    return params, design, sim, tuple(notes)


def rig_design(
    params: PlantParams, design: DesignSpec, sim: SimSpec, info: Any, controller: str
) -> RigDesign:
    """The dashboard's ``controller`` designed at the rig's figures, and its firmware set.

    Raises
    ------
    LiveError
        As :func:`rig_inputs`.
    RipDashError
        What the design or the firmware export refuse (a ValueError subclass among them).
    """
    from rip_dash.firmware.adapter import firmware_spec

    params, design, sim, notes = rig_inputs(params, design, sim, info, controller)
    designs = design_all(params, design)
    limit = math.degrees(float(info.theta_limit)) if float(info.theta_limit) > 0 else 90.0
    spec = firmware_spec(designs, sim, controller, theta_limit_deg=min(limit, 3600.0))
    if spec.counts_alpha != int(info.counts_alpha):  # as ``rig run``: the set carries the rig's own
        spec = dataclasses.replace(spec, counts_alpha=int(info.counts_alpha))
    return RigDesign(controller, designs, sim, spec, notes)


def simulate_change(sent: RigDesign, after: Recording, window: float = CHANGE_WINDOW) -> SimResult:
    """The simulation of a gain change: the new design from the rig's state at the change.

    ``after`` is the telemetry from the change on (at least 20 ms of it): the state at its first
    sample is estimated from it (:func:`rip_dash.identify.replay.initial_state`), and the nonlinear
    model runs the sent design from there for ``window`` seconds, in the dashboard's scenario (its
    model, noise, delay) at the rig's figures. Balancing, the run starts inside the catch window,
    so it balances from its first sample; the compensator starts from its initial state (the rig
    keeps its own: the two may differ in the first samples).
    """
    from rip_dash.identify.replay import initial_state
    from rip_dash.sim.simulate import simulate

    x0 = initial_state(after, 0)
    spec = sent.sim.replace(x0=tuple(float(v) for v in x0), duration=float(window))
    return simulate(sent.designs, spec)
