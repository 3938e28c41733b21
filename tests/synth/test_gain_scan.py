"""The gain scan of the heuristic starts: every gain factor at once, the same excess as the
rows built and evaluated factor by factor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.randomproblems import planted_problem, planted_tracking_problem
from qftsynth.synth.exchange import Exchange
from qftsynth.synth.formulation import excess_db
from qftsynth.synth.rows import gain_scan, make_row_builder

ROOT = Path(__file__).resolve().parents[2]


def _reference(build, X, Y, factors):
    out = []
    for f in factors:
        Xf = X * np.exp(f)
        out.append(float(np.max(excess_db(build(Xf, Y), Xf, Y))))
    return np.array(out)


# 2-DOF (spread rows) and 1-DOF planted problems over family, disk and model-list plants, and a
# problem with a sensor in the feedback path; drawn when a test runs, not at collection (a
# planted problem certifies its own design: seconds each, in every process that collects)
PROBLEMS = (
    *(f"tracking-{seed}" for seed in (0, 1, 9)),
    *(f"plain-{seed}" for seed in (1, 3, 5)),
    "ex2-sensor",
)


def _problem(name: str):
    kind, _, seed = name.rpartition("-")
    if kind == "tracking":
        return problem_from_dict(planted_tracking_problem(int(seed))[0])
    if kind == "plain":
        return problem_from_dict(planted_problem(int(seed))[0])
    return load_problem(ROOT / "problems" / "toolbox_ex2_sensor.toml")


@pytest.mark.parametrize("name", PROBLEMS)
def test_scan_equals_rows_built_per_factor(name):
    problem = _problem(name)
    run = Exchange.begin(problem, backend="convex", budget=60)
    ds = run.ds
    st = problem.controller
    lo, hi = st.scaled_bounds()
    rng = np.random.default_rng(7)
    s = 1j * ds.omega
    factors = np.linspace(-6.0, 6.0, 25)
    for margin in (0.0, 0.05):
        build = make_row_builder(problem, ds, margin_db=margin)
        assert build.scannable, "this builder has a vectorised scan"
        for _ in range(3):
            num, den, _, _ = st.coefficients_scaled(lo + (hi - lo) * rng.random(lo.size))
            X, Y = np.polyval(num, s), np.polyval(den, s)
            got = gain_scan(build, X, Y, factors)
            want = _reference(build, X, Y, factors)
            assert np.array_equal(np.isfinite(got), np.isfinite(want))
            fin = np.isfinite(want)
            np.testing.assert_allclose(got[fin], want[fin], rtol=0, atol=1e-9)


def test_builder_without_scan_falls_back_to_rows():
    # a disk set's exact worst plant depends on the iterate: no vectorised scan, the rows
    # are built per factor (and give the same answer as the reference by construction)
    problem = problem_from_dict(planted_problem(1)[0])
    assert problem.plant.kind == "disk"
    run = Exchange.begin(problem, backend="convex", budget=60)
    build = make_row_builder(problem, run.ds, margin_db=0.05, disk_worst=True)
    assert not build.scannable
    num, den = problem.controller.coefficients(problem.controller.representative())
    s = 1j * run.ds.omega
    X, Y = np.polyval(num, s), np.polyval(den, s)
    factors = np.linspace(-3.0, 3.0, 7)
    np.testing.assert_array_equal(gain_scan(build, X, Y, factors), _reference(build, X, Y, factors))
