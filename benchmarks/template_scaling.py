"""Template scaling: synthesis time against the number of uncertain parameters.

``python benchmarks/template_scaling.py [--counts 2 4 6 8] [--no-motor] [--high-order]
[--json FILE]``

One plant family (degree 4: a gain of four uncertain factors, an integrator, three lags and a
zero), the same specs (|T| <= 1.3 everywhere, |S| <= |s/(s+1)| below 1 rad/s) and the same
lead controller, with 2, 4, 6 and 8 of its parameters uncertain (the others fixed), and none
of the problem files states ``[plant] samples``: the tool chooses the design grid itself
(``qftsynth.plants.default_axis_samples``).  Then a five-parameter DC-motor family, also
without ``samples``.  ``--high-order`` adds a degree-8 lag family, whose time is mostly the
checker's (its members carry state-space realisations, handled one by one).  Every run is
synthesised with the convex backend (seed 0) and must end certified by the independent
checker, whose dense sample does not depend on the design grid.

The table reports wall time and CPU time (``time.process_time``, this process only), their
ratios against the same family's two-parameter run measured in the same process, the
design-set and checker-sample sizes, the exchange rounds and the verdict.  On a shared machine
CPU time is the steadier figure.  The acceptance is judged on the degree-4 family only.

Acceptance: every run certified; time ratio 8-parameter / 2-parameter <= 3 (wall, and CPU
printed beside it); the DC-motor family certified in <= 30 s wall.  Exit status 0 when met.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qftsynth.check import checker_sample  # noqa: E402
from qftsynth.errors import QftsynthError  # noqa: E402
from qftsynth.problem import problem_from_dict  # noqa: E402
from qftsynth.synth import rows as rowmod  # noqa: E402
from qftsynth.synth.driver import run_synthesis  # noqa: E402

#: The lag family: a gain made of four uncertain factors (e.g. amplifier, motor constant, gear,
#: sensor), an integrator, a slow lag, two fast lags and a zero; degree 4, so every member's
#: closed-loop poles come from its coefficients.  Parameters are made uncertain in this
#: order; the others keep their fixed values (the poles and the zero at the end of their
#: interval with the most phase lag, the gain factors at 1).
LAG_EXPR = "k*g1*g2*g3*(s/z + 1)/(s*(s/a + 1)*(s/b1 + 1)*(s/b2 + 1))"
LAG_ORDER = ("k", "a", "b1", "g1", "b2", "g2", "z", "g3")
LAG_BOX = {
    "k": [1.0, 3.0],
    "a": [1.0, 3.0],
    "b1": [20.0, 40.0],
    "g1": [0.95, 1.05],
    "b2": [40.0, 80.0],
    "g2": [0.95, 1.05],
    "z": [40.0, 80.0],
    "g3": [0.95, 1.05],
}
LAG_FIXED = {"k": 1.0, "a": 1.0, "b1": 20.0, "g1": 1.0, "b2": 40.0, "g2": 1.0, "z": 80.0, "g3": 1.0}

#: The same idea at degree 8 (``--high-order``): a gain, an integrator, a slow lag and six
#: fast lags, fixed at their slow ends.  Members of degree >= 5 carry a state-space
#: realisation the checker computes poles from, member by member, so this family measures
#: the checker's cost on its dense sample as much as the synthesis.
HIGH_EXPR = "k/(s*(s/a + 1)*(s/b1 + 1)*(s/b2 + 1)*(s/b3 + 1)*(s/b4 + 1)*(s/b5 + 1)*(s/b6 + 1))"
HIGH_ORDER = ("k", "a", "b1", "b2", "b3", "b4", "b5", "b6")
HIGH_BOX = {
    "k": [1.0, 4.0],
    "a": [1.0, 3.0],
    "b1": [40.0, 80.0],
    "b2": [80.0, 160.0],
    "b3": [160.0, 320.0],
    "b4": [320.0, 640.0],
    "b5": [640.0, 1280.0],
    "b6": [1280.0, 2560.0],
}
HIGH_FIXED = {n: lo for n, (lo, _) in HIGH_BOX.items()}

#: A DC motor from voltage to angle, K/(s·((J s + b)(L s + R) + K²)), five interval parameters.
MOTOR_EXPR = "K/(s*((J*s + b)*(L*s + R) + K^2))"
MOTOR_BOX = {
    "K": [0.01, 0.02],
    "J": [0.008, 0.012],
    "b": [0.08, 0.12],
    "L": [0.4, 0.6],
    "R": [0.8, 1.2],
}


def _common(name: str, plant: dict) -> dict:
    """Specs, frequencies and controller shared by every run: |T| <= 1.3, an |S| bound."""
    return {
        "format": "qftsynth-problem/1",
        "name": name,
        "plant": plant,
        "frequencies": {"design": [0.1, 0.5, 1, 2, 5, 10, 50]},
        "spec": [
            {"kind": "stability", "bound": 1.3, "name": "|T| <= 1.3"},
            {
                "kind": "output_disturbance",
                "bound": "s/(s + 1)",
                "band": [0, 1],
                "name": "|S| <= |s/(s+1)|",
            },
        ],
        "controller": {
            "structure": "k*(s/z + 1)/(s/p + 1)",
            "params": {"k": [1e-2, 1e5], "z": [1e-2, 1e3], "p": [1e-1, 1e4]},
        },
        "objective": {"kind": "min_hf_gain"},
    }


def lag_problem(n_uncertain: int, *, high: bool = False) -> dict:
    """The lag family (``high``: the degree-8 one) with its first ``n_uncertain`` parameters
    uncertain; no ``samples`` key."""
    expr, order, box, fixed = (
        (HIGH_EXPR, HIGH_ORDER, HIGH_BOX, HIGH_FIXED)
        if high
        else (LAG_EXPR, LAG_ORDER, LAG_BOX, LAG_FIXED)
    )
    uncertain = order[:n_uncertain]
    params = {n: (box[n] if n in uncertain else fixed[n]) for n in order}
    nominal = {n: fixed[n] for n in uncertain}
    name = f"{'high' if high else 'lags'}_{n_uncertain}p"
    return _common(name, {"expr": expr, "params": params, "nominal": nominal})


def motor_problem() -> dict:
    """The five-parameter DC-motor family, no ``samples`` key, the same specs."""
    return _common("dc_motor_5p", {"expr": MOTOR_EXPR, "params": MOTOR_BOX})


def run_one(label: str, data: dict) -> dict:
    """Load and synthesise one problem; times, sizes and the verdict."""
    problem = problem_from_dict(data)
    n_check = checker_sample(problem).size
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        r = run_synthesis(problem, backend="convex", seed=0)
        verdict = r.design.status
        rounds, hf = r.rounds, r.hf_gain_db
    except QftsynthError as err:
        verdict, rounds, hf = type(err).__name__, None, None
    return {
        "run": label,
        "design_plants": problem.plant.size,
        "checker_plants": n_check,
        "wall_s": time.perf_counter() - w0,
        "cpu_s": time.process_time() - c0,
        "rounds": rounds,
        "hf_gain_db": hf,
        "verdict": verdict,
    }


def _family_base(rows: list[dict], run: str) -> dict | None:
    """The two-parameter run of ``run``'s family ("lags 8p" -> "lags 2p"), if measured."""
    family, _, tail = run.partition(" all members")[0].rpartition(" ")
    suffix = " all members" if run.endswith(" all members") else ""
    return next((r for r in rows if r["run"] == f"{family} 2p{suffix}"), None)


