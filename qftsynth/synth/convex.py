"""Convex backend: sequential convex programming on inner second-order-cone approximations.

At an iterate with controller ``C_c = X_c/Y_c`` (monic coefficients) a step ``δ`` in the scaled
inner parameters moves the coefficients along the Jacobian, ``X = X_c + ∂X·δ``,
``Y = Y_c + ∂Y·δ``; for structures whose coefficient image is affine
(:meth:`qftsynth.structures.Structure.affine_split`) this is exact (S3).  Each row (S1) becomes
the second-order cone (docs/synthesis.md, eqs. (S4)–(S5))::

    upper:  ‖N(δ)‖ / (w|D_c|)  <=  Re{conj(D_c)·D(δ)}/|D_c|²            + t
    lower:  ‖D(δ)‖ / |D_c|      <=  Re{conj(N_c)·N(δ)}/(|N_c|·w·|D_c|)   + t

using ``ℓ(D) = Re{conj(D_c)·D}/|D_c| <= |D|`` — feasible points of the cones are feasible for
the original rows (inner approximation).  Phase 1 minimises the slack ``t``; phase 2 fixes
``t <= 0`` and minimises the linearised objective.  A box trust region on ``δ`` and the
parameter box bound each step; a step is accepted only after exact re-evaluation of every row
and closed-loop stability of every design plant (so non-affine structures are handled by the
same loop with verified linearised steps).  The cone program is assembled directly in
clarabel's standard form (no modelling layer, no compile): an iteration costs one solve.
That is the default; :mod:`.cvxpy_backend` poses the same step with cvxpy (any conic solver,
user convex terms) through the ``cone`` argument of :func:`scp`.

References
----------
- Boyd, S. and Vandenberghe, L. (2004). *Convex Optimization*. Cambridge University Press
  (second-order cone programs, §4.4.2).
- Hast, M., Åström, K. J., Bernhardsson, B. and Boyd, S. (2013). PID design by
  convex-concave optimization. *Proc. European Control Conference*, 4460-4465 (the
  linearisation ℓ(D) of the return difference).
- Lipp, T. and Boyd, S. (2016). Variations and extension of the convex-concave procedure.
  *Optimization and Engineering* 17(2), 263-287.
- Goulart, P. J. and Chen, Y. (2024). Clarabel: an interior-point solver for conic programs
  with quadratic objectives. arXiv:2405.12762.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..structures import Structure
from .formulation import Rows, excess_db

__all__ = ["ScpSettings", "ScpResult", "scp", "solve_cone_step", "cone_data", "ConeStep", "DIRECT"]


@dataclass(frozen=True)
class ScpSettings:
    """Settings of one SCP run."""

    max_iter: int = 60
    rho0: float = 0.7  # initial trust radius (scaled units: ln-factor for log params)
    rho_max: float = 3.0
    rho_min: float = 1e-4
    obj_tol: float = 1e-5  # ln-units change of the objective at convergence
    prune_db: float = -25.0  # rows below this excess at the iterate are left out of a step
    per_group: int = 6  # at most this many plants per (spec, frequency, side) in a step
    feas_tol_db: float = 1e-6  # excess accepted as met (round-off of the cone solution)
    time_limit: float = 30.0


@dataclass(frozen=True)
class ScpResult:
    """Outcome of one SCP run."""

    values: dict
    feasible: bool
    max_excess_db: float
    objective: float
    iterations: int
    stable: bool
    worst_row: int
    history: tuple = field(default=(), repr=False)
    #: largest violation of the cone step's extra terms at ``values`` (0 without terms)
    extra_violation: float = 0.0


def _responses(structure: Structure, values, omega: np.ndarray, inner: Sequence[str]):
    num, den, dnum, dden = structure.coefficient_jacobian(values, inner)
    s = 1j * omega
    X, Y = np.polyval(num, s), np.polyval(den, s)
    dX = np.array([np.polyval(r, s) for r in dnum]).reshape(len(inner), omega.size)
    dY = np.array([np.polyval(r, s) for r in dden]).reshape(len(inner), omega.size)
    return num, den, X, Y, dX, dY, dnum, dden


class ConeStep:
    """How :func:`scp` solves its cone steps: the direct clarabel path (:data:`DIRECT`) or a
    modelling layer with extra convex terms (:class:`~.cvxpy_backend.CvxpyStep`).

    ``terms_at(num, den)`` returns the extra terms posed at an iterate (None without any);
    ``solve`` returns ``(δ, t)`` or a string saying why no step was taken (the solver's
    status), which :func:`scp` records and treats as a failed step.
    """

    name = "direct"

    def terms_at(self, num: np.ndarray, den: np.ndarray):
        """Extra terms posed at the coefficients ``(num, den)``: none on the direct path."""
        return None

    def solve(
        self, rows: Rows, X, Y, dX, dY, lo, hi, *, phase: int, gradient, num, den, dnum, dden, terms
    ) -> tuple[np.ndarray, float] | str:
        """One step (:func:`solve_cone_step`'s arguments, plus the iterate's coefficients
        ``num``, ``den``, their Jacobian ``dnum``, ``dden`` and the posed ``terms``)."""
        out = solve_cone_step(rows, X, Y, dX, dY, lo, hi, phase=phase, gradient=gradient)
        return "clarabel: not solved" if out is None else out


DIRECT = ConeStep()
"""The default cone step: clarabel's standard form, assembled directly."""


