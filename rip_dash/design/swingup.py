"""The swing-up's inner PD position loop of the paper (eq. 21-23): :func:`swingup_pd`.

It also carries the energy swing-up's constants of the :class:`DesignSpec` into the
:class:`SwingUpDesign` the simulation uses (:func:`rip_dash.design.default_design` scales
their defaults to a plant).
"""

from __future__ import annotations

import math

import numpy as np

from rip_dash.design.results import SwingUpDesign
from rip_dash.design.spec import DesignError, DesignSpec
from rip_dash.plant.params import PlantParams


def swingup_pd(params: PlantParams, spec: DesignSpec) -> SwingUpDesign:
    """The paper's PD position loop ``V = Kp (theta_i - theta) - KD theta_dot``.

    ``omega_n = pi / (tp sqrt(1 - zeta^2))``, ``Kp = omega_n^2 / a_m`` and
    ``KD = (2 zeta omega_n - b_m) / a_m`` with ``a_m = eta Km Kg / (Rm Jeq)``
    and ``b_m = Beq / Jeq + eta Km^2 Kg^2 / (Rm Jeq)`` (eq. 22; docs/model.md §6).
    """
    wn = math.pi / (spec.tp * math.sqrt(1.0 - spec.zeta**2))
    a_m = params.K1 / params.Jeq
    b_m = params.p / params.Jeq
    if a_m <= 0:
        raise DesignError("the motor has no authority (eta Kt Kg / Rm = 0): swing-up impossible")
    Kp = wn**2 / a_m
    Kd = (2.0 * spec.zeta * wn - b_m) / a_m
    poles = np.sort_complex(np.roots([1.0, Kd * a_m + b_m, Kp * a_m]))
    return SwingUpDesign(
        Kp=Kp,
        Kd=Kd,
        wn=wn,
        a_m=a_m,
        b_m=b_m,
        poles=poles,
        energy_gain=spec.energy_gain,
        energy_target=spec.energy_target,
        accel_max=spec.accel_max,
        centring=spec.centring,
        centring_damping=spec.centring_damping,
        catch_enter=math.radians(spec.catch_enter_deg),
        catch_exit=math.radians(spec.catch_exit_deg),
    )
