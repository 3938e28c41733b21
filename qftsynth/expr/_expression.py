"""The :class:`Expression` object and :func:`parse_expression`, which builds it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import ExpressionError
from ._parse import Node, has_exp, has_s, parse_tree
from ._rational import (
    evaluate_tree,
    factors,
    proper_sections,
    rational,
    rational_many,
    symbolic_rational,
)

__all__ = ["Expression", "parse_expression"]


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
    _tree: Node = field(repr=False, compare=False)
    variable: str = "s"
    """``"s"`` (Laplace) or ``"z"`` (a discrete-time expression: :meth:`rational` gives powers
    of z, and :meth:`evaluate` takes points of the z-plane)."""

    @property
    def depends_on_s(self) -> bool:
        """Whether the expression is a function of ``s`` (not just a constant)."""
        return has_s(self._tree)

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
            out = evaluate_tree(self._tree, s, env)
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
        return evaluate_tree(self._tree, s, self._env(params))

    def rational_generic(self, params: Mapping[str, object]) -> tuple[list, list]:
        """``(num, den)`` of the rational part as lists (descending powers), formed with
        ``+ - *`` of the parameter values only, so that symbolic values (casadi ``SX``/``MX``)
        give symbolic coefficients.  Nothing is trimmed or normalised.

        Raises
        ------
        InputError
            If the expression has a delay or a non-integer power.
        """
        return symbolic_rational(self._tree, self._env(params))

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
        values = {k: float(np.asarray(v).item()) for k, v in env.items() if k in self.parameters}
        return rational(self._tree, values, self.text)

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
        return rational_many(self._tree, values, m, self.text)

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
        return factors(self._tree, values, self.text)

    def state_space(self, params: Mapping[str, float] | None = None):
        """A state-space realisation built factor by factor (series of low-order sections).

        Improper factors (bare zeros) are merged into factors with spare relative degree, so
        every section is proper.  Raises if the whole expression is improper.
        """
        import control

        sections = proper_sections(self.factors(params))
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

    Returns
    -------
    Expression
        The checked syntax tree, with its parameter names and delay terms.

    Raises
    ------
    ExpressionError
        With the reason and the 0-based position of the offending token.
    """
    tree, params = parse_tree(text, allowed=allowed, variable=variable)
    return Expression(
        text=text, parameters=params, has_delay=has_exp(tree), _tree=tree, variable=variable
    )
