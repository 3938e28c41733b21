"""Three-stage synthesis of an ESO + feed-forward + 2-DOF QFT design (dissertation §3.1.3).

The dissertation shapes all three stages by hand on Nichols charts; here each is a small,
exactly evaluated optimisation and the result is certified by the independent checker on the
*complete* two-degree-of-freedom loop (docs/architecture.md#the-linear-eso):

(i) **ESO bandwidth.**  The smallest ω0 of ``[eso] omega0`` for which the ESO sensitivity
    ``|1/(1 + P·H1'·H2)| ≤ W_t`` (3.13) holds for every plant on a dense, mode-refined grid of
    the spec's band (a 1-D scan on a log grid, then bisection to the feasibility edge, with a
    small design margin).  When ``b0`` is a range, a few log-spaced b0 are scanned as well.
    ω0 candidates are tried in increasing order: a candidate is kept only if stages (ii) and
    (iii) succeed for it, so "smallest ω0" means the smallest *that leads to a design*.
(ii) **Feed-forward F_o** against ``model_matching`` (3.15) (or its spread form (3.16), which
    F_o does not affect): a minimax NLP ``min t s.t. excess(plant, ω) ≤ t`` over the log-scaled
    F_o parameters (scipy SLSQP, multi-start from the problem's ``initial``, the range centre
    and seeded random points).  The design centres |P_e·F_o| in the band.
(iii) **C_o and F** on the outer loop against the top-level specs on the complete loop
    ``L = P·C_total``, ``C_total = H1'·(F_o·C_o + H2)``, tracking ``r → y = P·H1'·F_o·C_o·F/(1+L)``
    (3.19): the outer specs are the shared rows (S1) of :mod:`.formulation` with the ESO
    loop's coefficients (:func:`~qftsynth.synth.formulation.eso_loop_rows`,
    ``D = (1 + P·H1'·H2)·Y + P·H1'·F_o·X``), evaluated by the same
    :func:`~qftsynth.synth.formulation.excess_db`; ``disturbance_rms`` is a smooth quadrature
    (:meth:`qftsynth.specs.Spec.rms_ratio`).  Every (plant, ω, spec) excess plus a design
    margin must be ≤ 0.  F_o is refined jointly from stage (ii)'s value *under the
    model-matching constraints* (|T| of the complete loop depends on F_o·C_o, not on C_o
    alone).  Phase 1 reaches feasibility at stage (i)'s ω0 (SLSQP minimax, then seeded
    differential evolution), phase 2 optimises the problem's objective (``min_peak_effort``:
    max |C_total·S| by an epigraph variable); then the **joint final stage** repeats phase 2
    with ω0 free as well (with the ESO-sensitivity constraints) — and b0 too when ``[eso] b0``
    is a range — so the stage order is only the initial guess; phase (iii-b) takes the
    prefilter of smallest |F(j∞)|.  A closed-loop pole pre-screen and an exchange loop (the
    checker's worst frequencies and points around the current roots of F_o and C_o join the
    grid) follow, until the dense check passes.

Every stage's result and timing is recorded in ``Design.parameters``; the design's status is
``"feasible"`` only if :func:`qftsynth.check.check_design` passes.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..check import check_design, closed_loop_poles, refinement_frequencies, scaled_roots
from ..design import Design, EsoDesign, RationalFunction
from ..errors import InputError, NotFoundError, SolverError
from ..eso import ExtendedStateObserver
from ..problem import Problem
from ..progress import progress
from ..specs import Spec
from ..status import Status
from ..structures import Structure
from .exchange import stability_models
from .formulation import Rows, concat_rows, eso_loop_rows, excess_db

__all__ = ["EsoDiagnosis", "StageOutcome", "synthesize_eso", "omega0_candidates",
           "fit_feedforward", "design_outer", "design_grid", "eso_loop_refinement"]

MARGIN_DB = 0.05
"""Design margin of every stage (dB): the checker's grid is denser than the design grid."""
MAX_EXCHANGE = 6
N_GRID = 500


@dataclass(frozen=True)
class EsoDiagnosis:
    """Why the three-stage synthesis failed: the stage, binding spec, frequency and excess."""

    stage: str
    spec: str
    omega: float
    excess_db: float
    detail: str = ""
    values: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"stage": self.stage, "binding_spec": self.spec, "at_omega": self.omega,
                "excess_db": self.excess_db, "detail": self.detail,
                "best_parameters": dict(self.values)}

    def __str__(self) -> str:
        return (f"stage {self.stage}: {self.spec} exceeds by {self.excess_db:.3g} dB at "
                f"ω = {self.omega:.4g} rad/s" + (f" ({self.detail})" if self.detail else ""))


#: stage-(ii) failures (small F_o fits) tried before the search gives up: with a b0 range the
#: candidates of whole b0 values can fail model matching before one that works
MAX_STAGE_II_FAILURES = 40


@dataclass(frozen=True)
class StageOutcome:
    """Result of one stage: parameter values, worst excess (dB) and where, seconds."""

    values: Mapping[str, float]
    excess_db: float
    at_omega: float
    seconds: float
    spec: str = ""


# --------------------------------------------------------------------------- frequency grids


def _lightly_damped(problem: Problem, zeta_max: float = 0.3) -> np.ndarray:
    """Natural frequencies and damping of the plants' lightly damped poles and zeros."""
    out = []
    if problem.plant.has_rational_members:
        for m in problem.plant.rational_models():
            for poly in (m.den, m.num):
                r = np.roots(poly) if np.size(poly) > 1 else np.zeros(0)
                r = r[(r.imag > 0)]
                wn = np.abs(r)
                z = -r.real / np.maximum(wn, 1e-300)
                keep = np.abs(z) < zeta_max
                out += list(zip(wn[keep], np.maximum(np.abs(z[keep]), 1e-4)))
    return np.array(out).reshape(-1, 2)


