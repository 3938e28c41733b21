"""Controller and prefilter structures: rational functions of ``s`` with free parameters.

A :class:`Structure` is an expression (which may use the named blocks of
:data:`qftsynth.expr.BLOCKS`: ``lead``, ``notch``, ``pid``, ...) whose parameters carry ranges.
Parameters whose range is positive are searched on a log scale (gains, pole/zero frequencies);
others linearly.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .expr import Expression, parse_expression

__all__ = ["Structure"]


@dataclass(frozen=True)
class Structure:
    """A structure with named free parameters and their ranges.

    Attributes
    ----------
    expression : Expression
        The rational function of ``s``.
    ranges : dict of str to (float, float)
        Range of every parameter; ``lo == hi`` marks a fixed parameter.
    initial : dict of str to float
        Optional starting values.
    """

    expression: Expression
    ranges: dict[str, tuple[float, float]]
    initial: dict[str, float] = field(default_factory=dict)

    @classmethod
    def parse(cls, structure: str, params: Mapping[str, object],
              initial: Mapping[str, float] | None = None) -> "Structure":
        """Build and validate from the ``structure``/``params``/``initial`` keys of a table."""
        if not isinstance(structure, str):
            raise InputError("must be an expression string", key="structure")
        try:
            e = parse_expression(structure)
        except InputError as err:
            raise err.located(key_prefix="structure") from None
        if e.has_delay:
            raise InputError("a controller structure cannot contain a delay", key="structure")
        ranges: dict[str, tuple[float, float]] = {}
        for name, v in params.items():
            key = f"params.{name}"
            if name not in e.parameters:
                raise InputError(f"{name!r} does not appear in the structure", key=key)
            ranges[name] = _range(v, key)
        for name in e.parameters:
            if name not in ranges:
                raise InputError(f"parameter {name!r} of the structure has no range",
                                 key=f"params.{name}")
        init: dict[str, float] = {}
        for name, v in (initial or {}).items():
            key = f"initial.{name}"
            if name not in ranges:
                raise InputError(f"{name!r} is not a parameter of the structure", key=key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise InputError("must be a finite number", key=key)
            lo, hi = ranges[name]
            if not lo <= v <= hi:
                raise InputError(f"{v:g} outside the range [{lo:g}, {hi:g}]", key=key)
            init[name] = float(v)
        st = cls(e, ranges, init)
        try:
            proper = st.expression.is_proper(st.representative())
        except InputError as err:
            raise err.located(key_prefix="structure") from None
        if not proper:
            nd, dd = st.expression.degrees(st.representative())
            raise InputError(f"improper structure (numerator degree {nd} > denominator degree "
                             f"{dd}); add poles", key="structure")
        return st

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.expression.parameters

    @property
    def free_parameters(self) -> tuple[str, ...]:
        """Parameters whose range is not a single value."""
        return tuple(n for n in self.parameter_names if self.ranges[n][0] < self.ranges[n][1])

    def is_log_scaled(self, name: str) -> bool:
        """Whether the parameter is searched on a log scale (its range is positive)."""
        return self.ranges[name][0] > 0

    def representative(self) -> dict[str, float]:
        """A point inside the ranges: ``initial`` if given, else geometric/arithmetic middle."""
        out = {}
        for n, (lo, hi) in self.ranges.items():
            if n in self.initial:
                out[n] = self.initial[n]
            elif lo > 0:
                out[n] = float(np.sqrt(lo * hi))
            else:
                out[n] = 0.5 * (lo + hi)
        return out

    def frequency_response(self, omega, values: Mapping[str, float]) -> np.ndarray:
        """Response at ``s = j*omega`` for the given parameter values."""
        return self.expression.frequency_response(omega, values)

    def rational(self, values: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) coefficients, descending powers, for the given parameter values."""
        num, den, _ = self.expression.rational(values)
        return num, den

    def hf_gain(self, values: Mapping[str, float]) -> float:
        """High-frequency gain: ``lim |C(jω)|·ω^(deg den − deg num)`` as ω → ∞.

        The ratio of leading coefficients — the classic QFT cost (sensor-noise amplification).
        """
        num, den = self.rational(values)
        return float(abs(num[0] / den[0]))

    def describe(self) -> str:
        parts = [f"{n} ∈ [{lo:g}, {hi:g}]" if lo < hi else f"{n} = {lo:g}"
                 for n, (lo, hi) in self.ranges.items()]
        return f"{self.expression.text}  ({'; '.join(parts)})"


def _range(v: object, key: str) -> tuple[float, float]:
    if isinstance(v, bool):
        raise InputError("must be a number or a range [lo, hi]", key=key)
    if isinstance(v, (int, float)):
        if not np.isfinite(v):
            raise InputError(f"value {v} is not finite", key=key)
        return float(v), float(v)
    if (isinstance(v, (list, tuple)) and len(v) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        lo, hi = float(v[0]), float(v[1])
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InputError(f"range [{lo}, {hi}] is not finite", key=key)
        if lo > hi:
            raise InputError(f"range [{lo:g}, {hi:g}] has lo > hi", key=key)
        return lo, hi
    raise InputError("must be a number or a range [lo, hi] of two numbers", key=key)
