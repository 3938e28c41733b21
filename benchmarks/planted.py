"""Planted-solution benchmark: hard random problems that are feasible by construction.

``python benchmarks/planted.py [--count 200] [--seed 0] [--workers 2] [--json FILE]``
``python benchmarks/planted.py --tracking [--count 100] [--seed 0] [--json FILE]``
``python benchmarks/planted.py --tracking --synth-workers 2`` (one problem at a time, each
synthesis on two worker processes: what ``qftsynth synth --workers 2`` gives on two cores)

Each problem (:func:`qftsynth.randomproblems.planted_problem`) comes with a controller of its
structure that the checker certifies, so every verdict other than ``feasible`` is a failure
of the synthesis engine — and an ``infeasible`` would be a false proof.  Reported: verdict
counts, our high-frequency gain against the planted controller's (median and worst
difference), and the synthesis time per problem (wall clock and process CPU time, median and
max; CPU time is the figure to compare on a shared machine), each synthesis re-checked here
with a fresh checker seed.

``--tracking`` runs the two-degree-of-freedom benchmark instead
(:func:`qftsynth.randomproblems.planted_tracking_problem`): the same hard families with a
rich (two zeros, three poles with integrator) or low-order (lead-lag, filtered PID)
controller *and* a first- or second-order prefilter, tracking bounds fitted around the
planted pair's |F·T| envelope; the problem states F's structure, so the engine must find C
and F.  Reported as above, plus a split by controller class and prefilter order and the
engine's message for every problem not certified.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qftsynth.check import check_design  # noqa: E402
from qftsynth.errors import InfeasibleError, NotFoundError, QftsynthError  # noqa: E402
from qftsynth.parallel import Executor  # noqa: E402
from qftsynth.problem import problem_from_dict  # noqa: E402
from qftsynth.randomproblems import planted_problem, planted_tracking_problem  # noqa: E402
from qftsynth.synth.driver import run_synthesis  # noqa: E402


def run_one(
    seed: int, time_limit: float | None = None, tracking: bool = False, synth_workers: int = 1
) -> dict:
    """Generate planted problem ``seed``, synthesise it, re-check the answer.

    Parameters
    ----------
    seed : int
        Problem seed.
    time_limit : float, optional
        Synthesis budget in seconds (default: the problem's).
    tracking : bool
        A two-degree-of-freedom problem (:func:`planted_tracking_problem`) instead of a
        one-degree-of-freedom one; its row also names the controller class and the
        prefilter order.
    synth_workers : int
        Worker processes of the synthesis itself (``qftsynth synth --workers``); the CPU time
        then counts this process only.

    Returns
    -------
    dict
        The row: seed, description, status, times, HF gains and the re-check.
    """
    data, planted = (planted_tracking_problem if tracking else planted_problem)(seed)
    problem = problem_from_dict(data)
    row = {
        "seed": seed,
        "description": data["description"],
        "planted_hf_gain_db": planted["hf_gain_db"],
    }
    if tracking:
        row.update(controller_class=planted["class"], prefilter_order=planted["prefilter"]["order"])
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = run_synthesis(
            problem, seed=0, time_limit=time_limit, executor=Executor(workers=synth_workers)
        )
    except InfeasibleError as err:
        row.update(status="infeasible", message=str(err))
    except NotFoundError as err:
        row.update(status="not_found", message=str(err))
    except QftsynthError as err:
        row.update(status="failed", message=f"{type(err).__name__}: {err}")
    else:
        row["_t"], row["_c"] = time.perf_counter() - t0, time.process_time() - c0
        hf = res.hf_gain_db
        recheck = check_design(problem, res.design, seed=777)
        row.update(
            status="feasible",
            hf_gain_db=hf,
            hf_vs_planted_db=hf - planted["hf_gain_db"],
            recheck="pass" if recheck.passed else "FAIL",
        )
    # the re-check is not part of the synthesis time
    row["time_s"] = round(row.pop("_t", time.perf_counter() - t0), 3)
    row["cpu_s"] = round(row.pop("_c", time.process_time() - c0), 3)
    return row


def summarise(rows: list[dict]) -> dict:
    """Verdict counts, HF gain against the planted one and the time figures of ``rows``;
    2-DOF rows also get a ``split`` by controller class and by prefilter order."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    diffs = [r["hf_vs_planted_db"] for r in rows if "hf_vs_planted_db" in r]
    times = [r["time_s"] for r in rows]
    cpu = [r["cpu_s"] for r in rows]
    out = {
        "problems": len(rows),
        "counts": counts,
        "cpu_median_s": statistics.median(cpu) if cpu else None,
        "cpu_max_s": max(cpu) if cpu else None,
        "recheck_failures": sum(r.get("recheck") == "FAIL" for r in rows),
        "hf_vs_planted_median_db": statistics.median(diffs) if diffs else None,
        "hf_vs_planted_worst_db": max(diffs) if diffs else None,
        "time_median_s": statistics.median(times) if times else None,
        "time_max_s": max(times) if times else None,
    }
    if any("controller_class" in r for r in rows):
        # controller classes first, then prefilter orders (a row belongs to one of each)
        groups: dict[str, list[dict]] = {
            k: [] for k in ("rich", "low-order", "prefilter order 1", "prefilter order 2")
        }
        for r in rows:
            for key in (r["controller_class"], f"prefilter order {r['prefilter_order']}"):
                groups.setdefault(key, []).append(r)
        out["split"] = {
            k: summarise([{x: v for x, v in r.items() if x != "controller_class"} for r in g])
            for k, g in groups.items()
            if g
        }
    return out


SPLIT_HEADER = (
    "| group | problems | feasible | not found | infeasible | failed | "
    "re-check failures | HF − planted median (dB) | worst (dB) | "
    "time median (s) | max (s) | CPU median (s) | max (s) |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--count",
        type=int,
        default=None,
        help="number of problems (default 200, with --tracking 100)",
    )
    ap.add_argument("--seed", type=int, default=0, help="first problem seed")
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        help="problems run at a time (each synthesis then has one BLAS thread)",
    )
    ap.add_argument(
        "--synth-workers",
        type=int,
        default=1,
        dest="synth_workers",
        help="worker processes of each synthesis (its --workers); CPU time then "
        "counts the main process only",
    )
    ap.add_argument("--time-limit", type=float, default=None, dest="time_limit")
    ap.add_argument("--json", help="write the rows and the summary to FILE")
    ap.add_argument(
        "--tracking",
        action="store_true",
        help="two-degree-of-freedom problems (controller and prefilter)",
    )
    args = ap.parse_args(argv)
    count = args.count if args.count is not None else (100 if args.tracking else 200)
    seeds = range(args.seed, args.seed + count)
    if args.workers > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=args.workers, return_as="generator")(
            delayed(run_one)(s, args.time_limit, args.tracking, args.synth_workers) for s in seeds
        )
    else:
        results = (run_one(s, args.time_limit, args.tracking, args.synth_workers) for s in seeds)
    rows = []
    for r in results:
        rows.append(r)
        if args.json:  # partial results survive an interrupted run
            Path(args.json).write_text(
                json.dumps({"summary": summarise(rows), "rows": rows}, indent=1)
            )
        print(
            f"{r['seed']:4d} {r['status']:<10} {r['time_s']:7.1f} s "
            f"(cpu {r['cpu_s']:6.1f} s) "
            f"{r.get('hf_vs_planted_db', float('nan')):+8.2f} dB  {r['description']}",
            flush=True,
        )
    summary = summarise(rows)
    _table(summary)
    if "split" in summary:
        print("\n" + SPLIT_HEADER)
        for key, part in summary["split"].items():
            _table(part, label=key)
        failures = [r for r in rows if r["status"] != "feasible" or r.get("recheck") == "FAIL"]
        for r in failures:
            print(
                f"\nseed {r['seed']} {r['status']}: {r['description']}\n  "
                f"{r.get('message', 're-check failed')}"
            )
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


