"""The compiled loop's contract, without numba: the record of its constants and how it is packed,
its modes, statuses and limits, and the models' ids.

:mod:`rip_dash.sim.kernel` runs the loop; :mod:`rip_dash.sim.simulate` fills the record and checks a
scenario against these constants. They live apart from the loop so that checking a scenario
(``rip-dash export``, ``design``) does not import numba (0.2-0.35 s of a command's start).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable
from enum import IntEnum
from typing import ClassVar

import numpy as np

from rip_dash.controllers import NO_CONTROLLER, STABILISERS
from rip_dash.design import MAX_DELAY_SAMPLES
from rip_dash.plant.kinds import MODELS, Model  # re-exported: the kernel's record names the model by id

__all__ = [
    "CONTROLLERS",
    "DIVERGENCE_RATE",
    "KERNEL_RECORD",
    "MAX_CATCHES",
    "MAX_COMP_STATES",
    "MODELS",
    "MODE_BALANCE",
    "MODE_NAMES",
    "MODE_OFF",
    "MODE_SWING",
    "RESYNC_EVERY",
    "VELOCITY_FILTER_WC",
    "Comp",
    "Mode",
    "Model",
    "RecordPacker",
    "Status",
    "packer",
]


class Mode(IntEnum):
    """What the controller is doing at a sample; the values of :attr:`SimResult.mode`.

    The dashboard colours the rig by these values (``rip_dash.ui.playback.scene.MODE_COLORS``).
    """

    OFF = 0
    SWING = 1
    BALANCE = 2


class Comp(IntEnum):
    """When the kernel runs the record's compensator (``comp``).

    ``NONE``: never (no controller, or state feedback on the exact state, ``'true'``);
    ``BALANCE``: in balance mode only, its state zeroed at each catch (the PID, as a discrete
    transfer function switched on from rest); ``ALWAYS``: at every one of its samples in every
    mode, on its own clock, the catch too (the firmware's form: ``comp_catch``; an estimator:
    the swing-up reads its rates and the catch is bumpless; a PID with swing-up: a filtered
    derivative beside the cascade for the swing-up's rates, ``comp_reset`` zeroed at a catch).
    """

    NONE = 0
    BALANCE = 1
    ALWAYS = 2


class Status(IntEnum):
    """How a run ended: the kernel's second return value."""

    OK = 0
    DIVERGED = 1


#: The controller ids a run takes: ``'none'`` and the stabilisers of :data:`rip_dash.controllers.REGISTRY`.
CONTROLLERS: tuple[str, ...] = (NO_CONTROLLER, *STABILISERS)
#: Mode names, lower case, indexed by :class:`Mode`.
MODE_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in Mode)
MODE_OFF, MODE_SWING, MODE_BALANCE = Mode.OFF, Mode.SWING, Mode.BALANCE
VELOCITY_FILTER_WC = 2.0 * math.pi * 10.0  # Quanser's high-pass velocity filter [rad/s]
RESYNC_EVERY = 256  # samples between exact sin/cos of alpha (rotation drift is ~1e-16 a step)
DIVERGENCE_RATE = 200.0  # |theta_dot| or |alpha_dot| beyond this ends a run [rad/s]; 10x what 10 V can reach
MAX_CATCHES = 64  # catch times a run records (more catches are counted, not timed)
MAX_COMP_STATES = 4 + MAX_DELAY_SAMPLES  # compensator states: the estimator's 4 and its delay states


