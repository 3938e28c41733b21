"""Tuner: every decoded design meets the box constraints; a tuned design meets every constraint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qftsynth.gbt.esc.scenario import load_scenario
from qftsynth.gbt.esc.stability import averaged_poles
from qftsynth.gbt.esc.tuner import Fidelity, _bounds, check_constraints, decode, tune

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"
SC = load_scenario(PROBLEM)


def _assert_limits(sc, d):
    lim = sc.limits
    for p in range(2):
        assert d.a[p] * d.omega[p] ** 2 <= lim.accel_max[p] * (1 + 1e-9)
        assert d.a[p] >= lim.amplitude_min * (1 - 1e-9)
        assert d.omega[p] >= lim.omega_min
        assert d.omega[p] / sc.tuner.omega_grid == pytest.approx(
            round(d.omega[p] / sc.tuner.omega_grid)
        )
    assert d.washout > 0 and d.lowpass > 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=8, max_size=8))
def test_decode_meets_the_box_constraints(u):
    b = _bounds(SC)
    x = [lo + ui * (hi - lo) for ui, (lo, hi) in zip(u, b, strict=True)]
    _assert_limits(SC, decode(SC, x))


def _small_family():
    """Nominal + cold start + slow/fast actuator + offsets, on short horizons (test budget)."""
    from dataclasses import replace

    keep = {"pointed", "cold start", "actuator x0.8", "actuator x1.2", 'offset 10"'}
    sc = replace(SC, cases=tuple(c for c in SC.cases if c.name in keep))
    screen = Fidelity(horizon=12.0, window=(6.0, 12.0), dt=0.002, seeds=(0,))
    full = Fidelity(horizon=20.0, window=(10.0, 20.0), dt=0.001, seeds=(0, 1))
    return sc, screen, full


def test_robust_tuned_design_meets_every_constraint():
    from qftsynth.gbt.esc.cases import actuator_models, cases_for
    from qftsynth.gbt.esc.design import thesis_design
    from qftsynth.gbt.esc.tuner import case_scores, robust_score

    sc, screen, full = _small_family()
    r = tune(sc, "esc+qd", maxiter=1, popsize=1, n_jobs=1, screen=screen, full=full, finalists=2)
    d = r.design
    _assert_limits(sc, d)
    # independent re-check of the non-box constraints
    w = d.omega
    res = min(abs(w[p] + w[q] - w[r_]) for p in range(2) for q in range(2) for r_ in range(2))
    assert res >= sc.limits.resonance_margin
    if w[0] != w[1]:
        assert abs(w[0] - w[1]) >= sc.limits.separation_min
    else:
        assert abs(math.remainder(d.dither_phase[1] - d.dither_phase[0], math.pi)) == pytest.approx(
            math.pi / 2
        )
    # averaged-stability certificate for every actuator model of the family, recomputed
    models = actuator_models(sc, "esc+qd")
    assert len(models) == 3  # nominal, x0.8, x1.2
    for _, v in models:
        assert np.max(averaged_poles(v, d).real) <= -sc.limits.stability_margin
    assert r.constraints.ok and max(r.margins.values()) <= -sc.limits.stability_margin
    # the reported score is an independent re-simulation's, on every scenario x seed
    again = case_scores(sc, d, "esc+qd", full)
    assert [len(v) for v in again] == [len(v) for v in r.train_per_case.values()]
    assert len(again[[c.name for c in cases_for(sc, "esc+qd")].index('offset 10"')]) == 4
    for v, (name, got) in zip(again, r.train_per_case.items(), strict=True):
        np.testing.assert_allclose(v, got, rtol=1e-12, err_msg=name)
    assert r.score == pytest.approx(robust_score(again, sc.tuner.cvar_alpha, sc.tuner.cvar_weight))
    assert 0.0 < r.score <= r.train_mean <= 1.0
    # the thesis warm start is infeasible here (its averaged test fails at x1.2): reported as such
    th = thesis_design(sc, sc.thesis.amplitude_text)
    assert np.max(averaged_poles(models[2][1], th).real) > 0
    assert math.isnan(r.warm_start_scores[0])


def test_feasible_warm_start_is_never_beaten_by_a_worse_finalist():
    """A feasible warm start is always a finalist, so the result scores at least as well."""
    sc, screen, full = _small_family()
    first = tune(
        sc, "esc+qd", maxiter=0, popsize=1, n_jobs=1, screen=screen, full=full, finalists=1
    )
    again = tune(
        sc,
        "esc+qd",
        maxiter=0,
        popsize=1,
        n_jobs=1,
        screen=screen,
        full=full,
        finalists=1,
        warm_starts=[first.design],
        seed=7,
    )
    assert again.warm_start_scores[1] == pytest.approx(first.score, rel=1e-12)
    assert again.score >= first.score - 1e-12
    # serial: all CPU time is this process's, none is counted twice as a worker's
    assert first.worker_cpu_seconds == 0.0 and first.cpu_seconds > 0.0


def test_finalists_run_the_evaluation_window_at_the_screening_step():
    from qftsynth.gbt.esc.tuner import final_fidelity, full_fidelity

    fin, full = final_fidelity(SC), full_fidelity(SC)
    assert (fin.horizon, fin.window, fin.seeds) == (full.horizon, full.window, full.seeds)
    assert fin.dt == SC.tuner.screen_dt and full.dt == SC.evaluation.dt


def test_robust_score_is_mean_plus_cvar():
    from qftsynth.gbt.esc.tuner import robust_score

    m = [np.array([1.0, 0.9, 0.8]), np.array([0.0, 0.5])]
    # worst ceil(0.4 * 5) = 2 runs: 0.0, 0.5
    assert robust_score(m, 0.4, 0.5) == pytest.approx(0.5 * 3.2 / 5 + 0.5 * 0.25)
    assert robust_score(m, 0.4, 0.0) == pytest.approx(3.2 / 5)
    assert robust_score(m, 1.0, 1.0) == pytest.approx(3.2 / 5)


def test_encode_inverts_decode():
    from qftsynth.gbt.esc.tuner import encode

    x = np.array(
        [math.log10(0.05), 0.3, 15.0, 17.5, 0.1, math.log10(50.0), math.log10(1.0), math.log10(5.0)]
    )
    from dataclasses import replace

    no_hp = replace(SC, tuner=replace(SC.tuner, highpass_range=None))
    for sc, xx in ((SC, x), (no_hp, x[:7])):
        d = decode(sc, xx)
        d2 = decode(sc, encode(sc, d))
        for f in ("k", "a", "omega", "demod_phase"):
            np.testing.assert_allclose(getattr(d2, f), getattr(d, f), rtol=1e-9)
        assert d2.washout == pytest.approx(d.washout) and d2.lowpass == pytest.approx(d.lowpass)
        assert d2.highpass == pytest.approx(d.highpass)
    assert decode(SC, x).highpass == pytest.approx(5.0) and decode(no_hp, x[:7]).highpass == 0.0


def test_highpass_channels_adapt_equally():
    """With a high-pass the two channels' averaged gains M_pp are equal (module doc), and the
    averaged matrix has no self-dither: it is linear in k."""
    from qftsynth.gbt.esc.stability import averaged_matrix

    x = np.array(
        [math.log10(0.05), 0.3, 15.0, 17.5, 0.1, math.log10(50.0), math.log10(1.0), math.log10(5.0)]
    )
    d = decode(SC, x)
    M = averaged_matrix(SC, d)
    assert M[0, 0] == pytest.approx(M[1, 1], rel=1e-12) and M[0, 0] > 0
    assert d.k[0] != pytest.approx(d.k[1])  # 17.5 rad/s needs more gain than 15
    from dataclasses import replace

    M2 = averaged_matrix(SC, replace(d, k=(2 * d.k[0], 2 * d.k[1])))
    np.testing.assert_allclose(M2, 2 * M, rtol=1e-12)


def test_constraint_checker_flags_violations():
    from dataclasses import replace

    from qftsynth.gbt.esc.design import thesis_design

    d = thesis_design(SC, SC.thesis.amplitude_text)
    assert check_constraints(SC, d).ok
    bad = replace(d, a=(30 * d.a[0], d.a[1]), omega=(10.0, 20.0))
    v = " ".join(check_constraints(SC, bad).violations)
    assert "acceleration" in v and "resonance" in v
    assert not check_constraints(SC, replace(d, k=(2.0, 2.0))).ok  # averaged test fails


@pytest.mark.slow
def test_local_stage_keeps_the_frequencies_and_can_only_improve():
    """``refine_maxiter``: a local DE around the best finalist, dither frequencies fixed; its
    new designs join the finalists, so the result is at least as good as without it."""
    from dataclasses import replace

    sc, screen, full = _small_family()
    kw = {"maxiter": 1, "popsize": 1, "n_jobs": 1, "screen": screen, "full": full, "finalists": 2}
    plain = tune(replace(sc, tuner=replace(sc.tuner, refine_maxiter=0)), "esc+qd", **kw)
    # no refine_modes: the local stage is tune()'s own, on the score of the tuned mode(s)
    sc_r = replace(sc, tuner=replace(sc.tuner, refine_maxiter=1, refine_modes=()))
    refined = tune(sc_r, "esc+qd", **kw)
    assert refined.evaluations["screen"] > plain.evaluations["screen"]
    assert refined.evaluations["full"] > plain.evaluations["full"]
    assert refined.score >= plain.score - 1e-12
    assert refined.constraints.ok
    if refined.design != plain.design:
        assert refined.design.omega == plain.design.omega


@pytest.mark.slow
def test_refine_gives_one_mode_its_own_design_never_worse_there():
    """:func:`refine`: a local DE around a joint tune's design on one mode's scenarios alone;
    the joint finalists stay candidates, so its robust score there is at least every
    finalist's (scored again here independently), and it meets every constraint.  The
    finalists' runs sliced out of the joint result (:func:`mode_runs`) are the runs the mode
    alone gives."""
    from dataclasses import replace

    from qftsynth.gbt.esc.cases import cases_for
    from qftsynth.gbt.esc.tuner import case_scores, mode_runs, refine, robust_score

    sc, screen, full = _small_family()
    sc = replace(sc, tuner=replace(sc.tuner, refine_maxiter=1, refine_modes=("esc",)))
    kw = {"n_jobs": 1, "screen": screen, "full": full, "finalists": 2}
    joint = tune(sc, ("esc+qd", "esc"), maxiter=1, popsize=1, **kw)
    assert joint.design in joint.finalists and len(joint.finalist_runs) == len(joint.finalists)
    t = sc.tuner

    def score(d, mode):
        return robust_score(case_scores(sc, d, mode, full), t.cvar_alpha, t.cvar_weight)

    for mode in ("esc+qd", "esc"):
        for d, runs in zip(joint.finalists, mode_runs(sc, joint, mode), strict=True):
            want = case_scores(sc, d, mode, full)
            assert len(runs) == len(want) == len(cases_for(sc, mode))
            for a, b in zip(runs, want, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-9)
    r = refine(sc, joint, "esc", **kw)
    starts = [score(d, "esc") for d in joint.finalists]  # every one meets the esc limits here
    n = len(starts)
    assert r.finalists[:n] == joint.finalists and r.score == max(r.finalist_scores)
    np.testing.assert_allclose(r.finalist_scores[:n], starts, atol=1e-12)
    assert r.score >= max(starts) - 1e-12
    # the local DE is centred on the shared design: new designs keep its frequencies
    assert r.design in joint.finalists or r.design.omega == joint.design.omega
    assert r.evaluations["screen"] > 0 and r.evaluations["full"] >= len(joint.finalists)
    assert r.constraints.ok and max(r.margins.values()) <= -sc.limits.stability_margin
    assert set(r.train_per_case) == {c.name for c in cases_for(sc, "esc")}
    assert score(r.design, "esc") == pytest.approx(r.score, abs=1e-12)
    # without a local stage: the finalist that scores best in the mode
    r0 = refine(sc, joint, "esc", maxiter=0, **kw)
    assert r0.design == joint.finalists[int(np.argmax(starts))]
    assert r0.score == pytest.approx(max(starts), abs=1e-12)
    # a design alone is scored here: the same score as the joint result's runs of it
    r1 = refine(sc, joint.design, "esc", maxiter=0, **kw)
    assert r1.score == pytest.approx(starts[joint.finalists.index(joint.design)], abs=1e-12)


def test_refine_of_designs_that_break_the_constraints_says_so():
    from dataclasses import replace

    from qftsynth.errors import SolverError
    from qftsynth.gbt.esc.design import thesis_design
    from qftsynth.gbt.esc.tuner import refine

    bad = replace(thesis_design(SC, SC.thesis.amplitude_text, "compensated"), k=(2.0, 2.0))
    with pytest.raises(SolverError, match="breaks the constraints"):
        refine(SC, bad, "esc", maxiter=0, n_jobs=1)


def test_runs_without_wind_from_explicit_offsets_are_alike_in_both_modes():
    """:func:`mode_independent`: without wind the QD adds only its static offset, which an
    explicit initial pointing error absorbs, so both modes give the same runs (scored once in
    a joint score); with wind, or from the QD's own static error, they differ."""
    from dataclasses import replace

    from qftsynth.gbt.esc.cases import mode_independent
    from qftsynth.gbt.esc.design import thesis_design
    from qftsynth.gbt.esc.tuner import _score_job, case_scores

    lock = next(c for c in SC.cases if c.name == "lock within 20 s")
    lock = replace(lock, initial_offsets=lock.initial_offsets[-3:], window=(4.0, 6.0))
    pointed = SC.cases[0]
    still = replace(pointed, wind_scale=0.0)  # no wind, but the QD's own static error
    assert mode_independent(lock)
    assert not mode_independent(pointed) and not mode_independent(still)
    assert not mode_independent(replace(lock, gust_step=1e-5))
    d = thesis_design(SC, SC.thesis.amplitude_text, "compensated")
    fid = Fidelity(horizon=6.0, window=(3.0, 6.0), dt=0.002, seeds=(0,))
    a, b = (case_scores(SC, d, m, fid, (lock,))[0] for m in ("esc+qd", "esc"))
    np.testing.assert_allclose(a, b, rtol=1e-9)
    a, b = (case_scores(SC, d, m, fid, (still,))[0] for m in ("esc+qd", "esc"))
    assert abs(a[0] - b[0]) > 1e-4
    sc = replace(SC, cases=(pointed, replace(lock, modes=("esc+qd", "esc"))))
    out, _ = _score_job((sc, d, ("esc+qd", "esc"), fid))
    assert len(out) == 4 and out[3] is out[1]  # the lock runs once, for both modes
    np.testing.assert_allclose(out[3], case_scores(sc, d, "esc", fid, (sc.cases[1],))[0], rtol=1e-9)
