"""The cvxpy backend: the convex stage's cone steps posed with cvxpy, and user convex terms.

``backend = "cvxpy"`` runs the same sequential convex programming as the default convex
backend (:func:`qftsynth.synth.convex.scp`): the same step variables ``δ`` and slack ``t``,
the same second-order-cone rows (:func:`~qftsynth.synth.convex.cone_data`), the same box,
trust region and objective; only the program is stated in cvxpy and solved by the conic
solver named by ``[solver] conic`` (``"CLARABEL"``, ``"SCS"``, ``"ECOS"``, ``"MOSEK"``...,
any installed cvxpy solver that handles second-order cones).  No solver status makes a point
feasible: an ``optimal`` or ``optimal_inaccurate`` solution is a candidate step, accepted only
after the exact re-evaluation of every row and of closed-loop stability (as the direct path
treats clarabel's ``Solved`` and ``AlmostSolved``; SCS's inaccurate end, at its iteration
cap, is a failed step); ``infeasible``, ``unbounded`` and solver errors are failed steps,
recorded and reported in the not-found reason.  The exchange, the
checker and the certificate are those of every backend.

**User convex terms.**  ``run_synthesis(problem, extra=fn)`` (and
``qftsynth.synthesize(..., extra=fn)``) takes a function ``fn(c)`` of a
:class:`Coefficients` object: ``c.num`` and ``c.den`` are cvxpy variables holding the
controller's coefficients (descending powers of s, the denominator monic, as
:meth:`qftsynth.structures.Structure.coefficients`), tied to the step variables by
``num = num_c + ∂num·δ``.  It returns :class:`Terms` (constraints and an objective term to
minimise), a list of constraints, a scalar expression, or a ``(constraints, objective)``
pair.  The helpers below build the usual ones::

    from qftsynth.synth import cvxpy_backend as cv

    def extra(c):
        return cv.dc_gain_at_least(c, 500.0) + cv.weighted_l1(c, 1e-5)

In each cone step the terms are posed at the iterate and must be DCP (checked once, before
any work: :class:`~qftsynth.errors.InputError` with key ``extra`` otherwise); a step is
accepted only where the terms hold at the stepped coefficients, their objective value is
added to the merit (natural-log units of the objective: weight the terms accordingly), and a
stage is feasible only where they hold.  A start that violates them is first moved onto them
by a restoration step (the terms hard, the whole parameter box).  The terms are applied to
the controller stage only; the prefilter fit is unchanged and the joint polish of C and F
(an NLP that does not know the terms) is left out.

References
----------
- Diamond, S. and Boyd, S. (2016). CVXPY: a Python-embedded modeling language for convex
  optimization. *Journal of Machine Learning Research* 17(83), 1-5.
- Goulart, P. J. and Chen, Y. (2024). Clarabel: an interior-point solver for conic programs
  with quadratic objectives. arXiv:2405.12762.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..conic_solvers import DEFAULT_CONIC, check_conic
from ..errors import InputError
from .convex import ConeStep, cone_data
from .formulation import Rows

if TYPE_CHECKING:  # cvxpy is imported where a cone step is posed, not with this module
    import cvxpy as cp

__all__ = [
    "CvxpyStep",
    "Coefficients",
    "Terms",
    "check_conic",
    "coefficient_bounds",
    "dc_gain_at_least",
    "dc_gain_equal",
    "weighted_l1",
    "magnitude_at_most",
    "DEFAULT_CONIC",
]

#: options passed to a solver (otherwise its own defaults): SCS's default of 100000
#: iterations let a badly scaled step run for 20 s; stopped at 5000 it ends
#: ``optimal_inaccurate``, a failed step (:data:`INACCURATE_FAILS`)
SOLVER_OPTIONS: dict[str, dict] = {"SCS": {"max_iters": 5000}}

#: the phase-2 slack bound ``t <= -margin`` of a solver: the direct path's 1e-7 leaves room for
#: an interior-point solver's round-off; a first-order solver (SCS, tolerance 1e-4 on scaled
#: residuals) puts its steps up to ~1e-3 off in the rows' units, so every phase-2 step would
#: be rejected by the exact re-evaluation — its cones are tightened by that much instead
#: (about 0.01 dB of each row; relaxed tenfold down to 1e-7 where that leaves no feasible
#: step), and SCS's designs can be slightly more conservative
SOLVER_MARGIN: dict[str, float] = {"SCS": 1e-3}
DEFAULT_MARGIN = 1e-7

#: solvers whose ``optimal_inaccurate`` is a failed step rather than a candidate: SCS ends so
#: at its iteration cap, on an unconverged first-order iterate; taking those as candidates
#: cost toolbox example 2 its design within 40 s (each a rejected step after an exact
#: re-evaluation), failing them found one (benchmarks/cvxpy_backend.py)
INACCURATE_FAILS = frozenset({"SCS"})


@dataclass(frozen=True)
class Coefficients:
    """What a user's ``extra`` function receives: the controller's coefficient variables.

    Attributes
    ----------
    num, den : cvxpy.Variable
        Numerator and denominator coefficients of C(s), descending powers of s (the
        denominator monic: ``den[0] == 1`` for the usual structures).
    num_value, den_value : ndarray
        Their values at the iterate the step is taken from (for inner approximations about
        it, as :func:`magnitude_at_most` does).
    """

    num: cp.Variable
    den: cp.Variable
    num_value: np.ndarray
    den_value: np.ndarray

    def response(self, omega: np.ndarray | Sequence[float] | float):
        """``(Re X, Im X, Re Y, Im Y)`` at ``s = jω``: affine cvxpy expressions of the
        coefficients (``C(jω) = X/Y``)."""
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        out = []
        for coef in (self.num, self.den):
            m = coef.shape[0]
            powers = (1j * w[:, None]) ** np.arange(m - 1, -1, -1)[None, :]  # (F, m)
            out.extend([np.real(powers) @ coef, np.imag(powers) @ coef])
        return tuple(out)


@dataclass(frozen=True)
class Terms:
    """Extra convex terms: constraints, and an objective term that is minimised (added to the
    stage's merit).  ``a + b`` joins two sets of terms."""

    constraints: tuple = ()
    objective: cp.Expression | None = None

    def __add__(self, other: Terms) -> Terms:
        other = as_terms(other)
        if self.objective is None:
            obj = other.objective
        elif other.objective is None:
            obj = self.objective
        else:
            obj = self.objective + other.objective
        return Terms(tuple(self.constraints) + tuple(other.constraints), obj)

    def __radd__(self, other) -> Terms:
        # sum(...) of terms starts from 0
        return self if isinstance(other, int) and other == 0 else as_terms(other) + self


def as_terms(out) -> Terms:
    """A user function's return value as :class:`Terms`: Terms, None, a constraint, a scalar
    expression (objective), a ``(constraints, objective)`` pair or a list of any of these."""
    import cvxpy as cp

    if out is None:
        return Terms()
    if isinstance(out, Terms):
        return out
    if isinstance(out, cp.constraints.constraint.Constraint):
        return Terms((out,))
    if isinstance(out, cp.Expression):
        if out.size != 1:
            raise InputError(
                f"an objective term must be a scalar expression, got shape {out.shape}", key="extra"
            )
        return Terms((), out)
    if (
        isinstance(out, tuple)
        and len(out) == 2
        and isinstance(out[0], (list, tuple))
        and (out[1] is None or isinstance(out[1], (cp.Expression, int, float)))
    ):
        obj = out[1]
        return Terms(
            tuple(as_terms(list(out[0])).constraints),
            None
            if obj is None
            else cp.Constant(obj)
            if not isinstance(obj, cp.Expression)
            else obj,
        )
    if isinstance(out, (list, tuple)):
        total = Terms()
        for item in out:
            total = total + as_terms(item)
        return total
    raise InputError(
        f"the extra function returned {type(out).__name__}; expected Terms, "
        "cvxpy constraints, a scalar cvxpy expression or (constraints, "
        "objective)",
        key="extra",
    )


# -- helper atoms ------------------------------------------------------------------------------


def coefficient_bounds(c: Coefficients, *, num=None, den=None) -> Terms:
    """``lo <= coefficient <= hi``: ``num`` / ``den`` are ``(lo, hi)`` pairs of scalars or
    arrays (None for no bound on that side), one per coefficient in descending powers."""
    cons = []
    for var, bounds in ((c.num, num), (c.den, den)):
        if bounds is None:
            continue
        lo, hi = bounds
        if lo is not None:
            cons.append(var >= np.broadcast_to(np.asarray(lo, float), var.shape))
        if hi is not None:
            cons.append(var <= np.broadcast_to(np.asarray(hi, float), var.shape))
    return Terms(tuple(cons))


def dc_gain_at_least(c: Coefficients, gain: float) -> Terms:
    """``C(0) >= gain``, as ``num[-1] >= gain·den[-1]`` with ``den[-1] >= 0`` (a stable or
    integrating denominator; an integrator, ``den[-1] = 0``, meets any floor with
    ``num[-1] >= 0``)."""
    return Terms((c.num[-1] >= float(gain) * c.den[-1], c.den[-1] >= 0))


def dc_gain_equal(c: Coefficients, gain: float) -> Terms:
    """``C(0) == gain``, as ``num[-1] == gain·den[-1]`` (linear in the coefficients)."""
    return Terms((c.num[-1] == float(gain) * c.den[-1],))


def weighted_l1(c: Coefficients, weight, *, which: str = "num") -> Terms:
    """Objective term ``Σ w_i |coef_i|`` over ``which`` (``"num"``, ``"den"`` or ``"both"``):
    an L1 penalty that drives small coefficients to zero (a sparse controller).  ``weight``
    is a scalar or one weight per coefficient; it is in the merit's units (natural log of the
    objective), so scale it by the coefficients' size."""
    import cvxpy as cp

    if which not in ("num", "den", "both"):
        raise InputError(f"which must be num, den or both, got {which!r}", key="extra")
    var: cp.Expression | None = {"num": c.num, "den": c.den}.get(which)
    if var is None:
        var = cp.hstack([c.num, c.den])
    w = np.broadcast_to(np.asarray(weight, float), var.shape)
    if np.any(w < 0):
        raise InputError(
            "weighted_l1 weights must be >= 0 (a negative weight is not convex)", key="extra"
        )
    return Terms((), cp.sum(cp.multiply(w, cp.abs(var))))


def magnitude_at_most(c: Coefficients, omega, bound) -> Terms:
    """``|C(jω)| <= bound`` at each ``ω`` of ``omega``, as the second-order cone
    ``‖X(jω)‖ <= bound·Re{conj(Y_c)·Y(jω)}/|Y_c|`` about the iterate's denominator ``Y_c`` —
    an inner approximation (``Re{conj(Y_c)Y}/|Y_c| <= |Y|``), so a point that meets it meets
    the bound.  ``bound`` is a scalar or one value per frequency (absolute, not dB)."""
    import cvxpy as cp

    w = np.atleast_1d(np.asarray(omega, dtype=float))
    b = np.broadcast_to(np.asarray(bound, float), w.shape)
    xr, xi, yr, yi = c.response(w)
    yc = np.polyval(c.den_value, 1j * w)
    ay = np.maximum(np.abs(yc), 1e-300)
    # Re{conj(Yc)·Y}/|Yc| = (Re Yc·Re Y + Im Yc·Im Y)/|Yc|
    lin = cp.multiply(np.real(yc) / ay, yr) + cp.multiply(np.imag(yc) / ay, yi)
    return Terms((cp.SOC(cp.multiply(b, lin), cp.vstack([xr, xi]), axis=0),))


# -- the cone step -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Posed:
    """The extra terms posed at one iterate, with their coefficient variables."""

    coeffs: Coefficients
    terms: Terms
    tolerance: float

    def _set(self, num: np.ndarray, den: np.ndarray) -> None:
        self.coeffs.num.value = np.asarray(num, float)
        self.coeffs.den.value = np.asarray(den, float)

    def violation(self, num: np.ndarray, den: np.ndarray) -> float:
        """Largest violation of the constraints at the coefficients ``(num, den)``."""
        if not self.terms.constraints:
            return 0.0
        self._set(num, den)
        worst = 0.0
        for con in self.terms.constraints:
            v = con.violation()
            worst = max(worst, float(np.max(v)) if np.size(v) else 0.0)
        return worst

    def objective(self, num: np.ndarray, den: np.ndarray) -> float:
        """The objective term's value at ``(num, den)`` (0 without one)."""
        if self.terms.objective is None:
            return 0.0
        self._set(num, den)
        value = self.terms.objective.value
        assert value is not None  # its variables were just given values
        return float(value)


@dataclass(frozen=True)
class CvxpyStep(ConeStep):
    """Cone steps posed with cvxpy and solved by ``solver``, with the user's ``extra`` terms.

    A frozen, picklable task: with parallel workers ``extra`` must be picklable too (a
    module-level function or a ``functools.partial`` of one).
    """

    solver: str = DEFAULT_CONIC
    extra: Callable | None = field(default=None, compare=False)
    reg: float = 1e-6

    @property
    def name(self) -> str:  # type: ignore[override]
        return f"cvxpy/{self.solver}"

    def terms_at(self, num: np.ndarray, den: np.ndarray) -> _Posed | None:
        """The user's terms posed at coefficients ``(num, den)``; None without ``extra``.

        Raises
        ------
        InputError
            With key ``extra``: the function failed, returned something else than terms,
            used variables of its own, or a term is not DCP.
        """
        if self.extra is None:
            return None
        import cvxpy as cp

        num = np.asarray(num, float)
        den = np.asarray(den, float)
        coeffs = Coefficients(
            cp.Variable(num.size, name="num"),
            cp.Variable(den.size, name="den"),
            num.copy(),
            den.copy(),
        )
        try:
            out = self.extra(coeffs)
        except InputError:
            raise
        except Exception as err:  # noqa: BLE001 - the user's code: report, do not crash
            raise InputError(
                f"the extra function raised {type(err).__name__}: {err}", key="extra"
            ) from err
        terms = as_terms(out)
        for k, con in enumerate(terms.constraints):
            if not isinstance(con, cp.constraints.constraint.Constraint):
                raise InputError(
                    f"constraint {k} is a {type(con).__name__}, not a cvxpy constraint", key="extra"
                )
            if not con.is_dcp():
                raise InputError(
                    f"constraint {k} is not DCP (disciplined convex): {con}", key="extra"
                )
        if terms.objective is not None and (
            terms.objective.size != 1 or not cp.Minimize(terms.objective).is_dcp()
        ):
            raise InputError(
                f"the objective term is not a convex scalar (DCP) to minimise: {terms.objective}",
                key="extra",
            )
        own = {id(coeffs.num), id(coeffs.den)}
        exprs = list(terms.constraints) + ([terms.objective] if terms.objective is not None else [])
        for e in exprs:
            others = [v for v in e.variables() if id(v) not in own]
            if others:
                # a term's value must follow from the coefficients alone: each stepped point
                # is re-evaluated from its coefficients before it is accepted
                raise InputError(
                    f"the terms may use only c.num and c.den, not variables of "
                    f"their own ({others[0]})",
                    key="extra",
                )
        scale = 1.0 + max(
            float(np.max(np.abs(num), initial=0.0)), float(np.max(np.abs(den), initial=0.0))
        )
        return _Posed(coeffs, terms, 1e-7 * scale)

    def solve(
        self,
        rows: Rows,
        X,
        Y,
        dX,
        dY,
        lo,
        hi,
        *,
        phase: int,
        gradient,
        num,
        den,
        dnum,
        dden,
        terms: _Posed | None,
    ) -> tuple[np.ndarray, float] | str:
        """One cone step (S4)–(S5) in cvxpy: ``(δ, t)`` (a candidate for :func:`scp`'s exact
        check), or the solver's status when it returned no solution."""
        import cvxpy as cp

        n = dX.shape[0]
        A0, A1, b0, b1 = cone_data(rows, X, Y, dX, dY)
        delta = cp.Variable(n, name="delta")
        t = cp.Variable(name="t")
        beta = b0 + b1.T @ delta + t
        cons = [
            cp.SOC(
                beta,
                cp.vstack(
                    [np.real(A0) + np.real(A1).T @ delta, np.imag(A0) + np.imag(A1).T @ delta]
                ),
                axis=0,
            ),
            delta <= hi,
            delta >= lo,
        ]
        # the same slack rows and regularisation as the direct path (clarabel's ½xᵀPx + qᵀx)
        margin = SOLVER_MARGIN.get(self.solver, DEFAULT_MARGIN)
        if phase == 1:
            cons.append(t >= -1.0)
            obj = t + 0.5 * self.reg * (cp.sum_squares(delta) + cp.square(t))
        else:
            slack = cp.Parameter(nonneg=True, value=margin)
            cons.append(t <= -slack)
            g = np.zeros(n) if gradient is None else np.asarray(gradient, float)
            obj = g @ delta + 0.5 * self.reg * cp.sum_squares(delta)
        if terms is not None:
            # the coefficient variables the user's terms are stated in, tied to the step
            c = terms.coeffs
            cons += [
                c.num == num + np.asarray(dnum, float).T @ delta,
                c.den == den + np.asarray(dden, float).T @ delta,
            ]
            cons += list(terms.terms.constraints)
            if phase == 2 and terms.terms.objective is not None:
                obj = obj + terms.terms.objective
        prob = cp.Problem(cp.Minimize(obj), cons)
        # a tightened phase-2 slack (SOLVER_MARGIN) can leave no room near the optimum, where
        # rows are active: it is relaxed tenfold while the solver reports the step infeasible
        ladder = [margin]
        while phase == 2 and ladder[-1] > DEFAULT_MARGIN:
            ladder.append(max(ladder[-1] / 10, DEFAULT_MARGIN))
        for m in ladder:
            if phase == 2:
                slack.value = m
            try:
                with warnings.catch_warnings():
                    # an inaccurate solve is reported through its status, not a warning
                    warnings.simplefilter("ignore")
                    prob.solve(solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
            except cp.error.SolverError as err:
                return f"{self.solver}: solver error ({str(err).splitlines()[0][:120]})"
            except Exception as err:  # noqa: BLE001 - a solver's own failure is a failed step
                return f"{self.solver}: {type(err).__name__} ({str(err)[:120]})"
            if prob.status not in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
                break
        taken = (
            (cp.OPTIMAL,)
            if self.solver in INACCURATE_FAILS
            else (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        )
        if prob.status not in taken:
            # infeasible, unbounded (and their _inaccurate forms), user limits, an SCS
            # inaccurate end: no step; the status goes into the stage's reason
            return f"{self.solver}: {prob.status}"
        # an optimal_inaccurate point is only a candidate, as clarabel's AlmostSolved is on the
        # direct path: scp accepts it after the exact re-evaluation of every row and of
        # closed-loop stability, and no solver status ever makes a point feasible
        if delta.value is None or t.value is None:
            return f"{self.solver}: no solution returned"
        d = np.asarray(delta.value, float).reshape(n)
        tv = float(t.value)
        if not (np.all(np.isfinite(d)) and np.isfinite(tv)):
            return f"{self.solver}: non-finite solution"
        return d, tv

    def validate(self, structure) -> None:
        """Pose the terms once at ``structure``'s representative point: a bad ``extra``
        (an exception, a non-DCP term, wrong return type) is an input error before any work."""
        num, den = structure.coefficients(structure.representative())
        self.terms_at(num, den)