def cone_data(rows: Rows, X: np.ndarray, Y: np.ndarray, dX: np.ndarray, dY: np.ndarray):
    """The data of the cones (S4)–(S5): row ``r`` is ``‖A0_r + A1_r·δ‖ <= b0_r + b1_r·δ + t``.

    Returns ``(A0, A1, b0, b1)``: ``A0`` complex (R,), ``A1`` complex (n, R), ``b0`` (R,),
    ``b1`` (n, R) — shared by the direct path and :mod:`.cvxpy_backend`, so that both pose
    the same program.
    """
    f = rows.freq
    xc, yc = X[f], Y[f]
    dx, dy = dX[:, f], dY[:, f]  # (n, R)
    Nc = rows.nx * xc + rows.ny * yc
    Dc = rows.dx * xc + rows.dy * yc
    dN = rows.nx * dx + rows.ny * dy
    dD = rows.dx * dx + rows.dy * dy
    w = rows.bound
    aD, aN = np.abs(Dc), np.abs(Nc)
    low = rows.lower
    # upper rows: A = N/(w|Dc|), beta = Re(conj(Dc) D)/|Dc|^2
    # lower rows: A = D/|Dc|,     beta = Re(conj(Nc) N)/(|Nc| w |Dc|)
    sa = np.where(low, 1.0 / aD, 1.0 / (w * aD))
    A0 = np.where(low, Dc, Nc) * sa
    A1 = np.where(low, dD, dN) * sa  # (n, R)
    ref = np.where(low, Nc, Dc)
    sb = np.where(low, 1.0 / (aN * w * aD), 1.0 / aD**2)
    b0 = np.real(np.conj(ref) * np.where(low, Nc, Dc)) * sb
    b1 = np.real(np.conj(ref) * np.where(low, dN, dD)) * sb
    return A0, A1, b0, b1


#: Interior-point iterations of one cone step.  A step is only a candidate — :func:`scp`
#: evaluates it exactly and keeps it only when the point improves — so a step that is not
#: solved to full accuracy still serves: ill-conditioned steps (thin tracking windows whose rows
#: are nearly tangent) otherwise spend 60–100 iterations on a step of the same use.
CONE_STEP_MAX_ITER = 30

#: clarabel statuses whose point is tried as a step (see :data:`CONE_STEP_MAX_ITER`).
CANDIDATE_STATUSES = frozenset({"Solved", "AlmostSolved", "MaxIterations"})


