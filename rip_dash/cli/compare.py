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

__all__ = [
    "add_compare_command",
    "add_weight_options",
    "cmd_compare",
    "compare_designs",
    "compare_rows",
    "stored_designs",
]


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
    add_weight_options(p, "an LQR Q diagonal; repeat for each design compared", required=True)
    add_sim_options(p, "simulation (the LQR run of each design)", omit=("--controller",))
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.set_defaults(func=cmd_compare)


def add_weight_options(p: argparse.ArgumentParser, q_help: str, *, required: bool = False) -> None:
    """The repeatable ``--q`` and ``--r`` of ``compare`` and ``report`` (parser built with
    ``conflict_handler="resolve"``, replacing the design options' single ones)."""
    add_option(
        p,
        "--q",
        metavar="Q11,Q22,Q33,Q44",
        action="append",
        required=required,
        type=numbers(4, "(Q11,Q22,Q33,Q44)"),
        help=q_help,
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


def _weights(args: argparse.Namespace) -> list[tuple[tuple[float, ...], float | None]]:
    qs, rs = list(args.q), list(args.R or [])
    if len(rs) not in (0, 1, len(qs)):
        raise UsageError(f"give one --r for all or one per --q: {len(qs)} --q and {len(rs)} --r")
    if len(rs) <= 1:
        rs = [rs[0] if rs else None] * len(qs)
    return list(zip(qs, rs, strict=True))


def compare_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    """One row per ``--q``: ``q``, ``r``, ``K``, ``poles`` and the LQR run's ``metrics``.

    Each ``--q`` is a :class:`rip_dash.results.stored.StoredDesign` (at most
    :data:`rip_dash.results.stored.MAX_STORED`), evaluated by :func:`rip_dash.results.stored.compare`.
    """
    return [
        {
            "q": list(row.stored.design.q),
            "r": row.stored.design.R,
            "K": list(row.gains["lqr"]),
            "poles": [[p.real, p.imag] for p in row.poles["lqr"]],
            "metrics": row.metrics["lqr"],
            "status": row.results.runs["lqr"].status,
        }
        for row in compare_designs(args)
    ]


def stored_designs(args: argparse.Namespace) -> tuple[Any, list[Any]]:
    """The base inputs (:func:`~rip_dash.cli.options.read_inputs`, the first ``--q`` and ``--r``
    as the design) and one :class:`rip_dash.results.stored.StoredDesign` per ``--q``, in argument order."""
    from rip_dash.results.stored import MAX_NAME, MAX_STORED, StoredDesign

    pairs = _weights(args)
    if len(pairs) > MAX_STORED:
        raise UsageError(f"at most {MAX_STORED} --q can be compared, got {len(pairs)}")
    args.q, args.R = None, None  # the base inputs; each design sets its own
    inp = read_inputs(args)
    spec = sim_spec(args, inp.sim, inp.preset)
    stored = []
    for i, (q, r) in enumerate(pairs, 1):
        design = inp.design.replace(q=q, **({} if r is None else {"R": r}))
        name = f"#{i} Q=diag({','.join(f'{x:g}' for x in q)}) R={design.R:g}"
        stored.append(StoredDesign(name[:MAX_NAME], design, spec, inp.params, inp.preset))
    args.q, args.R = pairs[0][0], pairs[0][1]
    return inp, stored


def compare_designs(args: argparse.Namespace) -> list[Any]:
    """:func:`rip_dash.results.stored.compare` of :func:`stored_designs` (the LQR run of each)."""
    from rip_dash.results.stored import compare

    _, stored = stored_designs(args)
    return compare(stored, controllers=("lqr",))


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
