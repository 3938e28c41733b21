"""The controller stage: one solve of the rows on the design set, by either backend.

A stage starts from stabilising points only (:mod:`.stabilize`) and returns a
:class:`StageResult` — the neutral type both backends (:mod:`.convex` here, :mod:`.nlp`) and
the exchange loop (:mod:`.driver`) share.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from functools import cmp_to_key
from typing import Protocol

import numpy as np

from ..errors import SolverError
from ..problem import Problem
from .convex import ScpResult, ScpSettings, scp
from .exchange import DesignSet, ExchangeState, heuristic_starts, make_row_builder
from .formulation import evaluate_controller

__all__ = ["Backend", "StageResult", "stage_result", "convex_stage", "better",
           "no_stabilising_start", "MARGIN_DB"]

MARGIN_DB = 0.03
#: random loop shapes screened per convex stage (split over the grid of non-affine parameters)
SCREEN_SHAPES = 40
"""Design margin (dB) every row is tightened by; doubled when the exchange stalls."""


@dataclass(frozen=True)
class StageResult:
    """Controller stage outcome (either backend)."""

    values: dict
    feasible: bool
    max_excess_db: float
    objective: float
    iterations: int
    worst: tuple  # (spec index, plant index, frequency) of the worst row
    per_spec_excess: dict
    stable: bool = True
    unstable: int = 0


def no_stabilising_start(ds: DesignSet) -> StageResult:
    """The stage outcome when the stabilisation search found no start at all."""
    return StageResult(None, False, math.inf, math.inf, 0, (-1, -1, math.nan), {}, False,
                       ds.n_plants)


def stage_result(res: ScpResult, rows_fn, problem: Problem, ds: DesignSet) -> StageResult:
    st = problem.controller
    num, den = st.coefficients(res.values)
    ev = evaluate_controller(rows_fn, num, den, ds.omega)
    rows, ex = ev.rows, ev.excess
    k = int(np.argmax(ex)) if ex.size else -1
    per = {}
    for j in np.unique(rows.spec):
        per[int(j)] = float(np.max(ex[rows.spec == j]))
    worst = (int(rows.spec[k]), int(rows.plant[k]), float(ds.omega[rows.freq[k]])) if k >= 0 \
        else (-1, -1, float("nan"))
    unstable = 0 if res.stable else int(ds.oracle.unstable(num, den).size)
    return StageResult(res.values, res.feasible, res.max_excess_db, res.objective,
                       res.iterations, worst, per, res.stable, unstable)


def convex_stage(problem: Problem, ds: DesignSet, rows_fn, merit, *, seed: int,
                  warm: dict | None, deadline: float, state: ExchangeState,
                  restart: bool = True) -> StageResult:
    """Cone steps (SCP) from ``warm``, or from seeded heuristic starts on the outer grid.

    A warm start that lost feasibility on the enlarged design set restarts from the
    heuristics, unless ``restart`` is false (the caller then tries a cheaper repair first)."""
    st = problem.controller
    split = st.affine_split()
    inner, outer = split if split is not None else (st.free_parameters, ())
    exact = split is not None
    base = dict(warm or st.representative())
    outer_grid = [dict()]
    if outer and warm is None:
        lo, hi = st.scaled_bounds()
        axes = []
        for n in outer:
            i = st.free_parameters.index(n)
            axes.append([(n, float(np.exp(z)) if st.is_log_scaled(n) else float(z))
                         for z in np.linspace(lo[i], hi[i], 7 if len(outer) == 1 else 5)])
        outer_grid = [dict(c) for c in itertools.product(*axes)]
    best: ScpResult | None = None
    # a large outer grid is raced: every start gets a few cone steps, the best few finish
    race = len(outer_grid) > RACE_GRID
    heats: list[ScpResult] = []
    for og in outer_grid:
        if time.monotonic() > deadline:
            break
        b = {**base, **og}
        if warm is not None:
            starts = [b]
        else:
            # the screening budget (random shapes) is shared by the outer grid points
            starts = heuristic_starts(st, inner, b, ds.omega, _screening_rows(problem, ds, rows_fn),
                                      ds.oracle, seed=seed, keep=1 if outer else 3, merit=merit,
                                      deadline=deadline,
                                      n_random=max(8, -(-SCREEN_SHAPES // len(outer_grid))))
        for x0 in starts:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            settings = ScpSettings(time_limit=left, max_iter=RACE_STEPS) if race else \
                ScpSettings(time_limit=left)
            res = scp(st, inner, x0, ds.omega, rows_fn, merit, ds.oracle, settings, exact=exact)
            state.iterations += res.iterations
            state.solves += 1
            heats.append(res)
            if best is None or better(res, best):
                best = res
    if race and heats:
        order = sorted(range(len(heats)), key=cmp_to_key(
            lambda i, j: -1 if better(heats[i], heats[j]) else (1 if better(heats[j], heats[i])
                                                                else i - j)))
        for i in order[:RACE_FINALISTS]:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            if heats[i].iterations < RACE_STEPS:
                continue  # that run had converged already
            res = scp(st, inner, heats[i].values, ds.omega, rows_fn, merit, ds.oracle,
                      ScpSettings(time_limit=left), exact=exact)
            state.iterations += res.iterations
            state.solves += 1
            if better(res, best):
                best = res
    if best is None:
        if time.monotonic() > deadline:
            raise SolverError("no time left for the controller stage", tried=["convex"])
        return no_stabilising_start(ds)
    if warm is not None and not best.feasible and restart:
        # the previous solution lost feasibility on the enlarged set: restart from heuristics
        return convex_stage(problem, ds, rows_fn, merit, seed=seed, warm=None,
                             deadline=deadline, state=state)
    return stage_result(best, rows_fn, problem, ds)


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
    light = SimpleNamespace(P=ds.P[sub], omega=ds.omega, members=ds.members[sub])
    return make_row_builder(problem, light, margin_db=getattr(rows_fn, "margin_db", MARGIN_DB),
                            prefilter=getattr(rows_fn, "prefilter", None))


def better(a: ScpResult, b: ScpResult) -> bool:
    if a.feasible != b.feasible:
        return a.feasible
    if a.feasible:
        return a.objective < b.objective - 1e-12
    return a.max_excess_db < b.max_excess_db


class Backend(Protocol):
    """A controller-stage solver: what ``run_synthesis(problem, backend=...)`` accepts
    besides the names ``"auto"``, ``"convex"`` and ``"nlp"``.

    It is called once per exchange round with the design set and its row builder and returns
    a :class:`StageResult` (values of the structure's parameters, feasible on the rows or
    not); the exchange loop, the prefilter fit and the checker stay qftsynth's, so a design
    from any backend is certified the same way.  ``name`` is recorded in the design.
    """

    name: str

    def __call__(self, problem: Problem, ds: DesignSet, rows_fn, merit, *, seed: int,
                 warm: dict | None, deadline: float, state: ExchangeState) -> StageResult:
        ...
