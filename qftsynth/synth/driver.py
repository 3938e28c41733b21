"""``synthesize``: the whole flow — controller stage, prefilter stage, exchange, certificate."""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..check import Certificate, check_design, checker_sample
from ..design import Design
from ..errors import InfeasibleError, InputError, NotFoundError, SolverError
from ..parallel import SERIAL, Executor, parallel_imap
from ..plants import PlantSet
from ..problem import Problem
from ..progress import progress
from ..specs import TIME_DOMAIN_KINDS
from ..status import Status
from .exchange import (
    DesignSet,
    ExchangeState,
    assemble_design,
    disk_robustness_peaks,
    initial_frequencies,
    make_row_builder,
    spec_label,
    violations,
)
from .formulation import evaluate_controller, excess_db
from .objectives import ObjectiveValues, merit_function, objective_values
from .prefilter import band_grid, fit_prefilter, tracking_band
from .stages import MARGIN_DB, StageResult, better, convex_stage
from .timedomain import Surrogates

__all__ = ["synthesize", "run_synthesis", "SynthesisResult", "StartsSummary", "StageResult"]

log = logging.getLogger(__name__)

MAX_ROUNDS = 10


def _prefilter_stage(problem: Problem, ds: DesignSet, c_values: dict, *, seed: int):
    """Band (S8) over every design plant for each tracking spec, intersected; fit (S9)."""
    specs = [s for s in problem.specs if s.kind == "tracking" and s.form == "bounds"]
    efforts = [s for s in problem.specs if s.kind == "reference_effort"]
    if problem.prefilter is None or not (specs or efforts):
        return None, None
    rng = (problem.check.omega_min, problem.check.omega_max)
    grids = [band_grid(s, rng) for s in specs + efforts]
    w = np.unique(np.concatenate(grids))
    P = ds.responses(w)
    C = problem.controller.frequency_response(w, c_values)
    H = problem.sensor_response(w)
    L = P * C[None, :] * (1 if H is None else H[None, :])
    T = P * C[None, :] / (1 + L)
    lo = np.full(w.size, 1e-12)
    hi = np.full(w.size, 1e12)
    for s in specs:
        b = tracking_band(s, T, w)
        m = s.in_band(w)
        lo = np.where(m, np.maximum(lo, b.lo), lo)
        hi = np.where(m, np.minimum(hi, b.hi), hi)
    members = ds.members
    for s in efforts:
        # |F·C·S_i| <= W_i for every plant: |F| <= min_i W_i/|C·S_i|
        cs = np.abs(C[None, :] / (1 + L))
        W = np.broadcast_to(s.bound.magnitude_for(w, members), cs.shape)
        m = s.in_band(w)
        hi = np.where(m, np.minimum(hi, np.min(W / np.maximum(cs, 1e-300), axis=0)), hi)
    keep = (lo > 1e-12) | (hi < 1e12)
    from .prefilter import TrackingBand

    band = TrackingBand(w[keep], lo[keep], hi[keep])
    fit = fit_prefilter(problem.prefilter, band, seed=seed)
    return fit, band


