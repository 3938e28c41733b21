"""``qftsynth synth PROBLEM``: synthesise, certify, and write design.json, figures and a report.

Exit codes (through :func:`qftsynth.cli.main`): 0 feasible (certified), 1 infeasible (with a
proof), 2 bad input, 3 not found or solver failure (with what was tried).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .._io import OutputFolder, atomic_write_json, remove_stale_verdicts
from ..design import save_design
from ..errors import InfeasibleError, InputError, NotFoundError, SolverError
from ..status import Status
from ..synth.driver import STOP_TEXT

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``synth`` subcommand."""
    from .common import positive_seconds

    p = subparsers.add_parser(
        "synth",
        help="synthesise a certified controller (and prefilter) for a problem",
        description="Synthesise the controller (and prefilter) of the stated structure that "
        "meets every spec of PROBLEM and is best by its objective; certify it with "
        "the dense checker. Exit 0 feasible, 1 infeasible (with a proof), "
        "2 bad input, 3 not found or solver failure.",
    )
    p.add_argument(
        "problem",
        help="problem file (TOML, qftsynth-problem/1, or a cascade file, qftsynth-cascade/1)",
    )
    p.add_argument("--out", help="write design.json, certificate, figures and report into DIR")
    p.add_argument("--seed", type=int, help="seed of the multi-starts (default: the problem's)")
    p.add_argument(
        "--backend",
        choices=("auto", "convex", "nlp", "cvxpy"),
        help="optimisation backend (default: the problem's, else auto); cvxpy "
        "poses the convex backend's cone steps with cvxpy",
    )
    p.add_argument(
        "--conic",
        metavar="SOLVER",
        help="conic solver of the cvxpy backend (CLARABEL, SCS, ECOS, ...; "
        "default: the problem's [solver] conic, else CLARABEL); with the auto "
        "backend it selects the cvxpy backend",
    )
    p.add_argument(
        "--time-limit",
        type=positive_seconds,
        dest="time_limit",
        help="wall-clock budget in seconds",
    )
    p.add_argument(
        "--max-order",
        type=int,
        dest="max_order",
        choices=range(0, 4),
        metavar="N",
        help="search the controller order (0-3) instead of the "
        "problem's structure, with its gain and frequency ranges (same as "
        'structure = "auto")',
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--sweep",
        metavar="SPEC=VALUES",
        help="trade-off front: one synthesis per bound of SPEC (its name, kind or "
        "index; VALUES lo:hi:n log-spaced or a comma list), plus the problem's own "
        "bound; writes sweep.json, front.png and a report into --out",
    )
    p.add_argument(
        "--mark",
        action="append",
        default=[],
        metavar="DESIGN",
        help="with --sweep: a design file to place on the front figure "
        "(repeatable; e.g. the hand design, a legacy controller)",
    )
    from .common import add_parallel_arguments

    add_parallel_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Entry point of ``qftsynth synth``."""
    from ..cascade.problem import is_cascade_file
    from ..problem import load_problem
    from ..synth.diagnosis import not_found_heading, not_found_text
    from ..synth.driver import run_synthesis
    from ..synth.report import synthesis_markdown, synthesis_section

    if is_cascade_file(args.problem):
        from .cascade import run_synth

        return run_synth(args)
    problem = load_problem(args.problem)
    if getattr(args, "conic", None):
        from dataclasses import replace

        # validated as the problem file's key would be, and named as what the user typed
        try:
            problem = replace(problem, solver=replace(problem.solver, conic=args.conic))
        except InputError as err:
            raise InputError(err.reason, key="--conic") from None
        backend = args.backend or problem.solver.backend
        if backend == "auto":
            args.backend = "cvxpy"  # a conic solver is asked for: the cvxpy backend
        elif backend != "cvxpy":
            raise InputError(f"--conic applies to the cvxpy backend, not {backend!r}", key="conic")
    if args.max_order is not None:
        problem = _with_order_search(problem, args.max_order)
    if args.sweep:
        return _run_sweep(args, problem)
    try:
        from .common import executor_from_args

        result = run_synthesis(
            problem,
            backend=args.backend,
            seed=args.seed,
            time_limit=args.time_limit,
            executor=executor_from_args(args),
        )
    except InfeasibleError as err:
        from .common import report_infeasible

        return report_infeasible(
            args, problem.name, err, heading=f"problem {problem.name}: INFEASIBLE (proved)"
        )
    except NotFoundError as err:
        _write_failed(
            args.out,
            err.best,
            {
                "status": "not_found",
                "problem": problem.name,
                "message": str(err),
                "tried": err.tried,
                **err.report.to_json(),
            },
        )
        if args.json:
            print(
                json.dumps(
                    {
                        "status": "not_found",
                        "problem": problem.name,
                        "message": str(err),
                        "tried": err.tried,
                        **err.report.to_json(),
                    },
                    sort_keys=True,
                    default=str,
                )
            )
        else:
            print(f"problem {problem.name}: NOT FOUND ({not_found_heading(err)})")
            print(not_found_text(err))
        return 3
    except SolverError as err:
        _write_failed(args.out, err.best, None)
        if args.json:
            print(
                json.dumps(
                    {
                        "status": "failed",
                        "problem": problem.name,
                        "message": str(err),
                        "tried": err.tried,
                    },
                    sort_keys=True,
                )
            )
            return 3
        raise
    design = result.design
    if args.out:
        out = Path(args.out)
        try:
            from ..viz.report import write_check_outputs
        except ImportError:  # the report writer is optional for synthesis
            have_report = False
        else:
            have_report = True
        if have_report:
            write_check_outputs(
                out,
                problem,
                design,
                result.certificate,
                title=f"qftsynth synth: {problem.name}",
                extra_sections=(synthesis_section(problem, result),),
            )
        else:
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(out / "certificate.json", result.certificate.to_json())
            (out / "synthesis.md").write_text(synthesis_markdown(problem, result))
        save_design(design, out / "design.json")
        remove_stale_verdicts(out, {"design.json", "certificate.json", "report.md", "report.html"})
    summary = _summary(problem, result)
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        _print_summary(summary, args.out)
    return 0


def _run_sweep(args: argparse.Namespace, problem) -> int:
    """``--sweep``: the certified front (:mod:`qftsynth.synth.sweep`); exit 0 when at least
    one point is certified, 3 otherwise."""
    from ..design import load_design
    from ..synth.sweep import parse_sweep, run_sweep, sweep_rows
    from ..viz.sweep import write_sweep_report
    from .common import executor_from_args

    j, values = parse_sweep(problem, args.sweep)
    marks = [load_design(m) for m in args.mark]
    res = run_sweep(
        problem,
        j,
        values,
        seed=args.seed,
        time_limit=args.time_limit,
        marks=marks,
        executor=executor_from_args(args),
    )
    if args.out:
        write_sweep_report(res, args.out)
    if args.json:
        print(json.dumps(res.to_json(), sort_keys=True))
    else:
        h, rows = sweep_rows(res)
        print(f"problem {problem.name}: sweep of {res.spec_name}")
        for r in rows:
            print("  " + " | ".join(r[:5]))
    return 0 if any(p.status == "feasible" for p in res.points) else 3


def _with_order_search(problem, max_order: int):
    """The problem with its controller replaced by an order search over the ranges of its
    structure's gain and its other positive parameters (``--max-order``)."""
    from dataclasses import replace

    from ..errors import InputError
    from ..synth.orders import OrderSearch

    if problem.order_search is not None:
        return replace(problem, order_search=replace(problem.order_search, max_order=max_order))
    st = problem.controller
    if st is None:
        raise InputError("--max-order needs a [controller] table", key="controller")
    from ..structures import gain_parameter

    g = gain_parameter(st, st.free_parameters)
    rest = [st.ranges[n] for n in st.free_parameters if n != g and st.ranges[n][0] > 0]
    if g is None or not rest:
        raise InputError(
            "--max-order needs a structure with a gain and positive zero/pole "
            "ranges to take the search ranges from",
            key="controller.structure",
        )
    freq = (min(r[0] for r in rest), max(r[1] for r in rest))
    return replace(
        problem, controller=None, order_search=OrderSearch(st.ranges[g], freq, max_order)
    )


