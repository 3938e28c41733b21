"""Random, well-posed QFT problems for property tests and hardening runs.

``random_problem(seed)`` draws a plant family, specs and a controller structure from small,
documented distributions.  Many are feasible, some are not; the property under test is that a
problem ``synthesize`` calls feasible passes an independent re-check with a fresh seed and a
denser grid.

``planted_problem(seed)`` and ``planted_tracking_problem(seed)`` draw hard problems with a
known solution instead — a controller (and, for the two-degree-of-freedom ones, a
prefilter) that the checker certifies — so every verdict but "feasible" is the engine's
failure.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .problem import Problem, problem_from_dict

__all__ = [
    "random_problem",
    "key_paths",
    "BASE_PROBLEM",
    "planted_problem",
    "planted_tracking_problem",
    "fit_tracking_bounds",
]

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
    "format": "qftsynth-problem/1",
    "name": "fz",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.2}],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
"""A small valid problem (as parsed TOML) that mutation-based hardening starts from; copy it."""


def random_problem(seed: int) -> Problem:
    """A random problem: interval plant, |T| bound, optional sensitivity bound, lead/PI-lead.

    Parameters
    ----------
    seed : int
        Seed of the draw; the problem is named ``random-<seed>``.

    Returns
    -------
    Problem
        A validated problem with a 60 s time limit (feasibility is not known).
    """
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
        specs.append(
            {
                "kind": "output_disturbance",
                "bound": round(float(rng.uniform(0.05, 0.5)), 3),
                "band": [0, round(float(rng.uniform(0.2, 2.0)), 3)],
            }
        )
    design = sorted({round(float(x), 3) for x in np.exp(rng.uniform(np.log(0.1), np.log(50), 5))})
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": f"random-{seed}",
            "plant": {"expr": expr, "params": params, "samples": 4},
            "frequencies": {"design": design},
            "spec": specs,
            "controller": {"structure": structure, "params": sparams},
            "solver": {"seed": 0, "time_limit": 60},
        }
    )


def key_paths(data, prefix: tuple = ()):
    """Every key path of nested dicts/lists (for mutation-based hardening of file formats).

    Parameters
    ----------
    data : dict, list or scalar
        A parsed TOML/JSON document.
    prefix : tuple
        The path of ``data`` itself.

    Yields
    ------
    tuple
        Each key path (dict keys and list indices), parents before their children.
    """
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
    ("unstable pole", "k/((s - a)*(s + b))", {"k": (20.0, 2.0), "a": (1.0, 2.0), "b": (5.0, 1.5)}),
    (
        "two unstable poles",
        "k*(s + c)/((s - a)*(s - b)*(s + d))",
        {"k": (40.0, 1.5), "a": (0.5, 1.5), "b": (1.5, 1.3), "c": (1.0, 1.2), "d": (20.0, 1.3)},
    ),
    (
        "unstable, lightly damped",
        "k/((s - a)*((s/w)^2 + 2*z*s/w + 1))",
        {"k": (10.0, 1.5), "a": (0.5, 1.5), "w": (20.0, 1.3), "z": (0.01, 2.0)},
    ),
    (
        "RHP zero",
        "k*(1 - s/r)/((s + a)*(s + b))",
        {"k": (5.0, 2.0), "r": (5.0, 1.4), "a": (0.5, 2.0), "b": (3.0, 1.5)},
    ),
    (
        "delay",
        "k*exp(-T*s)/((tau*s + 1)*(s/b + 1))",
        {"k": (2.0, 2.0), "T": (0.2, 1.5), "tau": (2.0, 1.5), "b": (20.0, 1.3)},
    ),
    (
        "lightly damped mode",
        "k/(s*(s + a)*((s/w)^2 + 2*z*s/w + 1))",
        {"k": (10.0, 2.0), "a": (1.0, 1.5), "w": (15.0, 1.3), "z": (0.01, 2.0)},
    ),
    (
        "integrating, RHP zero and delay",
        "k*(1 - s/r)*exp(-T*s)/(s*(s + a))",
        {"k": (1.0, 2.0), "r": (10.0, 1.3), "T": (0.05, 1.5), "a": (2.0, 1.5)},
    ),
)
_PLANTED_STRUCTURES = (
    ("k*(s/z + 1)/(s/p + 1)", ("z", "p")),
    ("k*(s/z + 1)/(s*(s/p + 1))", ("z", "p")),
    ("k*(s/z1 + 1)*(s/z2 + 1)/(s*(s/p + 1))", ("z1", "z2", "p")),
    ("k*(s/z1 + 1)*(s/z2 + 1)/((s/p1 + 1)*(s/p2 + 1))", ("z1", "z2", "p1", "p2")),
)
PLANTED_LOOSEN_DB = 0.5
"""Each spec of a planted problem is the planted controller's own worst case plus this."""
_PLANTED_DESIGN_FREQUENCIES = (0.01, 0.1, 0.3, 1, 3, 10, 30, 100)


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

    Parameters
    ----------
    seed : int
        Seed of every random choice: the same seed gives the same problem.

    Returns
    -------
    (dict, dict)
        The problem as parsed TOML (``problem_from_dict`` builds it) and the planted
        controller ``{"structure": ..., "values": {...}}``.
    """
    return _first_draw(_try_planted, seed, "planted problem")


def _first_draw(try_draw, seed: int, what: str):
    """The first of up to 200 draws of ``try_draw(rng, seed)`` that is not None."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        out = try_draw(rng, seed)
        if out is not None:
            return out
    raise RuntimeError(f"no {what} for seed {seed}")  # pragma: no cover


