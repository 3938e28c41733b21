"""Planted MIMO benchmark: random uncertain 2×2 and 3×3 problems feasible by construction.

``python benchmarks/planted_mimo.py [--count 30] [--seed 0] [--time-limit 120] [--json FILE]``

Problem ``seed`` (:func:`planted_mimo_problem`) is a square plant (2×2 for even seeds, 3×3
for odd ones) of first-order diagonal elements with a second, fast pole, an uncertain gain
``k`` and pole factor ``a`` shared by the diagonal, and first-order off-diagonal elements of
moderate coupling (|p_ij(0)| a tenth to a third of sqrt(|p_ii(0)·p_jj(0)|), some scaled by
``k``); a random diagonal controller of the structure the problem states for each channel
(PI, or PI with a roll-off pole) is drawn until the MIMO checker finds it stabilising on
every sampled member.  The specs are the planted loop's own responses + 0.5 dB: for every
element of S, ``|s_ij(jω)| <= 10^(0.5/20) · max over the checker's plants of |s*_ij(jω)|``
on the check band (a table per element).  The planted controller passes them (checked
here), so every verdict but *certified* is a failure of the synthesis — and an
*infeasible* would be a false proof (neither MIMO method ever claims one).

Each problem is synthesised by :func:`qftsynth.mimo.synthesis.synthesize_mimo` (``--method``,
default auto: the joint method, then the sequential one with the time left) with the time
limit, one at a time, and every certified design is re-checked by the MIMO checker
with another seed and twice the random members.  Reported: the verdict counts, the time per
problem (wall clock and CPU, median and max), the split by size, the loop orders used and,
for each problem not certified, the reason.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qftsynth.errors import InfeasibleError, NotFoundError, QftsynthError  # noqa: E402
from qftsynth.mimo import check_mimo  # noqa: E402
from qftsynth.mimo.check import closed_loop_maps, plant_response, plant_sample  # noqa: E402
from qftsynth.mimo.design import MimoDesign, mimo_design_from_dict  # noqa: E402
from qftsynth.mimo.problem import MimoProblem, mimo_from_dict  # noqa: E402
from qftsynth.mimo.synthesis import METHODS, synthesize_mimo  # noqa: E402

MARGIN_DB = 0.5
CHECK = {"min": 1e-3, "max": 1e3, "points": 1200, "samples": 3, "random": 30, "seed": 1}
RECHECK = {"random": 60, "seed": 777}
DESIGN = [0.01, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0]
STRUCTURES = {"PI": "k{i}*(s/z{i} + 1)/s", "PI+rolloff": "k{i}*(s/z{i} + 1)/(s*(s/p{i} + 1))"}
"""The planted channels' structures."""
RICH = {
    "PI": "k{i}*(s/z{i} + 1)*(s/y{i} + 1)/(s*(s/q{i} + 1))",
    "PI+rolloff": "k{i}*(s/z{i} + 1)*(s/y{i} + 1)/(s*(s/p{i} + 1)*(s/q{i} + 1))",
}
"""The structures the problems state: the planted one with a lead-lag pair (y, q)."""
MAX_DRAWS = 40
COUPLING_BAND = "low"
"""Off-diagonal bounds on the band up to the lower planted bandwidth of the two channels
(``"low"``, as QFT states coupling bounds: ex. 15's on [0, 10]) or everywhere (``"full"``)."""
LEAD_LAG = True
COUPLING = (0.05, 0.2)
"""|p_ij(0)| / sqrt(|p_ii(0)·p_jj(0)|) of the off-diagonal elements (drawn uniformly)."""