def _table(rows: list[dict]) -> None:
    """Markdown table; ratios against the same family's two-parameter run."""
    head = (
        "run",
        "design plants",
        "checker plants",
        "wall s",
        "CPU s",
        "wall / 2p",
        "CPU / 2p",
        "rounds",
        "HF gain dB",
        "verdict",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        base = _family_base(rows, r["run"])
        rw = f"{r['wall_s'] / base['wall_s']:.2f}" if base else "—"
        rc = f"{r['cpu_s'] / base['cpu_s']:.2f}" if base else "—"
        hf = "—" if r["hf_gain_db"] is None else f"{r['hf_gain_db']:.2f}"
        cells = (
            r["run"],
            r["design_plants"],
            r["checker_plants"],
            f"{r['wall_s']:.1f}",
            f"{r['cpu_s']:.1f}",
            rw,
            rc,
            r["rounds"] if r["rounds"] is not None else "—",
            hf,
            r["verdict"],
        )
        print("| " + " | ".join(str(c) for c in cells) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--counts",
        type=int,
        nargs="+",
        default=[2, 4, 6, 8],
        help="numbers of uncertain parameters of the lag family",
    )
    ap.add_argument("--no-motor", action="store_true", help="skip the DC-motor family")
    ap.add_argument(
        "--high-order",
        action="store_true",
        help="also run the degree-8 lag family (checker-dominated; not part of the acceptance)",
    )
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    ap.add_argument(
        "--all-members",
        action="store_true",
        help="also run each lag family with every design member in the rows (not "
        "only the template's outline), in the same process, as the baseline "
        "of the outline's saving",
    )
    args = ap.parse_args(argv)
    rows = []
    for n in args.counts:
        rows.append(run_one(f"lags {n}p", lag_problem(n)))
        print(f"# {rows[-1]}", flush=True)
        if args.all_members:
            rowmod.OUTLINE_ROWS = False
            try:
                rows.append(run_one(f"lags {n}p all members", lag_problem(n)))
            finally:
                rowmod.OUTLINE_ROWS = True
            print(f"# {rows[-1]}", flush=True)
    if args.high_order:
        for n in args.counts:
            rows.append(run_one(f"degree-8 lags {n}p", lag_problem(n, high=True)))
            print(f"# {rows[-1]}", flush=True)
    if not args.no_motor:
        rows.append(run_one("DC motor 5p", motor_problem()))
        print(f"# {rows[-1]}", flush=True)
    print()
    _table(rows)
    base = next((r for r in rows if r["run"] == "lags 2p"), None)
    top = next((r for r in rows if r["run"] == "lags 8p"), None)
    motor = next((r for r in rows if r["run"] == "DC motor 5p"), None)
    ok = all(r["verdict"] == "feasible" for r in rows)
    if base and top:
        ok &= top["wall_s"] / base["wall_s"] <= 3.0
        print(
            f"\n8p/2p: wall {top['wall_s'] / base['wall_s']:.2f}, "
            f"CPU {top['cpu_s'] / base['cpu_s']:.2f} (acceptance: <= 3)"
        )
    if motor:
        ok &= motor["wall_s"] <= 30.0
        print(f"DC motor: {motor['wall_s']:.1f} s wall (acceptance: <= 30 s)")
    print("acceptance:", "met" if ok else "NOT met")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