def _try_planted(rng, seed: int):
    from .design import Design, RationalFunction

    label, form, plant = _draw_family(rng)
    structure, freqs = _PLANTED_STRUCTURES[rng.integers(len(_PLANTED_STRUCTURES))]
    base: dict[str, Any] = {
        "format": "qftsynth-problem/1",
        "name": f"planted-{seed}",
        "description": f"planted: {label} ({form}), controller {structure}",
        "plant": plant,
        "frequencies": {"design": list(_PLANTED_DESIGN_FREQUENCIES)},
        "spec": [{"kind": "stability", "bound": 2.0}],
        "controller": {
            "structure": structure,
            "params": {"k": [1e-3, 1e5], **{f: [1e-3, 1e4] for f in freqs}},
        },
        "solver": {"seed": 0, "time_limit": 120},
    }
    problem = problem_from_dict(base)
    st = problem.controller
    assert st is not None  # base has a [controller]
    values = _stabilising_values(rng, problem, freqs)
    if values is None:
        return None
    num, den = st.rational(values)
    design = Design(
        problem=base["name"], controller=RationalFunction.from_arrays(num, den), name="planted"
    )
    specs = _loop_specs(rng, problem, values)
    if specs is None:
        return None
    data = dict(base, spec=specs)
    if not _certify_loosening(data, design):
        return None
    return data, {
        "structure": structure,
        "values": values,
        "hf_gain_db": float(20 * np.log10(abs(num[0] / den[0]))),
    }


def _draw_family(rng) -> tuple[str, str, dict]:
    """A hard plant family of :data:`_PLANTED_FAMILIES`: (label, form, ``[plant]`` table)."""
    label, expr, ranges = _PLANTED_FAMILIES[rng.integers(len(_PLANTED_FAMILIES))]
    names = list(ranges)
    n_unc = int(rng.integers(2, min(5, len(names)) + 1))
    uncertain = set(rng.choice(names, n_unc, replace=False).tolist()) | {"k"}
    params: dict[str, float | list[float]] = {}
    for n, (nom, spread) in ranges.items():
        c = nom * float(np.exp(rng.uniform(-0.3, 0.3)))
        if n in uncertain:
            f = float(np.exp(rng.uniform(0.3, 1.0) * np.log(spread)))
            params[n] = [round(c / np.sqrt(f), 5), round(c * np.sqrt(f), 5)]
        else:
            params[n] = round(c, 5)
    form = str(rng.choice(["family", "family", "models", "disk"]))
    plant: dict
    if form == "models":
        members = []
        for _ in range(int(rng.integers(3, 6))):
            env = {
                n: (
                    float(np.exp(rng.uniform(np.log(v[0]), np.log(v[1]))))
                    if isinstance(v, list)
                    else v
                )
                for n, v in params.items()
            }
            members.append(_substitute(expr, env))
        plant = {"models": members}
    elif form == "disk":
        env = {
            n: (float(np.sqrt(v[0] * v[1])) if isinstance(v, list) else v)
            for n, v in params.items()
        }
        wr = float(np.exp(rng.uniform(np.log(0.5), np.log(5.0))))
        plant = {
            "expr": _substitute(expr, env),
            "uncertainty": {
                "kind": "multiplicative",
                "weight": f"0.1*(s/{wr:.4g} + 1)/(s/{20 * wr:.4g} + 1)",
                "points": 24,
            },
        }
    else:
        plant = {"expr": expr, "params": params, "samples": 4}
    return label, form, plant


