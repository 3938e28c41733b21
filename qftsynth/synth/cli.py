"""``qftsynth synth PROBLEM``: synthesise, certify, and write design.json, figures and a report.

Exit codes (through :func:`qftsynth.cli.main`): 0 feasible (certified), 1 infeasible (with a
diagnosis), 2 bad input, 3 solver failure.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .._io import atomic_write_json
from ..design import save_design
from ..errors import InfeasibleError, SolverError

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``synth`` subcommand."""
    p = subparsers.add_parser(
        "synth", help="synthesise a certified controller (and prefilter) for a problem",
        description="Synthesise the controller (and prefilter) of the stated structure that "
                    "meets every spec of PROBLEM and is best by its objective; certify it with "
                    "the dense checker. Exit 0 feasible, 1 infeasible (with a diagnosis), "
                    "2 bad input, 3 solver failure.")
    p.add_argument("problem", help="problem file (TOML, qftsynth-problem/1)")
    p.add_argument("--out", help="write design.json, certificate, figures and report into DIR")
    p.add_argument("--seed", type=int, help="seed of the multi-starts (default: the problem's)")
    p.add_argument("--backend", choices=("auto", "convex", "nlp"),
                   help="optimisation backend (default: the problem's, else auto)")
    p.add_argument("--time-limit", type=float, dest="time_limit",
                   help="wall-clock budget in seconds")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    from ..cli import add_parallel_arguments

    add_parallel_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Entry point of ``qftsynth synth``."""
    from ..problem import load_problem
    from .diagnosis import diagnosis_text
    from .driver import run_synthesis
    from .report import synthesis_markdown, synthesis_section

    problem = load_problem(args.problem)
    try:
        from ..cli import executor_from_args

        result = run_synthesis(problem, backend=args.backend, seed=args.seed,
                               time_limit=args.time_limit, executor=executor_from_args(args))
    except InfeasibleError as err:
        diag = err.diagnosis
        data = diag.to_json() if hasattr(diag, "to_json") else {"diagnosis": str(diag)}
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            atomic_write_json(Path(args.out) / "diagnosis.json", data)
        if args.json:
            print(json.dumps({"status": "infeasible", "problem": problem.name, **data},
                             sort_keys=True))
        else:
            print(f"problem {problem.name}: INFEASIBLE")
            print(diagnosis_text(diag))
        return 1
    except SolverError as err:
        best = err.best
        if args.out and best is not None and hasattr(best, "to_json"):
            # the best candidate is kept, clearly marked: status "failed", never design.json
            from dataclasses import replace

            save_design(replace(best, status="failed"),
                        Path(args.out) / "failed_candidate.json")
        if args.json:
            print(json.dumps({"status": "failed", "problem": problem.name,
                              "message": str(err), "tried": err.tried}, sort_keys=True))
            return 3
        raise
    design = result.design
    if args.out:
        out = Path(args.out)
        try:
            from ..report import write_check_outputs
        except ImportError:  # the report writer is optional for synthesis
            write_check_outputs = None
        if write_check_outputs is not None:
            write_check_outputs(out, problem, design, result.certificate,
                                title=f"qftsynth synth: {problem.name}",
                                extra_sections=(synthesis_section(problem, result),))
        else:
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(out / "certificate.json", result.certificate.to_json())
            (out / "synthesis.md").write_text(synthesis_markdown(problem, result))
        save_design(design, out / "design.json")
    summary = _summary(problem, result)
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        _print_summary(summary, args.out)
    return 0


def _summary(problem, result) -> dict:
    d = result.design
    syn = d.parameters.get("synthesis", {})
    return {"status": d.status, "problem": problem.name, "backend": result.backend,
            "objective": problem.objective, "objectives": syn.get("objectives", {}),
            "controller": d.controller.to_json(),
            "prefilter": d.prefilter.to_json() if d.prefilter else None,
            "parameters": {k: v for k, v in d.parameters.items() if k != "synthesis"},
            "at_bounds": syn.get("at_bounds", []),
            "time_s": round(result.elapsed, 3), "rounds": result.rounds,
            "iterations": result.iterations, "checks": result.checks,
            "certificate": {k: result.certificate.to_json()[k]
                            for k in ("status", "stable", "plants_checked",
                                      "frequencies_checked")},
            "specs": [{"name": r.name, "worst_excess_db": r.worst_excess_db,
                       "at_omega": r.at_omega, "met": r.met}
                      for r in result.certificate.specs]}


def _print_summary(s: dict, out) -> None:
    o = s["objectives"]
    print(f"problem {s['problem']}: {s['status'].upper()} (certified by the checker: "
          f"{s['certificate']['plants_checked']} plants x "
          f"{s['certificate']['frequencies_checked']} frequencies)")
    print(f"  backend {s['backend']}, {s['time_s']:.2f} s, {s['rounds']} exchange rounds, "
          f"{s['iterations']} iterations, {s['checks']} checks")
    print(f"  high-frequency gain {o.get('hf_gain_db', float('nan')):.2f} dB, low-frequency "
          f"gain {o.get('lf_gain_db', float('nan')):.2f} dB at {o.get('lf_omega_rad_s')} rad/s, "
          f"crossover {o.get('crossover_rad_s') or float('nan'):.4g} rad/s")
    for name, vals in s["parameters"].items():
        if isinstance(vals, dict):
            print(f"  {name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in vals.items()))
        elif isinstance(vals, (int, float)):
            print(f"  {name} = {vals:.6g}")
    for r in s["specs"]:
        print(f"  {r['name']}: worst excess {r['worst_excess_db']:.4f} dB at "
              f"{r['at_omega']:.4g} rad/s")
    if s.get("at_bounds"):
        print(f"  note: at the edge of their ranges (degenerate optimum?): "
              f"{', '.join(s['at_bounds'])}")
    if out:
        print(f"  wrote {Path(out) / 'design.json'} and the report")
    sys.stdout.flush()
