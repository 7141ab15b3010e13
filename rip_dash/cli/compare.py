"""``rip-dash compare``: the LQR for several Q (and R) weightings side by side, e.g. the paper's four."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from rip_dash.cli.options import (
    UsageError,
    add_design_options,
    add_option,
    add_sim_options,
    number,
    numbers,
    read_inputs,
    sim_spec,
)

__all__ = ["add_compare_command", "cmd_compare"]


def add_compare_command(sub: Any) -> None:
    """Register ``compare`` on the subparsers ``sub``."""
    p = sub.add_parser(
        "compare",
        allow_abbrev=False,
        conflict_handler="resolve",  # --q and --r repeat here, replacing the design options' own
        help="compare LQR designs for several Q (and R) weightings",
        description="Design the LQR for each --q (with the matching --r, or one --r for all, default 1) "
        "and simulate it: gains, closed-loop poles and Table 1 metrics of each, in argument order.",
    )
    add_design_options(p)
    add_option(
        p,
        "--q",
        metavar="Q11,Q22,Q33,Q44",
        action="append",
        required=True,
        type=numbers(4, "(Q11,Q22,Q33,Q44)"),
        help="an LQR Q diagonal; repeat for each design compared",
    )
    add_option(
        p,
        "--r",
        dest="R",
        metavar="R",
        action="append",
        type=number,
        help="LQR input weight R > 0: one for all, or one per --q (default 1)",
    )
    add_sim_options(p, "simulation (the LQR run of each design)", omit=("--controller",))
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.set_defaults(func=cmd_compare)


def _weights(args: argparse.Namespace) -> list[tuple[tuple[float, ...], float | None]]:
    qs, rs = list(args.q), list(args.R or [])
    if len(rs) not in (0, 1, len(qs)):
        raise UsageError(f"give one --r for all or one per --q: {len(qs)} --q and {len(rs)} --r")
    if len(rs) <= 1:
        rs = [rs[0] if rs else None] * len(qs)
    return list(zip(qs, rs, strict=True))


def compare_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    """One row per ``--q``: ``q``, ``r``, ``K``, ``poles`` and the LQR run's ``metrics``."""
    pairs = _weights(args)
    args.q, args.R = None, None  # the base inputs; each row sets its own
    inp = read_inputs(args)
    spec = sim_spec(args, inp.sim, inp.preset).replace(controller="lqr")
    from rip_dash.design import design_all
    from rip_dash.lab.results import metric_row
    from rip_dash.metrics import table1
    from rip_dash.simulate import simulate

    rows = []
    for q, r in pairs:
        design = inp.design.replace(q=q, **({} if r is None else {"R": r}))
        designs = design_all(inp.params, design)
        run = simulate(designs, spec)
        rows.append(
            {
                "q": list(q),
                "r": design.R,
                "K": designs.lqr.K,
                "poles": [[p.real, p.imag] for p in map(complex, designs.lqr.poles)],
                "metrics": metric_row(table1(run), run),
                "status": run.status,
            }
        )
    return rows


def cmd_compare(args: argparse.Namespace) -> int:
    rows = compare_rows(args)
    from rip_dash.cli.output import fmt_value, fmt_vec, print_json

    if args.json:
        print_json(rows)
        return 0
    head = (
        f"{'q':22}{'R':>6}  {'K':44}{'theta ts [s]':>13}{'alpha ts [s]':>13}{'alpha OS [%]':>13}{'peak V':>8}"
    )
    lines = [head]
    for row in rows:
        m = row["metrics"]
        lines.append(
            f"{','.join(f'{x:g}' for x in row['q']):22}{row['r']:>6g}  {fmt_vec(row['K']):44}"
            f"{fmt_value(m['theta_settling'], '.3f'):>13}{fmt_value(m['alpha_settling'], '.3f'):>13}"
            f"{fmt_value(m['alpha_overshoot'], '.1f'):>13}{fmt_value(m['peak_V'], '.2f'):>8}"
        )
    sys.stdout.write("\n".join(lines) + "\n")
    return 0
