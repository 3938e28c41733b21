"""The controller stage: one solve of the rows on the design set, by either backend.

A stage starts from stabilising points only (:mod:`.stabilize`) and returns a
:class:`StageResult` — the neutral type both backends (:mod:`.convex` here, :mod:`.nlp`) and
the exchange loop (:mod:`.driver`) share.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cmp_to_key
from typing import TYPE_CHECKING, Protocol, cast

import numpy as np

from ..errors import SolverError
from ..parallel import SERIAL, Executor, parallel_map
from ..problem import Problem
from ._structures import controller_structure
from .convex import ConeStep, ScpResult, ScpSettings, scp
from .designset import DesignSet
from .formulation import Rows, evaluate_controller
from .rows import RowBuilder, make_row_builder
from .starts import heuristic_starts

if TYPE_CHECKING:  # the state's module runs the stages: a type only, no import cycle
    from ..structures import Structure
    from .exchange import ExchangeState

__all__ = [
    "Backend",
    "StageResult",
    "stage_result",
    "convex_stage",
    "better",
    "no_stabilising_start",
    "MARGIN_DB",
]

MARGIN_DB = 0.03
#: random loop shapes screened per convex stage (split over the grid of non-affine parameters)
SCREEN_SHAPES = 40
"""Design margin (dB) every row is tightened by; doubled when the exchange stalls."""


@dataclass(frozen=True)
class StageResult:
    """Controller stage outcome (either backend)."""

    values: dict | None  # None when no stabilising start was found
    feasible: bool
    max_excess_db: float
    objective: float
    iterations: int
    worst: tuple  # (spec index, plant index, frequency) of the worst row
    per_spec_excess: dict
    stable: bool = True
    unstable: int = 0
    #: why cone steps failed (the conic solver's statuses, e.g. ``"SCS: optimal_inaccurate"``
    #: with its count), for the not-found reason
    solver_notes: tuple = ()
    #: largest violation of the user's extra convex terms at ``values`` (cvxpy backend)
    extra_violation: float = 0.0


def no_stabilising_start(ds: DesignSet) -> StageResult:
    """The stage outcome when the stabilisation search found no start at all."""
    return StageResult(
        None, False, math.inf, math.inf, 0, (-1, -1, math.nan), {}, False, ds.n_plants
    )


def stage_result(res: ScpResult, rows_fn, problem: Problem, ds: DesignSet) -> StageResult:
    st = controller_structure(problem)
    num, den = st.coefficients(res.values)
    ev = evaluate_controller(rows_fn, num, den, ds.omega)
    rows, ex = ev.rows, ev.excess
    k = int(np.argmax(ex)) if ex.size else -1
    per = {}
    for j in np.unique(rows.spec):
        per[int(j)] = float(np.max(ex[rows.spec == j]))
    worst = (
        (int(rows.spec[k]), int(rows.plant[k]), float(ds.omega[rows.freq[k]]))
        if k >= 0
        else (-1, -1, float("nan"))
    )
    unstable = (
        0
        if res.stable
        else int(ds.oracle.unstable(num, den).size)
        + (
            int(ds.oracle.measured_unstable(num, den).size)
            if hasattr(ds.oracle, "measured_unstable")
            else 0
        )
    )
    return StageResult(
        res.values,
        res.feasible,
        res.max_excess_db,
        res.objective,
        res.iterations,
        worst,
        per,
        res.stable,
        unstable,
        solver_notes(res.history),
        res.extra_violation,
    )


def solver_notes(history) -> tuple[str, ...]:
    """The failed cone steps of an SCP history, as ``"STATUS (×k)"`` strings."""
    counts: dict[str, int] = {}
    for entry in history:
        tag = entry[-1]
        if isinstance(tag, str) and tag.startswith("solver: "):
            counts[tag[8:]] = counts.get(tag[8:], 0) + 1
    return tuple(f"{k} (×{v})" for k, v in counts.items())


def convex_stage(
    problem: Problem,
    ds: DesignSet,
    rows_fn,
    merit,
    *,
    seed: int,
    warm: dict | None,
    deadline: float,
    state: ExchangeState,
    restart: bool = True,
    executor: Executor = SERIAL,
    cone=None,
) -> StageResult:
    """Cone steps (SCP) from ``warm``, or from seeded heuristic starts on the outer grid.

    A warm start that lost feasibility on the enlarged design set restarts from the
    heuristics, unless ``restart`` is false (the caller then tries a cheaper repair first).
    With a parallel ``executor`` the points of the outer grid run on its workers (the same
    runs and the same result as the serial loop).  ``cone`` is how the steps are solved
    (:class:`~.convex.ConeStep`; default the direct clarabel path)."""
    st = controller_structure(problem)
    split = st.affine_split()
    inner, outer = split if split is not None else (st.free_parameters, ())
    exact = split is not None
    base = dict(warm or st.representative())
    outer_grid: list[dict] = [dict()]
    if outer and warm is None:
        lo, hi = st.scaled_bounds()
        axes = []
        for n in outer:
            i = st.free_parameters.index(n)
            axes.append(
                [
                    (n, float(np.exp(z)) if st.is_log_scaled(n) else float(z))
                    for z in np.linspace(lo[i], hi[i], 7 if len(outer) == 1 else 5)
                ]
            )
        outer_grid = [dict(c) for c in itertools.product(*axes)]
    # a large outer grid is raced: every start gets a few cone steps, the best few finish
    race = len(outer_grid) > RACE_GRID
    point = _GridPoint(
        problem,
        ds,
        rows_fn,
        merit,
        tuple(inner),
        exact,
        base,
        warm is not None,
        bool(outer),
        seed,
        deadline,
        race,
        max(8, -(-SCREEN_SHAPES // len(outer_grid))),
        not race,
        cone,
    )
    runs = _grid_runs(point, outer_grid, executor, deadline)
    if race and sum(bool(r) for r in runs) < RACE_FINALISTS:
        # a raced point gets a quick stabilisation search; where too few of them found a
        # start, the thorough search (its direct search included) runs at the others
        lacking = [i for i, r in enumerate(runs) if not r]
        again = _grid_runs(
            replace(point, thorough=True), [outer_grid[i] for i in lacking], executor, deadline
        )
        for i, r in zip(lacking, again, strict=True):
            runs[i] = r
    heats = [r for rs in runs for r in rs]
    best: ScpResult | None = None
    for res in heats:
        state.iterations += res.iterations
        state.solves += 1
        if best is None or better(res, best):
            best = res
    if race and heats:
        assert best is not None  # the loop above saw every heat

        def rank(i: int, j: int) -> int:
            return (
                -1 if better(heats[i], heats[j]) else (1 if better(heats[j], heats[i]) else i - j)
            )

        order = sorted(range(len(heats)), key=cmp_to_key(rank))
        # runs that stopped short of RACE_STEPS had converged already
        finalists = [
            heats[i].values for i in order[:RACE_FINALISTS] if heats[i].iterations >= RACE_STEPS
        ]
        finish = _Finish(st, tuple(inner), ds, rows_fn, merit, exact, deadline, cone)
        done: list[ScpResult | None]
        if executor.is_serial or executor.scheduler is not None:
            done = []
            for x0 in finalists:
                if time.monotonic() >= deadline:
                    break
                done.append(finish(x0))
        else:
            done = parallel_map(finish, finalists, executor)
        for fin in done:
            if fin is None:
                continue
            state.iterations += fin.iterations
            state.solves += 1
            if better(fin, best):
                best = fin
    if best is None:
        if time.monotonic() > deadline:
            raise SolverError("no time left for the controller stage", tried=["convex"])
        return no_stabilising_start(ds)
    if warm is not None and not best.feasible and restart:
        # the previous solution lost feasibility on the enlarged set: restart from heuristics
        return convex_stage(
            problem,
            ds,
            rows_fn,
            merit,
            seed=seed,
            warm=None,
            deadline=deadline,
            state=state,
            executor=executor,
            cone=cone,
        )
    out = stage_result(best, rows_fn, problem, ds)
    # the failed cone steps of every run of the stage, not only the best one's: a run that
    # ended early for want of solves is the one to explain
    notes = solver_notes([h for r in heats for h in r.history])
    return replace(out, solver_notes=notes) if notes else out


def _grid_runs(
    point: _GridPoint, grid: list[dict], executor: Executor, deadline: float
) -> list[list[ScpResult]]:
    """``point``'s runs at every point of ``grid``, in grid order (an empty list for a point
    the deadline left out)."""
    if executor.is_serial or executor.scheduler is not None or len(grid) < 2:
        # (a remote scheduler's clocks are not this machine's: its workers cannot keep the
        # stage's deadline, so the grid stays here)
        runs = []
        for og in grid:
            runs.append(point(og) if time.monotonic() <= deadline else [])
        return runs
    # the grid points are independent given the design set: the same runs in the same
    # order as the serial loop, whatever the number of workers
    return list(parallel_map(point, grid, executor))


@dataclass(frozen=True)
class _GridPoint:
    """The runs of the convex stage from one point of the outer grid: its heuristic starts
    (or the warm point) and a cone-step run from each — a picklable task, so that the grid
    can be spread over workers."""

    problem: Problem
    ds: DesignSet
    rows_fn: Callable[[np.ndarray, np.ndarray], Rows]
    merit: Callable[[np.ndarray, np.ndarray], float]
    inner: tuple
    exact: bool
    base: dict
    warm: bool
    has_outer: bool
    seed: int
    deadline: float
    race: bool
    n_random: int
    thorough: bool = True
    cone: ConeStep | None = None

    def __call__(self, og: dict) -> list[ScpResult]:
        if time.monotonic() > self.deadline:
            return []
        st, ds = controller_structure(self.problem), self.ds
        b = {**self.base, **og}
        if self.warm:
            starts = [b]
        else:
            # the screening budget (random shapes) is shared by the outer grid points
            starts = heuristic_starts(
                st,
                self.inner,
                b,
                ds.omega,
                _screening_rows(self.problem, ds, self.rows_fn),
                ds.oracle,
                seed=self.seed,
                keep=1 if self.has_outer else 3,
                merit=self.merit,
                deadline=self.deadline,
                n_random=self.n_random,
                thorough=self.thorough,
            )
        out = []
        for x0 in starts:
            left = self.deadline - time.monotonic()
            if left <= 0:
                break
            settings = (
                ScpSettings(time_limit=left, max_iter=RACE_STEPS)
                if self.race
                else ScpSettings(time_limit=left)
            )
            out.append(
                scp(
                    st,
                    self.inner,
                    x0,
                    ds.omega,
                    self.rows_fn,
                    self.merit,
                    ds.oracle,
                    settings,
                    exact=self.exact,
                    cone=self.cone,
                )
            )
        return out


@dataclass(frozen=True)
class _Finish:
    """A race finalist's cone steps run to convergence (a picklable task); None when the
    deadline has passed."""

    structure: Structure
    inner: tuple
    ds: DesignSet
    rows_fn: Callable[[np.ndarray, np.ndarray], Rows]
    merit: Callable[[np.ndarray, np.ndarray], float]
    exact: bool
    deadline: float
    cone: ConeStep | None = None

    def __call__(self, x0: dict) -> ScpResult | None:
        left = self.deadline - time.monotonic()
        if left <= 0:
            return None
        return scp(
            self.structure,
            self.inner,
            x0,
            self.ds.omega,
            self.rows_fn,
            self.merit,
            self.ds.oracle,
            ScpSettings(time_limit=left),
            exact=self.exact,
            cone=self.cone,
        )


#: an outer grid of more points than this is raced: each start gets RACE_STEPS cone steps,
#: and only the RACE_FINALISTS best of them are run to convergence (the others' starts were
#: seen to end where the finalists' do, or worse, at the cost of a full run each)
RACE_GRID = 8
RACE_STEPS = 8
RACE_FINALISTS = 4


def _screening_rows(problem: Problem, ds: DesignSet, rows_fn, limit: int = 300):
    """Row builder on an evenly spaced subset of at most ``limit`` design plants (screening of
    heuristic starts only; every step of the SCP uses all plants)."""
    from types import SimpleNamespace

    if ds.n_plants <= limit:
        return rows_fn
    sub = np.unique(np.linspace(0, ds.n_plants - 1, limit).round().astype(int))
    # make_row_builder reads the P, omega and members of its design set only; a DesignSet
    # proper would build its stability oracle and responses again
    light = cast(DesignSet, SimpleNamespace(P=ds.P[sub], omega=ds.omega, members=ds.members[sub]))
    if isinstance(rows_fn, RowBuilder):
        return make_row_builder(
            problem, light, margin_db=rows_fn.margin_db, prefilter=rows_fn.prefilter
        )
    return make_row_builder(problem, light, margin_db=MARGIN_DB)


class _Outcome(Protocol):
    """What :func:`better` compares: a :class:`~.convex.ScpResult` or a :class:`StageResult`."""

    @property
    def feasible(self) -> bool: ...
    @property
    def objective(self) -> float: ...
    @property
    def max_excess_db(self) -> float: ...


def better(a: _Outcome, b: _Outcome) -> bool:
    if a.feasible != b.feasible:
        return a.feasible
    if a.feasible:
        return a.objective < b.objective - 1e-12
    return a.max_excess_db < b.max_excess_db


class Backend(Protocol):
    """A controller-stage solver: what ``run_synthesis(problem, backend=...)`` accepts
    besides the names ``"auto"``, ``"convex"``, ``"nlp"`` and ``"cvxpy"``.

    It is called once per exchange round with the design set and its row builder and returns
    a :class:`StageResult` (values of the structure's parameters, feasible on the rows or
    not); the exchange loop, the prefilter fit and the checker stay qftsynth's, so a design
    from any backend is certified the same way.  ``name`` is recorded in the design.
    """

    @property
    def name(self) -> str:
        """Recorded in the design (``parameters.synthesis.backend``)."""
        ...

    def __call__(
        self,
        problem: Problem,
        ds: DesignSet,
        rows_fn,
        merit,
        *,
        seed: int,
        warm: dict | None,
        deadline: float,
        state: ExchangeState,
    ) -> StageResult: ...
