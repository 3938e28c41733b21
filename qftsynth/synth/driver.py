"""``synthesize``: the whole flow — the multi-start of exchange attempts, the certificate.

:func:`run_synthesis` plans waves of attempts (:mod:`.exchange`), keeps the best certified
design, stops on the quota, a stall, the time limit or the branch-and-bound lower bound, and
finishes with the design's statistics (:class:`SynthesisResult`) — or the honest "not found"
(:class:`~qftsynth.errors.NotFoundError`) or a proof of infeasibility.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..check import Certificate
from ..design import Design
from ..errors import ExchangeReport, InfeasibleError, InputError, NotFoundError, NotFoundReport
from ..parallel import SERIAL, Executor
from ..parsing import BACKENDS
from ..problem import Problem
from ..status import Status
from ._structures import controller_structure
from .backends import ConvexBackend
from .designset import DesignSet
from .exchange import (
    STALL_GAIN,
    Exchange,
    _Attempt,
    _certify_initial,
    _nominal_loop_plant,
    _rejoined,
    _run_wave,
    assemble_design,
)
from .formulation import excess_db
from .objectives import ObjectiveValues, objective_values
from .prefilter import band_grid, fit_prefilter
from .rows import make_row_builder
from .stages import MARGIN_DB, StageResult
from .starts import heuristic_starts

if TYPE_CHECKING:  # imported where the bound is computed, on the first need
    from .lowerbound import LowerBound

__all__ = ["synthesize", "run_synthesis", "SynthesisResult", "StartsSummary", "StageResult"]


def _prefilter_for_bounds(problem: Problem) -> dict | None:
    """The prefilter structure fitted (S9) into the tracking bounds ``T_L <= |F| <= T_U``
    themselves — the prefilter of a loop with ``T = 1`` in the tracking band — or None for
    problems without a prefilter structure or tracking bounds."""
    from .prefilter import TrackingBand

    # the tracking specs with both bounds, each with its two bounds
    bounded = []
    for s in problem.specs:
        if (
            s.kind == "tracking"
            and s.form == "bounds"
            and s.lower is not None
            and s.upper is not None
        ):
            bounded.append((s, s.lower, s.upper))
    if problem.prefilter is None or not bounded:
        return None
    rng = (problem.check.omega_min, problem.check.omega_max)
    w = np.unique(np.concatenate([band_grid(s, rng) for s, _, _ in bounded]))
    lo, hi = np.zeros(w.size), np.full(w.size, np.inf)
    for s, lower, upper in bounded:
        m = s.in_band(w)
        lo = np.where(m, np.maximum(lo, lower.magnitude(w)), lo)
        hi = np.where(m, np.minimum(hi, upper.magnitude(w)), hi)
    keep = (lo > 0) & np.isfinite(hi) & (hi > lo)
    if not keep.any():
        return None
    return fit_prefilter(
        problem.prefilter, TrackingBand(w[keep], lo[keep], hi[keep]), seed=problem.solver.seed
    ).values


#: how the report words :attr:`StartsSummary.stop`
STOP_TEXT = {
    "quota": "stopped with the wanted number of certified attempts",
    "stalled": "stopped when the attempts kept re-finding or failing to beat the best design",
    "time_limit": "stopped by the time limit",
    "bound": "stopped when the branch-and-bound lower bound reached the best design",
    "attempts": "stopped after the largest number of attempts",
    "settled": "stopped when no value of the structure's gain could stabilise the "
    "design set (exact stabilising set of the gain empty)",
    "excluded": "stopped when the branch and bound excluded the structure's whole parameter box",
}


@dataclass(frozen=True)
class StartsSummary:
    """Optimality evidence of a multi-start synthesis: how many attempts ran and ended
    certified, where the best design came from, and the spread of the certified objectives.

    ``best``, ``worst`` and ``spread`` are merit values, lower is better: the natural log of
    the objective's quantity (``min_hf_gain``: ln |C(j∞)|, so a spread of 0.115 is 1 dB), not
    dB (:func:`~qftsynth.synth.objectives.merit_function`).

    Attributes
    ----------
    certified_starts : int
        Attempts that ended with a certified design.
    attempts : int
        Attempts run (escape attempts included).
    escape_attempts : int
        Attempts started away from the incumbent, to leave its basin.
    from_initial : bool
        Whether the problem's ``initial`` point was certified as it is.
    best_from : str
        Where the best design came from (``"search"``, ``"initial"``, ``"escape"``).
    best, worst : float or None
        The best and worst certified merit values (None without a certified attempt).
    spread : float or None
        ``worst - best``.
    rejoined : int
        Certified starts that ended on a design already certified (not checked twice).
    stop : str
        Why the multi-start ended (see the field's comment).
    """

    certified_starts: int
    attempts: int
    escape_attempts: int
    from_initial: bool
    best_from: str
    best: float | None = None
    worst: float | None = None
    #: certified starts that ended on a design already certified (not checked twice)
    rejoined: int = 0
    #: why the multi-start ended: ``"quota"`` (``[solver] starts`` certified attempts),
    #: ``"stalled"`` (:data:`STALL_ATTEMPTS` attempts in a row did not improve on the best
    #: design), ``"bound"`` (the branch-and-bound lower bound is within
    #: :data:`BOUND_GAP_DB` of it), ``"time_limit"`` or ``"attempts"`` (:data:`MAX_ATTEMPTS`)
    stop: str = "attempts"

    @property
    def spread(self) -> float | None:
        """``worst - best`` over the certified attempts (None without one)."""
        return None if self.best is None or self.worst is None else self.worst - self.best

    def to_json(self) -> dict:
        out = {
            "certified_starts": self.certified_starts,
            "attempts": self.attempts,
            "escape_attempts": self.escape_attempts,
            "from_initial": self.from_initial,
            "best_from": self.best_from,
            "rejoined": self.rejoined,
            "stop": self.stop,
        }
        if self.best is not None:
            out.update({"best": self.best, "worst": self.worst, "spread": self.spread})
        return out


@dataclass(frozen=True)
class SynthesisResult:
    """A certified design with its :class:`~qftsynth.check.Certificate` and run statistics.

    One type for plain QFT and ESO problems; the statistics are fields (the design file
    carries a copy under ``parameters["synthesis"]`` for the reader of the file, which code
    does not read back).  ``objectives`` are the design's high-frequency gain,
    low-frequency gain and crossover; ``starts`` the multi-start evidence (None for the ESO
    pipeline, which runs one staged search); ``warnings`` about the objective; ``at_bounds``
    the parameters that ended on a range limit; ``time_limited`` whether the time limit
    stopped the search (same seed, same design holds only when it did not); ``order_search``
    the table of an order search, one row per candidate structure tried.

    Attributes
    ----------
    design : Design
        The certified design (``status == "feasible"``).
    certificate : Certificate
        The checker's certificate of it (also ``design.certificate``).
    elapsed : float
        Wall-clock seconds of the synthesis.
    rounds, iterations, solves, checks : int
        Exchange rounds, solver iterations, cone/NLP solves and checker runs.
    backend : str
        The backend that produced the design (``"convex+nlp"`` for a polished ``auto``).
    log : tuple
        The exchange's round-by-round record.
    objectives : ObjectiveValues or None
        High-frequency gain, low-frequency gain and crossover of the design.
    starts : StartsSummary or None
        The multi-start evidence (None for the ESO pipeline).
    warnings : tuple of str
        About the objective.
    at_bounds : tuple of str
        Parameters that ended on a range limit.
    time_limited : bool
        Whether the time limit stopped the search.
    order_search : tuple of dict
        One row per candidate structure of an order search.
    lower_bound : LowerBound or None
        The branch-and-bound lower bound on the HF gain, when computed.
    """

    design: Design
    certificate: Certificate
    elapsed: float
    rounds: int
    iterations: int
    solves: int
    checks: int
    backend: str
    log: tuple = ()
    objectives: ObjectiveValues | None = None
    starts: StartsSummary | None = None
    warnings: tuple[str, ...] = ()
    at_bounds: tuple[str, ...] = ()
    time_limited: bool = False
    order_search: tuple[dict, ...] = ()
    #: branch-and-bound lower bound on the HF gain (:class:`~qftsynth.synth.lowerbound.
    #: LowerBound`): no design of the structure below it; None when not computed
    lower_bound: LowerBound | None = None

    @property
    def hf_gain_db(self) -> float:
        """20·log10 of the controller's high-frequency gain (the ``min_hf_gain`` cost)."""
        assert self.objectives is not None
        return self.objectives.hf_gain_db


def synthesize(
    problem: Problem,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    executor: Executor = SERIAL,
    extra=None,
) -> Design:
    """Synthesise a controller (and prefilter) certified by the checker.

    :func:`run_synthesis` with its run statistics left out; the outcomes and the search are
    described there.

    Parameters
    ----------
    problem : Problem
        A problem with a ``[controller]`` structure.
    backend : {"auto", "convex", "nlp", "cvxpy"} or Backend, optional
        Default: the problem's ``[solver] backend`` (:func:`run_synthesis`).
    seed : int, optional
        Seed of the multi-starts (default: the problem's); same seed ⇒ same design.
    time_limit : float, optional
        Wall-clock budget in seconds (default: the problem's ``[solver] time_limit``).
    executor : Executor
        Where the checker's plant blocks run; the design is the same whichever is used.
    extra : callable, optional
        User convex terms for the cvxpy backend (:func:`run_synthesis`).

    Returns
    -------
    Design
        ``status == "feasible"``, ``certificate`` set (the checker passed).

    Raises
    ------
    InfeasibleError
        With a proof that no controller meets the specs.
    NotFoundError
        No certified design and no proof: its ``report`` says what was tried and why the
        search stopped.
    InputError
        Bad input (the key names the culprit).
    """
    return run_synthesis(
        problem, backend=backend, seed=seed, time_limit=time_limit, executor=executor, extra=extra
    ).design


def run_synthesis(
    problem: Problem,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    nlp_convex_start: bool = True,
    executor: Executor = SERIAL,
    extra=None,
) -> SynthesisResult:
    """Synthesise a controller (and prefilter) certified by the checker.

    The search has three possible outcomes, each meaning what it says:

    * **feasible** — the returned design passed the independent checker;
    * **infeasible** (:class:`~qftsynth.errors.InfeasibleError`) — only with a proof that no
      controller of any structure meets the specs (an empty bound set,
      :mod:`qftsynth.synth.proof`), which :func:`~qftsynth.synth.proof.verify_proof` re-checks;
    * **not found** (:class:`~qftsynth.errors.NotFoundError`) — anything else: the reason,
      what was tried, and the best candidate.

    Every start is stabilising (:mod:`.stabilize`); attempt ``a`` runs the exchange loop from
    the starts of seed ``seed + a`` on the design set the earlier attempts enlarged, until
    ``[solver] starts`` attempts have ended certified or the budget is spent.  A certified
    ``initial`` point, and every certified design met, is kept: the answer is the best
    certified design seen.

    Parameters
    ----------
    problem : Problem
    backend : {"auto", "convex", "nlp", "cvxpy"} or Backend, optional
        Default: the problem's ``[solver] backend``.  ``auto`` runs the convex backend and
        polishes with the NLP backend when the structure is not affine in its coefficients;
        ``cvxpy`` runs the convex backend's steps posed with cvxpy and solved by
        ``[solver] conic`` (:mod:`.cvxpy_backend`; no NLP polish);
        any :class:`~qftsynth.synth.stages.Backend` (e.g. a benchmark's global optimiser)
        replaces the controller stage.
    seed : int, optional
        Seed of the multi-starts (default: the problem's); same seed ⇒ same design.
    time_limit : float, optional
        Wall-clock budget in seconds.
    nlp_convex_start : bool
        Whether the NLP backend's multi-start includes the convex backend's result (default)
        or only the seeded loop-shaping heuristics.
    executor : Executor
        Where the checker's plant blocks run (serial, joblib workers, dask); the design is
        identical whichever is used.
    extra : callable, optional
        User convex terms: ``extra(c)`` of the controller's coefficient variables ``c``
        (:class:`~qftsynth.synth.cvxpy_backend.Coefficients`) returning constraints and an
        objective term (:mod:`.cvxpy_backend` has helpers).  Needs the cvxpy backend: with
        ``backend`` unset and the problem's ``auto``, the backend switches to ``cvxpy``;
        another backend is an input error.  Plain continuous-time problems with a stated
        controller structure only.  With a parallel ``executor`` ``extra`` must be picklable.

    Returns
    -------
    SynthesisResult
        ``design.status == "feasible"`` and ``design.certificate`` set (the checker passed).

    Raises
    ------
    InfeasibleError
        With an :class:`~qftsynth.synth.proof.InfeasibilityProof`.
    NotFoundError
        No certified design and no proof: reason, what was tried, best candidate.
    InputError
        Bad input; with key ``extra`` for unusable extra terms (not DCP, not picklable for
        parallel workers, with another backend), ``solver.conic`` for an unusable solver.
    """
    if time_limit is not None and (
        isinstance(time_limit, bool)
        or not isinstance(time_limit, (int, float))
        or math.isnan(time_limit)
    ):
        # nan compares false with every deadline: the search would "stop" at once and report
        # a reason of its own that is not the truth.  (A budget at or below 0 is a budget
        # used up — callers that share one pass what is left — and ends the search at once.)
        raise InputError(f"must be a number of seconds, not {time_limit!r}", key="time_limit")
    if extra is not None:
        _refuse_extra(problem, backend, executor, extra)
    if getattr(problem, "sampling", None) is not None:
        # sampled-data: the same engine on the w-plane problem, certified on the sampled loop
        from .sampled import run_sampled

        return run_sampled(
            problem,
            run_synthesis,
            backend=backend,
            seed=seed,
            time_limit=time_limit,
            nlp_convex_start=nlp_convex_start,
            executor=executor,
        )
    if problem.controller is None and getattr(problem, "order_search", None) is not None:
        from .orders import run_order_search

        return run_order_search(
            problem,
            run_synthesis,
            backend=backend,
            seed=seed,
            time_limit=time_limit,
            executor=executor,
            nlp_convex_start=nlp_convex_start,
        )
    controller_structure(problem)  # the InputError of a problem without one
    if problem.eso is not None:
        return _run_eso(
            problem, backend=backend, seed=seed, time_limit=time_limit, executor=executor
        )
    for i, spec in enumerate(problem.specs):
        if (
            spec.kind == "disturbance_step"
            and not problem.plant.has_rational_members
            and problem.plant.kind != "disk"
        ):
            # the checker simulates rational members only: on measured data the spec can
            # never be certified, so a search for it would only run out of time
            raise InputError(
                "disturbance_step is checked by simulating rational members; "
                f"a {problem.plant.kind} plant set has none, so no design could "
                "be certified (`qftsynth check` reports it not verified)",
                key=f"spec[{i}].kind",
            )
        if spec.kind == "disturbance_rms":
            # an integral over frequency is no row (S1): refuse rather than ignore it
            raise InputError(
                "disturbance_rms is synthesised by the ESO pipeline only; on a "
                "plain loop `qftsynth check` verifies it",
                key=f"spec[{i}].kind",
            )
    backend = backend or problem.solver.backend
    if extra is not None and backend == "auto":
        backend = "cvxpy"  # the extra terms need the cvxpy model (documented)
    if isinstance(backend, str) and backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}", key="solver.backend")
    cone = _cone_step(problem, backend, extra)
    seed = problem.solver.seed if seed is None else int(seed)
    budget = problem.solver.time_limit if time_limit is None else float(time_limit)
    run = Exchange.begin(
        problem,
        backend=backend,
        budget=budget,
        executor=executor,
        nlp_convex_start=nlp_convex_start,
        cone=cone,
    )
    incumbent = _certify_initial(run)
    attempts: list[_Attempt] = []
    proof_tried = False
    wanted = problem.solver.starts
    bounds_F: list = []  # the bounds-fitted prefilter, computed once when first needed
    escapes: list[dict] = []  # starts moved off the range limits of certified points
    stop = "attempts"  # why the multi-start ended (StartsSummary.stop)
    bound = None  # the branch-and-bound lower bound, once a design is in hand
    early_bound = None  # the same without a design, after the first failed attempt
    stalled = 0  # attempts in a row that did not improve on the incumbent
    a = 0
    while a < MAX_ATTEMPTS:
        quota_met = sum(x.certified for x in attempts) >= wanted
        # once the quota is met, the one start left: the incumbent moved off its range limits
        escape = _escape_base(run, incumbent, escapes) if quota_met else None
        if quota_met and escape is None:
            stop = "quota"
            break
        if stalled >= STALL_ATTEMPTS:
            # the attempts keep re-finding the incumbent or failing where it succeeded: more
            # seeds of the same heuristics are not evidence of anything better
            stop = "stalled"
            break
        if run.out_of_time(have_design=incumbent is not None):
            stop = "time_limit"
            break
        # a wave of attempts, each planned from what is known before the wave: they do not
        # depend on one another, so they may run side by side on the workers, and the wave
        # is the same whatever the number of workers
        size = (
            1
            if quota_met
            else min(WAVE, wanted - sum(x.certified for x in attempts), MAX_ATTEMPTS - a)
        )
        known = [x for x in [incumbent, *attempts] if x is not None and x.certified]
        plans = []
        for k in range(a, a + size):
            warm = incumbent.values if (incumbent is not None and k == 0) else None
            if escape is not None:
                # the quota of certified attempts is met; a best point on a range limit is
                # often a degenerate basin (a pole pushed out of the band): one more attempt
                # from inside
                warm = _escape_start(run, escape, escapes, seed=seed + k)
            # two-degree-of-freedom problems: while nothing is certified, every other attempt
            # after the first wave designs C for a prefilter fitted to the tracking bounds
            # themselves, so that C keeps the room the prefilter structure needs (fitting F
            # after the cheapest C can leave it none); once a design is certified, that room
            # exists and the quota's attempts are plain.  The first wave is plain: the
            # alternate is a fallback, and beside a plain attempt that certifies it would
            # only run to a design of its own that the plain one usually beats
            alternate = k >= WAVE and k % 2 == 0 and incumbent is None
            if alternate and not bounds_F:
                bounds_F.append(_prefilter_for_bounds(problem))
            plans.append(
                dict(
                    seed=seed + k,
                    warm=warm,
                    fixed_F=bounds_F[0] if alternate else None,
                    have_design=incumbent is not None,
                    known=known,
                )
            )
        a += size
        early: dict = {}

        def bound_early(first: _Attempt, incumbent=incumbent, bound=bound, early=early) -> None:
            # the bound is aimed at the first certified attempt that becomes the incumbent
            # (below): for the wave's first attempt it is known now, and it needs nothing
            # from the others, so it is computed while they run
            if (
                bound is None
                and first.certified
                and (incumbent is None or first.objective < incumbent.objective - 1e-12)
            ):
                early[first.seed] = _lower_bound(run, first)

        wave = _run_wave(run, plans, on_first=bound_early)
        for i, (plan, att) in enumerate(zip(plans, wave, strict=True)):
            if escapes and plan["warm"] is escapes[-1]:
                wave[i] = att = replace(att, source="escape")
            if (
                att.certified
                and not att.rejoined
                and att.values is not None
                and _rejoined(
                    controller_structure(problem), att.values, [x for x in wave[:i] if x.certified]
                )
            ):
                # the optimum an earlier attempt of its wave certified, found again (and,
                # the two being side by side, checked again)
                wave[i] = replace(att, rejoined=True)
        # every attempt the wave ran is counted, also those after one that ends the search
        attempts.extend(wave)
        done = False
        for att in wave:
            if incumbent is not None:
                improves = att.certified and att.objective < incumbent.objective - STALL_GAIN
                stalled = 0 if improves else stalled + 1
            if att.certified and (incumbent is None or att.objective < incumbent.objective - 1e-12):
                incumbent = att
                if bound is None:
                    bound = early[att.seed] if att.seed in early else _lower_bound(run, incumbent)
                if bound is not None and bound.value_db >= _hf_db(incumbent) - BOUND_GAP_DB:
                    # no design of this structure is more than the tolerance better: proved
                    stop, done = "bound", True
                    break
            if incumbent is None and not proof_tried and not any(x.certified for x in wave):
                # the first attempt failed (and none of its wave succeeded): a
                # structure-free proof, if there is one, settles it
                proof_tried = True
                _raise_if_proved(problem)
                # ... and a proof for this structure ends the search: the branch and bound
                # that excludes its whole parameter box leaves no attempt anything to find
                early_bound = _lower_bound(run, None)
                if early_bound is not None and early_bound.excludes_structure:
                    stop, done = "excluded", True
                    break
            if att.settled:
                stop, done = "settled", True
                break
        if done:
            break
    if incumbent is None:
        if not proof_tried:
            _raise_if_proved(problem)
        raise _not_found(run, attempts, budget, early_bound)
    return _finish(run, incumbent, attempts, seed, stop, bound)


