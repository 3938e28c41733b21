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

The package is one public namespace over private modules: ``_parse`` (tokeniser, the syntax
tree's node types, the recursive-descent parser, the named blocks, static checks),
``_rational`` (evaluation of the tree and the coefficient algebra: one member, many members at
once, factors) and ``_expression`` (:class:`Expression`, :func:`parse_expression`).
"""

from __future__ import annotations

from ._expression import Expression, parse_expression
from ._parse import BLOCKS, MAX_DEPTH, MAX_EXPONENT, MAX_LENGTH

# re-exported, not in __all__ (as before the split): the degree limit, and the polynomial
# arithmetic that the checker's closed-loop poles share (qftsynth.check._poles)
from ._rational import MAX_DEGREE as MAX_DEGREE
from ._rational import polyadd_rows as polyadd_rows
from ._rational import polymul as polymul
from ._rational import polymul_rows as polymul_rows

__all__ = ["Expression", "parse_expression", "BLOCKS", "MAX_LENGTH", "MAX_DEPTH", "MAX_EXPONENT"]
