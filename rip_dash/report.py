"""One self-contained HTML report of a design: what a student hands in.

:func:`build_report` designs every controller (:func:`rip_dash.design.design_all`), runs
each on the nonlinear model (:func:`rip_dash.simulate.simulate`), takes its Table 1
metrics (:func:`rip_dash.metrics.table1`), and, unless told not to, runs a Monte Carlo
robustness sweep (:class:`rip_dash.robustness.MonteCarlo`) and one region-of-attraction
map per stabiliser (:func:`rip_dash.roa.region_of_attraction`). It returns one HTML page
holding:

* the plant (every :class:`~rip_dash.params.PlantParams` value, with its unit), the gains
  and closed-loop poles of the FSF, the LQR and the PID, the discrete FSF/LQR gains at the
  sample period ``ts_fb``, and the swing-up PD gains;
* the responses and Table 1 beside the paper's printed values
  (:data:`rip_dash.metrics.PAPER_TABLE1`);
* the closed-loop poles, the PID inner loop's root locus and the outer loop's Bode plot;
* the robustness and region-of-attraction figures;
* the inputs that reproduce it: the JSON that ``rip-dash export --format json`` writes (and
  ``rip-dash report --params`` reads back) and the command line.

Every figure is interactive plotly (:mod:`rip_dash.figures`). The page opens offline:
plotly.js is inlined from the installed ``plotly`` package, MathJax is left out and no
script, style sheet, font or image is fetched. Two ``<script type="application/json">``
blocks carry the numbers for programs: ``rip-dash-inputs`` (the export JSON, inputs and
gains) and ``rip-dash-results`` (Table 1, robustness summary, basin areas).

The default sweeps (200 samples at +-10 %, a 21 x 21 grid per stabiliser) take about a
second on two cores (README, "The HTML report").
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash import __version__
from rip_dash.design import Designs, DesignSpec, design_all
from rip_dash.errors import RipDashError
from rip_dash.export import _clean as jsonable
from rip_dash.export import export_text
from rip_dash.figures.data import LABELS
from rip_dash.params import PARAM_INFO, PlantParams

if TYPE_CHECKING:  # imported when a report is built: the simulator loads numba, the figures plotly
    import plotly.graph_objects as go

    from rip_dash.metrics import Table1
    from rip_dash.roa import GridSpec
    from rip_dash.simulate import SimResult, SimSpec

__all__ = ["INPUTS_FILENAME", "REPORT_FILENAME", "ReportError", "SweepOptions", "build_report"]

REPORT_FILENAME = "rip_dash_report.html"
INPUTS_FILENAME = "rip_report_inputs.json"
STABILISERS = tuple(LABELS)  # each one simulated, swept and tabled, in this order
_NAMES = LABELS
#: The report's sections: anchor -> title in the navigation bar.
_SECTIONS = {
    "plant": "Plant",
    "designs": "Designs",
    "responses": "Responses",
    "table1": "Table 1",
    "analysis": "Poles, locus, Bode",
    "robustness": "Robustness",
    "roa": "Region of attraction",
    "reproduce": "Inputs",
}


class ReportError(RipDashError):
    """A report request is invalid."""


@dataclass(frozen=True)
class SweepOptions:
    """Sizes of the report's robustness and region-of-attraction sweeps.

    The defaults are class attributes (``SweepOptions.samples`` is 200), readable without
    making one (which imports the sweep engine, to check the grids).

    Parameters
    ----------
    samples : int
        Perturbed plants of the Monte Carlo, >= 1.
    tolerance : float
        Half-width of the uniform perturbation of every parameter but ``g`` [% of nominal].
    seed : int
        Seed of the Monte Carlo samples, >= 0.
    alpha_deg, alpha_dot_deg : str
        Axes of each region-of-attraction map, ``'LO:HI:N'`` [deg, deg/s]
        (:func:`rip_dash.roa.parse_grid`).
    """

    samples: int = 200
    tolerance: float = 10.0
    seed: int = 0
    alpha_deg: str = "-40:40:21"
    alpha_dot_deg: str = "-400:400:21"

    def __post_init__(self) -> None:
        self.grids()  # each a valid LO:HI:N
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise ReportError(f"samples must be a whole number >= 1, got {self.samples!r}")
        t = self.tolerance
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0 <= t < 100:
            raise ReportError(f"tolerance must be a percentage in [0, 100), got {t!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ReportError(f"seed must be a whole number >= 0, got {self.seed!r}")

    def grids(self) -> tuple[GridSpec, GridSpec]:
        """The alpha and alpha_dot axes of the maps."""
        from rip_dash.roa import parse_grid

        return parse_grid(self.alpha_deg), parse_grid(self.alpha_dot_deg)

    def args(self) -> list[str]:
        """The ``rip-dash report`` options that ask for these sweeps."""
        return [
            f"--samples={self.samples}",
            f"--tolerance={float(self.tolerance)!r}",
            f"--seed={self.seed}",
            f"--alpha-deg={self.alpha_deg}",
            f"--alpha-dot-deg={self.alpha_dot_deg}",
        ]


# --- the numbers -------------------------------------------------------------------------


@dataclass
class _Sweeps:
    figures: dict[str, go.Figure]  # robustness figures by key, then "roa"
    summary: dict[str, Any]  # summarise() of the Monte Carlo
    basins: dict[str, dict[str, float]]  # fraction and area of each map


def _runs(designs: Designs, sim: SimSpec) -> tuple[dict[str, SimResult], dict[str, str]]:
    from rip_dash.simulate import SimError, simulate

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
) -> _Sweeps:
    from rip_dash.figures.analysis import roa_figure, robustness_figures
    from rip_dash.roa import region_of_attraction
    from rip_dash.robustness import robustness_run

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
    return _Sweeps(figures, mc.summary, basins)


# --- HTML pieces ---------------------------------------------------------------------------

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 2em;color:#1f2937;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:2px solid #e5e7eb;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0 1em}th,td{border:1px solid #d1d5db;padding:.25em .6em;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f3f4f6}td.l,th.l{text-align:left}
tr.paper td{color:#6b7280;font-style:italic}pre{background:#f9fafb;border:1px solid #e5e7eb;padding:.8em;
overflow-x:auto;font-size:.85em}code{font-size:.95em}.note{color:#4b5563;font-size:.92em}
.warn{color:#b45309}nav a{margin-right:1em}.fig{margin:.5em 0 1.5em}
"""


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _num(x: Any, digits: int = 4) -> str:
    if x is None or not math.isfinite(float(x)):
        return "—"
    x = float(x)
    return f"{(x if abs(x) >= 0.5 * 10**-digits else 0.0):.{digits}f}"  # no "-0.0000"


