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


# -- planted-solution problems ---------------------------------------------------------------

_PLANTED_FAMILIES = (
    # (label, expression, parameter ranges (nominal value, relative spread), needs)
    ("unstable pole", "k/((s - a)*(s + b))", {"k": (20.0, 2.0), "a": (1.0, 2.0),
                                              "b": (5.0, 1.5)}),
    ("two unstable poles", "k*(s + c)/((s - a)*(s - b)*(s + d))",
     {"k": (40.0, 1.5), "a": (0.5, 1.5), "b": (1.5, 1.3), "c": (1.0, 1.2), "d": (20.0, 1.3)}),
    ("unstable, lightly damped", "k/((s - a)*((s/w)^2 + 2*z*s/w + 1))",
     {"k": (10.0, 1.5), "a": (0.5, 1.5), "w": (20.0, 1.3), "z": (0.01, 2.0)}),
    ("RHP zero", "k*(1 - s/r)/((s + a)*(s + b))",
     {"k": (5.0, 2.0), "r": (5.0, 1.4), "a": (0.5, 2.0), "b": (3.0, 1.5)}),
    ("delay", "k*exp(-T*s)/((tau*s + 1)*(s/b + 1))",
     {"k": (2.0, 2.0), "T": (0.2, 1.5), "tau": (2.0, 1.5), "b": (20.0, 1.3)}),
    ("lightly damped mode", "k/(s*(s + a)*((s/w)^2 + 2*z*s/w + 1))",
     {"k": (10.0, 2.0), "a": (1.0, 1.5), "w": (15.0, 1.3), "z": (0.01, 2.0)}),
    ("integrating, RHP zero and delay", "k*(1 - s/r)*exp(-T*s)/(s*(s + a))",
     {"k": (1.0, 2.0), "r": (10.0, 1.3), "T": (0.05, 1.5), "a": (2.0, 1.5)}),
)
_PLANTED_STRUCTURES = (
    ("k*(s/z + 1)/(s/p + 1)", ("z", "p")),
    ("k*(s/z + 1)/(s*(s/p + 1))", ("z", "p")),
    ("k*(s/z1 + 1)*(s/z2 + 1)/(s*(s/p + 1))", ("z1", "z2", "p")),
    ("k*(s/z1 + 1)*(s/z2 + 1)/((s/p1 + 1)*(s/p2 + 1))", ("z1", "z2", "p1", "p2")),
)
PLANTED_LOOSEN_DB = 0.5
"""Each spec of a planted problem is the planted controller's own worst case plus this."""


def planted_problem(seed: int) -> tuple[dict, dict]:
    """A hard random problem with a known solution (feasible by construction).

    A plant family is drawn from hard classes — one or two open-loop unstable poles, lightly
    damped modes (ζ ≤ 0.02), right-half-plane zeros, exact delays; 2–5 uncertain parameters;
    as an interval family, a model list or a disk around a nominal — and a controller of a
    drawn structure is sampled until it stabilises every member.  The specs are that
    controller's own worst responses over the family (|T| everywhere, |S| per band below
    crossover, optionally |C·S|), each loosened by :data:`PLANTED_LOOSEN_DB`; the planted
    controller is then certified by the checker (the loosening grows by its worst excess
    until it passes), so every planted problem has a certified solution.

    Returns
    -------
    (dict, dict)
        The problem as parsed TOML (``problem_from_dict`` builds it) and the planted
        controller ``{"structure": ..., "values": {...}}``.
    """
    rng = np.random.default_rng(seed)
    for _ in range(200):
        out = _try_planted(rng, seed)
        if out is not None:
            return out
    raise RuntimeError(f"no planted problem for seed {seed}")  # pragma: no cover


