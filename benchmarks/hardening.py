"""Hardening run: counts for malformed inputs and for feasibility claims.

Run: ``python benchmarks/hardening.py [N_MALFORMED] [N_PROBLEMS]``.  Prints one JSON object:
malformed inputs tried / crashes (an exception other than InputError) / hangs (over the time
limit); random problems tried / claimed feasible / false claims (a feasible design that fails an
independent re-check with a fresh seed and a denser grid).
"""

from __future__ import annotations

import copy
import json
import random
import sys
import time

from qftsynth.check import check_design
from qftsynth.errors import InfeasibleError, InputError, SolverError
from qftsynth.expr import parse_expression
from qftsynth.problem import problem_from_dict
from qftsynth.randomproblems import BASE_PROBLEM, key_paths, random_problem

HANG_S = 5.0
TOKENS = [
    "s",
    "k",
    "a",
    "1",
    "2.5",
    "1e-3",
    "1e308",
    "+",
    "-",
    "*",
    "/",
    "^",
    "**",
    "(",
    ")",
    "exp(",
    "lead(",
    "notch(",
    "pid(",
    ",",
    " ",
    ".",
    "é",
    "nan",
    "inf",
    "0",
    "((((",
    "))))",
    "-" * 50,
    "s^64",
    "s^65",
    "exp(-1e9*s)",
]
BASE = BASE_PROBLEM
JUNK = [
    None,
    True,
    -1,
    0,
    1e308,
    float("nan"),
    float("inf"),
    "",
    "x",
    "s^s",
    [1],
    [2, 1],
    [1, float("inf")],
    {},
    {"a": 1},
    "é",
    "1/(s-s)",
    [0.0, 0.0],
    10**30,
    "k*s^3",
]


def malformed(n: int, seed: int = 0) -> dict:
    rng = random.Random(seed)
    paths = list(key_paths(BASE))
    tried = crashes = hangs = 0
    examples = []
    for i in range(n):
        t = time.perf_counter()
        try:
            if i % 2:
                text = "".join(rng.choice(TOKENS) for _ in range(rng.randint(0, 30)))
                tried += 1
                e = parse_expression(text)
                e.rational({p: 1.5 for p in e.parameters})
            else:
                d = copy.deepcopy(BASE)
                for _ in range(rng.randint(1, 3)):
                    path = rng.choice(paths)
                    cur = d
                    try:
                        for p in path[:-1]:
                            cur = cur[p]
                        if rng.random() < 0.3 and isinstance(cur, dict):
                            cur.pop(path[-1], None)
                        else:
                            cur[path[-1]] = copy.deepcopy(rng.choice(JUNK))
                    except (KeyError, IndexError, TypeError):
                        pass
                tried += 1
                problem_from_dict(d)
        except InputError:
            pass
        except Exception as err:  # noqa: BLE001 - counting crashes is the point
            crashes += 1
            examples.append(f"{type(err).__name__}: {err}"[:200])
        if time.perf_counter() - t > HANG_S:
            hangs += 1
    return {
        "malformed_tried": tried,
        "crashes": crashes,
        "hangs": hangs,
        "crash_examples": examples[:5],
    }


def feasibility(n: int) -> dict:
    from qftsynth.synth import synthesize

    tried = feasible = infeasible = failed = false_claims = 0
    for seed in range(n):
        problem = random_problem(seed)
        tried += 1
        try:
            design = synthesize(problem)
        except InfeasibleError:
            infeasible += 1
            continue
        except SolverError:
            failed += 1
            continue
        if design.status != "feasible":
            continue
        feasible += 1
        cert = check_design(
            problem, design, seed=10_000 + seed, plants=4000, points=2 * problem.check.points
        )
        if not cert.passed:
            false_claims += 1
    return {
        "problems_tried": tried,
        "claimed_feasible": feasible,
        "infeasible": infeasible,
        "solver_failures": failed,
        "false_feasible_claims": false_claims,
    }


if __name__ == "__main__":
    n_bad = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    n_prob = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    print(json.dumps({**malformed(n_bad), **feasibility(n_prob)}, indent=2))