def _plant(
    rng: np.random.Generator, n: int
) -> tuple[list[list[str]], dict, list[float], list[float]]:
    """The plant matrix (expression strings), its parameters, each channel's speed and
    diagonal gain (as written, 4 digits)."""
    K = rng.uniform(0.5, 3.0, n)
    w = rng.uniform(0.5, 3.0, n)
    k_hi = float(rng.uniform(1.5, 2.5))
    a_hi = float(rng.uniform(1.3, 2.0))
    rows = []
    for i in range(n):
        row = []
        for j in range(n):
            if i == j:
                row.append(f"k*{K[i]:.4g}/((s/{w[i]:.4g} + a)*(s/{10 * w[i]:.4g} + 1))")
                continue
            ratio = rng.uniform(COUPLING[0], COUPLING[1]) * (1 if rng.random() < 0.6 else -1)
            g = ratio * math.sqrt(K[i] * K[j])
            wc = rng.uniform(0.5, 3.0)
            scale = "k*" if rng.random() < 0.5 else ""
            # the relative degree of the diagonal: Horowitz's equivalent plants stay
            # strictly proper
            row.append(f"{scale}({g:.4g})/((s/{wc:.4g} + 1)*(s/{10 * wc:.4g} + 1))")
        rows.append(row)
    params = {"k": [1.0, round(k_hi, 3)], "a": [1.0, round(a_hi, 3)]}
    return rows, params, [float(f"{x:.4g}") for x in w], [float(f"{x:.4g}") for x in K]


def _controller(
    rng: np.random.Generator, n: int, K: list[float], w: list[float], kinds: list[str]
) -> tuple[list[dict], dict]:
    """Random channels: crossover near the channel's speed, PI zero below it."""
    chans: list[dict] = []
    values: dict[str, float] = {}
    for i in range(n):
        wc = w[i] * rng.uniform(0.7, 2.0)
        z = wc / rng.uniform(2.0, 5.0)
        # |k*K/(jwc/w + 1)| * |kc (jwc/z + 1)/(jwc)| = 1 at the nominal (k = a = 1)
        p_mag = K[i] / abs(1j * wc / w[i] + 1) / abs(1j * wc / (10 * w[i]) + 1)
        kc = wc / (p_mag * abs(1j * wc / z + 1))
        num = [kc / z, kc]
        den = [1.0, 0.0]
        values |= {f"k{i + 1}": kc, f"z{i + 1}": z}
        if kinds[i] == "PI+rolloff":
            p = wc * rng.uniform(4.0, 10.0)
            den = [1.0 / p, 1.0, 0.0]
            values[f"p{i + 1}"] = p
        chans.append({"num": num, "den": den})
    return chans, values


def _envelope_tables(
    problem: MimoProblem, design: MimoDesign, folder: Path, tag: str
) -> list[dict]:
    """One spec per element of S: the planted envelope over the checker's plants + 0.5 dB,
    as a table over the check range."""
    labels, envs = plant_sample(problem)
    omega = np.geomspace(CHECK["min"], CHECK["max"], 1500)
    c = np.array([ch.frequency_response(omega) for ch in design.channels])
    S = np.abs(closed_loop_maps(plant_response(problem, envs, omega), c)["S"])
    env = S.max(axis=0)  # (n_freq, n, n)
    # a peak between grid points must not poke through: each point takes its neighbours' max
    near = env.copy()
    near[1:] = np.maximum(near[1:], env[:-1])
    near[:-1] = np.maximum(near[:-1], env[1:])
    env = near
    env *= 10 ** (MARGIN_DB / 20)
    specs = []
    n = problem.size
    # each channel's planted bandwidth: where its envelope of |s_ii| first reaches -3 dB
    bw = [float(omega[np.argmax(env[:, i, i] >= 1 / math.sqrt(2))]) for i in range(n)]
    for i in range(n):
        for j in range(n):
            path = folder / f"{tag}-s{i + 1}{j + 1}.csv"
            path.write_text(
                "omega,bound\n"
                + "\n".join(
                    f"{float(x)!r},{float(v)!r}" for x, v in zip(omega, env[:, i, j], strict=True)
                )
                + "\n"
            )
            hi = CHECK["max"] if i == j or COUPLING_BAND == "full" else min(bw[i], bw[j])
            specs.append(
                {
                    "map": "S",
                    "elements": [[i + 1, j + 1]],
                    "bound": {"table": path.name},
                    "band": [CHECK["min"], hi],
                    "name": f"|s{i + 1}{j + 1}| <= planted + {MARGIN_DB} dB",
                }
            )
    return specs


