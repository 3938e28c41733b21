"""Random, well-posed QFT problems for property tests and hardening runs.

``random_problem(seed)`` draws a plant family, specs and a controller structure from small,
documented distributions.  Many are feasible, some are not; the property under test is that a
problem ``synthesize`` calls feasible passes an independent re-check with a fresh seed and a
denser grid.
"""

from __future__ import annotations

import numpy as np

from .problem import Problem, problem_from_dict

__all__ = ["random_problem", "key_paths", "BASE_PROBLEM"]

_PLANTS = [
    ("k/(s*(s+a))", {"k": (0.5, 20.0), "a": (0.5, 10.0)}),
    ("k/((s+a)*(s+b))", {"k": (1.0, 50.0), "a": (0.2, 5.0), "b": (5.0, 40.0)}),
    ("k*a/(s*(s+a))", {"k": (1.0, 10.0), "a": (1.0, 10.0)}),
    ("k/(s^2 + 2*z*w*s + w^2)", {"k": (1.0, 10.0), "z": (0.05, 0.7), "w": (0.5, 5.0)}),
]
_STRUCTURES = [
    ("k*(s/z + 1)/(s/p + 1)", {"k": [1e-3, 1e5], "z": [1e-2, 1e3], "p": [1e-1, 1e4]}),
    ("k*(s/z + 1)/(s*(s/p + 1))", {"k": [1e-3, 1e5], "z": [1e-2, 1e3], "p": [1e-1, 1e4]}),
]


BASE_PROBLEM = {
    "format": "qftsynth-problem/1", "name": "fz",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.2}],
    "controller": {"structure": "k*(s/z+1)/(s/p+1)",
                   "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]}}}
"""A small valid problem (as parsed TOML) that mutation-based hardening starts from; copy it."""


def random_problem(seed: int) -> Problem:
    """A random problem: interval plant, |T| bound, optional sensitivity bound, lead/PI-lead."""
    rng = np.random.default_rng(seed)
    expr, ranges = _PLANTS[rng.integers(len(_PLANTS))]
    params = {}
    for name, (lo, hi) in ranges.items():
        a = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        b = float(a * np.exp(rng.uniform(0.1, 1.0)))
        params[name] = [round(a, 4), round(min(b, hi * 3), 4)]
    structure, sparams = _STRUCTURES[rng.integers(len(_STRUCTURES))]
    specs = [{"kind": "stability", "bound": round(float(rng.uniform(1.1, 2.0)), 3)}]
    if rng.random() < 0.6:
        specs.append({"kind": "output_disturbance",
                      "bound": round(float(rng.uniform(0.05, 0.5)), 3),
                      "band": [0, round(float(rng.uniform(0.2, 2.0)), 3)]})
    design = sorted({round(float(x), 3) for x in np.exp(rng.uniform(np.log(0.1), np.log(50),
                                                                    5))})
    return problem_from_dict({
        "format": "qftsynth-problem/1", "name": f"random-{seed}",
        "plant": {"expr": expr, "params": params, "samples": 4},
        "frequencies": {"design": design},
        "spec": specs,
        "controller": {"structure": structure, "params": sparams},
        "solver": {"seed": 0, "time_limit": 60},
    })


def key_paths(data, prefix: tuple = ()):
    """Every key path of nested dicts/lists (for mutation-based hardening of file formats)."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield prefix + (k,)
            yield from key_paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield prefix + (i,)
            yield from key_paths(v, prefix + (i,))
