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
    np.testing.assert_allclose(e.frequency_response(w, {"k": 2, "a": 3}),
                               ref(1j * w), rtol=1e-12)
    num, den, delay = e.rational({"k": 2, "a": 3})
    np.testing.assert_allclose(num, [6.0])
    np.testing.assert_allclose(den, [1, 3, 0])
    assert delay == 0.0


def test_precedence_and_associativity():
    e = parse_expression("2^3^2 - -1 + 2*3/4 ** 1")
    assert e.evaluate(0.0).real == pytest.approx(2 ** 9 + 1 + 1.5)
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
    ref = 2 * control.tf([1, 1], [0.1, 1]) * control.tf([1, 2 * 0.01 * 3.84, 3.84 ** 2],
                                                         [1, 2 * 3.84, 3.84 ** 2])
    np.testing.assert_allclose(e.frequency_response(w, {"k": 2, "z": 1, "p": 10}), ref(1j * w),
                               rtol=1e-12)


@pytest.mark.parametrize("text, where", [
    ("1+", 2), ("(s+1", 0), ("s+1)", 3), ("sin(s)", 0), ("s^s", 1), ("s^1.5", 1),
    ("s^1000", 1), ("1+exp(-s)", 2), ("exp(s)", 0), ("a $ b", 2), ("2..3", 2), ("", None),
    ("lead(1)", 0), ("k*", 2), ("()", 1),
])
def test_errors_name_text_and_position(text, where):
    with pytest.raises(ExpressionError) as info:
        e = parse_expression(text)
        e.rational({})
    err = info.value
    assert isinstance(err, ValueError)
    if where is not None:
        assert err.position == where
        assert repr(text) in str(err)


@pytest.mark.parametrize("text", [
    "(" * 500 + "1" + ")" * 500,       # deep nesting
    "-" * 5000 + "1",                   # deep unary chain
    "1" + "+1" * (MAX_LENGTH // 2),     # too long
    "s" + "*s" * 300,                   # degree explosion
    "é*s", "s\u200b+1", "1e999", "__import__('os')", "s.real", "lambda: 1", "[1]", "{}",
    "exp(exp(-s))", "(s+1)^(s)", "1/0", "s/(s-s)",
])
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
