"""The numeric side of an expression: evaluating its tree, and its rational coefficients.

Coefficient arrays are in descending powers of ``s``.  :func:`rational` gives one member's
``(num, den, delay)``; :func:`rational_many` the same for many members at once, row by row, to
the bit (see the comment above :func:`polymul_rows`); :func:`factors` and
:func:`proper_sections` keep the factors as written, for well-conditioned realisations;
:func:`symbolic_rational` forms the coefficients with generic arithmetic (casadi symbols).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..errors import ExpressionError, InputError
from ._parse import MAX_EXPONENT, Bin, Exp, Name, Node, Num, Unary, const_value, has_s

__all__ = [
    "MAX_DEGREE",
    "evaluate_tree",
    "trim",
    "polymul",
    "polymul_rows",
    "polyadd_rows",
    "rational",
    "rational_many",
    "factors",
    "proper_sections",
    "symbolic_rational",
]

MAX_DEGREE = 200
"""Largest polynomial degree a rational form may reach."""


# --------------------------------------------------------------------------------------------
# numeric evaluation


def evaluate_tree(node: Node, s, env: Mapping[str, object]):
    """The tree's value at ``s`` with parameter values ``env``, in the written order of the
    operations (numpy arrays broadcast; any type with ``+ - * /`` works, see
    :meth:`Expression.evaluate_generic <qftsynth.expr.Expression.evaluate_generic>`)."""
    if isinstance(node, Num):
        # numpy scalars: 0/0 and overflow give nan/inf under errstate instead of raising
        return np.float64(node.value)
    if isinstance(node, Name):
        if node.name == "s":
            return s
        return env[node.name]
    if isinstance(node, Unary):
        v = evaluate_tree(node.arg, s, env)
        return -v if node.op == "-" else v
    if isinstance(node, Exp):
        return np.exp(evaluate_tree(node.arg, s, env))
    a = evaluate_tree(node.left, s, env)
    if node.op == "^":
        e = const_value(node.right)
        if e is not None and e == round(e):
            return _int_power(a, int(e))
        return a ** evaluate_tree(node.right, s, env)
    b = evaluate_tree(node.right, s, env)
    if node.op == "+":
        return a + b
    if node.op == "-":
        return a - b
    if node.op == "*":
        return a * b
    try:
        return np.true_divide(a, b)  # scalar operands too: inf/nan like arrays, never raise
    except TypeError:
        return a / b  # a type of its own (Expression.evaluate_generic) divides itself


def _int_power(a, n: int):
    if n == 0:
        return np.ones_like(a) if isinstance(a, np.ndarray) else 1.0
    if n < 0:
        return 1.0 / _int_power(a, -n)
    result = None
    base = a
    while n:
        if n & 1:
            result = base if result is None else result * base
        n >>= 1
        if n:
            base = base * base
    return result


# polynomial (rational) arithmetic on coefficient arrays, descending powers


def trim(p: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    if p.size and p[0] != 0.0:
        # the common case, and the hot path of building thousands of member models
        return p
    nz = np.flatnonzero(p != 0.0)
    return p[nz[0] :] if nz.size else np.zeros(1)


def polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.polymul`` of two coefficient arrays (leading zeros dropped, then convolved)
    without its ``poly1d`` round trip, which dominates building thousands of member models."""
    return np.convolve(trim(a), trim(b))


