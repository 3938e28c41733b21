"""Rows on the template's outline (issue 24, item 2): the members a parametric family's rows
keep at each frequency, and the property that justifies them — over a template, a Möbius map
of P takes its largest value on the outline."""

from __future__ import annotations

import numpy as np
import pytest

from qftsynth.problem import problem_from_dict
from qftsynth.synth import designset
from qftsynth.synth import rows as rowmod
from qftsynth.synth.designset import DesignSet, initial_frequencies
from qftsynth.synth.outline import MIN_MEMBERS, template_outline
from qftsynth.synth.rows import design_outline


def _template(w: float, n: int = 15) -> np.ndarray:
    """A gain-and-pole family with a delay, k/(s(s/a + 1))·e^(−0.05 s), at one frequency."""
    k, a = np.meshgrid(np.linspace(1, 10, n), np.linspace(0.5, 5, n))
    s = 1j * w
    return (k / (s * (s / a + 1)) * np.exp(-0.05 * s)).ravel()


@pytest.mark.parametrize("w", [0.2, 1.0, 3.0, 10.0])
def test_closed_loop_maxima_are_on_the_outline(w):
    P = _template(w)
    on = template_outline(P)
    assert 0 < on.sum() < P.size
    rng = np.random.default_rng(int(w * 10))
    checked = 0
    for _ in range(400):
        c = 10 ** rng.uniform(-2, 2) * np.exp(1j * rng.uniform(-np.pi, np.pi))
        L = P * c
        if np.abs(1 + L).min() < 0.3:
            continue  # the critical point inside the template: a stability matter, not this
        checked += 1
        for f in (L / (1 + L), 1 / (1 + L), P / (1 + L)):
            assert np.abs(f[on]).max() >= np.abs(f).max() * (1 - 1e-12)
            # the spread max/min (tracking) too
            assert np.abs(f[on]).min() <= np.abs(f).min() * (1 + 1e-12)
    assert checked > 100


def test_extremes_of_magnitude_and_phase_are_kept():
    P = _template(3.0)
    on = template_outline(P)
    for i in (
        np.argmax(np.abs(P)),
        np.argmin(np.abs(P)),
        np.argmax(np.angle(P)),
        np.argmin(np.angle(P)),
    ):
        assert on[i]


def test_degenerate_templates_keep_every_member():
    small = _template(1.0, n=4)  # 16 members
    assert small.size < MIN_MEMBERS and template_outline(small).all()
    gains = np.linspace(1, 10, 50) / (1j * (1j + 1))  # a segment: one phase
    assert template_outline(gains).all()
    point = np.full(40, 2.0 - 1j)  # a fixed plant repeated
    assert template_outline(point).all()


def test_members_with_the_same_response_share_their_fate():
    P = _template(3.0)
    on = template_outline(P)
    twice = template_outline(np.concatenate([P, P]))
    assert np.array_equal(twice[: P.size], on) and np.array_equal(twice[P.size :], on)


def _problem(plant: dict) -> object:
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "outline",
            "plant": plant,
            "frequencies": {"design": [0.1, 1.0, 10.0]},
            "spec": [
                {"kind": "stability", "bound": 1.3},
                {"kind": "output_disturbance", "bound": 0.5, "band": [0, 1]},
            ],
            "controller": {
                "structure": "k*(s/z + 1)/(s/p + 1)",
                "params": {"k": [1e-2, 1e4], "z": [1e-2, 1e3], "p": [1e-1, 1e4]},
            },
        }
    )


def test_rows_of_a_family_are_thinned_and_added_members_always_enter():
    problem = _problem({"expr": "k/(s*(s/a + 1))", "params": {"k": [1, 10], "a": [0.5, 5]}})
    ds = DesignSet(problem, initial_frequencies(problem))
    keep = design_outline(problem, ds)
    assert keep is not None and keep.shape == ds.P.shape and 0 < keep.mean() < 1
    X, Y = np.ones(ds.omega.size, complex), np.ones(ds.omega.size, complex)
    rows = rowmod.make_row_builder(problem, ds, margin_db=0.0)(X, Y)
    # a plant in the set twice (the nominal is a grid point) has its rows on its first copy,
    # wherever one of its copies is on the outline
    rep = designset.plant_representatives(ds.P, getattr(ds, "members", None))
    on = keep.copy()
    np.logical_or.at(on, rep, keep)
    assert np.all(on[rows.plant, rows.freq]) and np.all(rep[rows.plant] == rows.plant)
    n_distinct = np.unique(rep).size
    assert n_distinct < ds.n_plants
    # every member's rows with the outline switched off
    rowmod.OUTLINE_ROWS = False
    try:
        full = rowmod.make_row_builder(problem, ds, margin_db=0.0)(X, Y)
    finally:
        rowmod.OUTLINE_ROWS = True
    assert (
        full.size == (ds.omega.size + int(np.sum(problem.specs[1].in_band(ds.omega)))) * n_distinct
        and rows.size < full.size
    )
    # a member the exchange adds enters at every frequency, wherever it lies
    from qftsynth.check import checker_sample

    ds.sample = checker_sample(problem)
    ds.add(np.zeros(0), [5])
    keep = design_outline(problem, ds)
    assert keep[-1].all()


def test_model_lists_keep_every_member():
    models = [f"{k}/(s*(s/{a} + 1))" for k in (1, 2, 4, 8, 10) for a in (0.5, 1, 2, 3, 5)]
    problem = _problem({"models": models})
    ds = DesignSet(problem, initial_frequencies(problem))
    assert design_outline(problem, ds) is None
