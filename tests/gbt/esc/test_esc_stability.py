"""Averaged test (4.2), thesis formula vs (4.16), Floquet multipliers, simulation cross-check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from qftsynth.gbt.esc.cli import fast_dither_design
from qftsynth.gbt.esc.design import thesis_design
from qftsynth.gbt.esc.reproduce import calibrated_amplitude
from qftsynth.gbt.esc.scenario import load_scenario
from qftsynth.gbt.esc.stability import (
    averaged_matrix,
    averaged_poles,
    convergence_check,
    floquet_multipliers,
    slow_pair,
    thesis_formula_poles,
)

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"


@pytest.fixture(scope="module")
def sc():
    return load_scenario(PROBLEM)


def _direct_poles(sc, d):
    """Eigenvalues of the closed loop θ̂ = −(C_i G_act/s) M θ̂ built as one state matrix."""
    num = d.lowpass * np.asarray(sc.plant.num)
    den = np.polymul([1.0, d.lowpass, 0.0], sc.plant.den)
    A, B, C = _ccf(num, den)
    M = averaged_matrix(sc, d)
    Ab = sla.block_diag(A, A)
    Bb = sla.block_diag(B, B)
    Cb = sla.block_diag(C, C)
    return np.linalg.eigvals(Ab - Bb @ M @ Cb)


def _ccf(num, den):
    from scipy.signal import tf2ss

    A, B, C, _ = tf2ss(num, den)
    return A, B, C


@pytest.mark.parametrize(
    "reading, demod", [("text", "compensated"), ("text", "literal"), ("printed", "compensated")]
)
def test_averaged_poles_match_direct_linear_algebra(sc, reading, demod):
    a = {"text": sc.thesis.amplitude_text, "printed": sc.thesis.amplitude_printed}[reading]
    d = thesis_design(sc, a, demod)
    lam = np.sort_complex(averaged_poles(sc, d))
    ref = np.sort_complex(_direct_poles(sc, d))
    assert len(lam) == 14
    np.testing.assert_allclose(lam, ref, rtol=1e-6, atol=1e-8)


def test_thesis_formula_reproduces_416_slow_pair(sc):
    a = calibrated_amplitude(sc)
    s = slow_pair(thesis_formula_poles(sc, a))
    target = complex(*sc.thesis.target_slow_pole)
    assert abs(s) == pytest.approx(abs(target), rel=1e-8)  # fitted
    assert s.real == pytest.approx(target.real, rel=0.01)  # predicted
    assert s.imag == pytest.approx(target.imag, rel=0.01)  # predicted
    lam = thesis_formula_poles(sc, a)
    assert np.all(lam.real < 0)
    # the low-pass pair of (4.16), -0.4850 ± 0.0191j, is predicted too
    second = lam[np.argsort(np.abs(lam))][2]
    assert abs(second - complex(-0.4849954, 0.0190746 * np.sign(second.imag))) < 1e-3


@pytest.mark.slow
def test_floquet_matches_averaged_slow_pole(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text)
    mu = floquet_multipliers(sc, d)
    assert np.all(np.abs(mu) < 1)
    T = 2 * np.pi / d.omega[0]
    expo = np.log(mu[0].astype(complex)) / T
    s = slow_pair(averaged_poles(sc, d))
    assert abs(expo.real - s.real) < 0.1 * abs(s.real)
    assert abs(abs(expo.imag) - abs(s.imag)) < 0.05 * abs(s.imag)


def test_literal_phase_with_one_arcsec_is_unstable_in_both_tests(sc):
    d = thesis_design(sc, sc.thesis.amplitude_text, "literal")
    assert averaged_poles(sc, d).real.max() > 0
    assert np.abs(floquet_multipliers(sc, d)).max() > 1


def test_simulated_convergence_matches_dominant_averaged_pole(sc):
    d = fast_dither_design(sc)
    cc = convergence_check(sc, d, (2 * 4.848e-6, -2 * 4.848e-6))
    assert cc.relative_error < 0.2


@pytest.mark.parametrize("hw", [5.0, 20.0])
def test_highpass_design_simulation_floquet_and_averaged_agree(sc, hw):
    """A high-pass s/(s+h_w) in the output path, in all three models: the averaged slow pole
    (no self-dither, T = G_act·Y), the Floquet multiplier and the simulated decay agree."""
    from dataclasses import replace

    from qftsynth.gbt.esc.design import compensating_phase

    d = fast_dither_design(sc)
    phi = compensating_phase(sc.plant, d.omega[0], d.washout, hw)
    e = replace(d, highpass=hw, demod_phase=(phi, phi))
    # same averaged gain as the design without the high-pass
    e = replace(
        e, k=tuple(np.array(e.k) * averaged_matrix(sc, d)[0, 0] / averaged_matrix(sc, e)[0, 0])
    )
    lam = averaged_poles(sc, e)
    assert lam.real.max() == pytest.approx(averaged_poles(sc, d).real.max(), rel=0.02)
    mu = floquet_multipliers(sc, e)
    T = 2 * np.pi / e.omega[0]
    assert abs(mu[0]) == pytest.approx(np.exp(lam.real.max() * T), abs=2e-3)
    cc = convergence_check(sc, e, (2 * 4.848e-6, -2 * 4.848e-6))
    assert cc.relative_error < 0.2