def design_grid(problem: Problem, lo: float, hi: float, n: int = N_GRID) -> np.ndarray:
    """Log grid on [lo, hi] plus the design frequencies and points around lightly damped roots
    (±4 half-power bandwidths), where |P| spikes between the points of any log grid."""
    w = [np.logspace(math.log10(lo), math.log10(hi), n), np.array(problem.design_frequencies)]
    for wn, z in _lightly_damped(problem):
        w.append(wn * (1 + z * np.linspace(-4, 4, 17)))
    g = np.unique(np.concatenate(w))
    return g[(g >= lo) & (g <= hi)]


def eso_loop_refinement(problem: Problem, eso: ExtendedStateObserver) -> np.ndarray:
    """Points around the lightly damped closed-loop poles of the ESO loop ``P·H1'·H2`` (the
    poles of P_e, 3.9): near the feasibility edge of stage (i) they sit close to the jω axis,
    and model matching and |T| spike there between the points of any fixed grid."""
    if not problem.plant.has_rational_members:
        return np.zeros(0)
    k = eso.h1_prime_h2()
    num, den = (np.atleast_1d(np.asarray(x[0][0], float)) for x in (k.num, k.den))
    return refinement_frequencies([closed_loop_poles(m, num, den)
                                   for m in problem.plant.rational_models()])


def _roots_refinement(polys: Sequence[np.ndarray]) -> np.ndarray:
    """Points around the lightly damped roots of the given polynomials (F_o's notch, C_o)."""
    return refinement_frequencies([scaled_roots(np.asarray(p, float)) for p in polys])


def _band_grid(problem: Problem, spec: Spec, n: int = N_GRID) -> np.ndarray:
    lo = max(problem.check.omega_min, spec.band[0] if spec.band else 0.0) or problem.check.omega_min
    hi = min(problem.check.omega_max, spec.band[1] if spec.band else math.inf)
    return design_grid(problem, max(lo, problem.check.omega_min), hi, n)


# --------------------------------------------------------------------------- excess helpers


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x) + 1e-300)