def _table(summary: dict, label: str | None = None) -> None:
    """Print the summary as a markdown table (header and row); with ``label`` only a row of
    the split table, whose first column is the group (:data:`SPLIT_HEADER`)."""
    c = summary["counts"]
    if label is not None:
        print(
            f"| {label} | {summary['problems']} | {c.get('feasible', 0)} | "
            f"{c.get('not_found', 0)} | {c.get('infeasible', 0)} | {c.get('failed', 0)} | "
            f"{summary['recheck_failures']} | {summary['hf_vs_planted_median_db']} | "
            f"{summary['hf_vs_planted_worst_db']} | {summary['time_median_s']} | "
            f"{summary['time_max_s']} | {summary['cpu_median_s']} | {summary['cpu_max_s']} |"
        )
        return
    print(
        "| problems | feasible | not found | infeasible | failed | re-check failures | "
        "HF − planted median (dB) | worst (dB) | time median (s) | max (s) | "
        "CPU median (s) | max (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {summary['problems']} | {c.get('feasible', 0)} | {c.get('not_found', 0)} | "
        f"{c.get('infeasible', 0)} | {c.get('failed', 0)} | {summary['recheck_failures']} | "
        f"{summary['hf_vs_planted_median_db']} | {summary['hf_vs_planted_worst_db']} | "
        f"{summary['time_median_s']} | {summary['time_max_s']} | "
        f"{summary['cpu_median_s']} | {summary['cpu_max_s']} |"
    )


if __name__ == "__main__":
    raise SystemExit(main())