#: the multi-start stops (``stop = "bound"``) once the lower bound is within this of the best
#: certified HF gain
BOUND_GAP_DB = 0.05


def _hf_db(att: _Attempt) -> float:
    """The attempt's HF gain in dB (its merit is ln |b_m/a_n| under ``min_hf_gain``)."""
    return 20.0 * att.objective / math.log(10.0)


def _lower_bound(run: Exchange, incumbent: _Attempt | None):
    """The branch-and-bound lower bound on the HF gain (:mod:`.lowerbound`) within a share
    of the budget, aimed at the incumbent's HF gain; None when the structure or objective is
    not bounded or no time is left."""
    from .lowerbound import hf_gain_lower_bound

    if time.monotonic() >= run.deadline:
        return None
    target = None if incumbent is None else _hf_db(incumbent)
    # the budget is a number of boxes, not seconds, so that the same seed gives the same
    # design file; only the run's own time limit can cut it short (and is then recorded)
    bound = hf_gain_lower_bound(
        run.problem,
        target_db=target,
        tolerance_db=BOUND_GAP_DB,
        max_boxes=BOUND_BOXES,
        deadline=run.deadline,
    )
    if time.monotonic() >= run.deadline:
        run.state.clock_stopped = True
    return bound


#: boxes the branch and bound examines at most (about 1–3 s on the bundled problems)
BOUND_BOXES = 3000