def _stabilising_values(rng, problem: Problem, freqs) -> dict[str, float] | None:
    """Random controller values (gain ``k`` and corner frequencies ``freqs``, log-uniform)
    that stabilise every rational member of the family (the nominal for a disk), or None."""
    from .synth.oracle import StabilityOracle

    oracle = StabilityOracle(
        problem.plant.rational_models()
        if problem.plant.has_rational_members
        else [problem.plant.nominal_model()]
    )
    st = problem.controller
    assert st is not None  # a planted problem has a [controller]
    for _ in range(300):
        v = {"k": float(np.exp(rng.uniform(np.log(1e-2), np.log(1e3))))}
        for f in freqs:
            v[f] = float(np.exp(rng.uniform(np.log(0.05), np.log(200.0))))
        num, den = st.coefficients(v)
        if oracle(num, den):
            return v
    return None


def _loop_specs(rng, problem: Problem, values: dict[str, float]) -> list[dict] | None:
    """The planted controller's own |T|, banded low-frequency |S| and (sometimes) |C·S|
    specs, each loosened by :data:`PLANTED_LOOSEN_DB`; None for a degenerate controller."""
    from .check import asymptotic_tails

    st = problem.controller
    assert st is not None  # a planted problem has a [controller]
    num, den = st.rational(values)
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
    for m in sample.rational_models() if sample.has_rational_members else []:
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
    specs = [{"kind": "stability", "bound": float(np.max(np.abs(T)) * loosen), "name": "|T|"}]
    edges = np.logspace(np.log10(w[0]), np.log10(max(cross / 2, w[0] * 3)), 4)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (w >= a) & (w <= b)
        if m.any():
            specs.append(
                {
                    "kind": "output_disturbance",
                    "bound": float(np.max(np.abs(S[:, m])) * loosen),
                    "band": [float(a), float(b)],
                    "name": f"|S| {a:.3g}..{b:.3g}",
                }
            )
    if rng.random() < 0.3:
        specs.append(
            {
                "kind": "control_effort",
                "bound": float(np.max(np.abs(C[None, :] * S)) * loosen),
                "name": "|CS|",
            }
        )
    if float(np.max(np.abs(T))) > 10:
        return None  # a barely stabilising planted controller
    return specs


def _certify_loosening(data: dict, design, *, tracking_margin_db: float | None = None) -> bool:
    """Certify the planted design on ``data`` (in place), loosening the upper-bound specs.

    The specs were fitted on the checker's grid, but its zoom and exact disk extremes may
    find a slightly worse point: every ``bound`` grows by the worst excess (a few rounds).
    Tracking bounds are never loosened — with ``tracking_margin_db`` the planted pair must
    meet them by that margin at the checker's worst point, else the draw is rejected.
    """
    from .check import check_design

    for _ in range(4):
        problem = problem_from_dict(data)
        cert = check_design(problem, design)
        if not cert.stable:
            return False
        tracking = [r for r in cert.specs if r.kind == "tracking"]
        if tracking_margin_db is not None and any(
            not r.worst_excess_db <= -tracking_margin_db for r in tracking
        ):
            return False
        if cert.passed:
            return True
        worst = max(r.worst_excess_db for r in cert.specs if r.kind != "tracking")
        f = 10 ** ((max(worst, 0) + 0.05) / 20)
        for s in data["spec"]:
            if "bound" in s:
                s["bound"] = float(s["bound"] * f)
    return False


# -- planted two-degree-of-freedom problems ----------------------------------------------------

