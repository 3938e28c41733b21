"""Safe parsing of expression text into a syntax tree, and the tree's static checks.

The text is tokenised and read by a recursive-descent parser (the grammar is in
:mod:`qftsynth.expr`) with limits on length, nesting depth and exponents; nothing is ever passed
to :func:`eval`.  The tree has five node types only (:class:`Num`, :class:`Name`, :class:`Unary`,
:class:`Bin`, :class:`Exp`), the whitelist of what an expression may contain; the named blocks
of :data:`BLOCKS` are expanded into such nodes while parsing.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import ExpressionError

__all__ = [
    "MAX_LENGTH",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "BLOCKS",
    "Num",
    "Name",
    "Unary",
    "Bin",
    "Exp",
    "Node",
    "parse_tree",
    "tree_names",
    "has_s",
    "has_exp",
    "const_value",
    "check_tree",
    "renamed",
]

MAX_LENGTH = 20_000
"""Longest expression text accepted (characters)."""

MAX_DEPTH = 200
"""Deepest nesting of parentheses/operators accepted."""

MAX_EXPONENT = 64
"""Largest integer power of an ``s``-dependent base (keeps polynomial degrees sane)."""

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/^(),]))"
)


# --------------------------------------------------------------------------------------------
# syntax tree


@dataclass(frozen=True)
class Num:
    """A number literal (finite)."""

    value: float
    pos: int


@dataclass(frozen=True)
class Name:
    """A name: the variable ``s`` or a parameter."""

    name: str
    pos: int


@dataclass(frozen=True)
class Unary:
    """``+arg`` or ``-arg``."""

    op: str
    arg: Node
    pos: int


@dataclass(frozen=True)
class Bin:
    """A binary operation: ``op`` is one of ``+ - * / ^``."""

    op: str
    left: Node
    right: Node
    pos: int


@dataclass(frozen=True)
class Exp:
    """``exp(arg)``: a delay factor ``exp(-T*s)`` once checked."""

    arg: Node
    pos: int


Node = Num | Name | Unary | Bin | Exp
"""A node of the syntax tree."""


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

    def parse(self) -> Node:
        node = self.expr()
        kind, val, pos = self.peek()
        if kind != "end":
            raise self.error(f"unexpected {val!r}", pos)
        return node

    def expr(self) -> Node:
        self.enter(self.peek()[2])
        node = self.term()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            _, op, pos = self.take()
            node = Bin(op, node, self.term(), pos)
        self.depth -= 1
        return node

    def term(self) -> Node:
        node = self.unary()
        while self.peek()[0] == "op" and self.peek()[1] in ("*", "/"):
            _, op, pos = self.take()
            node = Bin(op, node, self.unary(), pos)
        return node

    def unary(self) -> Node:
        kind, val, pos = self.peek()
        if kind == "op" and val in ("+", "-"):
            self.take()
            self.enter(pos)
            arg = self.unary()
            self.depth -= 1
            return Unary(val, arg, pos)
        return self.power()

    def power(self) -> Node:
        base = self.atom()
        kind, val, pos = self.peek()
        if kind == "op" and val in ("^", "**"):
            self.take()
            self.enter(pos)
            exponent = self.unary()
            self.depth -= 1
            return Bin("^", base, exponent, pos)
        return base

    def atom(self) -> Node:
        kind, val, pos = self.take()
        if kind == "num":
            value = float(val)
            if not math.isfinite(value):
                raise self.error(f"number {val!r} is not finite", pos)
            return Num(value, pos)
        if kind == "name":
            if val == "exp":
                k2, v2, p2 = self.take()
                if v2 != "(":
                    raise self.error("'exp' must be followed by '('", p2)
                self.enter(p2)
                arg = self.expr()
                self.depth -= 1
                self.expect_close(p2)
                return Exp(arg, pos)
            if self.peek()[1] == "(" and self.peek()[0] == "op":
                if val in BLOCKS:
                    return self.block(val, pos)
                raise self.error(
                    f"unknown function {val!r} (known: exp, {', '.join(sorted(BLOCKS))})", pos
                )
            return Name(val, pos)
        if kind == "op" and val == "(":
            self.enter(pos)
            node = self.expr()
            self.depth -= 1
            self.expect_close(pos)
            return node
        if kind == "end":
            raise self.error("unexpected end of expression", pos)
        raise self.error(f"unexpected {val!r}", pos)

    def block(self, name: str, pos: int) -> Node:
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

_TEMPLATES: dict[str, Node] = {}


def _template(name: str) -> Node:
    if name not in _TEMPLATES:
        _TEMPLATES[name] = _Parser(BLOCKS[name][1]).parse()
    return _TEMPLATES[name]


def _substitute(node: Node, args: dict[str, Node], pos: int) -> Node:
    if isinstance(node, Num):
        return Num(node.value, pos)
    if isinstance(node, Name):
        return args.get(node.name, Name(node.name, pos))
    if isinstance(node, Unary):
        return Unary(node.op, _substitute(node.arg, args, pos), pos)
    if isinstance(node, Exp):
        return Exp(_substitute(node.arg, args, pos), pos)
    return Bin(node.op, _substitute(node.left, args, pos), _substitute(node.right, args, pos), pos)


# --------------------------------------------------------------------------------------------
# static analysis


def tree_names(node: Node, out: set[str]) -> set[str]:
    """``out`` with every name of the tree added (the variable included)."""
    if isinstance(node, Name):
        out.add(node.name)
    elif isinstance(node, Unary):
        tree_names(node.arg, out)
    elif isinstance(node, Bin):
        tree_names(node.left, out)
        tree_names(node.right, out)
    elif isinstance(node, Exp):
        tree_names(node.arg, out)
    return out


def has_s(node: Node) -> bool:
    """Whether the tree depends on ``s``."""
    return "s" in tree_names(node, set())


def has_exp(node: Node) -> bool:
    """Whether the tree contains an ``exp(...)``."""
    if isinstance(node, Exp):
        return True
    if isinstance(node, Unary):
        return has_exp(node.arg)
    if isinstance(node, Bin):
        return has_exp(node.left) or has_exp(node.right)
    return False


def const_value(node: Node) -> float | None:
    """Value of a parameter-free, s-free subtree, or None."""
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Name):
        return None
    if isinstance(node, Unary):
        v = const_value(node.arg)
        return None if v is None else (-v if node.op == "-" else v)
    if isinstance(node, Bin):
        a, b = const_value(node.left), const_value(node.right)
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


def check_tree(node: Node, text: str, *, factor_ok: bool) -> None:
    """Check placement of exp() (only as a multiplicative factor) and exponents."""
    if isinstance(node, Exp):
        if not factor_ok:
            raise ExpressionError(
                "exp(...) is allowed only as a delay factor multiplying the rest of the expression",
                text,
                node.pos,
            )
        if has_exp(node.arg):
            raise ExpressionError("nested exp(...)", text, node.pos)
        return
    if isinstance(node, Unary):
        check_tree(node.arg, text, factor_ok=factor_ok)
        return
    if isinstance(node, Bin):
        if node.op in ("+", "-"):
            check_tree(node.left, text, factor_ok=False)
            check_tree(node.right, text, factor_ok=False)
        elif node.op == "*":
            check_tree(node.left, text, factor_ok=factor_ok)
            check_tree(node.right, text, factor_ok=factor_ok)
        elif node.op == "/":
            check_tree(node.left, text, factor_ok=factor_ok)
            check_tree(node.right, text, factor_ok=False)
        else:  # power
            if has_exp(node.left) or has_exp(node.right):
                raise ExpressionError(
                    "exp(...) cannot be raised to a power or be a power", text, node.pos
                )
            if has_s(node.right):
                raise ExpressionError("exponent depends on s", text, node.pos)
            if has_s(node.left):
                e = const_value(node.right)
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
            check_tree(node.left, text, factor_ok=False)
            check_tree(node.right, text, factor_ok=False)


def renamed(node: Node, old: str, new: str) -> Node:
    """The tree with every name ``old`` replaced by ``new``."""
    if isinstance(node, Name):
        return Name(new, node.pos) if node.name == old else node
    if isinstance(node, Unary):
        return Unary(node.op, renamed(node.arg, old, new), node.pos)
    if isinstance(node, Exp):
        return Exp(renamed(node.arg, old, new), node.pos)
    if isinstance(node, Bin):
        return Bin(node.op, renamed(node.left, old, new), renamed(node.right, old, new), node.pos)
    return node


# --------------------------------------------------------------------------------------------
# the whole parse


def parse_tree(
    text: str, *, allowed: set[str] | frozenset[str] | None = None, variable: str = "s"
) -> tuple[Node, tuple[str, ...]]:
    """The checked syntax tree of ``text`` and its parameters (see
    :func:`qftsynth.expr.parse_expression`, which wraps it).

    Parameters
    ----------
    text : str
    allowed : set of str, optional
        Parameter names that may appear (besides the variable); others raise.
    variable : {"s", "z"}
        ``"z"``: the tree's ``z`` is renamed ``s``, so that the algebra is the same.

    Returns
    -------
    tree : Node
    parameters : tuple of str
        The names other than the variable, sorted.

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
        if "s" in tree_names(tree, set()):
            at = [m.start() for m in re.finditer(r"\bs\b", text)]
            raise ExpressionError(
                "'s' in a discrete-time expression in z (a plant given in z "
                "uses the variable z only; the named blocks are s-domain "
                "shapes)",
                text,
                at[0] if at else None,
            )
        if has_exp(tree):
            raise ExpressionError(
                "exp(...) is not allowed in an expression in z: a delay of k "
                "samples is the factor z^-k",
                text,
                text.find("exp"),
            )
        tree = renamed(tree, "z", "s")
    check_tree(tree, text, factor_ok=True)
    names = tree_names(tree, set())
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
    return tree, params