#: attempts in a row, after a certified design is in hand, that may fail or end no better
#: than it before the multi-start stops (``stop = "stalled"``); an improvement is a merit
#: gain of more than STALL_GAIN (natural-log units: 0.001 is 0.009 dB of HF gain)
STALL_ATTEMPTS = 3


#: attempts started off a range limit of the incumbent (after the certified quota is met)
MAX_ESCAPES = 1


def _escape_base(run: Exchange, incumbent: _Attempt | None, escapes: list) -> dict | None:
    """The incumbent with its range-limited parameters moved a third of their (scaled) range
    inward; None when there is nothing (more) to try."""
    if incumbent is None or incumbent.values is None or len(escapes) >= MAX_ESCAPES:
        return None
    return moved_off_limits(
        controller_structure(run.problem), incumbent.values, (len(escapes) + 1) / 3
    )


def _escape_start(run: Exchange, base: dict, escapes: list, *, seed: int) -> dict:
    """The escape base ``base`` (:func:`_escape_base`) with its gain re-scanned."""
    st = controller_structure(run.problem)
    rows_fn = make_row_builder(run.problem, run.ds, margin_db=MARGIN_DB)
    starts = heuristic_starts(
        st,
        st.free_parameters,
        base,
        run.ds.omega,
        rows_fn,
        run.ds.oracle,
        seed=seed,
        n_random=0,
        keep=1,
        merit=run.merit,
        deadline=run.stage_deadline,
    )
    escapes.append(starts[0] if starts else base)
    return escapes[-1]


