"""The markdown the dashboard shows: gains, closed-loop poles, Table 1 and the status line.

Pure formatting of results already computed (:mod:`rip_dash.design`,
:mod:`rip_dash.results.metrics`, :func:`rip_dash.ui.results.state.compute`); no viser and no math
beyond rounding for display.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from rip_dash.controllers import REGISTRY, STATE_FEEDBACK
from rip_dash.design import Designs
from rip_dash.display import fixed as _fmt
from rip_dash.display import format_complex
from rip_dash.display import pole_list as _pole_list
from rip_dash.results.metrics import PAPER_TABLE1, Table1
from rip_dash.ui.panel.controls import CONTROLLERS

if TYPE_CHECKING:
    from rip_dash.ui.results.state import Results

__all__ = ["format_complex", "gains_markdown", "poles_markdown", "status_markdown", "table_markdown"]


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def gains_markdown(designs: Designs, discrete: bool = False) -> str:
    """Gains of FSF, LQR (continuous and discrete, side by side), PID and the swing-up PD, 4 decimals.

    ``discrete`` says which FSF/LQR gains the simulation uses (the text names them).
    """
    dd = designs.discrete
    extra = 0 if dd is None else dd.delay
    past = [f"K_u[k−{extra - i}]" for i in range(extra)]
    lines = [
        "**State feedback** u = −K x, x = [θ, α, θ̇, α̇]",
        "",
        _row(["", "K_θ", "K_α", "K_θ̇", "K_α̇", *past]),
        _row(["---"] * (5 + extra)),
    ]
    for key in STATE_FEEDBACK:
        K = getattr(designs, REGISTRY[key].design).K
        lines.append(_row([f"**{CONTROLLERS[key]}**", *(f"{k:.4f}" for k in K), *(["—"] * extra)]))
        if dd is not None and REGISTRY[key].discrete is not None:
            Kd = getattr(dd, REGISTRY[key].discrete).K
            lines.append(_row([f"{CONTROLLERS[key]} (z)", *(f"{k:.4f}" for k in Kd)]))
    if dd is not None:
        law = "u[k] = −K [x[k], u[k−d] … u[k−1]]" if extra else "u[k] = −K x[k]"
        lines += [
            "",
            f"(z): discrete design at T_fb = {dd.ts * 1e3:g} ms (ZOH), for d = {dd.delay} samples of "
            f"delay, {law}. The simulation uses the **{'discrete' if discrete else 'continuous'}** gains.",
        ]
    pid = designs.pid
    su = designs.swingup
    lines += [
        "",
        f"**PID** (T = {pid.ts:.4f} s): "
        f"C1(z) = {pid.Ki:.4f} (z − {pid.za:.4f})(z − {pid.zb:.4f}) / (z (z − 1)) on α,"
        f" C2(z) = {pid.Ko:.4f} (z − {pid.zc:.4f}) / z on θ",
        "",
        f"**Swing-up PD**: Kp = {su.Kp:.4f} V/rad, Kd = {su.Kd:.4f} V s/rad (ωn = {su.wn:.4f} rad/s)",
    ]
    return "\n".join(lines)


def poles_markdown(designs: Designs) -> str:
    """Closed-loop poles of each design (s-plane for FSF/LQR, z-plane for PID)."""
    pid = designs.pid
    radius = float(np.max(np.abs(pid.closed_loop_poles)))
    stability = getattr(pid, "stability", "stable" if pid.stable else "unstable")
    stable = {"stable": "stable", "marginal": "marginally stable: a pole on |z| = 1"}.get(
        stability, "**unstable**"
    )
    lines = ["**Closed-loop poles**", ""]
    for key in STATE_FEEDBACK:
        lines.append(f"- {CONTROLLERS[key]} (s): {_pole_list(getattr(designs, REGISTRY[key].design).poles)}")
    lines.append(f"- PID (z): {_pole_list(pid.closed_loop_poles)}  (max |z| = {radius:.4f}, {stable})")
    return "\n".join(lines)


def table_markdown(tables: Mapping[str, Table1]) -> str:
    """The paper's Table 1 (α response) per controller, simulated beside printed."""
    lines = [
        _row(["α response", "rise [s]", "settling [s]", "overshoot [%]", "ss error [°]", "peak V"]),
        _row(["---"] * 6),
    ]
    for key, name in CONTROLLERS.items():
        paper = PAPER_TABLE1.get(key, {})
        paper_row = _row(
            [
                f"{name} (paper)",
                str(paper.get("rise_time", "—")),
                str(paper.get("settling_time", "—")),
                str(paper.get("overshoot", "—")),
                str(paper.get("ss_error", "—")),
                "—",
            ]
        )
        if key in tables:
            a = tables[key].alpha
            lines.append(
                _row(
                    [
                        f"**{name}** (sim)",
                        _fmt(a.rise_time),
                        _fmt(a.settling_time),
                        _fmt(a.overshoot, 1),
                        _fmt(a.ss_error, 4),
                        _fmt(tables[key].peak_voltage, 2),
                    ]
                )
            )
        lines.append(paper_row)
    lines += [
        "",
        "Simulated rows: this run's balance phase; paper rows as printed (its initial state is not stated).",
    ]
    return "\n".join(lines)


def status_markdown(error: str | None, results: Results | None, note: str = "") -> str:
    """The status line: an error (last good results kept) or how each run ended."""
    if error:
        return f"✖ **{error}**  \nShowing the last good results."
    if results is None:
        return "computing…"
    parts = []
    for key, run in results.runs.items():
        icon = "✔" if run.status == "ok" and run.balanced else "⚠"
        parts.append(f"{icon} {CONTROLLERS[key]}: {run.message}")
    parts += [f"⚠ {text}" for key, text in results.problems.items() if key not in results.runs]
    text = "  \n".join(parts) if parts else "No controller selected."
    return text + (f"  \n{note}" if note else "")