def _pole(z: complex, digits: int = 4) -> str:
    z = complex(z)
    if abs(z.imag) < 10 ** (-digits - 2):
        return _num(z.real, digits)
    return f"{_num(z.real, digits)} ± {abs(z.imag):.{digits}f}j"


def _poles(poles: Any, digits: int = 4) -> str:
    """Poles as text, each conjugate pair once."""
    return ", ".join(_pole(p, digits) for p in np.asarray(poles).ravel() if complex(p).imag >= -1e-6)


def _table(
    header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1, cls: Sequence[str] = ()
) -> str:
    """An HTML table; the first ``left`` columns left-aligned; ``cls``: a class per row."""

    def cells(tag: str, row: Sequence[str]) -> str:
        return "".join(f"<{tag}{' class=l' if i < left else ''}>{c}</{tag}>" for i, c in enumerate(row))

    body = "".join(
        f"<tr{f' class={cls[i]}' if i < len(cls) and cls[i] else ''}>{cells('td', r)}</tr>"
        for i, r in enumerate(rows)
    )
    return f"<table><tr>{cells('th', header)}</tr>{body}</table>"


def _figure(fig: go.Figure, div_id: str) -> str:
    import plotly.io as pio

    div = pio.to_html(
        fig,
        full_html=False,
        include_plotlyjs=False,
        include_mathjax=False,
        div_id=div_id,
        config={"displaylogo": False, "responsive": True},
        default_height=f"{fig.layout.height or 450}px",
    )
    return f'<div class="fig">{div}</div>'


def _json_block(element_id: str, text: str) -> str:
    """JSON text inside a script element (``</`` escaped, so the block cannot end early)."""
    safe = text.replace("</", "<\\/")
    return f'<script type="application/json" id="{element_id}">{safe}</script>'