def moved_off_limits(structure, values: dict, fraction: float) -> dict | None:
    """``values`` with every free parameter that sits on a limit of its range moved
    ``fraction`` of the (scaled: logarithmic for positive ranges) range inward; None when no
    parameter is on a limit."""
    lo, hi = structure.scaled_bounds()
    z = structure.to_scaled(values)
    tol = 1e-3 * np.maximum(1.0, hi - lo)
    at_lo, at_hi = z - lo <= tol, hi - z <= tol
    if not (at_lo | at_hi).any():
        return None
    z = np.where(at_lo, lo + (hi - lo) * fraction, z)
    z = np.where(at_hi, hi - (hi - lo) * fraction, z)
    return structure.from_scaled(z, values)


def _raise_if_proved(problem: Problem) -> None:
    """Raise :class:`InfeasibleError` with a proof when the bound set is empty somewhere."""
    from .proof import prove_infeasible

    proof = prove_infeasible(problem)
    if proof is not None:
        raise InfeasibleError(f"infeasible: {proof.statement()}", proof)


MAX_ATTEMPTS = 64


#: attempts per wave: planned together from the state before the wave, run side by side when
#: there are workers, merged in order (a constant, so that the design does not depend on the
#: number of workers)
WAVE = 2


def _refuse_extra(problem: Problem, backend, executor: Executor, extra) -> None:
    """Input errors (key ``extra``) for extra terms the run cannot honour."""
    if not callable(extra):
        raise InputError(
            f"must be a function of the coefficient variables, got {type(extra).__name__}",
            key="extra",
        )
    chosen = backend or problem.solver.backend
    if chosen not in ("auto", "cvxpy"):
        name = chosen if isinstance(chosen, str) else getattr(chosen, "name", "custom")
        raise InputError(
            f"extra convex terms need the cvxpy backend, not {name!r} (leave "
            "backend unset or pass backend='cvxpy')",
            key="extra",
        )
    if (
        problem.controller is None
        or getattr(problem, "sampling", None) is not None
        or problem.eso is not None
    ):
        # the terms are on one stated structure's continuous-time coefficients: an order
        # search, a w-plane design and the ESO pipeline have others
        raise InputError(
            "extra convex terms apply to a plain continuous-time loop with a "
            "stated [controller] structure (not an order search, a sampled-data "
            "problem or [eso])",
            key="extra",
        )
    if not executor.is_serial:
        # the convex stage's grid points run on the workers with the terms: they travel
        # by cloudpickle (what joblib's loky and dask send tasks with), else by pickle
        try:
            import cloudpickle as pickler
        except ImportError:  # pragma: no cover - loky and dask bring it
            import pickle as pickler
        try:
            pickler.loads(pickler.dumps(extra))
        except Exception as err:  # noqa: BLE001 - whatever pickling raises, the answer is no
            raise InputError(
                f"cannot be sent to parallel workers ({type(err).__name__}: "
                f"{err}); use a module-level function or run with one worker",
                key="extra",
            ) from None


