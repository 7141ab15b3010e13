"""The HTML of the report (:mod:`rip_dash.report.build`): pure formatting of results already computed.

Each function returns one piece of the page (a section, a table, a figure's ``<div>``) from
engine results; nothing is computed here beyond rounding for display. Text is escaped with
:func:`html.escape`; the figures are plotly's own ``<div>`` and ``Plotly.newPlot`` call,
without plotly.js (the page inlines it once, :func:`page`) and without MathJax.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rip_dash.controllers import LABELS, REGISTRY, STATE_FEEDBACK
from rip_dash.design import Designs
from rip_dash.display import fixed, pole_list
from rip_dash.plant.params import PARAM_INFO, PlantParams

if TYPE_CHECKING:
    import plotly.graph_objects as go

    from rip_dash.results.metrics import Table1
    from rip_dash.results.stored import ComparisonRow
    from rip_dash.sim.simulate import SimResult, SimSpec
    from rip_dash.sweeps.roa import GridSpec

__all__ = [
    "SECTIONS",
    "Sweeps",
    "analysis_section",
    "comparison_section",
    "design_section",
    "figure_html",
    "heading",
    "json_block",
    "page",
    "plant_section",
    "reproduce_section",
    "responses_section",
    "sweeps_section",
    "table1_section",
]

#: The report's sections: anchor -> title in the navigation bar.
SECTIONS = {
    "plant": "Plant",
    "designs": "Designs",
    "responses": "Responses",
    "table1": "Table 1",
    "analysis": "Poles, locus, Bode",
    "robustness": "Robustness",
    "roa": "Region of attraction",
    "reproduce": "Inputs",
}


@dataclass(frozen=True)
class Sweeps:
    """What the robustness and region-of-attraction sections show."""

    samples: int
    tolerance: float  # [%]
    seed: int
    grids: tuple[GridSpec, GridSpec]  # alpha [deg], alpha_dot [deg/s] of each map
    figures: dict[str, go.Figure]  # robustness figures by key, then "roa"
    summary: dict[str, Any]  # rip_dash.sweeps.robustness.summarise of the Monte Carlo
    basins: dict[str, dict[str, float]]  # fraction and area [deg deg/s] of each map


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


def figure_html(fig: go.Figure, div_id: str) -> str:
    """A figure's ``<div>`` and its ``Plotly.newPlot`` call (plotly.js itself comes with :func:`page`)."""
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


def json_block(element_id: str, text: str) -> str:
    """JSON text inside a script element (``</`` escaped, so the block cannot end early)."""
    safe = text.replace("</", "<\\/")
    return f'<script type="application/json" id="{element_id}">{safe}</script>'


def plant_section(params: PlantParams, preset: str) -> str:
    """Every plant parameter with its meaning and unit (``None``: the uniform rod's value)."""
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
    for key in STATE_FEEDBACK:
        sf = getattr(designs, REGISTRY[key].design)
        rows.append(
            [LABELS[key], *[fixed(k, 4) for k in sf.K], *[""] * extra, f"{pole_list(sf.poles)} (in s)"]
        )
    if dd is not None:
        for key in STATE_FEEDBACK:
            if REGISTRY[key].discrete is None:
                continue
            name, sf = LABELS[key], getattr(dd, REGISTRY[key].discrete)
            rho = float(np.max(np.abs(sf.poles)))
            label = f"{name} discrete, T = {dd.ts * 1e3:g} ms"
            rows.append(
                [label, *[fixed(k, 4) for k in sf.K], f"{pole_list(sf.poles)} (in z, max |z| = {rho:.4f})"]
            )
    return header, rows


def design_section(designs: Designs, sim: SimSpec) -> str:
    """Gains and closed-loop poles of every design, continuous and discrete, PID and swing-up."""
    s, pid, su = designs.spec, designs.pid, designs.swingup
    fsf_how = (
        f"ITAE poles at ω0 = {s.omega0:g} rad/s, Ackermann's formula"
        if s.poles is None
        else f"the poles {_e(pole_list(s.poles))}, Ackermann's formula"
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
    gm = fixed(pid.gain_margin_db, 2)
    pm = fixed(pid.phase_margin_deg, 2)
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
        f"{_e(pole_list(pid.closed_loop_poles))}</p>"
        f"<p>Swing-up PD position loop (ζ = {s.zeta:g}, t_p = {s.tp:g} s): Kp = {su.Kp:.4f} V/rad, "
        f"Kd = {su.Kd:.4f} V s/rad.</p>"
    )


