"""``qftsynth mimo check PROBLEM DESIGN`` and ``qftsynth mimo synth PROBLEM``.

Exit codes as everywhere: 0 check passed / design certified, 1 check failed (the table says
where), 2 bad input (``FILE: key: reason``), 3 not found.

With ``--out DIR`` both write the element figures of the bounded maps (``mimo_S.png``, …,
:mod:`qftsynth.mimo.figures`) next to ``certificate.json``, and a sequential synthesis its
loops' Nichols charts (``nichols_loop1.png``, …).  The folder is written as a whole
(:class:`qftsynth._io.OutputFolder`): a run that fails on the way leaves it as it was.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

__all__ = ["add_parser", "run_check", "run_synth"]


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else str(x)


def _drop_stale(out: Path, written: list[str], globs: tuple[str, ...]) -> None:
    """Remove the figures of an earlier run into ``out`` that this run did not write (a map
    no longer bounded, a loop of another design), so the folder shows one design only."""
    for pattern in globs:
        for old in out.glob(pattern):
            if old.name not in written and old.is_file():
                old.unlink()


def run_check(args: argparse.Namespace) -> int:
    """``qftsynth mimo check``: the per-spec, per-element worst excess and the stability of
    the full MIMO loop; exit 0 pass, 1 fail."""
    from .._io import atomic_write_json
    from ..cli.common import print_table
    from ..errors import InputError
    from .check import check_mimo
    from .design import load_mimo_design
    from .problem import load_mimo

    problem = load_mimo(args.problem)
    design = load_mimo_design(args.design)
    if design.size != problem.size:
        # the design file is what is wrong for this problem: the message names it
        raise InputError(
            f"{design.size} channels for a {problem.size}×{problem.size} plant "
            f"({args.problem}); a diagonal controller has one channel per plant "
            "input",
            file=str(args.design),
            key="controller.diagonal",
        )
    if design.problem and design.problem != problem.name:
        print(
            f"note: design was made for problem {design.problem!r}, checking against "
            f"{problem.name!r}",
            file=sys.stderr,
        )
    cert = check_mimo(problem, design, points=args.points, random=args.plants, seed=args.seed)
    figures: list[str] = []
    if args.out:
        from .._io import OutputFolder
        from .figures import write_mimo_figures

        out = Path(args.out)
        with OutputFolder(out) as tmp:
            atomic_write_json(tmp / "certificate.json", cert.to_json())
            names = [
                p.name
                for p in write_mimo_figures(
                    tmp, problem, design, certificate=cert, random=args.plants, seed=args.seed
                )
            ]
        # a check leaves a synthesis's loop charts alone: they belong to its design.json
        _drop_stale(out, names, ("mimo_*.png",))
        figures = [str(out / name) for name in names]
    if args.json:
        print(
            json.dumps(
                cert.to_json() | ({"figures": figures} if args.out else {}),
                sort_keys=True,
                default=str,
            )
        )
        return 0 if cert.passed else 1
    st = cert.stability
    print(
        f"problem {problem.name}  design {design.name or args.design}  "
        f"({problem.size}×{problem.size}, diagonal controller"
        + (", diagonal prefilter)" if design.prefilter is not None else ")")
    )
    n = cert.plants_checked
    print(
        f"checked {n} plant{'' if n == 1 else 's'} x {cert.frequencies_checked} frequencies "
        f"({cert.omega_range[0]:.3g}..{cert.omega_range[1]:.3g} rad/s, seed {cert.seed})"
    )
    rows = [
        [
            r.name,
            r.label,
            _fmt(r.worst_excess_db, ".3f"),
            _fmt(r.at_omega, ".4g"),
            r.at_plant,
            "met" if r.met else "VIOLATED",
        ]
        for r in cert.specs
    ]
    rows.append(
        [
            "closed-loop stability (MIMO, "
            + ("Nyquist)" if "Nyquist" in st.method else "state space)"),
            "-",
            "-",
            "-",
            st.at_plant,
            "met" if st.stable else f"{st.unstable_plants} UNSTABLE",
        ]
    )
    print_table(
        ["spec", "element", "worst excess dB", "at omega rad/s", "at plant", "verdict"], rows
    )
    if "Nyquist" not in st.method:
        print(f"largest closed-loop pole real part {st.worst_real_part:.4g} ({st.at_plant})")
    else:  # a generalised Nyquist count has no poles to report
        print(f"stability: {st.method}")
    for line in cert.prefilter:
        print(f"prefilter {line}")
    for ex in st.unstable_examples:
        print(f"  unstable: {ex}")
    for note in cert.notes:
        print(f"note: {note}")
    for f in figures:
        print(f"wrote {f}")
    print(f"status: {cert.verdict}" + (f"  (certificate in {args.out})" if args.out else ""))
    return 0 if cert.passed else 1


def run_synth(args: argparse.Namespace) -> int:
    """``qftsynth mimo synth``: joint and/or sequential design, certified by the MIMO
    checker; exit 0 certified, 3 not found (never 1: neither method proves infeasibility)."""
    from .._io import atomic_write_json
    from ..errors import InputError, NotFoundError
    from .problem import load_mimo
    from .synthesis import synthesize_mimo

    problem = load_mimo(args.problem)
    order = None
    if args.order:
        try:
            order = tuple(int(x) - 1 for x in args.order.split(","))
        except ValueError:
            raise InputError(
                f"must be comma-separated channel numbers, got {args.order!r}", key="--order"
            ) from None
        if sorted(order) != list(range(problem.size)):
            raise InputError(
                f"must be a permutation of the channels 1..{problem.size}, got {args.order!r}",
                key="--order",
            )
    try:
        res = synthesize_mimo(
            problem, time_limit=args.time_limit, seed=args.seed, order=order, method=args.method
        )
    except NotFoundError as err:
        if args.out:
            # the verdict in the folder, as a SISO synthesis leaves it: no design of an earlier
            # run beside it
            from .._io import OutputFolder, remove_stale_verdicts
            from .figures import FIGURE_GLOBS

            with OutputFolder(Path(args.out)) as tmp:
                atomic_write_json(
                    tmp / "not_found.json",
                    {
                        "status": "not_found",
                        "problem": problem.name,
                        "message": str(err),
                        "reason": err.reason,
                        "tried": err.tried,
                        **err.report.to_json(),
                    },
                )
            remove_stale_verdicts(args.out, {"not_found.json"})
            _drop_stale(Path(args.out), [], FIGURE_GLOBS)
        if args.json:
            print(
                json.dumps(
                    {
                        "status": "not_found",
                        "problem": problem.name,
                        "reason": err.reason,
                        "tried": err.tried,
                        "attempts": err.report.extra.get("attempts", []),
                    },
                    sort_keys=True,
                    default=str,
                )
            )
        else:
            print(
                f"mimo {problem.name}: NOT FOUND (infeasibility not proved: the sequential "
                "bounds are sufficient conditions, the joint program is local)"
            )
            print(f"  {err.reason}")
            for t in err.tried or []:
                print(f"  tried {t}")
        return 3
    cert = res.certificate
    figures: list[str] = []
    if args.out:
        from .._io import OutputFolder
        from .figures import FIGURE_GLOBS, write_mimo_figures

        out = Path(args.out)
        with OutputFolder(out) as tmp:
            atomic_write_json(tmp / "design.json", res.design.to_json() | {"status": "feasible"})
            atomic_write_json(tmp / "certificate.json", cert.to_json())
            names = [
                p.name
                for p in write_mimo_figures(tmp, problem, res.design, certificate=cert, result=res)
            ]
        _drop_stale(out, names, FIGURE_GLOBS)
        figures = [str(out / name) for name in names]
    summary = {
        "status": "feasible",
        "problem": problem.name,
        "time_s": round(res.elapsed, 3),
        "method": res.method,
        "polish": list(res.polish),
        "order": [i + 1 for i in res.order],
        "order_source": res.order_source,
        "attempts": list(res.attempts),
        "notes": list(res.notes),
        "hf_gain_db": [float(g) for g in res.hf_gains_db],
        "design": res.design.to_json(),
        "certificate": cert.to_json(),
    }
    if args.out:
        summary["figures"] = figures
    if args.json:
        print(json.dumps(summary, sort_keys=True, default=str))
        return 0
    print(
        f"mimo {problem.name}: FEASIBLE (certified on the MIMO loop) in {res.elapsed:.1f} s"
        f" by the {res.method} method"
    )
    if res.method != "joint":
        source = {
            "file": "from the file",
            "argument": "given",
            "bandwidth": "chosen: highest bandwidth first",
        }[res.order_source]
        print(f"  loop order {'-'.join(str(i + 1) for i in res.order)} ({source})")
    for a in res.attempts:
        print(f"  order {'-'.join(map(str, a['order']))} tried first: {a['reason']}")
    for rnd in res.polish:
        print(
            f"  joint polish phase {rnd['phase']}: {rnd['points']} design points, dense "
            f"worst {rnd['dense_worst_db']:.3f} dB"
            + (f", MIMO check {rnd['check']}" if rnd.get("check") else "")
        )
    if res.method == "sequential":
        # the loops' own design: each loop as the SISO engine designed it
        for k, (i, lp) in enumerate(zip(res.order, res.loops, strict=True)):
            print(f"  loop {k + 1} = channel {i + 1}: HF gain {lp.objectives.hf_gain_db:.2f} dB")
    else:
        for i, g in enumerate(res.hf_gains_db):
            print(f"  channel {i + 1}: HF gain {g:.2f} dB")
    for r in cert.specs:
        print(
            f"  {r.name} {r.label}: worst excess {r.worst_excess_db:.3f} dB at "
            f"{r.at_omega:.4g} rad/s ({r.at_plant})"
        )
    worst = cert.stability.worst_real_part
    print(
        f"  MIMO loop stable on {cert.stability.plants_checked} "
        f"plant{'s' if cert.stability.plants_checked != 1 else ''}"
        + (f", largest pole real part {worst:.4g}" if math.isfinite(worst) else " (Nyquist)")
    )
    for n in res.notes:
        print(f"  note: {n}")
    if args.out:
        print(f"  wrote {Path(args.out) / 'design.json'} and certificate.json")
        for f in figures:
            print(f"  wrote {f}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``qftsynth mimo check PROBLEM DESIGN [--json] [--out DIR] ...``."""
    from ..cli.common import positive_seconds

    p = subparsers.add_parser(
        "mimo",
        help="MIMO problems (qftsynth-mimo/1): check a diagonal design",
        description="Square MIMO loops with a diagonal controller (docs/mimo.md).",
    )
    sub = p.add_subparsers(dest="mimo_command", metavar="ACTION")
    c = sub.add_parser(
        "check",
        help="certify a diagonal MIMO design on a dense check",
        description="Check DESIGN (qftsynth-mimo-design/1) against every spec element of "
        "PROBLEM (qftsynth-mimo/1) on a dense frequency grid and plant sample, "
        "with the stability of the full MIMO loop for every sampled plant. "
        "Exit 0 pass, 1 fail, 2 bad input.",
    )
    c.add_argument("problem", help="MIMO problem file (TOML, qftsynth-mimo/1)")
    c.add_argument("design", help="MIMO design file (JSON, qftsynth-mimo-design/1)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument(
        "--out",
        help="write certificate.json and the element figures of the "
        "bounded maps (mimo_S.png, ...) into DIR",
    )
    c.add_argument("--points", type=int, help="frequencies of the dense grid")
    c.add_argument("--plants", type=int, help="random plant members checked")
    c.add_argument("--seed", type=int, help="seed of the checker's plant sample")
    c.set_defaults(func=run_check)
    s = sub.add_parser(
        "synth",
        help="synthesis of a diagonal controller (n×n), joint and/or sequential",
        description="Design the channels jointly (decentralised loops polished on the full "
        "MIMO maps) and/or one loop at a time (highest bandwidth first, or the "
        "order given, each by the SISO engine on its equivalent plants), and "
        "certify the whole loop on the MIMO checker. "
        "Exit 0 certified, 2 bad input, 3 not found.",
    )
    s.add_argument(
        "problem",
        help="MIMO problem file (TOML, qftsynth-mimo/1) with "
        "[controller] structure and [frequencies] design",
    )
    s.add_argument(
        "--out",
        help="write design.json, certificate.json, the element figures "
        "(mimo_S.png, ...) and, by the sequential method, the loops' Nichols charts "
        "(nichols_loop1.png, ...) into DIR",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument(
        "--time-limit",
        type=positive_seconds,
        default=300.0,
        help="seconds for all loops (default 300)",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the multi-starts")
    s.add_argument(
        "--order",
        help="loop order as channel numbers, e.g. 2,1,3 (default: "
        "[controller] order, else highest bandwidth first); implies the "
        "sequential method",
    )
    s.add_argument(
        "--method",
        choices=("auto", "joint", "sequential"),
        default="auto",
        help="auto (default): joint, then sequential with the time left",
    )
    s.set_defaults(func=run_synth)

    def _help(args: argparse.Namespace) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=_help)