def _cone_step(problem: Problem, backend, extra):
    """The convex stage's cone step of ``backend``: None (the direct clarabel path) except for
    ``cvxpy``, whose :class:`~.cvxpy_backend.CvxpyStep` is checked here — the solver and the
    user's terms — before any work."""
    if backend != "cvxpy":
        return None
    from ..conic_solvers import check_conic
    from .cvxpy_backend import CvxpyStep

    try:
        solver = check_conic(problem.solver.conic)
    except InputError as err:
        raise err.located(key_prefix="solver") from None
    step = CvxpyStep(solver=solver, extra=extra)
    if extra is not None:
        step.validate(problem.controller)
    return step


def _finish(
    run: Exchange, best: _Attempt, attempts: list, seed: int, stop: str = "attempts", bound=None
) -> SynthesisResult:
    """The best certified design, with its run statistics and optimality evidence."""
    # a certified attempt has its point, design and certificate
    assert best.values is not None and best.design is not None and best.cert is not None
    problem, state, ds = run.problem, run.state, run.ds
    opts = problem.check
    orange = (opts.omega_min, opts.omega_max)
    objs = objective_values(
        best.design.controller.num,
        best.design.controller.den,
        _nominal_loop_plant(problem),
        min(problem.design_frequencies),
        orange,
    )
    certified = [a for a in attempts if a.certified]
    values = [a.objective for a in certified] + (
        [best.objective] if best.source == "initial" else []
    )
    starts = StartsSummary(
        len(certified),
        len(attempts),
        sum(a.source == "escape" for a in attempts),
        best.source == "initial",
        best.source,
        float(min(values)) if values else None,
        float(max(values)) if values else None,
        sum(a.rejoined for a in attempts),
        stop,
    )
    used = run.backend if isinstance(run.backend, str) else getattr(run.backend, "name", "custom")
    if isinstance(run.stage_backend, ConvexBackend) and run.stage_backend.polish:
        used = "convex+nlp"
    if run.cone is not None:
        used = run.cone.name  # cvxpy/CLARABEL, cvxpy/SCS, ...
    at_bounds = tuple(_at_bounds(problem, best.values, best.f_values))
    warnings = tuple(objective_warnings(problem, ds)) + _prefilter_warnings(
        problem, best.f_values, at_bounds
    )
    # a binding time limit can change the design: same seed, same design holds only when
    # this is false
    limited = bool(state.clock_stopped or time.monotonic() >= run.deadline)
    meta = {
        "synthesis": {
            "backend": used,
            "seed": seed,
            "rounds": state.rounds,
            "iterations": state.iterations,
            "solves": state.solves,
            "objective": problem.objective,
            "objectives": objs.to_json(),
            "margin_db": best.margin,
            "constraint_frequencies": int(ds.omega.size),
            "constraint_plants": ds.n_plants,
            "at_bounds": list(at_bounds),
            "starts": starts.to_json(),
            "warnings": list(warnings),
            "time_limited": limited,
        }
    }
    if bound is not None:
        # no finite bound, no gap (JSON has no infinity)
        gap = objs.hf_gain_db - bound.value_db
        meta["synthesis"]["lower_bound"] = {
            **bound.to_json(),
            "gap_db": gap if math.isfinite(gap) else None,
        }
    design = assemble_design(problem, best.values, best.f_values, meta)
    design = design.with_certificate(best.cert.to_json(), Status.FEASIBLE)
    return SynthesisResult(
        design,
        best.cert,
        state.elapsed(),
        state.rounds,
        state.iterations,
        state.solves,
        state.checks,
        used,
        tuple(state.log),
        objectives=objs,
        starts=starts,
        warnings=warnings,
        at_bounds=at_bounds,
        time_limited=limited,
        lower_bound=bound,
    )