def scenario_text(sim: SimSpec) -> str:
    """One sentence of the scenario: model, start, duration and the rig effects switched on."""
    x0 = ", ".join(f"{v:.4g}" for v in sim.x0)
    parts = [
        f"{sim.duration:g} s of the <code>{_e(sim.model)}</code> model from x0 = [{x0}]",
        "with the energy swing-up and catch" if sim.swingup else "stabiliser on from t = 0",
    ]
    if sim.noise_std > 0:
        parts.append(f"angle noise σ = {sim.noise_std:g} rad (seed {sim.seed})")
    if sim.quantize:
        parts.append(f"encoders of {sim.counts} counts/rev")
    if sim.estimator_name != "true":
        parts.append(f"the FSF/LQR on the <code>{_e(sim.estimator_name)}</code> estimator")
    if sim.delay > 0:
        parts.append(f"a delay of {sim.delay:g} s")
    if sim.impulse_time is not None and sim.impulse != 0:
        parts.append(f"a tap of {sim.impulse:g} rad/s on α̇ at t = {sim.impulse_time:g} s")
    return ", ".join(parts)


def table1_section(tables: Mapping[str, Table1]) -> str:
    """Table 1 of each run beside the paper's printed values."""
    from rip_dash.results.metrics import PAPER_TABLE1  # the simulator loads numba: once a report is built

    rows, cls = [], []
    for key in LABELS:
        if key in tables:
            a = tables[key].alpha
            rows.append(
                [
                    f"<b>{LABELS[key]}</b> (simulated)",
                    fixed(a.rise_time, 3),
                    fixed(a.settling_time, 3),
                    fixed(a.overshoot, 1),
                    fixed(a.ss_error, 4),
                    fixed(tables[key].peak_voltage, 2),
                ]
            )
            cls.append("")
        paper = PAPER_TABLE1.get(key, {})
        cells = ("rise_time", "settling_time", "overshoot", "ss_error")
        rows.append([f"{LABELS[key]} (paper)", *[_e(paper.get(c, "—")) for c in cells], "—"])
        cls.append("paper")
    header = ["α response", "rise [s]", "settling [s]", "overshoot [%]", "ss error [°]", "peak |V| [V]"]
    return (
        "<h2 id=table1>Table 1</h2>"
        + _table(header, rows, left=1, cls=cls)
        + "<p class=note>Simulated rows: this report's runs, over their balance phase "
        "(<code>rip_dash.results.metrics.table1</code>: 10–90 % rise, 2 % settling). "
        "Paper rows: Kumar &amp; Rao, section IV, Table 1 (“comparison of response for pendulum "
        "angle”), as printed (<code>rip_dash.results.metrics.PAPER_TABLE1</code>); the paper does "
        "not state the initial state behind them, so they are shown beside the simulation, not "
        "matched to it.</p>"
    )


def sweeps_section(sweeps: Sweeps | None, sim: SimSpec, why: str) -> str:
    """The robustness and region-of-attraction sections, or why they were not computed."""
    if sweeps is None:
        return (
            "<h2 id=robustness>Robustness</h2><h2 id=roa>Region of attraction</h2>"
            f"<p class=warn>Not computed: {why}.</p>"
        )
    rows = []
    for key, r in sweeps.summary.items():
        st, pv = r["settling_time"], r["peak_voltage"]
        rows.append(
            [
                LABELS[key],
                f"{r['successes']} / {r['n']}",
                f"{100 * r['success_rate']:.1f} %",
                f"{fixed(st['median'], 3)} / {fixed(st['p95'], 3)}",
                f"{fixed(pv['median'], 2)} / {fixed(pv['p95'], 2)}",
            ]
        )
    header = ["controller", "successes", "rate", "α settling median / p95 [s]", "peak |V| median / p95 [V]"]
    basin_rows = [
        [LABELS[k], f"{100 * b['fraction']:.1f} %", f"{b['area_deg2_per_s']:.4g}"]
        for k, b in sweeps.basins.items()
    ]
    a, ad = sweeps.grids
    figs = "".join(figure_html(fig, f"fig-robustness-{k}") for k, fig in sweeps.figures.items() if k != "roa")
    return (
        "<h2 id=robustness>Robustness</h2>"
        f"<p>The gains above, designed on the nominal plant, on {sweeps.samples} plants drawn with every "
        f"parameter but g uniform within ±{sweeps.tolerance:g} % of nominal (seed {sweeps.seed}); "
        f"{scenario_text(sim)}. Success: at the end |α| &lt; 1° and |α̇| &lt; 10 °/s, not diverged.</p>"
        + _table(header, rows)
        + figs
        + "<h2 id=roa>Region of attraction</h2>"
        f"<p>Each stabiliser on from t = 0, from θ = 0, θ̇ = 0 and α0 ∈ [{a.lo:g}, {a.hi:g}]° × "
        f"α̇0 ∈ [{ad.lo:g}, {ad.hi:g}] °/s ({a.n} × {ad.n} starts), {sim.duration:g} s each, same success "
        "test.</p>"
        + _table(["controller", "starts recovered", "basin area [deg·deg/s]"], basin_rows)
        + figure_html(sweeps.figures["roa"], "fig-roa")
    )


