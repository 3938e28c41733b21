"""``qftsynth synth`` and ``qftsynth check`` on a cascade file (``qftsynth-cascade/1``).

Same exit codes as for a single loop: 0 certified, 1 infeasible (inner loop proved), 2 bad
input, 3 not found.  ``--out DIR`` gets ``design.json`` (both controllers),
``certificate.json`` (the cascade certificate), ``step.png`` (the complete two-loop system's
step responses) and one report folder per loop, ``inner/`` and ``outer/``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .._io import OutputFolder, atomic_write_json, remove_stale_verdicts, save_figure
from ..cascade.check import CascadeCertificate, CascadeDesign, check_cascade, load_cascade_design
from ..cascade.problem import CascadeProblem, load_cascade
from ..errors import InputError

__all__ = ["run_synth", "run_check"]

#: what a certified cascade writes besides design.json and certificate.json
_OUTPUTS = ("step.png", "inner", "outer")


def run_synth(args: argparse.Namespace) -> int:
    """``qftsynth synth CASCADE``."""
    from ..cascade.synth import synthesize_cascade
    from ..errors import InfeasibleError, NotFoundError, SolverError
    from ..synth.diagnosis import not_found_text
    from .common import executor_from_args, report_infeasible

    for flag, value in (
        ("--sweep", args.sweep),
        ("--max-order", args.max_order),
        ("--mark", args.mark),
    ):
        if value:
            raise InputError(f"{flag} is not available for a cascade file", file=args.problem)
    problem = load_cascade(args.problem)
    try:
        res = synthesize_cascade(
            problem,
            backend=args.backend,
            seed=args.seed,
            time_limit=args.time_limit,
            executor=executor_from_args(args),
        )
    except InfeasibleError as err:
        return report_infeasible(
            args,
            problem.name,
            err,
            extra={"loop": "inner"},
            stale=_OUTPUTS,
            heading=f"cascade {problem.name}: INFEASIBLE (proved for the inner loop)",
        )
    except SolverError as err:
        report = err.report.to_json() if isinstance(err, NotFoundError) else {}
        if args.out:
            with OutputFolder(args.out) as tmp:
                atomic_write_json(
                    tmp / "not_found.json",
                    {
                        "status": "not_found",
                        "message": str(err),
                        "reason": getattr(err, "reason", str(err)),
                        "tried": err.tried,
                        **report,
                    },
                )
            remove_stale_verdicts(args.out, {"not_found.json"}, _OUTPUTS)
        if args.json:
            print(
                json.dumps(
                    {
                        "status": "not_found",
                        "problem": problem.name,
                        "message": str(err),
                        "reason": getattr(err, "reason", str(err)),
                        "tried": err.tried,
                        **report,
                    },
                    sort_keys=True,
                    default=str,
                )
            )
        else:
            print(f"cascade {problem.name}: NOT FOUND (infeasibility not proved)")
            print(not_found_text(err) if isinstance(err, NotFoundError) else f"  {err}")
        return 3
    if args.out:
        _write_outputs(
            args.out,
            problem,
            res.design,
            res.certificate,
            res.outer_problem,
            title=f"qftsynth synth: {problem.name}",
        )
        remove_stale_verdicts(args.out, {"design.json", "certificate.json"})
    summary = _summary(problem, res.design, res.certificate) | {
        "time_s": round(res.elapsed, 3),
        "loops": {
            "inner": {"time_s": round(res.inner.elapsed, 3), "hf_gain_db": res.inner.hf_gain_db},
            "outer": {"time_s": round(res.outer.elapsed, 3), "hf_gain_db": res.outer.hf_gain_db},
        },
        "inner_room": res.inner_room,
        "procedure": list(res.procedure),
    }
    if args.json:
        print(json.dumps(summary, sort_keys=True, default=float))
    else:
        _print(summary, args.out)
    return 0


def run_check(args: argparse.Namespace) -> int:
    """``qftsynth check CASCADE DESIGN``: exit 0 pass, 1 fail."""
    from .common import executor_from_args

    problem = load_cascade(args.problem)
    design = load_cascade_design(args.design)
    c2 = design.inner.controller
    outer = problem.outer_problem(c2.num, c2.den)
    cert = check_cascade(
        problem,
        design,
        points=args.points,
        plants=args.plants,
        seed=args.seed,
        executor=executor_from_args(args),
        outer_problem=outer,
    )
    if args.out:
        _write_outputs(
            args.out, problem, design, cert, outer, title=f"qftsynth check: {problem.name}"
        )
    summary = _summary(problem, design, cert)
    if args.json:
        print(json.dumps(summary, sort_keys=True, default=float))
    else:
        _print(summary, args.out)
    return 0 if cert.passed else 1


def _summary(problem: CascadeProblem, design: CascadeDesign, cert: CascadeCertificate) -> dict:
    def loop(c, d) -> dict:
        return {
            "controller": d.controller.to_json(),
            "prefilter": d.prefilter.to_json() if d.prefilter else None,
            "stable": c.stable,
            "plants_checked": c.plants_checked,
            "specs": [
                {
                    "name": r.name,
                    "worst_excess_db": r.worst_excess_db,
                    "at_omega": r.at_omega,
                    "met": r.met,
                }
                for r in c.specs
            ],
        }

    return {
        "problem": problem.name,
        "kind": "cascade",
        "status": "feasible" if cert.passed else "failed",
        "certificate": cert.status,
        "system": cert.system.to_json(),
        "inner": loop(cert.inner, design.inner),
        "outer": loop(cert.outer, design.outer),
    }


def _print(s: dict, out) -> None:
    print(f"cascade {s['problem']}: {s['status'].upper()} (certificate {s['certificate']})")
    if s.get("inner_room"):
        print(
            "  the outer loop was not found on the inner design of the inner loop's own "
            f"objective; inner loop re-designed with {s['inner_room']['name']} (room for "
            "the outer loop; certified on the file's inner specs)"
        )
    if "loops" in s:
        print(
            "  HF gains: "
            + ", ".join(f"{k} {v['hf_gain_db']:.2f} dB" for k, v in s["loops"].items())
        )
    for name in ("inner", "outer"):
        lp = s[name]
        print(
            f"  {name} loop: {'stable' if lp['stable'] else 'UNSTABLE'} on "
            f"{lp['plants_checked']} plants"
        )
        for r in lp["specs"]:
            print(
                f"    {r['name']}: worst excess {r['worst_excess_db']:.4f} dB at "
                f"{r['at_omega']:.4g} rad/s"
            )
    sy = s["system"]
    if sy["worst_real_part"] is None:
        print(
            f"  two-loop system ({sy['method']}): {sy['unstable_plants']} of "
            f"{sy['plants_checked']} sampled plants unstable"
        )
    else:
        print(
            f"  two-loop system ({sy['method']}): {sy['unstable_plants']} of "
            f"{sy['plants_checked']} sampled plants unstable, worst pole real part "
            f"{sy['worst_real_part']:.4g}"
        )
    if sy["note"]:
        print(f"  note: {sy['note']}")
    if out:
        print(f"  wrote {Path(out) / 'design.json'} and the reports")


def _write_outputs(
    folder,
    problem: CascadeProblem,
    design: CascadeDesign,
    cert: CascadeCertificate,
    outer,
    *,
    title: str,
) -> None:
    from ..cascade.check import save_cascade_design
    from ..viz.report import write_check_outputs

    with OutputFolder(folder) as tmp:
        write_check_outputs(
            tmp / "inner", problem.inner, design.inner, cert.inner, title=f"{title}, inner loop"
        )
        write_check_outputs(
            tmp / "outer",
            outer,
            design.outer,
            cert.outer,
            title=f"{title}, outer loop (equivalent plant)",
        )
        atomic_write_json(tmp / "certificate.json", cert.to_json())
        save_cascade_design(design, tmp / "design.json")
        save_figure(step_figure(problem, design, outer), tmp / "step.png")


def step_figure(problem: CascadeProblem, design: CascadeDesign, outer, *, members: int = 24):
    """Step responses r → y of the complete two-loop system (prefilter included) for the
    nominal and up to ``members`` plants of the design sample of ``outer`` (the outer problem
    on the equivalent plant of ``design.inner``)."""
    import control
    from matplotlib.figure import Figure

    from ..cascade.check import _member_pairs, _rational_tf
    from ..expr import parse_expression

    raw = problem.raw
    pairs = _member_pairs(raw["inner"]["plant"], raw["outer"]["plant"], outer.plant)
    pick = np.unique(np.linspace(0, len(pairs) - 1, min(members, len(pairs))).astype(int))
    c1 = control.ss(design.outer.controller.to_control())
    c2 = control.ss(design.inner.controller.to_control())
    f = design.outer.prefilter.to_control() if design.outer.prefilter else 1
    h1, h2 = (
        None if h is None else h.transfer_function() for h in (outer.sensor, problem.inner.sensor)
    )
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot(1, 1, 1)
    cache: dict = {}
    for i in pick:
        p1_text, p2_text, env = pairs[i]
        if parse_expression(p1_text).has_delay:
            continue  # the state-space interconnection needs rational blocks
        p1 = control.ss(_rational_tf(p1_text, env, cache))
        p2 = control.ss(_rational_tf(p2_text, env, cache))
        inner = control.feedback(p2 * c2, h2 if h2 is not None else 1)
        sys = control.feedback(c1 * p1 * inner, h1 if h1 is not None else 1) * f
        resp = control.step_response(sys)
        ax.plot(
            resp.time,
            np.squeeze(resp.outputs),
            lw=0.8,
            color="C0" if i else "k",
            alpha=1.0 if i == 0 else 0.5,
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("y")
    ax.set_title(f"{problem.name}: step responses of the two-loop system (black: nominal)")
    ax.grid(True, alpha=0.3)
    return fig
