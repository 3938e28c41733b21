"""``qftsynth compare PROBLEM DESIGN...``: designs side by side (:mod:`qftsynth.compare`)."""

from __future__ import annotations

import argparse
import json

from .common import print_table

__all__ = ["add_parser"]


def _cmd_compare(args: argparse.Namespace) -> int:
    from ..compare import compare_json, excess_rows, run_compare, write_compare_report
    from ..design import load_design
    from ..problem import load_problem

    problem = load_problem(args.problem)
    designs = [load_design(p) for p in args.designs]
    res = run_compare(problem, designs, seed=args.seed, addons=() if args.no_simulations else None)
    if args.out:
        write_compare_report(res, args.out)
    if args.json:
        print(json.dumps(compare_json(res)))
        return 0
    print(f"problem {problem.name}; reference {res.reference}")
    h, r = excess_rows(res)
    print_table(h, r)
    for extra in res.extras:
        print()
        print(f"{extra.title} ({extra.summary()})")
        h, r = extra.table_rows()
        print_table(h, r)
    if args.out:
        print(f"report in {args.out}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``qftsynth compare PROBLEM DESIGN... [--out DIR] [--json] [--seed N]``."""
    p = subparsers.add_parser(
        "compare",
        help="compare designs: checker excess per spec (and GBT simulations)",
        description="Check every DESIGN against PROBLEM (same dense check) and tabulate the "
        "worst excess per spec. For a GBT problem (name gbt_az... / gbt_el...) "
        "every design is also simulated on the GBT surrogate at 5/30/60/90 deg "
        "elevation: step, track-joint torque and wind torque (3.22). Percentage "
        "changes are against the design whose name contains 'legacy' (else the "
        "last one). On a sampled-data problem ([controller] dt) continuous "
        "designs are discretised by Tustin at that Ts and checked on the sampled "
        "loop next to the discrete ones.",
    )
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("designs", nargs="+", metavar="DESIGN", help="design files (JSON)")
    p.add_argument("--out", help="write report.md, report.html, figures and compare.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=int, default=0, help="seed of the wind noise (default 0)")
    p.add_argument(
        "--no-simulations",
        action="store_true",
        help="the checker comparison only, no add-on (e.g. GBT) simulations",
    )
    p.set_defaults(func=_cmd_compare)