def _plant_section(params: PlantParams, preset: str) -> str:
    rows = []
    for name, (unit, desc, *_) in PARAM_INFO.items():
        value = getattr(params, name)
        if value is None:  # lp, Jp absent: the uniform rod's value is derived
            derived = params.l_com if name == "lp" else params.J_com
            text = f"absent: uniform rod, {derived:.6g}"
        else:
            text = f"{value:.6g}"
        rows.append([f"<code>{_e(name)}</code>", _e(desc), text, _e(unit)])
    return (
        f"<h2 id=plant>Plant</h2><p>Preset <code>{_e(preset)}</code>. State x = [θ, α, θ̇, α̇] "
        "[rad, rad, rad/s, rad/s], α = 0 upright; control law u = −K x [V].</p>"
        + _table(["parameter", "meaning", "value", "unit"], rows, left=2)
    )


def _gain_rows(designs: Designs) -> tuple[list[str], list[list[str]]]:
    dd = designs.discrete
    extra = 0 if dd is None else dd.delay
    header = ["design", "K_θ", "K_α", "K_θ̇", "K_α̇", *[f"K_u[k−{extra - i}]" for i in range(extra)]]
    header.append("closed-loop poles")
    rows = []
    for name, sf, where in (("FSF", designs.fsf, "s"), ("LQR", designs.lqr, "s")):
        rows.append([name, *[_num(k) for k in sf.K], *[""] * extra, f"{_poles(sf.poles)} (in {where})"])
    if dd is not None:
        for name, sf in (("FSF", dd.fsf), ("LQR", dd.lqr)):
            rho = float(np.max(np.abs(sf.poles)))
            label = f"{name} discrete, T = {dd.ts * 1e3:g} ms"
            rows.append([label, *[_num(k) for k in sf.K], f"{_poles(sf.poles)} (in z, max |z| = {rho:.4f})"])
    return header, rows


def _design_section(designs: Designs, sim: SimSpec) -> str:
    s, pid, su = designs.spec, designs.pid, designs.swingup
    fsf_how = (
        f"ITAE poles at ω0 = {s.omega0:g} rad/s, Ackermann's formula"
        if s.poles is None
        else f"the poles {_e(_poles(s.poles))}, Ackermann's formula"
    )
    header, rows = _gain_rows(designs)
    dd = designs.discrete
    used = "the discrete gains" if sim.discrete else "the continuous gains held at T"
    disc_note = (
        ""
        if dd is None
        else f"<p class=note>Discrete designs on the ZOH model at T = {dd.ts:g} s for {dd.delay} sample(s) "
        f"of delay; the simulation uses {used}.</p>"
    )
    rho = float(np.max(np.abs(pid.closed_loop_poles)))
    gm = _num(pid.gain_margin_db, 2)
    pm = _num(pid.phase_margin_deg, 2)
    return (
        "<h2 id=designs>Designs</h2>"
        f"<p>FSF: {fsf_how}. LQR: Q = diag({', '.join(f'{q:g}' for q in s.q)}), R = {s.R:g}. "
        "Gains in V/rad and V s/rad.</p>"
        + _table(header, rows, left=1)
        + disc_note
        + f"<p>PID cascade (section C), sample time T = {pid.ts:g} s: C1(z) = {pid.Ki:g} (z − {pid.za:g})"
        f"(z − {pid.zb:g}) / (z (z − 1)) on α, C2(z) = {pid.Ko:g} (z − {pid.zc:g}) / z on θ, "
        f"V = −(C1 α + C2 θ). Closed loop {_e(pid.stability)}, max |z| = {rho:.4f}; outer loop gain margin "
        f"{gm} dB, phase margin {pm}°.</p><p class=note>Closed-loop poles in z: "
        f"{_e(_poles(pid.closed_loop_poles))}</p>"
        f"<p>Swing-up PD position loop (ζ = {s.zeta:g}, t_p = {s.tp:g} s): Kp = {su.Kp:.4f} V/rad, "
        f"Kd = {su.Kd:.4f} V s/rad.</p>"
    )


