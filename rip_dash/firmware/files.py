"""``rip-dash export --format c|arduino``: the firmware files of one controller, written to a folder."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rip_dash.firmware.adapter import firmware_spec
from rip_dash.firmware.arduino import sketch_ino, sketch_name
from rip_dash.firmware.emit_c import c_files
from rip_dash.firmware.spec import FirmwareError, FirmwareSpec

if TYPE_CHECKING:
    from rip_dash.design import Designs, EstimatorSpec
    from rip_dash.sim.simulate import SimSpec

__all__ = ["FIRMWARE_FORMATS", "firmware_files", "write_firmware"]

#: The firmware formats of ``rip-dash export``, each a folder of files.
FIRMWARE_FORMATS: tuple[str, ...] = ("c", "arduino")


def _provenance(spec: FirmwareSpec, sim: SimSpec, preset: str) -> list[str]:
    return [
        f"Controller {spec.name!r}, preset {preset!r}, model {sim.model!r}, "
        f"{'swing-up and catch' if sim.swingup else 'balance only'}, sample period RIP_TS = {spec.ts:g} s.",
    ]


def firmware_files(
    fmt: str,
    spec: FirmwareSpec,
    sim: SimSpec,
    preset: str,
    *,
    f32: bool = False,
    name: str = "rip_sketch",
    link: bool = False,
) -> dict[str, str]:
    """The files of ``fmt`` ('c' or 'arduino'), by name; an Arduino sketch is ``name.ino`` + the C.

    ``link``: the Arduino sketch of the rig link (:mod:`rip_dash.firmware.arduino_link`) instead.
    """  # fmt: skip
    if fmt not in FIRMWARE_FORMATS:
        raise FirmwareError(f"unknown firmware format {fmt!r}; choose one of: {', '.join(FIRMWARE_FORMATS)}")
    if link:
        if fmt != "arduino":
            raise FirmwareError("--link is the Arduino sketch of the rig link: use it with --format arduino")
        from rip_dash.firmware.arduino_link import link_sketch_files

        return link_sketch_files(spec, name)
    files = c_files(spec, f32=f32 or fmt == "arduino", provenance=_provenance(spec, sim, preset))
    if fmt == "arduino":
        files[f"{name}.ino"] = sketch_ino(spec, name)
    return files


def write_firmware(
    fmt: str,
    designs: Designs,
    sim: SimSpec,
    out: Path,
    *,
    controller: str,
    preset: str = "paper",
    f32: bool = False,
    theta_limit_deg: float = 90.0,
    force: bool = False,
    estimator: EstimatorSpec | None = None,
    link: bool = False,
) -> list[Path]:
    """Write the firmware of ``controller`` into the folder ``out`` (made if missing).

    Parameters
    ----------
    fmt : {'c', 'arduino'}
        ``rip_controller.h`` + ``.c``, or an Arduino sketch folder (always single precision).
    designs, sim : Designs, SimSpec
        The designs and the scenario (swing-up, encoder counts, discrete gains).
    out : Path
        The folder; for ``arduino`` its name is the sketch's.
    controller : str
        A stabiliser id.
    preset : str
        Recorded in the files.
    f32 : bool
        Single-precision arithmetic.
    theta_limit_deg : float
        Arm-angle limit [deg].
    force : bool
        Export even when the scenario's simulation does not end balanced, or turns the arm
        beyond the limit (where the firmware would fault).
    estimator : EstimatorSpec, optional
        The state feedback's estimator (:func:`rip_dash.firmware.adapter.firmware_estimator`:
        default the scenario's, else ``'derivative'``; ``'true'`` is refused).
    link : bool
        With ``arduino``: the rig link's sketch (the device of docs/protocol.md, this
        controller built in), not the standalone one.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    FirmwareError
        Bad input, a controller the scenario does not balance (without ``force``), or a
        folder that cannot be written.
    CompensatorError, EstimatorError
        An estimator the plant or the sample period cannot serve.
    """
    from rip_dash.sim.simulate import simulate

    if fmt not in FIRMWARE_FORMATS:
        raise FirmwareError(f"unknown firmware format {fmt!r}; choose one of: {', '.join(FIRMWARE_FORMATS)}")
    name = sketch_name(out) if fmt == "arduino" else "rip_sketch"
    spec = firmware_spec(designs, sim, controller, estimator=estimator, theta_limit_deg=theta_limit_deg)
    if not force:
        check = sim.replace(controller=controller)
        if estimator is not None and "estimator" in type(sim).__dataclass_fields__:
            check = check.replace(
                estimator=estimator.name, **{k: v for k, v in estimator.to_dict().items() if k != "name"}
            )  # simulate what is exported
        run = simulate(designs, check)
        if not run.balanced:
            raise FirmwareError(
                f"{controller} does not balance in this scenario ({run.message}); --force exports it anyway"
            )
        reach = float(np.degrees(np.abs(run.x[:, 0]).max()))
        if reach > theta_limit_deg:
            raise FirmwareError(
                f"the simulated run turns the arm to {reach:.0f} deg, beyond --theta-limit-deg "
                f"{theta_limit_deg:g}: the firmware would fault; raise the limit or --force"
            )
    files = firmware_files(fmt, spec, sim, preset, f32=f32, name=name, link=link)
    written = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        for fname, text in files.items():
            path = out / fname
            path.write_text(text, encoding="utf-8")
            written.append(path)
    except (OSError, ValueError) as exc:
        raise FirmwareError(f"cannot write {str(out)!r}: {getattr(exc, 'strerror', None) or exc}") from None
    return written