def _write_failed(out, best, report: dict | None) -> None:
    """The best candidate, clearly marked (status ``failed``, never design.json), and the
    not-found report; an earlier run's verdict files leave the folder."""
    if not out:
        return
    from dataclasses import replace

    written = set()
    with OutputFolder(out) as tmp:
        if best is not None and hasattr(best, "to_json"):
            save_design(replace(best, status=Status.FAILED), tmp / "failed_candidate.json")
            written.add("failed_candidate.json")
        if report is not None:
            atomic_write_json(tmp / "not_found.json", report)
            written.add("not_found.json")
    remove_stale_verdicts(out, written)


def _summary(problem, result) -> dict:
    d = result.design
    objectives = result.objectives.to_json() if result.objectives is not None else {}
    return {
        "status": d.status,
        "problem": problem.name,
        "backend": result.backend,
        "objective": problem.objective,
        "objectives": objectives,
        "controller": d.controller.to_json(),
        "prefilter": d.prefilter.to_json() if d.prefilter else None,
        "parameters": {k: v for k, v in d.parameters.items() if k != "synthesis"},
        "at_bounds": list(result.at_bounds),
        "warnings": list(result.warnings),
        "time_limited": result.time_limited,
        "starts": result.starts.to_json() if result.starts is not None else {},
        "lower_bound": d.parameters.get("synthesis", {}).get("lower_bound"),
        "order_search": list(result.order_search),
        "time_s": round(result.elapsed, 3),
        "rounds": result.rounds,
        "iterations": result.iterations,
        "checks": result.checks,
        "certificate": {
            k: v
            for k, v in result.certificate.to_json().items()
            if k
            in (
                "status",
                "stable",
                "plants_checked",
                "frequencies_checked",
                "stability_proved",
                "stability_caveat",
            )
        },
        "specs": [
            {
                "name": r.name,
                "worst_excess_db": r.worst_excess_db,
                "at_omega": r.at_omega,
                "at_plant": r.at_plant,
                "met": r.met,
            }
            # margin specs: the excess in their own unit too
            | (
                {"value": _finite(r.value), "excess": _finite(r.excess), "unit": r.unit}
                if r.unit
                else {}
            )
            # time-domain specs: when the peak happened (they have no frequency)
            | (
                {"at_time": _finite(r.at_time)}
                if not math.isnan(getattr(r, "at_time", math.nan))
                else {}
            )
            for r in result.certificate.specs
        ],
    }