def _scenario_text(sim: SimSpec) -> str:
    x0 = ", ".join(f"{v:.4g}" for v in sim.x0)
    parts = [
        f"{sim.duration:g} s of the <code>{_e(sim.model)}</code> model from x0 = [{x0}]",
        "with the energy swing-up and catch" if sim.swingup else "stabiliser on from t = 0",
    ]
    if sim.noise_std > 0:
        parts.append(f"angle noise σ = {sim.noise_std:g} rad (seed {sim.seed})")
    if sim.quantize:
        parts.append(f"encoders of {sim.counts} counts/rev")
    if sim.delay > 0:
        parts.append(f"a delay of {sim.delay:g} s")
    if sim.impulse_time is not None and sim.impulse != 0:
        parts.append(f"a tap of {sim.impulse:g} rad/s on α̇ at t = {sim.impulse_time:g} s")
    return ", ".join(parts)


def _status_list(runs: Mapping[str, SimResult], problems: Mapping[str, str]) -> str:
    items = [f"<li>{_NAMES[k]}: {_e(run.message)}</li>" for k, run in runs.items()]
    items += [f"<li class=warn>{_NAMES[k]}: {_e(text)}</li>" for k, text in problems.items()]
    return f"<ul>{''.join(items)}</ul>"


def _table1_section(tables: Mapping[str, Table1]) -> str:
    from rip_dash.metrics import PAPER_TABLE1

    rows, cls = [], []
    for key in STABILISERS:
        if key in tables:
            a = tables[key].alpha
            rows.append(
                [
                    f"<b>{_NAMES[key]}</b> (simulated)",
                    _num(a.rise_time, 3),
                    _num(a.settling_time, 3),
                    _num(a.overshoot, 1),
                    _num(a.ss_error, 4),
                    _num(tables[key].peak_voltage, 2),
                ]
            )
            cls.append("")
        paper = PAPER_TABLE1.get(key, {})
        cells = ("rise_time", "settling_time", "overshoot", "ss_error")
        rows.append([f"{_NAMES[key]} (paper)", *[_e(paper.get(c, "—")) for c in cells], "—"])
        cls.append("paper")
    header = ["α response", "rise [s]", "settling [s]", "overshoot [%]", "ss error [°]", "peak |V| [V]"]
    return (
        "<h2 id=table1>Table 1</h2>"
        + _table(header, rows, left=1, cls=cls)
        + "<p class=note>Simulated rows: this report's runs, over their balance phase "
        "(<code>rip_dash.metrics.table1</code>: 10–90 % rise, 2 % settling). Paper rows: Kumar &amp; Rao, "
        "section IV, Table 1 (“comparison of response for pendulum angle”), as printed "
        "(<code>rip_dash.metrics.PAPER_TABLE1</code>); the paper does not state the initial state behind "
        "them, so they are shown beside the simulation, not matched to it.</p>"
    )


def _sweeps_section(sweeps: _Sweeps | None, opts: SweepOptions | None, sim: SimSpec, why: str) -> str:
    if sweeps is None or opts is None:
        return (
            "<h2 id=robustness>Robustness</h2><h2 id=roa>Region of attraction</h2>"
            f"<p class=warn>Not computed: {why}.</p>"
        )
    rows = []
    for key, r in sweeps.summary.items():
        st, pv = r["settling_time"], r["peak_voltage"]
        rows.append(
            [
                _NAMES[key],
                f"{r['successes']} / {r['n']}",
                f"{100 * r['success_rate']:.1f} %",
                f"{_num(st['median'], 3)} / {_num(st['p95'], 3)}",
                f"{_num(pv['median'], 2)} / {_num(pv['p95'], 2)}",
            ]
        )
    header = ["controller", "successes", "rate", "α settling median / p95 [s]", "peak |V| median / p95 [V]"]
    basin_rows = [
        [_NAMES[k], f"{100 * b['fraction']:.1f} %", f"{b['area_deg2_per_s']:.4g}"]
        for k, b in sweeps.basins.items()
    ]
    a, ad = opts.grids()
    figs = "".join(_figure(fig, f"fig-robustness-{k}") for k, fig in sweeps.figures.items() if k != "roa")
    return (
        "<h2 id=robustness>Robustness</h2>"
        f"<p>The gains above, designed on the nominal plant, on {opts.samples} plants drawn with every "
        f"parameter but g uniform within ±{opts.tolerance:g} % of nominal (seed {opts.seed}); "
        f"{_scenario_text(sim)}. Success: at the end |α| &lt; 1° and |α̇| &lt; 10 °/s, not diverged.</p>"
        + _table(header, rows)
        + figs
        + "<h2 id=roa>Region of attraction</h2>"
        f"<p>Each stabiliser on from t = 0, from θ = 0, θ̇ = 0 and α0 ∈ [{a.lo:g}, {a.hi:g}]° × "
        f"α̇0 ∈ [{ad.lo:g}, {ad.hi:g}] °/s ({a.n} × {ad.n} starts), {sim.duration:g} s each, same success "
        "test.</p>"
        + _table(["controller", "starts recovered", "basin area [deg·deg/s]"], basin_rows)
        + _figure(sweeps.figures["roa"], "fig-roa")
    )


