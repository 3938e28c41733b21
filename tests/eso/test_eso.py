"""Tests of qftsynth.eso: closed forms against the state-space observer (3.6)/(3.7) and more."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qftsynth.errors import InputError
from qftsynth.eso import (
    ExtendedStateObserver,
    discrete_eso_controller,
    equivalent_plant,
    equivalent_plant_response,
    eso_loop,
    eso_loop_response,
    eso_sensitivity,
    model_matching,
    model_matching_error,
    model_matching_ratio,
    prefilter_path,
    prefilter_path_response,
    total_controller,
    total_controller_response,
)

s = control.tf("s")


def _relerr(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def _ss_response(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """``C (jωI − A)^{-1} B`` by a direct solve per frequency, shape (n_in, n_freq)."""
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    eye = np.eye(A.shape[0])
    return np.array([(C @ np.linalg.solve(1j * w * eye - A, B))[0] for w in omega]).T


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("omega0", [0.5, 4.0, 100.0])
def test_closed_forms_equal_state_space(n, omega0):
    eso = ExtendedStateObserver(n, b0=0.02, omega0=omega0)
    omega = np.logspace(-2, 2, 201) * omega0
    fr = _ss_response(eso.state_space(), omega)
    # f̂ = −b0·H1·u + b0·H2·y  ⇔  u = u0 − f̂/b0 = u0 − H1·u − H2·y
    # (docs/architecture.md#the-linear-eso)
    h1_ss, h2_ss = fr[0] / eso.b0, fr[1] / eso.b0
    assert _relerr(eso.h1_response(omega), h1_ss) < 1e-9
    assert _relerr(eso.h2_response(omega), h2_ss) < 1e-9
    assert _relerr(eso.h1_prime_response(omega), 1 / (1 + h1_ss)) < 1e-9
    assert _relerr(eso.h1_prime_h2_response(omega), h2_ss / (1 + h1_ss)) < 1e-9
    # python-control transfer functions of the closed forms agree too
    jw = 1j * omega
    assert _relerr(eso.h1()(jw), h1_ss) < 1e-9
    assert _relerr(eso.h2()(jw), h2_ss) < 1e-9
    assert _relerr(eso.h1_prime()(jw), 1 / (1 + h1_ss)) < 1e-9
    assert _relerr(eso.h1_prime_h2()(jw), h2_ss / (1 + h1_ss)) < 1e-9


def test_gains_and_state_space_structure():
    eso = ExtendedStateObserver(2, b0=3.0, omega0=2.0)
    assert eso.gains == (6.0, 12.0, 8.0)
    ss = eso.state_space()
    assert ss.input_labels == ["u", "y"] and ss.output_labels == ["f_hat"]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(ss.A)), [-2, -2, -2], atol=1e-4)
    np.testing.assert_array_equal(np.asarray(ss.B)[:, 0], [0, 3.0, 0])
    # n = 2 closed form of H1'·H2 from docs/architecture.md#the-linear-eso
    w = np.logspace(-1, 1, 7)
    ref = 8.0 * 1j * w / (3.0 * ((1j * w) ** 2 + 6 * 1j * w + 12))
    assert _relerr(eso.h1_prime_h2_response(w), ref) < 1e-12


def test_large_omega0_keeps_precision():
    # the expanded form (s+ω0)^3 − ω0^3 would lose ~12 digits at ω = 1e-3·ω0 for ω0 = 1e4
    eso = ExtendedStateObserver(2, b0=1.0, omega0=1e4)
    w = np.array([1e-3, 1.0, 1e6])
    s_ = 1j * w
    exact = s_ * (s_**2 + 3e4 * s_ + 3e8) / (s_ + 1e4) ** 3
    assert _relerr(eso.one_plus_h1_response(w), exact) < 1e-13
    # ω0^(n+1) = 1e270: the coefficient form would be at the edge of float range, the
    # factored form stays finite and matches its asymptotes
    big = ExtendedStateObserver(8, b0=1.0, omega0=1e30)
    wb = np.logspace(27, 33, 7)
    for f in (big.h1_prime_h2_response, big.h2_response, big.one_plus_h1_response):
        assert np.all(np.isfinite(f(wb)))
    assert _relerr(big.h1_prime_h2_response(wb[-1:]), 1e270 / (1j * wb[-1:])) < 0.05


@pytest.mark.parametrize("n", [1, 2, 3])
def test_model_plant_is_invariant(n):
    b0 = 2.5
    eso = ExtendedStateObserver(n, b0=b0, omega0=3.0)
    P = b0 / s**n
    w = np.logspace(-3, 3, 61)
    assert _relerr(equivalent_plant_response(P(1j * w), w, eso), P(1j * w)) < 1e-12
    assert _relerr(equivalent_plant(P, eso)(1j * w), P(1j * w)) < 1e-12


def test_low_frequency_equivalent_plant_is_model():
    b0, w0 = 20.0, 50.0
    eso = ExtendedStateObserver(2, b0=b0, omega0=w0)
    P = 1.3 * b0 / (s * (s + 0.5))  # type 1 below 0.5 rad/s and a wrong gain: not b0/s²
    w = np.logspace(-3, 0, 31)  # far below ω0
    pe = equivalent_plant_response(P(1j * w), w, eso)
    model = b0 / (1j * w) ** 2
    assert _relerr(pe, model) < 0.1
    # the real plant differs from the model by far more
    assert _relerr(P(1j * w), model) > 0.9


def test_vectorised_forms_equal_python_control():
    eso = ExtendedStateObserver(2, b0=20.0, omega0=4.0)
    plants = [20.0 * k / (s * (s + a)) for k in (0.7, 1.0, 1.4) for a in (10.0, 20.0)]
    w = np.logspace(-2, 2, 80)
    PR = np.array([P(1j * w) for P in plants])  # (n_plants, n_freq)
    Co = 0.01 * (s / 0.3 + 1) / (s / 4.3 + 1)
    Fo = (s**2 + 2 * 0.01 * 3.84 * s + 3.84**2) / (s**2 + 2 * 3.84 * s + 3.84**2)
    F = 1 / (s / 0.52 + 1)
    pe = equivalent_plant_response(PR, w, eso)
    lp = eso_loop_response(PR, w, eso)
    for i, P in enumerate(plants):
        assert _relerr(pe[i], equivalent_plant(P, eso)(1j * w)) < 1e-10
        assert _relerr(pe[i], control.feedback(P * eso.h1_prime(), eso.h2())(1j * w)) < 1e-9
        assert _relerr(lp[i], eso_loop(P, eso)(1j * w)) < 1e-10
        sens = np.abs(1 / (1 + eso_loop(P, eso)(1j * w)))
        assert _relerr(eso_sensitivity(PR, w, eso)[i], sens) < 1e-9
        mm = np.abs(equivalent_plant(P, eso)(1j * w) * Fo(1j * w))
        assert _relerr(model_matching(PR, w, eso, Fo(1j * w))[i], mm) < 1e-9
    ct = total_controller_response(Co(1j * w), w, eso, Fo(1j * w))
    assert _relerr(ct, total_controller(eso, Co, Fo)(1j * w)) < 1e-10
    assert _relerr(ct, (eso.h1_prime() * (Fo * Co + eso.h2()))(1j * w)) < 1e-9
    pp = prefilter_path_response(Co(1j * w), w, eso, Fo(1j * w), F(1j * w))
    assert _relerr(pp, prefilter_path(eso, Co, Fo, F)(1j * w)) < 1e-10
    ratio = model_matching_ratio(PR, w, eso)
    mags = np.abs(pe)
    ref = np.array(
        [max(mags[i, k] / mags[j, k] for i in range(6) for j in range(6)) for k in range(w.size)]
    )
    assert _relerr(ratio, ref) < 1e-12


def test_broadcasting_shapes():
    eso = ExtendedStateObserver(1, b0=1.0, omega0=2.0)
    w = np.logspace(-1, 1, 5)
    P = np.ones((3, 4, 5), complex)
    assert equivalent_plant_response(P, w, eso).shape == (3, 4, 5)
    assert eso_sensitivity(P[0, 0], w, eso).shape == (5,)
    assert np.shape(equivalent_plant_response(2.0, 3.0, eso)) == ()
    with pytest.raises(InputError) as info:
        equivalent_plant_response(np.ones((3, 4)), w, eso)
    assert info.value.key == "plant_resp"


def test_model_matching_error_difference_form():
    b0 = 2.0
    eso = ExtendedStateObserver(2, b0=b0, omega0=10.0)
    w = np.logspace(-1, 1, 9)
    exact = b0 / (1j * w) ** 2
    assert np.max(model_matching_error(exact, w, eso)) < 1e-9 * np.max(np.abs(exact))
    P = 1.5 * exact
    pe = equivalent_plant_response(P, w, eso)
    np.testing.assert_allclose(model_matching_error(P, w, eso), np.abs(pe - exact), rtol=1e-12)


@pytest.mark.parametrize("method, tol", [("tustin", 1e-4), ("zoh", 1e-2)])
def test_discrete_block_matches_continuous_at_low_frequency(method, tol):
    eso = ExtendedStateObserver(2, b0=20.0, omega0=4.0)
    Co = 0.01 * (s / 0.3 + 1) / (s / 4.3 + 1)
    F = 1 / (s / 0.52 + 1)
    Ts = 1e-3
    w = np.logspace(-2, 1, 25)
    z = np.exp(1j * w * Ts)
    law = eso.control_law_block(Ts, method)
    assert law.input_labels == ["u0", "y"] and law.output_labels == ["u"]
    fr = law(z)
    assert _relerr(fr[0, 0], eso.h1_prime()(1j * w)) < tol
    assert _relerr(fr[0, 1], -eso.h1_prime_h2()(1j * w)) < tol
    K = discrete_eso_controller(eso, Co, 1.0, F, Ts=Ts, method=method)
    assert K.input_labels == ["r", "y"] and K.output_labels == ["u"]
    fr = K(z)
    assert _relerr(fr[0, 0], prefilter_path(eso, Co, 1.0, F)(1j * w)) < tol
    assert _relerr(fr[0, 1], -total_controller(eso, Co)(1j * w)) < tol


def test_discretize_methods():
    eso = ExtendedStateObserver(3, b0=1.0, omega0=5.0)
    for method in ("zoh", "tustin"):
        d = eso.discretize(0.02, method)
        assert d.dt == 0.02
        np.testing.assert_allclose(
            np.abs(d.poles()),
            np.exp(-5 * 0.02) if method == "zoh" else (1 - 0.05) / (1 + 0.05),
            rtol=1e-3,
        )
    with pytest.raises(InputError):
        eso.discretize(0.02, "euler")
    with pytest.raises(InputError):
        eso.discretize(-1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(order=0, b0=1.0, omega0=1.0),
        dict(order=1.5, b0=1.0, omega0=1.0),
        dict(order=True, b0=1.0, omega0=1.0),
        dict(order=2, b0=0.0, omega0=1.0),
        dict(order=2, b0=float("inf"), omega0=1.0),
        dict(order=2, b0=1.0, omega0=0.0),
        dict(order=2, b0=1.0, omega0=float("nan")),
        dict(order=2, b0="1", omega0=1.0),
    ],
)
def test_validation(kwargs):
    with pytest.raises(InputError) as info:
        ExtendedStateObserver(**kwargs)
    assert info.value.key in ("order", "b0", "omega0")


def test_bad_frequencies_and_plants():
    eso = ExtendedStateObserver(2, b0=1.0, omega0=1.0)
    with pytest.raises(InputError):
        eso.h2_response([0.0, 1.0])
    with pytest.raises(InputError):
        eso.h2_response(np.ones((2, 2)))
    with pytest.raises(InputError):
        equivalent_plant(control.tf([[[1]], [[1]]], [[[1, 1]], [[1, 2]]]), eso)
    with pytest.raises(InputError):
        model_matching_ratio(np.ones(3), np.ones(3), eso)


def test_frozen_and_hashable():
    a = ExtendedStateObserver(np.int64(2), np.float64(1.0), 3)
    assert a == ExtendedStateObserver(2, 1.0, 3.0)
    assert hash(a) == hash(ExtendedStateObserver(2, 1, 3))
    assert type(a.order) is int and type(a.omega0) is float
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        a.omega0 = 5.0  # type: ignore[misc]
