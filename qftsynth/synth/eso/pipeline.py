"""The three-stage ESO synthesis: stages (i)–(iii), the exchange rounds and the certificate.

Stage (i) gives the ω0 candidates in increasing order (:mod:`.stage_i`); for each, stage (ii)
fits F_o (:mod:`.stage_ii`) and stage (iii) designs C_o and F on the complete loop and then
tunes everything jointly (:mod:`.stage_iii`).  A candidate is kept only if stages (ii) and
(iii) succeed for it, so "smallest ω0" means the smallest *that leads to a design*.  After
stage (iii) the checker decides; while it fails, its worst frequencies and points around the
current roots of F_o and C_o join the stage grid and stage (iii) repeats from its last point
(at most :data:`MAX_EXCHANGE` rounds).  Every stage's result is recorded in
``Design.parameters``; the design is ``"feasible"`` only if
:func:`qftsynth.check.check_design` passes (Ranka 2016, §3.1.3).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ...check import Certificate, check_design
from ...design import Design, EsoDesign, RationalFunction
from ...errors import InputError, NotFoundError, NotFoundReport, SolverError
from ...eso import ExtendedStateObserver
from ...problem import Problem
from ...progress import progress
from ...status import Status
from .._deadline import Deadline
from ._common import ESO_MARGIN_DB, MAX_STAGE_II_FAILURES, EsoDiagnosis, StageOutcome
from .grids import design_grid, eso_loop_refinement, roots_refinement, spec_band_grid
from .stage_i import omega0_candidates
from .stage_ii import fit_feedforward
from .stage_iii import OuterDesign, _Joint, design_outer

__all__ = [
    "MAX_EXCHANGE",
    "EsoSynthesis",
    "synthesize_eso",
    "run_eso_synthesis",
    "eso_design_and_certificate",
]

MAX_EXCHANGE = 6
"""Exchange rounds (stage (iii) + check) per ω0 candidate."""

METHOD = "three-stage ESO (qftsynth.synth.eso_stages)"
"""The method recorded in the design file (``parameters["synthesis"]["method"]``).

