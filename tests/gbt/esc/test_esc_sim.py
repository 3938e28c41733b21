"""Simulator: determinism, closed forms, and agreement of every linear block with python-control."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np
import pytest

from qftsynth.gbt.esc.design import compensating_phase, thesis_design
from qftsynth.gbt.esc.scenario import ARCSEC, load_scenario
from qftsynth.gbt.esc.simulator import realise, simulate, wind_sway

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"


@pytest.fixture(scope="module")
def sc():
    return load_scenario(PROBLEM)


def test_deterministic_per_seed(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    a = simulate(sc, d, [3, 4], "esc+qd", horizon=20.0)
    b = simulate(sc, d, [4], "esc+qd", horizon=20.0)
    c = simulate(sc, d, [3, 4], "esc+qd", horizon=20.0)
    np.testing.assert_array_equal(a.f, c.f)
    np.testing.assert_array_equal(a.f[1], b.f[0])  # a seed does not depend on its batch
    assert not np.allclose(a.f[0], a.f[1])


def test_wind_scale_and_prefix_consistency(sc):
    dt = sc.evaluation.dt
    long = wind_sway(sc.wind, range(20), dt, 400_001)
    short = wind_sway(sc.wind, [0], dt, 1000)
    np.testing.assert_array_equal(long[0, :1000], short[0])
    # stationary RMS is the scale: the ensemble RMS over 20 x 400 s is within 10 % of 4.5"
    assert np.sqrt(np.mean(long**2)) / ARCSEC == pytest.approx(4.5, rel=0.1)


def test_qd_only_equals_static_offset_closed_form(sc):
    r = simulate(sc, None, [0], "qd", horizon=5.0, wind=False)
    off = np.asarray(sc.qd.offset)
    expected = sc.beam.peak * np.exp(-off @ np.asarray(sc.beam.P) @ off)
    np.testing.assert_allclose(r.f[0], expected, rtol=1e-9)  # modal-form rounding only
    assert expected == pytest.approx(0.5817, abs=1e-3)


def test_qd_only_with_wind_is_offset_plus_filtered_residual(sc):
    # with the ESC off, e = G_act[(1-g) sway + offset] - sway exactly: compare with python-control
    r = simulate(sc, None, [5], "qd", horizon=10.0)
    A, B, C = realise(sc.plant.num, sc.plant.den)
    sysd = ct.c2d(ct.ss(A, B, C, 0), sc.evaluation.dt, "zoh")
    u = (1 - sc.qd.gain_error) * r.sway[0] + sc.qd.offset[0]
    x0 = -np.linalg.solve(A, B)[:, 0] * u[0]
    y = ct.forced_response(sysd, U=u, X0=x0).outputs
    np.testing.assert_allclose(r.error[0, 0], y - r.sway[0], rtol=0, atol=1e-15)


def test_linear_blocks_match_python_control(sc):
    """G_act, 1/(s+h) and (1/s)C_i driven by the simulator's own signals reproduce its states."""
    d = thesis_design(sc, sc.thesis.amplitude_text)
    dt = sc.evaluation.dt
    r = simulate(sc, d, [1], "esc+qd", horizon=3.0)
    t = r.t
    # actuator: command -> Θ − Θ*
    A, B, C = realise(sc.plant.num, sc.plant.den)
    act = ct.c2d(ct.ss(A, B, C, 0), dt, "zoh")
    for p in range(2):
        u = r.command[0, p]
        x0 = -np.linalg.solve(A, B)[:, 0] * u[0]
        theta = ct.forced_response(act, U=u, X0=x0).outputs
        np.testing.assert_allclose(
            theta - r.sway[0] * sc.wind.direction[p], r.error[0, p], rtol=0, atol=1e-14
        )
    # output path and update law
    yf_sys = ct.c2d(ct.ss([[-d.washout]], [[1.0]], [[1.0]], 0), dt, "zoh")
    yf = ct.forced_response(yf_sys, U=r.f[0], X0=[r.f[0, 0] / d.washout]).outputs
    upd = ct.c2d(ct.ss(ct.tf([d.lowpass], [1.0, d.lowpass, 0.0])), dt, "zoh")
    for p in range(2):
        xi = d.k[p] * np.sin(d.omega[p] * t + d.dither_phase[p] - d.demod_phase[p]) * yf
        th = ct.forced_response(upd, U=xi).outputs
        np.testing.assert_allclose(th, r.theta_hat[0, p], rtol=1e-9, atol=1e-15)


def test_continuous_forced_response_agrees_to_step_accuracy(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    r = simulate(sc, d, [2], "esc+qd", horizon=2.0)
    A, B, C = realise(sc.plant.num, sc.plant.den)
    u = r.command[0, 0]
    x0 = -np.linalg.solve(A, B)[:, 0] * u[0]
    # python-control interpolates linearly between samples: ZOH differs by O(dt) only
    y = ct.forced_response(ct.ss(A, B, C, 0), T=r.t, U=u, X0=x0).outputs
    err = y - (r.error[0, 0] + r.sway[0])
    assert np.max(np.abs(err)) < 0.02 * ARCSEC


def test_step_size_converged(sc):
    w = 30.0  # a fast dither: the hardest case for a fixed step
    phi = compensating_phase(sc.plant, w, sc.thesis.washout)
    d = replace(thesis_design(sc, 4 * ARCSEC), omega=(w, w), demod_phase=(phi, phi))
    m1 = simulate(sc, d, [0], "esc+qd", horizon=30.0, dt=1e-3, record=False).mean_signal((10, 30))
    m2 = simulate(sc, d, [0], "esc+qd", horizon=30.0, dt=2.5e-4, record=False).mean_signal((10, 30))
    assert abs(m1[0] - m2[0]) < 1e-3
