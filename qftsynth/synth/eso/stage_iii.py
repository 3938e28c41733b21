"""Stage (iii) of the ESO synthesis: C_o and F on the complete loop, then the joint final stage.

The outer specs hold on the complete loop ``L = P·C_total``, ``C_total = H1'·(F_o·C_o + H2)``,
tracking ``r → y = P·H1'·F_o·C_o·F/(1+L)`` (3.19).  They are the shared rows (S1) of
:mod:`qftsynth.synth.formulation` with the ESO loop's coefficients
(:func:`~qftsynth.synth.formulation.eso_loop_rows`, ``D = (1 + P·H1'·H2)·Y + P·H1'·F_o·X``),
evaluated by the same :func:`~qftsynth.synth.formulation.excess_db`; ``disturbance_rms`` is a
smooth quadrature (:meth:`qftsynth.specs.Spec.rms_ratio`).  Every (plant, ω, spec) excess plus
the design margin must be ≤ 0.  F_o is refined jointly from stage (ii)'s value *under the
model-matching constraints* (|T| of the complete loop depends on F_o·C_o, not on C_o alone).

Phase 1 reaches feasibility at stage (i)'s ω0 (SLSQP minimax, then seeded differential
evolution), phase 2 optimises the problem's objective (``min_peak_effort``: max |C_total·S|
by an epigraph variable); then the **joint final stage** repeats phase 2 with ω0 free as well
(with the ESO-sensitivity constraints) — and b0 too when ``[eso] b0`` is a range — so the
stage order is only the initial guess; phase (iii-b) takes the prefilter of smallest |F(j∞)|
(Ranka 2016, §3.1.3).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from ...design import RationalFunction
from ...eso import ExtendedStateObserver, total_controller
from ...problem import EsoSetup, Problem
from ...specs import Spec
from ...structures import Structure
from .._deadline import Deadline
from .._structures import controller_structure
from ..formulation import Rows, concat_rows, eso_loop_rows, excess_db
from ..oracle import StabilityOracle, stability_models
from ._common import ESO_MARGIN_DB, magnitude_db, multistart, spec_excess

__all__ = ["RMS_MARGIN_DB", "OuterDesign", "design_outer"]

RMS_MARGIN_DB = 0.2
"""Design margin of ``disturbance_rms`` (dB of the RMS ratio): the checker integrates on its
own, denser grid, and a quadrature differs by more than a peak value between grids."""


def _stable(
    oracle: StabilityOracle, eso: ExtendedStateObserver, fo: RationalFunction, c: RationalFunction
) -> bool:
    """Whether C_total = H1'·(F_o·C_o + H2) stabilises every design plant's closed loop: a
    cheap pre-screen of the steps of phase 2 and of the joint final stage.

    The engine's :class:`~qftsynth.synth.oracle.StabilityOracle` on C_total's
    coefficients, built on :func:`~qftsynth.synth.oracle.stability_models` (the nominal of
    a disk set, whose robust stability the checker decides; a delay through its Padé
    approximant).  Strictly stable means a relative spectral abscissa below −1e-9.
    """
    ct = total_controller(eso, c.to_control(), fo.to_control())
    num = np.atleast_1d(np.asarray(ct.num[0][0], float))
    den = np.atleast_1d(np.asarray(ct.den[0][0], float))
    return oracle.unstable(num, den).size == 0


def _objective(problem: Problem, c_vals: Mapping) -> float:
    """log of the problem's objective quantity for C_o (min_hf_gain by default)."""
    st = controller_structure(problem)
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
        ct = self.h1p * self.fo * self.X / self.Y + self.h1ph2  # H1'·(F_o·C_o + H2)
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
        if self.problem.eso is None or self.problem.controller is None:
            raise ValueError("stage (iii) needs an [eso] table and a [controller]")

    @property
    def eso_setup(self) -> EsoSetup:
        """The problem's ``[eso]`` table (checked in ``__post_init__``)."""
        return cast(EsoSetup, self.problem.eso)

    @property
    def controller(self) -> Structure:
        """The structure of C_o (checked in ``__post_init__``)."""
        return cast(Structure, self.problem.controller)

    @property
    def structures(self) -> tuple:
        p = self.problem
        return tuple(
            s for s in (p.controller, p.prefilter, self.eso_setup.feedforward) if s is not None
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = [s.scaled_bounds() for s in self.structures]
        lo, hi = np.concatenate([x[0] for x in b]), np.concatenate([x[1] for x in b])
        if self.free_omega0:
            w_lo, w_hi = self.eso_setup.omega0
            lo, hi = np.r_[lo, math.log(w_lo)], np.r_[hi, math.log(w_hi)]
        if self.free_b0:
            # ln |b0|: a range never contains 0 or changes sign (the loader's check)
            b_lo, b_hi = sorted(abs(b) for b in self.eso_setup.b0)
            lo, hi = np.r_[lo, math.log(b_lo)], np.r_[hi, math.log(b_hi)]
        return lo, hi

    def split(self, x: np.ndarray) -> tuple[dict, dict | None, dict]:
        out, i = [], 0
        for s in self.structures:
            n = len(s.free_parameters)
            out.append(s.from_scaled(x[i : i + n]))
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
        return ExtendedStateObserver(self.eso_setup.order, self.b0_of(x), self.omega0_of(x))

    def join(
        self, c: Mapping, f: Mapping | None, fo: Mapping, omega0: float | None = None
    ) -> np.ndarray:
        vals = [c] + ([cast(Mapping, f)] if self.problem.prefilter is not None else []) + [fo]
        x = np.concatenate(
            [
                s.to_scaled({**s.representative(), **v})
                for s, v in zip(self.structures, vals, strict=True)
            ]
        )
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
        return [s for s in self.eso_setup.specs if s.kind in kinds]

    def loop(self, x: np.ndarray) -> _Loop:
        p = self.problem
        P, members = self._fixed
        cv, fv, ov = self.split(x)
        e = self.eso_of(x)
        num, den = self.controller.coefficients(cv)
        s = 1j * self.w
        X, Y = np.polyval(num, s), np.polyval(den, s)
        F = (
            p.prefilter.frequency_response(self.w, cast(dict, fv))
            if p.prefilter is not None
            else None
        )
        fo = self.eso_setup.feedforward.frequency_response(self.w, ov)
        h1p, h1ph2 = e.h1_prime_response(self.w), e.h1_prime_h2_response(self.w)
        parts = [
            eso_loop_rows(
                sp, j, P, self.w, h1p, h1ph2, fo, F, margin_db=self.margin_db, members=members
            )
            for j, sp in enumerate(p.specs)
        ]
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
                assert sp.bound is not None  # the loader's check
                bound = float(sp.bound.magnitude(np.array([1.0]))[0])
                out.append(magnitude_db(ratio / bound) + RMS_MARGIN_DB)
            elif sp.kind == "tracking" and sp.form == "spread" and m.any():
                S = lp.s_and_ctot(P)[0] if S is None else S
                q = P[:, m] * (lp.h1p * lp.fo * lp.X / lp.Y)[None, m] * S[:, m]
                out.append((spec_excess(sp, q, self.w[m]) + self.margin_db).ravel())
            else:
                out.append(np.full(1, -math.inf))
        if self._eso_specs:
            g1 = lp.eso.one_plus_h1_response(self.w)
            es = g1 / (g1 + P * lp.eso.h2_response(self.w))
            Pe = P / (g1 + P * lp.eso.h2_response(self.w))  # (3.9)
            for sp in self._eso_specs:
                m = sp.in_band(self.w)
                q = (Pe * lp.fo[None, :]) if sp.kind == "model_matching" else es
                out.append(
                    (spec_excess(sp, q[:, m], self.w[m]) + self.margin_db).ravel()
                    if m.any()
                    else np.full(1, -math.inf)
                )
        return out

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate(self.parts(x))

    def effort_db(self, x: np.ndarray) -> np.ndarray:
        """20·log10 |C_total·S| on plants × grid (the peak noise-to-command gain's samples)."""
        P, _ = self._fixed
        S, ct = self.loop(x).s_and_ctot(P)
        return magnitude_db(ct[None, :] * S).ravel()

    def names(self) -> list[str]:
        return [s.name or s.kind for s in self.problem.specs] + [
            s.name or s.kind for s in self._eso_specs
        ]

    def worst(self, x: np.ndarray) -> tuple[float, float, str]:
        """The worst excess (with margin), its frequency (nan for an integral) and spec name."""
        P, _ = self._fixed
        lp = self.loop(x)
        specs = list(self.problem.specs) + self._eso_specs
        worst, at, name = -math.inf, math.nan, ""
        for j, (sp, arr) in enumerate(zip(specs, self.parts(x), strict=True)):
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


def _phase1(
    J: _Joint, starts: Sequence[np.ndarray], *, seed: int, deadline: Deadline, maxiter: int
) -> np.ndarray:
    """Feasibility: minimise max g by SLSQP (minimax) from the starts, then, if still
    infeasible, by seeded differential evolution (the |T| ≤ μ landscape of the complete
    loop near the ESO loop's lightly damped poles is very non-convex)."""
    from scipy.optimize import differential_evolution

    lo, hi = J.bounds()
    best = min((np.clip(x, lo, hi) for x in starts), key=lambda x: float(np.max(J.g(x))))
    for x0 in starts[:2]:
        xs = multistart(
            lambda x: x[-1],
            lambda x: x[-1] - J.g(x[:-1]),
            [np.r_[x0, float(np.max(J.g(x0)))]],
            np.r_[lo, -60.0],
            np.r_[hi, 300.0],
            deadline=deadline,
        )
        for x in xs:
            if np.max(J.g(x[:-1])) < np.max(J.g(best)):
                best = x[:-1]
    if np.max(J.g(best)) <= 0 or deadline.passed():
        return best
    pop = 10
    rng = np.random.default_rng(seed)
    init = lo + (hi - lo) * rng.random((pop * lo.size, lo.size))
    init[0] = best
    for i, x in enumerate(starts[:3]):
        init[i + 1] = np.clip(x, lo, hi)

    def stop(xk, convergence=None) -> bool:
        return bool(np.max(J.g(xk)) <= 0) or deadline.passed()

    r = differential_evolution(
        lambda x: float(np.max(J.g(x))),
        list(zip(lo, hi, strict=True)),
        init=init,
        seed=seed,
        maxiter=maxiter,
        tol=1e-10,
        polish=False,
        callback=stop,
    )
    return r.x if np.max(J.g(r.x)) < np.max(J.g(best)) else best


def _optimise(J: _Joint, x0: np.ndarray, *, deadline: Deadline) -> np.ndarray:
    """Phase 2 from a feasible ``x0``: the problem's objective subject to every constraint
    (SLSQP).  ``min_peak_effort`` is the epigraph ``min t s.t. 20·log10|C_total·S| ≤ t`` on
    every plant and grid frequency; the others act on C_o alone (:func:`_objective`)."""
    lo, hi = J.bounds()
    if J.problem.objective == "min_peak_effort":
        t0 = float(np.max(J.effort_db(x0)))
        xs = multistart(
            lambda z: z[-1],
            lambda z: np.r_[-J.g(z[:-1]), z[-1] - J.effort_db(z[:-1])],
            [np.r_[x0, t0]],
            np.r_[lo, -100.0],
            np.r_[hi, max(t0, 0) + 200.0],
            deadline=deadline,
            maxiter=300,
        )
        ok = [z[:-1] for z in xs if np.max(J.g(z[:-1])) <= 1e-9]
        key = lambda z: float(np.max(J.effort_db(z)))  # noqa: E731
        best = min(ok, key=key) if ok else x0
        return best if key(best) < key(x0) else x0
    obj = lambda z: _objective(J.problem, J.split(z)[0])  # noqa: E731
    xs = multistart(obj, lambda z: -J.g(z), [x0], lo, hi, deadline=deadline, maxiter=300)
    ok = [z for z in xs if np.max(J.g(z)) <= 1e-9]
    return min(ok, key=obj) if ok else x0


def _prefilter_min_hf(J: _Joint, x: np.ndarray, *, deadline: Deadline) -> np.ndarray:
    """Stage (iii-b): with C_o, F_o and ω0 fixed, the prefilter F of smallest high-frequency
    gain that keeps every constraint (SLSQP on F's scaled parameters).

    Stage (iii)'s objective does not involve F, so F would otherwise be an arbitrary feasible
    point; the smallest |F(j∞)| passes the least of a reference step's fast edge into the
    (high-gain) loop — the prefilter analogue of the classic min_hf_gain cost."""
    stf = J.problem.prefilter
    assert stf is not None
    nf = len(stf.free_parameters)
    nc = len(J.controller.free_parameters)
    if nf == 0:
        return x
    lo_b, hi_b = J.bounds()

    def full(zf: np.ndarray) -> np.ndarray:
        return np.r_[x[:nc], zf, x[nc + nf :]]

    def obj(zf: np.ndarray) -> float:
        return math.log(stf.hf_gain(stf.from_scaled(zf)) + 1e-300)

    z0 = x[nc : nc + nf]
    xs = multistart(
        obj,
        lambda zf: -J.g(full(zf)),
        [z0],
        lo_b[nc : nc + nf],
        hi_b[nc : nc + nf],
        deadline=deadline,
    )
    ok = [z for z in xs if np.max(J.g(full(z))) <= 1e-9 and obj(z) < obj(z0)]
    return full(min(ok, key=obj)) if ok else x


def _rfs(J: _Joint, x: np.ndarray) -> tuple[RationalFunction, RationalFunction]:
    cv, _, ov = J.split(x)
    return (
        RationalFunction.from_arrays(*J.eso_setup.feedforward.rational(ov)),
        RationalFunction.from_arrays(*J.controller.rational(cv)),
    )


@dataclass(frozen=True)
class OuterDesign:
    """The result of stage (iii) (:func:`design_outer`).

    Attributes
    ----------
    controller, prefilter, feedforward : dict
        Parameter values of C_o, F (None without a ``[prefilter]``) and F_o.
    omega0, b0 : float
        The ESO of the design; they differ from the stage's input only where the joint final
        stage frees them (an ω0 range; a b0 range).
    worst_excess_db : float
        The worst excess on the stage grid *including* the design margin (≤ 0: met on the
        grid); ``inf`` when the closed loop is unstable.
    at_omega : float
        Its frequency (nan for an integral spec or instability).
    spec : str
        The binding spec's label (``"closed-loop stability"`` when unstable).
    """

    controller: dict
    prefilter: dict | None
    feedforward: dict
    omega0: float
    b0: float
    worst_excess_db: float
    at_omega: float
    spec: str

    @property
    def met_on_grid(self) -> bool:
        """Every constraint of the stage grid met with its margin (to solver tolerance)."""
        # written so that a NaN excess passes on to the checker, which decides
        return not self.worst_excess_db > 1e-9


def design_outer(
    problem: Problem,
    eso: ExtendedStateObserver,
    fo_values: Mapping[str, float],
    w: np.ndarray,
    *,
    seed: int = 0,
    margin_db: float = ESO_MARGIN_DB,
    deadline: Deadline | float | None = None,
    warm: Sequence[np.ndarray] = (),
    de_maxiter: int = 150,
    joint: bool = True,
) -> OuterDesign:
    """Stage (iii): C_o and F (and F_o refined within model matching) on the complete loop,
    then the joint final stage (ω0, F_o, C_o and F together) for the objective.

    Phase 1 reaches feasibility at stage (i)'s ω0 (:func:`_phase1`), phase 2 optimises the
    objective (:func:`_optimise`) subject to every (plant, ω, spec) excess + margin ≤ 0 on
    the grid ``w``; with ``joint`` and an ω0 range, phase 2 is repeated with ω0 free from
    that point (the staged result is the initial guess), then (iii-b) takes the prefilter of
    smallest |F(j∞)|.

    Parameters
    ----------
    problem : Problem
        An ESO problem.
    eso : ExtendedStateObserver
        The ESO of stage (i) (the start of the joint final stage).
    fo_values : mapping
        F_o's parameters from stage (ii).
    w : ndarray
        The stage grid (rad/s).
    seed : int
        Seed of the differential evolution.
    margin_db : float
        Design margin (dB) of every constraint.
    deadline : Deadline or float, optional
        When the solver runs stop (a :func:`time.monotonic` value; None for none).
    warm : sequence of ndarray
        Decision vectors of an earlier exchange round, tried first.
    de_maxiter : int
        Generations of the differential evolution.
    joint : bool
        Run the joint final stage (ω0, and b0 with a range, free).

    Returns
    -------
    OuterDesign
    """
    deadline = Deadline.of(deadline)
    stf = problem.prefilter
    J1 = _Joint(problem, np.asarray(w, float), margin_db, eso.b0, eso.omega0)
    e, stc = J1.eso_setup, J1.controller
    oracle = StabilityOracle(stability_models(problem.plant))
    lo, hi = J1.bounds()
    starts = [np.clip(x[: lo.size], lo, hi) for x in warm]
    starts.append(J1.join(stc.representative(), stf.representative() if stf else None, fo_values))
    x1 = _phase1(J1, starts, seed=seed, deadline=deadline, maxiter=de_maxiter)
    J, x = J1, x1
    if np.max(J1.g(x1)) <= 0:
        x = _optimise(J1, x1, deadline=deadline)
        if x is not x1 and not _stable(oracle, eso, *_rfs(J1, x)):
            x = x1  # phase 2 left the stable region: keep the feasible phase-1 point
        if joint and e.omega0[0] < e.omega0[1]:
            J2 = _Joint(problem, J1.w, margin_db, eso.b0, eso.omega0, free_omega0=True)
            xj0 = np.r_[x, math.log(eso.omega0)]
            if np.max(J2.g(xj0)) <= 1e-9:
                xj = _optimise(J2, xj0, deadline=deadline)
                if xj is not xj0 and _stable(oracle, J2.eso_of(xj), *_rfs(J2, xj)):
                    J, x = J2, xj
                else:
                    J, x = J2, xj0
        if joint and e.b0[0] < e.b0[1] and np.max(J.g(x)) <= 1e-9:
            # then b0 joins (a range of b0): b0 and ω0 shape H1' and H2 together.  A second
            # run from the ω0-free result, kept only if it is feasible, stable and better
            J3 = _Joint(
                problem, J1.w, margin_db, eso.b0, J.omega0_of(x), free_omega0=True, free_b0=True
            )
            xb0 = np.r_[x[: lo.size], math.log(J.omega0_of(x)), math.log(abs(eso.b0))]
            xb = _optimise(J3, xb0, deadline=deadline)
            if xb is not xb0 and _stable(oracle, J3.eso_of(xb), *_rfs(J3, xb)):
                J, x = J3, xb
    if stf is not None and np.max(J.g(x)) <= 1e-9:
        x = _prefilter_min_hf(J, x, deadline=deadline)
    cv, fv, ov = J.split(x)
    worst, at, name = J.worst(x)
    if not _stable(oracle, J.eso_of(x), *_rfs(J, x)):
        name, worst = "closed-loop stability", math.inf
    return OuterDesign(cv, fv, ov, J.omega0_of(x), J.b0_of(x), worst, at, name)
