"""Export the chosen gains and design inputs, and load a JSON export back.

Four formats, each self-describing (units and provenance in comments):

``json``
    One object with the preset, the plant parameters, the nonlinear model, the
    design and simulation inputs, and the results (A, B, FSF and LQR gains and
    poles, swing-up PD gains, PID coefficients and closed-loop poles). Poles are
    ``[re, im]`` pairs and non-finite numbers are written as ``null``. It is
    the only format that :func:`load_json` reads back.
``m``
    A MATLAB / Octave script defining ``K_fsf``, ``K_lqr``, ``A``, ``B``,
    ``Kp_swing``, ``Kd_swing``, the PID coefficients ``Ts, Ki, za, zb, Ko, zc``
    and the plant parameters (``Rm, Km, ...``) as variables, plus the design
    inputs in the structs ``design_inputs`` and ``sim_inputs``.
``h``
    A C header of ``static const double`` scalars and arrays (``RIP_K_FSF[4]``,
    ``RIP_K_LQR[4]``, ``RIP_A[4][4]``, ``RIP_B[4]``, ``RIP_PID_TS`` ...) with an
    include guard; it compiles with ``gcc -Wall -Werror``.
``py``
    A Python module of plain floats and lists with the same names as the
    MATLAB script, and the inputs as dicts ``params``, ``design``, ``sim``.
    When python-control (and so numpy) can be imported, the module also builds
    python-control objects from those values: the plant ``sys_ol`` (a
    ``StateSpace``, outputs theta and alpha), its transfer functions
    ``G_theta`` and ``G_alpha``, the closed state-feedback loops ``sys_cl_fsf``
    and ``sys_cl_lqr``, and for the PID at ``Ts`` the ZOH plant ``sys_ol_d``
    with ``Gd_theta``, ``Gd_alpha``, the controllers ``C1`` and ``C2`` (discrete
    ``TransferFunction``) and the closed loop ``sys_cl_pid``. The import is
    guarded: without python-control the module still defines every plain value
    and sets ``HAVE_CONTROL = False``, so the file stays usable in a bare
    Python (a microcontroller build script, say).

Two more formats write a folder, not a text (:func:`write_firmware`, from
:mod:`rip_dash.firmware`): ``c``, the complete controller as C99 (``rip_controller.h`` and
``.c``: counts to radians, the estimator and compensator, swing-up, catch, saturation, the arm
limit and a self-test), and ``arduino``, an Uno sketch around it.

State ``x = [theta, alpha, theta_dot, alpha_dot]`` [rad, rad, rad/s, rad/s],
control law ``u = -K x`` [V] throughout.

Exports that cannot be wired wrong
----------------------------------
Every format states, in its comments and as values, the FSF/LQR sample period
(``ts_fb``), the delay each set of gains assumes (none for the continuous designs,
``delay_samples`` samples for the discrete ones, whose gains then act on the past
commanded voltages as well), the state order, the sign convention and the units, and
carries both the continuous and the discrete gains. A self-test gives a documented
state ``x_test`` (plus past voltages for a delay-augmented gain) and the voltage
``u_test = -K x_test`` of each controller. The C header also gives the encoder's
counts-to-radians factor ``2 pi / counts`` (``counts`` from the simulation inputs,
4096 without them) and the function ``rip_selftest()``, which returns 0 when the law
``RIP_U(K, x, n)`` (the header's ``rip_u``, or the firmware's own, defined by
``#define RIP_U`` before the include) reproduces every ``u_test`` within ``RIP_SELFTEST_TOL``.

Modules: :mod:`~rip_dash.export.payload` (the data and the shared header),
:mod:`~rip_dash.export.matlab`, :mod:`~rip_dash.export.c_header`, :mod:`~rip_dash.export.python_module`
and :mod:`~rip_dash.export.loading`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from rip_dash.design import Designs
from rip_dash.export.c_header import export_h
from rip_dash.export.compensator_text import compensator_payload
from rip_dash.export.loading import LoadedState, load_json
from rip_dash.export.matlab import export_m
from rip_dash.export.payload import (
    EXPORT_FORMATS,
    SELFTEST_TOL,
    SELFTEST_U_PAST,
    SELFTEST_X,
    ExportError,
    check_format,
    clean,
    payload,
)
from rip_dash.export.python_module import export_py
from rip_dash.firmware.files import FIRMWARE_FORMATS, write_firmware
from rip_dash.results.stored import StoredDesign, stored_to_list

if TYPE_CHECKING:  # imported lazily: the simulator pulls in its numba kernel
    from rip_dash.design import Compensator
    from rip_dash.sim.simulate import SimSpec

__all__ = [
    "EXPORT_FORMATS",
    "FIRMWARE_FORMATS",
    "SELFTEST_TOL",
    "SELFTEST_U_PAST",
    "SELFTEST_X",
    "ExportError",
    "LoadedState",
    "default_filename",
    "export_text",
    "load_json",
    "write_firmware",
]


def default_filename(fmt: str) -> str:
    """File name offered for an export, e.g. ``'rip_gains.json'``.

    Raises
    ------
    ExportError
        If ``fmt`` is not one of :data:`EXPORT_FORMATS`.
    """
    return f"rip_gains.{check_format(fmt)}"


def _compact_json(data: Any) -> str:
    """Indented JSON with every innermost list of numbers on one line."""
    text = json.dumps(data, indent=2, allow_nan=False)
    return re.sub(
        r"\[[^\[\]{}\"]*\]",
        lambda m: "[" + ", ".join(m.group(0)[1:-1].split()).replace(",,", ",") + "]",
        text,
    )


def export_text(
    fmt: str,
    designs: Designs,
    sim: SimSpec | None = None,
    preset: str = "paper",
    *,
    stored: Sequence[StoredDesign] = (),
    comp: Compensator | None = None,
) -> str:
    """The chosen gains and their design inputs as the text of one file.

    Parameters
    ----------
    fmt : {'json', 'm', 'h', 'py'}
        Output format (see the module docstring).
    designs : Designs
        From :func:`rip_dash.design.design_all`.
    sim : SimSpec, optional
        Simulation inputs to record; its ``model`` is written as ``model``
        (``null``/empty when there are none, as for ``rip-dash design``).
    preset : str
        Name of the preset the parameters came from.
    stored : sequence of StoredDesign
        Stored designs (:mod:`rip_dash.results.stored`): the JSON's ``stored`` list (left out when
        empty; the other formats carry the current gains only).
    comp : Compensator, optional
        The controller's discrete compensator (:func:`rip_dash.firmware.adapter.firmware_compensator`),
        added as ``compensator`` (json), the struct ``comp`` with ``ss`` objects (m), the dict
        ``compensator`` with a ``CompensatorStep`` class and ``sys_comp`` (py); not in ``h``.

    Returns
    -------
    str
        The file's text, ending with a newline.

    Raises
    ------
    ExportError
        If ``fmt`` is unknown.
    """
    check_format(fmt)
    p = payload(designs, sim, preset)
    if stored:
        p["stored"] = clean(stored_to_list(stored))
    if comp is not None and fmt != "h":
        p["compensator"] = compensator_payload(comp)
    if fmt == "json":
        return _compact_json(p) + "\n"
    return {"m": export_m, "h": export_h, "py": export_py}[fmt](p)