def _excess(spec: Spec, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Excess (dB) of ``q`` (plants × freqs) against ``spec``; bounds/spread forms."""
    if spec.kind in ("tracking", "model_matching"):
        lo = spec.lower.magnitude(w) if spec.lower is not None else None
        up = spec.upper.magnitude(w) if spec.upper is not None else None
        if spec.form == "spread":
            mag = np.abs(q)
            return (_db(mag.max(axis=0) / mag.min(axis=0)) - _db(up / lo))[None, :]
        parts = []
        if up is not None:
            parts.append(_db(q) - _db(up)[None, :])
        if lo is not None:
            parts.append(_db(lo)[None, :] - _db(q))
        return np.concatenate(parts, axis=0)
    return _db(q) - _db(spec.bound.magnitude(w))[None, :]


def _worst(ex: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    k = np.unravel_index(int(np.argmax(ex)), ex.shape)
    return float(ex[k]), float(w[k[-1]])


# --------------------------------------------------------------------------- stage (i)


def _eso_sensitivity_excess(P: np.ndarray, w: np.ndarray, eso: ExtendedStateObserver,
                            specs: Sequence[Spec]) -> tuple[float, float]:
    """Worst excess of the eso_sensitivity specs (3.13) over plants and the grid."""
    g1 = eso.one_plus_h1_response(w)
    es = g1 / (g1 + P * eso.h2_response(w))
    worst, at = -math.inf, math.nan
    for s in specs:
        m = s.in_band(w)
        e, a = _worst(_excess(s, es[:, m], w[m]), w[m])
        if e > worst:
            worst, at = e, a
    return worst, at


def omega0_candidates(problem: Problem, *, n_scan: int = 160, margin_db: float = MARGIN_DB
                      ) -> tuple[list[tuple[float, float]], StageOutcome]:
    """Stage (i): ω0 (and b0) meeting the ESO sensitivity bound, in increasing ω0.

    Returns
    -------
    candidates : list of (omega0, b0)
        The smallest feasible ω0 (bisected to the feasibility edge, plus ``margin_db``) first,
        then the next feasible scan points (fallbacks when a later stage fails).
    outcome : StageOutcome
        For the first candidate; ``excess_db`` is the best (smallest) excess found when
        there is no feasible ω0.

    Raises
    ------
    NotFoundError
        No ω0 of the scanned range meets the eso_sensitivity specs (a scan, not a proof).
    """
    t0 = time.monotonic()
    e = problem.eso
    specs = [s for s in e.specs if s.kind == "eso_sensitivity"]
    b0s = [e.b0[0]] if e.b0[0] == e.b0[1] else list(np.geomspace(*e.b0, 5))
    w_lo, w_hi = e.omega0
    if w_lo == w_hi:
        return [(w_lo, b) for b in b0s], StageOutcome({"omega0": w_lo}, math.nan, math.nan,
                                                       time.monotonic() - t0)
    if not specs:
        return [(w_lo, b) for b in b0s], StageOutcome({"omega0": w_lo}, math.nan, math.nan,
                                                       time.monotonic() - t0)
    w = np.unique(np.concatenate([_band_grid(problem, s) for s in specs]))
    P = problem.plant.response(w)
    scan = np.geomspace(w_lo, w_hi, n_scan)

    def excess(w0: float, b0: float) -> tuple[float, float]:
        return _eso_sensitivity_excess(P, w, ExtendedStateObserver(e.order, b0, w0), specs)

    best = (math.inf, math.nan, math.nan)
    cands: list[tuple[float, float, float, float]] = []
    for b0 in b0s:
        prev_bad = None
        for w0 in scan:
            ex, at = excess(w0, b0)
            if ex < best[0]:
                best = (ex, at, w0)
            if ex <= -margin_db:
                edge = w0
                if prev_bad is not None:
                    lo, hi = prev_bad, w0
                    for _ in range(30):   # bisection to the feasibility edge
                        mid = math.sqrt(lo * hi)
                        if excess(mid, b0)[0] <= -margin_db:
                            hi = mid
                        else:
                            lo = mid
                    edge = hi
                cands.append((edge, b0, *excess(edge, b0)))
                prev_bad = None
            else:
                prev_bad = w0
    if not cands:
        # a scan of the range, not a proof: the verdict is "not found"
        diag = EsoDiagnosis("i (omega0)", specs[0].name or "eso_sensitivity", best[1],
                            best[0], f"best omega0 = {best[2]:.4g} rad/s", {"omega0": best[2]})
        raise NotFoundError(
            "stage (i): no ESO bandwidth of the scanned omega0 range meets the ESO "
            f"sensitivity bound ({diag})", reason="no omega0 of the scan meets the ESO "
            "sensitivity bound", tried=[f"{n_scan}-point log scan of omega0 with bisection "
                                        "at every feasibility edge"], diagnosis=diag,
            report={"stopped_by": "the scan", "attempts": 1, "rounds": 0, "checks": 0,
                    "elapsed_s": 0.0})
    cands.sort()
    # keep the bisected edges and a sparse set of later scan points as fallbacks
    out: list[tuple[float, float]] = []
    for c in cands:
        if not out or c[0] > out[-1][0] * 1.08 or c[1] != out[-1][1]:
            out.append((c[0], c[1]))
    first = cands[0]
    return out, StageOutcome({"omega0": first[0], "b0": first[1]}, first[2], first[3],
                             time.monotonic() - t0, specs[0].name or "eso_sensitivity")


# --------------------------------------------------------------------------- NLP helper


class _OutOfTime(Exception):
    """Raised from inside an SLSQP run when the deadline passes (SLSQP has no time limit)."""


def _multistart(fun: Callable, cons: Callable, x0s: Sequence[np.ndarray], lo: np.ndarray,
                hi: np.ndarray, *, deadline: float, maxiter: int = 200):
    """SLSQP from several starts: minimise ``fun(x)`` s.t. ``cons(x) >= 0`` in the box.

    A run that reaches ``deadline`` stops at its last iterate: one SLSQP run with
    finite-difference gradients of a few thousand constraints takes tens of seconds, so the
    budget is checked at every objective evaluation, not only between runs."""
    from scipy.optimize import minimize

    def timed(x):
        if time.monotonic() > deadline:
            raise _OutOfTime
        return fun(x)

    results = []
    for x0 in x0s:
        if time.monotonic() > deadline:
            break
        x0 = np.clip(np.asarray(x0, float), lo, hi)
        last = [x0]
        try:
            r = minimize(timed, x0, method="SLSQP", bounds=list(zip(lo, hi)),
                         constraints=[{"type": "ineq", "fun": cons}],
                         options={"maxiter": maxiter, "ftol": 1e-9},
                         callback=lambda xk: last.__setitem__(0, np.array(xk)))
            x = np.clip(r.x, lo, hi)
        except _OutOfTime:
            x = np.clip(last[0], lo, hi)
        except (ValueError, np.linalg.LinAlgError):
            continue
        results.append(x)
    return results


def _starts(st: Structure, seed: int, n_random: int, extra: Sequence[Mapping] = ()) -> list:
    lo, hi = st.scaled_bounds()
    rng = np.random.default_rng(seed)
    xs = [st.to_scaled({**st.representative(), **x}) for x in extra]
    xs.append(st.to_scaled(st.representative()))
    xs += [lo + (hi - lo) * rng.random(lo.size) for _ in range(n_random)]
    return xs


# --------------------------------------------------------------------------- stage (ii)


def fit_feedforward(problem: Problem, omega0: float, b0: float, *, seed: int = 0,
                    margin_db: float = MARGIN_DB, deadline: float = math.inf,
                    w: np.ndarray | None = None) -> StageOutcome:
    """Stage (ii): F_o parameters minimising the worst model-matching excess (3.15).

    Returns
    -------
    StageOutcome
        ``values`` are F_o's parameters, ``excess_db`` the worst model-matching excess; it is
        ≤ −margin when the stage succeeded.
    """
    t0 = time.monotonic()
    e = problem.eso
    st = e.feedforward
    specs = [s for s in e.specs if s.kind == "model_matching"]
    eso = ExtendedStateObserver(e.order, b0, omega0)
    if w is None:
        w = (np.unique(np.concatenate([_band_grid(problem, s) for s in specs])) if specs
             else np.array(problem.design_frequencies))
    P = problem.plant.response(w)
    Pe = P / (eso.one_plus_h1_response(w) + P * eso.h2_response(w))     # (3.9)
    masks = [s.in_band(w) for s in specs]

    def excesses(z: np.ndarray) -> np.ndarray:
        fo = st.frequency_response(w, st.from_scaled(z))
        q = Pe * fo[None, :]
        return np.concatenate([_excess(s, q[:, m], w[m]).ravel() for s, m in zip(specs, masks)])

    def worst(ex: np.ndarray) -> tuple[float, float]:
        """The worst excess and its frequency (for the diagnosis)."""
        if ex.size == 0:
            return -math.inf, math.nan
        wk = np.concatenate([np.broadcast_to(w[m], _excess(s, Pe[:, m], w[m]).shape).ravel()
                             for s, m in zip(specs, masks)])
        k = int(np.argmax(ex))
        return float(ex[k]), float(wk[k])

    if not specs:
        vals = st.from_scaled(st.to_scaled(st.representative()))
        return StageOutcome(vals, -math.inf, math.nan, time.monotonic() - t0)
    if not st.free_parameters:
        vals = st.from_scaled(st.to_scaled(st.representative()))
        return StageOutcome(vals, *worst(excesses(st.to_scaled(vals))),
                            time.monotonic() - t0, specs[0].name or "model_matching")
    lo, hi = st.scaled_bounds()
    # minimax in (z, t): min t s.t. t − excess ≥ 0
    fun = lambda x: x[-1]  # noqa: E731
    cons = lambda x: x[-1] - excesses(x[:-1])  # noqa: E731
    x0s = [np.r_[x, np.max(excesses(x))] for x in _starts(st, seed, 4, [st.initial])]
    lo_t, hi_t = np.r_[lo, -60.0], np.r_[hi, 60.0]
    xs = _multistart(fun, cons, x0s, lo_t, hi_t, deadline=deadline)
    xs += [x for x in x0s]
    best = min(xs, key=lambda x: float(np.max(excesses(x[:-1]))))
    vals = st.from_scaled(best[:-1])
    return StageOutcome(vals, *worst(excesses(best[:-1])), time.monotonic() - t0,
                        specs[0].name or "model_matching")


# --------------------------------------------------------------------------- stage (iii)

RMS_MARGIN_DB = 0.2
"""Design margin of ``disturbance_rms`` (dB of the RMS ratio): the checker integrates on its
own, denser grid, and a quadrature differs by more than a peak value between grids."""


def _stable(problem: Problem, eso: ExtendedStateObserver, fo: RationalFunction,
            c: RationalFunction) -> bool:
    """Closed-loop poles of every design plant with C_total (a cheap pre-screen; the nominal
    of a disk set, whose robust stability the checker decides)."""
    import control

    from ..eso import total_controller

    ct = control.ss(total_controller(eso, c.to_control(), fo.to_control()))
    for m in stability_models(problem.plant):
        p = m.ss if m.ss is not None else control.ss(control.tf(m.num, m.den))
        cl = control.feedback(p * ct, 1)
        if cl.nstates and np.max(np.linalg.eigvals(cl.A).real) >= 0:
            return False
    return True


def _objective(problem: Problem, c_vals: Mapping) -> float:
    """log of the problem's objective quantity for C_o (min_hf_gain by default)."""
    st = problem.controller
    if problem.objective == "max_lf_gain":
        w = min(problem.design_frequencies)
        return -math.log(abs(st.frequency_response(np.array([w]), c_vals)[0]) + 1e-300)
    return math.log(st.hf_gain(c_vals) + 1e-300)


@dataclass(frozen=True)
class _Loop:
    """The outer loop of one iterate on the stage grid: the ESO, C_o = X/Y, F, F_o and the
    rows of every outer spec (:func:`qftsynth.synth.formulation.eso_loop_rows`)."""

    eso: ExtendedStateObserver
    X: np.ndarray
    Y: np.ndarray
    F: np.ndarray | None
    fo: np.ndarray
    h1p: np.ndarray
    h1ph2: np.ndarray
    rows: Rows

    def s_and_ctot(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S and C_total on plants × grid."""
        ct = self.h1p * self.fo * self.X / self.Y + self.h1ph2      # H1'·(F_o·C_o + H2)
        return 1.0 / (1.0 + P * ct[None, :]), ct


@dataclass(frozen=True, eq=False)
class _Joint:
    """Stage (iii)'s decision vector ``[z_C, z_F, z_Fo, (ln ω0)]`` and its constraints.

    F_o enters stage (iii) starting from stage (ii)'s value and stays inside the
    model-matching-feasible set (its constraints are kept), because the complete loop's
    |T| ≤ μ depends on F_o·C_o, not on C_o alone.  With ``free_omega0`` the ESO bandwidth is
    a variable too (the joint final stage): the ESO-sensitivity constraints (3.13) then join,
    and a larger ω0 can buy a smaller C_o.  The outer specs are the shared rows (S1) of
    :func:`~qftsynth.synth.formulation.eso_loop_rows`; ``disturbance_rms`` is the smooth
    quadrature :meth:`qftsynth.specs.Spec.rms_ratio` on the grid.
    """

    problem: Problem
    w: np.ndarray
    margin_db: float
    b0: float
    omega0: float
    free_omega0: bool = False
    free_b0: bool = False

    def __post_init__(self) -> None:
        if self.free_b0 and not self.free_omega0:
            raise ValueError("b0 is freed in the joint final stage only, with omega0")

    @property
    def structures(self) -> tuple:
        p = self.problem
        return tuple(s for s in (p.controller, p.prefilter, p.eso.feedforward) if s is not None)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = [s.scaled_bounds() for s in self.structures]
        lo, hi = np.concatenate([x[0] for x in b]), np.concatenate([x[1] for x in b])
        if self.free_omega0:
            w_lo, w_hi = self.problem.eso.omega0
            lo, hi = np.r_[lo, math.log(w_lo)], np.r_[hi, math.log(w_hi)]
        if self.free_b0:
            # ln |b0|: a range never contains 0 or changes sign (the loader's check)
            b_lo, b_hi = sorted(abs(b) for b in self.problem.eso.b0)
            lo, hi = np.r_[lo, math.log(b_lo)], np.r_[hi, math.log(b_hi)]
        return lo, hi

    def split(self, x: np.ndarray) -> tuple[dict, dict | None, dict]:
        out, i = [], 0
        for s in self.structures:
            n = len(s.free_parameters)
            out.append(s.from_scaled(x[i:i + n]))
            i += n
        if self.problem.prefilter is None:
            return out[0], None, out[1]
        return out[0], out[1], out[2]

    @property
    def _n_eso(self) -> int:
        """How many ESO parameters close the decision vector: [ln ω0] or [ln ω0, ln b0]."""
        return int(self.free_omega0) + int(self.free_b0)

    def omega0_of(self, x: np.ndarray) -> float:
        return float(math.exp(x[-self._n_eso])) if self.free_omega0 else self.omega0

    def b0_of(self, x: np.ndarray) -> float:
        return float(math.copysign(math.exp(x[-1]), self.b0)) if self.free_b0 else self.b0

    def eso_of(self, x: np.ndarray) -> ExtendedStateObserver:
        return ExtendedStateObserver(self.problem.eso.order, self.b0_of(x), self.omega0_of(x))

    def join(self, c: Mapping, f: Mapping | None, fo: Mapping,
             omega0: float | None = None) -> np.ndarray:
        vals = [c] + ([f] if self.problem.prefilter is not None else []) + [fo]
        x = np.concatenate([s.to_scaled({**s.representative(), **v})
                            for s, v in zip(self.structures, vals)])
        if self.free_omega0:
            x = np.r_[x, math.log(self.omega0 if omega0 is None else omega0)]
        if self.free_b0:
            x = np.r_[x, math.log(abs(self.b0))]
        return x

    @functools.cached_property
    def _fixed(self):
        p = self.problem
        P = p.plant.response(self.w)
        members = p.plant.member_keys
        return P, members if members.size == P.shape[0] else None

    @property
    def _eso_specs(self) -> list[Spec]:
        kinds = ("model_matching", "eso_sensitivity") if self.free_omega0 else ("model_matching",)
        return [s for s in self.problem.eso.specs if s.kind in kinds]

    def loop(self, x: np.ndarray) -> _Loop:
        p = self.problem
        P, members = self._fixed
        cv, fv, ov = self.split(x)
        e = self.eso_of(x)
        num, den = p.controller.coefficients(cv)
        s = 1j * self.w
        X, Y = np.polyval(num, s), np.polyval(den, s)
        F = p.prefilter.frequency_response(self.w, fv) if p.prefilter is not None else None
        fo = p.eso.feedforward.frequency_response(self.w, ov)
        h1p, h1ph2 = e.h1_prime_response(self.w), e.h1_prime_h2_response(self.w)
        parts = [eso_loop_rows(sp, j, P, self.w, h1p, h1ph2, fo, F, margin_db=self.margin_db,
                               members=members) for j, sp in enumerate(p.specs)]
        return _Loop(e, X, Y, F, fo, h1p, h1ph2, concat_rows([r for r in parts if r is not None]))

    def parts(self, x: np.ndarray) -> list[np.ndarray]:
        """Excess + margin per spec (≤ 0: met on the grid): outer specs, then ESO specs."""
        p = self.problem
        P, members = self._fixed
        lp = self.loop(x)
        ex = excess_db(lp.rows, lp.X, lp.Y)
        S = None
        out = []
        for j, sp in enumerate(p.specs):
            sel = ex[lp.rows.spec == j]
            if sel.size:
                out.append(sel)
                continue
            m = sp.in_band(self.w)
            if sp.kind == "disturbance_rms":
                S = lp.s_and_ctot(P)[0] if S is None else S
                ratio = sp.rms_ratio(P, S, self.w, members)[0]
                bound = float(sp.bound.magnitude(np.array([1.0]))[0])
                out.append(_db(ratio / bound) + RMS_MARGIN_DB)
            elif sp.kind == "tracking" and sp.form == "spread" and m.any():
                S = lp.s_and_ctot(P)[0] if S is None else S
                q = P[:, m] * (lp.h1p * lp.fo * lp.X / lp.Y)[None, m] * S[:, m]
                out.append((_excess(sp, q, self.w[m]) + self.margin_db).ravel())
            else:
                out.append(np.full(1, -math.inf))
        if self._eso_specs:
            g1 = lp.eso.one_plus_h1_response(self.w)
            es = g1 / (g1 + P * lp.eso.h2_response(self.w))
            Pe = P / (g1 + P * lp.eso.h2_response(self.w))                        # (3.9)
            for sp in self._eso_specs:
                m = sp.in_band(self.w)
                q = (Pe * lp.fo[None, :]) if sp.kind == "model_matching" else es
                out.append((_excess(sp, q[:, m], self.w[m]) + self.margin_db).ravel()
                           if m.any() else np.full(1, -math.inf))
        return out

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate(self.parts(x))

    def effort_db(self, x: np.ndarray) -> np.ndarray:
        """20·log10 |C_total·S| on plants × grid (the peak noise-to-command gain's samples)."""
        P, _ = self._fixed
        S, ct = self.loop(x).s_and_ctot(P)
        return _db(ct[None, :] * S).ravel()

    def names(self) -> list[str]:
        return [s.name or s.kind for s in self.problem.specs] + [
            s.name or s.kind for s in self._eso_specs]

    def worst(self, x: np.ndarray) -> tuple[float, float, str]:
        """The worst excess (with margin), its frequency (nan for an integral) and spec name."""
        P, _ = self._fixed
        lp = self.loop(x)
        specs = list(self.problem.specs) + self._eso_specs
        worst, at, name = -math.inf, math.nan, ""
        for j, (sp, arr) in enumerate(zip(specs, self.parts(x))):
            if not arr.size or np.max(arr) <= worst:
                continue
            worst, name, k = float(np.max(arr)), sp.label, int(np.argmax(arr))
            sel = lp.rows.freq[lp.rows.spec == j] if j < len(self.problem.specs) else None
            if sel is not None and sel.size == arr.size:
                at = float(self.w[sel[k]])
            elif sp.kind != "disturbance_rms":
                wm = np.tile(self.w[sp.in_band(self.w)], P.shape[0])
                at = float(wm[k]) if wm.size == arr.size else math.nan
            else:
                at = math.nan
        return worst, at, name


def _phase1(J: _Joint, starts: Sequence[np.ndarray], *, seed: int, deadline: float,
            maxiter: int) -> np.ndarray:
    """Feasibility: minimise max g by SLSQP (minimax) from the starts, then, if still
    infeasible, by seeded differential evolution (the |T| ≤ μ landscape of the complete
    loop near the ESO loop's lightly damped poles is very non-convex)."""
    from scipy.optimize import differential_evolution

    lo, hi = J.bounds()
    best = min((np.clip(x, lo, hi) for x in starts), key=lambda x: float(np.max(J.g(x))))
    for x0 in starts[:2]:
        xs = _multistart(lambda x: x[-1], lambda x: x[-1] - J.g(x[:-1]),
                         [np.r_[x0, float(np.max(J.g(x0)))]], np.r_[lo, -60.0],
                         np.r_[hi, 300.0], deadline=deadline)
        for x in xs:
            if np.max(J.g(x[:-1])) < np.max(J.g(best)):
                best = x[:-1]
    if np.max(J.g(best)) <= 0 or time.monotonic() > deadline:
        return best
    pop = 10
    rng = np.random.default_rng(seed)
    init = lo + (hi - lo) * rng.random((pop * lo.size, lo.size))
    init[0] = best
    for i, x in enumerate(starts[:3]):
        init[i + 1] = np.clip(x, lo, hi)

    def stop(xk, convergence=None) -> bool:
        return bool(np.max(J.g(xk)) <= 0) or time.monotonic() > deadline

    r = differential_evolution(lambda x: float(np.max(J.g(x))), list(zip(lo, hi)),
                               init=init, seed=seed, maxiter=maxiter, tol=1e-10,
                               polish=False, callback=stop)
    return r.x if np.max(J.g(r.x)) < np.max(J.g(best)) else best


def _optimise(J: _Joint, x0: np.ndarray, *, deadline: float) -> np.ndarray:
    """Phase 2 from a feasible ``x0``: the problem's objective subject to every constraint
    (SLSQP).  ``min_peak_effort`` is the epigraph ``min t s.t. 20·log10|C_total·S| ≤ t`` on
    every plant and grid frequency; the others act on C_o alone (:func:`_objective`)."""
    lo, hi = J.bounds()
    if J.problem.objective == "min_peak_effort":
        t0 = float(np.max(J.effort_db(x0)))
        xs = _multistart(lambda z: z[-1],
                         lambda z: np.r_[-J.g(z[:-1]), z[-1] - J.effort_db(z[:-1])],
                         [np.r_[x0, t0]], np.r_[lo, -100.0], np.r_[hi, max(t0, 0) + 200.0],
                         deadline=deadline, maxiter=300)
        ok = [z[:-1] for z in xs if np.max(J.g(z[:-1])) <= 1e-9]
        key = lambda z: float(np.max(J.effort_db(z)))  # noqa: E731
        best = min(ok, key=key) if ok else x0
        return best if key(best) < key(x0) else x0
    obj = lambda z: _objective(J.problem, J.split(z)[0])  # noqa: E731
    xs = _multistart(obj, lambda z: -J.g(z), [x0], lo, hi, deadline=deadline, maxiter=300)
    ok = [z for z in xs if np.max(J.g(z)) <= 1e-9]
    return min(ok, key=obj) if ok else x0


def _prefilter_min_hf(J: _Joint, x: np.ndarray, *, deadline: float) -> np.ndarray:
    """Stage (iii-b): with C_o, F_o and ω0 fixed, the prefilter F of smallest high-frequency
    gain that keeps every constraint (SLSQP on F's scaled parameters).

    Stage (iii)'s objective does not involve F, so F would otherwise be an arbitrary feasible
    point; the smallest |F(j∞)| passes the least of a reference step's fast edge into the
    (high-gain) loop — the prefilter analogue of the classic min_hf_gain cost."""
    stf = J.problem.prefilter
    nf = len(stf.free_parameters)
    nc = len(J.problem.controller.free_parameters)
    if nf == 0:
        return x
    lo_b, hi_b = J.bounds()

    def full(zf: np.ndarray) -> np.ndarray:
        return np.r_[x[:nc], zf, x[nc + nf:]]

    def obj(zf: np.ndarray) -> float:
        return math.log(stf.hf_gain(stf.from_scaled(zf)) + 1e-300)

    z0 = x[nc:nc + nf]
    xs = _multistart(obj, lambda zf: -J.g(full(zf)), [z0], lo_b[nc:nc + nf],
                     hi_b[nc:nc + nf], deadline=deadline)
    ok = [z for z in xs if np.max(J.g(full(z))) <= 1e-9 and obj(z) < obj(z0)]
    return full(min(ok, key=obj)) if ok else x


def _rfs(J: _Joint, x: np.ndarray) -> tuple[RationalFunction, RationalFunction]:
    cv, _, ov = J.split(x)
    return (RationalFunction.from_arrays(*J.problem.eso.feedforward.rational(ov)),
            RationalFunction.from_arrays(*J.problem.controller.rational(cv)))


def design_outer(problem: Problem, eso: ExtendedStateObserver, fo_values: Mapping[str, float],
                 w: np.ndarray, *, seed: int = 0, margin_db: float = MARGIN_DB,
                 deadline: float = math.inf, warm: Sequence[np.ndarray] = (),
                 de_maxiter: int = 150, joint: bool = True
                 ) -> tuple[dict, dict | None, dict, float, float, float, str]:
    """Stage (iii): C_o and F (and F_o refined within model matching) on the complete loop,
    then the joint final stage (ω0, F_o, C_o and F together) for the objective.

    Phase 1 reaches feasibility at stage (i)'s ω0 (:func:`_phase1`), phase 2 optimises the
    objective (:func:`_optimise`) subject to every (plant, ω, spec) excess + margin ≤ 0 on
    the grid ``w``; with ``joint`` and an ω0 range, phase 2 is repeated with ω0 free from
    that point (the staged result is the initial guess), then (iii-b) takes the prefilter of
    smallest |F(j∞)|.

    Returns
    -------
    (c_values, f_values, fo_values, omega0, b0, worst_excess_db, at_omega, spec_name)
        ``worst_excess_db`` includes the margin (≤ 0: met on ``w``); ``b0`` differs from
        ``eso.b0`` only when the problem gives b0 a range (freed in the joint final stage).
    """
    e = problem.eso
    stc, stf = problem.controller, problem.prefilter
    J1 = _Joint(problem, np.asarray(w, float), margin_db, eso.b0, eso.omega0)
    lo, hi = J1.bounds()
    starts = [np.clip(x[:lo.size], lo, hi) for x in warm]
    starts.append(J1.join(stc.representative(), stf.representative() if stf else None,
                          fo_values))
    x1 = _phase1(J1, starts, seed=seed, deadline=deadline, maxiter=de_maxiter)
    J, x = J1, x1
    if np.max(J1.g(x1)) <= 0:
        x = _optimise(J1, x1, deadline=deadline)
        if x is not x1 and not _stable(problem, eso, *_rfs(J1, x)):
            x = x1       # phase 2 left the stable region: keep the feasible phase-1 point
        if joint and e.omega0[0] < e.omega0[1]:
            J2 = _Joint(problem, J1.w, margin_db, eso.b0, eso.omega0, free_omega0=True)
            xj0 = np.r_[x, math.log(eso.omega0)]
            if np.max(J2.g(xj0)) <= 1e-9:
                xj = _optimise(J2, xj0, deadline=deadline)
                if xj is not xj0 and _stable(problem, J2.eso_of(xj), *_rfs(J2, xj)):
                    J, x = J2, xj
                else:
                    J, x = J2, xj0
        if joint and e.b0[0] < e.b0[1] and np.max(J.g(x)) <= 1e-9:
            # then b0 joins (a range of b0): b0 and ω0 shape H1' and H2 together.  A second
            # run from the ω0-free result, kept only if it is feasible, stable and better
            J3 = _Joint(problem, J1.w, margin_db, eso.b0, J.omega0_of(x), free_omega0=True,
                        free_b0=True)
            xb0 = np.r_[x[:lo.size], math.log(J.omega0_of(x)), math.log(abs(eso.b0))]
            xb = _optimise(J3, xb0, deadline=deadline)
            if xb is not xb0 and _stable(problem, J3.eso_of(xb), *_rfs(J3, xb)):
                J, x = J3, xb
    if stf is not None and np.max(J.g(x)) <= 1e-9:
        x = _prefilter_min_hf(J, x, deadline=deadline)
    cv, fv, ov = J.split(x)
    worst, at, name = J.worst(x)
    if not _stable(problem, J.eso_of(x), *_rfs(J, x)):
        name, worst = "closed-loop stability", math.inf
    return cv, fv, ov, J.omega0_of(x), J.b0_of(x), worst, at, name


# --------------------------------------------------------------------------- the pipeline


def _assemble(problem: Problem, eso: ExtendedStateObserver, fo_vals: Mapping, c_vals: Mapping,
              f_vals: Mapping | None, params: dict) -> Design:
    fo = RationalFunction.from_arrays(*problem.eso.feedforward.rational(fo_vals))
    c = RationalFunction.from_arrays(*problem.controller.rational(c_vals))
    f = (RationalFunction.from_arrays(*problem.prefilter.rational(f_vals))
         if problem.prefilter is not None and f_vals is not None else None)
    return Design(problem=problem.name, controller=c, prefilter=f,
                  eso=EsoDesign(eso.order, eso.b0, eso.omega0, fo), parameters=params,
                  name=f"{problem.name}_synth")


def _check_frequencies(cert, limit: int = 4) -> list[float]:
    """The checker's worst frequencies of the violated specs (exchange points)."""
    out = []
    for r in cert.specs:
        if r.applicable and not r.met and math.isfinite(r.at_omega):
            out.append(r.at_omega)
        if r.applicable and r.name in cert.curves:
            wc, ex = cert.curves[r.name]
            bad = np.flatnonzero(ex > -MARGIN_DB / 2)
            if bad.size:
                out += list(wc[bad[np.argsort(-ex[bad])][:limit]])
    return out


def _fail_text(cert) -> str:
    bad = [f"{r.name} by {r.worst_excess_db:.3g} dB at ω = {r.at_omega:.4g} rad/s"
           for r in cert.specs if r.applicable and not r.met]
    if not cert.stable:
        bad.append(f"{cert.unstable_plants} closed loops unstable")
    return "; ".join(bad) or "check failed"


def synthesize_eso(problem: Problem, *, backend: str | None = None, seed: int | None = None,
                   time_limit: float | None = None, max_candidates: int = 3,
                   de_maxiter: int = 150, n_grid: int = 300) -> Design:
    """Three-stage ESO synthesis, certified by the checker (see :func:`run_eso_synthesis`)."""
    return run_eso_synthesis(problem, backend=backend, seed=seed, time_limit=time_limit,
                             max_candidates=max_candidates, de_maxiter=de_maxiter,
                             n_grid=n_grid)[0]


def run_eso_synthesis(problem: Problem, *, backend: str | None = None, seed: int | None = None,
                      time_limit: float | None = None, max_candidates: int = 3,
                      de_maxiter: int = 150, n_grid: int = 300, executor=None):
    """Three-stage ESO synthesis (module docstring), certified by the checker.

    Parameters
    ----------
    problem : Problem
        With an ``[eso]`` table, ``[controller]`` (C_o) and optionally ``[prefilter]`` (F).
    backend : str, optional
        Accepted for the ``synthesize`` signature; every stage uses scipy's SLSQP.
    seed : int, optional
        Seed of the random multi-starts (default: the problem's).
    time_limit : float, optional
        Wall-clock budget in seconds (default: the problem's).
    max_candidates : int
        How many ω0 candidates of stage (i) (smallest first) that pass stage (ii) stage (iii)
        may try; candidates failing stage (ii) do not count (up to MAX_STAGE_II_FAILURES).
    de_maxiter : int
        Generations of the differential-evolution feasibility phase of stage (iii).
    n_grid : int
        Log-spaced points of stage (iii)'s initial grid (plus mode refinement).

    Returns
    -------
    (Design, Certificate)
        The design (``status == "feasible"`` with the checker's certificate; ``parameters``
        holds ``omega0, b0``, F_o's, C_o's and F's parameters, per-stage results and timings)
        and the checker's :class:`~qftsynth.check.Certificate` itself.

    Raises
    ------
    NotFoundError
        With an :class:`EsoDiagnosis` naming the stage, spec, frequency and excess (the
        staged search proves nothing about infeasibility).
    SolverError
        Out of time, or no candidate passed the checker.
    """
    if problem.eso is None:
        raise InputError("synthesize_eso needs an [eso] table", key="eso")
    if problem.controller is None:
        raise InputError("ESO synthesis needs a [controller] structure (C_o)", key="controller")
    if backend in ("convex", "nlp", "cvxpy"):
        raise InputError("ESO problems are solved by the three-stage pipeline (scipy SLSQP and "
                         "differential evolution); --backend applies to plain QFT problems",
                         key="solver.backend")
    seed = problem.solver.seed if seed is None else int(seed)
    budget = problem.solver.time_limit if time_limit is None else float(time_limit)
    t_start = time.monotonic()
    deadline = t_start + budget
    e = problem.eso
    cands, st1 = omega0_candidates(problem)
    outer_w0 = design_grid(problem, problem.check.omega_min, problem.check.omega_max, n_grid)
    last_diag: EsoDiagnosis | None = None
    best_fail = None
    rejected: list[str] = []
    # the smallest feasible ω0 and fallbacks just above it; a candidate that fails stage (ii)
    # (a small fit) does not use up one of the max_candidates that reach stage (iii) — with a
    # b0 range, whole b0 values fail model matching there
    cands = [(float(a), float(b)) for a, b in cands]
    reached_iii = failed_ii = 0
    for w0, b0 in progress(cands, total=len(cands), desc="omega0"):
        if (time.monotonic() > deadline or reached_iii >= max_candidates
                or failed_ii >= MAX_STAGE_II_FAILURES):
            break
        eso = ExtendedStateObserver(e.order, b0, w0)
        mm = [sp for sp in e.specs if sp.kind == "model_matching"]
        w2 = None
        if mm:
            ref = eso_loop_refinement(problem, eso)
            w2 = np.unique(np.concatenate([_band_grid(problem, sp) for sp in mm] + [ref]))
            w2 = w2[np.any([sp.in_band(w2) for sp in mm], axis=0)]
            w2 = w2[(w2 >= problem.check.omega_min) & (w2 <= problem.check.omega_max)]
        st2 = fit_feedforward(problem, w0, b0, seed=seed, deadline=deadline, w=w2)
        if st2.excess_db > -MARGIN_DB:
            last_diag = EsoDiagnosis("ii (F_o)", st2.spec, st2.at_omega, st2.excess_db,
                                     f"omega0 = {w0:.4g}", dict(st2.values))
            rejected.append(str(last_diag))
            failed_ii += 1
            continue
        reached_iii += 1
        eso = ExtendedStateObserver(e.order, b0, w0)
        ref = eso_loop_refinement(problem, eso)
        # model matching is tight near the ESO loop's peak: a denser grid in its band keeps the
        # curvature between grid points below the design margin
        dense = [_band_grid(problem, sp, 4 * n_grid) for sp in mm]
        w = np.unique(np.concatenate([outer_w0, *dense,
                                      ref[(ref > outer_w0[0]) & (ref < outer_w0[-1])]]))
        warm: list[np.ndarray] = []
        eso_r = eso
        for rnd in range(MAX_EXCHANGE):
            cv, fv, ov, w0_final, b0_final, worst, at, name = design_outer(
                problem, eso_r, st2.values, w, seed=seed, deadline=deadline, warm=warm,
                de_maxiter=de_maxiter)
            if worst > 1e-9:
                last_diag = EsoDiagnosis("iii (C_o, F)", name, at, worst - MARGIN_DB,
                                         f"omega0 = {eso_r.omega0:.4g}; excess without the "
                                         f"{MARGIN_DB} dB design margin",
                                         {**cv, **(fv or {}), **ov})
                rejected.append(str(last_diag))
                break
            eso_f = ExtendedStateObserver(e.order, b0_final, w0_final)
            params = {"omega0": w0_final, "b0": b0_final,
                      **{f"Fo.{k}": v for k, v in ov.items()},
                      **{f"Co.{k}": v for k, v in cv.items()},
                      **{f"F.{k}": v for k, v in (fv or {}).items()},
                      "synthesis": {
                          "method": "three-stage ESO (qftsynth.synth.eso_stages)",
                          "seed": seed, "margin_db": MARGIN_DB,
                          "objective": problem.objective,
                          "stage_i": {"omega0": w0, "b0": b0,
                                      "smallest_feasible_omega0": cands[0][0],
                                      "candidates_tried": cands.index((w0, b0)) + 1,
                                      "rejected": list(rejected)},
                          "stage_ii": {"values": dict(st2.values),
                                       "model_matching_excess_db": st2.excess_db},
                          "stage_iii": {"exchange_rounds": rnd + 1,
                                        "joint_omega0": w0_final,
                                        **({"joint_b0": b0_final} if e.b0[0] < e.b0[1]
                                           else {}),
                                        "worst_excess_with_margin_db": worst,
                                        "constraint_frequencies": int(w.size)},
                          # wall-clock times stay out of the design file (same seed, same
                          # bytes); a binding time limit is flagged instead
                          "time_limited": bool(time.monotonic() >= deadline)}}
            design = _assemble(problem, eso_f, ov, cv, fv, params)
            cert = check_design(problem, design,
                                **({"executor": executor} if executor else {}))
            if cert.passed:
                return design.with_certificate(cert.to_json(), Status.FEASIBLE), cert
            best_fail = design.with_certificate(cert.to_json(), "failed")
            extra = _check_frequencies(cert)
            # the notch of F_o moves between rounds: refine around its current roots too
            extra = extra + list(_roots_refinement(
                [design.eso.feedforward.num, design.eso.feedforward.den,
                 design.controller.num, design.controller.den]))
            extra = [x for x in extra if w[0] <= x <= w[-1]]
            eso_r = eso_f
            warm = [_Joint(problem, w, MARGIN_DB, b0_final, w0_final).join(cv, fv, ov)]
            if not cert.stable:
                last_diag = EsoDiagnosis("check", "closed-loop stability", math.nan, math.inf,
                                         f"{cert.unstable_plants} unstable plants")
            if not extra or rnd == MAX_EXCHANGE - 1:
                rejected.append(f"omega0 = {w0:.4g}: checker failed after {rnd + 1} "
                                f"exchange round(s): {_fail_text(cert)}")
                break
            w = np.unique(np.concatenate([w, extra]))
    if best_fail is not None:
        # a candidate was designed but did not pass the checker: not a proof of infeasibility
        raise SolverError("no candidate passed the checker"
                          + (f" (last: {last_diag})" if last_diag else ""),
                          tried=["scipy SLSQP + DE"] + rejected, best=best_fail)
    if last_diag is None or time.monotonic() > deadline:
        raise SolverError("time limit reached in the ESO synthesis",
                          tried=["scipy SLSQP + DE"] + rejected, best=best_fail)
    raise NotFoundError(f"three-stage ESO synthesis found no design: {last_diag}",
                        reason=str(last_diag), tried=["scipy SLSQP + DE"] + rejected,
                        diagnosis=last_diag,
                        report={"stopped_by": "all omega0 candidates", "attempts": 1,
                                "rounds": 0, "checks": 0, "elapsed_s": 0.0})
