"""The ``qftsynth`` command.

Exit codes: 0 success (design feasible / check passed), 1 infeasible or check failed (with a
diagnosis), 2 bad input (one line naming the file, key and reason; ``--debug`` for a traceback),
3 solver failure, 130 interrupted (partial results discarded).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import InfeasibleError, InputError, NotFoundError, QftsynthError, SolverError
from .progress import set_quiet

__all__ = ["main", "build_parser", "print_table", "add_parallel_arguments",
           "executor_from_args"]

# subcommands contributed by the package's modules, each exposing add_parser(subparsers)
_PLUGINS = ("qftsynth.synth.cli", "qftsynth.compare", "qftsynth.modeling.cli",
            "qftsynth.esc.cli", "qftsynth.starter", "qftsynth.batch")


def print_table(header: Sequence[str], rows: Sequence[Sequence[object]], file=None) -> None:
    """Print an aligned plain-text table."""
    file = file or sys.stdout
    cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, r in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip(), file=file)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=file)


def add_parallel_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--scheduler ADDR``: results are identical to the serial run."""
    p.add_argument("--workers", type=int, default=1,
                   help="parallel worker processes on this machine (default 1)")
    p.add_argument("--scheduler", help="dask.distributed scheduler address, tcp://host:port")


def executor_from_args(args: argparse.Namespace):
    from .parallel import Executor

    return Executor(workers=getattr(args, "workers", 1) or 1,
                    scheduler=getattr(args, "scheduler", None))


def _cmd_check(args: argparse.Namespace) -> int:
    from .check import check_design
    from .design import load_design
    from .problem import load_problem
    from .report import (REALISABILITY_HEADER, REALISABILITY_TITLE, certificate_table,
                         realisability_table, write_check_outputs)

    problem = load_problem(args.problem)
    design = load_design(args.design)
    if design.problem and design.problem != problem.name:
        print(f"note: design was made for problem {design.problem!r}, checking against "
              f"{problem.name!r}", file=sys.stderr)
    cert = check_design(problem, design, points=args.points, plants=args.plants,
                        seed=args.seed, executor=executor_from_args(args))
    if args.out:
        write_check_outputs(args.out, problem, design, cert)
    if args.json:
        out = cert.to_json()
        print(json.dumps({k: out[k] for k in ("status", "stable", "unstable_plants",
                                              "plants_checked", "frequencies_checked")}
                         | {"specs": [{k: s[k] for k in ("kind", "worst_excess_db",
                                                          "at_omega", "at_plant")}
                                      | {"name": s["name"], "met": s["met"]}
                                      | ({"note": s["note"]} if "note" in s else {})
                                      for s in out["specs"]]}
                         | ({"prefilter_realisability": out["prefilter_realisability"]}
                            if "prefilter_realisability" in out else {})))
    else:
        print(f"problem {problem.name}  design {design.name or args.design}")
        print(f"checked {cert.plants_checked} plants x {cert.frequencies_checked} frequencies "
              f"({cert.omega_range[0]:.3g}..{cert.omega_range[1]:.3g} rad/s, seed {cert.seed})")
        print_table(["spec", "worst excess dB", "at omega rad/s", "at plant", "verdict"],
                    certificate_table(cert))
        if cert.prefilter_realisability:
            print(REALISABILITY_TITLE)
            print_table(REALISABILITY_HEADER, realisability_table(cert))
        for n in cert.notes:
            print(f"note: {n}")
        print(f"status: {cert.status.upper()}" + (f"  (report in {args.out})" if args.out
                                                  else ""))
    return 0 if cert.passed else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qftsynth",
        description="Automatic synthesis and certification of QFT controllers.")
    parser.add_argument("--version", action="version", version=f"qftsynth {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks of errors and the synthesis log (logging at "
                             "DEBUG level on standard error)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("check", help="certify a design against a problem on a dense check",
                       description="Check DESIGN against every spec of PROBLEM on a dense "
                                   "frequency grid and plant sample, with closed-loop "
                                   "stability of every sampled plant. Exit 0 pass, 1 fail.")
    p.add_argument("problem", help="problem file (TOML, qftsynth-problem/1)")
    p.add_argument("design", help="design file (JSON, qftsynth-design/1)")
    p.add_argument("--out", help="write certificate.json, figures and report into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--points", type=int, help="frequencies of the dense grid")
    p.add_argument("--plants", type=int, help="random plant members checked")
    p.add_argument("--seed", type=int, help="seed of the checker's plant sample")
    add_parallel_arguments(p)
    p.set_defaults(func=_cmd_check)
    for mod in _PLUGINS:
        importlib.import_module(mod).add_parser(sub)
    return parser


_LABELS = ((InputError, "error"), (InfeasibleError, "infeasible"),
           (NotFoundError, "not found"), (SolverError, "solver failure"),
           (QftsynthError, "error"))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; errors become one line on stderr and an exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        set_quiet(bool(getattr(args, "json", False)))
        if debug:
            import logging

            logging.basicConfig(level=logging.DEBUG, format="%(name)s: %(message)s")
        return int(args.func(args))
    except QftsynthError as err:
        if debug:
            traceback.print_exc()
        label = next(lab for cls, lab in _LABELS if isinstance(err, cls))
        print(f"qftsynth: {label}: {err}", file=sys.stderr)
        for t in getattr(err, "tried", ()):
            print(f"  tried: {t}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("qftsynth: interrupted; partial results were discarded", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as err:  # noqa: BLE001 - last resort: a one-line report, not a traceback
        if debug:
            traceback.print_exc()
        print(f"qftsynth: internal error: {type(err).__name__}: {err} "
              "(run with --debug for the traceback)", file=sys.stderr)
        return 4


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