#: The constants of one run, one named field each, as the compiled kernel reads them
#: (``cs.energy_gain``, never ``sw[0]``). :func:`kernel_constants` fills a record by field
#: name, so the order of this list is free: reordering it cannot change a run.
KERNEL_RECORD = np.dtype(
    [
        # the run
        ("n", np.int64),  # samples after the first: the run has n + 1
        ("dt", np.float64),  # sample period [s]
        ("substeps", np.int64),  # RK4 steps per sample
        ("model", np.int64),  # a rip_dash.plant.model.Model
        ("x0", np.float64, (4,)),  # initial state [rad, rad, rad/s, rad/s]
        # the plant (rip_dash.plant.model.PlantCoefficients) and amplifier
        ("a", np.float64),  # [kg m^2]
        ("b", np.float64),  # [kg m^2]
        ("c", np.float64),  # [kg m^2]
        ("d", np.float64),  # [N m]
        ("K1", np.float64),  # [N m/V]
        ("p", np.float64),  # [N m s/rad]
        ("m_r2", np.float64),  # m r^2, the pendulum mass's inertia about the arm axis [kg m^2]
        ("Vmax", np.float64),  # voltage limit [V]
        # the stabiliser
        ("law", np.int64),  # the balance law, a rip_dash.controllers.Law
        ("K", np.float64, (4,)),  # FSF or LQR gain, u = -K x [V/rad, V s/rad]
        ("pid_Ki", np.float64),  # C1(z) = Ki (z - za)(z - zb) / (z (z - 1)) on alpha
        ("pid_za_plus_zb", np.float64),
        ("pid_za_zb", np.float64),
        ("pid_Ko", np.float64),  # C2(z) = Ko (z - zc) / z on theta
        ("pid_zc", np.float64),
        ("pid_every", np.int64),  # samples per PID sample
        # the swing-up and catch (rip_dash.design.SwingUpDesign)
        ("swingup", np.bool_),
        ("energy_gain", np.float64),  # mu [1/(J s^2)]
        ("energy_target", np.float64),  # E_r [J]
        ("accel_max", np.float64),  # [rad/s^2]
        ("centring", np.float64),  # kc [1/s^2]
        ("centring_damping", np.float64),  # kd [1/s]
        ("a_m", np.float64),  # servo model, eq. 22 [rad/(s^2 V)]
        ("b_m", np.float64),  # [1/s]
        ("catch_enter", np.float64),  # [rad]
        ("catch_exit", np.float64),  # [rad]
        # disturbance and sensors
        ("impulse_sample", np.int64),  # sample of the tap, -1: none
        ("impulse", np.float64),  # the tap, a step in alpha_dot [rad/s]
        ("encoder_step", np.float64),  # angle quantum [rad], 0: not quantised
        # model effects (rip_dash.plant.params.PlantParams), last so the fields above keep their offsets
        ("Bp", np.float64),  # pendulum-pivot damping [N m s/rad]
        ("Tc", np.float64),  # arm Coulomb friction with stiction [N m], 0: none (model.stick_slip_step)
        # the loop as a rig runs it
        ("fb_every", np.int64),  # samples per FSF/LQR sample (ts_fb / dt)
        ("K_past", np.float64, (MAX_DELAY_SAMPLES,)),  # gains on the past commanded voltages
        ("n_past", np.int64),  # how many: u = -K x - K_past[:n] [u(k-n), ..., u(k-1)] (per fb sample)
        ("delay_steps", np.int64),  # samples from measuring to applying: V applied at k is made at k - this
        # the controller as one discrete compensator (rip_dash.design.compensator), from
        # y = [theta, wrap(alpha)] to the voltage: x[j+1] = A x + B y + E v, u = C x + D y, v the
        # saturated voltage sent (A, B the firmware's: Ac - E Cc, Bc - E Dc, the design's own output
        # unfolded), at every comp_every samples; its first comp_n entries used (Comp says when it runs)
        ("comp", np.int64),  # a Comp
        ("comp_n", np.int64),  # its states, at most MAX_COMP_STATES
        ("comp_every", np.int64),  # samples per compensator sample
        ("comp_A", np.float64, (MAX_COMP_STATES, MAX_COMP_STATES)),
        ("comp_B", np.float64, (MAX_COMP_STATES, 2)),  # [1/rad]: y in rad
        ("comp_C", np.float64, (MAX_COMP_STATES,)),  # [V]
        ("comp_D", np.float64, (2,)),  # [V/rad]
        ("comp_E", np.float64, (MAX_COMP_STATES,)),  # its own output heard: v the voltage sent [1/V]
        ("comp_shift", np.float64, (MAX_COMP_STATES,)),  # times 2 pi, added per whole turn of alpha's wrap
        ("comp_x0_y", np.float64, (MAX_COMP_STATES, 2)),  # x[0] = comp_x0_y y[0]: at rest
        ("comp_rate_C", np.float64, (2, MAX_COMP_STATES)),  # the estimated rates [rad/s]
        ("comp_rate_D", np.float64, (2, 2)),  # = comp_rate_C x + comp_rate_D y, for the swing-up
        ("rate_filter", np.bool_),  # a quantised PID balance: R, the filtered derivative of measure()
        ("rate_beta", np.float64),  # its pole, exp(-wc dt)
        ("swing_on_filter", np.bool_),  # Comp.ALWAYS: the swing-up reads a filtered derivative at comp_every
        ("swing_beta", np.float64),  # its pole exp(-wc ts), ts = comp_every dt
        ("swing_gain", np.float64),  # (1 - beta) / ts [1/s]
        # the firmware's catch (Comp.ALWAYS: a PID with swing-up, state feedback on an estimator):
        # the catch logic runs at the compensator's samples only, and a catch zeroes the states
        # marked here (the PID's memory; none of an estimator's)
        ("comp_catch", np.bool_),
        ("comp_reset", np.float64, (MAX_COMP_STATES,)),  # 1.0: zeroed at a catch, 0.0: kept
    ],
    align=True,
)