def _try_planted(rng, seed: int):
    from .check import check_design
    from .check.checker import asymptotic_tails
    from .design import Design, RationalFunction
    from .synth.exchange import StabilityOracle

    label, expr, ranges = _PLANTED_FAMILIES[rng.integers(len(_PLANTED_FAMILIES))]
    names = list(ranges)
    n_unc = int(rng.integers(2, min(5, len(names)) + 1))
    uncertain = set(rng.choice(names, n_unc, replace=False).tolist()) | {"k"}
    params = {}
    for n, (nom, spread) in ranges.items():
        c = nom * float(np.exp(rng.uniform(-0.3, 0.3)))
        if n in uncertain:
            f = float(np.exp(rng.uniform(0.3, 1.0) * np.log(spread)))
            params[n] = [round(c / np.sqrt(f), 5), round(c * np.sqrt(f), 5)]
        else:
            params[n] = round(c, 5)
    form = rng.choice(["family", "family", "models", "disk"])
    plant: dict
    if form == "models":
        members = []
        for _ in range(int(rng.integers(3, 6))):
            env = {n: (float(np.exp(rng.uniform(np.log(v[0]), np.log(v[1]))))
                       if isinstance(v, list) else v) for n, v in params.items()}
            members.append(_substitute(expr, env))
        plant = {"models": members}
    elif form == "disk":
        env = {n: (float(np.sqrt(v[0] * v[1])) if isinstance(v, list) else v)
               for n, v in params.items()}
        wr = float(np.exp(rng.uniform(np.log(0.5), np.log(5.0))))
        plant = {"expr": _substitute(expr, env),
                 "uncertainty": {"kind": "multiplicative",
                                 "weight": f"0.1*(s/{wr:.4g} + 1)/(s/{20 * wr:.4g} + 1)",
                                 "points": 24}}
    else:
        plant = {"expr": expr, "params": params, "samples": 4}
    structure, freqs = _PLANTED_STRUCTURES[rng.integers(len(_PLANTED_STRUCTURES))]
    base = {"format": "qftsynth-problem/1", "name": f"planted-{seed}",
            "description": f"planted: {label} ({form}), controller {structure}",
            "plant": plant, "frequencies": {"design": [0.01, 0.1, 0.3, 1, 3, 10, 30, 100]},
            "spec": [{"kind": "stability", "bound": 2.0}],
            "controller": {"structure": structure,
                           "params": {"k": [1e-3, 1e5], **{f: [1e-3, 1e4] for f in freqs}}},
            "solver": {"seed": 0, "time_limit": 120}}
    problem = problem_from_dict(base)
    oracle = StabilityOracle(problem.plant.rational_models()
                             if problem.plant.has_rational_members
                             else [problem.plant.nominal_model()])
    st = problem.controller
    values = None
    for _ in range(300):
        v = {"k": float(np.exp(rng.uniform(np.log(1e-2), np.log(1e3))))}
        for f in freqs:
            v[f] = float(np.exp(rng.uniform(np.log(0.05), np.log(200.0))))
        num, den = st.coefficients(v)
        if oracle(num, den):
            values = v
            break
    if values is None:
        return None
    num, den = st.rational(values)
    design = Design(problem=base["name"], controller=RationalFunction.from_arrays(num, den),
                    name="planted")
    # screen on the design sample first: a barely stabilising planted controller (|T| > 10)
    # makes a degenerate problem, and the full evaluation below is the expensive part
    w0 = np.logspace(-3, 3, 300)
    with np.errstate(all="ignore"):
        L = problem.plant.response(w0) * st.frequency_response(w0, values)[None, :]
        if not np.all(np.abs(L / (1 + L)) <= 10):
            return None
    # the planted controller's own worst cases on the checker's grid and sample, with the
    # tails past the loop's poles and zeros where the checker verifies the specs without band
    w = problem.check_grid()
    sample = problem.plant.resample(random=problem.check.plants, seed=problem.check.seed)
    roots = [np.roots(num), np.roots(den)]
    for m in (sample.rational_models() if sample.has_rational_members else []):
        roots += [np.roots(m.num), np.roots(m.den)]
    w = np.union1d(w, asymptotic_tails(roots, w[0], w[-1]))
    P = sample.response(w)
    C = st.frequency_response(w, values)
    with np.errstate(all="ignore"):
        S = 1.0 / (1.0 + P * C[None, :])
    T = 1.0 - S
    if not (np.all(np.isfinite(S))):
        return None
    loosen = 10 ** (PLANTED_LOOSEN_DB / 20)
    L0 = problem.plant.nominal_response(w) * C
    cross = w[np.argmax(np.abs(L0) < 1)] if np.any(np.abs(L0) < 1) else w[-1]
    specs = [{"kind": "stability", "bound": float(np.max(np.abs(T)) * loosen),
              "name": "|T|"}]
    edges = np.logspace(np.log10(w[0]), np.log10(max(cross / 2, w[0] * 3)), 4)
    for a, b in zip(edges[:-1], edges[1:]):
        m = (w >= a) & (w <= b)
        if m.any():
            specs.append({"kind": "output_disturbance",
                          "bound": float(np.max(np.abs(S[:, m])) * loosen),
                          "band": [float(a), float(b)], "name": f"|S| {a:.3g}..{b:.3g}"})
    if rng.random() < 0.3:
        specs.append({"kind": "control_effort",
                      "bound": float(np.max(np.abs(C[None, :] * S)) * loosen), "name": "|CS|"})
    if float(np.max(np.abs(T))) > 10:
        return None                              # a barely stabilising planted controller
    data = dict(base, spec=specs)
    for _ in range(4):
        problem = problem_from_dict(data)
        cert = check_design(problem, design)
        if cert.passed:
            return data, {"structure": structure, "values": values,
                          "hf_gain_db": float(20 * np.log10(abs(num[0] / den[0])))}
        if not cert.stable:
            return None
        worst = max(r.worst_excess_db for r in cert.specs)
        f = 10 ** ((max(worst, 0) + 0.05) / 20)
        for s in data["spec"]:
            s["bound"] = float(s["bound"] * f)
    return None


def _substitute(expr: str, env: dict) -> str:
    """The expression with parameters replaced by numbers (whole-word replacement)."""
    import re

    def rep(m):
        n = m.group(0)
        return f"({env[n]:.6g})" if n in env else n

    return re.sub(r"[A-Za-z_][A-Za-z_0-9]*", rep, expr)
