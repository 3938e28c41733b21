"""``qftsynth compare PROBLEM DESIGN...``: designs side by side (:mod:`qftsynth.compare`)."""

from __future__ import annotations

import argparse
import json

from .common import print_table

__all__ = ["add_parser"]


def _cmd_compare_mimo(args: argparse.Namespace) -> int:
    """A MIMO problem: every design on the MIMO checker, HF gains, the plant set's RGA
    (:mod:`qftsynth.mimo.compare`).  Every design is read before anything is computed."""
    from ..mimo.compare import (
        load_compare_design,
        mimo_compare_json,
        mimo_excess_rows,
        rga_rows,
        run_mimo_compare,
        write_mimo_compare_report,
    )
    from ..mimo.problem import load_mimo

    problem = load_mimo(args.problem)
    designs = [load_compare_design(p, problem) for p in args.designs]
    res = run_mimo_compare(
        problem, designs, seed=args.seed, addons=() if args.no_simulations else None
    )
    figures = write_mimo_compare_report(res, args.out) if args.out else []
    if args.json:
        print(
            json.dumps(
                mimo_compare_json(res)
                | ({"figures": [str(f) for f in figures]} if args.out else {})
            )
        )
        return 0
    print(
        f"MIMO problem {problem.name} ({problem.size}×{problem.size}); "
        "the same MIMO check for every design"
    )
    h, r = mimo_excess_rows(res)
    print_table(h, r)
    print()
    print("relative gain array of the plant set, R = P ⊗ (P⁻¹)ᵀ at s = jω")
    h, r = rga_rows(res)
    print_table(h, r)
    for extra in res.extras:
        print()
        print(f"{extra.title} ({extra.summary()})")
        h, r = extra.table_rows()
        print_table(h, r)
    if args.out:
        for f in figures:
            print(f"wrote {f}")
        print(f"report in {args.out}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from ..compare import compare_json, excess_rows, run_compare, write_compare_report
    from ..design import load_design
    from ..mimo.problem import is_mimo_file
    from ..problem import load_problem

    if is_mimo_file(args.problem):
        return _cmd_compare_mimo(args)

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
        "loop next to the discrete ones. On a MIMO problem (qftsynth-mimo/1) every "
        "design is checked by the MIMO checker (per-element worst excess, stability of "
        "the full loop), with each channel's HF gain and the plant set's relative gain "
        "array; a DESIGN is then a MIMO design file or one SISO design per channel "
        "joined by commas (az.json,el.json), closed together as a diagonal controller.",
    )
    p.add_argument("problem", help="problem file (TOML; SISO or MIMO)")
    p.add_argument(
        "designs",
        nargs="+",
        metavar="DESIGN",
        help="design files (JSON); for a MIMO problem a MIMO design or SISO designs "
        "joined by commas, one per channel",
    )
    p.add_argument("--out", help="write report.md, report.html, figures and compare.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=int, default=0, help="seed of the wind noise (default 0)")
    p.add_argument(
        "--no-simulations",
        action="store_true",
        help="the checker comparison only, no add-on (e.g. GBT) simulations",
    )
    p.set_defaults(func=_cmd_compare)