#: a prefilter whose |F| stays this close to 1 (dB) over the checked range does nothing
UNITY_PREFILTER_DB = 0.1


def _prefilter_warnings(
    problem: Problem, f_values: dict | None, at_bounds: Sequence[str]
) -> tuple[str, ...]:
    """A prefilter driven onto its range limits until it is |F| ≈ 1 is a prefilter the
    loop does not need: say that, rather than only flag the limits."""
    limited = [n for n in at_bounds if n.startswith("prefilter.")]
    if problem.prefilter is None or f_values is None or not limited:
        return ()
    opts = problem.check
    w = np.logspace(math.log10(opts.omega_min), math.log10(opts.omega_max), 200)
    with np.errstate(divide="ignore"):
        dev = float(
            np.max(np.abs(20 * np.log10(np.abs(problem.prefilter.frequency_response(w, f_values)))))
        )
    if not dev <= UNITY_PREFILTER_DB:
        return ()
    return (
        f"the prefilter is not needed: its parameters sit on range limits "
        f"({', '.join(limited)}) and |F(jω)| stays within {dev:.2g} dB of 1 on "
        f"{opts.omega_min:g}..{opts.omega_max:g} rad/s; the controller alone meets the "
        "tracking bounds",
    )


def _not_found(run: Exchange, attempts: list, budget: float, bound=None) -> NotFoundError:
    """The honest "not found": the reason, what was tried, the best candidate.

    One attempt — the closest (stable first, then least excess on its design set) — is the
    subject of everything reported: its reason, its closest-point diagnosis on the final
    design set, and its candidate design.
    """
    from .diagnosis import diagnose

    problem, state, ds = run.problem, run.state, run.ds
    stopped = (
        "the time limit"
        if state.clock_stopped or time.monotonic() >= run.deadline
        else "the exact stabilising set of the gain (empty)"
        if attempts and attempts[-1].settled
        else "the branch and bound (no controller of this structure meets the magnitude specs)"
        if bound is not None and bound.excludes_structure
        else f"the largest number of attempts ({len(attempts)})"
    )
    withs = [a for a in attempts if a.stage is not None and a.stage.values is not None]
    # an attempt cut by the clock says least: prefer one that ended for a reason of its own
    ended = [a for a in attempts if a.reason != "time limit reached"] or attempts
    pick = (
        min(withs, key=lambda a: (not a.stage.stable, a.stage.max_excess_db))
        if withs
        else (ended[-1] if ended else None)
    )
    closest = None
    if pick is not None and pick.stage is not None and pick.stage.values is not None:
        closest = diagnose(
            problem,
            ds,
            pick.stage,
            margin_db=0.0,
            backend=str(getattr(run.backend, "name", run.backend)),
            try_order=False,
        )
    reasons: dict[str, int] = {}
    for a in attempts:
        reasons[a.reason] = reasons.get(a.reason, 0) + 1
    main = pick.reason if pick is not None else "no attempt could run"
    # a controller that met its rows while no prefilter of the stated structure fitted is
    # the finding that matters, however the attempt then ended (often the clock)
    notes = [
        a.prefilter_note
        for a in ([pick] if pick is not None else []) + attempts
        if a.prefilter_note
    ]
    if notes and not main.startswith(notes[0]):
        main = f"{notes[0]}; the attempt then ended: {main}"
    name = run.backend if isinstance(run.backend, str) else getattr(run.backend, "name", "?")
    if run.cone is not None:
        name = run.cone.name
    seeds = (
        f"seed {attempts[0].seed}"
        if len(attempts) == 1
        else f"seeds {attempts[0].seed}..{attempts[-1].seed}"
        if attempts
        else ""
    )
    tried = (
        [
            f"{_count(len(attempts), 'exchange attempt')} ({seeds}), backend {name}, "
            f"{_count(state.rounds, 'round')}, {_count(state.checks, 'check')}, "
            f"{state.elapsed():.1f} s of {budget:g} s"
        ]
        if attempts
        else [f"backend {name}, {state.elapsed():.1f} s of {budget:g} s"]
    )
    tried.append(
        "structure-free infeasibility proof (empty bound set at every checked "
        "frequency): none exists, so infeasibility is not proved"
    )
    if bound is None:
        bound = _lower_bound(run, None)
    if bound is not None:
        tried.append(
            f"branch and bound over the structure's parameter box ({bound.boxes} "
            f"boxes): {bound.statement()}"
        )
    report = NotFoundReport(
        reason=main,
        stopped_by=stopped,
        attempts=len(attempts),
        rounds=state.rounds,
        checks=state.checks,
        elapsed_s=round(state.elapsed(), 3),
        exchange=ExchangeReport(
            reasons=reasons,
            # the closest point's rows treat tracking as the prefilter-free spread condition
            two_dof=problem.prefilter is not None,
            lower_bound=bound.to_json() if bound is not None else None,
            closest=closest.to_json() if closest is not None else None,
            budget_s=budget,
        ),
    )
    best = None
    if pick is not None and pick.design is not None:
        best = (
            pick.design
            if pick.cert is None
            else pick.design.with_certificate(pick.cert.to_json(), "failed")
        )
    elif pick is not None and pick.values is not None:
        best = assemble_design(problem, pick.values, None, {})
    return NotFoundError(
        f"no certified design found (closest attempt: {main}); stopped by "
        f"{stopped} after {state.elapsed():.1f} s; infeasibility is not proved",
        reason=main,
        tried=tried,
        best=best,
        report=report,
    )