_TRACKING_STRUCTURES = (
    # (class, label, structure, corner-frequency parameters)
    (
        "rich",
        "two zeros, three poles with integrator",
        "k*(s/z1 + 1)*(s/z2 + 1)/(s*(s/p1 + 1)*(s/p2 + 1))",
        ("z1", "z2", "p1", "p2"),
    ),
    (
        "low-order",
        "lead-lag",
        "k*(s/z1 + 1)*(s/z2 + 1)/((s/p1 + 1)*(s/p2 + 1))",
        ("z1", "z2", "p1", "p2"),
    ),
    ("low-order", "filtered PID", "k*(s/z1 + 1)*(s/z2 + 1)/(s*(s/p + 1))", ("z1", "z2", "p")),
)
_PREFILTERS = {
    1: ("1/(s/pf + 1)", {"pf": [1e-3, 1e4]}),
    2: ("1/((s/wf)^2 + 2*zf*s/wf + 1)", {"wf": [1e-3, 1e4], "zf": [0.2, 3.0]}),
}
TRACKING_MARGIN_DB = 0.3
"""The planted pair meets the fitted tracking bounds by at least this (|F·T| ≤ T_U − margin
and ≥ T_L + margin, in dB, at every checked frequency and member)."""
TRACKING_FIT_SLACK_DB = 0.05
"""Fitted on the envelope plus margin plus this, so the 6-digit bound coefficients and the
checker's points between the fitting grid's keep the margin."""


def planted_tracking_problem(seed: int) -> tuple[dict, dict]:
    """A hard random two-degree-of-freedom problem with a known (C, F) (feasible by construction).

    The plant family is drawn as in :func:`planted_problem` (unstable poles, lightly damped
    modes, right-half-plane zeros, delays; interval family, model list or disk).  The
    controller is of a *rich* structure (two zeros, three poles with an integrator) or a
    *low-order* one (lead-lag, filtered PID), sampled until it stabilises every member; the
    prefilter is ``1/(s/pf + 1)`` or ``1/((s/wf)^2 + 2*zf*s/wf + 1)`` with its corner drawn
    around the nominal closed-loop bandwidth.  The specs are the planted controller's |T|,
    low-frequency |S| (and sometimes |C·S|) as in :func:`planted_problem`, plus tracking
    bounds ``T_L ≤ |F·P·C·S| ≤ T_U`` on ``[0.01, ω_b]`` (``ω_b`` the nominal |F·T| -3 dB
    frequency): rational expressions fitted one-sidedly around the planted pair's envelope
    over the family (:func:`fit_tracking_bounds`).  The draw is kept only when the checker
    certifies the planted (C, F) with the tracking bounds met by at least
    :data:`TRACKING_MARGIN_DB`.

    Parameters
    ----------
    seed : int
        Seed of the draw; the same seed gives the same problem.

    Returns
    -------
    (dict, dict)
        The problem as parsed TOML (``problem_from_dict`` builds it; ``[prefilter]`` states
        F's structure) and the planted pair ``{"structure", "values", "hf_gain_db", "class",
        "controller", "prefilter": {"structure", "values", "order"}, "tracking_fit"}``.
    """
    return _first_draw(_try_planted_tracking, seed, "planted tracking problem")