def solve_cone_step(
    rows: Rows,
    X: np.ndarray,
    Y: np.ndarray,
    dX: np.ndarray,
    dY: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    phase: int,
    gradient: np.ndarray | None = None,
    reg: float = 1e-6,
) -> tuple[np.ndarray, float] | None:
    """Solve one convex step (S4)–(S5); returns (δ, t) or None when clarabel fails.

    Parameters
    ----------
    rows : Rows
        Constraint rows on the frequency vector of ``X``/``Y``.
    X, Y : ndarray, complex (n_freq,)
        Current controller numerator/denominator responses.
    dX, dY : ndarray, complex (n, n_freq)
        Their derivatives w.r.t. the ``n`` step variables.
    lo, hi : ndarray (n,)
        Box on δ (parameter box ∩ trust region).
    phase : {1, 2}
        1: minimise the slack ``t``; 2: ``t <= 0``, minimise ``gradient·δ``.
    """
    import clarabel

    n = dX.shape[0]
    A0, A1, b0, b1 = cone_data(rows, X, Y, dX, dY)
    R = rows.size
    # clarabel: A x + s = b, s in K;  x = [δ, t];  SOC s = (beta, ReA, ImA)
    Asoc = np.zeros((3 * R, n + 1))
    bsoc = np.zeros(3 * R)
    Asoc[0::3, :n] = -b1.T
    Asoc[0::3, n] = -1.0
    bsoc[0::3] = b0
    Asoc[1::3, :n] = -np.real(A1).T
    bsoc[1::3] = np.real(A0)
    Asoc[2::3, :n] = -np.imag(A1).T
    bsoc[2::3] = np.imag(A0)
    eye = np.eye(n, n + 1)
    t_row = np.zeros((1, n + 1))
    if phase == 1:
        t_row[0, n] = -1.0  # -t + s = 1  ->  t >= -1
        t_b = np.array([1.0])
    else:
        t_row[0, n] = 1.0  # t + s = -1e-7  ->  t <= -1e-7 (room for round-off)
        t_b = np.array([-1e-7])
    Abox = np.vstack([eye, -eye, t_row])
    bbox = np.concatenate([hi, -lo, t_b])
    A = sp.csc_matrix(np.vstack([Abox, Asoc]))
    b = np.concatenate([bbox, bsoc])
    q = np.zeros(n + 1)
    if phase == 1:
        q[n] = 1.0
    else:
        q[:n] = gradient if gradient is not None else 0.0
    P = sp.csc_matrix(sp.diags(np.concatenate([np.full(n, reg), [reg if phase == 1 else 0.0]])))
    cones = [clarabel.NonnegativeConeT(2 * n + 1)] + [clarabel.SecondOrderConeT(3)] * R
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = CONE_STEP_MAX_ITER
    solver = clarabel.DefaultSolver(sp.triu(P).tocsc(), q, A, b, cones, settings)
    sol = solver.solve()
    status = str(sol.status).rsplit(".", 1)[-1]  # "Solved" or "SolverStatus.Solved"
    if status not in CANDIDATE_STATUSES:
        return None
    x = np.array(sol.x)
    if not np.all(np.isfinite(x)):
        return None
    # an iterate that ran out of iterations may sit slightly outside its box
    return np.clip(x[:n], lo, hi), float(x[n])


@dataclass(frozen=True)
class _Iterate:
    """One SCP point: its values, coefficients, responses, rows and how it scores."""

    values: dict
    num: np.ndarray
    den: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    dX: np.ndarray
    dY: np.ndarray
    dnum: np.ndarray
    dden: np.ndarray
    rows: Rows
    ex: np.ndarray
    merit: float
    obj: float
    stable: bool


