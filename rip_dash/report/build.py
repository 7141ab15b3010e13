"""One self-contained HTML report of a design: what a student hands in.

:func:`build_report` designs every controller (:func:`rip_dash.design.design_all`), runs
each on the nonlinear model (:func:`rip_dash.sim.simulate.simulate`), takes its Table 1
metrics (:func:`rip_dash.results.metrics.table1`), and, unless told not to, runs a Monte Carlo
robustness sweep (:class:`rip_dash.sweeps.robustness.MonteCarlo`) and one region-of-attraction
map per stabiliser (:func:`rip_dash.sweeps.roa.region_of_attraction`). It returns one HTML page
holding:

* the plant (every :class:`~rip_dash.plant.params.PlantParams` value, with its unit), the gains
  and closed-loop poles of the FSF, the LQR and the PID, the discrete FSF/LQR gains at the
  sample period ``ts_fb``, and the swing-up PD gains;
* the responses and Table 1 beside the paper's printed values
  (:data:`rip_dash.results.metrics.PAPER_TABLE1`);
* the closed-loop poles, the PID inner loop's root locus and the outer loop's Bode plot;
* the robustness and region-of-attraction figures;
* the inputs that reproduce it: the JSON that ``rip-dash export --format json`` writes (and
  ``rip-dash report --params`` reads back) and the command line.

Every figure is interactive plotly (:mod:`rip_dash.figures`). The page opens offline:
plotly.js is inlined from the installed ``plotly`` package, MathJax is left out and no
script, style sheet, font or image is fetched. Two ``<script type="application/json">``
blocks carry the numbers for programs: ``rip-dash-inputs`` (the export JSON, inputs and
gains) and ``rip-dash-results`` (Table 1, robustness summary, basin areas).

The page's HTML is written by :mod:`rip_dash.report.html`. The default sweeps (200 samples
at +-10 %, a 21 x 21 grid per stabiliser: 1923 runs of 5 s) make a warm build take about
1 s on two cores, 0.2-0.5 s without them; the page is about 5.3 MB, 4.8 MB of it plotly.js
(``benchmarks/bench_report.py``).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from rip_dash import __version__
from rip_dash.controllers import STABILISERS
from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.errors import RipDashError
from rip_dash.export import export_text
from rip_dash.export.payload import clean as jsonable
from rip_dash.plant.params import PlantParams
from rip_dash.report import html as rh
from rip_dash.report.options import INPUTS_FILENAME, REPORT_FILENAME, ReportError, SweepOptions

if TYPE_CHECKING:  # imported when a report is built: the simulator loads numba, the figures plotly
    from rip_dash.results.stored import ComparisonRow, StoredDesign
    from rip_dash.sim.simulate import SimResult, SimSpec

__all__ = ["INPUTS_FILENAME", "REPORT_FILENAME", "ReportError", "SweepOptions", "build_report"]

# each stabiliser of rip_dash.controllers.REGISTRY is simulated, swept and tabled, in its order


# --- the numbers -------------------------------------------------------------------------


def _runs(designs: Designs, sim: SimSpec) -> tuple[dict[str, SimResult], dict[str, str]]:
    from rip_dash.sim.simulate import SimError, simulate

    runs: dict[str, SimResult] = {}
    problems: dict[str, str] = {}
    for key in STABILISERS:
        try:  # one controller's loop may not fit the scenario (a delay that is not whole PID samples)
            runs[key] = simulate(designs, sim.replace(controller=key))
        except SimError as exc:
            problems[key] = f"not simulated: {exc}"
    return runs, problems


def _sweeps(
    designs: Designs, sim: SimSpec, opts: SweepOptions, controllers: Sequence[str], engine: dict[str, Any]
) -> rh.Sweeps:
    from rip_dash.figures.analysis import roa_figure, robustness_figures
    from rip_dash.sweeps.roa import region_of_attraction
    from rip_dash.sweeps.robustness import robustness_run

    mc = robustness_run(
        designs,
        sim,
        tuple(controllers),
        samples=opts.samples,
        tolerance=opts.tolerance,
        seed=opts.seed,
        **engine,
    )
    figures = dict(robustness_figures(mc.mc, mc.outcomes, mc.summary))
    roa_spec = sim.replace(swingup=False, impulse_time=None, impulse=0.0)
    grid = opts.grids()
    maps = [region_of_attraction(designs, c, *grid, spec=roa_spec, **engine) for c in controllers]
    x0 = None if sim.swingup else (math.degrees(sim.x0[1]), math.degrees(sim.x0[3]))
    figures["roa"] = roa_figure(maps, x0=x0)
    basins = {m.controller: {"fraction": m.fraction, "area_deg2_per_s": m.area} for m in maps}
    return rh.Sweeps(opts.samples, opts.tolerance, opts.seed, grid, figures, mc.summary, basins)


def _comparison(stored: Sequence[StoredDesign]) -> list[ComparisonRow]:
    from rip_dash.results.stored import compare

    return compare(stored) if stored else []


def _comparison_figure(rows: Sequence[ComparisonRow]) -> Any:
    from rip_dash.figures.design import comparison_figure

    return comparison_figure({r.name: r.results.runs["lqr"] for r in rows if "lqr" in r.results.runs})


def _sections(compared: bool) -> dict[str, str]:
    """The navigation bar: :data:`rip_dash.report.html.SECTIONS`, the comparison after Table 1."""
    if not compared:
        return dict(rh.SECTIONS)
    items = list(rh.SECTIONS.items())
    at = [k for k, _ in items].index("table1") + 1
    return dict([*items[:at], ("compare", "Compared"), *items[at:]])


# --- the report ----------------------------------------------------------------------------


def build_report(
    params: PlantParams,
    design: DesignSpec | None,
    sim: SimSpec,
    *,
    sweeps: SweepOptions | bool = True,
    preset: str = "custom",
    command: str | None = None,
    engine: Mapping[str, Any] | None = None,
    skip_failed_sweeps: bool = False,
    stored: Sequence[StoredDesign] = (),
) -> str:
    """The HTML report of one plant, design and scenario (see the module docstring).

    Parameters
    ----------
    params : PlantParams
    design : DesignSpec, optional
        Default: :func:`rip_dash.design.default_design` of the plant.
    sim : SimSpec
        The scenario every controller runs (its ``controller`` is replaced by each
        stabiliser), and of the Monte Carlo sweep.
    sweeps : SweepOptions or bool
        Sizes of the robustness and region-of-attraction sweeps; True (the default) the
        :class:`SweepOptions` defaults, False leaves the sweeps out.
    preset : str
        Name of the preset the plant came from (informational).
    command : str, optional
        The command line that asked for the report, shown in it.
    engine : mapping, optional
        Options of :func:`rip_dash.sweeps.engine.run_sweep` (``backend``, ``workers``, ``dask``,
        ``progress``, ``cancel``); the results do not depend on them.
    skip_failed_sweeps : bool
        True: sweeps that cannot run (a tolerance that takes a parameter out of its range,
        say) leave their sections saying why, instead of raising.
    stored : sequence of StoredDesign
        Stored designs (:mod:`rip_dash.results.stored`, at most 8): a section compares them side by side
        (each on its own plant and scenario), and the inputs JSON carries them.

    Returns
    -------
    str
        The page, one self-contained HTML document.

    Raises
    ------
    RipDashError
        A design that fails, an invalid scenario or sweep (one-line message).
    """
    from rip_dash.results.metrics import PAPER_TABLE1, table1

    opts = SweepOptions() if sweeps is True else sweeps or None
    designs = design_all(params, design)
    runs, problems = _runs(designs, sim)
    tables = {k: table1(r) for k, r in runs.items()}
    swept, why = None, "<code>--no-sweeps</code>" if opts is None else "no controller could be simulated"
    if opts is not None and runs:
        try:
            swept = _sweeps(designs, sim, opts, tuple(runs), dict(engine or {}))
        except RipDashError as exc:  # e.g. a tolerance that takes a parameter out of its range
            if not skip_failed_sweeps:
                raise
            why = html.escape(str(exc))
    inputs = export_text("json", designs, sim, preset, stored=stored)
    compared = _comparison(stored)
    reproduce = " ".join(
        ["rip-dash report", f"--params {INPUTS_FILENAME}", *(opts.args() if opts else ["--no-sweeps"])]
    )
    commands = (
        [f"# this report was made by:\n{command}", "# the same numbers from the JSON below:"]
        if command
        else []
    )
    commands.append(reproduce + f" -o {REPORT_FILENAME}")
    results = {
        "rip_dash_version": __version__,
        "reproduce": reproduce,
        "command": command,
        "status": {k: r.message for k, r in runs.items()} | problems,
        "table1": {k: t.to_dict() for k, t in tables.items()},
        "paper_table1": PAPER_TABLE1,
        "comparison": [r.to_dict() for r in compared],
        "sweeps_not_computed": None if swept is not None else html.unescape(why),
        "sweeps": None
        if swept is None
        else {
            "samples": swept.samples,
            "tolerance_pct": swept.tolerance,
            "seed": swept.seed,
            "robustness": swept.summary,
            "roa": swept.basins,
        },
    }
    made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = "".join(
        [
            rh.heading(__version__, made, _sections(bool(compared))),
            rh.plant_section(params, preset),
            rh.design_section(designs, sim),
            rh.responses_section(runs, problems, sim),
            rh.table1_section(tables),
            rh.comparison_section(compared, _comparison_figure(compared)) if compared else "",
            rh.analysis_section(designs),
            rh.sweeps_section(swept, sim, why),
            rh.reproduce_section(inputs, commands, INPUTS_FILENAME),
            rh.json_block("rip-dash-inputs", inputs),
            rh.json_block("rip-dash-results", json.dumps(jsonable(results), allow_nan=False)),
        ]
    )
    return rh.page(f"rip-dash report: {preset}", body)