def _try_planted_tracking(rng, seed: int):
    from .design import Design, RationalFunction

    label, form, plant = _draw_family(rng)
    # rich and low-order controllers equally often: the low-order ones are where the engine
    # was seen to fail, so they must not be a small minority of the benchmark
    rich = bool(rng.random() < 0.5)
    cls, clabel, structure, freqs = (
        _TRACKING_STRUCTURES[0] if rich else _TRACKING_STRUCTURES[1 + int(rng.integers(2))]
    )
    order = 1 + int(rng.integers(2))
    f_structure, f_params = _PREFILTERS[order]
    base: dict[str, Any] = {
        "format": "qftsynth-problem/1",
        "name": f"planted-tracking-{seed}",
        "description": f"planted 2-DOF: {label} ({form}), {cls} controller {clabel}, "
        f"prefilter order {order}",
        "plant": plant,
        "frequencies": {"design": list(_PLANTED_DESIGN_FREQUENCIES)},
        "spec": [{"kind": "stability", "bound": 2.0}],
        "controller": {
            "structure": structure,
            "params": {"k": [1e-3, 1e5], **{f: [1e-3, 1e4] for f in freqs}},
        },
        "prefilter": {
            "structure": f_structure,
            "params": {k: list(v) for k, v in f_params.items()},
        },
        "solver": {"seed": 0, "time_limit": 120},
    }
    problem = problem_from_dict(base)
    values = _stabilising_values(rng, problem, freqs)
    if values is None:
        return None
    specs = _loop_specs(rng, problem, values)
    if specs is None:
        return None
    st, pf = problem.controller, problem.prefilter
    assert st is not None and pf is not None  # base has a [controller] and a [prefilter]
    num, den = st.rational(values)
    # the prefilter's corner around the nominal closed-loop bandwidth: well below it F alone
    # shapes the tracking response, well above it F does nothing
    w = np.logspace(-3, 3, 1200)
    with np.errstate(all="ignore"):
        L0 = problem.plant.nominal_response(w) * st.frequency_response(w, values)
        t0 = np.abs(L0 / (1 + L0))
    wb = _bandwidth(w, t0)
    if wb is None or not t0[0] >= 0.5:
        # a reference the loop passes at less than half its size at low frequency (a
        # lead-lag of low gain) is no tracking problem
        return None
    if order == 1:
        f_values = {"pf": wb * float(np.exp(rng.uniform(np.log(0.5), np.log(3.0))))}
    else:
        f_values = {
            "wf": wb * float(np.exp(rng.uniform(np.log(0.7), np.log(3.0)))),
            "zf": float(rng.uniform(0.5, 1.2)),
        }
    f_num, f_den = pf.rational(f_values)
    design = Design(
        problem=base["name"],
        controller=RationalFunction.from_arrays(num, den),
        prefilter=RationalFunction.from_arrays(f_num, f_den),
        name="planted",
    )
    with np.errstate(all="ignore"):
        w_hi = _bandwidth(w, t0 * np.abs(pf.frequency_response(w, f_values)))
    if w_hi is None or not 0.1 <= w_hi <= 100:
        return None  # too narrow a band (or none) to make a tracking spec
    band = (0.01, float(f"{w_hi:.4g}"))
    lo_db, hi_db, w_fit = _tracking_envelope(base, specs, design, band)
    upper, u_gap = fit_tracking_bounds(
        w_fit, hi_db + TRACKING_MARGIN_DB + TRACKING_FIT_SLACK_DB, side="upper"
    )
    lower, l_gap = fit_tracking_bounds(
        w_fit, lo_db - TRACKING_MARGIN_DB - TRACKING_FIT_SLACK_DB, side="lower"
    )
    tracking = {
        "kind": "tracking",
        "lower": lower,
        "upper": upper,
        "band": list(band),
        "name": "tracking",
    }
    data = dict(base, spec=specs + [tracking])
    # the margin on a grid denser than the fit's, then the checker itself (with its zoom)
    if (
        _tracking_excess_db(data, design, np.logspace(np.log10(band[0]), np.log10(band[1]), 3000))
        > -TRACKING_MARGIN_DB
    ):
        return None
    if not _certify_loosening(data, design, tracking_margin_db=TRACKING_MARGIN_DB):
        return None
    return data, {
        "structure": structure,
        "values": values,
        "hf_gain_db": float(20 * np.log10(abs(num[0] / den[0]))),
        "class": cls,
        "controller": clabel,
        "prefilter": {"structure": f_structure, "values": f_values, "order": order},
        "tracking_fit": {"upper_mean_gap_db": u_gap, "lower_mean_gap_db": l_gap},
    }


def _bandwidth(w: np.ndarray, mag: np.ndarray) -> float | None:
    """The first frequency where ``mag`` is below its low-frequency level −3 dB (None when it
    never is on ``w``, or the response is not finite there)."""
    below = mag < mag[0] / np.sqrt(2)
    if not below.any() or not np.all(np.isfinite(mag)):
        return None
    return float(w[int(np.argmax(below))])


