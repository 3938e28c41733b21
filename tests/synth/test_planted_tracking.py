"""Planted two-degree-of-freedom problems: feasible by construction, bounds around the pair.

:func:`qftsynth.randomproblems.planted_tracking_problem` draws a hard family, a controller
and a prefilter, and fits tracking bounds around the planted |F·T|; these tests hold it to
its promises without running synthesis (the benchmark ``benchmarks/planted.py --tracking``
does that).
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import Design, RationalFunction
from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.randomproblems import (
    TRACKING_MARGIN_DB,
    fit_tracking_bounds,
    planted_tracking_problem,
)

# seeds whose draws are quick (a model list or a disk: an interval family's 4^n members make
# the checker slower); between them rich and low-order controllers, first- and second-order
# prefilters, a lightly damped mode and a right-half-plane zero
SEEDS = (4, 10, 1)


@pytest.fixture(scope="module")
def planted() -> dict[int, tuple[dict, dict]]:
    return {seed: planted_tracking_problem(seed) for seed in SEEDS}


def _planted_design(problem, pair: dict) -> Design:
    num, den = problem.controller.rational(pair["values"])
    f_num, f_den = problem.prefilter.rational(pair["prefilter"]["values"])
    return Design(
        problem=problem.name,
        controller=RationalFunction.from_arrays(num, den),
        prefilter=RationalFunction.from_arrays(f_num, f_den),
    )


def test_the_draws_cover_the_classes_and_prefilter_orders(planted):
    classes = {pair["class"] for _, pair in planted.values()}
    orders = {pair["prefilter"]["order"] for _, pair in planted.values()}
    assert classes == {"rich", "low-order"} and orders == {1, 2}


@pytest.mark.parametrize("seed", SEEDS)
def test_the_planted_pair_is_certified_with_the_tracking_margin(planted, seed):
    data, pair = planted[seed]
    p = problem_from_dict(data)
    cert = check_design(p, _planted_design(p, pair))
    assert cert.passed
    tracking = [r for r in cert.specs if r.kind == "tracking"]
    assert len(tracking) == 1
    assert tracking[0].worst_excess_db <= -TRACKING_MARGIN_DB + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_the_tracking_bounds_bracket_the_planted_response(planted, seed):
    # evaluated here directly (not through the checker the generator uses): |F·P·C/(1+P·C)|
    # of every member of the checker's sample on a dense grid of the band; a disk's sample
    # is points of its boundary, inside the exact extremes the generator fitted to
    data, pair = planted[seed]
    p = problem_from_dict(data)
    spec = next(s for s in p.all_specs if s.kind == "tracking")
    lo, hi = spec.band
    w = np.logspace(math.log10(lo), math.log10(hi), 1500)
    sample = p.plant.resample(random=p.check.plants, seed=p.check.seed)
    P = sample.response(w)
    C = p.controller.frequency_response(w, pair["values"])
    F = p.prefilter.frequency_response(w, pair["prefilter"]["values"])
    ft_db = 20 * np.log10(np.abs(F * P * C / (1 + P * C)))
    assert np.all(np.isfinite(ft_db))
    upper_db = 20 * np.log10(spec.upper.magnitude(w))
    lower_db = 20 * np.log10(spec.lower.magnitude(w))
    tol = 1e-6
    assert np.all(upper_db >= ft_db.max(axis=0) + TRACKING_MARGIN_DB - tol)
    assert np.all(lower_db <= ft_db.min(axis=0) - TRACKING_MARGIN_DB + tol)
    # fitted, not merely valid: on average within a few dB of the envelope
    assert np.mean(upper_db - ft_db.max(axis=0)) < 4
    assert np.mean(ft_db.min(axis=0) - lower_db) < 4


@pytest.mark.parametrize("seed", SEEDS)
def test_the_problem_states_the_planted_structures(planted, seed):
    data, pair = planted[seed]
    p = problem_from_dict(data)
    assert data["controller"]["structure"] == pair["structure"]
    assert data["prefilter"]["structure"] == pair["prefilter"]["structure"]
    for st, values in ((p.controller, pair["values"]), (p.prefilter, pair["prefilter"]["values"])):
        assert set(values) == set(st.parameter_names)
        for name, v in values.items():
            a, b = st.ranges[name]
            assert a <= v <= b, (name, v, a, b)
    kinds = [s.kind for s in p.all_specs]
    assert "stability" in kinds and "output_disturbance" in kinds and "tracking" in kinds


def _toml(value) -> str:
    """A TOML value (inline tables and arrays) of the parsed-TOML ``value``."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    return repr(value)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_problem_file_round_trips(planted, seed, tmp_path):
    data, pair = planted[seed]
    path = tmp_path / f"{data['name']}.toml"
    path.write_text("\n".join(f"{k} = {_toml(v)}" for k, v in data.items()) + "\n")
    assert tomllib.loads(path.read_text()) == json.loads(json.dumps(data))
    p = load_problem(path)
    q = problem_from_dict(data)
    assert p.name == q.name and p.prefilter is not None
    assert [s.to_json() for s in p.all_specs] == [s.to_json() for s in q.all_specs]
    assert check_design(p, _planted_design(p, pair)).passed


def test_the_same_seed_gives_the_same_problem(planted):
    data, pair = planted_tracking_problem(SEEDS[0])
    assert json.dumps([data, pair], sort_keys=True) == json.dumps(
        list(planted[SEEDS[0]]), sort_keys=True
    )


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_fitted_bounds_stay_on_their_side(side):
    from qftsynth.expr import parse_expression

    w = np.logspace(-2, 1, 300)
    # a resonant closed-loop-like target with a ripple no low-order shape follows exactly
    s = 1j * w
    target = 20 * np.log10(np.abs(1 / ((s / 2) ** 2 + 0.8 * s / 2 + 1))) + 0.3 * np.sin(3 * w)
    expr, gap = fit_tracking_bounds(w, target, side=side)
    got = 20 * np.log10(np.abs(parse_expression(expr).frequency_response(w, {})))
    slack = 1e-4  # the 6 significant digits printed
    if side == "upper":
        assert np.all(got >= target - slack)
    else:
        assert np.all(got <= target + slack)
    assert 0 <= gap < 1.0


def test_fit_refuses_an_unknown_side():
    with pytest.raises(ValueError):
        fit_tracking_bounds(np.array([1.0, 2.0]), np.array([0.0, 0.0]), side="middle")
