"""Structures: frequency responses against python-control, derivatives, affine detection."""

import control
import numpy as np
import pytest

from qftsynth.structures import Structure

CASES = [
    ("k*(s/z + 1)/(s/p + 1)", {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]}),
    (
        "k*(s/z + 1)/((s/wp)^2 + 2*zp*s/wp + 1)",
        {"k": [1e-2, 1e6], "z": [1e-2, 1e4], "wp": [1, 1e6], "zp": [0.2, 5]},
    ),
    ("pid(kp, ki, kd, n)", {"kp": [0.1, 100], "ki": [0.1, 10], "kd": [0.01, 10], "n": [1, 100]}),
    (
        "k*notch(wn, a, b)*lead(z, p)",
        {
            "k": [1, 100],
            "wn": [1, 10],
            "a": [0.01, 1],
            "b": [0.2, 3],
            "z": [0.1, 10],
            "p": [1, 100],
        },
    ),
    ("g*cpole(w, zeta)/s", {"g": [0.1, 10], "w": [1, 10], "zeta": [0.1, 2]}),
]


def _random_values(st: Structure, rng) -> dict:
    lo, hi = st.scaled_bounds()
    return st.from_scaled(lo + (hi - lo) * rng.random(lo.size))


def _control_tf(text: str, v: dict):
    """The same structure built from python-control blocks (independent of our parser)."""
    s = control.tf("s")
    if text.startswith("k*(s/z + 1)/(s/p"):
        return v["k"] * (s / v["z"] + 1) / (s / v["p"] + 1)
    if text.startswith("k*(s/z + 1)/((s/wp)"):
        return v["k"] * (s / v["z"] + 1) / ((s / v["wp"]) ** 2 + 2 * v["zp"] * s / v["wp"] + 1)
    if text.startswith("pid"):
        return v["kp"] + v["ki"] / s + v["kd"] * v["n"] * s / (s + v["n"])
    if text.startswith("k*notch"):
        wn, a, b = v["wn"], v["a"], v["b"]
        return (
            v["k"]
            * (s**2 + 2 * a * wn * s + wn**2)
            / (s**2 + 2 * b * wn * s + wn**2)
            * (s / v["z"] + 1)
            / (s / v["p"] + 1)
        )
    return v["g"] / ((s / v["w"]) ** 2 + 2 * v["zeta"] * s / v["w"] + 1) / s


@pytest.mark.parametrize("text,params", CASES)
def test_frequency_response_equals_python_control(text, params):
    st = Structure.parse(text, params)
    rng = np.random.default_rng(3)
    w = np.logspace(-2, 4, 200)
    for _ in range(5):
        v = _random_values(st, rng)
        ours = st.frequency_response(w, v)
        ref = control.frequency_response(_control_tf(text, v), w)
        ref = np.asarray(ref.complex if hasattr(ref, "complex") else ref[0] * np.exp(1j * ref[1]))
        np.testing.assert_allclose(ours, np.ravel(ref), rtol=1e-8, atol=1e-12)
        num, den = st.rational(v)  # the expanded coefficients give the same response
        ref2 = np.array([control.evalfr(control.tf(num, den), 1j * x) for x in w[::40]])
        np.testing.assert_allclose(ref2, ours[::40], rtol=1e-6)


@pytest.mark.parametrize("text,params", CASES)
def test_jacobians_match_finite_differences(text, params):
    st = Structure.parse(text, params)
    v = _random_values(st, np.random.default_rng(5))
    w = np.logspace(-1, 3, 30)
    J = st.response_jacobian(w, v)
    z = st.to_scaled(v)
    h = 1e-6
    for i in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        fd = (
            st.frequency_response(w, st.from_scaled(zp))
            - st.frequency_response(w, st.from_scaled(zm))
        ) / (2 * h)
        np.testing.assert_allclose(J[i], fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


def test_affine_split_finds_outer_parameters():
    ex1 = Structure.parse(*CASES[0])
    assert ex1.affine_split() == (("k", "p", "z"), ())
    assert Structure.parse(*CASES[2]).affine_split() == (("kd", "ki", "kp", "n"), ())
    two_real = Structure.parse(
        "k*(s/z+1)/((s/p1+1)*(s/p2+1))",
        {"k": [1, 100], "z": [1, 10], "p1": [1, 100], "p2": [1, 100]},
    )
    inner, outer = two_real.affine_split()
    assert len(outer) == 1
    notch = Structure.parse(
        "k*notch(wn, a, b)", {"k": [1, 100], "wn": [1, 10], "a": [0.01, 1], "b": [0.2, 3]}
    )
    assert notch.affine_split() == (("a", "b", "wn"), ("k",))
    assert Structure.parse(*CASES[3]).affine_split() is None  # bilinear product of factors


def test_fit_coefficients_recovers_parameters():
    st = Structure.parse(*CASES[1])
    target = {"k": 3.0, "z": 2.0, "wp": 100.0, "zp": 0.5}
    fitted, resid = st.fit_coefficients(*st.coefficients(target), st.representative())
    assert resid < 1e-10
    for k, val in target.items():
        assert fitted[k] == pytest.approx(val, rel=1e-8)


def test_scaled_coordinates_round_trip_and_log_scaling():
    st = Structure.parse("k*(s + a)/(s + 1)", {"k": [1, 100], "a": [-1, 1]})
    assert st.is_log_scaled("k") and not st.is_log_scaled("a")
    v = {"k": 7.0, "a": -0.3}
    assert st.from_scaled(st.to_scaled(v)) == pytest.approx(v)


def test_symbolic_coefficients_equal_numeric():
    st = Structure.parse(*CASES[2])
    v = _random_values(st, np.random.default_rng(9))
    num, den = st.symbolic_coefficients(v)
    n = np.array(num, dtype=float) / den[0]
    d = np.array(den, dtype=float) / den[0]
    rn, rd = st.rational(v)
    np.testing.assert_allclose(n[-rn.size :], rn, rtol=1e-10)
    np.testing.assert_allclose(d, rd, rtol=1e-10)


def test_generic_rational_and_hf_gain():
    g = Structure.generic(1, 2, integrators=1)
    v = {"b1": 2.0, "b0": 3.0, "a1": 5.0}
    assert g.hf_gain(v) == pytest.approx(2.0)
    assert g.rational(v)[1].tolist() == [1.0, 5.0, 0.0]


def test_a_bare_block_name_says_how_to_call_it():
    # "lead" alone parses as a parameter named lead: the message names the block's arguments
    from qftsynth.errors import InputError
    from qftsynth.structures import Structure

    with pytest.raises(InputError, match=r"lead is a named block: .*lead\(z, p\)"):
        Structure.parse("k*lead", {"k": [1, 2]})