def _tracking_envelope(
    base: dict, specs: list[dict], design, band: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest and largest |F·P·C·S| (dB) of ``design`` over the checker's sample, per ω.

    The checker's own evaluation (:func:`~qftsynth.check.worst_excess`) of two one-sided
    probes with unit bounds gives the envelope exactly as the checker will see it — on sampled
    members, model lists and (exactly) on disks alike.  The grid is the checker's default grid
    inside the band plus a dense log grid of the band.
    """
    from .check import checker_sample, worst_excess

    probes = [
        {"kind": "tracking", "upper": 1.0, "band": list(band)},
        {"kind": "tracking", "lower": 1.0, "band": list(band)},
    ]
    problem = problem_from_dict(dict(base, spec=specs + probes))
    w = problem.check_grid()
    w = np.union1d(
        w[(w >= band[0]) & (w <= band[1])], np.logspace(np.log10(band[0]), np.log10(band[1]), 400)
    )
    worst, _ = worst_excess(list(problem.all_specs)[-2:], design, checker_sample(problem), w)
    # a grid end a rounding error outside the band is not evaluated (−inf): not a level
    keep = np.isfinite(worst).all(axis=0)
    return -worst[1, keep], worst[0, keep], w[keep]


def _tracking_excess_db(data: dict, design, w: np.ndarray) -> float:
    """Worst excess (dB) of the tracking spec of ``data`` on the grid ``w`` (checker sample)."""
    from .check import checker_sample, worst_excess

    problem = problem_from_dict(data)
    spec = [s for s in problem.all_specs if s.kind == "tracking"]
    worst, _ = worst_excess(spec, design, checker_sample(problem), w)
    return float(np.max(worst))


def fit_tracking_bounds(
    omega: np.ndarray, target_db: np.ndarray, *, side: str
) -> tuple[str, float]:
    """A low-order rational bound on one side of ``target_db`` over ``omega``.

    ``side="upper"``: ``g·(s/z + 1)/((s/wn)^2 + 2ζ·s/wn + 1)`` (a zero lets it follow a
    resonance peak) with ``|·| ≥ target`` everywhere; ``side="lower"``:
    ``g/(((s/wn)^2 + 2ζ·s/wn + 1)·(s/p + 1))`` with ``|·| ≤ target``.  For each shape the
    gain is the tightest one keeping the bound on its side (the largest/smallest ratio over
    the grid), and the shape's corners and damping minimise the mean gap in dB
    (Nelder–Mead from a few deterministic starts around the target's −3 dB frequency).

    Parameters
    ----------
    omega : ndarray
        Frequencies (rad/s) of the fit.
    target_db : ndarray
        The level the bound must stay above (``upper``) or below (``lower``), dB.
    side : {"upper", "lower"}

    Returns
    -------
    (str, float)
        The bound as an expression in ``s`` (6 significant digits) and its mean gap (dB).
    """
    from scipy.optimize import minimize

    if side not in ("upper", "lower"):
        raise ValueError(f"side must be 'upper' or 'lower', got {side!r}")
    w = np.asarray(omega, dtype=float)
    target = np.asarray(target_db, dtype=float)
    s = 1j * w
    sign = 1.0 if side == "upper" else -1.0

    def shape(theta):
        a, wn, zeta = np.exp(np.clip(theta, [-9, -9, np.log(0.05)], [12, 12, np.log(5.0)]))
        second = (s / wn) ** 2 + 2 * zeta * s / wn + 1
        h = (s / a + 1) / second if side == "upper" else 1 / (second * (s / a + 1))
        return 20 * np.log10(np.abs(h)), (a, wn, zeta)

    def gain_and_gap(theta):
        db, _ = shape(theta)
        # the tightest gain on the bound's side of the target
        g = np.max(target - db) if side == "upper" else np.min(target - db)
        return g, sign * (db + g - target)

    def cost(theta):
        return float(np.mean(gain_and_gap(theta)[1]))

    level = target[0]
    k3 = np.flatnonzero(target < level - 3)
    w3 = float(w[k3[0]]) if k3.size else float(w[-1])
    best = None
    for wn0 in (w3 / 2, w3, 2 * w3):
        for zeta0 in (0.5, 1.0):
            for a0 in (wn0, 4 * wn0):
                r = minimize(
                    cost,
                    np.log([a0, wn0, zeta0]),
                    method="Nelder-Mead",
                    options={"xatol": 1e-4, "fatol": 1e-5, "maxiter": 800},
                )
                if best is None or r.fun < best.fun:
                    best = r
    assert best is not None  # the loops above ran
    g_db, gap = gain_and_gap(best.x)
    _, (a, wn, zeta) = shape(best.x)
    g = 10 ** (g_db / 20)
    second = f"((s/{wn:.6g})^2 + {2 * zeta:.6g}*s/{wn:.6g} + 1)"
    expr = (
        f"{g:.6g}*(s/{a:.6g} + 1)/{second}"
        if side == "upper"
        else f"{g:.6g}/({second}*(s/{a:.6g} + 1))"
    )
    return expr, float(np.mean(gap))


def _substitute(expr: str, env: dict) -> str:
    """The expression with parameters replaced by numbers (whole-word replacement)."""
    import re

    def rep(m):
        n = m.group(0)
        return f"({env[n]:.6g})" if n in env else n

    return re.sub(r"[A-Za-z_][A-Za-z_0-9]*", rep, expr)
