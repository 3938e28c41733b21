"""The cvxpy backend against the direct clarabel path (issue 30): verdicts, HF gain, time.

``python benchmarks/cvxpy_backend.py [--count 20] [--time-limit 40] [--json FILE] [--md FILE]``

Problems: toolbox examples 1 and 2 and ``--count`` planted problems (seeds 0..count-1,
:func:`qftsynth.randomproblems.planted_problem`, feasible by construction).  Each is
synthesised three times with seed 0: ``backend = "convex"`` (the direct path: cone programs
assembled in clarabel's standard form), ``backend = "cvxpy"`` with ``conic = "CLARABEL"`` and
with ``conic = "SCS"`` — the same convex stage, without the NLP polish of ``auto``, so the
three differ only in how the cone steps are posed and solved.  Reported per problem: verdict,
HF gain (and its difference to the direct path), wall and process CPU time and their ratios
cvxpy/direct (CPU time is the figure to compare on a shared machine).  Rows are written after
every problem, so an interrupted run keeps what it did.  Not a test: the figures depend on the
machine and the time limit.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qftsynth.errors import InfeasibleError, NotFoundError, QftsynthError  # noqa: E402
from qftsynth.problem import load_problem, problem_from_dict  # noqa: E402
from qftsynth.randomproblems import planted_problem  # noqa: E402
from qftsynth.synth.driver import run_synthesis  # noqa: E402

CONFIGS = (
    ("direct", "convex", None),
    ("cvxpy+CLARABEL", "cvxpy", "CLARABEL"),
    ("cvxpy+SCS", "cvxpy", "SCS"),
)


def problems(count: int):
    """``(label, Problem)``: the two toolbox examples, then ``count`` planted problems."""
    for name in ("toolbox_ex1", "toolbox_ex2"):
        yield name, load_problem(ROOT / "problems" / f"{name}.toml")
    for seed in range(count):
        data, _ = planted_problem(seed)
        yield f"planted {seed}", problem_from_dict(data)


def run_config(problem, backend: str, conic: str | None, time_limit: float) -> dict:
    """One synthesis: verdict, HF gain, wall and CPU time."""
    if conic is not None:
        problem = replace(problem, solver=replace(problem.solver, conic=conic))
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict = {}
    try:
        res = run_synthesis(problem, backend=backend, seed=0, time_limit=time_limit)
    except InfeasibleError:
        out["status"] = "infeasible"
    except NotFoundError as err:
        out.update(status="not_found", message=str(err)[:300])
    except QftsynthError as err:
        out.update(status="failed", message=f"{type(err).__name__}: {err}"[:300])
    else:
        out.update(
            status="feasible",
            hf_gain_db=res.hf_gain_db,
            time_limited=res.time_limited,
            backend=res.backend,
        )
    out["time_s"] = round(time.perf_counter() - t0, 3)
    out["cpu_s"] = round(time.process_time() - c0, 3)
    return out


def compare(rows: list[dict]) -> dict:
    """Summary: verdict agreement, HF gain differences and time ratios per cvxpy solver."""
    out = {}
    for label, _, _ in CONFIGS[1:]:
        same = sum(r["direct"]["status"] == r[label]["status"] for r in rows)
        diffs = [
            r[label]["hf_gain_db"] - r["direct"]["hf_gain_db"]
            for r in rows
            if r[label]["status"] == r["direct"]["status"] == "feasible"
        ]
        wall = [r[label]["time_s"] / r["direct"]["time_s"] for r in rows]
        cpu = [r[label]["cpu_s"] / max(r["direct"]["cpu_s"], 1e-9) for r in rows]
        out[label] = {
            "problems": len(rows),
            "same_verdict": same,
            "hf_diff_median_db": statistics.median(diffs) if diffs else None,
            "hf_diff_max_abs_db": max(map(abs, diffs)) if diffs else None,
            "within_0.05_db": sum(abs(d) <= 0.05 for d in diffs),
            "wall_ratio_median": statistics.median(wall) if wall else None,
            "cpu_ratio_median": statistics.median(cpu) if cpu else None,
        }
    return out


def markdown(rows: list[dict], summary: dict, time_limit: float) -> str:
    """The per-problem table and the summary, as Markdown."""
    lines = [
        f"# cvxpy backend vs direct clarabel path (time limit {time_limit:g} s, seed 0)",
        "",
        "| problem | direct | HF (dB) | wall/CPU (s) | cvxpy+CLARABEL | ΔHF (dB) | "
        "wall/CPU ratio | cvxpy+SCS | ΔHF (dB) | wall/CPU ratio |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def hf(r):
        return f"{r['hf_gain_db']:.3f}" if "hf_gain_db" in r else "—"

    for row in rows:
        d = row["direct"]
        cells = [row["problem"], d["status"], hf(d), f"{d['time_s']:.1f}/{d['cpu_s']:.1f}"]
        for label, _, _ in CONFIGS[1:]:
            r = row[label]
            delta = (
                f"{r['hf_gain_db'] - d['hf_gain_db']:+.3f}"
                if "hf_gain_db" in r and "hf_gain_db" in d
                else "—"
            )
            cells += [
                r["status"],
                delta,
                f"{r['time_s'] / d['time_s']:.2f}/{r['cpu_s'] / max(d['cpu_s'], 1e-9):.2f}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "| solver | problems | same verdict | HF within 0.05 dB | median ΔHF (dB) | "
        "max abs ΔHF (dB) | median wall ratio | median CPU ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, s in summary.items():

        def f(v, fmt):
            return "—" if v is None else format(v, fmt)

        lines.append(
            f"| {label} | {s['problems']} | {s['same_verdict']} | "
            f"{s['within_0.05_db']} | {f(s['hf_diff_median_db'], '+.3f')} | "
            f"{f(s['hf_diff_max_abs_db'], '.3f')} | "
            f"{f(s['wall_ratio_median'], '.2f')} | {f(s['cpu_ratio_median'], '.2f')} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20, help="planted problems (default 20)")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=40.0,
        dest="time_limit",
        help="synthesis budget per run in seconds (default 40)",
    )
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "cvxpy_backend.json"))
    ap.add_argument("--md", default=str(ROOT / "benchmarks" / "cvxpy_backend.md"))
    args = ap.parse_args(argv)
    rows: list[dict] = []
    for label, problem in problems(args.count):
        row = {"problem": label}
        for name, backend, conic in CONFIGS:
            row[name] = run_config(problem, backend, conic, args.time_limit)
        rows.append(row)
        summary = compare(rows)
        Path(args.json).write_text(
            json.dumps({"time_limit": args.time_limit, "rows": rows, "summary": summary}, indent=1)
            + "\n"
        )
        Path(args.md).write_text(markdown(rows, summary, args.time_limit))
        print(
            label,
            {
                k: (
                    v["status"],
                    round(v.get("hf_gain_db", float("nan")), 3),
                    v["time_s"],
                    v["cpu_s"],
                )
                for k, v in row.items()
                if k != "problem"
            },
            flush=True,
        )
    print(markdown(rows, compare(rows), args.time_limit))
    return 0


if __name__ == "__main__":
    sys.exit(main())
