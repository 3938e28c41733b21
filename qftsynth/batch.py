"""``qftsynth batch PROBLEM_DIR``: synthesise many problems (e.g. a gain schedule) at once.

Every problem file is validated before any synthesis starts (one bad file: exit 2, nothing
written).  Problems are then solved independently — serially, on ``--workers`` processes or on
a dask cluster — each with the same seed, so the designs are identical whichever is used.  The
output folder gets one ``<name>/design.json`` per feasible problem and a ``summary.json`` /
``summary.md``; it is written atomically.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ._io import OutputFolder, atomic_write_json, atomic_write_text
from .errors import InfeasibleError, InputError, NotFoundError, SolverError
from .parallel import SERIAL, Executor, parallel_map
from .problem import FORMAT, load_problem
from .status import Status

__all__ = ["BatchItem", "find_problems", "run_batch", "add_parser"]


@dataclass(frozen=True)
class BatchItem:
    """Outcome of one problem: status, objective figures, and the design as JSON."""

    name: str
    path: str
    status: Status  # FEASIBLE | INFEASIBLE | NOT_FOUND | FAILED
    message: str
    design: dict | None

    def summary(self) -> dict:
        out = {"name": self.name, "path": self.path, "status": self.status, "message": self.message}
        if self.design is not None:
            params = self.design.get("parameters", {})
            for key in ("hf_gain_db", "lf_gain_db", "crossover"):
                if key in params:
                    out[key] = params[key]
        return out


def find_problems(folder: str | Path) -> list[Path]:
    """Problem files (format ``qftsynth-problem/1``) in ``folder``, sorted by name.

    Other TOML files (ESC scenarios, ``qftsynth-esc/1``) are left out; every problem found is
    fully validated, so a bad one fails the batch before any work.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder", file=str(folder))
    found = []
    for path in sorted(folder.glob("*.toml")):
        try:
            fmt = tomllib.loads(path.read_text(encoding="utf-8")).get("format")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise InputError(f"invalid TOML: {err}", file=str(path)) from None
        if fmt == FORMAT:
            load_problem(path)
            found.append(path)
    if not found:
        raise InputError(f"no {FORMAT} problem files", file=str(folder))
    return found


def _solve(args) -> BatchItem:
    path, backend, seed, time_limit = args
    from .synth import synthesize

    problem = load_problem(path)
    try:
        design = synthesize(problem, backend=backend, seed=seed, time_limit=time_limit)
        return BatchItem(problem.name, str(path), design.status, "", design.to_json())
    except InfeasibleError as err:
        return BatchItem(problem.name, str(path), Status.INFEASIBLE, str(err), None)
    except SolverError as err:
        best = err.best.to_json() if hasattr(err.best, "to_json") else None
        status = Status.NOT_FOUND if isinstance(err, NotFoundError) else Status.FAILED
        return BatchItem(problem.name, str(path), status, str(err), best)


def run_batch(
    folder: str | Path,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    executor: Executor = SERIAL,
) -> list[BatchItem]:
    """Synthesise every problem of ``folder``; results in file-name order."""
    paths = find_problems(folder)
    return parallel_map(_solve, [(p, backend, seed, time_limit) for p in paths], executor)


def _write(out: Path, items: list[BatchItem]) -> None:
    with OutputFolder(out) as tmp:
        for item in items:
            if item.design is not None and item.status == Status.FEASIBLE:
                atomic_write_json(tmp / item.name / "design.json", item.design)
        atomic_write_json(tmp / "summary.json", [i.summary() for i in items])
        lines = [
            "# qftsynth batch summary",
            "",
            "| problem | status | HF gain (dB) | note |",
            "|---|---|---|---|",
        ]
        for i in items:
            s = i.summary()
            hf = f"{s['hf_gain_db']:.2f}" if isinstance(s.get("hf_gain_db"), (int, float)) else ""
            lines.append(f"| {i.name} | {i.status} | {hf} | {i.message[:120]} |")
        atomic_write_text(tmp / "summary.md", "\n".join(lines) + "\n")


def _cmd(args: argparse.Namespace) -> int:
    from .cli.common import executor_from_args, print_table

    items = run_batch(
        args.folder,
        backend=args.backend,
        seed=args.seed,
        time_limit=args.time_limit,
        executor=executor_from_args(args),
    )
    if args.out:
        _write(Path(args.out), items)
    if args.json:
        print(json.dumps([i.summary() for i in items]))
    else:
        print_table(
            ["problem", "status", "note"], [[i.name, i.status, i.message[:80]] for i in items]
        )
    statuses = {i.status for i in items}
    if Status.FAILED in statuses:
        return 3
    return 0 if statuses == {Status.FEASIBLE} else 1


def add_parser(subparsers) -> None:
    from .cli.common import add_parallel_arguments, positive_seconds

    p = subparsers.add_parser(
        "batch",
        help="synthesise every problem of a folder",
        description="Synthesise every qftsynth-problem/1 file of FOLDER "
        "(e.g. one per elevation of a gain schedule) and "
        "write one summary. Exit 0 if all are feasible.",
    )
    p.add_argument("folder", help="folder of problem files")
    p.add_argument("--out", help="write <name>/design.json and summary.json/.md into DIR")
    p.add_argument("--seed", type=int, help="seed of every synthesis")
    p.add_argument("--backend", choices=("auto", "convex", "nlp", "cvxpy"))
    p.add_argument(
        "--time-limit", type=positive_seconds, dest="time_limit", help="seconds per problem"
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_parallel_arguments(p)
    p.set_defaults(func=_cmd)
