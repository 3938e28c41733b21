"""Safe expressions: rational functions of ``s`` with named parameters, and a pure delay.

Grammar (whitespace is free)::

    expr    := term (('+' | '-') term)*
    term    := unary (('*' | '/') unary)*
    unary   := ('-' | '+') unary | power
    power   := atom (('^' | '**') unary)?          # right associative
    atom    := NUMBER | NAME | '(' expr ')' | 'exp' '(' expr ')' | BLOCK '(' expr (',' expr)* ')'

``BLOCK`` is one of the named building blocks of :data:`BLOCKS` (``lead(z, p)``,
``notch(wn, a, b)``, ``pid(kp, ki, kd, n)``, ...), expanded when parsed.

``s`` is the Laplace variable; every other name is a parameter.  ``exp(...)`` is accepted only
as a multiplicative pure-delay factor ``exp(-T*s)`` with ``T >= 0``; it is evaluated exactly in
the frequency domain (``exp(-j*omega*T)``) and kept apart from the rational part.

``parse_expression(text, variable="z")`` reads a discrete-time transfer function in ``z``
instead (a plant given in z): the same grammar with ``z`` as the variable, coefficients in
powers of z; ``s`` and ``exp(...)`` are refused there (a delay of k samples is ``z^-k``).

Nothing is ever passed to :func:`eval`; the text is tokenised and parsed by a recursive-descent
parser with limits on length, nesting depth and exponents, so hostile strings fail fast with an
:class:`~qftsynth.errors.ExpressionError` that names the offending text and position.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import ExpressionError

__all__ = ["Expression", "parse_expression", "BLOCKS", "MAX_LENGTH", "MAX_DEPTH", "MAX_EXPONENT"]

MAX_LENGTH = 20_000
"""Longest expression text accepted (characters)."""
MAX_DEPTH = 200
"""Deepest nesting of parentheses/operators accepted."""
MAX_EXPONENT = 64
"""Largest integer power of an ``s``-dependent base (keeps polynomial degrees sane)."""
MAX_DEGREE = 200
"""Largest polynomial degree a rational form may reach."""

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/^(),]))"
)


# --------------------------------------------------------------------------------------------
# syntax tree


@dataclass(frozen=True)
class _Num:
    value: float
    pos: int


@dataclass(frozen=True)
class _Name:
    name: str
    pos: int


@dataclass(frozen=True)
class _Unary:
    op: str
    arg: _Node
    pos: int


@dataclass(frozen=True)
class _Bin:
    op: str
    left: _Node
    right: _Node
    pos: int


@dataclass(frozen=True)
class _Exp:
    arg: _Node
    pos: int


_Node = _Num | _Name | _Unary | _Bin | _Exp


def _tokenize(text: str) -> list[tuple[str, str, int]]:
    tokens: list[tuple[str, str, int]] = []
    pos = 0
    n = len(text)
    while pos < n:
        if text[pos].isspace():
            pos += 1
            continue
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise ExpressionError(f"unexpected character {text[pos]!r}", text, pos)
        kind = m.lastgroup
        assert kind is not None  # every alternative of _TOKEN is a named group
        start = m.start(kind)
        tokens.append((kind, m.group(kind), start))
        pos = m.end()
    tokens.append(("end", "", n))
    return tokens


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0
        self.depth = 0

    def peek(self) -> tuple[str, str, int]:
        return self.tokens[self.i]

    def take(self) -> tuple[str, str, int]:
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def error(self, reason: str, pos: int) -> ExpressionError:
        return ExpressionError(reason, self.text, pos)

    def enter(self, pos: int) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.error(f"nesting deeper than {MAX_DEPTH}", pos)

    def parse(self) -> _Node:
        node = self.expr()
        kind, val, pos = self.peek()
        if kind != "end":
            raise self.error(f"unexpected {val!r}", pos)
        return node

    def expr(self) -> _Node:
        self.enter(self.peek()[2])
        node = self.term()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            _, op, pos = self.take()
            node = _Bin(op, node, self.term(), pos)
        self.depth -= 1
        return node

    def term(self) -> _Node:
        node = self.unary()
        while self.peek()[0] == "op" and self.peek()[1] in ("*", "/"):
            _, op, pos = self.take()
            node = _Bin(op, node, self.unary(), pos)
        return node

    def unary(self) -> _Node:
        kind, val, pos = self.peek()
        if kind == "op" and val in ("+", "-"):
            self.take()
            self.enter(pos)
            arg = self.unary()
            self.depth -= 1
            return _Unary(val, arg, pos)
        return self.power()

    def power(self) -> _Node:
        base = self.atom()
        kind, val, pos = self.peek()
        if kind == "op" and val in ("^", "**"):
            self.take()
            self.enter(pos)
            exponent = self.unary()
            self.depth -= 1
            return _Bin("^", base, exponent, pos)
        return base

    def atom(self) -> _Node:
        kind, val, pos = self.take()
        if kind == "num":
            value = float(val)
            if not math.isfinite(value):
                raise self.error(f"number {val!r} is not finite", pos)
            return _Num(value, pos)
        if kind == "name":
            if val == "exp":
                k2, v2, p2 = self.take()
                if v2 != "(":
                    raise self.error("'exp' must be followed by '('", p2)
                self.enter(p2)
                arg = self.expr()
                self.depth -= 1
                self.expect_close(p2)
                return _Exp(arg, pos)
            if self.peek()[1] == "(" and self.peek()[0] == "op":
                if val in BLOCKS:
                    return self.block(val, pos)
                raise self.error(
                    f"unknown function {val!r} (known: exp, {', '.join(sorted(BLOCKS))})", pos
                )
            return _Name(val, pos)
        if kind == "op" and val == "(":
            self.enter(pos)
            node = self.expr()
            self.depth -= 1
            self.expect_close(pos)
            return node
        if kind == "end":
            raise self.error("unexpected end of expression", pos)
        raise self.error(f"unexpected {val!r}", pos)

    def block(self, name: str, pos: int) -> _Node:
        _, _, open_pos = self.take()
        self.enter(open_pos)
        args = [self.expr()]
        while self.peek()[1] == "," and self.peek()[0] == "op":
            self.take()
            args.append(self.expr())
        self.depth -= 1
        self.expect_close(open_pos)
        arg_names, template = BLOCKS[name]
        if len(args) != len(arg_names):
            raise self.error(
                f"{name}() takes {len(arg_names)} argument(s) "
                f"({', '.join(arg_names)}), got {len(args)}",
                pos,
            )
        return _substitute(_template(name), dict(zip(arg_names, args, strict=True)), pos)

    def expect_close(self, open_pos: int) -> None:
        kind, val, pos = self.take()
        if val != ")" or kind != "op":
            if kind == "end":
                raise self.error("unclosed '('", open_pos)
            raise self.error(f"expected ')' but found {val!r}", pos)


# --------------------------------------------------------------------------------------------
# named building blocks (issue: controller structures), expanded at parse time

BLOCKS: dict[str, tuple[tuple[str, ...], str]] = {
    "gain": (("k",), "k"),
    "integrator": (("k",), "k/s"),
    "zero": (("z",), "(s/z + 1)"),
    "pole": (("p",), "1/(s/p + 1)"),
    "lead": (("z", "p"), "(s/z + 1)/(s/p + 1)"),
    "lag": (("p", "z"), "(s/z + 1)/(s/p + 1)"),
    "cpair": (("w", "zeta"), "(s^2/w^2 + 2*zeta*s/w + 1)"),
    "cpole": (("w", "zeta"), "1/(s^2/w^2 + 2*zeta*s/w + 1)"),
    "notch": (("wn", "a", "b"), "(s^2 + 2*a*wn*s + wn^2)/(s^2 + 2*b*wn*s + wn^2)"),
    "pid": (("kp", "ki", "kd", "n"), "(kp + ki/s + kd*n*s/(s + n))"),
}
"""Named blocks usable as functions in expressions: name -> (arguments, definition).

