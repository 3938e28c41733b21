"""``qftsynth check PROBLEM DESIGN``: certify a design with the independent checker."""

from __future__ import annotations

import argparse
import json
import sys

from .common import add_parallel_arguments, executor_from_args, print_table

__all__ = ["add_parser"]


def _cmd_check(args: argparse.Namespace) -> int:
    from ..cascade.problem import is_cascade_file
    from ..check import check_design
    from ..design import load_design
    from ..problem import load_problem
    from ..viz.report import (
        REALISABILITY_HEADER,
        REALISABILITY_TITLE,
        certificate_table,
        realisability_table,
        write_check_outputs,
    )

    if is_cascade_file(args.problem):
        from .cascade import run_check

        return run_check(args)
    from ..mimo.problem import is_mimo_file

    if is_mimo_file(args.problem):
        from ..mimo.cli import run_check as run_mimo_check

        return run_mimo_check(args)
    problem = load_problem(args.problem)
    design = load_design(args.design)
    if design.problem and design.problem != problem.name:
        print(
            f"note: design was made for problem {design.problem!r}, checking against "
            f"{problem.name!r}",
            file=sys.stderr,
        )
    cert = check_design(
        problem,
        design,
        points=args.points,
        plants=args.plants,
        seed=args.seed,
        executor=executor_from_args(args),
    )
    if args.out:
        write_check_outputs(args.out, problem, design, cert)
    if args.json:
        out = cert.to_json()
        print(
            json.dumps(
                {
                    k: out[k]
                    for k in (
                        "status",
                        "stable",
                        "unstable_plants",
                        "plants_checked",
                        "frequencies_checked",
                    )
                }
                | {
                    "specs": [
                        {k: s[k] for k in ("kind", "worst_excess_db", "at_omega", "at_plant")}
                        | {"name": s["name"], "met": s["met"]}
                        | ({"note": s["note"]} if "note" in s else {})
                        # margin specs: the excess in their own unit too
                        | {k: s[k] for k in ("value", "excess", "unit") if k in s}
                        # time-domain specs: when the peak happened
                        | ({"at_time": s["at_time"]} if "at_time" in s else {})
                        for s in out["specs"]
                    ]
                }
                | (
                    {"prefilter_realisability": out["prefilter_realisability"]}
                    if "prefilter_realisability" in out
                    else {}
                )
                # measured plants: what the stability verdict does not prove
                | {k: out[k] for k in ("stability_proved", "stability_caveat") if k in out}
            )
        )
    else:
        print(f"problem {problem.name}  design {design.name or args.design}")
        plants = "1 plant" if cert.plants_checked == 1 else f"{cert.plants_checked} plants"
        print(
            f"checked {plants} x {cert.frequencies_checked} frequencies "
            f"({cert.omega_range[0]:.3g}..{cert.omega_range[1]:.3g} rad/s, seed {cert.seed})"
        )
        print_table(
            ["spec", "worst excess dB", "at omega rad/s", "at plant", "verdict"],
            certificate_table(cert),
        )
        if cert.prefilter_realisability:
            print(REALISABILITY_TITLE)
            print_table(REALISABILITY_HEADER, realisability_table(cert))
        for n in cert.notes:
            print(f"note: {n}")
        # the verdict carries the stability caveat of measured plants (Certificate.verdict)
        print(f"status: {cert.verdict}" + (f"  (report in {args.out})" if args.out else ""))
    return 0 if cert.passed else 1


def add_parser(subparsers) -> None:
    """Register ``qftsynth check PROBLEM DESIGN [--out DIR] [--json] ...``."""
    p = subparsers.add_parser(
        "check",
        help="certify a design against a problem on a dense check",
        description="Check DESIGN against every spec of PROBLEM on a dense frequency grid and "
        "plant sample, with closed-loop stability of every sampled plant. "
        "Exit 0 pass, 1 fail.",
    )
    p.add_argument(
        "problem",
        help="problem file (TOML, qftsynth-problem/1, or a cascade "
        "file, qftsynth-cascade/1, or a MIMO file, qftsynth-mimo/1)",
    )
    p.add_argument(
        "design",
        help="design file (JSON, qftsynth-design/1, or qftsynth-cascade-design/1 for a cascade)",
    )
    p.add_argument("--out", help="write certificate.json, figures and report into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--points", type=int, help="frequencies of the dense grid")
    p.add_argument("--plants", type=int, help="random plant members checked")
    p.add_argument("--seed", type=int, help="seed of the checker's plant sample")
    add_parallel_arguments(p)
    p.set_defaults(func=_cmd_check)