def planted_mimo_problem(seed: int, folder: Path) -> tuple[MimoProblem, MimoDesign, dict]:
    """Planted problem ``seed`` (tables written to ``folder``), its planted design and a
    description.

    Raises
    ------
    RuntimeError
        No stabilising controller in :data:`MAX_DRAWS` draws (does not happen for the
        families drawn here; explicit rather than a silent skip).
    """
    rng = np.random.default_rng(seed)
    n = 2 if seed % 2 == 0 else 3
    rows, params, w, K = _plant(rng, n)
    kinds = [("PI" if rng.random() < 0.5 else "PI+rolloff") for _ in range(n)]
    # every channel's stated structure adds a lead-lag pair to the planted one (the planted
    # channel is the member with the pair cancelled): the sequential bounds are sufficient
    # conditions that the planted channels need not meet, and the pair is room to meet them
    structure = [(RICH if LEAD_LAG else STRUCTURES)[kinds[i]].format(i=i + 1) for i in range(n)]
    cparams: dict[str, list[float]] = {}
    for i in range(n):
        cparams |= {f"k{i + 1}": [1e-3, 1e4], f"z{i + 1}": [1e-3, 1e3]}
        if kinds[i] == "PI+rolloff":
            cparams[f"p{i + 1}"] = [1e-2, 1e4]
        if LEAD_LAG:
            cparams |= {f"y{i + 1}": [1e-2, 1e4], f"q{i + 1}": [1e-2, 1e4]}
    base = {
        "format": "qftsynth-mimo/1",
        "name": f"planted-mimo-{seed}",
        "plant": {"matrix": rows, "params": params},
        "frequencies": {"design": DESIGN},
        "check": dict(CHECK),
        "controller": {"structure": structure, "params": cparams},
    }
    for _ in range(MAX_DRAWS):
        chans, values = _controller(rng, n, K, w, kinds)
        design = mimo_design_from_dict(
            {
                "format": "qftsynth-mimo-design/1",
                "problem": base["name"],
                "name": "planted",
                "controller": {"diagonal": chans},
                "parameters": values,
            }
        )
        # stability first, with a placeholder spec the planted loop meets trivially
        probe = mimo_from_dict(base | {"spec": [{"map": "S", "elements": "all", "bound": 1e9}]})
        if not check_mimo(probe, design).stability.stable:
            continue
        specs = _envelope_tables(probe, design, folder, str(base["name"]))
        problem = mimo_from_dict(base | {"spec": specs}, base=folder)
        cert = check_mimo(problem, design)
        worst = cert.worst
        assert worst is not None  # the problem has specs
        if not cert.passed:
            raise RuntimeError(
                f"seed {seed}: the planted design fails its own specs "
                f"(worst {worst.worst_excess_db:.3f} dB)"
            )
        desc = f"{n}x{n}, k in {params['k']}, a in {params['a']}, channels {'/'.join(kinds)}"
        return (
            problem,
            design,
            {
                "size": n,
                "kinds": kinds,
                "description": desc,
                "planted_worst_db": worst.worst_excess_db,
            },
        )
    raise RuntimeError(f"seed {seed}: no stabilising planted controller in {MAX_DRAWS} draws")


METHOD = "auto"
"""The synthesis method (:func:`qftsynth.mimo.synthesis.synthesize_mimo`); ``--method``."""


def run_one(seed: int, time_limit: float) -> dict:
    """Generate, synthesise and re-check planted problem ``seed``; the row of the table."""
    with tempfile.TemporaryDirectory(prefix="planted-mimo-") as tmp:
        problem, planted, info = planted_mimo_problem(seed, Path(tmp))
        row = {
            "seed": seed,
            "size": info["size"],
            "description": info["description"],
            "planted_worst_db": round(info["planted_worst_db"], 3),
        }
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            res = synthesize_mimo(problem, time_limit=time_limit, seed=0, method=METHOD)
        except InfeasibleError as err:  # never raised by the sequential synthesis
            row.update(status="infeasible", message=str(err))
        except NotFoundError as err:
            row.update(
                status="not_found", message=err.reason, tried=list(getattr(err, "tried", []) or [])
            )
        except QftsynthError as err:
            row.update(status="failed", message=f"{type(err).__name__}: {err}")
        else:
            row["_t"], row["_c"] = time.perf_counter() - t0, time.process_time() - c0
            again = check_mimo(problem, res.design, **RECHECK)
            row.update(
                status="certified",
                method=res.method,
                notes=list(res.notes)[:4],
                polish_solves=len(res.polish),
                order=[c + 1 for c in res.order],
                order_source=res.order_source,
                orders_tried=len(res.attempts) + 1,
                worst_excess_db=round(_worst_db(res.certificate), 4),
                recheck="pass" if again.passed else "FAIL",
                recheck_worst_db=round(_worst_db(again), 4),
            )
        row["time_s"] = round(row.pop("_t", time.perf_counter() - t0), 2)
        row["cpu_s"] = round(row.pop("_c", time.process_time() - c0), 2)
    return row