``lead(z, p)`` and ``lag(p, z)`` are the same first-order section ``(s/z+1)/(s/p+1)``;
``cpair(w, zeta)`` is a normalised complex zero pair, ``cpole`` its inverse, ``notch`` the
dissertation's feed-forward notch, ``pid`` the parallel PID with derivative filter.
"""

_TEMPLATES: dict[str, _Node] = {}


def _template(name: str) -> _Node:
    if name not in _TEMPLATES:
        _TEMPLATES[name] = _Parser(BLOCKS[name][1]).parse()
    return _TEMPLATES[name]


def _substitute(node: _Node, args: dict[str, _Node], pos: int) -> _Node:
    if isinstance(node, _Num):
        return _Num(node.value, pos)
    if isinstance(node, _Name):
        return args.get(node.name, _Name(node.name, pos))
    if isinstance(node, _Unary):
        return _Unary(node.op, _substitute(node.arg, args, pos), pos)
    if isinstance(node, _Exp):
        return _Exp(_substitute(node.arg, args, pos), pos)
    return _Bin(node.op, _substitute(node.left, args, pos), _substitute(node.right, args, pos), pos)


# --------------------------------------------------------------------------------------------
# static analysis


def _names(node: _Node, out: set[str]) -> set[str]:
    if isinstance(node, _Name):
        out.add(node.name)
    elif isinstance(node, _Unary):
        _names(node.arg, out)
    elif isinstance(node, _Bin):
        _names(node.left, out)
        _names(node.right, out)
    elif isinstance(node, _Exp):
        _names(node.arg, out)
    return out


def _has_s(node: _Node) -> bool:
    return "s" in _names(node, set())


def _has_exp(node: _Node) -> bool:
    if isinstance(node, _Exp):
        return True
    if isinstance(node, _Unary):
        return _has_exp(node.arg)
    if isinstance(node, _Bin):
        return _has_exp(node.left) or _has_exp(node.right)
    return False


def _const_value(node: _Node) -> float | None:
    """Value of a parameter-free, s-free subtree, or None."""
    if isinstance(node, _Num):
        return node.value
    if isinstance(node, _Name):
        return None
    if isinstance(node, _Unary):
        v = _const_value(node.arg)
        return None if v is None else (-v if node.op == "-" else v)
    if isinstance(node, _Bin):
        a, b = _const_value(node.left), _const_value(node.right)
        if a is None or b is None:
            return None
        try:
            with np.errstate(all="raise"):
                if node.op == "+":
                    return a + b
                if node.op == "-":
                    return a - b
                if node.op == "*":
                    return a * b
                if node.op == "/":
                    return a / b
                return float(np.float64(a) ** np.float64(b))
        except (FloatingPointError, ZeroDivisionError, OverflowError):
            return None
    return None


def _check(node: _Node, text: str, *, factor_ok: bool) -> None:
    """Check placement of exp() (only as a multiplicative factor) and exponents."""
    if isinstance(node, _Exp):
        if not factor_ok:
            raise ExpressionError(
                "exp(...) is allowed only as a delay factor multiplying the rest of the expression",
                text,
                node.pos,
            )
        if _has_exp(node.arg):
            raise ExpressionError("nested exp(...)", text, node.pos)
        return
    if isinstance(node, _Unary):
        _check(node.arg, text, factor_ok=factor_ok)
        return
    if isinstance(node, _Bin):
        if node.op in ("+", "-"):
            _check(node.left, text, factor_ok=False)
            _check(node.right, text, factor_ok=False)
        elif node.op == "*":
            _check(node.left, text, factor_ok=factor_ok)
            _check(node.right, text, factor_ok=factor_ok)
        elif node.op == "/":
            _check(node.left, text, factor_ok=factor_ok)
            _check(node.right, text, factor_ok=False)
        else:  # power
            if _has_exp(node.left) or _has_exp(node.right):
                raise ExpressionError(
                    "exp(...) cannot be raised to a power or be a power", text, node.pos
                )
            if _has_s(node.right):
                raise ExpressionError("exponent depends on s", text, node.pos)
            if _has_s(node.left):
                e = _const_value(node.right)
                if e is None:
                    raise ExpressionError(
                        "a power of an s-dependent base needs a constant integer exponent",
                        text,
                        node.pos,
                    )
                if e != round(e) or abs(e) > MAX_EXPONENT:
                    raise ExpressionError(
                        f"exponent {e:g} of an s-dependent base must be an integer with "
                        f"|n| <= {MAX_EXPONENT}",
                        text,
                        node.pos,
                    )
            _check(node.left, text, factor_ok=False)
            _check(node.right, text, factor_ok=False)


# --------------------------------------------------------------------------------------------
# numeric evaluation


def _eval(node: _Node, s, env: Mapping[str, object]):
    if isinstance(node, _Num):
        # numpy scalars: 0/0 and overflow give nan/inf under errstate instead of raising
        return np.float64(node.value)
    if isinstance(node, _Name):
        if node.name == "s":
            return s
        return env[node.name]
    if isinstance(node, _Unary):
        v = _eval(node.arg, s, env)
        return -v if node.op == "-" else v
    if isinstance(node, _Exp):
        return np.exp(_eval(node.arg, s, env))
    a = _eval(node.left, s, env)
    if node.op == "^":
        e = _const_value(node.right)
        if e is not None and e == round(e):
            return _int_power(a, int(e))
        return a ** _eval(node.right, s, env)
    b = _eval(node.right, s, env)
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


def _trim(p: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    if p.size and p[0] != 0.0:
        # the common case, and the hot path of building thousands of member models
        return p
    nz = np.flatnonzero(p != 0.0)
    return p[nz[0] :] if nz.size else np.zeros(1)


def polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.polymul`` of two coefficient arrays (leading zeros dropped, then convolved)
    without its ``poly1d`` round trip, which dominates building thousands of member models."""
    return np.convolve(_trim(a), _trim(b))


