"""The exchange loop: solve on a finite constraint set, check densely, add the worst, repeat.

Both backends solve a *sampled* semi-infinite program: the rows (S1) at the constraint
frequencies × the design plants (:mod:`.designset`, :mod:`.rows`).  After each solve the
independent checker (:func:`qftsynth.check.check_design`) evaluates the design on its dense
grid and plant sample; its worst-violating frequencies (local maxima of each spec's excess
curve) and plants join the constraint set, and the solve repeats from the previous solution
until the check passes (docs/synthesis.md, §4).  Only a passing certificate makes a design
``feasible``.

:class:`Exchange` is what the attempts of one synthesis share (design set, checker sample,
clock, statistics); :meth:`Exchange.attempt` is one attempt's exchange loop, and
:func:`_run_wave` runs a wave of attempts side by side.  The multi-start around them is
:mod:`.driver`'s.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..check import Certificate, check_design, checker_sample
from ..design import Design, RationalFunction
from ..errors import SolverError
from ..parallel import SERIAL, Executor, parallel_imap
from ..plants import PlantSet
from ..problem import Problem
from ..progress import progress
from ..specs import TIME_DOMAIN_KINDS
from ._structures import controller_structure, prefilter_structure
from .backends import stage_backend
from .designset import DesignSet, initial_frequencies
from .formulation import evaluate_controller, excess_db
from .objectives import merit_function
from .oracle import StabilityOracle, loop_models, stability_models
from .prefilter import PrefilterFit, band_grid, fit_prefilter, tracking_band
from .rows import disk_robustness_peaks, make_row_builder, spec_label
from .stages import MARGIN_DB, Backend, StageResult
from .timedomain import Surrogates

if TYPE_CHECKING:  # made by the driver for the cvxpy backend only
    from .cvxpy_backend import CvxpyStep

__all__ = ["Exchange", "ExchangeState", "violations", "assemble_design"]

log = logging.getLogger(__name__)


@dataclass
class ExchangeState:
    """Book-keeping of one synthesis: rounds, times, solver iterations."""

    rounds: int = 0
    iterations: int = 0
    solves: int = 0
    checks: int = 0
    started: float = field(default_factory=time.monotonic)
    log: list = field(default_factory=list)
    #: the longest checker run and exchange round so far (s): what must be left on the clock
    #: for a stage's design to be checked, and for a round to end, before the time limit
    longest_check: float = 0.0
    longest_round: float = 0.0
    #: whether the clock ended the search (a binding time limit can change the design)
    clock_stopped: bool = False
    round_started: float | None = None
    #: whether the checker has rejected a design of a disk set's boundary points: from then on
    #: the rows carry the disk's exact worst plant (``make_row_builder(disk_worst=True)``)
    disk_worst: bool = False

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def start_round(self) -> None:
        """A new exchange round begins (the previous one, if any, ends)."""
        self.end_round()
        self.round_started = time.monotonic()

    def end_round(self) -> None:
        """The current round ends, whatever way it ended: it counts towards the longest."""
        if self.round_started is not None:
            self.longest_round = max(self.longest_round, time.monotonic() - self.round_started)
            self.round_started = None


def violations(
    cert: Certificate, *, per_spec: int = 4, threshold_db: float = -0.02
) -> tuple[np.ndarray, list[int]]:
    """Worst frequencies (local maxima of each spec's excess curve) and plants to add."""
    freqs, plants = [], []
    for r in cert.specs:
        if not r.applicable or r.name not in cert.curves:
            continue
        w, e = cert.curves[r.name]
        if r.worst_excess_db > threshold_db and r.at_plant_index >= 0:
            plants.append(int(r.at_plant_index))
        ok = np.isfinite(e)
        if not ok.any():
            continue
        peaks = np.flatnonzero(ok[1:-1] & (e[1:-1] >= e[:-2]) & (e[1:-1] >= e[2:])) + 1
        peaks = peaks[e[peaks] > threshold_db]
        if e[0] > threshold_db:
            peaks = np.append(peaks, 0)
        if e[-1] > threshold_db:
            peaks = np.append(peaks, e.size - 1)
        peaks = peaks[np.argsort(-e[peaks], kind="stable")][:per_spec]
        freqs.extend(w[peaks].tolist())
    return np.array(sorted(set(freqs))), sorted(set(plants))


def assemble_design(
    problem: Problem, c_values: dict, f_values: dict | None, metadata: dict
) -> Design:
    """A :class:`Design` from structure parameter values (monic coefficients)."""
    cn, cd = controller_structure(problem).rational(c_values)
    pre = None
    if problem.prefilter is not None and f_values is not None:
        fn, fd = problem.prefilter.rational(f_values)
        pre = RationalFunction.from_arrays(fn, fd)
    params = {"controller": {k: float(v) for k, v in sorted(c_values.items())}}
    if f_values is not None:
        params["prefilter"] = {k: float(v) for k, v in sorted(f_values.items())}
    params.update(metadata)
    return Design(
        problem=problem.name,
        controller=RationalFunction.from_arrays(cn, cd),
        prefilter=pre,
        parameters=params,
        name=f"{problem.name}_synth",
    )


#: exchange rounds of one attempt at most
MAX_ROUNDS = 10

#: a merit gain of more than this improves on a design (natural-log units: 0.001 is 0.009 dB
#: of HF gain): the multi-start's stall test (:data:`~.driver.STALL_ATTEMPTS`) and a
#: loosened surrogate's
STALL_GAIN = 1e-3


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
    #: the objective's merit ``f(num, den)``, lower is better
    merit: Callable[[np.ndarray, np.ndarray], float]
    #: a backend's name ("auto", "convex", "nlp", "cvxpy") or a :class:`~.stages.Backend`
    backend: str | Backend
    deadline: float
    state: ExchangeState
    executor: Executor
    nlp_convex_start: bool
    #: how the convex stage's cone steps are solved (None: the direct clarabel path)
    cone: CvxpyStep | None = None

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

    @cached_property
    def stage_backend(self) -> Backend:
        """The object that runs a controller stage: :attr:`backend` itself, or the built-in
        backend it names (:func:`~.backends.stage_backend`)."""
        return stage_backend(
            self.backend,
            self.problem,
            executor=self.executor,
            cone=self.cone,
            nlp_convex_start=self.nlp_convex_start,
        )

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
        controller = controller_structure(problem)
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
                F_resp = prefilter_structure(problem).frequency_response(ds.omega, fixed_F)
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
            # a feasible stage has its values (only a stage without a stabilising start
            # has none, and it is infeasible)
            assert stage.values is not None
            warm = values = stage.values
            same = _rejoined(controller, values, known)
            if same is not None:
                # the stage ended on a design already certified: the same answer, no new check
                return replace(
                    same, seed=seed, stage=stage, rounds=rounds, source="search", rejoined=True
                )
            fit, band = _prefilter_stage(problem, ds, values, seed=seed)
            if fit is not None:
                f_values = fit.values
                if fit.tau <= 0:
                    # the window (S8) of this C is too narrow for the prefilter's structure:
                    # C and F move together until |F·T| fits between the bounds
                    joint = _joint_polish(run, values, fit, margin)
                    if joint is not None and joint.feasible:
                        values = joint.c_values
                        f_values = joint.f_values
                        stage = replace(
                            stage,
                            values=values,
                            objective=float(run.merit(*controller.coefficients(values))),
                        )
                        warm = values
                        fixed_F = f_values
                        no_fit = None
                        same = _rejoined(controller, values, known)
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
            design = assemble_design(problem, values, f_values, {})
            pre = _precheck(
                surrogates.problem,
                ds,
                design,
                plants=_active_plants(rows_fn, ds, values, problem),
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


def _joint_polish(run: Exchange, c_values: dict, fit: PrefilterFit, margin: float):
    """The controller ``c_values`` and the prefilter of ``fit`` solved for together
    (:func:`~qftsynth.synth.nlp.joint_polish`), or None when the prefilter has no free
    parameter or the clock has run out."""
    from .nlp import joint_polish

    problem = run.problem
    if getattr(run.cone, "extra", None) is not None:
        # the joint NLP does not know the user's extra terms: it could leave them
        return None
    if not prefilter_structure(problem).free_parameters or run.clock_cut():
        return None
    try:
        return joint_polish(
            problem,
            run.ds,
            run.merit,
            c_values,
            fit.values,
            margin_db=margin,
            deadline=run.stage_deadline,
        )
    except SolverError:
        return None


def _no_prefilter_fit(problem: Problem, stage: StageResult, fit, band, fixed_F: dict | None) -> str:
    """The reason of its own when the controller meets the prefilter-free spread condition
    but no prefilter of the stated structure fits the window (S8) it leaves."""
    prefilter = prefilter_structure(problem)
    F = np.abs(prefilter.frequency_response(band.omega, fit.values))
    with np.errstate(divide="ignore"):
        miss = np.maximum(20 * np.log10(band.lo / F), 20 * np.log10(F / band.hi))
    k = int(np.argmax(miss))
    structure = str(prefilter.expression)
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
    #: the checker's certificate of ``design`` (None when the attempt ended before a check)
    cert: Certificate | None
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
    st = controller_structure(problem)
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
    """One controller stage with the run's backend (:mod:`.backends`)."""
    return run.stage_backend(
        run.problem,
        run.ds,
        rows_fn,
        run.merit,
        seed=seed,
        warm=warm,
        deadline=run.stage_deadline,
        state=run.state,
    )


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

    st = controller_structure(problem)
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
    sensor = getattr(problem, "sensor", None)
    if sensor is not None and float(sensor.rational()[2] or 0.0) > 0:
        return True
    return any(float(getattr(m, "delay", 0.0) or 0.0) > 0 for m in stability_models(problem.plant))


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
    C = controller_structure(problem).frequency_response(w, c_values)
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
        assert s.bound is not None  # reference_effort has a bound (the loader's check)
        W = np.broadcast_to(s.bound.magnitude_for(w, members), cs.shape)
        m = s.in_band(w)
        hi = np.where(m, np.minimum(hi, np.min(W / np.maximum(cs, 1e-300), axis=0)), hi)
    keep = (lo > 1e-12) | (hi < 1e12)
    from .prefilter import TrackingBand

    band = TrackingBand(w[keep], lo[keep], hi[keep])
    fit = fit_prefilter(problem.prefilter, band, seed=seed)
    return fit, band


def _active_plants(
    rows_fn, ds: DesignSet, values: dict, problem: Problem, per_spec: int = 40
) -> np.ndarray:
    """Design plants closest to violating each spec on the constraint set (for the pre-check)."""
    num, den = controller_structure(problem).coefficients(values)
    ev = evaluate_controller(rows_fn, num, den, ds.omega)
    rows, ex = ev.rows, ev.excess
    keep = set()
    for j in np.unique(rows.spec):
        m = rows.spec == j
        worst = np.full(ds.n_plants, -np.inf)
        np.maximum.at(worst, rows.plant[m], ex[m])
        keep.update(np.argsort(-worst, kind="stable")[:per_spec].tolist())
    return np.array(sorted(keep), dtype=int)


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


def _unstable_members(sample, design: Design, limit: int = 5, problem=None) -> list[int]:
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
