"""The default design grid chosen from the number of interval parameters (issue 24, item 2).

Without ``[plant] samples`` the design sample is a grid of
:func:`~qftsynth.plants.default_axis_samples` points per axis (every vertex among them); an
explicit ``samples`` keeps its meaning, and the checker's dense sample is the one it was
before the default changed (that of ``samples = 10`` for an expression, ``5`` for a callable
family).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qftsynth import interop
from qftsynth.check import checker_sample
from qftsynth.errors import InputError
from qftsynth.plants import (
    DEFAULT_SAMPLES,
    DESIGN_BUDGET,
    MAX_MEMBERS,
    PlantSet,
    default_axis_samples,
)
from qftsynth.problem import problem_from_dict

#: k/(s·∏(s/a_i + 1)) written with ``n`` lag poles: ``n + 1`` parameters when all are intervals
NAMES = ("k", "a1", "a2", "a3", "a4", "a5", "a6", "a7")


def _family(n: int) -> tuple[str, dict]:
    """An expression with its first ``n`` parameters (of :data:`NAMES`) as intervals."""
    lags = "*".join(f"(s/{p} + 1)" for p in NAMES[1:])
    box = {
        "k": [1.0, 3.0],
        **{p: [10.0 * (i + 1), 20.0 * (i + 1)] for i, p in enumerate(NAMES[1:])},
    }
    params = {p: (box[p] if i < n else box[p][0]) for i, p in enumerate(NAMES)}
    return f"k/(s*{lags})", params


def _problem(n: int, samples: int | None = None) -> dict:
    expr, params = _family(n)
    plant = {"expr": expr, "params": params}
    if samples is not None:
        plant["samples"] = samples
    return {
        "format": "qftsynth-problem/1",
        "name": f"scaling_{n}p",
        "plant": plant,
        "frequencies": {"design": [0.1, 1.0, 10.0]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {
            "structure": "k*(s/z + 1)/(s/p + 1)",
            "params": {"k": [1e-2, 1e4], "z": [1e-2, 1e3], "p": [1e-1, 1e4]},
        },
    }


def _checker_grid_before(n: int, basis: int = DEFAULT_SAMPLES) -> int:
    """Grid members of the checker's resample as it was computed from ``samples = basis``
    (``max(5, basis)`` per axis, fewer only past MAX_MEMBERS // 10)."""
    per = max(5, basis)
    while per > 2 and per**n > MAX_MEMBERS // 10:
        per -= 1
    return per**n


def _assert_layout_without_repeats(check: PlantSet, n: int, per: int, random: int) -> None:
    """The checker's sample is the layout it always had (the nominal, the grid of ``per``
    points per axis, ``random`` points) with every member once: a member the nominal or a
    snapped random point repeats is checked, and counted, once."""
    expr, params = _family(n)
    # seed 1: the checker's default ([check] seed)
    layout = PlantSet.from_expression(expr, params, samples=per, random=random, seed=1)
    assert layout.size == per**n + random + 1
    rows = {tuple(r) for r in layout.parameter_values()[1]}
    mine = [tuple(r) for r in check.parameter_values()[1]]
    assert len(set(mine)) == len(mine) == check.size == len(rows)
    assert set(mine) == rows


# -- the rule --------------------------------------------------------------------------------


def test_default_axis_samples_by_parameter_count():
    assert [default_axis_samples(n) for n in range(1, 10)] == [10, 10, 6, 4, 3, 2, 2, 2, 2]
    for n in range(1, 12):
        per = default_axis_samples(n)
        # the largest count within the budget, and never fewer than the vertices
        assert per**n <= DESIGN_BUDGET or per == 2
        assert per == DEFAULT_SAMPLES or (per + 1) ** n > DESIGN_BUDGET


def test_default_axis_samples_top_and_budget():
    assert [default_axis_samples(n, top=5) for n in range(1, 7)] == [5, 5, 5, 4, 3, 2]
    assert default_axis_samples(3, budget=1000) == 10
    assert default_axis_samples(0) == DEFAULT_SAMPLES


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 8])
def test_default_design_grid_size(n):
    expr, params = _family(n)
    ps = PlantSet.from_expression(expr, params)
    per = default_axis_samples(n)
    assert ps.size == per**n + 1  # the grid and the nominal
    names, pts = ps.parameter_values()
    lo = np.array([params[p][0] for p in names])
    hi = np.array([params[p][1] for p in names])
    # every vertex of the box is a design plant
    corners = {tuple(np.where(np.array(bits) == 1, hi, lo)) for bits in np.ndindex(*(2,) * n)}
    assert corners <= {tuple(row) for row in pts}