def scp(
    structure: Structure,
    inner: Sequence[str],
    start: dict,
    omega: np.ndarray,
    build_rows: Callable[[np.ndarray, np.ndarray], Rows],
    merit: Callable[[np.ndarray, np.ndarray], float],
    stable: Callable[[np.ndarray, np.ndarray], bool],
    settings: ScpSettings = ScpSettings(),
    *,
    exact: bool = True,
    cone: ConeStep | None = None,
) -> ScpResult:
    """Sequential convex programming from ``start`` over the ``inner`` parameters.

    Parameters
    ----------
    structure : Structure
    inner : sequence of str
        Free parameters stepped by the cone programs (the others stay at ``start``).
    start : dict
        Parameter values of the first iterate.
    omega : ndarray
        Frequency vector the rows are built on.
    build_rows : callable (X, Y) -> Rows
        Constraint rows for the current iterate (spread pairs depend on it).
    merit : callable (num, den) -> float
        Objective to minimise (natural-log units, :mod:`.objectives`).
    stable : callable (num, den) -> bool
        Closed-loop stability of the design plants.
    exact : bool
        Whether the structure is affine in ``inner`` (steps recovered by an exact coefficient fit).
    cone : ConeStep, optional
        How the cone steps are solved (default :data:`DIRECT`).  With extra terms
        (``cone.terms_at`` not None) a step is accepted only where the terms hold at the
        stepped coefficients (or, from a point that violates them, where it violates them
        less), their objective is added to the merit, and a result is feasible only where they
        hold.
    """
    t0 = time.monotonic()
    cone = DIRECT if cone is None else cone
    inner = list(inner)
    idx = [structure.free_parameters.index(n) for n in inner]
    lo_all, hi_all = structure.scaled_bounds()
    lo, hi = lo_all[idx], hi_all[idx]

    def evaluate(vals: dict) -> _Iterate:
        num, den, X, Y, dX, dY, dnum, dden = _responses(structure, vals, omega, inner)
        rows = build_rows(X, Y)
        ex = excess_db(rows, X, Y)
        return _Iterate(
            vals,
            num,
            den,
            X,
            Y,
            dX,
            dY,
            dnum,
            dden,
            rows,
            ex,
            float(np.max(ex)) if ex.size else -np.inf,
            merit(num, den),
            stable(num, den),
        )

    cur = evaluate(dict(start))
    rho = settings.rho0
    history = []
    it = 0
    small = 0
    terms = cone.terms_at(cur.num, cur.den)
    viol = 0.0 if terms is None else terms.violation(cur.num, cur.den)
    for it in range(1, settings.max_iter + 1):
        if time.monotonic() - t0 > settings.time_limit:
            break
        # extra terms posed at this iterate (a cone bound is an inner approximation about it)
        terms = cone.terms_at(cur.num, cur.den)
        viol = 0.0 if terms is None else terms.violation(cur.num, cur.den)
        restore = terms is not None and viol > terms.tolerance
        phase = 1 if restore or cur.merit > settings.feas_tol_db else 2
        z = structure.to_scaled(cur.values)[idx]
        if restore:
            # the point violates the user's terms: one step over the whole parameter box,
            # the terms hard (for an affine structure the stepped coefficients are exact)
            step_lo, step_hi = lo - z, hi - z
        else:
            step_lo = np.maximum(lo - z, -rho)
            step_hi = np.minimum(hi - z, rho)
        sub = cur.rows.select(active_rows(cur.rows, cur.ex, settings.prune_db, settings.per_group))
        grad = None
        if phase == 2:
            grad = _merit_gradient(structure, cur.values, inner, merit)
        out = cone.solve(
            sub,
            cur.X,
            cur.Y,
            cur.dX,
            cur.dY,
            step_lo,
            step_hi,
            phase=phase,
            gradient=grad,
            num=cur.num,
            den=cur.den,
            dnum=cur.dnum,
            dden=cur.dden,
            terms=terms,
        )
        if isinstance(out, str) or out is None:
            # no step: the solver's status is kept for the stage's reason
            rho *= 0.3
            history.append((it, phase, cur.merit, cur.obj, rho, f"solver: {out}"))
            if rho < settings.rho_min or restore:
                break
            continue
        delta, t = out
        cand = evaluate(
            _recover(
                structure,
                cur.values,
                inner,
                z + delta,
                cur.num,
                cur.den,
                cur.dX.shape[0],
                delta,
                exact,
            )
        )
        c_viol = 0.0 if terms is None else terms.violation(cand.num, cand.den)
        if restore:
            ok = c_viol < viol and (cand.stable or not cur.stable)
        elif phase == 1:
            ok = cand.merit < cur.merit - 1e-9 and (cand.stable or not cur.stable)
        else:
            ok = (
                cand.merit <= settings.feas_tol_db
                and _total(cand, terms) <= _total(cur, terms) + 1e-12
                and (cand.stable or not cur.stable)
            )
        if terms is not None and not restore:
            ok = ok and c_viol <= terms.tolerance
        history.append((it, phase, cand.merit, cand.obj, rho, "accept" if ok else "reject"))
        if ok:
            gain = _total(cur, terms) - _total(cand, terms)
            cur = cand
            viol = c_viol
            rho = min(rho * 1.8, settings.rho_max)
            if phase == 2 and gain < settings.obj_tol:
                small += 1
                if small >= 2:
                    break
            else:
                small = 0
        else:
            rho *= 0.3
            if rho < settings.rho_min:
                break
    worst = int(np.argmax(cur.ex)) if cur.ex.size else -1
    met = terms is None or viol <= terms.tolerance
    return ScpResult(
        values=cur.values,
        feasible=cur.merit <= settings.feas_tol_db and cur.stable and met,
        max_excess_db=cur.merit,
        objective=_total(cur, terms),
        iterations=it,
        stable=cur.stable,
        worst_row=worst,
        history=tuple(history),
        extra_violation=float(viol),
    )


