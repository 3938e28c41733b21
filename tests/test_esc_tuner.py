"""Tuner: every decoded design meets the box constraints; a tuned design meets every constraint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qftsynth.esc.scenario import load_scenario
from qftsynth.esc.stability import averaged_poles
from qftsynth.esc.tuner import _bounds, check_constraints, decode, tune

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "subreflector_esc.toml"
SC = load_scenario(PROBLEM)


def _assert_limits(sc, d):
    lim = sc.limits
    for p in range(2):
        assert d.a[p] * d.omega[p] ** 2 <= lim.accel_max[p] * (1 + 1e-9)
        assert d.a[p] >= lim.amplitude_min * (1 - 1e-9)
        assert d.omega[p] >= lim.omega_min
        assert d.omega[p] / sc.tuner.omega_grid == pytest.approx(round(d.omega[p] / sc.tuner.omega_grid))
    assert d.washout > 0 and d.lowpass > 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=7, max_size=7))
def test_decode_meets_the_box_constraints(u):
    b = _bounds(SC)
    x = [lo + ui * (hi - lo) for ui, (lo, hi) in zip(u, b)]
    _assert_limits(SC, decode(SC, x))


def test_tuned_design_meets_every_constraint():
    r = tune(SC, "esc+qd", seeds=[0, 1], maxiter=2, popsize=2, horizon=30.0, window=(10.0, 30.0),
             polish_maxfev=5)
    d = r.design
    _assert_limits(SC, d)
    # independent re-check of the non-box constraints
    w = d.omega
    res = min(abs(w[p] + w[q] - w[r_]) for p in range(2) for q in range(2) for r_ in range(2))
    assert res >= SC.limits.resonance_margin
    if w[0] != w[1]:
        assert abs(w[0] - w[1]) >= SC.limits.separation_min
    else:
        assert abs(math.remainder(d.dither_phase[1] - d.dither_phase[0], math.pi)) == pytest.approx(math.pi / 2)
    assert np.max(averaged_poles(SC, d).real) <= -SC.limits.stability_margin
    assert r.constraints.ok
    assert 0.0 < r.train_mean <= 1.0
    assert r.train_mean == pytest.approx(np.mean(r.train_per_seed))
    # the tuner's objective is honest: it equals an independent simulation
    from qftsynth.esc.simulator import simulate

    f = simulate(SC, d, [0, 1], "esc+qd", horizon=30.0, record=False).mean_signal((10.0, 30.0))
    np.testing.assert_allclose(f, r.train_per_seed, rtol=1e-12)


def test_constraint_checker_flags_violations():
    from dataclasses import replace

    from qftsynth.esc.design import thesis_design

    d = thesis_design(SC, SC.thesis.amplitude_text)
    assert check_constraints(SC, d).ok
    bad = replace(d, a=(30 * d.a[0], d.a[1]), omega=(10.0, 20.0))
    v = " ".join(check_constraints(SC, bad).violations)
    assert "acceleration" in v and "resonance" in v
    assert not check_constraints(SC, replace(d, k=(2.0, 2.0))).ok   # averaged test fails