def _worst_db(cert) -> float:
    return cert.worst.worst_excess_db if cert.worst is not None else -math.inf


def summarise(rows: list[dict]) -> dict:
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    times = [r["time_s"] for r in rows]
    cpu = [r["cpu_s"] for r in rows]
    n = len(rows)
    return {
        "problems": n,
        "counts": counts,
        "certified_fraction": counts.get("certified", 0) / n if n else None,
        "recheck_failures": sum(r.get("recheck") == "FAIL" for r in rows),
        "second_order_needed": sum(r.get("orders_tried", 1) > 1 for r in rows),
        "by_method": {
            m: sum(r.get("method") == m for r in rows)
            for m in ("joint", "sequential", "sequential + joint polish")
        },
        "time_median_s": statistics.median(times) if times else None,
        "time_max_s": max(times) if times else None,
        "cpu_median_s": statistics.median(cpu) if cpu else None,
        "cpu_max_s": max(cpu) if cpu else None,
    }


HEADER = (
    "| group | problems | certified | not found | infeasible | failed | re-check failures "
    "| other order needed | time median (s) | max (s) | CPU median (s) | max (s) |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _row(label: str, s: dict) -> str:
    c = s["counts"]
    return (
        f"| {label} | {s['problems']} | {c.get('certified', 0)} | {c.get('not_found', 0)} "
        f"| {c.get('infeasible', 0)} | {c.get('failed', 0)} | {s['recheck_failures']} | "
        f"{s['second_order_needed']} | {s['time_median_s']} | {s['time_max_s']} | "
        f"{s['cpu_median_s']} | {s['cpu_max_s']} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=30, help="number of problems (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="first problem seed")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=120.0,
        dest="time_limit",
        help="seconds per problem (default 120)",
    )
    ap.add_argument("--json", help="write the rows and the summary to FILE")
    ap.add_argument(
        "--coupling-band",
        choices=("low", "full"),
        default="low",
        dest="coupling_band",
        help="band of the off-diagonal bounds (default low: up to the channels' planted bandwidth)",
    )
    ap.add_argument(
        "--method",
        choices=METHODS,
        default="auto",
        help="synthesis method (default auto: joint, then sequential)",
    )
    args = ap.parse_args(argv)
    global COUPLING_BAND, METHOD
    COUPLING_BAND = args.coupling_band
    METHOD = args.method
    rows: list[dict] = []
    for seed in range(args.seed, args.seed + args.count):
        r = run_one(seed, args.time_limit)
        rows.append(r)
        if args.json:  # partial results survive an interrupted run
            Path(args.json).write_text(
                json.dumps({"summary": summarise(rows), "rows": rows}, indent=1)
            )
        print(
            f"{r['seed']:4d} {r['status']:<10} {r['time_s']:7.1f} s (cpu {r['cpu_s']:6.1f} s)"
            f" {r.get('method', '-')}  {r['description']}",
            flush=True,
        )
    summary = summarise(rows)
    print("\n" + HEADER)
    print(_row("all", summary))
    for n in (2, 3):
        part = [r for r in rows if r["size"] == n]
        if part:
            print(_row(f"{n}x{n}", summarise(part)))
    print(
        "\ncertified by method: " + ", ".join(f"{m} {k}" for m, k in summary["by_method"].items())
    )
    for r in rows:
        if r["status"] != "certified" or r.get("recheck") == "FAIL":
            print(
                f"\nseed {r['seed']} {r['status']}: {r['description']}\n  "
                f"{r.get('message', 're-check failed')}"
            )
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