def _rat(node: _Node, env: Mapping[str, float], text: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(num, den, delay) of a subtree, with delay the total T of exp(-T*s) factors."""
    if isinstance(node, _Num):
        return np.array([node.value]), np.array([1.0]), 0.0
    if isinstance(node, _Name):
        if node.name == "s":
            return np.array([1.0, 0.0]), np.array([1.0]), 0.0
        return np.array([float(env[node.name])]), np.array([1.0]), 0.0
    if isinstance(node, _Unary):
        n, d, t = _rat(node.arg, env, text)
        return (-n if node.op == "-" else n), d, t
    if isinstance(node, _Exp):
        n, d, _ = _rat(node.arg, env, text)
        n, d = _trim(n), _trim(d)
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
        e = _const_value(node.right)
        n, d, t = _rat(node.left, env, text)
        if e is None or e != round(e):
            if not _has_s(node.left):
                v = float(n[-1] / d[-1]) ** float(_eval(node.right, None, env))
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


def _collect_factors(
    node: _Node, env: Mapping[str, float], text: str, sign: int, out: list
) -> None:
    """Flatten a product/quotient tree into (num, den) factors (``sign`` -1 inverts)."""
    if isinstance(node, _Bin) and node.op in ("*", "/"):
        _collect_factors(node.left, env, text, sign, out)
        _collect_factors(node.right, env, text, sign if node.op == "*" else -sign, out)
        return
    if isinstance(node, _Bin) and node.op == "^" and _has_s(node.left):
        e = _const_value(node.right)
        if e is not None and e == round(e) and abs(e) <= MAX_EXPONENT:
            for _ in range(abs(int(e))):
                _collect_factors(node.left, env, text, sign if e > 0 else -sign, out)
            return
    if isinstance(node, _Unary):
        _collect_factors(node.arg, env, text, sign, out)
        if node.op == "-":
            out.append((np.array([-1.0]), np.array([1.0])))
        return
    if isinstance(node, _Exp):
        return
    n, d, _ = _rat(node, env, text)
    out.append((n, d) if sign > 0 else (d, n))


def _proper_sections(factors: list) -> list | None:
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
    node: _Node, env: Mapping[str, np.ndarray], m: int, text: str, bad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_rat` for ``m`` members: (num, den) of shape (m, k) and the delays, shape (m,)."""
    one, nodelay = np.ones((m, 1)), np.zeros(m)
    if isinstance(node, _Num):
        return np.full((m, 1), node.value), one, nodelay
    if isinstance(node, _Name):
        if node.name == "s":
            return np.tile([1.0, 0.0], (m, 1)), one, nodelay
        return env[node.name].reshape(m, 1), one, nodelay
    if isinstance(node, _Unary):
        n, d, t = _rat_rows(node.arg, env, m, text, bad)
        return (-n if node.op == "-" else n), d, t
    if isinstance(node, _Exp):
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
        e = _const_value(node.right)
        n, d, _ = _rat_rows(node.left, env, m, text, bad)
        if e is None or e != round(e):
            if _has_s(node.left):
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
    node: _Bin, n: np.ndarray, d: np.ndarray, env: Mapping[str, np.ndarray], m: int, bad: np.ndarray
) -> np.ndarray:
    """A non-integer power of an s-free base, member by member with Python floats as in
    :func:`_rat` (rare: a parameter under a root)."""
    out = np.zeros((m, 1))
    for r in range(m):
        row_env = {k: float(v[r]) for k, v in env.items()}
        try:
            v = float(n[r, -1] / d[r, -1]) ** float(_eval(node.right, None, row_env))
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