def _prefilter_for_bounds(problem: Problem) -> dict | None:
    """The prefilter structure fitted (S9) into the tracking bounds ``T_L <= |F| <= T_U``
    themselves — the prefilter of a loop with ``T = 1`` in the tracking band — or None for
    problems without a prefilter structure or tracking bounds."""
    from .prefilter import TrackingBand

    specs = [
        s
        for s in problem.specs
        if s.kind == "tracking"
        and s.form == "bounds"
        and s.lower is not None
        and s.upper is not None
    ]
    if problem.prefilter is None or not specs:
        return None
    rng = (problem.check.omega_min, problem.check.omega_max)
    w = np.unique(np.concatenate([band_grid(s, rng) for s in specs]))
    lo, hi = np.zeros(w.size), np.full(w.size, np.inf)
    for s in specs:
        m = s.in_band(w)
        lo = np.where(m, np.maximum(lo, s.lower.magnitude(w)), lo)
        hi = np.where(m, np.minimum(hi, s.upper.magnitude(w)), hi)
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
    dB (:func:`~qftsynth.synth.objectives.merit_function`)."""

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
    lower_bound: object = None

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

    See :func:`run_synthesis`; this returns only its ``design`` (``status == "feasible"``,
    ``certificate`` set).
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
    if problem.controller is None:
        raise InputError("synthesis needs a [controller] structure", key="controller")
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
    if isinstance(backend, str) and backend not in ("auto", "convex", "nlp", "cvxpy"):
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
        if quota_met and _escape_base(run, incumbent, escapes) is None:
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
            if quota_met:
                # the quota of certified attempts is met; a best point on a range limit is
                # often a degenerate basin (a pole pushed out of the band): one more attempt
                # from inside
                warm = _escape_start(run, incumbent, escapes, seed=seed + k)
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
                and _rejoined(problem.controller, att.values, [x for x in wave[:i] if x.certified])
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
STALL_GAIN = 1e-3


#: attempts started off a range limit of the incumbent (after the certified quota is met)
MAX_ESCAPES = 1


def _escape_base(run: Exchange, incumbent: _Attempt | None, escapes: list) -> dict | None:
    """The incumbent with its range-limited parameters moved a third of their (scaled) range
    inward; None when there is nothing (more) to try."""
    if incumbent is None or incumbent.values is None or len(escapes) >= MAX_ESCAPES:
        return None
    return moved_off_limits(run.problem.controller, incumbent.values, (len(escapes) + 1) / 3)


def _escape_start(run: Exchange, incumbent: _Attempt, escapes: list, *, seed: int) -> dict:
    """The escape base (:func:`_escape_base`, not None) with its gain re-scanned."""
    from .exchange import heuristic_starts

    st = run.problem.controller
    base = _escape_base(run, incumbent, escapes)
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


def _run_wave(run: Exchange, plans: list[dict], on_first=None) -> list[_Attempt]:
    """The attempts of ``plans`` (keyword arguments of :meth:`Exchange.attempt`), as if each
    ran alone on the exchange as it is now; their design-set growth and statistics are then
    merged into ``run`` in plan order.

    One attempt runs here on ``run`` itself (with the run's executor inside it); several run
    on copies — on the workers when there are some — each with a serial executor, so the
    results are the same on any number of workers.  ``on_first``, when given and the wave has
    several attempts, is called with the first attempt as soon as it is done: on workers, the
    others may still be running (the caller's work on it overlaps theirs)."""
    if len(plans) == 1:
        return [run.attempt(**plans[0])]
    local = run.executor.is_serial or run.executor.scheduler is not None
    # (a remote scheduler's clocks are not this machine's: its workers cannot keep the
    # run's deadline, so the wave stays here)
    outs = []
    for out in parallel_imap(
        _WaveAttempt(run, on_workers=not local), plans, SERIAL if local else run.executor
    ):
        outs.append(out)
        if len(outs) == 1 and on_first is not None:
            on_first(out.attempt)
    n_extra = len(run.ds.extra)
    before = replace(run.state, log=list(run.state.log))
    for out in outs:
        run.ds.add(out.omega, out.extra[n_extra:])
        _merge_state(run.state, before, out.state)
    return [out.attempt for out in outs]


@dataclass(frozen=True)
class _WaveOutcome:
    """An attempt of a wave, with the design set and the statistics it ended with."""

    attempt: _Attempt
    omega: np.ndarray
    extra: list
    state: ExchangeState


@dataclass(frozen=True)
class _WaveAttempt:
    """One attempt of a wave on a copy of the exchange (a picklable task)."""

    run: Exchange
    #: the task runs in a worker process (whose progress bars would interleave with the
    #: other attempt's)
    on_workers: bool = False

    def __call__(self, plan: dict) -> _WaveOutcome:
        from ..progress import set_quiet

        ds = copy.copy(self.run.ds)
        ds.extra = list(ds.extra)
        state = replace(self.run.state, log=list(self.run.state.log))
        sub = replace(self.run, ds=ds, state=state, executor=SERIAL)
        if self.on_workers:
            set_quiet(True)
        att = sub.attempt(**plan)
        return _WaveOutcome(att, ds.omega, list(ds.extra), state)


def _merge_state(state: ExchangeState, before: ExchangeState, after: ExchangeState) -> None:
    """Add what one attempt of a wave did (``after`` less ``before``) to ``state``."""
    for name in ("rounds", "iterations", "solves", "checks"):
        setattr(state, name, getattr(state, name) + getattr(after, name) - getattr(before, name))
    state.log.extend(after.log[len(before.log) :])
    state.longest_check = max(state.longest_check, after.longest_check)
    state.longest_round = max(state.longest_round, after.longest_round)
    state.clock_stopped = state.clock_stopped or after.clock_stopped
    state.disk_worst = state.disk_worst or after.disk_worst


@dataclass(frozen=True)
class Exchange:
    """The exchange of one synthesis: what every attempt shares.

    It owns the design set (grown by every attempt: frequencies and plants the checker or the
    pre-check found violated), the checker's plant sample — drawn once, passed to every
    :func:`~qftsynth.check.check_design` call explicitly, and the sample that the plant
    indices of a certificate's violations refer to — and the run statistics.  An attempt's
    design margin and prefilter state live in :meth:`attempt` and start afresh each attempt.
    """

    problem: Problem
    ds: DesignSet
    sample: PlantSet
    merit: object
    backend: str
    deadline: float
    state: ExchangeState
    executor: Executor
    nlp_convex_start: bool
    #: how the convex stage's cone steps are solved (None: the direct clarabel path)
    cone: object = None

    @classmethod
    def begin(
        cls,
        problem: Problem,
        *,
        backend,
        budget: float,
        executor: Executor = SERIAL,
        nlp_convex_start: bool = True,
        cone=None,
    ) -> Exchange:
        """The exchange of a new synthesis of ``problem``: the checker's plant sample, the
        initial design set, the merit of the objective, a clock of ``budget`` seconds."""
        state = ExchangeState()
        opts = problem.check
        sample = checker_sample(problem)
        ds = DesignSet(problem, initial_frequencies(problem), sample)
        merit = merit_function(
            problem.objective,
            _nominal_loop_plant(problem),
            min(problem.design_frequencies),
            (opts.omega_min, opts.omega_max),
        )
        return cls(
            problem,
            ds,
            sample,
            merit,
            backend,
            state.started + budget,
            state,
            executor,
            nlp_convex_start,
            cone,
        )

    def out_of_time(self, *, have_design: bool = False) -> bool:
        """Whether no more work can start: past the stage deadline, or — with a certified design
        in hand — less time left than the longest exchange round so far.  Asked only where work
        would start, so a true answer is recorded (and stays): the clock stopped the search."""
        need = self.state.longest_round if have_design else self.state.longest_check
        if time.monotonic() + need > self.deadline:
            self.state.clock_stopped = True
        return self.state.clock_stopped

    def clock_cut(self) -> bool:
        """Whether the stage deadline has passed; recorded, as a stage it cut may have ended
        elsewhere than it would have without a time limit."""
        if time.monotonic() >= self.stage_deadline:
            self.state.clock_stopped = True
            return True
        return False

    @property
    def stage_deadline(self) -> float:
        """When a controller stage must end: the time limit less the longest check so far, so
        that the stage's design is checked before the limit, not after it."""
        return self.deadline - self.state.longest_check

    def certify(self, design: Design):
        """The checker's certificate of ``design``, on this exchange's checker sample."""
        self.state.checks += 1
        t0 = time.monotonic()
        cert = check_design(self.problem, design, sample=self.sample, executor=self.executor)
        self.state.longest_check = max(self.state.longest_check, time.monotonic() - t0)
        return cert

    def attempt(
        self,
        *,
        seed: int,
        warm: dict | None,
        fixed_F: dict | None = None,
        have_design: bool = False,
        known: Sequence[_Attempt] = (),
    ) -> _Attempt:
        """The exchange loop from the starts of ``seed`` (or from ``warm``); with ``fixed_F`` the
        controller is designed for that prefilter from the first round.

        A stage that ends on the controller of a certified attempt in ``known`` (every scaled
        parameter within :data:`SAME_POINT` of its range) ends the attempt with that attempt's
        design and certificate, marked ``rejoined``: evidence that the optimum is reproducible,
        without checking the same design twice.

        With ``have_design`` (a certified design is already in hand) no round is started that
        the time left cannot see to its end — the longest round so far — since a round cut by
        the clock can only run past the limit, not improve the answer."""
        try:
            surrogates = Surrogates(self.problem)
            att = self._rounds(
                seed=seed,
                warm=warm,
                fixed_F=fixed_F,
                have_design=have_design,
                known=known,
                surrogates=surrogates,
            )
            if att.certified and surrogates and not att.rejoined:
                att = self._loosen(att, surrogates, seed=seed, fixed_F=fixed_F, known=known)
            return att
        finally:
            self.state.end_round()

    def _loosen(
        self,
        att: _Attempt,
        surrogates: Surrogates,
        *,
        seed: int,
        fixed_F: dict | None,
        known: Sequence[_Attempt],
    ) -> _Attempt:
        """The cheapest certified design over a few less conservative surrogates: κ lowered
        from the certified one by :data:`~.timedomain.LOOSEN_DB`, then bisected towards it
        (:meth:`~.timedomain.Surrogates.loosened`); every candidate is checked as usual."""
        from .timedomain import LOOSEN_DB, LOOSEN_TRIES, RESOLUTION_DB

        best, ok, bad_db = att, surrogates, None
        for _ in range(LOOSEN_TRIES):
            step = LOOSEN_DB if bad_db is None else bad_db / 2
            if step < RESOLUTION_DB or self.out_of_time(have_design=True):
                break
            trial = ok.loosened(step)
            nxt = self._rounds(
                seed=seed,
                warm=best.values,
                fixed_F=fixed_F,
                have_design=True,
                known=known,
                surrogates=trial,
            )
            if nxt.certified and nxt.objective < best.objective - STALL_GAIN:
                best = replace(nxt, rounds=best.rounds + nxt.rounds)
                ok, bad_db = trial, (None if bad_db is None else bad_db - step)
            elif nxt.certified:
                break  # no cheaper: the surrogate no longer binds the objective
            else:
                bad_db = step
        return best

    def _rounds(
        self,
        *,
        seed: int,
        warm: dict | None,
        fixed_F: dict | None,
        have_design: bool,
        known: Sequence[_Attempt],
        surrogates: Surrogates | None = None,
    ) -> _Attempt:
        run = self
        problem, ds, state = run.problem, run.ds, run.state
        margin = MARGIN_DB
        f_values = None
        no_fit = None  # why the last prefilter of the stated structure did not fit, if so
        # time-domain specs: their surrogates' safety factors κ, tuned by the attempt
        # (:mod:`.timedomain`)
        surrogates = surrogates if surrogates is not None else Surrogates(problem)
        cert = None
        design = None
        stage = None
        values = None
        rounds = 0
        for rnd in progress(range(MAX_ROUNDS), total=MAX_ROUNDS, desc=f"exchange (seed {seed})"):
            state.start_round()
            if run.out_of_time(have_design=have_design):
                return _failed(
                    seed,
                    stage,
                    design,
                    cert,
                    margin,
                    rounds,
                    reason="time limit reached",
                    no_fit=no_fit,
                )
            rounds = rnd + 1
            state.rounds += 1
            F_resp = None
            if fixed_F is not None:
                F_resp = problem.prefilter.frequency_response(ds.omega, fixed_F)
            elif problem.prefilter is None and any(
                s.kind == "tracking" and s.form == "bounds" for s in problem.specs
            ):
                F_resp = np.ones(ds.omega.size, complex)
            # a disk's boundary points first; its exact worst plant once the checker rejected
            # a design of them (the checker's boundary points alone may never close the gap)
            rows_fn = make_row_builder(
                surrogates.problem,
                ds,
                margin_db=margin,
                prefilter=F_resp,
                disk_worst=state.disk_worst,
            )
            try:
                stage = _controller_stage(run, rows_fn, seed=seed, warm=warm)
            except SolverError as err:
                # a stage cut short by the clock (or a backend's own failure): this attempt
                # ends, the run keeps what it has
                reason = "time limit reached" if run.clock_cut() else f"solver failure: {err}"
                return _failed(
                    seed, stage, design, cert, margin, rounds, reason=reason, no_fit=no_fit
                )
            run.clock_cut()
            state.log.append(
                {
                    "round": state.rounds,
                    "seed": seed,
                    "rows_freqs": int(ds.omega.size),
                    "plants": ds.n_plants,
                    "max_excess_db": stage.max_excess_db,
                    "objective": stage.objective,
                    "feasible": stage.feasible,
                }
            )
            if not stage.feasible and surrogates and surrogates.after_infeasible(stage):
                # the binding rows are a time-domain spec's surrogate, too tight for the
                # structure: loosen it and solve again (the checker still decides)
                continue
            if not stage.feasible:
                # no start at all, for a structure whose only parameter is a gain that no
                # value of stabilises: established, and so the same for every attempt
                settled = (
                    gain_settlement(problem, ds)
                    if stage.values is None and stage.iterations == 0
                    else ""
                )
                reason = settled or (_stage_reason(problem, ds, stage) + surrogates.note())
                if no_fit is not None:
                    reason = f"{no_fit}; designed for that prefilter, {reason}"
                return _failed(
                    seed,
                    stage,
                    design,
                    cert,
                    margin,
                    rounds,
                    reason=reason,
                    no_fit=no_fit,
                    settled=bool(settled),
                )
            warm = values = stage.values
            same = _rejoined(problem.controller, values, known)
            if same is not None:
                # the stage ended on a design already certified: the same answer, no new check
                return replace(
                    same, seed=seed, stage=stage, rounds=rounds, source="search", rejoined=True
                )
            fit, band = _prefilter_stage(problem, ds, stage.values, seed=seed)
            if fit is not None:
                f_values = fit.values
                if fit.tau <= 0:
                    # the window (S8) of this C is too narrow for the prefilter's structure:
                    # C and F move together until |F·T| fits between the bounds
                    joint = _joint_polish(run, stage, fit, margin)
                    if joint is not None and joint.feasible:
                        values = joint.c_values
                        f_values = joint.f_values
                        stage = replace(
                            stage,
                            values=values,
                            objective=float(run.merit(*problem.controller.coefficients(values))),
                        )
                        warm = values
                        fixed_F = f_values
                        no_fit = None
                        same = _rejoined(problem.controller, values, known)
                        if same is not None:
                            return replace(
                                same,
                                seed=seed,
                                stage=stage,
                                rounds=rounds,
                                source="search",
                                rejoined=True,
                            )
                    else:
                        no_fit = _no_prefilter_fit(problem, stage, fit, band, fixed_F)
                        if fixed_F is None:
                            # design C for the best prefilter of the structure
                            fixed_F = f_values
            design = assemble_design(problem, stage.values, f_values, {})
            pre = _precheck(
                surrogates.problem,
                ds,
                design,
                plants=_active_plants(rows_fn, ds, stage.values, problem),
            )
            if pre.size:
                # cheap dense pre-check on the design plants first: the checker is the arbiter,
                # but there is no need to ask it while the design set itself is violated densely
                state.log[-1]["precheck_added"] = pre.tolist()
                if not ds.add(pre, []):
                    margin *= 2.0
                continue
            if have_design and time.monotonic() + state.longest_check > run.deadline:
                # a check that would end past the limit cannot improve on the design in hand
                # (without one, the check is the run's last chance of a verdict: it runs)
                return _failed(
                    seed,
                    stage,
                    design,
                    cert,
                    margin,
                    rounds,
                    reason="time limit reached",
                    no_fit=no_fit,
                )
            cert = run.certify(design)
            _debug(state, cert)
            if cert.passed:
                return _Attempt(
                    seed,
                    True,
                    values,
                    f_values,
                    design,
                    cert,
                    stage.objective,
                    "certified",
                    stage,
                    margin,
                    rounds,
                )
            freqs, plants = violations(cert)
            state.disk_worst = state.disk_worst or problem.plant.kind == "disk"
            # a simulated peak above its limit has no frequency to add: its surrogate is
            # tightened instead (and its worst member joins the design set)
            raised, td_plants = surrogates.after_check(cert)
            plants = plants + td_plants
            if surrogates.exhausted:
                return _failed(
                    seed,
                    stage,
                    design,
                    cert,
                    margin,
                    rounds,
                    no_fit=no_fit,
                    reason=_fail_summary(cert) + surrogates.note(),
                )
            if not cert.stable:
                plants = plants + _unstable_members(run.sample, design, problem=problem)
                if problem.plant.kind == "disk":
                    freqs = np.union1d(
                        freqs, disk_robustness_peaks(problem, design, problem.check_grid())
                    )
            if not ds.add(freqs, plants) and not raised:
                margin *= 2.0
        return _failed(
            seed,
            stage,
            design,
            cert,
            margin,
            rounds,
            no_fit=no_fit,
            reason=f"not certified after {MAX_ROUNDS} exchange rounds"
            + (f": {_fail_summary(cert)}" if cert is not None else "")
            + surrogates.note(),
        )


def _joint_polish(run: Exchange, stage: StageResult, fit, margin: float):
    """The controller and prefilter of ``stage`` and ``fit`` solved for together
    (:func:`~qftsynth.synth.nlp.joint_polish`), or None when the prefilter has no free
    parameter or the clock has run out."""
    from .nlp import joint_polish

    problem = run.problem
    if getattr(run.cone, "extra", None) is not None:
        # the joint NLP does not know the user's extra terms: it could leave them
        return None
    if not problem.prefilter.free_parameters or run.clock_cut():
        return None
    try:
        return joint_polish(
            problem,
            run.ds,
            run.merit,
            stage.values,
            fit.values,
            margin_db=margin,
            deadline=run.stage_deadline,
        )
    except SolverError:
        return None


def _no_prefilter_fit(problem: Problem, stage: StageResult, fit, band, fixed_F: dict | None) -> str:
    """The reason of its own when the controller meets the prefilter-free spread condition
    but no prefilter of the stated structure fits the window (S8) it leaves."""
    F = np.abs(problem.prefilter.frequency_response(band.omega, fit.values))
    with np.errstate(divide="ignore"):
        miss = np.maximum(20 * np.log10(band.lo / F), 20 * np.log10(F / band.hi))
    k = int(np.argmax(miss))
    structure = str(problem.prefilter.expression)
    spread = [
        v
        for j, v in stage.per_spec_excess.items()
        if 0 <= j < len(problem.specs) and problem.specs[j].kind == "tracking"
    ]
    met = f"{-max(spread):.3g} dB to spare" if spread else "its rows met"
    what = (
        "the controller meets the spread condition"
        if fixed_F is None
        else "the controller meets the tracking rows for its prefilter"
    )
    return (
        f"{what} with {met}; no prefilter of structure {structure} fits the window "
        f"T_L/|T|min <= |F| <= T_U/|T|max: best excess {miss[k]:.3g} dB at "
        f"ω = {band.omega[k]:.4g} rad/s, and the joint polish of C and F did not "
        "remove it"
    )


#: two controllers are the same design when every scaled parameter agrees within this
#: fraction of its range (attempts that rejoin a certified point agree to ~1e-12)
SAME_POINT = 1e-9


def _rejoined(structure, values: dict, known: Sequence[_Attempt]) -> _Attempt | None:
    """The first certified attempt of ``known`` whose controller is ``values``."""
    lo, hi = structure.scaled_bounds()
    z = structure.to_scaled(values)
    tol = SAME_POINT * np.maximum(hi - lo, 1e-300)
    for k in known:
        if (
            k.certified
            and k.values is not None
            and bool(np.all(np.abs(structure.to_scaled(k.values) - z) <= tol))
        ):
            return k
    return None


@dataclass(frozen=True)
class _Attempt:
    """One exchange run: certified, or the reason it stopped and its best candidate."""

    seed: int
    certified: bool
    values: dict | None
    f_values: dict | None
    design: Design | None
    cert: object
    objective: float
    reason: str
    stage: StageResult | None
    margin: float
    rounds: int
    source: str = "search"
    rejoined: bool = False
    #: the controller met its rows but no prefilter of the stated structure fitted its window
    #: (the last time the attempt fitted one): the reason of its own, whatever ended it
    prefilter_note: str | None = None
    #: no value of the structure's parameters can stabilise the design set, established
    #: (:func:`gain_settlement`): every further attempt would end the same way
    settled: bool = False


def _certify_initial(run: Exchange) -> _Attempt | None:
    """The structure's ``initial`` point, certified as given (with a fitted prefilter)."""
    problem = run.problem
    st = problem.controller
    if not st.initial or set(st.free_parameters) - set(st.initial):
        return None
    values = st.representative()
    fit, _ = _prefilter_stage(problem, run.ds, values, seed=problem.solver.seed)
    f_values = fit.values if fit is not None else None
    design = assemble_design(problem, values, f_values, {})
    cert = run.certify(design)
    if not cert.passed:
        return None
    num, den = st.coefficients(values)
    return _Attempt(
        -1,
        True,
        values,
        f_values,
        design,
        cert,
        float(run.merit(num, den)),
        "certified as given",
        None,
        MARGIN_DB,
        0,
        source="initial",
    )


def _controller_stage(run: Exchange, rows_fn, *, seed: int, warm: dict | None) -> StageResult:
    """One controller stage with the run's backend (``auto``: convex, NLP polish when the
    structure is not affine in its coefficients)."""
    from . import nlp

    problem, ds, state = run.problem, run.ds, run.state
    if not isinstance(run.backend, str):
        return run.backend(
            problem,
            ds,
            rows_fn,
            run.merit,
            seed=seed,
            warm=warm,
            deadline=run.stage_deadline,
            state=state,
        )
    if run.backend == "nlp":
        return nlp.nlp_stage(
            problem,
            ds,
            rows_fn,
            run.merit,
            seed=seed,
            warm=warm,
            deadline=run.stage_deadline,
            state=state,
            convex_start=run.nlp_convex_start,
        )
    polishes = _polishes(run.backend, problem)
    stage = convex_stage(
        problem,
        ds,
        rows_fn,
        run.merit,
        seed=seed,
        warm=warm,
        deadline=run.stage_deadline,
        state=state,
        restart=not polishes,
        executor=run.executor,
        cone=run.cone,
    )
    if polishes and warm is not None and not stage.feasible:
        # the warm point lost feasibility on the enlarged set: the NLP repairs it from there
        # in a second or two, where a restart re-screens the whole outer grid
        repaired = _polish(run, rows_fn, stage, seed=seed)
        if repaired.feasible:
            return repaired
        stage = convex_stage(
            problem,
            ds,
            rows_fn,
            run.merit,
            seed=seed,
            warm=None,
            deadline=run.stage_deadline,
            state=state,
            executor=run.executor,
        )
    if polishes:
        stage = _polish(run, rows_fn, stage, seed=seed)
    return stage


def _polish(run: Exchange, rows_fn, stage: StageResult, *, seed: int) -> StageResult:
    """The NLP backend from ``stage``'s point; the better of the two."""
    from . import nlp

    if stage.values is None or run.clock_cut():
        return stage
    try:
        polished = nlp.nlp_stage(
            run.problem,
            run.ds,
            rows_fn,
            run.merit,
            seed=seed,
            warm=stage.values,
            deadline=run.stage_deadline,
            state=run.state,
            restart=run.problem.controller.affine_split() is None,
        )
    except SolverError:
        return stage
    return polished if better(polished, stage) else stage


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


def _polishes(backend, problem: Problem) -> bool:
    """Whether the ``auto`` backend polishes the convex stage with the NLP: the cone steps
    move only the parameters the coefficients are affine in; the others (poles and zeros of
    a product form) sit on a grid, and IPOPT moves all of them."""
    split = problem.controller.affine_split()
    return backend == "auto" and (split is None or bool(split[1]))


def _failed(
    seed,
    stage,
    design,
    cert,
    margin,
    rounds,
    *,
    reason: str,
    no_fit: str | None = None,
    settled: bool = False,
) -> _Attempt:
    return _Attempt(
        seed,
        False,
        None if stage is None else stage.values,
        None,
        design,
        cert,
        math.inf,
        reason,
        stage,
        margin,
        rounds,
        prefilter_note=no_fit,
        settled=settled,
    )


def _stage_reason(problem: Problem, ds: DesignSet, stage: StageResult) -> str:
    """Why a controller stage ended without a feasible point, in a user's words."""
    if stage.values is None or not stage.stable:
        if stage.iterations == 0 and stage.values is None:
            return f"no controller found that stabilises all {ds.n_plants} design plants"
        return (
            f"the best point found leaves {stage.unstable} of {ds.n_plants} design plants unstable"
        )
    notes = getattr(stage, "solver_notes", ())
    failed = f"; failed cone steps: {', '.join(notes)}" if notes else ""
    if stage.max_excess_db <= 0 and getattr(stage, "extra_violation", 0.0) > 0:
        return (
            "the best point found meets every row on the design set but not the extra "
            f"convex terms (violation {stage.extra_violation:.3g}){failed}"
        )
    j, _, w = stage.worst
    name = spec_label(problem, j)
    return (
        f"the best point found exceeds {name} by {stage.max_excess_db:.3g} dB at "
        f"ω = {w:.4g} rad/s on the design set{failed}"
    )


def gain_settlement(problem: Problem, ds: DesignSet) -> str:
    """Why no value of the structure's only free parameter — a gain — stabilises the design
    set, when that is established: the exact stabilising set of the gain line
    (D-decomposition, :func:`~qftsynth.synth.dsplit.gain_intervals`) is empty over the
    gain's range.  Empty when the structure has other free parameters, a stabilising gain
    exists, or a loop has a delay (its closed-loop poles are those of a Padé approximant, so
    the set would be the approximant's, not the delayed loop's)."""
    from ..structures import gain_parameter
    from .dsplit import gain_intervals

    st = problem.controller
    if len(st.free_parameters) != 1 or not getattr(ds.oracle, "n", 0):
        return ""
    g = gain_parameter(st, st.free_parameters)
    if g is None or _has_delay(problem):
        return ""
    lo, hi = st.ranges[g]
    num, den = st.coefficients({**st.representative(), g: 1.0})
    gains = gain_intervals(ds.oracle, num, den, (lo, hi))
    if not gains.empty:
        return ""
    return (
        f"{gains.reason} with the controller's gain {g} (exact: the gains where a "
        f"closed-loop pole crosses the imaginary axis bound every stabilising interval, "
        f"and none is left in [{lo:g}, {hi:g}]); no controller of this structure "
        "stabilises the family"
    )


def _has_delay(problem: Problem) -> bool:
    """Whether a loop of the problem has a delay (in a plant model or in the sensor)."""
    from .exchange import stability_models

    sensor = getattr(problem, "sensor", None)
    if sensor is not None and float(sensor.rational()[2] or 0.0) > 0:
        return True
    return any(float(getattr(m, "delay", 0.0) or 0.0) > 0 for m in stability_models(problem.plant))


def _finish(
    run: Exchange, best: _Attempt, attempts: list, seed: int, stop: str = "attempts", bound=None
) -> SynthesisResult:
    """The best certified design, with its run statistics and optimality evidence."""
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
    if _polishes(run.backend, problem):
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
    report = {
        "reason": main,
        "reasons": reasons,
        "stopped_by": stopped,
        # the closest point's rows treat tracking as the prefilter-free spread condition
        "two_dof": problem.prefilter is not None,
        "lower_bound": bound.to_json() if bound is not None else None,
        "attempts": len(attempts),
        "rounds": state.rounds,
        "checks": state.checks,
        "elapsed_s": round(state.elapsed(), 3),
        "budget_s": budget,
        "closest": closest.to_json() if closest is not None else None,
    }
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


def _active_plants(
    rows_fn, ds: DesignSet, values: dict, problem: Problem, per_spec: int = 40
) -> np.ndarray:
    """Design plants closest to violating each spec on the constraint set (for the pre-check)."""
    ev = evaluate_controller(rows_fn, *problem.controller.coefficients(values), ds.omega)
    rows, ex = ev.rows, ev.excess
    keep = set()
    for j in np.unique(rows.spec):
        m = rows.spec == j
        worst = np.full(ds.n_plants, -np.inf)
        np.maximum.at(worst, rows.plant[m], ex[m])
        keep.update(np.argsort(-worst, kind="stable")[:per_spec].tolist())
    return np.array(sorted(keep), dtype=int)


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


def _precheck(
    problem: Problem,
    ds: DesignSet,
    design: Design,
    *,
    per_spec: int = 4,
    threshold_db: float = 0.0,
    chunk: int = 256,
    plants: np.ndarray | None = None,
) -> np.ndarray:
    """Frequencies of the dense check grid where design plants violate a spec (peaks).

    Only ``plants`` (default all) are evaluated, in chunks so memory stays bounded; the
    checker covers every plant anyway.
    """
    from .formulation import concat_rows, spec_rows

    w = problem.check_grid()
    H = problem.sensor_response(w)
    F = design.prefilter.frequency_response(w) if design.prefilter else np.ones(w.size, complex)
    X = design.controller.frequency_response(w)
    Y = np.ones(w.size, complex)
    curves = np.full((len(problem.specs), w.size), -np.inf)
    P_all = ds.responses(w)
    members_all = ds.members
    if plants is not None and plants.size:
        P_all = P_all[plants]
        members_all = members_all[plants]
    for start in range(0, P_all.shape[0], chunk):
        P = P_all[start : start + chunk]
        parts = []
        for j, s in enumerate(problem.specs):
            rows = spec_rows(
                s, j, P, w, members=members_all[start : start + chunk], sensor=H, prefilter=F
            )
            if rows is not None:
                parts.append(rows)
        rows = concat_rows(parts)
        if not rows.size:
            continue
        ex = excess_db(rows, X, Y)
        np.maximum.at(curves, (rows.spec, rows.freq), ex)
    out = []
    for curve in curves:
        pk = np.flatnonzero(
            (curve > threshold_db)
            & (curve >= np.r_[-np.inf, curve[:-1]])
            & (curve >= np.r_[curve[1:], -np.inf])
        )
        pk = pk[np.argsort(-curve[pk], kind="stable")][:per_spec]
        out.extend(w[pk].tolist())
    return np.array(sorted(set(out)))


def _debug(state, cert) -> None:
    if log.isEnabledFor(logging.DEBUG):
        log.debug(
            "round %d %s check %s stable=%s",
            state.rounds,
            state.log[-1],
            [
                (r.name[:12], round(r.worst_excess_db, 4), round(r.at_omega, 4), r.at_plant)
                for r in cert.specs
            ],
            cert.stable,
        )


_ORACLES: dict = {}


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


def _unstable_members(sample, design: Design, limit: int = 5, problem=None) -> list[int]:
    from .exchange import StabilityOracle, loop_models

    if not sample.has_rational_members:
        return []
    key = id(sample)
    if key not in _ORACLES:
        _ORACLES.clear()
        models = sample.rational_models()
        _ORACLES[key] = (
            sample,
            StabilityOracle(models if problem is None else loop_models(problem, models)),
        )
    oracle = _ORACLES[key][1]
    bad = oracle.unstable(np.array(design.controller.num), np.array(design.controller.den))
    return [int(i) for i in bad[:limit]]


def _fail_summary(cert) -> str:
    # a time-domain spec has no frequency: its note says what peaked, when (and by how much)
    bad = [
        f"{r.name}: {r.note}"
        if r.kind in TIME_DOMAIN_KINDS
        else f"{r.name} exceeds by {r.worst_excess_db:.3g} dB at ω = {r.at_omega:.4g}"
        for r in cert.specs
        if not r.met
    ]
    if not cert.stable:
        bad.append(f"{cert.unstable_plants} sampled plants unstable")
    return "; ".join(bad) or "check failed"


def _nominal_loop_plant(problem: Problem):
    """ω ↦ P0(jω)·H(jω): what the controller sees in the nominal loop (crossover objectives)."""
    if problem.sensor is None:
        return problem.plant.nominal_response
    return lambda w: problem.plant.nominal_response(w) * problem.sensor_response(w)