def reproduce_section(inputs: str, commands: Sequence[str], filename: str) -> str:
    """The JSON inputs (shown, and a download named ``filename``) and the commands that rebuild it all."""
    link = "data:application/json;base64," + base64.b64encode(inputs.encode("utf-8")).decode("ascii")
    cmds = "\n".join(_e(c) for c in commands)
    return (
        "<h2 id=reproduce>Inputs that reproduce this report</h2>"
        f'<p>Save the JSON below as <a download="{filename}" href="{link}"><code>{filename}'
        "</code></a> (it is what <code>rip-dash export --format json</code> writes, and the dashboard's "
        "<i>Load a saved JSON</i> reads), then run:</p>"
        f"<pre>{cmds}</pre><pre>{_e(inputs)}</pre>"
    )


def heading(version: str, made: str, sections: Mapping[str, str] = SECTIONS) -> str:
    """The title, what made the report and when, the paper it reproduces, and the navigation bar."""
    return (
        f"<h1>Rotary inverted pendulum: design report</h1><p class=note>rip-dash {_e(version)}, "
        f"{_e(made)}. Reproduces Kumar &amp; Rao, <i>Modeling and Controller Designing of Rotary Inverted "
        "Pendulum (RIP) — Comparison by Using Various Design Methods</i>.</p>"
        "<nav>" + "".join(f"<a href=#{k}>{v}</a>" for k, v in sections.items()) + "</nav>"
    )


def responses_section(runs: Mapping[str, SimResult], problems: Mapping[str, str], sim: SimSpec) -> str:
    """How each run ended and its alpha, theta and V against time."""
    from rip_dash.figures.design import estimate_figure, responses_figure

    items = [f"<li>{LABELS[k]}: {_e(run.message)}</li>" for k, run in runs.items()]
    items += [f"<li class=warn>{LABELS[k]}: {_e(text)}</li>" for k, text in problems.items()]
    estimated = sim.estimator_name != "true" and any(k in runs for k in STATE_FEEDBACK)
    return (
        f"<h2 id=responses>Responses</h2><p>Each controller on the nonlinear model: {scenario_text(sim)}.</p>"
        f"<ul>{''.join(items)}</ul>"
        + (figure_html(responses_figure(runs), "fig-responses") if runs else "")
        + (
            f"<p>The FSF/LQR's estimate of α̇ ({_e(sim.estimator_name)}) against the true rate.</p>"
            + figure_html(estimate_figure(runs), "fig-estimate")
            if estimated
            else ""
        )
    )


def analysis_section(designs: Designs) -> str:
    """The closed-loop poles, the PID inner loop's root locus and the outer loop's Bode plot."""
    from rip_dash.figures.design import bode_figure, locus_figure, poles_figure

    return (
        "<h2 id=analysis>Closed-loop poles, root locus and Bode plot</h2>"
        "<p>FSF and LQR closed-loop poles in the s-plane:</p>"
        + figure_html(poles_figure(designs), "fig-poles")
        + "<p>The PID inner loop's root locus in z (gain k from 0), the inner loop's poles at Ki, and the "
        "whole cascade's closed-loop poles:</p>"
        + figure_html(locus_figure(designs), "fig-locus")
        + "<p>The PID outer loop's frequency response, with its margins:</p>"
        + figure_html(bode_figure(designs), "fig-bode")
    )


def page(title: str, body: str) -> str:
    """The whole document: the style sheet and plotly.js inline, nothing to fetch."""
    from plotly.offline import get_plotlyjs

    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style>"
        f'<script type="text/javascript">{get_plotlyjs()}</script></head>'
        f"<body>{body}</body></html>\n"
    )


def comparison_section(rows: Sequence[ComparisonRow], figure: go.Figure | None = None) -> str:
    """The stored designs side by side (:func:`~rip_dash.results.stored.comparison_cells`), and
    their overlay."""
    from rip_dash.results.stored import comparison_cells

    header, cells = comparison_cells(rows)
    items = "".join(
        f"<li><b>{_e(r.name)}</b>: Q = diag({', '.join(f'{q:g}' for q in r.stored.design.q)}), "
        f"R = {r.stored.design.R:g}, ω0 = {r.stored.design.omega0:g} rad/s; "
        f"{scenario_text(r.stored.sim)}</li>"
        for r in rows
    )
    problems = "".join(
        f"<li class=warn>{_e(r.name)}: {_e(text)}</li>" for r in rows for text in r.problems.values()
    )
    return (
        f"<h2 id=compare>Stored designs compared</h2><ul>{items}{problems}</ul>"
        + _table(header, [[_e(c) for c in row] for row in cells], left=2)
        + "<p class=note>Gains in V/rad and V s/rad (PID: C1, C2 coefficients); poles in s (PID in z); "
        "Table 1 metrics of each controller's run (<code>rip_dash.results.metrics.table1</code>).</p>"
        + ("" if figure is None else figure_html(figure, "fig-compare"))
    )