# --------------------------------------------------------------------------------------------
# public object


@dataclass(frozen=True)
class Expression:
    """A parsed rational function of ``s`` with named parameters and an optional delay.

    Create with :func:`parse_expression`.  Instances are immutable and hashable by text.

    Attributes
    ----------
    text : str
        The source text.
    parameters : tuple of str
        Names other than ``s``, sorted.
    has_delay : bool
        Whether an ``exp(-T*s)`` factor appears.
    """

    text: str
    parameters: tuple[str, ...]
    has_delay: bool
    _tree: _Node = field(repr=False, compare=False)
    variable: str = "s"
    """``"s"`` (Laplace) or ``"z"`` (a discrete-time expression: :meth:`rational` gives powers
    of z, and :meth:`evaluate` takes points of the z-plane)."""

    @property
    def depends_on_s(self) -> bool:
        """Whether the expression is a function of ``s`` (not just a constant)."""
        return _has_s(self._tree)

    def _env(self, params: Mapping[str, object] | None) -> Mapping[str, object]:
        params = params or {}
        missing = [p for p in self.parameters if p not in params]
        if missing:
            raise ExpressionError(f"no value for parameter(s) {', '.join(missing)}", self.text)
        return params

    def evaluate(self, s, params: Mapping[str, object] | None = None) -> np.ndarray:
        """Evaluate at complex frequencies ``s`` with parameter values that broadcast.

        Parameters
        ----------
        s : array_like of complex
            Points of the complex plane, typically ``1j*omega``.
        params : mapping of str to float or ndarray
            Values for every parameter; arrays broadcast against ``s`` (e.g. shape
            ``(n_plants, 1)`` against ``s`` of shape ``(n_freq,)``).

        Returns
        -------
        ndarray of complex
            The broadcast result.  Evaluation follows the written (often factored) form, which
            keeps precision that expanded polynomial coefficients would lose.
        """
        env = self._env(params)
        s = np.asarray(s, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            out = _eval(self._tree, s, env)
        return np.broadcast_to(
            np.asarray(out, dtype=complex), np.broadcast_shapes(np.shape(out), s.shape)
        ).copy()

    def evaluate_generic(self, s, params: Mapping[str, object]):
        """Evaluate the written form with any number type for ``s`` and the parameters.

        Only ``+ − × ÷``, negation, integer powers (by multiplication) and ``exp`` of the
        operands are used, in the order the expression is written, so a type that encloses
        sets of values (the interval enclosures of :mod:`qftsynth.synth.lowerbound`) gives an
        enclosure of the expression.  No conversion is applied to the operands or the result.
        """
        return _eval(self._tree, s, self._env(params))

    def frequency_response(self, omega, params: Mapping[str, object] | None = None) -> np.ndarray:
        """Evaluate on the imaginary axis, ``s = j*omega`` (rad/s).  An expression in z has no
        response without its sample time: evaluate it at ``z = exp(j*omega*Ts)``."""
        if self.variable != "s":
            raise ExpressionError(
                "an expression in z is evaluated at z = exp(j*omega*Ts), not at s = j*omega",
                self.text,
            )
        return self.evaluate(1j * np.asarray(omega, dtype=float), params)

    def rational(
        self, params: Mapping[str, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Coefficients of the rational part and the delay.

        Returns
        -------
        num, den : ndarray
            Descending powers of ``s``; ``den`` is scaled monic.
        delay : float
            Total delay ``T`` of the ``exp(-T*s)`` factors (0 if none).

        Raises
        ------
        ExpressionError
            If the denominator is identically zero or degrees grow beyond ``MAX_DEGREE``.
        """
        env = self._env(params)
        try:
            with np.errstate(all="ignore"):
                num, den, delay = _rat(
                    self._tree,
                    {
                        k: float(np.asarray(v).item())
                        for k, v in env.items()
                        if k in self.parameters
                    },
                    self.text,
                )
        except OverflowError:
            raise ExpressionError(f"polynomial degree above {MAX_DEGREE}", self.text) from None
        num, den = _trim(num), _trim(den)
        if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise ExpressionError(
                "coefficients are not finite for these parameter values", self.text
            )
        if den.size == 1 and den[0] == 0.0:
            raise ExpressionError("denominator is identically zero", self.text)
        scale = den[0]
        return num / scale, den / scale, float(delay)

    def rational_many(
        self, params: Mapping[str, object], count: int
    ) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """:meth:`rational` of ``count`` members at once (a sampled parameter box).

        Parameters
        ----------
        params : mapping of str to float or ndarray
            Values for every parameter: arrays of shape ``(count,)``, or scalars shared by all.
        count : int
            Number of members.

        Returns
        -------
        list of (num, den, delay)
            Per member, exactly what :meth:`rational` returns for its values: the members are
            computed together, row by row, and a member the common computation cannot follow
            (a coefficient that vanishes for its values only, a value that fails a check) is
            computed alone, so it is trimmed or raises as it would there.

        Raises
        ------
        ExpressionError
            As :meth:`rational`, for the first member that fails.
        """
        env = self._env(params)
        m = int(count)
        values = {
            k: np.broadcast_to(np.asarray(v, dtype=float), (m,)).copy()
            for k, v in env.items()
            if k in self.parameters
        }
        bad = np.zeros(m, dtype=bool)
        try:
            with np.errstate(all="ignore"):
                num, den, delay = _rat_rows(self._tree, values, m, self.text, bad)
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
                out.append(self.rational({k: v[r] for k, v in values.items()}))
            else:
                out.append((num[r].copy(), den[r].copy(), float(delay[r])))
        return out

    def factors(
        self, params: Mapping[str, float] | None = None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The rational part as a product of the factors written in the text.

        Returns
        -------
        list of (num, den)
            Low-degree factors whose product is the rational part (delay excluded); their roots
            are far better conditioned than those of the expanded polynomials of a high-order,
            lightly damped model.
        """
        env = self._env(params)
        values = {k: float(np.asarray(v).item()) for k, v in env.items() if k in self.parameters}
        out: list[tuple[np.ndarray, np.ndarray]] = []
        try:
            with np.errstate(all="ignore"):
                _collect_factors(self._tree, values, self.text, 1, out)
        except OverflowError:
            raise ExpressionError(f"polynomial degree above {MAX_DEGREE}", self.text) from None
        return [(_trim(n), _trim(d)) for n, d in out]

    def state_space(self, params: Mapping[str, float] | None = None):
        """A state-space realisation built factor by factor (series of low-order sections).

        Improper factors (bare zeros) are merged into factors with spare relative degree, so
        every section is proper.  Raises if the whole expression is improper.
        """
        import control

        sections = _proper_sections(self.factors(params))
        if sections is None:
            raise ExpressionError("improper: no proper state-space realisation", self.text)
        sys = None
        for n, d in sections:
            blk = control.ss(control.tf(n, d))
            sys = blk if sys is None else control.series(sys, blk)
        return sys

    def degrees(self, params: Mapping[str, float] | None = None) -> tuple[int, int]:
        """(numerator degree, denominator degree) of the rational part."""
        num, den, _ = self.rational(params)
        return (0 if np.all(num == 0) else num.size - 1), den.size - 1

    def is_proper(self, params: Mapping[str, float] | None = None) -> bool:
        """Whether the numerator degree does not exceed the denominator degree."""
        nd, dd = self.degrees(params)
        return nd <= dd

    def transfer_function(self, params: Mapping[str, float] | None = None):
        """The rational part as a :class:`control.TransferFunction` (the delay is dropped).

        Raises
        ------
        ExpressionError
            If the expression has a delay factor; use :meth:`rational` to get it separately.
        """
        import control

        num, den, delay = self.rational(params)
        if delay:
            raise ExpressionError(
                "a delay has no rational transfer function; use rational()", self.text
            )
        return control.tf(num, den)

    def __str__(self) -> str:
        return self.text


def _renamed(node: _Node, old: str, new: str) -> _Node:
    """The tree with every name ``old`` replaced by ``new``."""
    if isinstance(node, _Name):
        return _Name(new, node.pos) if node.name == old else node
    if isinstance(node, _Unary):
        return _Unary(node.op, _renamed(node.arg, old, new), node.pos)
    if isinstance(node, _Exp):
        return _Exp(_renamed(node.arg, old, new), node.pos)
    if isinstance(node, _Bin):
        return _Bin(
            node.op, _renamed(node.left, old, new), _renamed(node.right, old, new), node.pos
        )
    return node


def parse_expression(
    text: str, *, allowed: set[str] | frozenset[str] | None = None, variable: str = "s"
) -> Expression:
    """Parse ``text`` into an :class:`Expression` without ever calling ``eval``.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"k*a/(s*(s+a))"`` or ``"exp(-0.1*s)*10/(s+1)"``.
    allowed : set of str, optional
        Parameter names that may appear (besides the variable); others raise.
    variable : {"s", "z"}
        ``"z"``: a discrete-time transfer function in z (``"0.5*(z + 0.9)/(z - 1)^2"``);
        ``s`` and ``exp(...)`` are refused, the named blocks (s-domain shapes) too.

    Raises
    ------
    ExpressionError
        With the reason and the 0-based position of the offending token.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters ({len(text)})")
    if not text.strip():
        raise ExpressionError("empty expression", text)
    if not text.isascii():
        pos = next(i for i, ch in enumerate(text) if not ch.isascii())
        raise ExpressionError(f"non-ASCII character {text[pos]!r}", text, pos)
    if variable not in ("s", "z"):
        raise ExpressionError(f"unknown variable {variable!r} (s or z)", text)
    tree = _Parser(text).parse()
    if variable == "z":
        if "s" in _names(tree, set()):
            at = [m.start() for m in re.finditer(r"\bs\b", text)]
            raise ExpressionError(
                "'s' in a discrete-time expression in z (a plant given in z "
                "uses the variable z only; the named blocks are s-domain "
                "shapes)",
                text,
                at[0] if at else None,
            )
        if _has_exp(tree):
            raise ExpressionError(
                "exp(...) is not allowed in an expression in z: a delay of k "
                "samples is the factor z^-k",
                text,
                text.find("exp"),
            )
        tree = _renamed(tree, "z", "s")
    _check(tree, text, factor_ok=True)
    names = _names(tree, set())
    params = tuple(sorted(names - {"s"}))
    if "exp" in params:
        raise ExpressionError("'exp' is a function, not a parameter", text)
    if allowed is not None:
        unknown = [p for p in params if p not in allowed]
        if unknown:
            pos = text.find(unknown[0])
            raise ExpressionError(
                f"unknown parameter {unknown[0]!r}", text, pos if pos >= 0 else None
            )
    return Expression(
        text=text, parameters=params, has_delay=_has_exp(tree), _tree=tree, variable=variable
    )