def _finite(x: float) -> float | None:
    """``x``, or None where JSON has no number (NaN, ±inf)."""
    return float(x) if math.isfinite(x) else None


def _print_summary(s: dict, out) -> None:
    o = s["objectives"]
    caveat = "stability_caveat" in s["certificate"]
    n = s["certificate"]["plants_checked"]
    print(
        f"problem {s['problem']}: {s['status'].upper()} (certified by the checker: "
        f"{n} plant{'' if n == 1 else 's'} x "
        f"{s['certificate']['frequencies_checked']} frequencies"
        + ("; closed-loop stability not proved, see below)" if caveat else ")")
    )
    if caveat:
        # measured plants: the verdict is not a stability proof, and says so
        print(
            f"  {s['status'].upper()} only as far as the data go: "
            f"{s['certificate']['stability_caveat']}"
        )
    print(
        f"  backend {s['backend']}, {s['time_s']:.2f} s, {s['rounds']} exchange rounds, "
        f"{s['iterations']} iterations, {s['checks']} checks"
    )
    print(
        f"  high-frequency gain {o.get('hf_gain_db', float('nan')):.2f} dB, low-frequency "
        f"gain {o.get('lf_gain_db', float('nan')):.2f} dB at "
        f"{_frequency_text(o.get('lf_omega_rad_s'))} rad/s, "
        f"crossover {o.get('crossover_rad_s') or float('nan'):.4g} rad/s"
    )
    for name, vals in s["parameters"].items():
        if name == "w_plane_dt":
            # not a tuned value: how the parameters above map to the design in z
            print(
                f"  (parameters of the w-plane structure; C(z) and F(z) by Tustin's map at "
                f"dt = {vals:g} s)"
            )
        elif isinstance(vals, dict):
            print(f"  {name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in vals.items()))
        elif isinstance(vals, (int, float)):
            print(f"  {name} = {vals:.6g}")
    for r in s["specs"]:
        # a phase margin or a crossover also in its own unit (its dB figure is a ratio)
        own = (
            f" ({r['excess']:+.4g}{'°' if r['unit'] == 'deg' else ' rad/s'})"
            if r.get("unit") in ("deg", "rad/s") and isinstance(r.get("excess"), (int, float))
            else ""
        )
        where = (
            f"{r['at_omega']:.4g} rad/s"
            if "at_time" not in r
            else "t → ∞ (its final value)"
            if r["at_time"] is None
            else f"t = {r['at_time']:.4g} s"
        )
        print(
            f"  {r['name']}: worst excess {r['worst_excess_db']:+.4f} dB{own} at "
            f"{where}" + (f", {r['at_plant']}" if r.get("at_plant") else "")
        )
    if s.get("order_search"):
        print("  order search (lowest certified order wins):")
        for r in s["order_search"]:
            hf = f"{r['hf_gain_db']:.2f} dB" if "hf_gain_db" in r else r.get("reason", "")
            print(
                f"    order {r['order']} {r['structure']:<45} {r['status']:<10} "
                f"{r['time_s']:6.1f} s  {hf}"
            )
    for w in s.get("warnings", []):
        print(f"  warning: {w}")
    if s.get("time_limited"):
        if (s.get("starts") or {}).get("stop") in (None, "time_limit"):
            print(
                "  note: the time limit stopped the search; a longer --time-limit may find a "
                "better design (the same seed then gives the same design only without it)"
            )
        else:
            # the multistart ended on its own rule; the clock still cut a stage or the last
            # check (never cut short) ran past the limit
            print(
                "  note: the run reached the time limit before its multistart ended on its "
                "own rule (below): a stage may have been cut short or the last check ran past "
                "the limit, so the same seed gives the same design only without a binding "
                "limit"
            )
    if s.get("starts"):
        st = s["starts"]
        if "best" in st:
            print(
                f"  starts: {st['certified_starts']} certified of {st['attempts']} "
                f"attempts, objective spread {st['spread']:.3g} (natural-log units)"
                + (f"; {STOP_TEXT[st['stop']]}" if st.get("stop") in STOP_TEXT else "")
            )
    lb = s.get("lower_bound")
    if lb:
        if lb.get("excludes_structure"):
            print("  lower bound: every box of the structure excluded")
        elif lb.get("value_db") is None:
            # (JSON has no -inf) the open boxes reach a zero HF gain: the ranges allow it
            print(
                f"  lower bound: none (the HF gain is not bounded below within the ranges "
                f"on the magnitude specs; {lb['boxes']} boxes)"
            )
        else:
            print(
                f"  lower bound: no design of this structure below {lb['value_db']:.2f} dB "
                f"HF gain (branch and bound on the magnitude specs, {lb['boxes']} boxes; "
                f"gap {lb['gap_db']:.2f} dB)"
            )
    if s.get("at_bounds"):
        print(
            f"  note: at the edge of their ranges (degenerate optimum?): "
            f"{', '.join(s['at_bounds'])}"
        )
    if out:
        print(f"  wrote {Path(out) / 'design.json'} and the report")
    sys.stdout.flush()


def _frequency_text(omega) -> str:
    """A frequency of the report in four significant digits (``nan`` when absent)."""
    return f"{omega:.4g}" if isinstance(omega, (int, float)) else "nan"