def _total(it: _Iterate, terms) -> float:
    """The iterate's objective: the merit, plus the extra terms' objective when there are any."""
    return it.obj if terms is None else it.obj + terms.objective(it.num, it.den)


def active_rows(rows: Rows, ex: np.ndarray, prune_db: float, per_group: int) -> np.ndarray:
    """Rows entering a step: the ``per_group`` worst plants of every (spec, frequency, side)
    whose excess is above ``prune_db``.

    Every row is still re-evaluated exactly before a step is accepted, so leaving rows out can
    only cost a rejected step (and a smaller trust region), never feasibility.
    """
    group = (
        rows.spec.astype(np.int64) * (rows.freq.max(initial=0) + 1) + rows.freq
    ) * 2 + rows.lower
    order = np.lexsort((-ex, group))
    g = group[order]
    start = np.r_[0, np.flatnonzero(np.diff(g)) + 1]
    rank = np.arange(g.size) - np.repeat(start, np.diff(np.r_[start, g.size]))
    keep = np.zeros(rows.size, dtype=bool)
    keep[order[rank < per_group]] = True
    keep &= ex > prune_db
    if not keep.any() and rows.size:
        keep[int(np.argmax(ex))] = True
    return keep


def _merit_gradient(
    structure: Structure, values: dict, inner: Sequence[str], merit: Callable, h: float = 1e-7
) -> np.ndarray:
    """Gradient of the merit in the inner scaled coordinates: coefficient-space central
    differences chained with the exact coefficient Jacobian."""
    num, den, dnum, dden = structure.coefficient_jacobian(values, inner)
    g = np.zeros(len(inner))
    for arr, d in ((num, dnum), (den, dden)):
        for i in range(arr.size):
            if not np.any(d[:, i]):
                continue
            hh = h * max(abs(arr[i]), 1e-300)
            a = arr.copy()
            a[i] += hh
            fp = merit(a, den) if arr is num else merit(num, a)
            a[i] -= 2 * hh
            fm = merit(a, den) if arr is num else merit(num, a)
            g += (fp - fm) / (2 * hh) * d[:, i]
    return g


def _recover(
    structure: Structure,
    values: dict,
    inner: Sequence[str],
    z_new: np.ndarray,
    num: np.ndarray,
    den: np.ndarray,
    n: int,
    delta: np.ndarray,
    exact: bool,
) -> dict:
    """Parameter values of the stepped coefficients ``v_c + ∂v·δ`` (exact for affine images)."""
    idx = [structure.free_parameters.index(m) for m in inner]
    z_all = structure.to_scaled(values)
    z_all[idx] = z_new
    guess = structure.from_scaled(z_all, values)
    if not exact:
        return guess
    _, _, dnum, dden = structure.coefficient_jacobian(values, inner)
    tn, td = num + delta @ dnum, den + delta @ dden
    fitted, resid = structure.fit_coefficients(tn, td, guess, inner)
    return fitted if resid < 1e-6 else guess