def _reproduce_section(inputs: str, commands: Sequence[str]) -> str:
    link = "data:application/json;base64," + base64.b64encode(inputs.encode("utf-8")).decode("ascii")
    cmds = "\n".join(_e(c) for c in commands)
    return (
        "<h2 id=reproduce>Inputs that reproduce this report</h2>"
        f'<p>Save the JSON below as <a download="{INPUTS_FILENAME}" href="{link}"><code>{INPUTS_FILENAME}'
        "</code></a> (it is what <code>rip-dash export --format json</code> writes, and the dashboard's "
        "<i>Load a saved JSON</i> reads), then run:</p>"
        f"<pre>{cmds}</pre><pre>{_e(inputs)}</pre>"
    )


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
        Options of :func:`rip_dash.sweep.run_sweep` (``backend``, ``workers``, ``dask``,
        ``progress``, ``cancel``); the results do not depend on them.
    skip_failed_sweeps : bool
        True: sweeps that cannot run (a tolerance that takes a parameter out of its range,
        say) leave their sections saying why, instead of raising.

    Returns
    -------
    str
        The page, one self-contained HTML document.

    Raises
    ------
    RipDashError
        A design that fails, an invalid scenario or sweep (one-line message).
    """
    from plotly.offline import get_plotlyjs

    from rip_dash.figures.design import bode_figure, locus_figure, poles_figure, responses_figure
    from rip_dash.metrics import PAPER_TABLE1, table1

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
            why = _e(exc)
    inputs = export_text("json", designs, sim, preset)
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
        "sweeps_not_computed": None if swept is not None else html.unescape(why),
        "sweeps": None
        if swept is None or opts is None
        else {
            "samples": opts.samples,
            "tolerance_pct": opts.tolerance,
            "seed": opts.seed,
            "robustness": swept.summary,
            "roa": swept.basins,
        },
    }
    made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = "".join(
        [
            f"<h1>Rotary inverted pendulum: design report</h1><p class=note>rip-dash {_e(__version__)}, "
            f"{made}. Reproduces Kumar &amp; Rao, <i>Modeling and Controller Designing of Rotary Inverted "
            "Pendulum (RIP) — Comparison by Using Various Design Methods</i>.</p>",
            "<nav>" + "".join(f"<a href=#{k}>{v}</a>" for k, v in _SECTIONS.items()) + "</nav>",
            _plant_section(params, preset),
            _design_section(designs, sim),
            f"<h2 id=responses>Responses</h2><p>Each controller on the nonlinear model: "
            f"{_scenario_text(sim)}.</p>{_status_list(runs, problems)}",
            _figure(responses_figure(runs), "fig-responses") if runs else "",
            _table1_section(tables),
            "<h2 id=analysis>Closed-loop poles, root locus and Bode plot</h2>"
            "<p>FSF and LQR closed-loop poles in the s-plane:</p>",
            _figure(poles_figure(designs), "fig-poles"),
            "<p>The PID inner loop's root locus in z (gain k from 0), the inner loop's poles at Ki, and the "
            "whole cascade's closed-loop poles:</p>",
            _figure(locus_figure(designs), "fig-locus"),
            "<p>The PID outer loop's frequency response, with its margins:</p>",
            _figure(bode_figure(designs), "fig-bode"),
            _sweeps_section(swept, opts, sim, why),
            _reproduce_section(inputs, commands),
            _json_block("rip-dash-inputs", inputs),
            _json_block("rip-dash-results", json.dumps(jsonable(results), allow_nan=False)),
        ]
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>rip-dash report: {_e(preset)}</title><style>{_CSS}</style>"
        f'<script type="text/javascript">{get_plotlyjs()}</script></head>'
        f"<body>{body}</body></html>\n"
    )
