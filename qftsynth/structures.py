"""Controller and prefilter structures: rational functions of ``s`` with free parameters.

A :class:`Structure` is an expression (which may use the named blocks of
:data:`qftsynth.expr.BLOCKS`: ``lead``, ``notch``, ``pid``, ...) whose parameters carry ranges.
Parameters whose range is positive are searched on a log scale (gains, pole/zero frequencies);
others linearly.

Synthesis (``qftsynth.synth``) sees a structure through three views, all provided here:

* **scaled coordinates** ``z`` (``log θ`` for positive ranges, ``θ`` otherwise), in which both
  backends take their steps and the box bounds are simple;
* the **monic coefficient map** ``z -> (num, den)`` and its Jacobian: with the denominator scaled
  monic, ``C = X/Y`` with ``X = num(jω)``, ``Y = den(jω)``.  When the image of the map over a set
  of *inner* parameters is an affine subspace of coefficient space (gain, real zeros/poles, complex
  pairs, PID gains, the notch depths ``a, b``), ``X`` and ``Y`` are exactly affine in a step along
  the Jacobian — the property the convex backend needs (docs/synthesis.md, eq. (S3));
  :meth:`Structure.affine_split` finds the smallest set of *outer* parameters (searched on a grid)
  that makes the rest affine;
* a **symbolic** coefficient map (generic polynomial arithmetic, used with casadi by the NLP
  backend for exact derivatives).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ._validate import did_you_mean, finite_number, unused_name_hint
from .errors import InputError

# the private node classes too: simplification walks the expression tree
from .expr import BLOCKS, Expression, parse_expression

__all__ = ["Structure", "OrderSearch", "gain_parameter", "gain_group"]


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
    def parse(
        cls,
        structure: str,
        params: Mapping[str, object],
        initial: Mapping[str, float] | None = None,
    ) -> Structure:
        """Build and validate from the ``structure``/``params``/``initial`` keys of a table.

        Parameters
        ----------
        structure : str
            The transfer function in ``s`` of the named parameters (no delay).
        params : mapping
            Each parameter's range ``[lo, hi]``, or a number to fix it.
        initial : mapping, optional
            Starting values, inside the ranges.

        Returns
        -------
        Structure
            The validated, proper structure.

        Raises
        ------
        InputError
            Naming the key (``structure``, ``params.<name>``, ``initial.<name>``).
        """
        if not isinstance(structure, str):
            raise InputError("must be an expression string", key="structure")
        try:
            e = parse_expression(structure)
        except InputError as err:
            raise err.located(key_prefix="structure") from None
        if e.has_delay:
            raise InputError("a controller structure cannot contain a delay", key="structure")
        ranges: dict[str, tuple[float, float]] = {}
        for name in e.parameters:
            if name in BLOCKS and name not in params:
                args = ", ".join(BLOCKS[name][0])
                raise InputError(
                    f"{name} is a named block: write it as a function, "
                    f"{name}({args}), with its arguments as parameters",
                    key="structure",
                )
        for name, v in params.items():
            key = f"params.{name}"
            if name not in e.parameters:
                has = (
                    f"its parameters: {', '.join(e.parameters)}"
                    if e.parameters
                    else "it has no parameters"
                )
                raise InputError(
                    f"{name!r} does not appear in the structure ({has})"
                    f"{unused_name_hint(name, e.parameters, params)}",
                    key=key,
                )
            ranges[name] = _range(v, key)
        for name in e.parameters:
            if name not in ranges:
                raise InputError(
                    f"parameter {name!r} of the structure has no range", key=f"params.{name}"
                )
        init: dict[str, float] = {}
        for name, v in (initial or {}).items():
            key = f"initial.{name}"
            if name not in ranges:
                raise InputError(
                    f"{name!r} is not a parameter of the structure (its "
                    f"parameters: {', '.join(ranges)}){did_you_mean(name, ranges)}",
                    key=key,
                )
            if finite_number(v) is None:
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
            raise InputError(
                f"improper structure (numerator degree {nd} > denominator degree {dd}); add poles",
                key="structure",
            )
        st._check_range_ends()
        return st

    def _check_range_ends(self) -> None:
        """Each parameter at either end of its range (others at the middle) must give finite
        coefficients: ``s/z`` with ``z = [0, 100]`` is undefined at an end of the box."""
        mid = self.representative()
        for name, (lo, hi) in self.ranges.items():
            for end in (lo, hi):
                try:
                    with np.errstate(all="ignore"):
                        num, den, _ = self.expression.rational({**mid, name: end})
                except InputError:
                    num = den = np.array([np.nan])
                if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))) or np.all(den == 0):
                    raise InputError(
                        f"the structure is undefined at {name} = {end:g} (an end "
                        "of its range); keep the range away from that value",
                        key=f"params.{name}",
                    )

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.expression.parameters

    @property
    def free_parameters(self) -> tuple[str, ...]:
        """Parameters whose range is not a single value."""
        return tuple(n for n in self.parameter_names if self.ranges[n][0] < self.ranges[n][1])

    def is_log_scaled(self, name: str) -> bool:
        """Whether the parameter is searched on a log scale (its range is positive).

        Parameters
        ----------
        name : str
            A parameter of the structure.

        Returns
        -------
        bool
            True for a positive range (scaled coordinate ``log θ``), False otherwise (``θ``).
        """
        return self.ranges[name][0] > 0

    def representative(self) -> dict[str, float]:
        """A point inside the ranges: ``initial`` if given, else geometric/arithmetic middle.

        Returns
        -------
        dict of str to float
            A value for every parameter.
        """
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
        """Response at ``s = j*omega`` for the given parameter values.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.
        values : mapping
            A value for every parameter.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        return self.expression.frequency_response(omega, values)

    def rational(self, values: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) coefficients, descending powers, for the given parameter values.

        Parameters
        ----------
        values : mapping
            A value for every parameter.

        Returns
        -------
        num, den : ndarray
            Coefficients in descending powers of s (not normalised).
        """
        num, den, _ = self.expression.rational(values)
        return num, den

    def hf_gain(self, values: Mapping[str, float]) -> float:
        """High-frequency gain: ``lim |C(jω)|·ω^(deg den − deg num)`` as ω → ∞.

        The ratio of leading coefficients — the classic QFT cost (sensor-noise amplification).

        Parameters
        ----------
        values : mapping
            A value for every parameter.

        Returns
        -------
        float
            ``|b_m/a_n|`` (linear).
        """
        num, den = self.rational(values)
        return float(abs(num[0] / den[0]))

    # -- scaled coordinates ------------------------------------------------------------------

    def to_scaled(self, values: Mapping[str, float]) -> np.ndarray:
        """Scaled coordinates ``z`` of the free parameters (``log θ`` when log scaled).

        Parameters
        ----------
        values : mapping
            A value for (at least) every free parameter.

        Returns
        -------
        ndarray, shape (n_free,)
            In the order of :attr:`free_parameters`.
        """
        return np.array(
            [
                math_log(values[n]) if self.is_log_scaled(n) else float(values[n])
                for n in self.free_parameters
            ]
        )

    def from_scaled(
        self, z: Sequence[float] | np.ndarray, base: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """Parameter values from scaled coordinates (fixed parameters from their range).

        Parameters
        ----------
        z : sequence of float
            Scaled coordinates of the free parameters, in the order of :attr:`free_parameters`.
        base : mapping, optional
            Values of other parameters to keep (overridden by ``z`` for the free ones).

        Returns
        -------
        dict of str to float
            A value for every parameter.
        """
        out = {n: lo for n, (lo, hi) in self.ranges.items() if lo == hi}
        if base:
            out.update({n: float(v) for n, v in base.items() if n in self.ranges})
        for n, zi in zip(self.free_parameters, z, strict=True):
            out[n] = float(np.exp(zi)) if self.is_log_scaled(n) else float(zi)
        return out

    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box of the free parameters in scaled coordinates.

        Returns
        -------
        lo, hi : ndarray, shape (n_free,)
            The lower and upper ends.
        """
        lo = [
            np.log(self.ranges[n][0]) if self.is_log_scaled(n) else self.ranges[n][0]
            for n in self.free_parameters
        ]
        hi = [
            np.log(self.ranges[n][1]) if self.is_log_scaled(n) else self.ranges[n][1]
            for n in self.free_parameters
        ]
        return np.array(lo, dtype=float), np.array(hi, dtype=float)

    # -- monic coefficients and derivatives ---------------------------------------------------

    def degrees(self) -> tuple[int, int]:
        """(numerator, denominator) degree at the representative point (generic degrees).

        Returns
        -------
        tuple of int
            ``(deg num, deg den)``.
        """
        return self._generic_degrees

    @functools.cached_property
    def _generic_degrees(self) -> tuple[int, int]:
        num, den = self.rational(self.representative())
        return num.size - 1, den.size - 1

    def coefficients(
        self, values: Mapping[str, float], size: tuple[int, int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Monic (num, den) padded on the left to the generic degrees ``size`` (or own).

        Parameters
        ----------
        values : mapping
            A value for every parameter.
        size : tuple of int, optional
            Lengths ``(len num, len den)`` to pad to (default: their own).

        Returns
        -------
        num, den : ndarray
            Coefficients in descending powers of s, padded on the left with zeros to ``size``.
        """
        num, den = self.rational(values)
        nn, nd = size if size is not None else (num.size, den.size)
        return _pad(num, nn), _pad(den, nd)

    @functools.cached_property
    def _coefficient_function(self):
        """casadi Function ``z -> [num; den; ∂num/∂z; ∂den/∂z]`` (monic, exact derivatives)
        and the sizes of num and den."""
        import casadi as ca

        free = self.free_parameters
        z = ca.SX.sym("z", len(free))
        env: dict[str, object] = {n: lo for n, (lo, hi) in self.ranges.items() if lo == hi}
        for i, n in enumerate(free):
            env[n] = ca.exp(z[i]) if self.is_log_scaled(n) else z[i]
        num, den = self.symbolic_coefficients(env)
        lead = den[0]
        numv = ca.vertcat(*[ca.SX(x) / lead for x in num])
        denv = ca.vertcat(*[ca.SX(x) / lead for x in den])
        # one stacked output (Jacobians row-major): one numpy conversion per call, which is
        # most of the cost of the thousands of calls a stabilisation scan makes
        stacked = ca.vertcat(
            numv, denv, ca.vec(ca.jacobian(numv, z).T), ca.vec(ca.jacobian(denv, z).T)
        )
        return ca.Function("coefficients", [z], [stacked]), numv.size1(), denv.size1()

    def coefficients_scaled(
        self, z: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Monic (num, den) and their Jacobians w.r.t. all scaled coordinates ``z``.

        Returns ``num, den, Jn, Jd`` with ``Jn`` of shape (len(num), n_free).

        Parameters
        ----------
        z : sequence of float
            Scaled coordinates of the free parameters.

        Returns
        -------
        num, den : ndarray
            Monic coefficients, descending powers of s.
        Jn, Jd : ndarray
            Their Jacobians, shapes (len(num), n_free) and (len(den), n_free).
        """
        fn, n_num, n_den = self._coefficient_function
        v = fn(np.asarray(z, dtype=float)).full().ravel()
        k, m = n_num + n_den, len(z)
        return (
            v[:n_num],
            v[n_num:k],
            v[k : k + n_num * m].reshape(n_num, m),
            v[k + n_num * m :].reshape(n_den, m),
        )

    def coefficient_jacobian(
        self,
        values: Mapping[str, float],
        names: Sequence[str] | None = None,
        *,
        step: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Monic coefficients and their derivatives w.r.t. scaled coordinates.

        Exact derivatives (casadi algorithmic differentiation of the coefficient map).

        Parameters
        ----------
        values : mapping
            A value for every parameter.
        names : sequence of str, optional
            The free parameters to differentiate by (default: all).
        step : float, optional
            Unused: the derivatives are exact.

        Returns
        -------
        num, den : ndarray
            Monic coefficients at ``values`` (generic sizes).
        dnum, dden : ndarray, shape (len(names), len(num)) and (len(names), len(den))
            Derivatives in the scaled coordinate of each name (``log θ`` or ``θ``).
        """
        names = list(self.free_parameters if names is None else names)
        idx = [self.free_parameters.index(n) for n in names]
        num, den, jn, jd = self.coefficients_scaled(self.to_scaled(values))
        return num, den, jn[:, idx].T, jd[:, idx].T

    def response_jacobian(
        self, omega, values: Mapping[str, float], names: Sequence[str] | None = None
    ) -> np.ndarray:
        """``dC(jω)/dz`` for each scaled coordinate, shape (len(names), n_freq).

        From the monic coefficients: ``dC = (dX·Y − X·dY)/Y²`` with ``X = num(jω)``,
        ``Y = den(jω)``.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.
        values : mapping
            A value for every parameter.
        names : sequence of str, optional
            The free parameters to differentiate by (default: all).

        Returns
        -------
        ndarray, shape (len(names), n_freq)
            Complex derivatives.
        """
        s = 1j * np.asarray(omega, dtype=float)
        num, den, dnum, dden = self.coefficient_jacobian(values, names)
        X, Y = np.polyval(num, s), np.polyval(den, s)
        dX = np.array([np.polyval(r, s) for r in dnum]).reshape(len(dnum), s.size)
        dY = np.array([np.polyval(r, s) for r in dden]).reshape(len(dden), s.size)
        return (dX * Y - X * dY) / Y**2

    def is_affine(
        self,
        inner: Sequence[str],
        values: Mapping[str, float] | None = None,
        *,
        samples: int = 6,
        seed: int = 0,
        tol: float = 1e-6,
    ) -> bool:
        """Whether the monic coefficients over ``inner`` (others fixed) span an affine subspace.

        Tested by drawing points around ``values`` (scaled steps up to ±1.5) and checking that
        every coefficient difference lies in the span of the Jacobian columns, coordinate by
        coordinate relative to the coefficient's size (eq. (S3) of docs/synthesis.md).

        Parameters
        ----------
        inner : sequence of str
            The free parameters that vary.
        values : mapping, optional
            The base point (default: :meth:`representative`).
        samples : int
            Random points tested.
        seed : int
            Their seed.
        tol : float
            Relative tolerance of the least-squares residual.

        Returns
        -------
        bool
            True when every sample lies in the Jacobian's span.
        """
        inner = list(inner)
        if not inner:
            return True
        base = dict(values or self.representative())
        num, den, dnum, dden = self.coefficient_jacobian(base, inner)
        v0 = np.concatenate([num, den])
        G = np.hstack([dnum, dden]).T  # (n_coeff, n_inner)
        lo, hi = self.scaled_bounds()
        idx = [self.free_parameters.index(n) for n in inner]
        z0 = self.to_scaled(base)
        rng = np.random.default_rng(seed)
        size = (num.size, den.size)
        for _ in range(samples):
            z = z0.copy()
            z[idx] = np.clip(z0[idx] + rng.uniform(-1.5, 1.5, len(idx)), lo[idx], hi[idx])
            n1, d1 = self.coefficients(self.from_scaled(z, base), size)
            v = np.concatenate([n1, d1])
            scale = np.maximum(np.maximum(np.abs(v), np.abs(v0)), 1e-300)
            Gw, dv = G / scale[:, None], (v - v0) / scale
            coef, *_ = np.linalg.lstsq(Gw, dv, rcond=None)
            if np.max(np.abs(Gw @ coef - dv)) > tol * max(1.0, np.max(np.abs(coef))):
                return False
        return True

    def affine_split(self, max_outer: int = 2) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
        """(inner, outer): the smallest set of outer parameters leaving the rest affine.

        Returns None if no choice of at most ``max_outer`` outer parameters works (products of
        independent factors such as ``notch·lead`` are bilinear in their coefficients); the
        convex backend then takes linearised, verified steps in all parameters.

        Parameters
        ----------
        max_outer : int
            Most outer parameters tried.

        Returns
        -------
        tuple of (tuple of str, tuple of str) or None
            ``(inner, outer)``.
        """
        if max_outer == 2:
            return self._split
        return self._affine_split(max_outer)

    @functools.cached_property
    def _split(self) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
        # asked at every exchange round; the sampling test behind it is seeded, so the
        # answer is a property of the structure
        return self._affine_split(2)

    def _affine_split(self, max_outer: int) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
        free = self.free_parameters
        for k in range(0, min(max_outer, len(free)) + 1):
            for outer in itertools.combinations(free, k):
                inner = tuple(n for n in free if n not in outer)
                if self.is_affine(inner):
                    return inner, tuple(outer)
        return None

    def fit_coefficients(
        self,
        num: np.ndarray,
        den: np.ndarray,
        start: Mapping[str, float],
        names: Sequence[str] | None = None,
        *,
        max_iter: int = 30,
    ) -> tuple[dict[str, float], float]:
        """Parameter values whose monic coefficients best match ``(num, den)``.

        Projected Gauss–Newton in scaled coordinates inside the box, residuals relative to each
        coefficient's size.  Returns the values and the largest relative residual (≈ 0 when the
        target lies in the structure's image).

        Parameters
        ----------
        num, den : ndarray
            The target monic coefficients, descending powers of s.
        start : mapping
            Starting parameter values.
        names : sequence of str, optional
            The free parameters fitted (default: all).
        max_iter : int
            Gauss–Newton iterations at most.

        Returns
        -------
        values : dict of str to float
            The best parameter values met.
        residual : float
            Their largest relative coefficient residual.
        """
        names = list(self.free_parameters if names is None else names)
        idx = [self.free_parameters.index(n) for n in names]
        target = np.concatenate([num, den])
        scale = np.maximum(np.abs(target), 1e-12 * max(1.0, float(np.max(np.abs(target)))))
        lo, hi = self.scaled_bounds()
        z = np.clip(self.to_scaled(start), lo, hi)
        best = (np.inf, z.copy())
        for _ in range(max_iter):
            n1, d1, jn, jd = self.coefficients_scaled(z)
            if n1.size != num.size or d1.size != den.size:
                break
            r = (np.concatenate([n1, d1]) - target) / scale
            err = float(np.max(np.abs(r)))
            if err < best[0]:
                best = (err, z.copy())
            if err < 1e-12:
                break
            J = np.vstack([jn, jd])[:, idx] / scale[:, None]
            step, *_ = np.linalg.lstsq(J, -r, rcond=None)
            z_new = z.copy()
            z_new[idx] = np.clip(z[idx] + step, lo[idx], hi[idx])
            if np.max(np.abs(z_new - z)) < 1e-15:
                break
            z = z_new
        return self.from_scaled(best[1], start), best[0]

    # -- symbolic view (casadi) -------------------------------------------------------------

    def symbolic_coefficients(self, env: Mapping[str, object]) -> tuple[list, list]:
        """(num, den) as lists of expressions (descending powers) for symbolic ``env`` values.

        The arithmetic is generic (``+ - * /`` of the values only), so casadi ``SX``/``MX``
        symbols give exact derivatives.  Leading coefficients that vanish identically at the
        representative point are dropped.  Not normalised; ``num/den`` is the structure.

        Parameters
        ----------
        env : mapping
            A (symbolic or numeric) value for every parameter.

        Returns
        -------
        num, den : list
            Coefficient expressions, descending powers of s.
        """
        n, d = self.expression.rational_generic(env)
        rep = self.representative()
        nr, dr = self.expression.rational_generic(rep)
        return _strip_like(n, nr), _strip_like(d, dr)

    @classmethod
    def generic(
        cls,
        num_degree: int,
        den_degree: int,
        *,
        integrators: int = 0,
        coefficient_range: tuple[float, float] = (1e-8, 1e12),
    ) -> Structure:
        """The generic rational with free (positive) coefficients and a monic denominator.

        ``(b_m s^m + … + b_0) / (s^n + a_{n-1} s^{n-1} + … + a_r s^r)`` with ``r`` integrators.

        Parameters
        ----------
        num_degree, den_degree : int
            Degrees ``m <= n``.
        integrators : int
            ``r``, poles at the origin.
        coefficient_range : tuple of float
            The range of every coefficient.

        Returns
        -------
        Structure
            Parameters ``b0 … bm`` and ``a_r … a_{n-1}``.

        Raises
        ------
        InputError
            Degrees out of order.
        """
        if not 0 <= num_degree <= den_degree or not 0 <= integrators <= den_degree:
            raise InputError("need 0 <= num_degree <= den_degree and integrators <= den_degree")
        num = " + ".join([f"b{i}*s^{i}" if i else "b0" for i in range(num_degree, -1, -1)])
        den_terms = [f"s^{den_degree}"] + [
            f"a{i}*s^{i}" if i else "a0" for i in range(den_degree - 1, integrators - 1, -1)
        ]
        text = f"({num})/({' + '.join(den_terms)})"
        params = {f"b{i}": list(coefficient_range) for i in range(num_degree + 1)}
        params.update({f"a{i}": list(coefficient_range) for i in range(integrators, den_degree)})
        return cls.parse(text, params)

    def describe(self) -> str:
        """The structure in words: its expression and each parameter's range or value.

        Returns
        -------
        str
            One line.
        """
        parts = [
            f"{n} ∈ [{lo:g}, {hi:g}]" if lo < hi else f"{n} = {lo:g}"
            for n, (lo, hi) in self.ranges.items()
        ]
        return f"{self.expression.text}  ({'; '.join(parts)})"


def math_log(x: float) -> float:
    """Natural log of a positive parameter value."""
    return float(np.log(float(x)))


def _pad(p: np.ndarray, n: int) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.size >= n:
        return p[p.size - n :]
    return np.concatenate([np.zeros(n - p.size), p])


def _strip_like(sym: list, num: list) -> list:
    vals = [float(v) for v in num]
    big = max((abs(v) for v in vals), default=0.0)
    k = 0
    while k < len(vals) - 1 and abs(vals[k]) <= 1e-14 * big:
        k += 1
    return sym[k:]


def _range(v: object, key: str) -> tuple[float, float]:
    if isinstance(v, bool):
        raise InputError("must be a number or a range [lo, hi]", key=key)
    if isinstance(v, (int, float)):
        if finite_number(v) is None:
            raise InputError(f"value {v} is not a finite number", key=key)
        return float(v), float(v)
    if (
        isinstance(v, (list, tuple))
        and len(v) == 2
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    ):
        lo, hi = finite_number(v[0]), finite_number(v[1])
        if lo is None or hi is None:
            raise InputError(f"range [{lo}, {hi}] is not finite", key=key)
        if lo > hi:
            raise InputError(f"range [{lo:g}, {hi:g}] has lo > hi", key=key)
        return lo, hi
    raise InputError("must be a number or a range [lo, hi] of two numbers", key=key)


@dataclass(frozen=True)
class OrderSearch:
    """``structure = "auto"``: the ranges every candidate structure uses.

    Attributes
    ----------
    gain : (float, float)
        Range of the gain ``k``.
    frequency : (float, float)
        Range of every zero and pole frequency (rad/s).
    max_order : int
        Highest order (number of controller poles) tried.
    """

    gain: tuple[float, float]
    frequency: tuple[float, float]
    max_order: int = 3

    @classmethod
    def from_mapping(cls, raw) -> OrderSearch:
        """The order search of a ``[controller]`` table with ``structure = "auto"``.

        Parameters
        ----------
        raw : mapping
            The table: ``params.gain`` and ``params.frequency`` ranges, optional ``max_order``.

        Returns
        -------
        OrderSearch
            The validated search.

        Raises
        ------
        InputError
            Naming the key at fault.
        """
        params = dict(raw.get("params", {}))
        unknown = set(params) - {"gain", "frequency"}
        if unknown:
            first = sorted(unknown)[0]
            raise InputError(
                f'structure "auto" takes params gain and frequency, not '
                f"{', '.join(sorted(unknown))}"
                f"{did_you_mean(first, ('gain', 'frequency'))}",
                key=f"params.{first}",
            )
        out = {}
        for name in ("gain", "frequency"):
            v = params.get(name)
            if (
                not isinstance(v, list)
                or len(v) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            ):
                raise InputError("needs a range [lo, hi] of positive numbers", key=f"params.{name}")
            lo, hi = float(v[0]), float(v[1])
            if not 0 < lo < hi < float("inf"):
                raise InputError(f"needs 0 < lo < hi, got [{lo:g}, {hi:g}]", key=f"params.{name}")
            out[name] = (lo, hi)
        if raw.get("initial"):
            raise InputError('structure "auto" takes no initial values', key="initial")
        mo = raw.get("max_order", 3)
        if isinstance(mo, bool) or not isinstance(mo, int) or not 0 <= mo <= 3:
            raise InputError(f"must be an integer from 0 to 3, got {mo!r}", key="max_order")
        return cls(out["gain"], out["frequency"], int(mo))


def gain_parameter(structure: Structure, names: Sequence[str]) -> str | None:
    """A parameter that scales the numerator only (``k`` in ``k·(s/z+1)/(s/p+1)``), if any.

    Parameters
    ----------
    structure : Structure
        The controller or prefilter structure.
    names : sequence of str
        The free parameters considered.

    Returns
    -------
    str or None
        The gain parameter's name.
    """
    base = structure.representative()
    n0, d0 = structure.coefficients(base)
    for n in names:
        if not structure.is_log_scaled(n):
            continue
        v = dict(base)
        v[n] = base[n] * 2.0
        n1, d1 = structure.coefficients(v, (n0.size, d0.size))
        if np.allclose(d1, d0, rtol=1e-12, atol=0) and np.allclose(n1, 2 * n0, rtol=1e-9, atol=0):
            return n
    return None


def gain_group(structure: Structure, names: Sequence[str]) -> tuple[str, ...]:
    """Parameters among ``names`` that scale the numerator *together*, the denominator not at
    all: ``(kp, ki, kd)`` in ``(kd·s² + kp·s + ki)/(s·(s/N + 1))``, which has no single gain
    parameter (:func:`gain_parameter`); multiplying all of them by λ multiplies C by λ.  Empty
    when there is no such group of two or more.

    Parameters
    ----------
    structure : Structure
        The controller or prefilter structure.
    names : sequence of str
        The free parameters considered.

    Returns
    -------
    tuple of str
        The group, in the order of ``names``; empty when there is none.
    """
    base = structure.representative()
    n0, d0 = structure.coefficients(base)
    size = (n0.size, d0.size)
    group = []
    for n in names:
        v = dict(base)
        v[n] = 2.0 * base[n] if base[n] != 0 else 1.0
        n1, d1 = structure.coefficients(v, size)
        if np.allclose(d1, d0, rtol=1e-12, atol=0):
            group.append(n)
    if len(group) < 2:
        return ()
    v = dict(base)
    for n in group:
        v[n] = 2.0 * base[n]
    n1, d1 = structure.coefficients(v, size)
    ok = np.allclose(d1, d0, rtol=1e-12, atol=0) and np.allclose(n1, 2 * n0, rtol=1e-9, atol=0)
    return tuple(group) if ok else ()
