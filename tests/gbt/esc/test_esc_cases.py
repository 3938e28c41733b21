"""Scenario families: perturbed actuator, delay, cold start, offsets, gust, wind scale, basin."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qftsynth.gbt.esc.basin import basin
from qftsynth.gbt.esc.cases import (
    NOMINAL,
    actuator_models,
    apply_case,
    cases_for,
    run_options,
    scaled_plant,
    simulate_case,
)
from qftsynth.gbt.esc.design import actuator_response, thesis_design
from qftsynth.gbt.esc.scenario import ARCSEC, BasinSettings, Case, load_scenario
from qftsynth.gbt.esc.simulator import simulate
from qftsynth.gbt.esc.stability import averaged_poles, family_margins, rational_plant

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"


@pytest.fixture(scope="module")
def sc():
    return load_scenario(PROBLEM)


def test_family_in_problem_file(sc):
    names = [c.name for c in sc.cases]
    assert len(names) == len(set(names)) >= 10
    assert any(c.start == "cold" for c in sc.cases)
    assert {c.actuator_speed for c in sc.cases} >= {0.8, 1.2}
    offs = [o for c in sc.cases for o in (c.initial_offsets or ())]
    assert max(abs(v) for o in offs for v in o) == pytest.approx(10 * ARCSEC, rel=1e-6)
    # QD gain error only changes a loop with the feed-forward
    qd_cases = [c for c in sc.cases if c.qd_gain_error is not None]
    assert qd_cases and all("esc" not in c.modes for c in qd_cases)
    assert all(c.qd_gain_error is None for c in cases_for(sc, "esc"))


@pytest.mark.parametrize("speed, gain", [(0.8, 1.0), (1.2, 0.95), (1.0, 1.05)])
def test_scaled_plant_is_time_scaled_response(sc, speed, gain):
    p = scaled_plant(sc.plant, speed, gain)
    for w in (0.0, 3.0, 10.0, 27.0):
        want = gain * actuator_response(sc.plant, w / speed)
        assert actuator_response(p, w) == pytest.approx(want, rel=1e-10, abs=1e-14)
    poles = np.sort(np.roots(p.den).real)
    np.testing.assert_allclose(poles, np.sort(speed * np.roots(sc.plant.den).real), rtol=1e-8)


def test_delay_response_and_pade(sc):
    p = scaled_plant(sc.plant, extra_delay=0.01)
    g0, g1 = actuator_response(sc.plant, 20.0), actuator_response(p, 20.0)
    assert abs(g1) == pytest.approx(abs(g0))
    assert np.angle(g1 / g0) == pytest.approx(-0.2, abs=1e-12)
    num, den = rational_plant(p)
    s = 20j
    assert np.polyval(num, s) / np.polyval(den, s) == pytest.approx(g1, rel=1e-6)


def test_simulated_delay_is_an_exact_shift(sc):
    # QD only: the actuator output of the delayed loop is the undelayed one, m steps later
    case = Case(name="d", actuator_delay=0.01)
    a = simulate(sc, None, [3], "qd", horizon=3.0)
    b = simulate_case(sc, None, case, [3], "qd", horizon=3.0)
    m = 10
    out_a = a.error[0] + a.sway[0]
    out_b = b.error[0] + b.sway[0]
    np.testing.assert_allclose(out_b[:, m:], out_a[:, :-m], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out_b[:, :m], out_a[:, :1] * np.ones((1, m)), atol=1e-15)


def test_cold_start_initial_state(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    r = simulate(sc, d, [0], "esc+qd", horizon=2.0, cold_start=True)
    # actuator output at rest at absolute 0: Θ − Θ* = −Θ* at t = 0, no signal yet
    np.testing.assert_allclose(
        r.error[0, :, 0] + r.sway[0, 0], -np.asarray(sc.beam.optimum), rtol=1e-9
    )
    assert r.f[0, 0] < 1e-6
    # and the actuator follows the 1' step within the 2 s (to a fraction of the step)
    assert np.all(np.abs(r.error[0, :, -1]) < 0.2 * np.abs(np.asarray(sc.beam.optimum)))


def test_initial_error_sets_the_pointing_error(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    off = np.array([[10 * ARCSEC, 0.0], [0.0, -10 * ARCSEC]])
    for mode in ("esc+qd", "esc"):
        r = simulate(sc, d, [5, 6], mode, horizon=0.1, initial_error=off)
        dither0 = np.asarray(d.a) * np.sin(d.dither_phase)  # the command's dither at t=0
        np.testing.assert_allclose(r.error[:, :, 0], off + dither0, rtol=1e-9, atol=1e-15)


def test_gust_and_wind_scale(sc):
    case = Case(name="g", wind_scale=1.5, gust_step=5 * ARCSEC, gust_time=1.0)
    v = apply_case(sc, case)
    assert v.wind.sway_rms == pytest.approx(1.5 * sc.wind.sway_rms)
    a = simulate(sc, None, [2], "qd", horizon=2.0)
    b = simulate_case(sc, None, case, [2], "qd", horizon=2.0)
    t = a.t
    np.testing.assert_allclose(
        b.sway[0], 1.5 * a.sway[0] + np.where(t >= 1.0, 5 * ARCSEC, 0.0), rtol=1e-12, atol=1e-18
    )


def test_run_options_cycle_offsets():
    case = Case(name="o", initial_offsets=((1.0e-5, 0.0), (0.0, 2.0e-5)))
    opts = run_options(case, 3)
    np.testing.assert_array_equal(
        opts["initial_error"], [[1.0e-5, 0.0], [0.0, 2.0e-5], [1.0e-5, 0.0]]
    )
    assert opts["gust"] is None and not opts["cold_start"]
    assert "initial_error" not in run_options(Case(name="p"), 2)  # θ̂(0) = 0: QD's own error


def test_family_margins_match_direct_averaged_poles(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    m = family_margins(sc, d, "esc+qd")
    models = actuator_models(sc, "esc+qd")
    assert list(m) == [n for n, _ in models] and m["nominal"] == pytest.approx(
        averaged_poles(sc, d).real.max()
    )
    for c in sc.cases:
        if c.actuator_speed != 1.0 or c.actuator_gain != 1.0 or c.actuator_delay:
            v = replace(apply_case(sc, c), beam=sc.beam)
            assert m[c.name] == pytest.approx(averaged_poles(v, d).real.max(), rel=1e-12)
    # the thesis gains lose the averaged certificate with a 20 % faster actuator
    assert m["actuator x1.2"] > 0


def test_basin_is_measured_by_simulation(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    st = BasinSettings(
        lock_time=10.0,
        lock_window=2.0,
        lock_level=0.9,
        max_offset=12 * ARCSEC,
        step=4 * ARCSEC,
        directions=2,
    )
    b = basin(sc, d, "esc", settings=st)
    assert b.offsets.shape == (3,) and b.locked.shape == (2, 3)
    # radius: every grid offset up to it locks, the next one (if any) does not
    for i in range(2):
        n_ok = int(round(b.radius_per_direction[i] / st.step))
        assert b.locked[i, :n_ok].all()
        if n_ok < 3:
            assert not b.locked[i, n_ok]
    assert b.radius == pytest.approx(b.radius_per_direction.min())
    # the stored lock signal is an independent simulation's
    off = b.offsets[1] * np.array([np.cos(b.angles[1]), np.sin(b.angles[1])])
    r = simulate(sc, d, [0], "esc", horizon=12.0, initial_error=off, wind=False, record=False)
    assert r.mean_signal((10.0, 12.0))[0] == pytest.approx(b.lock_signal[1, 1], rel=1e-12)


def test_nominal_case_is_the_plain_simulation(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    a = simulate(sc, d, [1], "esc+qd", horizon=5.0, record=False)
    b = simulate_case(sc, d, NOMINAL, [1], "esc+qd", horizon=5.0, record=False)
    np.testing.assert_array_equal(a.f, b.f)


def test_case_window_is_the_scored_window(sc):
    from qftsynth.gbt.esc.tuner import Fidelity, case_scores

    d = thesis_design(sc, sc.thesis.amplitude_text)
    case = Case(name="w", initial_offsets=((4 * ARCSEC, 0.0),), wind_scale=0.0, window=(5.0, 6.0))
    fid = Fidelity(horizon=8.0, window=(2.0, 8.0), dt=0.001, seeds=(0,))
    got = case_scores(sc, d, "esc", fid, (case,))[0]
    r = simulate(
        sc, d, [0], "esc", horizon=8.0, initial_error=(4 * ARCSEC, 0.0), wind=False, record=False
    )
    assert got[0] == pytest.approx(r.mean_signal((5.0, 6.0))[0], rel=1e-12)
    assert got[0] != pytest.approx(r.mean_signal((2.0, 8.0))[0], rel=1e-6)


def test_basin_stops_a_direction_after_its_first_failure(sc, monkeypatch):
    import importlib

    # the package re-exports the function ``basin``, which hides the submodule's name
    basin_mod = importlib.import_module("qftsynth.gbt.esc.basin")

    d = thesis_design(sc, sc.thesis.amplitude_text)
    st = BasinSettings(
        lock_time=10.0,
        lock_window=2.0,
        lock_level=0.9,
        max_offset=16 * ARCSEC,
        step=4 * ARCSEC,
        directions=2,
    )
    monkeypatch.setattr(basin_mod, "BLOCK", 100)  # the whole grid at once
    full = basin(sc, d, "esc", settings=st)
    monkeypatch.setattr(basin_mod, "BLOCK", 1)  # one offset at a time
    lazy = basin(sc, d, "esc", settings=st)
    assert not full.locked[:, -1].all()  # some direction fails inside the grid
    np.testing.assert_array_equal(lazy.radius_per_direction, full.radius_per_direction)
    run = np.isfinite(lazy.lock_signal)
    np.testing.assert_allclose(lazy.lock_signal[run], full.lock_signal[run], rtol=0, atol=1e-12)
    for i in range(2):
        first_fail = int(np.argmin(full.locked[i])) if not full.locked[i].all() else 4
        assert run[i, : first_fail + 1].all() and not run[i, first_fail + 1 :].any()