def test_too_many_vertices_refused_without_samples():
    n = 18
    expr = "*".join(f"k{i}" for i in range(n)) + "/(s + 1)"
    with pytest.raises(InputError, match="vertices"):
        PlantSet.from_expression(expr, {f"k{i}": [1.0, 2.0] for i in range(n)})


# -- an explicit samples is unchanged ----------------------------------------------------------


@pytest.mark.parametrize("n, samples", [(2, 10), (3, 4), (5, 3), (6, 2)])
def test_explicit_samples_unchanged(n, samples):
    expr, params = _family(n)
    ps = PlantSet.from_expression(expr, params, samples=samples)
    assert ps.size == samples**n + 1
    names, pts = ps.parameter_values()
    axis = {tuple(np.unique(pts[1:, j])) for j in range(n)}
    assert all(len(a) == samples for a in axis)
    assert problem_from_dict(_problem(n, samples)).plant.size == samples**n + 1


def test_explicit_samples_still_bounded():
    with pytest.raises(InputError, match="lower samples"):
        problem_from_dict(_problem(6, samples=10))


# -- the checker's sample does not shrink ------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 8])
def test_checker_sample_no_smaller_than_before(n):
    problem = problem_from_dict(_problem(n))
    check = checker_sample(problem)
    random = problem.check.plants
    per = round(_checker_grid_before(n) ** (1 / n))
    _assert_layout_without_repeats(check, n, per, random)
    assert check.size >= 5 * problem.plant.size or problem.plant.size <= 101


def test_checker_sample_same_as_with_samples_ten():
    default = checker_sample(problem_from_dict(_problem(3)))
    ten = checker_sample(problem_from_dict(_problem(3, samples=10)))
    assert default.size == ten.size
    assert np.array_equal(default.parameter_values()[1], ten.parameter_values()[1])


def test_checker_sample_of_explicit_samples_unchanged():
    check = checker_sample(problem_from_dict(_problem(2, samples=3)))
    _assert_layout_without_repeats(check, 2, 5, 2000)  # max(5, samples) per axis, as before


def test_family_default_and_checker():
    import control

    s = control.tf("s")

    def fam(k, a, b):
        return k / (s * (s / a + 1) * (s / b + 1))

    two = interop.plant_family(fam, {"k": [1, 2], "a": [1, 2], "b": 10})
    assert two.size == 5**2 + 1  # the family default of two parameters is unchanged
    box = {"k": [1, 2], "a": [1, 2], "b": [10, 20]}
    auto = PlantSet.from_family(fam, box)
    five = PlantSet.from_family(fam, box, samples=5)
    assert auto.size == five.size == 5**3 + 1
    assert auto.resample(random=3, seed=1).size == five.resample(random=3, seed=1).size


# -- a six-parameter family, refused when the default was 10 per axis -------------------------


def test_six_parameter_family_accepted():
    problem = problem_from_dict(_problem(6))
    assert problem.plant.size == 2**6 + 1
    _assert_layout_without_repeats(checker_sample(problem), 6, 5, problem.check.plants)


def _six_parameter_problem() -> dict:
    """k·g/(s(s/a + 1)(s/b + 1)) with a zero and a fourth pole: six interval parameters."""
    data = _problem(1)
    data["name"] = "six_parameters"
    data["plant"] = {
        "expr": "k*g*(s/z + 1)/(s*(s/a + 1)*(s/b + 1)*(s/c + 1))",
        "params": {
            "k": [1.0, 2.0],
            "g": [0.9, 1.1],
            "a": [1.0, 2.0],
            "b": [20.0, 40.0],
            "z": [40.0, 80.0],
            "c": [60.0, 120.0],
        },
        "nominal": {"k": 1.0, "g": 1.0, "a": 1.0, "b": 20.0, "z": 40.0, "c": 60.0},
    }
    data["spec"] = [
        {"kind": "stability", "bound": 1.3},
        {"kind": "output_disturbance", "bound": "s/(s + 1)", "band": [0, 0.5]},
    ]
    data["objective"] = {"kind": "min_hf_gain"}
    return data


@pytest.mark.slow
def test_six_parameter_family_synthesised_and_certified():
    from qftsynth.synth.driver import run_synthesis

    data = _six_parameter_problem()
    problem = problem_from_dict(copy.deepcopy(data))
    assert problem.plant.size == 2**6 + 1
    result = run_synthesis(problem, backend="convex", seed=0)
    assert result.design.status == "feasible"
    cert = result.certificate
    assert cert.status == "pass"
