"""Synthesis benchmarks (not timed tests): ``python benchmarks/bench_synth.py [--quick]``.

1. Synthesis time, objective and iterations for each bundled classic problem and backend.
2. Scaling of one synthesis as the design template grows from 25 to 2,500 plants.
3. ``scipy.optimize.differential_evolution`` over the *same* constraint rows (penalty form,
   same scaled parameter box, same stability oracle) as a baseline, certified by the same
   checker; reported as ratios of time and objective.

Prints Markdown tables; ``--json FILE`` also writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qftsynth.errors import QftsynthError  # noqa: E402
from qftsynth.problem import load_problem, problem_from_dict  # noqa: E402
from qftsynth.synth.driver import run_synthesis  # noqa: E402
from qftsynth.synth.formulation import excess_db  # noqa: E402

PROBLEMS = ("toolbox_ex1", "toolbox_ex2")


def _table(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(c) for c in r) + " |")
    print()


def bench_problems(backends=("convex", "nlp", "nlp-heuristic")) -> list[dict]:
    """``nlp-heuristic``: the NLP backend from the seeded heuristics only (no convex start)."""
    out = []
    for name in PROBLEMS:
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        for backend in backends:
            t0 = time.perf_counter()
            try:
                r = run_synthesis(
                    problem,
                    backend=backend.split("-")[0],
                    seed=0,
                    nlp_convex_start=backend != "nlp-heuristic",
                )
                o = r.objectives
                out.append(
                    {
                        "problem": name,
                        "backend": backend,
                        "status": r.design.status,
                        "hf_gain_db": o.hf_gain_db,
                        "lf_gain_db": o.lf_gain_db,
                        "crossover": o.crossover,
                        "time_s": time.perf_counter() - t0,
                        "iterations": r.iterations,
                        "rounds": r.rounds,
                        "checks": r.checks,
                    }
                )
            except QftsynthError as err:
                out.append(
                    {
                        "problem": name,
                        "backend": backend,
                        "status": type(err).__name__,
                        "time_s": time.perf_counter() - t0,
                    }
                )
    return out


def bench_scaling(sizes=(5, 10, 23, 50)) -> list[dict]:
    path = ROOT / "problems" / "toolbox_ex2.toml"
    out = []
    for n in sizes:
        data = tomllib.loads(path.read_text())
        data["plant"]["samples"] = n
        problem = problem_from_dict(data, base=path.parent, path=path)
        t0 = time.perf_counter()
        r = run_synthesis(problem, backend="convex", seed=0)
        out.append(
            {
                "plants": problem.plant.size,
                "time_s": time.perf_counter() - t0,
                "hf_gain_db": r.hf_gain_db,
                "iterations": r.iterations,
                "rounds": r.rounds,
                "status": r.design.status,
            }
        )
    return out


def de_baseline(name: str, maxiter: int, seed: int = 0) -> dict:
    """Differential evolution as the controller stage of the *same* exchange loop.

    Each round minimises ``objective + 1e3·max(excess, 0) + 1e4·[unstable]`` over the rows of
    the current constraint set in the same scaled box (``scipy.optimize.differential_evolution``,
    seeded, warm-started with ``x0`` from the previous round); the prefilter stage, the
    pre-check, the checker and the exchange are those of qftsynth, so the result is certified
    the same way and the comparison isolates the optimiser.
    """
    from scipy.optimize import differential_evolution

    from qftsynth.synth.convex import ScpResult
    from qftsynth.synth.stages import stage_result

    problem = load_problem(ROOT / "problems" / f"{name}.toml")
    st = problem.controller
    lo, hi = st.scaled_bounds()
    counter = {"nfev": 0}

    def de_stage(problem, ds, rows_fn, merit, *, seed, warm, deadline, state):
        s = 1j * ds.omega

        def cost(z):
            num, den, _, _ = st.coefficients_scaled(z)
            X, Y = np.polyval(num, s), np.polyval(den, s)
            ex = float(np.max(excess_db(rows_fn(X, Y), X, Y)))
            pen = 1e3 * max(ex, 0.0) + (1e4 if not ds.oracle(num, den) else 0.0)
            return merit(num, den) + pen

        x0 = st.to_scaled(warm) if warm is not None else None
        res = differential_evolution(
            cost,
            list(zip(lo, hi, strict=True)),
            seed=seed,
            maxiter=maxiter,
            popsize=15,
            tol=1e-10,
            polish=False,
            x0=x0,
        )
        counter["nfev"] += int(res.nfev)
        state.iterations += int(res.nit)
        values = st.from_scaled(res.x)
        num, den, _, _ = st.coefficients_scaled(res.x)
        X, Y = np.polyval(num, s), np.polyval(den, s)
        ex = float(np.max(excess_db(rows_fn(X, Y), X, Y)))
        stable = ds.oracle(num, den)
        r = ScpResult(values, ex <= 1e-6 and stable, ex, merit(num, den), int(res.nit), stable, -1)
        return stage_result(r, rows_fn, problem, ds)

    de_stage.name = "differential_evolution"
    t0 = time.perf_counter()
    try:
        r = run_synthesis(problem, backend=de_stage, seed=seed)
        status, hf = r.design.status, r.hf_gain_db
    except QftsynthError as err:
        status, hf = type(err).__name__, float("nan")
    return {
        "problem": name,
        "time_s": time.perf_counter() - t0,
        "nfev": counter["nfev"],
        "hf_gain_db": hf,
        "certified": status == "feasible",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller scaling sweep and DE budget")
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args()
    results = {}
    print("## Synthesis per bundled problem\n")
    res = bench_problems()
    results["problems"] = res
    _table(
        [
            "problem",
            "backend",
            "status",
            "HF gain dB",
            "LF gain dB",
            "crossover rad/s",
            "time s",
            "iterations",
            "rounds",
            "checks",
        ],
        [
            [
                r["problem"],
                r["backend"],
                r["status"],
                f"{r.get('hf_gain_db', float('nan')):.2f}",
                f"{r.get('lf_gain_db', float('nan')):.2f}",
                f"{r.get('crossover', float('nan')):.3g}",
                f"{r['time_s']:.2f}",
                r.get("iterations", ""),
                r.get("rounds", ""),
                r.get("checks", ""),
            ]
            for r in res
        ],
    )
    print("## Scaling with the template size (toolbox_ex2, convex)\n")
    sc = bench_scaling((5, 10) if args.quick else (5, 10, 23, 50))
    results["scaling"] = sc
    _table(
        ["design plants", "time s", "HF gain dB", "iterations", "rounds", "status"],
        [
            [
                r["plants"],
                f"{r['time_s']:.2f}",
                f"{r['hf_gain_db']:.2f}",
                r["iterations"],
                r["rounds"],
                r["status"],
            ]
            for r in sc
        ],
    )
    print("## Baseline: differential evolution over the same rows\n")
    rows = []
    for name in PROBLEMS:
        de = de_baseline(name, maxiter=30 if args.quick else 100)
        ours = next(r for r in res if r["problem"] == name and r["backend"] == "convex")
        de["time_ratio"] = de["time_s"] / ours["time_s"]
        de["hf_gain_excess_db"] = de["hf_gain_db"] - ours.get("hf_gain_db", float("nan"))
        results.setdefault("de", []).append(de)
        rows.append(
            [
                name,
                f"{de['time_s']:.2f}",
                de["nfev"],
                f"{de['hf_gain_db']:.2f}",
                de["certified"],
                f"{de['time_ratio']:.2f}",
                f"{de['hf_gain_excess_db']:+.2f}",
            ]
        )
    _table(
        [
            "problem",
            "DE time s",
            "DE evaluations",
            "DE HF gain dB",
            "DE certified",
            "time DE/ours",
            "HF gain DE − ours (dB)",
        ],
        rows,
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
