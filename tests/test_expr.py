"""Safe expression parser: values, rational forms, delays, named blocks and hostile strings."""

import control
import numpy as np
import pytest

from qftsynth.errors import ExpressionError, InputError
from qftsynth.expr import MAX_LENGTH, parse_expression


def test_values_match_python_control():
    e = parse_expression("k*a/(s*(s+a))")
    w = np.logspace(-2, 2, 50)
    ref = control.tf([2.0 * 3.0], [1, 3.0, 0])
    np.testing.assert_allclose(e.frequency_response(w, {"k": 2, "a": 3}), ref(1j * w), rtol=1e-12)
    num, den, delay = e.rational({"k": 2, "a": 3})
    np.testing.assert_allclose(num, [6.0])
    np.testing.assert_allclose(den, [1, 3, 0])
    assert delay == 0.0


def test_precedence_and_associativity():
    e = parse_expression("2^3^2 - -1 + 2*3/4 ** 1")
    assert e.evaluate(0.0).real == pytest.approx(2**9 + 1 + 1.5)
    assert parse_expression("-s^2").evaluate(2.0).real == pytest.approx(-4.0)
    assert parse_expression("1e-3*s").rational()[0].tolist() == [1e-3, 0.0]


def test_broadcasting_over_plants_and_frequencies():
    e = parse_expression("k/(s+a)")
    k = np.array([[1.0], [2.0]])
    out = e.frequency_response([1.0, 2.0, 3.0], {"k": k, "a": 1.0})
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[1], 2 * out[0])


def test_delay_is_exact_in_frequency_domain():
    e = parse_expression("exp(-0.2*s)*10/(s+1)")
    w = np.array([0.5, 5.0, 50.0])
    np.testing.assert_allclose(e.frequency_response(w), 10 / (1j * w + 1) * np.exp(-0.2j * w))
    num, den, delay = e.rational()
    assert delay == pytest.approx(0.2)
    with pytest.raises(ExpressionError):
        e.transfer_function()


def test_named_blocks_expand():
    e = parse_expression("k*lead(z, p)*notch(3.84, 0.01, 1)")
    assert e.parameters == ("k", "p", "z")
    w = np.logspace(-1, 1, 20)
    ref = (
        2
        * control.tf([1, 1], [0.1, 1])
        * control.tf([1, 2 * 0.01 * 3.84, 3.84**2], [1, 2 * 3.84, 3.84**2])
    )
    np.testing.assert_allclose(
        e.frequency_response(w, {"k": 2, "z": 1, "p": 10}), ref(1j * w), rtol=1e-12
    )


@pytest.mark.parametrize(
    "text, where",
    [
        ("1+", 2),
        ("(s+1", 0),
        ("s+1)", 3),
        ("sin(s)", 0),
        ("s^s", 1),
        ("s^1.5", 1),
        ("s^1000", 1),
        ("1+exp(-s)", 2),
        ("exp(s)", 0),
        ("a $ b", 2),
        ("2..3", 2),
        ("", None),
        ("lead(1)", 0),
        ("k*", 2),
        ("()", 1),
    ],
)
def test_errors_name_text_and_position(text, where):
    with pytest.raises(ExpressionError) as info:
        e = parse_expression(text)
        e.rational({})
    err = info.value
    assert isinstance(err, ValueError)
    if where is not None:
        assert err.position == where
        assert repr(text) in str(err)