class RecordPacker:
    """Packs keyword arguments, one per field of ``dtype``, into a one-element record.

    ``pack(**fields)`` takes exactly the field names of ``dtype`` as keyword-only
    arguments (a missing or unknown one is a ``TypeError``, a bug) and lays the values
    out at the field offsets with one ``struct`` call. The function is generated from
    the dtype, as :func:`collections.namedtuple` generates its class: 4 us where filling
    a numpy record field by field took 40 us and ``np.array([...], dtype)`` 8 to 16 us
    (this kernel's record, warm; a cold interpreter after a kernel run pays about twice).
    """

    _CODES: ClassVar[dict[str, tuple[str, int]]] = {"i": ("q", 8), "f": ("d", 8), "b": ("?", 1)}

    def __init__(self, dtype: np.dtype) -> None:
        names = dtype.names or ()
        if not all(name.isidentifier() for name in names):
            raise RuntimeError(f"kernel record fields must be identifiers, got {names}")
        fmt, pos, args = "=", 0, []
        for name in names:
            field, offset = dtype.fields[name][:2]
            elem, shape = field.subdtype if field.subdtype else (field, ())
            code, size = self._CODES.get(elem.kind, ("", 0))
            if elem.itemsize != size:
                raise RuntimeError(f"kernel record field {name!r} must be int64, float64 or bool")
            count = math.prod(shape)
            fmt += "x" * (offset - pos) + code * count
            args += [f"{name}[{i}]" for i in range(count)] if shape else [name]
            pos = offset + field.itemsize
        source = (
            f"def pack(*, {', '.join(names)}):\n"
            f"    return frombuffer(bytearray(pack_struct({', '.join(args)})), dtype=dtype)\n"
        )
        namespace = {
            "frombuffer": np.frombuffer,
            "pack_struct": struct.Struct(fmt + "x" * (dtype.itemsize - pos)).pack,
            "dtype": dtype,
        }
        exec(source, namespace)  # the source holds only the dtype's field names (identifiers)
        self.pack: Callable[..., np.ndarray] = namespace["pack"]


@functools.lru_cache(maxsize=8)
def packer(dtype: np.dtype) -> RecordPacker:
    return RecordPacker(dtype)