It still names the module the pipeline lived in until it became this package: the bundled
design files carry this text, and a re-synthesis reproduces them byte for byte only with it.
"""


@dataclass(frozen=True)
class EsoSynthesis:
    """A certified ESO design, its certificate and what the stages found.

    Attributes
    ----------
    design : Design
        ``status == "feasible"``, with the certificate; ``parameters`` holds ``omega0``,
        ``b0``, F_o's, C_o's and F's parameters and a summary of every stage.
    certificate : Certificate
        The checker's certificate of ``design``.
    stage_i : StageOutcome
        Stage (i) at its first (smallest) ω0 candidate.
    stage_ii : StageOutcome
        Stage (ii) at the candidate that was certified.
    stage_iii : OuterDesign
        Stage (iii)'s last round (the certified one).
    rounds : int
        Exchange rounds of the certified candidate.
    checks : int
        Checker runs, over every candidate.
    time_limited : bool
        Whether the time limit was reached (the same seed gives the same design only when
        it was not).
    elapsed : float
        Seconds.
    """

    design: Design
    certificate: Certificate
    stage_i: StageOutcome
    stage_ii: StageOutcome
    stage_iii: OuterDesign
    rounds: int
    checks: int
    time_limited: bool
    elapsed: float


def _assemble(
    problem: Problem,
    eso: ExtendedStateObserver,
    fo_vals: Mapping,
    c_vals: Mapping,
    f_vals: Mapping | None,
    params: dict,
) -> Design:
    assert problem.eso is not None and problem.controller is not None
    fo = RationalFunction.from_arrays(*problem.eso.feedforward.rational(fo_vals))
    c = RationalFunction.from_arrays(*problem.controller.rational(c_vals))
    f = (
        RationalFunction.from_arrays(*problem.prefilter.rational(f_vals))
        if problem.prefilter is not None and f_vals is not None
        else None
    )
    return Design(
        problem=problem.name,
        controller=c,
        prefilter=f,
        eso=EsoDesign(eso.order, eso.b0, eso.omega0, fo),
        parameters=params,
        name=f"{problem.name}_synth",
    )


def _check_frequencies(cert: Certificate, limit: int = 4) -> list[float]:
    """The checker's worst frequencies of the violated specs (exchange points).

    Not :func:`qftsynth.synth.exchange.violations`: that one takes the local maxima of each
    excess curve above −0.02 dB and adds plants, this one the ``limit`` largest points above
    −margin/2 and no plants (stage (iii) designs on every plant of the set) — another rule,
    which gives other exchange points and other designs.
    """
    out = []
    for r in cert.specs:
        if r.applicable and not r.met and math.isfinite(r.at_omega):
            out.append(r.at_omega)
        if r.applicable and r.name in cert.curves:
            wc, ex = cert.curves[r.name]
            bad = np.flatnonzero(ex > -ESO_MARGIN_DB / 2)
            if bad.size:
                out += list(wc[bad[np.argsort(-ex[bad])][:limit]])
    return out


def _fail_text(cert: Certificate) -> str:
    bad = [
        f"{r.name} by {r.worst_excess_db:.3g} dB at ω = {r.at_omega:.4g} rad/s"
        for r in cert.specs
        if r.applicable and not r.met
    ]
    if not cert.stable:
        bad.append(f"{cert.unstable_plants} closed loops unstable")
    return "; ".join(bad) or "check failed"


def synthesize_eso(
    problem: Problem,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    max_candidates: int = 3,
    de_maxiter: int = 150,
    n_grid: int = 300,
) -> Design:
    """Three-stage ESO synthesis, certified by the checker: the ``design`` of
    :func:`run_eso_synthesis` (same parameters)."""
    return run_eso_synthesis(
        problem,
        backend=backend,
        seed=seed,
        time_limit=time_limit,
        max_candidates=max_candidates,
        de_maxiter=de_maxiter,
        n_grid=n_grid,
    ).design


def eso_design_and_certificate(problem: Problem, **kwargs) -> tuple[Design, Certificate]:
    """``(design, certificate)`` of :func:`run_eso_synthesis`, for
    ``qftsynth.synth.driver._run_eso``, which reads the pair (it builds the
    :class:`~qftsynth.synth.driver.SynthesisResult`); to be removed when it reads
    :class:`EsoSynthesis`."""
    result = run_eso_synthesis(problem, **kwargs)
    return result.design, result.certificate


def run_eso_synthesis(
    problem: Problem,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    max_candidates: int = 3,
    de_maxiter: int = 150,
    n_grid: int = 300,
    executor=None,
) -> EsoSynthesis:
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
        may try; candidates failing stage (ii) do not count (up to
        :data:`~qftsynth.synth.eso._common.MAX_STAGE_II_FAILURES`).
    de_maxiter : int
        Generations of the differential-evolution feasibility phase of stage (iii).
    n_grid : int
        Log-spaced points of stage (iii)'s initial grid (plus mode refinement).
    executor : Executor, optional
        Passed to :func:`~qftsynth.check.check_design`.

    Returns
    -------
    EsoSynthesis
        The design (``status == "feasible"``), the checker's certificate and the stages'
        results.

    Raises
    ------
    NotFoundError
        With an :class:`~qftsynth.synth.eso.EsoDiagnosis` naming the stage, spec, frequency
        and excess (the staged search proves nothing about infeasibility).
    SolverError
        Out of time, or no candidate passed the checker.
    """
    if problem.eso is None:
        raise InputError("synthesize_eso needs an [eso] table", key="eso")
    if problem.controller is None:
        raise InputError("ESO synthesis needs a [controller] structure (C_o)", key="controller")
    if backend in ("convex", "nlp", "cvxpy"):
        raise InputError(
            "ESO problems are solved by the three-stage pipeline (scipy SLSQP and "
            "differential evolution); --backend applies to plain QFT problems",
            key="solver.backend",
        )
    seed = problem.solver.seed if seed is None else int(seed)
    budget = problem.solver.time_limit if time_limit is None else float(time_limit)
    t_start = time.monotonic()
    deadline = Deadline(t_start + budget)
    e = problem.eso
    cands, st1 = omega0_candidates(problem)
    outer_w0 = design_grid(problem, problem.check.omega_min, problem.check.omega_max, n_grid)
    last_diag: EsoDiagnosis | None = None
    best_fail = None
    rejected: list[str] = []
    checks = 0
    # the smallest feasible ω0 and fallbacks just above it; a candidate that fails stage (ii)
    # (a small fit) does not use up one of the max_candidates that reach stage (iii) — with a
    # b0 range, whole b0 values fail model matching there
    cands = [(float(a), float(b)) for a, b in cands]
    reached_iii = failed_ii = 0
    for w0, b0 in progress(cands, total=len(cands), desc="omega0"):
        if deadline.passed() or reached_iii >= max_candidates or failed_ii >= MAX_STAGE_II_FAILURES:
            break
        eso = ExtendedStateObserver(e.order, b0, w0)
        mm = [sp for sp in e.specs if sp.kind == "model_matching"]
        w2 = None
        if mm:
            ref = eso_loop_refinement(problem, eso)
            w2 = np.unique(np.concatenate([spec_band_grid(problem, sp) for sp in mm] + [ref]))
            w2 = w2[np.any([sp.in_band(w2) for sp in mm], axis=0)]
            w2 = w2[(w2 >= problem.check.omega_min) & (w2 <= problem.check.omega_max)]
        st2 = fit_feedforward(problem, w0, b0, seed=seed, deadline=deadline, w=w2)
        if st2.excess_db > -ESO_MARGIN_DB:
            last_diag = EsoDiagnosis(
                "ii (F_o)",
                st2.spec,
                st2.at_omega,
                st2.excess_db,
                f"omega0 = {w0:.4g}",
                dict(st2.values),
            )
            rejected.append(str(last_diag))
            failed_ii += 1
            continue
        reached_iii += 1
        eso = ExtendedStateObserver(e.order, b0, w0)
        ref = eso_loop_refinement(problem, eso)
        # model matching is tight near the ESO loop's peak: a denser grid in its band keeps the
        # curvature between grid points below the design margin
        dense = [spec_band_grid(problem, sp, 4 * n_grid) for sp in mm]
        w = np.unique(
            np.concatenate([outer_w0, *dense, ref[(ref > outer_w0[0]) & (ref < outer_w0[-1])]])
        )
        warm: list[np.ndarray] = []
        eso_r = eso
        for rnd in range(MAX_EXCHANGE):
            out = design_outer(
                problem,
                eso_r,
                st2.values,
                w,
                seed=seed,
                deadline=deadline,
                warm=warm,
                de_maxiter=de_maxiter,
            )
            cv, fv, ov = out.controller, out.prefilter, out.feedforward
            if not out.met_on_grid:
                last_diag = EsoDiagnosis(
                    "iii (C_o, F)",
                    out.spec,
                    out.at_omega,
                    out.worst_excess_db - ESO_MARGIN_DB,
                    f"omega0 = {eso_r.omega0:.4g}; excess without the "
                    f"{ESO_MARGIN_DB} dB design margin",
                    {**cv, **(fv or {}), **ov},
                )
                rejected.append(str(last_diag))
                break
            eso_f = ExtendedStateObserver(e.order, out.b0, out.omega0)
            params = {
                "omega0": out.omega0,
                "b0": out.b0,
                **{f"Fo.{k}": v for k, v in ov.items()},
                **{f"Co.{k}": v for k, v in cv.items()},
                **{f"F.{k}": v for k, v in (fv or {}).items()},
                "synthesis": {
                    "method": METHOD,
                    "seed": seed,
                    "margin_db": ESO_MARGIN_DB,
                    "objective": problem.objective,
                    "stage_i": {
                        "omega0": w0,
                        "b0": b0,
                        "smallest_feasible_omega0": cands[0][0],
                        "candidates_tried": cands.index((w0, b0)) + 1,
                        "rejected": list(rejected),
                    },
                    "stage_ii": {
                        "values": dict(st2.values),
                        "model_matching_excess_db": st2.excess_db,
                    },
                    "stage_iii": {
                        "exchange_rounds": rnd + 1,
                        "joint_omega0": out.omega0,
                        **({"joint_b0": out.b0} if e.b0[0] < e.b0[1] else {}),
                        "worst_excess_with_margin_db": out.worst_excess_db,
                        "constraint_frequencies": int(w.size),
                    },
                    # wall-clock times stay out of the design file (same seed, same
                    # bytes); a binding time limit is flagged instead
                    "time_limited": bool(deadline.remaining() <= 0),
                },
            }
            design = _assemble(problem, eso_f, ov, cv, fv, params)
            cert = check_design(problem, design, **({"executor": executor} if executor else {}))
            checks += 1
            if cert.passed:
                return EsoSynthesis(
                    design=design.with_certificate(cert.to_json(), Status.FEASIBLE),
                    certificate=cert,
                    stage_i=st1,
                    stage_ii=st2,
                    stage_iii=out,
                    rounds=rnd + 1,
                    checks=checks,
                    time_limited=params["synthesis"]["time_limited"],
                    elapsed=time.monotonic() - t_start,
                )
            best_fail = design.with_certificate(cert.to_json(), "failed")
            extra = _check_frequencies(cert)
            # the notch of F_o moves between rounds: refine around its current roots too
            assert design.eso is not None
            extra = extra + list(
                roots_refinement(
                    [
                        design.eso.feedforward.num,
                        design.eso.feedforward.den,
                        design.controller.num,
                        design.controller.den,
                    ]
                )
            )
            extra = [x for x in extra if w[0] <= x <= w[-1]]
            eso_r = eso_f
            warm = [_Joint(problem, w, ESO_MARGIN_DB, out.b0, out.omega0).join(cv, fv, ov)]
            if not cert.stable:
                last_diag = EsoDiagnosis(
                    "check",
                    "closed-loop stability",
                    math.nan,
                    math.inf,
                    f"{cert.unstable_plants} unstable plants",
                )
            if not extra or rnd == MAX_EXCHANGE - 1:
                rejected.append(
                    f"omega0 = {w0:.4g}: checker failed after {rnd + 1} "
                    f"exchange round(s): {_fail_text(cert)}"
                )
                break
            w = np.unique(np.concatenate([w, extra]))
    if best_fail is not None:
        # a candidate was designed but did not pass the checker: not a proof of infeasibility
        raise SolverError(
            "no candidate passed the checker" + (f" (last: {last_diag})" if last_diag else ""),
            tried=["scipy SLSQP + DE"] + rejected,
            best=best_fail,
        )
    if last_diag is None or deadline.passed():
        raise SolverError(
            "time limit reached in the ESO synthesis",
            tried=["scipy SLSQP + DE"] + rejected,
            best=best_fail,
        )
    raise NotFoundError(
        f"three-stage ESO synthesis found no design: {last_diag}",
        reason=str(last_diag),
        tried=["scipy SLSQP + DE"] + rejected,
        diagnosis=last_diag,
        report=NotFoundReport(
            stopped_by="all omega0 candidates", attempts=1, rounds=0, checks=0, elapsed_s=0.0
        ),
    )
