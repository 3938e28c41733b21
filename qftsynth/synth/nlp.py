"""Nonlinear backend: the same rows (S1) as smooth inequalities, solved by IPOPT via casadi.

Decision variables are the structure's scaled parameters ``z`` (log gain, log pole/zero
frequencies, damping — :meth:`~qftsynth.structures.Structure.to_scaled`) inside the box of
their ranges.  The controller response is built symbolically from the structure's coefficient
map (exact first and second derivatives by algorithmic differentiation), and each row becomes

    upper:  ln|N(z)|² − ln(w²·|D(z)|²) <= 0,      lower:  ln(w²·|D(z)|²) − ln|N(z)|² <= 0   (S7)

— the log form keeps rows of very different magnitude equally scaled.  Magnitude rows at
sampled frequencies do not imply closed-loop stability (an optimiser can wind ``D`` around the
origin between samples), so every design plant's closed-loop characteristic polynomial is also
constrained to be Hurwitz: the first column of its Routh array, in a frequency-scaled variable,
must stay positive — smooth, exact conditions (S7').  The objective is the
merit of :mod:`.objectives` (``ln`` of the high-frequency gain is smooth and exact; the low-
frequency gain likewise; the crossover uses the smooth surrogate ``ln|L0(jω_c)|`` at the
start's crossover ω_c).  IPOPT runs from several seeded starts (loop-shaping heuristics and the
convex backend's result); rows left out of a solve (far from active at its start) are added
back whenever the solution violates them, and the solve repeats.

References
----------
- Wächter, A. and Biegler, L. T. (2006). On the implementation of an interior-point filter
  line-search algorithm for large-scale nonlinear programming. *Mathematical Programming*
  106(1), 25-57.
- Andersson, J. A. E., Gillis, J., Horn, G., Rawlings, J. B. and Diehl, M. (2019). CasADi: a
  software framework for nonlinear optimization and optimal control. *Mathematical
  Programming Computation* 11(1), 1-36.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SolverError
from .convex import ScpResult, active_rows
from .formulation import Rows, evaluate_controller

__all__ = ["nlp_stage", "solve_nlp", "joint_polish", "JointPolish", "symbolic_polynomial_at_jw"]

log = logging.getLogger(__name__)


def _symbolic_response(structure, z, omega: np.ndarray):
    """(X_re, X_im, Y_re, Y_im, num, den) as casadi SX vectors over ``omega``."""
    import casadi as ca

    env = {n: lo for n, (lo, hi) in structure.ranges.items() if lo == hi}
    for i, n in enumerate(structure.free_parameters):
        env[n] = ca.exp(z[i]) if structure.is_log_scaled(n) else z[i]
    num, den = structure.symbolic_coefficients(env)
    lead = den[0]
    num = [ca.SX(c) / lead for c in num]
    den = [ca.SX(c) / lead for c in den]

    xr, xi = symbolic_polynomial_at_jw(num, omega)
    yr, yi = symbolic_polynomial_at_jw(den, omega)
    return xr, xi, yr, yi, num, den


def symbolic_polynomial_at_jw(coeffs: list, omega: np.ndarray):
    """A polynomial with symbolic (casadi) coefficients, descending, at ``s = jω``:
    its real and imaginary parts as SX vectors over ``omega`` (``(jω)^k`` is real for even
    ``k``, with sign ``(−1)^(k/2)``, and imaginary for odd ``k``)."""
    import casadi as ca

    deg = len(coeffs) - 1
    re = ca.SX.zeros(omega.size)
    im = ca.SX.zeros(omega.size)
    for i, c in enumerate(coeffs):
        k = deg - i
        wk = ca.DM(omega**k)
        sign = (-1) ** (k // 2)
        if k % 2 == 0:
            re = re + sign * c * wk
        else:
            im = im + sign * c * wk
    return re, im


def _routh_first_column(coeffs: list) -> list:
    """First column of the Routh array of a polynomial (descending, symbolic), normalised by
    the leading entry; all > 0 ⇔ Hurwitz (no zero pivots assumed)."""
    deg = len(coeffs) - 1
    if deg < 1:
        return []
    r0 = list(coeffs[0::2])
    r1 = list(coeffs[1::2])
    col = [r0[0], r1[0]]
    for _ in range(deg - 1):
        r1p = r1 + [0.0] * (len(r0) - len(r1))
        new = [(r1p[0] * r0[j + 1] - r0[0] * r1p[j + 1]) / r1p[0] for j in range(len(r0) - 1)]
        if not new:
            break
        col.append(new[0])
        r0, r1 = r1, new
    return [c / col[0] for c in col[1:]]


def _hurwitz_constraints(oracle, num: list, den: list, omega_ref: float) -> list:
    """Routh first-column entries (≥ 0 required) of every design plant's closed loop.

    Built with vector operations: for plants of equal degrees the characteristic coefficients
    are ``A_k·c`` (``c`` the controller's coefficients, ``A_k`` numeric), and the Routh recursion
    runs element-wise over the plants.
    """
    import casadi as ca

    out: list = []
    if not getattr(oracle, "n", 0):
        return out
    c = ca.vertcat(*[ca.SX(x) for x in num], *[ca.SX(x) for x in den])
    ln, ld = len(num), len(den)
    groups: dict = {}
    for i in range(oracle.n):
        pn = np.trim_zeros(oracle.num[i], "f")
        pd = np.trim_zeros(oracle.den[i], "f")
        groups.setdefault((pn.size, pd.size), []).append((pn, pd))
    for (sn, sd), members in groups.items():
        deg = max(sd + ld, sn + ln) - 2
        A = np.zeros((deg + 1, len(members), ln + ld))
        for m, (pn, pd) in enumerate(members):
            for a_i, a in enumerate(pd):  # den_P * den_C
                for b_i in range(ld):
                    A[deg - ((sd - 1 - a_i) + (ld - 1 - b_i)), m, ln + b_i] += a
            for a_i, a in enumerate(pn):  # num_P * num_C
                for b_i in range(ln):
                    A[deg - ((sn - 1 - a_i) + (ln - 1 - b_i)), m, b_i] += a
        char = [ca.mtimes(ca.DM(A[k]), c) * omega_ref ** (deg - k) for k in range(deg + 1)]
        out.extend(_routh_first_column(char))
    return out


def solve_nlp(
    structure,
    rows: Rows,
    omega: np.ndarray,
    z0: np.ndarray,
    objective: str,
    *,
    omega_lf: float,
    crossover: tuple | None = None,
    time_limit: float = 30.0,
    oracle=None,
    omega_ref: float = 1.0,
    prefilter=None,
    f_rows: np.ndarray | None = None,
) -> tuple[np.ndarray, int, str]:
    """One IPOPT solve of (S7) from ``z0``; returns (z, iterations, status).

    With a ``prefilter`` structure the prefilter's scaled parameters follow the controller's
    in ``z`` and the rows flagged by ``f_rows`` (tracking with F = 1, reference effort) are
    multiplied by F(jω): in the log form (S7) that adds ``ln|F|²`` to their numerator, so C
    and F are solved for together (the joint polish of a two-degree-of-freedom design).
    """
    import casadi as ca

    n = len(structure.free_parameters)
    n_f = 0 if prefilter is None else len(prefilter.free_parameters)
    z = ca.SX.sym("z", n + n_f)
    xr, xi, yr, yi, num, den = _symbolic_response(structure, z[:n], omega)
    f = rows.freq.tolist()
    Xr, Xi, Yr, Yi = xr[f], xi[f], yr[f], yi[f]

    def cmul(a: np.ndarray, br, bi):
        return ca.DM(a.real) * br - ca.DM(a.imag) * bi, ca.DM(a.real) * bi + ca.DM(a.imag) * br

    nr1, ni1 = cmul(rows.nx, Xr, Xi)
    nr2, ni2 = cmul(rows.ny, Yr, Yi)
    dr1, di1 = cmul(rows.dx, Xr, Xi)
    dr2, di2 = cmul(rows.dy, Yr, Yi)
    N2 = (nr1 + nr2) ** 2 + (ni1 + ni2) ** 2
    D2 = (dr1 + dr2) ** 2 + (di1 + di2) ** 2
    g = ca.log(N2) - ca.log(ca.DM(rows.bound**2) * D2)
    if n_f:
        fr, fi, gr, gi, _, _ = _symbolic_response(prefilter, z[n:], omega)
        log_f2 = ca.log(fr**2 + fi**2) - ca.log(gr**2 + gi**2)
        g = g + ca.DM(np.asarray(f_rows, dtype=float)) * log_f2[f]
    sign = ca.DM(np.where(rows.lower, -1.0, 1.0))
    g = sign * g
    ubg = np.zeros(rows.size)
    hurwitz = _hurwitz_constraints(oracle, num, den, omega_ref) if oracle is not None else []
    if hurwitz:
        h = ca.vertcat(*hurwitz)
        # Routh entries span many decades: scale each by its size at the start
        h0 = np.abs(np.array(ca.Function("h0", [z], [h])(z0)).ravel())
        h = h / ca.DM(np.maximum(h0, 1e-12))
        g = ca.vertcat(g, -h)
        ubg = np.concatenate([ubg, np.full(h.numel(), -1e-9)])
    if objective == "min_hf_gain":
        obj = 0.5 * (ca.log(num[0] ** 2) - ca.log(den[0] ** 2))
    elif objective == "max_lf_gain":
        axr, axi, ayr, ayi, _, _ = _symbolic_response(structure, z, np.array([omega_lf]))
        obj = -0.5 * (ca.log(axr**2 + axi**2) - ca.log(ayr**2 + ayi**2))
    else:
        assert crossover is not None  # min_crossover: the start's crossover point is given
        wc, p0 = crossover
        axr, axi, ayr, ayi, _, _ = _symbolic_response(structure, z, np.array([wc]))
        obj = 0.5 * (ca.log(axr**2 + axi**2) - ca.log(ayr**2 + ayi**2)) + math.log(abs(p0))
    lo, hi = structure.scaled_bounds()
    if n_f:
        flo, fhi = prefilter.scaled_bounds()
        lo, hi = np.concatenate([lo, flo]), np.concatenate([hi, fhi])
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 400,
        "ipopt.tol": 1e-9,
        "ipopt.constr_viol_tol": 1e-9,
        "ipopt.max_cpu_time": max(1.0, float(time_limit)),
        "ipopt.max_wall_time": max(1.0, float(time_limit)),
        "ipopt.hessian_approximation": "exact",
        "ipopt.mu_init": 1e-4,
        "ipopt.bound_push": 1e-8,
        "ipopt.bound_frac": 1e-8,
    }
    solver = ca.nlpsol("qft", "ipopt", {"x": z, "f": obj, "g": g}, opts)
    sol = solver(x0=np.clip(z0, lo, hi), lbx=lo, ubx=hi, lbg=-np.inf, ubg=ubg)
    stats = solver.stats()
    return (
        np.array(sol["x"]).ravel(),
        int(stats.get("iter_count", 0)),
        str(stats.get("return_status", "")),
    )


def _run_from(
    problem, ds, rows_fn, merit, structure, values: dict, *, deadline: float, passes: int = 4
):
    """IPOPT from one start; rows re-selected until the solution violates none of them."""
    z = structure.to_scaled(values)
    num, den, _, _ = structure.coefficients_scaled(z)
    ev = evaluate_controller(rows_fn, num, den, ds.omega)
    ev_z = z  # the point ``ev`` (and ``ex``) belongs to
    rows, ex = ev.rows, ev.excess
    keep = active_rows(rows, ex, -25.0, 6)
    iters = 0
    crossover = _crossover_point(problem, num, den)
    # closed-loop stability is a lazy constraint: the Routh conditions of every design plant
    # make IPOPT's problem far larger and harder (257 plants: 400 iterations where the rows
    # alone take 60), while only a few plants' loops ever leave the stable set; those get
    # their conditions, and the solve restarts from the last stable point (from the start
    # when that was not stable)
    guarded = np.zeros(0, dtype=int)
    z_stable = z if ds.oracle(num, den) else None
    lazy = 0
    n_pass = 0
    while n_pass < passes:
        left = deadline - time.monotonic()
        if left <= 0.5:
            break
        sub = _sub_oracle(ds.oracle, guarded) if guarded.size else None
        z_new, it, status = solve_nlp(
            structure,
            rows.select(keep),
            ds.omega,
            z,
            problem.objective,
            omega_lf=min(problem.design_frequencies),
            crossover=crossover,
            time_limit=left,
            oracle=sub,
            omega_ref=_omega_ref(problem),
        )
        iters += it
        num, den, _, _ = structure.coefficients_scaled(z_new)
        bad = ds.oracle.unstable(num, den)
        new = np.setdiff1d(bad, guarded)
        if new.size and lazy < LAZY_STABILITY_PASSES:
            lazy += 1
            # the most unstable few: one boundary is usually crossed by all loops at once
            worst = new[np.argsort(-ds.oracle.abscissa(num, den)[new], kind="stable")][:LAZY_PLANTS]
            guarded = np.union1d(guarded, worst)
            z = z if z_stable is None else z_stable
            continue
        if new.size:
            # the lazy passes did not settle it: every design plant's conditions, once
            guarded = np.arange(ds.oracle.n)
            z = z if z_stable is None else z_stable
            continue
        # measured plants have no Routh conditions to add: their Nyquist test only judges
        measured_bad = not bad.size and not ds.oracle(num, den)
        if (bad.size or measured_bad) and z_stable is not None:
            # only guarded (or measured) loops ended unstable: IPOPT stopped on (or past) their
            # boundary, which no re-solve with the same conditions changes; the last stable
            # point is this start's answer
            z = z_stable
            break
        n_pass += 1
        z = z_new
        if not bad.size and not measured_bad:
            z_stable = z
        ev = evaluate_controller(rows_fn, num, den, ds.omega)
        ev_z = z
        rows, ex = ev.rows, ev.excess
        viol = ex > 1e-6
        if not viol.any():
            break
        keep = np.zeros(rows.size, dtype=bool) if keep.size != rows.size else keep
        keep |= active_rows(rows, ex, -25.0, 6) | viol
    num, den, _, _ = structure.coefficients_scaled(z)
    if ev_z is not z:
        # the answer is not the last point evaluated (a lazy pass went back to a stable one)
        ex = evaluate_controller(rows_fn, num, den, ds.omega).excess
    vals = structure.from_scaled(z)
    stable = ds.oracle(num, den)
    m = float(np.max(ex)) if ex.size else -np.inf
    return ScpResult(
        values=vals,
        feasible=m <= 1e-6 and stable,
        max_excess_db=m,
        objective=merit(num, den),
        iterations=iters,
        stable=stable,
        worst_row=int(np.argmax(ex)) if ex.size else -1,
    )


def _crossover_point(problem, num: np.ndarray, den: np.ndarray) -> tuple | None:
    """``(ω_c, P0(jω_c))`` of the nominal loop for the ``min_crossover`` surrogate, else None."""
    if problem.objective != "min_crossover":
        return None
    from .objectives import crossover_frequency

    w = np.logspace(math.log10(problem.check.omega_min), math.log10(problem.check.omega_max), 800)
    p0 = problem.plant.nominal_response(w)
    wc = crossover_frequency(p0 * np.polyval(num, 1j * w) / np.polyval(den, 1j * w), w)
    wc = wc if math.isfinite(wc) else float(w[0])
    return wc, complex(problem.plant.nominal_response(np.array([wc]))[0])


@dataclass(frozen=True)
class JointPolish:
    """A controller and prefilter solved for together, and their worst excess (dB) on the
    design set's rows and the tracking band (feasible when ``<= 0``)."""

    c_values: dict
    f_values: dict
    max_excess_db: float
    stable: bool
    iterations: int

    @property
    def feasible(self) -> bool:
        return self.stable and self.max_excess_db <= 1e-6


#: log points per tracking band at which the joint polish also constrains |F·T|: F is free
#: there, and a band sampled only at the design frequencies would leave it unconstrained
JOINT_BAND_POINTS = 60


def joint_polish(
    problem,
    ds,
    merit,
    c_values: dict,
    f_values: dict,
    *,
    margin_db: float,
    deadline: float,
    passes: int = 4,
) -> JointPolish | None:
    """IPOPT over the controller's and the prefilter's parameters at once (S7 with F free).

    The rows are those of every spec on the design set with F = 1, plus the tracking and
    reference-effort rows on :data:`JOINT_BAND_POINTS` log points of each band; the rows of
    specs that F multiplies get ``ln|F(jω)|²`` (:func:`solve_nlp`).  Started from a
    controller that meets the prefilter-free spread condition and the best prefilter of the
    stated structure for it, when that prefilter misses the window (S8): the two move
    together until |F·T| fits between the bounds.  Rows are re-selected until the solution
    violates none; closed-loop stability of every design plant is checked after each solve
    and, when lost, the most unstable loops get their Routh conditions (S7') and the solve
    repeats, as in the controller's own solve.  The search ends when IPOPT detects that the
    selected rows are locally infeasible.  None when no time is left.
    """
    import copy

    from .formulation import excess_db
    from .prefilter import band_grid
    from .rows import make_row_builder

    st, pf = problem.controller, problem.prefilter
    f_specs = [
        j
        for j, sp in enumerate(problem.specs)
        # the maps through F (tracking bounds, reference effort) constrain the prefilter
        if sp.info.prefilter and sp.form == "bounds"
    ]
    if pf is None or not f_specs:
        return None
    rng = (problem.check.omega_min, problem.check.omega_max)
    w = np.unique(
        np.concatenate(
            [ds.omega] + [band_grid(problem.specs[j], rng, JOINT_BAND_POINTS) for j in f_specs]
        )
    )
    # the design set on the denser grid: same plants, stability oracle and members
    dj = copy.copy(ds)
    dj.omega, dj.P = w, ds.responses(w)
    rows_fn = make_row_builder(problem, dj, margin_db=margin_db, prefilter=np.ones(w.size, complex))
    nc = len(st.free_parameters)

    def evaluate(z: np.ndarray):
        num, den, _, _ = st.coefficients_scaled(z[:nc])
        X, Y = np.polyval(num, 1j * w), np.polyval(den, 1j * w)
        rows = rows_fn(X, Y)
        mask = np.isin(rows.spec, f_specs)
        F = np.abs(pf.frequency_response(w, pf.from_scaled(z[nc:])))
        side = np.where(rows.lower, -1.0, 1.0)
        ex = excess_db(rows, X, Y) + mask * side * 20 * np.log10(np.maximum(F[rows.freq], 1e-300))
        return num, den, rows, mask, ex

    z = np.concatenate([st.to_scaled(c_values), pf.to_scaled(f_values)])
    num, den, rows, mask, ex = evaluate(z)
    keep = active_rows(rows, ex, -25.0, 6)
    iters = 0
    guarded = np.zeros(0, dtype=int)
    for _ in range(passes + LAZY_STABILITY_PASSES):
        left = deadline - time.monotonic()
        if left <= 0.5:
            return None
        sel = rows.select(keep)
        z_new, it, status = solve_nlp(
            st,
            sel,
            w,
            z,
            problem.objective,
            omega_lf=min(problem.design_frequencies),
            crossover=_crossover_point(problem, num, den),
            time_limit=left,
            oracle=_sub_oracle(ds.oracle, guarded) if guarded.size else None,
            omega_ref=_omega_ref(problem),
            prefilter=pf,
            f_rows=mask[keep],
        )
        iters += it
        if status == "Infeasible_Problem_Detected":
            break  # IPOPT's own verdict on these rows: no (C, F) near this start meets them
        num_n, den_n, rows_n, mask_n, ex_n = evaluate(z_new)
        new = np.setdiff1d(ds.oracle.unstable(num_n, den_n), guarded)
        if new.size:
            if guarded.size >= LAZY_STABILITY_PASSES * LAZY_PLANTS:
                break
            # as in the controller's own solve: the few most unstable loops get their Routh
            # conditions (all design plants' at once make the program far larger)
            worst = new[np.argsort(-ds.oracle.abscissa(num_n, den_n)[new], kind="stable")][
                :LAZY_PLANTS
            ]
            guarded = np.union1d(guarded, worst)
            continue
        z, num, den, rows, mask, ex = z_new, num_n, den_n, rows_n, mask_n, ex_n
        if not (ex > 1e-6).any():
            break
        # the worst plants of every group, violated ones among them; not every violated row,
        # which on a hopeless start is nearly all of them
        keep = (keep if keep.size == rows.size else np.zeros(rows.size, bool)) | active_rows(
            rows, ex, -25.0, 6
        )
    stable = bool(ds.oracle(num, den))
    return JointPolish(
        st.from_scaled(z[:nc]),
        pf.from_scaled(z[nc:]),
        float(np.max(ex)) if ex.size else -math.inf,
        stable,
        iters,
    )


#: re-solves with more plants' stability conditions before an unstable result is kept, and
#: how many of the unstable loops each re-solve adds
LAZY_STABILITY_PASSES = 4
LAZY_PLANTS = 8


def _sub_oracle(oracle, plants: np.ndarray):
    """The design plants ``plants`` of ``oracle`` (what :func:`_hurwitz_constraints` reads)."""
    from types import SimpleNamespace

    return SimpleNamespace(n=int(plants.size), num=oracle.num[plants], den=oracle.den[plants])


def _debug_start(x0, res) -> None:
    log.debug(
        "start %s -> %s feasible=%s excess=%.3g obj=%.6g it=%d",
        x0,
        res.values,
        res.feasible,
        res.max_excess_db,
        res.objective,
        res.iterations,
    )


def _omega_ref(problem) -> float:
    w = np.array(problem.design_frequencies)
    return float(np.exp(np.mean(np.log(w))))


def nlp_stage(
    problem,
    ds,
    rows_fn,
    merit,
    *,
    seed: int,
    warm: dict | None,
    deadline: float,
    state,
    n_starts: int = 3,
    convex_start: bool = True,
    restart: bool = True,
):
    """Controller stage with IPOPT multi-start.

    Starts: ``warm`` (the previous exchange round's solution) if given; otherwise the seeded
    loop-shaping heuristics and — with ``convex_start`` — the convex backend's result.  A warm
    start that ends infeasible restarts from the heuristics unless ``restart`` is false (a
    polish of another backend's point, which is kept instead).
    """
    from .stages import better, convex_stage, no_stabilising_start, stage_result
    from .starts import heuristic_starts

    st = problem.controller
    starts: list[dict] = []
    if warm is not None:
        starts.append(dict(warm))
    elif convex_start and st.affine_split() is not None:
        first = convex_stage(
            problem, ds, rows_fn, merit, seed=seed, warm=None, deadline=deadline, state=state
        )
        if first.values is not None:
            starts.append(dict(first.values))
    if warm is None:
        starts += heuristic_starts(
            st,
            st.free_parameters,
            st.representative(),
            ds.omega,
            rows_fn,
            ds.oracle,
            seed=seed,
            merit=merit,
            keep=max(1, n_starts - len(starts)),
            deadline=deadline,
        )
    best = None
    for x0 in starts:
        if time.monotonic() > deadline:
            break
        res = _run_from(problem, ds, rows_fn, merit, st, x0, deadline=deadline)
        _debug_start(x0, res)
        state.iterations += res.iterations
        state.solves += 1
        if best is None or better(res, best):
            best = res
        if warm is not None and res.feasible:
            break  # a warm start that stays feasible is the exchange's continuation
    if warm is not None and restart and (best is None or not best.feasible):
        # the previous solution lost feasibility on the enlarged set: restart from heuristics
        return nlp_stage(
            problem,
            ds,
            rows_fn,
            merit,
            seed=seed,
            warm=None,
            deadline=deadline,
            state=state,
            n_starts=n_starts,
            convex_start=convex_start,
        )
    if best is None:
        if time.monotonic() > deadline:
            raise SolverError("no time left for the nlp stage", tried=["nlp"])
        return no_stabilising_start(ds)
    return stage_result(best, rows_fn, problem, ds)