def _count(n: int, what: str) -> str:
    """``n`` and ``what``, plural unless ``n == 1``."""
    return f"{n} {what}" + ("" if n == 1 else "s")


def objective_warnings(problem: Problem, ds: DesignSet) -> tuple[str, ...]:
    """Warnings about an objective that no spec bounds inside the parameter box.

    ``min_hf_gain`` is unbounded when the zero controller already meets every spec on the
    design set with every design plant stable (then only the range floor of the gain stops
    it, and the "optimum" is degenerate); ``max_lf_gain`` when infinite loop gain meets every
    magnitude spec (only the ranges and stability stop it).
    """
    out = []
    w = ds.omega
    rows_fn = make_row_builder(problem, ds, margin_db=0.0, prefilter=np.ones(w.size, complex))
    tiny, big = np.full(w.size, 1e-9 + 0j), np.ones(w.size, complex)
    if problem.objective == "min_hf_gain":
        rows = rows_fn(tiny, big)
        ex = excess_db(rows, tiny, big)
        if (not ex.size or np.max(ex) <= 0) and ds.oracle(np.zeros(1), np.ones(1)):
            out.append(
                "min_hf_gain is not bounded by the specs: the zero controller meets "
                "every spec and leaves every design plant stable, so the gain goes to "
                "its range floor (add a disturbance, sensitivity or tracking spec)"
            )
    elif problem.objective == "max_lf_gain" and not any(
        s.kind in ("gain_margin", "phase_margin") for s in problem.specs
    ):
        # (margins bound the loop gain where the loop crosses −180° or 0 dB, which a flat
        # infinite gain never does: the test below would warn wrongly)
        rows = rows_fn(big, tiny)
        ex = excess_db(rows, big, tiny)
        if not ex.size or np.max(ex) <= 0:
            out.append(
                "max_lf_gain is not bounded by the magnitude specs: infinite loop gain "
                "meets every one, so only the parameter ranges and stability limit it "
                "(add a control-effort spec)"
            )
    return tuple(out)