def _rat(node: Node, env: Mapping[str, float], text: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(num, den, delay) of a subtree, with delay the total T of exp(-T*s) factors."""
    if isinstance(node, Num):
        return np.array([node.value]), np.array([1.0]), 0.0
    if isinstance(node, Name):
        if node.name == "s":
            return np.array([1.0, 0.0]), np.array([1.0]), 0.0
        return np.array([float(env[node.name])]), np.array([1.0]), 0.0
    if isinstance(node, Unary):
        n, d, t = _rat(node.arg, env, text)
        return (-n if node.op == "-" else n), d, t
    if isinstance(node, Exp):
        n, d, _ = _rat(node.arg, env, text)
        n, d = trim(n), trim(d)
        if d.size != 1 or n.size > 2 or (n.size == 2 and n[1] != 0.0):
            raise ExpressionError("exp(...) argument must be -T*s (a pure delay)", text, node.pos)
        slope = n[0] / d[0] if n.size == 2 else 0.0
        if slope > 0 or not math.isfinite(slope):
            raise ExpressionError(
                "exp(...) must be a delay exp(-T*s) with T >= 0 (a "
                "positive exponent would be a prediction)",
                text,
                node.pos,
            )
        return np.array([1.0]), np.array([1.0]), -slope
    if node.op == "^":
        e = const_value(node.right)
        n, d, t = _rat(node.left, env, text)
        if e is None or e != round(e):
            if not has_s(node.left):
                v = float(n[-1] / d[-1]) ** float(evaluate_tree(node.right, None, env))
                return np.array([v]), np.array([1.0]), 0.0
            raise ExpressionError("non-integer power of an s-dependent base", text, node.pos)
        k = int(e)
        if k < 0:
            n, d, k = d, n, -k
        return _poly_pow(n, k), _poly_pow(d, k), 0.0
    n1, d1, t1 = _rat(node.left, env, text)
    n2, d2, t2 = _rat(node.right, env, text)
    if node.op == "+":
        out = np.polyadd(polymul(n1, d2), polymul(n2, d1)), polymul(d1, d2), 0.0
    elif node.op == "-":
        out = np.polysub(polymul(n1, d2), polymul(n2, d1)), polymul(d1, d2), 0.0
    elif node.op == "*":
        out = polymul(n1, n2), polymul(d1, d2), t1 + t2
    else:
        out = polymul(n1, d2), polymul(d1, n2), t1 - t2
    if out[0].size - 1 > MAX_DEGREE or out[1].size - 1 > MAX_DEGREE:
        raise OverflowError
    return out


def _collect_factors(node: Node, env: Mapping[str, float], text: str, sign: int, out: list) -> None:
    """Flatten a product/quotient tree into (num, den) factors (``sign`` -1 inverts)."""
    if isinstance(node, Bin) and node.op in ("*", "/"):
        _collect_factors(node.left, env, text, sign, out)
        _collect_factors(node.right, env, text, sign if node.op == "*" else -sign, out)
        return
    if isinstance(node, Bin) and node.op == "^" and has_s(node.left):
        e = const_value(node.right)
        if e is not None and e == round(e) and abs(e) <= MAX_EXPONENT:
            for _ in range(abs(int(e))):
                _collect_factors(node.left, env, text, sign if e > 0 else -sign, out)
            return
    if isinstance(node, Unary):
        _collect_factors(node.arg, env, text, sign, out)
        if node.op == "-":
            out.append((np.array([-1.0]), np.array([1.0])))
        return
    if isinstance(node, Exp):
        return
    n, d, _ = _rat(node, env, text)
    out.append((n, d) if sign > 0 else (d, n))


def proper_sections(factors: list) -> list | None:
    """Regroup factors so that each is proper (degree num <= degree den)."""
    secs = [[np.asarray(n, float), np.asarray(d, float)] for n, d in factors]

    def rd(sec):
        return (sec[1].size - 1) - (sec[0].size - 1)

    improper = [s for s in secs if rd(s) < 0]
    proper = [s for s in secs if rd(s) >= 0]
    while improper:
        s = improper.pop()
        room = [p for p in proper if rd(p) > 0]
        if not room:
            if proper:
                # merge into the section with most room; may stay improper and be re-queued
                p = max(proper, key=rd)
            else:
                return None
        else:
            p = max(room, key=rd)
        p[0] = np.polymul(p[0], s[0])
        p[1] = np.polymul(p[1], s[1])
        if rd(p) < 0:
            proper.remove(p)
            if not proper:
                return None
            improper.append(p)
    return [(n, d) for n, d in proper]


def _poly_pow(p: np.ndarray, k: int) -> np.ndarray:
    out = np.array([1.0])
    for _ in range(k):
        out = polymul(out, p)
        if out.size - 1 > MAX_DEGREE:
            raise OverflowError
    return out


# the same arithmetic on many members at once: one row of coefficients per member.  Every
# operation is the one the single-member functions above apply, in the same order (np.convolve
# sums over the longer factor's index, ascending), so a member's coefficients come out as
# they would one by one.  A member whose polynomials lose a leading coefficient where the
# others keep theirs (a parameter value cancelling it), or that fails a check, is marked in
# ``bad`` and left to the single-member path, which trims it or raises the error it always did.


def _trim_rows(p: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Drop the leading columns that are zero in every row (all zero: one zero column); rows
    that still lead with a zero are marked ``bad``."""
    nz = np.flatnonzero(np.any(p != 0.0, axis=0))
    if nz.size == 0:
        return np.zeros((p.shape[0], 1))
    p = p[:, nz[0] :]
    if p.shape[1] > 1:
        bad |= p[:, 0] == 0.0
    return p


#: the shorter factor's length up to which :func:`polymul_rows` sums as ``np.convolve`` does
#: (beyond it, np.convolve's dot product may accumulate in blocks: the rows are convolved one
#: by one there)
_ROW_CONVOLVE = 8


def polymul_rows(a: np.ndarray, b: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """:func:`polymul` of each row of ``a`` (shape (m, ka)) with the same row of ``b``.

    Leading columns zero in every row are dropped first; a row that still leads with a zero
    (its own product would be shorter) is marked in ``bad`` for the caller to redo alone.
    The other rows equal :func:`polymul` of that row, to the bit.
    """
    a, b = _trim_rows(a, bad), _trim_rows(b, bad)
    if b.shape[1] > a.shape[1]:
        a, b = b, a
    ka, kb = a.shape[1], b.shape[1]
    if kb > _ROW_CONVOLVE:
        return np.array([np.convolve(x, y) for x, y in zip(a, b, strict=True)]).reshape(
            a.shape[0], -1
        )
    out = np.zeros((a.shape[0], ka + kb - 1))
    for i in range(ka):
        out[:, i : i + kb] += a[:, i : i + 1] * b
    return out


def polyadd_rows(a: np.ndarray, b: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """``np.polyadd`` (``sign`` -1: ``np.polysub``) of each row of ``a`` with the same row of
    ``b``: the shorter padded in front."""
    width = max(a.shape[1], b.shape[1])
    a = np.pad(a, ((0, 0), (width - a.shape[1], 0)))
    b = np.pad(b, ((0, 0), (width - b.shape[1], 0)))
    return a + b if sign > 0 else a - b


def _rat_rows(
    node: Node, env: Mapping[str, np.ndarray], m: int, text: str, bad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_rat` for ``m`` members: (num, den) of shape (m, k) and the delays, shape (m,)."""
    one, nodelay = np.ones((m, 1)), np.zeros(m)
    if isinstance(node, Num):
        return np.full((m, 1), node.value), one, nodelay
    if isinstance(node, Name):
        if node.name == "s":
            return np.tile([1.0, 0.0], (m, 1)), one, nodelay
        return env[node.name].reshape(m, 1), one, nodelay
    if isinstance(node, Unary):
        n, d, t = _rat_rows(node.arg, env, m, text, bad)
        return (-n if node.op == "-" else n), d, t
    if isinstance(node, Exp):
        n, d, _ = _rat_rows(node.arg, env, m, text, bad)
        n, d = _trim_rows(n, bad), _trim_rows(d, bad)
        ok = np.all(d[:, :-1] == 0.0, axis=1) & np.all(n[:, :-2] == 0.0, axis=1)
        lin = n[:, -2] if n.shape[1] >= 2 else np.zeros(m)
        ok &= ~((lin != 0.0) & (n[:, -1] != 0.0))
        slope = np.where(lin != 0.0, lin / d[:, -1], 0.0)
        ok &= np.isfinite(slope) & ~(slope > 0)
        bad |= ~ok
        return one, one, np.where(ok, -slope, 0.0)
    if node.op == "^":
        e = const_value(node.right)
        n, d, _ = _rat_rows(node.left, env, m, text, bad)
        if e is None or e != round(e):
            if has_s(node.left):
                raise ExpressionError("non-integer power of an s-dependent base", text, node.pos)
            return _real_power_rows(node, n, d, env, m, bad), one, nodelay
        k = int(e)
        if k < 0:
            n, d, k = d, n, -k
        return _poly_pow_rows(n, k, bad), _poly_pow_rows(d, k, bad), nodelay
    n1, d1, t1 = _rat_rows(node.left, env, m, text, bad)
    n2, d2, t2 = _rat_rows(node.right, env, m, text, bad)
    if node.op in "+-":
        sign = 1.0 if node.op == "+" else -1.0
        out = (
            polyadd_rows(polymul_rows(n1, d2, bad), polymul_rows(n2, d1, bad), sign),
            polymul_rows(d1, d2, bad),
            nodelay,
        )
    elif node.op == "*":
        out = polymul_rows(n1, n2, bad), polymul_rows(d1, d2, bad), t1 + t2
    else:
        out = polymul_rows(n1, d2, bad), polymul_rows(d1, n2, bad), t1 - t2
    if out[0].shape[1] - 1 > MAX_DEGREE or out[1].shape[1] - 1 > MAX_DEGREE:
        raise OverflowError
    return out


def _real_power_rows(
    node: Bin, n: np.ndarray, d: np.ndarray, env: Mapping[str, np.ndarray], m: int, bad: np.ndarray
) -> np.ndarray:
    """A non-integer power of an s-free base, member by member with Python floats as in
    :func:`_rat` (rare: a parameter under a root)."""
    out = np.zeros((m, 1))
    for r in range(m):
        row_env = {k: float(v[r]) for k, v in env.items()}
        try:
            v = float(n[r, -1] / d[r, -1]) ** float(evaluate_tree(node.right, None, row_env))
        except (OverflowError, ZeroDivisionError):
            v = None
        if isinstance(v, float):
            out[r, 0] = v
        else:
            bad[r] = True
    return out


def _poly_pow_rows(p: np.ndarray, k: int, bad: np.ndarray) -> np.ndarray:
    out = np.ones((p.shape[0], 1))
    for _ in range(k):
        out = polymul_rows(out, p, bad)
        if out.shape[1] - 1 > MAX_DEGREE:
            raise OverflowError
    return out


def rational(
    tree: Node, values: Mapping[str, float], text: str
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(num, den, delay)`` of a tree at parameter ``values``: :meth:`Expression.rational
    <qftsynth.expr.Expression.rational>`, which checks that every parameter has a value."""
    try:
        with np.errstate(all="ignore"):
            num, den, delay = _rat(tree, values, text)
    except OverflowError:
        raise ExpressionError(f"polynomial degree above {MAX_DEGREE}", text) from None
    num, den = trim(num), trim(den)
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
        raise ExpressionError("coefficients are not finite for these parameter values", text)
    if den.size == 1 and den[0] == 0.0:
        raise ExpressionError("denominator is identically zero", text)
    scale = den[0]
    return num / scale, den / scale, float(delay)


def rational_many(
    tree: Node, values: Mapping[str, np.ndarray], m: int, text: str
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """:func:`rational` of ``m`` members at once, ``values`` of shape ``(m,)`` each:
    :meth:`Expression.rational_many <qftsynth.expr.Expression.rational_many>`."""
    bad = np.zeros(m, dtype=bool)
    try:
        with np.errstate(all="ignore"):
            num, den, delay = _rat_rows(tree, values, m, text, bad)
            num, den = _trim_rows(num, bad), _trim_rows(den, bad)
            bad |= ~np.all(np.isfinite(num), axis=1) | ~np.all(np.isfinite(den), axis=1)
            if den.shape[1] == 1:
                bad |= den[:, 0] == 0.0
            scale = den[:, :1]
            num, den = num / scale, den / scale
    except OverflowError:
        bad[:] = True
    out = []
    for r in range(m):
        if bad[r]:
            # alone, as rational() takes it: trimmed, or raising the error it raises there
            out.append(
                rational(tree, {k: float(np.asarray(v[r]).item()) for k, v in values.items()}, text)
            )
        else:
            out.append((num[r].copy(), den[r].copy(), float(delay[r])))
    return out


def factors(
    tree: Node, values: Mapping[str, float], text: str
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The rational part as the product of the factors written in the text:
    :meth:`Expression.factors <qftsynth.expr.Expression.factors>`."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    try:
        with np.errstate(all="ignore"):
            _collect_factors(tree, values, text, 1, out)
    except OverflowError:
        raise ExpressionError(f"polynomial degree above {MAX_DEGREE}", text) from None
    return [(trim(n), trim(d)) for n, d in out]


# --------------------------------------------------------------------------------------------
# generic (symbolic) coefficients: the structures' casadi view


def _padd(a: list, b: list) -> list:
    n = max(len(a), len(b))
    a = [0.0] * (n - len(a)) + list(a)
    b = [0.0] * (n - len(b)) + list(b)
    return [x + y for x, y in zip(a, b, strict=True)]


def _pmul(a: list, b: list) -> list:
    out: list = [0.0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] = out[i + j] + x * y
    return out


def symbolic_rational(node: Node, env: Mapping[str, object]) -> tuple[list, list]:
    """(num, den) of a tree with generic arithmetic (no trimming, no division of values)."""
    if isinstance(node, Num):
        return [node.value], [1.0]
    if isinstance(node, Name):
        if node.name == "s":
            return [1.0, 0.0], [1.0]
        return [env[node.name]], [1.0]
    if isinstance(node, Unary):
        n, d = symbolic_rational(node.arg, env)
        return ([-x for x in n] if node.op == "-" else n), d
    if isinstance(node, Exp):
        raise InputError("a structure cannot contain a delay")
    if node.op == "^":
        e = const_value(node.right)
        n, d = symbolic_rational(node.left, env)
        if e is None or e != round(e):
            raise InputError("symbolic view needs integer powers")
        k = int(e)
        if k < 0:
            n, d, k = d, n, -k
        pn, pd = [1.0], [1.0]
        for _ in range(k):
            pn, pd = _pmul(pn, n), _pmul(pd, d)
        return pn, pd
    n1, d1 = symbolic_rational(node.left, env)
    n2, d2 = symbolic_rational(node.right, env)
    if node.op == "+":
        return _padd(_pmul(n1, d2), _pmul(n2, d1)), _pmul(d1, d2)
    if node.op == "-":
        return _padd(_pmul(n1, d2), [-x for x in _pmul(n2, d1)]), _pmul(d1, d2)
    if node.op == "*":
        return _pmul(n1, n2), _pmul(d1, d2)
    return _pmul(n1, d2), _pmul(d1, n2)
