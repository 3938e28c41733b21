"""``synthesize``: the whole flow — controller stage, prefilter stage, exchange, certificate."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from ..check import check_design
from ..parallel import SERIAL, Executor
from ..design import Design
from ..errors import InfeasibleError, InputError, SolverError
from ..problem import Problem
from ..progress import progress
from .convex import ScpResult, ScpSettings, scp
from .exchange import (DesignSet, ExchangeState, assemble_design, heuristic_starts,
                       initial_frequencies, make_row_builder, violations)
from .formulation import excess_db
from .objectives import merit_function, objective_values
from .prefilter import band_grid, fit_prefilter, tracking_band

__all__ = ["synthesize", "run_synthesis", "SynthesisResult", "StageResult"]

MARGIN_DB = 0.03
MAX_ROUNDS = 10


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


def _stage_result(res: ScpResult, rows_fn, problem: Problem, ds: DesignSet) -> StageResult:
    st = problem.controller
    num, den = st.coefficients(res.values)
    s = 1j * ds.omega
    X, Y = np.polyval(num, s), np.polyval(den, s)
    rows = rows_fn(X, Y)
    ex = excess_db(rows, X, Y)
    k = int(np.argmax(ex)) if ex.size else -1
    per = {}
    for j in np.unique(rows.spec):
        per[int(j)] = float(np.max(ex[rows.spec == j]))
    worst = (int(rows.spec[k]), int(rows.plant[k]), float(ds.omega[rows.freq[k]])) if k >= 0 \
        else (-1, -1, float("nan"))
    return StageResult(res.values, res.feasible, res.max_excess_db, res.objective,
                       res.iterations, worst, per)


def _convex_stage(problem: Problem, ds: DesignSet, rows_fn, merit, *, seed: int,
                  warm: dict | None, deadline: float, state: ExchangeState) -> StageResult:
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
    for og in outer_grid:
        b = {**base, **og}
        if warm is not None:
            starts = [b]
        else:
            starts = heuristic_starts(st, inner, b, ds.omega, _screening_rows(problem, ds, rows_fn),
                                      ds.oracle, seed=seed, keep=1 if outer else 3, merit=merit)
        for x0 in starts:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            res = scp(st, inner, x0, ds.omega, rows_fn, merit, ds.oracle,
                      ScpSettings(time_limit=left), exact=exact)
            state.iterations += res.iterations
            state.solves += 1
            if best is None or _better(res, best):
                best = res
    if best is None:
        raise SolverError("no time left for the controller stage", tried=["convex"])
    if warm is not None and not best.feasible:
        # the previous solution lost feasibility on the enlarged set: restart from heuristics
        return _convex_stage(problem, ds, rows_fn, merit, seed=seed, warm=None,
                             deadline=deadline, state=state)
    return _stage_result(best, rows_fn, problem, ds)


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


def _better(a: ScpResult, b: ScpResult) -> bool:
    if a.feasible != b.feasible:
        return a.feasible
    if a.feasible:
        return a.objective < b.objective - 1e-12
    return a.max_excess_db < b.max_excess_db


def _prefilter_stage(problem: Problem, ds: DesignSet, c_values: dict, *, seed: int):
    """Band (S8) over every design plant for each tracking spec, intersected; fit (S9)."""
    specs = [s for s in problem.specs if s.kind == "tracking" and s.form == "bounds"]
    efforts = [s for s in problem.specs if s.kind == "reference_effort"]
    if problem.prefilter is None or not (specs or efforts):
        return None, None
    rng = (problem.check.omega_min, problem.check.omega_max)
    grids = [band_grid(s, rng) for s in specs + efforts]
    w = np.unique(np.concatenate(grids))
    P = ds._responses(w)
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


@dataclass(frozen=True)
class SynthesisResult:
    """A certified design with its :class:`~qftsynth.check.Certificate` and run statistics."""

    design: Design
    certificate: object
    elapsed: float
    rounds: int
    iterations: int
    solves: int
    checks: int
    backend: str
    log: tuple = ()


def synthesize(problem: Problem, *, backend: str | None = None, seed: int | None = None,
               time_limit: float | None = None, executor: Executor = SERIAL) -> Design:
    """Synthesise a controller (and prefilter) certified by the checker.

    See :func:`run_synthesis`; this returns only its ``design`` (``status == "feasible"``,
    ``certificate`` set).
    """
    return run_synthesis(problem, backend=backend, seed=seed, time_limit=time_limit,
                         executor=executor).design


def run_synthesis(problem: Problem, *, backend: str | None = None, seed: int | None = None,
                  time_limit: float | None = None, nlp_convex_start: bool = True,
                  executor: Executor = SERIAL) -> SynthesisResult:
    """Synthesise a controller (and prefilter) certified by the checker.

    Parameters
    ----------
    problem : Problem
    backend : {"auto", "convex", "nlp"}, optional
        Default: the problem's ``[solver] backend``.  ``auto`` runs the convex backend and
        polishes with the NLP backend when the structure is not affine in its coefficients.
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

    Returns
    -------
    SynthesisResult
        ``design.status == "feasible"`` and ``design.certificate`` set (the checker passed).

    Raises
    ------
    InfeasibleError
        With a :class:`~qftsynth.synth.diagnosis.Diagnosis`: binding spec, frequency, excess.
    SolverError
        When the solvers fail or time runs out before a certified design.
    """
    from . import nlp
    from .diagnosis import diagnose

    if problem.controller is None:
        raise InputError("synthesis needs a [controller] structure", key="controller")
    if problem.eso is not None:
        return _run_eso(problem, backend=backend, seed=seed, time_limit=time_limit,
                        executor=executor)
    backend = backend or problem.solver.backend
    if backend not in ("auto", "convex", "nlp"):
        raise InputError(f"unknown backend {backend!r}", key="solver.backend")
    seed = problem.solver.seed if seed is None else int(seed)
    budget = problem.solver.time_limit if time_limit is None else float(time_limit)
    state = ExchangeState()
    deadline = state.started + budget
    opts = problem.check
    sample = problem.plant.resample(random=opts.plants, seed=opts.seed)
    ds = DesignSet(problem, initial_frequencies(problem), sample)
    orange = (opts.omega_min, opts.omega_max)
    merit = merit_function(problem.objective, _nominal_loop_plant(problem),
                           min(problem.design_frequencies), orange)
    margin = MARGIN_DB
    warm: dict | None = None
    fixed_F = None
    f_values = None
    cert = None
    design = None
    used = backend
    for rnd in progress(range(MAX_ROUNDS), total=MAX_ROUNDS, desc="exchange"):
        state.rounds = rnd + 1
        if time.monotonic() > deadline:
            break
        F_resp = None
        if fixed_F is not None:
            F_resp = problem.prefilter.frequency_response(ds.omega, fixed_F)
        elif problem.prefilter is None and any(s.kind == "tracking" and s.form == "bounds"
                                               for s in problem.specs):
            F_resp = np.ones(ds.omega.size, complex)
        rows_fn = make_row_builder(problem, ds, margin_db=margin, prefilter=F_resp)
        if backend == "nlp":
            stage = nlp.nlp_stage(problem, ds, rows_fn, merit, seed=seed, warm=warm,
                                  deadline=deadline, state=state,
                                  convex_start=nlp_convex_start)
        else:
            stage = _convex_stage(problem, ds, rows_fn, merit, seed=seed, warm=warm,
                                  deadline=deadline, state=state)
            if backend == "auto" and problem.controller.affine_split() is None:
                stage = nlp.nlp_stage(problem, ds, rows_fn, merit, seed=seed,
                                      warm=stage.values, deadline=deadline, state=state)
                used = "convex+nlp"
        state.log.append({"round": rnd + 1, "rows_freqs": int(ds.omega.size),
                          "plants": ds.n_plants, "max_excess_db": stage.max_excess_db,
                          "objective": stage.objective, "feasible": stage.feasible})
        if not stage.feasible:
            if time.monotonic() > deadline:
                # a stage cut short by the clock proves nothing about feasibility
                raise SolverError(f"time limit reached in exchange round {rnd + 1} before a "
                                  "feasible point was found", tried=[used], best=None)
            if margin > MARGIN_DB:
                raise SolverError(f"no feasible point with the design margin raised to "
                                  f"{margin:.3g} dB after the exchange stalled; infeasibility "
                                  "at the nominal margin is not proven", tried=[used],
                                  best=None)
            raise InfeasibleError(
                "no controller of the stated structure meets the specifications on the design "
                "set", diagnose(problem, ds, stage, margin_db=margin, backend=backend))
        warm = stage.values
        fit, _band = _prefilter_stage(problem, ds, stage.values, seed=seed)
        if fit is not None:
            f_values = fit.values
            if fit.tau <= 0 and fixed_F is None:
                # the band is too narrow for the prefilter structure: design C for this F
                fixed_F = f_values
        design = assemble_design(problem, stage.values, f_values, {})
        pre = _precheck(problem, ds, design, plants=_active_plants(rows_fn, ds, stage.values,
                                                                   problem))
        if pre.size:
            # cheap dense pre-check on the design plants first: the checker is the arbiter,
            # but there is no need to ask it while the design set itself is violated densely
            state.log[-1]["precheck_added"] = pre.tolist()
            if not ds.add(pre, []):
                margin *= 2.0
            continue
        cert = check_design(problem, design, executor=executor)
        state.checks += 1
        _debug(state, cert)
        if cert.passed:
            break
        freqs, plants = violations(cert)
        if not cert.stable:
            plants = plants + _unstable_members(sample, design, problem=problem)
        if not ds.add(freqs, plants):
            margin *= 2.0
    if cert is None or design is None:
        raise SolverError("time limit reached before a design was checked",
                          tried=[backend], best=None)
    objs = objective_values(design.controller.num, design.controller.den,
                            _nominal_loop_plant(problem), min(problem.design_frequencies),
                            orange)
    meta = {"synthesis": {"backend": used, "seed": seed, "rounds": state.rounds,
                          "iterations": state.iterations, "solves": state.solves,
                          "objective": problem.objective,
                          "objectives": objs.to_json(),
                          "margin_db": margin,
                          "constraint_frequencies": int(ds.omega.size),
                          "constraint_plants": ds.n_plants,
                          "at_bounds": _at_bounds(problem, warm, f_values),
                          # a binding time limit can change the design: same seed, same
                          # design holds only when this is false
                          "time_limited": bool(time.monotonic() >= deadline)}}
    design = assemble_design(problem, warm, f_values, meta)
    status = "feasible" if cert.passed else "failed"
    design = design.with_certificate(cert.to_json(), status)
    if not cert.passed:
        raise SolverError(f"no certified design after {state.rounds} exchange rounds "
                          f"({state.elapsed():.1f} s): {_fail_summary(cert)}",
                          tried=[used], best=design)
    return SynthesisResult(design, cert, state.elapsed(), state.rounds, state.iterations,
                           state.solves, state.checks, used, tuple(state.log))


def _active_plants(rows_fn, ds: DesignSet, values: dict, problem: Problem,
                   per_spec: int = 40) -> np.ndarray:
    """Design plants closest to violating each spec on the constraint set (for the pre-check)."""
    num, den = problem.controller.coefficients(values)
    s = 1j * ds.omega
    X, Y = np.polyval(num, s), np.polyval(den, s)
    rows = rows_fn(X, Y)
    ex = excess_db(rows, X, Y)
    keep = set()
    for j in np.unique(rows.spec):
        m = rows.spec == j
        worst = np.full(ds.n_plants, -np.inf)
        np.maximum.at(worst, rows.plant[m], ex[m])
        keep.update(np.argsort(-worst, kind="stable")[:per_spec].tolist())
    return np.array(sorted(keep), dtype=int)


def _run_eso(problem: Problem, *, backend, seed, time_limit,
             executor: Executor = SERIAL) -> SynthesisResult:
    """ESO problems: the three stages of :mod:`qftsynth.synth.eso_stages` (chapter 3)."""
    from .eso_stages import run_eso_synthesis

    from dataclasses import replace

    from ..check import loop_response
    from .objectives import crossover_frequency

    t0 = time.monotonic()
    design, cert = run_eso_synthesis(problem, backend=backend, seed=seed,
                                     time_limit=time_limit, executor=executor)
    # objectives of C_o, and the crossover of the complete nominal loop P0·C_total
    lo, hi = cert.omega_range
    w = np.logspace(np.log10(lo), np.log10(hi), 2000)
    P0 = problem.plant.nominal_response(w)[None, :]
    L0 = (P0 * loop_response(design, P0, w).C_total)[0]
    objs = objective_values(design.controller.num, design.controller.den,
                            problem.plant.nominal_response, min(problem.design_frequencies),
                            (lo, hi))
    objs = replace(objs, crossover=crossover_frequency(L0, w))
    params = dict(design.parameters)
    params["synthesis"] = {**params.get("synthesis", {}), "objective": problem.objective,
                           "objectives": objs.to_json()}
    design = replace(design, parameters=params)
    stage3 = design.parameters.get("synthesis", {}).get("stage_iii", {})
    rounds = int(stage3.get("exchange_rounds", 1))
    return SynthesisResult(design=design, certificate=cert, elapsed=time.monotonic() - t0,
                           rounds=rounds, iterations=0, solves=0, checks=rounds,
                           backend="eso three-stage (scipy SLSQP + differential evolution)")


def _precheck(problem: Problem, ds: DesignSet, design: Design, *, per_spec: int = 4,
              threshold_db: float = 0.0, chunk: int = 256,
              plants: np.ndarray | None = None) -> np.ndarray:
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
    P_all = ds._responses(w)
    members_all = ds.members
    if plants is not None and plants.size:
        P_all = P_all[plants]
        members_all = members_all[plants]
    for start in range(0, P_all.shape[0], chunk):
        P = P_all[start:start + chunk]
        parts = []
        for j, s in enumerate(problem.specs):
            rows = spec_rows(s, j, P, w, members=members_all[start:start + chunk], sensor=H,
                             prefilter=F)
            if rows is not None:
                parts.append(rows)
        rows = concat_rows(parts)
        if not rows.size:
            continue
        ex = excess_db(rows, X, Y)
        np.maximum.at(curves, (rows.spec, rows.freq), ex)
    out = []
    for curve in curves:
        pk = np.flatnonzero((curve > threshold_db)
                            & (curve >= np.r_[-np.inf, curve[:-1]])
                            & (curve >= np.r_[curve[1:], -np.inf]))
        pk = pk[np.argsort(-curve[pk], kind="stable")][:per_spec]
        out.extend(w[pk].tolist())
    return np.array(sorted(set(out)))


def _debug(state, cert) -> None:
    import os
    import sys

    if os.environ.get("QFTSYNTH_DEBUG"):
        print(f"[synth] round {state.rounds} {state.log[-1]} check "
              f"{[(r.name[:12], round(r.worst_excess_db, 4), round(r.at_omega, 4), r.at_plant) for r in cert.specs]}"
              f" stable={cert.stable}", file=sys.stderr)


_ORACLES: dict = {}


def _at_bounds(problem: Problem, c_values: dict, f_values: dict | None) -> list[str]:
    """Parameters sitting on an edge of their range (degenerate optima are reported, DESIGN §9)."""
    out = []
    for prefix, st, vals in (("controller", problem.controller, c_values),
                             ("prefilter", problem.prefilter, f_values)):
        if st is None or vals is None:
            continue
        lo, hi = st.scaled_bounds()
        z = st.to_scaled(vals)
        for n, zi, a, b in zip(st.free_parameters, z, lo, hi):
            if min(zi - a, b - zi) <= 1e-6 * max(1.0, abs(b - a)):
                out.append(f"{prefix}.{n}")
    return out


def _nominal_loop_plant(problem: Problem):
    """ω ↦ P0(jω)·H(jω): what the controller sees in the nominal loop (crossover objectives)."""
    if problem.sensor is None:
        return problem.plant.nominal_response
    return lambda w: problem.plant.nominal_response(w) * problem.sensor_response(w)


def _unstable_members(sample, design: Design, limit: int = 5, problem=None) -> list[int]:
    from .exchange import StabilityOracle, loop_models

    if not sample.has_rational_members:
        return []
    key = id(sample)
    if key not in _ORACLES:
        _ORACLES.clear()
        models = sample.rational_models()
        _ORACLES[key] = (sample, StabilityOracle(models if problem is None
                                                 else loop_models(problem, models)))
    oracle = _ORACLES[key][1]
    bad = oracle.unstable(np.array(design.controller.num), np.array(design.controller.den))
    return [int(i) for i in bad[:limit]]


def _fail_summary(cert) -> str:
    bad = [f"{r.name} exceeds by {r.worst_excess_db:.3g} dB at ω = {r.at_omega:.4g}"
           for r in cert.specs if not r.met]
    if not cert.stable:
        bad.append(f"{cert.unstable_plants} sampled plants unstable")
    return "; ".join(bad) or "check failed"