def _run_eso(
    problem: Problem, *, backend, seed, time_limit, executor: Executor = SERIAL
) -> SynthesisResult:
    """ESO problems: the three stages of the package :mod:`qftsynth.synth.eso` (chapter 3)."""
    from dataclasses import replace

    from ..check import loop_response
    from .eso import eso_design_and_certificate
    from .objectives import crossover_frequency

    t0 = time.monotonic()
    design, cert = eso_design_and_certificate(
        problem, backend=backend, seed=seed, time_limit=time_limit, executor=executor
    )
    # objectives of C_o, and the crossover of the complete nominal loop P0·C_total
    lo, hi = cert.omega_range
    w = np.logspace(np.log10(lo), np.log10(hi), 2000)
    P0 = problem.plant.nominal_response(w)[None, :]
    L0 = (P0 * loop_response(design, P0, w).C_total)[0]
    objs = objective_values(
        design.controller.num,
        design.controller.den,
        problem.plant.nominal_response,
        min(problem.design_frequencies),
        (lo, hi),
    )
    objs = replace(objs, crossover=crossover_frequency(L0, w))
    params = dict(design.parameters)
    params["synthesis"] = {
        **params.get("synthesis", {}),
        "objective": problem.objective,
        "objectives": objs.to_json(),
    }
    design = replace(design, parameters=params)
    stage3 = design.parameters.get("synthesis", {}).get("stage_iii", {})
    rounds = int(stage3.get("exchange_rounds", 1))
    return SynthesisResult(
        design=design,
        certificate=cert,
        elapsed=time.monotonic() - t0,
        rounds=rounds,
        iterations=0,
        solves=0,
        checks=rounds,
        backend="eso three-stage (scipy SLSQP + differential evolution)",
        objectives=objs,
        at_bounds=(),
        time_limited=bool(params["synthesis"].get("time_limited", False)),
    )


def _at_bounds(problem: Problem, c_values: dict, f_values: dict | None) -> list[str]:
    """Parameters sitting on an edge of their range: a degenerate optimum is reported, never
    hidden (docs/architecture.md, "Known pitfalls")."""
    out = []
    for prefix, st, vals in (
        ("controller", problem.controller, c_values),
        ("prefilter", problem.prefilter, f_values),
    ):
        if st is None or vals is None:
            continue
        lo, hi = st.scaled_bounds()
        z = st.to_scaled(vals)
        for n, zi, a, b in zip(st.free_parameters, z, lo, hi, strict=True):
            if min(zi - a, b - zi) <= 1e-6 * max(1.0, abs(b - a)):
                out.append(f"{prefix}.{n}")
    return out