@pytest.mark.parametrize(
    "text",
    [
        "(" * 500 + "1" + ")" * 500,  # deep nesting
        "-" * 5000 + "1",  # deep unary chain
        "1" + "+1" * (MAX_LENGTH // 2),  # too long
        "s" + "*s" * 300,  # degree explosion
        "é*s",
        "s\u200b+1",
        "1e999",
        "__import__('os')",
        "s.real",
        "lambda: 1",
        "[1]",
        "{}",
        "exp(exp(-s))",
        "(s+1)^(s)",
        "1/0",
        "s/(s-s)",
    ],
)
def test_hostile_strings_fail_cleanly(text):
    with pytest.raises(InputError):
        e = parse_expression(text)
        e.rational({})


def test_never_calls_eval(monkeypatch):
    import builtins

    def boom(*a, **k):
        raise AssertionError("eval/exec used")

    monkeypatch.setattr(builtins, "eval", boom)
    monkeypatch.setattr(builtins, "exec", boom)
    assert parse_expression("k*(s/z+1)/(s/p+1)").rational({"k": 1, "z": 2, "p": 3})[0].size == 2


def test_constant_arithmetic_never_raises():
    assert np.isnan(parse_expression("0/0").frequency_response([1.0])[0])
    assert np.isinf(parse_expression("1e308*1e308").frequency_response([1.0])[0])
    assert np.isinf(parse_expression("2^2000").evaluate(1j))


def test_properness_and_degrees():
    assert parse_expression("(s+1)/(s^2+1)").is_proper()
    assert not parse_expression("s^2/(s+1)").is_proper()
    assert parse_expression("0.02*(s^3+64*s^2+748*s+2400)/(s^2+14.4*s+169)").degrees() == (3, 2)


@pytest.mark.parametrize(
    "text, box",
    [
        (
            "k*g1*(s/z + 1)/(s*(s/a + 1)*(s/b + 1))",
            {"k": (1, 3), "g1": (0.9, 1.1), "z": (40, 80), "a": (1, 3), "b": (20, 40)},
        ),
        (
            "K/(s*((J*s + b)*(L*s + R) + K^2))",
            {
                "K": (0.01, 0.02),
                "J": (0.008, 0.012),
                "b": (0.08, 0.12),
                "L": (0.4, 0.6),
                "R": (0.8, 1.2),
            },
        ),
        ("k*exp(-T*s)*exp(-0.1*s)/(tau*s + 1)^2", {"k": (1, 2), "T": (0, 0.5), "tau": (0.5, 2)}),
        # vertices at 0 cancel a leading coefficient for some members only (k) or leave a
        # pole at zero (p): those members are computed alone, as rational() trims them
        (
            "(k*s + 1 - 1/(s + p))/(a*s^2 + b*s + c)",
            {"k": (0, 1), "p": (0, 1), "a": (-1, 1), "b": (0, 1), "c": (1, 2)},
        ),
        ("k^0.5/(s + a^1.5)", {"k": (1, 4), "a": (0, 2)}),
        # products of factors of three and more coefficients: sums of several products, whose
        # rounding depends on the order np.convolve adds them in
        (
            "(a*s^2 + b*s + 1)*(c*s^3 + s + d)/((s^2 + e*s + f)*(s^3 + g*s^2 + 3*s + 1))",
            {
                "a": (0.1, 3),
                "b": (0.3, 7),
                "c": (0.01, 2),
                "d": (1, 9),
                "e": (0.2, 5),
                "f": (1, 30),
                "g": (0.5, 6),
            },
        ),
        (
            "notch(wn, 0.1, 0.5)*pid(kp, ki, kd, 20)",
            {"wn": (1, 3), "kp": (1, 2), "ki": (0, 1), "kd": (0.1, 0.2)},
        ),
    ],
)
def test_rational_many_is_rational_of_each_member_to_the_bit(text, box):
    """rational_many computes a sampled box's members together; each member's coefficients
    and delay are exactly those of rational() at its values (the checker's thousands of
    members and the design set's few are then the same models)."""
    e = parse_expression(text)
    rng = np.random.default_rng(5)
    m = 300
    values = {n: rng.uniform(lo, hi, m) for n, (lo, hi) in box.items()}
    for j, (n, (lo, _hi)) in enumerate(box.items()):
        values[n][j::7] = lo  # box vertices: zeros among them where the interval starts at 0
    many = e.rational_many(values, m)
    assert len(many) == m
    for r, (num, den, delay) in enumerate(many):
        ref = e.rational({n: float(v[r]) for n, v in values.items()})
        assert np.array_equal(num, ref[0]) and np.array_equal(den, ref[1])
        assert delay == ref[2] and isinstance(delay, float)


def test_rational_many_raises_what_rational_raises():
    e = parse_expression("exp(-T*s)/(s + 1)")
    with pytest.raises(ExpressionError, match="T >= 0"):
        e.rational_many({"T": np.array([0.1, 0.2, -0.3])}, 3)
    e = parse_expression("1/(s - s + k)")
    with pytest.raises(ExpressionError, match="identically zero"):
        e.rational_many({"k": np.array([1.0, 0.0])}, 2)
    with pytest.raises(ExpressionError, match="no value"):
        parse_expression("k/(s + a)").rational_many({"k": np.ones(2)}, 2)
