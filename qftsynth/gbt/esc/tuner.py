"""Robust tuning of the ESC: a nonlinear program whose objective is simulated over a family.

Problem::

    maximise   (1 − w)·mean + w·CVaR_α  of the mean signal mean_{t∈window} f(t) over
               every scenario of the family (``[[scenarios]]``) × wind seed
    over       k, a_p, ω_p, φ_p, h, p_c
    subject to a_p ω_p² ≤ accel_max[p],  a_p ≥ amplitude_min,  ω_min ≤ ω_p     (hexapod, §4.2.4)
               ω_p + ω_q ≠ ω_r (with a margin), distinct ω_p separated (or equal, quadrature),
               max Re(averaged poles of (4.2)) ≤ −stability_margin for EVERY actuator model
               of the family (nominal, time-scaled, gain error, delay).

CVaR_α is the mean of the worst ⌈α·N⌉ of the N scenario × seed runs: the floor on the worst
scenario (a design that loses lock from a cold start, or with a slower actuator, scores low
however well it does when already pointed — the failure of a nominal-only tuner).

Why derivative-free (scipy ``differential_evolution``) rather than CasADi + IPOPT through the
simulation: the objective is a long simulation of a loop with a sharp non-linearity that loses
lock (f → 0) outside a basin, so its gradient is uninformative or explosive across most of the
box and the seed average is only piecewise smooth; the stability constraint is an eigenvalue
condition (non-smooth at multiple poles).

Speed (issue 14: minutes, not ten)
    *Multi-fidelity*: the population is scored on a short horizon (``tuner.screen_horizon``,
    ``screen_dt``, ``screen_seeds`` seeds; every initial offset still runs), and only the best
    ``finalists`` (plus the feasible warm starts) are re-scored on every training seed over the
    full horizon at the screening step (:func:`final_fidelity`) — the result is the best
    finalist; the CLI's held-out report then runs at ``evaluation.dt``.  With
    ``tuner.refine_maxiter`` a local DE on the screening score around the best finalist
    follows (:func:`refine`: for each mode of ``tuner.refine_modes`` on its own scenarios,
    a design of its own), and its best new designs are scored like the finalists.
    *Parallel*: each design's scenario × seed runs go to one of ``n_jobs`` joblib worker processes
    (:func:`qftsynth.parallel.parallel_map`), a generation at a time (vectorised DE).
    *Feasible start*: the constraints cost milliseconds, so the Latin-hypercube population is
    drawn from ``PREFILTER`` × its size candidates filtered by them.  *Warm starts*: the thesis
    gains (4.15) and any given designs (the last run's, the ESC-alone design for ESC + QD) are
    in the initial population and among the finalists.

Parameterisation (constraints hold by construction where possible)
    x = [log10 k, u_a, ω_1, ω_2, δφ, log10 h, log10 p_c] (+ log10 h_w with a
    ``tuner.highpass_range``); both channels share δφ (the beam and sway are symmetric in
    el/x-el), ``a_p = a_min + u_a (min(accel_max[p]/ω_p², a_max) − a_min)`` so the acceleration
    and amplitude limits always hold, ω_p is snapped to the ``omega_grid`` (commensurate
    dithers ⇒ a common period for the Floquet test), and ``φ_p = −∠(G_act(jω_p) Y(jω_p)) + δφ``
    (nominal actuator, Y the output path).  Without a high-pass both channels share k; with
    one, k is channel 1's and channel 2's makes the two diagonal gains M_pp of the averaged
    loop (4.2) equal (M is linear in k once the high-pass removes the self-dither), so a
    channel at a higher dither frequency — a smaller |G_act(jω)| — does not adapt more slowly.
    Resonance, separation and the family's stability margins are penalised (an infeasible
    point scores above every feasible one and is never simulated).

Modes
    ``mode`` may be one mode or several: with ``("esc+qd", "esc")`` one design is scored on
    the scenarios of both (a design that keeps lock whether or not the QD feed-forward is on),
    and its score is the mean of the two modes' robust scores — each mode keeps its own CVaR
    tail (pooled, ESC alone's lower signals would fill the whole tail).  A scenario of both
    modes whose runs do not depend on the mode (:func:`~qftsynth.gbt.esc.cases.mode_independent`)
    runs once.  :func:`refine` then gives a mode a design of its own, the best in that mode of
    the finalists and of a local search around the shared design: ESC alone follows the whole
    sway and wants a faster loop than ESC + QD, whose feed-forward removes most of it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import differential_evolution

from qftsynth.gbt.esc.cases import NOMINAL, cases_for, mode_independent, simulate_case
from qftsynth.gbt.esc.design import ESCDesign, compensating_phase
from qftsynth.gbt.esc.scenario import Scenario
from qftsynth.gbt.esc.stability import (
    averaged_matrix,
    averaged_poles,
    family_margins,
    same_frequency,
)
from qftsynth.parallel import Executor, parallel_map
from qftsynth.progress import progress

__all__ = [
    "TuneResult",
    "Constraints",
    "Fidelity",
    "check_constraints",
    "decode",
    "encode",
    "tune",
    "refine",
    "mode_runs",
    "objective",
    "case_scores",
    "robust_score",
    "score_designs",
    "feasibility",
    "full_fidelity",
    "final_fidelity",
    "screen_fidelity",
    "default_start",
]

#: Candidates drawn per population member before the feasibility filter (see :func:`tune`).
PREFILTER = 10
#: Largest commanded dither searched: a few beam widths of command would lose lock anyway.
A_MAX = 20.0 * math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Constraints:
    """Constraint values of one design (each ``ok`` when the named limit is met)."""

    accel: tuple[float, float]  # a_p ω_p² / accel_max[p]  (≤ 1)
    amplitude: tuple[float, float]  # a_p / amplitude_min      (≥ 1)
    omega_min: tuple[float, float]  # ω_p / ω_min              (≥ 1)
    resonance: float  # min |ω_p + ω_q − ω_r|    (≥ margin)
    separation: float  # |ω_1 − ω_2| (0 or ≥ separation_min)
    max_real_pole: float  # ≤ −stability_margin
    violations: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.violations


def check_constraints(sc: Scenario, d: ESCDesign) -> Constraints:
    """Evaluate every constraint of the tuning problem for ``d``.

    Parameters
    ----------
    sc : Scenario
        Its ``tuner`` table holds the limits.
    d : ESCDesign
        The design evaluated.

    Returns
    -------
    Constraints
        Each constraint's value relative to its limit and the names of those violated.
    """
    lim = sc.limits
    tol = 1e-9
    acc = _per_axis(lambda p: d.a[p] * d.omega[p] ** 2 / lim.accel_max[p])
    amp = _per_axis(lambda p: d.a[p] / lim.amplitude_min)
    omn = _per_axis(lambda p: d.omega[p] / lim.omega_min)
    w = d.omega
    res = min(abs(w[p] + w[q] - w[r]) for p in range(2) for q in range(2) for r in range(2))
    sep = abs(w[0] - w[1])
    lam = averaged_poles(sc, d)
    mre = float(np.max(lam.real))
    v = []
    if any(x > 1 + tol for x in acc):
        v.append("dither acceleration a_p*omega_p^2 above limit")
    if any(x < 1 - tol for x in amp):
        v.append("dither amplitude below amplitude_min")
    if any(x < 1 - tol for x in omn):
        v.append("dither frequency below omega_min")
    if res < lim.resonance_margin - tol:
        v.append("dither resonance omega_p + omega_q = omega_r within margin")
    if same_frequency(w[0], w[1]):
        if abs(math.remainder(d.dither_phase[1] - d.dither_phase[0], math.pi)) < math.pi / 2 - 1e-6:
            v.append("equal dither frequencies need quadrature dither phases")
    elif sep < lim.separation_min - tol:
        v.append("dither frequencies too close (beat inside the averaging band)")
    if mre > -lim.stability_margin:
        v.append("averaged stability test fails the margin")
    return Constraints(acc, amp, omn, res, sep, mre, tuple(v))


def _per_axis(f: Callable[[int], float]) -> tuple[float, float]:
    """``(f(0), f(1))``: the value of each of the two axes."""
    return f(0), f(1)


def _snap(w: float, grid: float) -> float:
    return round(w / grid) * grid


def decode(sc: Scenario, x) -> ESCDesign:
    """Decision vector → design (see the module doc for the parameterisation)."""
    lk, ua, w1, w2, dphi, lh, lpc = (float(v) for v in x[:7])
    hw = 10.0 ** float(x[7]) if sc.tuner.highpass_range is not None else 0.0
    lim = sc.limits
    g = sc.tuner.omega_grid
    wmin = math.ceil(lim.omega_min / g - 1e-9) * g
    w = (w1, w2)
    om = _per_axis(
        lambda p: min(max(wmin, _snap(w[p], g)), math.floor(_omega_max(sc, p) / g + 1e-9) * g)
    )
    h, pc, k = 10.0**lh, 10.0**lpc, 10.0**lk
    a = []
    for p in range(2):
        amax = min(lim.accel_max[p] / om[p] ** 2, A_MAX)
        a.append(lim.amplitude_min + min(max(ua, 0.0), 1.0) * max(amax - lim.amplitude_min, 0.0))
    phi = _per_axis(lambda p: compensating_phase(sc.plant, om[p], h, hw) + dphi)
    d = ESCDesign(
        k=(k, k),
        a=(a[0], a[1]),
        omega=om,
        dither_phase=(0.0, math.pi / 2),
        demod_phase=phi,
        washout=h,
        lowpass=pc,
        highpass=hw,
    )
    if hw > 0.0:
        M = averaged_matrix(sc, d)
        if M[0, 0] > 0.0 and M[1, 1] > 0.0:
            d = replace(d, k=(k, k * float(M[0, 0] / M[1, 1])))
    return d


def _omega_max(sc: Scenario, p: int) -> float:
    """Highest dither frequency of channel p at which a_min still meets the acceleration limit."""
    lim = sc.limits
    return min(lim.omega_max, math.sqrt(lim.accel_max[p] / lim.amplitude_min))


def _bounds(sc: Scenario) -> list[tuple[float, float]]:
    t, lim = sc.tuner, sc.limits
    out = [
        (math.log10(t.k_range[0]), math.log10(t.k_range[1])),
        (0.0, 1.0),
        (lim.omega_min, _omega_max(sc, 0)),
        (lim.omega_min, _omega_max(sc, 1)),
        t.demod_offset_range,
        (math.log10(t.washout_range[0]), math.log10(t.washout_range[1])),
        (math.log10(t.lowpass_range[0]), math.log10(t.lowpass_range[1])),
    ]
    if t.highpass_range is not None:
        out.append((math.log10(t.highpass_range[0]), math.log10(t.highpass_range[1])))
    return out


# --------------------------------------------------------------------------- robust objective


@dataclass(frozen=True)
class Fidelity:
    """How a design is scored: horizon, averaging window, step and wind seeds."""

    horizon: float
    window: tuple[float, float]
    dt: float
    seeds: tuple[int, ...]


def full_fidelity(sc: Scenario, seeds=None) -> Fidelity:
    """The scenario's evaluation settings on ``seeds`` (default the training seeds)."""
    ev = sc.evaluation
    return Fidelity(ev.horizon, ev.window, ev.dt, tuple(ev.train_seeds if seeds is None else seeds))


def final_fidelity(sc: Scenario) -> Fidelity:
    """How the tuner scores its finalists: the evaluation horizon and window on every training
    seed, at the screening step ``tuner.screen_dt``.

    The middle level of the multi-fidelity scheme (screening → finalists → held-out report at
    ``evaluation.dt``): the finalists are ranked over the whole window and every seed, where
    the ranking is decided, at half the cost of the evaluation step.  Measured (seeds 0, 1;
    pointed, actuator ×0.8, wind ×1.5): the 1 ms and 2 ms mean signals differ by ≤ 1.3e-4 for
    a design that stays locked, by up to 6e-3 where a run loses lock for a while (ESC alone at
    ×0.8; the thesis gains) — a ranking approximation only; every figure the CLI reports is
    re-simulated at ``evaluation.dt`` on the held-out seeds.
    """
    ev = sc.evaluation
    return Fidelity(ev.horizon, ev.window, sc.tuner.screen_dt, tuple(ev.train_seeds))


def screen_fidelity(sc: Scenario) -> Fidelity:
    """The short-horizon screening settings of ``[tuner]`` (first ``screen_seeds`` seeds).

    When ``screen_horizon`` is not shorter than ``evaluation.horizon`` the screening runs use
    the evaluation horizon and window (at ``screen_dt``).
    """
    t, ev = sc.tuner, sc.evaluation
    if t.screen_horizon >= ev.horizon:
        # a scenario shorter than the screening horizon is screened over its own window
        return Fidelity(ev.horizon, ev.window, t.screen_dt, tuple(ev.train_seeds[: t.screen_seeds]))
    return Fidelity(
        t.screen_horizon, t.screen_window, t.screen_dt, tuple(ev.train_seeds[: t.screen_seeds])
    )


def case_seeds(case, seeds) -> tuple[int, ...]:
    """Seeds of the runs of ``case``: the seed list, cycled to cover every initial offset."""
    n = max(len(seeds), len(case.initial_offsets or ()))
    return tuple(seeds[j % len(seeds)] for j in range(n))


def case_scores(
    sc: Scenario, d: ESCDesign, mode: str, fid: Fidelity, cases=None
) -> list[np.ndarray]:
    """Mean signal over ``fid.window`` (or the scenario's own ``window``) of every run, one
    array per scenario of the family.

    A scenario with more initial offsets than seeds runs once per offset (seeds cycled, see
    :func:`case_seeds`).  Lost lock or a diverged run scores 0 (a non-finite signal cannot be
    averaged).
    """
    cases = cases_for(sc, mode) if cases is None else cases
    out = []
    for c in cases:
        # a scenario with its own window ends there: nothing later is scored
        horizon = min(fid.horizon, c.window[1]) if c.window else fid.horizon
        r = simulate_case(
            sc, d, c, case_seeds(c, fid.seeds), mode, horizon=horizon, dt=fid.dt, record=False
        )
        f = r.mean_signal(c.window or fid.window)
        out.append(np.where(np.isfinite(f), f, 0.0))
    return out


def objective(
    sc: Scenario,
    d: ESCDesign,
    seeds,
    mode: str,
    *,
    horizon: float | None = None,
    window: tuple[float, float] | None = None,
) -> np.ndarray:
    """Mean signal over the window for each seed in the nominal loop (pointed start)."""
    ev = sc.evaluation
    fid = Fidelity(
        ev.horizon if horizon is None else horizon, window or ev.window, ev.dt, tuple(seeds)
    )
    return case_scores(sc, d, mode, fid, (NOMINAL,))[0]


def robust_score(m, alpha: float, weight: float) -> float:
    """``(1 − weight)·mean(m) + weight·CVaR_alpha(m)``, CVaR = mean of the worst ⌈α·N⌉ values.

    The CVaR term puts a floor under the worst scenarios and seeds (a design that loses lock
    in one scenario cannot buy it back with a slightly higher signal everywhere else), the
    mean keeps the typical performance in view.
    """
    v = np.sort(np.concatenate([np.ravel(np.asarray(x, float)) for x in m]))
    n_tail = max(1, math.ceil(alpha * v.size))
    return float((1.0 - weight) * v.mean() + weight * v[:n_tail].mean())


def modes_of(mode) -> tuple[str, ...]:
    """``mode`` as a tuple of modes (one mode, or several scored together)."""
    return (mode,) if isinstance(mode, str) else tuple(mode)


def feasibility(sc: Scenario, d: ESCDesign, mode) -> tuple[Constraints, dict[str, float]]:
    """Constraints of the nominal design plus the averaged-stability margin (max Re of (4.2))
    of every actuator/beam model of ``mode``'s family (of the whole family for several modes)."""
    ms = modes_of(mode)
    return check_constraints(sc, d), family_margins(sc, d, ms[0] if len(ms) == 1 else None)


def _is_feasible(sc: Scenario, c: Constraints, margins: dict[str, float]) -> bool:
    return c.ok and max(margins.values()) <= -sc.limits.stability_margin


def _score_job(args) -> tuple[list[np.ndarray], float]:
    sc, d, mode, fid = args
    c0 = time.process_time()
    out: list[np.ndarray] = []
    done: dict = {}
    for m in modes_of(mode):
        for c in cases_for(sc, m):
            # a scenario in several modes whose runs do not depend on the mode runs once
            if not (mode_independent(c) and c in done):
                done[c] = case_scores(sc, d, m, fid, (c,))[0]
            out.append(done[c])
    return out, time.process_time() - c0


def score_designs(
    sc: Scenario, designs, mode, fid: Fidelity, n_jobs: int = 1, cpu: list[float] | None = None
) -> list[list[np.ndarray]]:
    """:func:`case_scores` of several designs, in parallel worker processes (order kept); for
    several modes, the scenario lists of each mode one after the other.

    ``cpu``, if given, gets the CPU seconds of the simulations that ran in worker processes
    appended (measured there: a worker's time is not in this process's ``process_time``;
    serial runs are, so they are not added twice).
    """
    ex = Executor(workers=max(1, min(n_jobs, len(designs))))
    res = parallel_map(_score_job, [(sc, d, mode, fid) for d in designs], ex)
    if cpu is not None and not ex.is_serial and len(designs) > 1:
        cpu.append(sum(c for _, c in res))
    return [m for m, _ in res]


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    design : ESCDesign
    mode : str
    score : float
        Robust score (:func:`robust_score`; for several modes the mean of each mode's) over
        the training scenarios × seeds at the
        finalists' fidelity (:func:`final_fidelity` unless ``full`` was given).
    train_mean : float
        Plain mean over the same scenarios × seeds.
    train_per_case : dict
        Scenario name (``"mode: name"`` for several modes) → per-seed mean signals (training
        seeds, at the finalists' fidelity).
    constraints : Constraints
    margins : dict
        Max real part of the averaged poles for every actuator/beam model (≤ −margin).
    evaluations : dict
        ``{"screen": n, "full": n}`` distinct designs simulated at each fidelity.
    seconds : float
        Wall time.
    cpu_seconds : float
        CPU time of this process plus that of the simulations run in worker processes.
    worker_cpu_seconds : float
        The worker processes' part of ``cpu_seconds``.
    history : tuple of float
        Screening robust score of every feasible design in evaluation order.
    warm_start_scores : tuple of float
        Full-fidelity robust score of each (feasible) warm start, NaN if infeasible (empty
        for :func:`refine`).
    finalists : tuple of ESCDesign
        Every design scored at the finalists' fidelity (the result is one of them).
    finalist_runs : tuple
        For each finalist, its per-scenario runs (``train_per_case``'s order).
    finalist_scores : tuple of float
        For each finalist, its robust score (the one ``score`` is the best of).
    """

    design: ESCDesign
    mode: str | tuple[str, ...]
    score: float
    train_mean: float
    train_per_case: dict
    constraints: Constraints
    margins: dict
    evaluations: dict
    seconds: float
    cpu_seconds: float
    worker_cpu_seconds: float
    history: tuple[float, ...]
    warm_start_scores: tuple[float, ...]
    finalists: tuple[ESCDesign, ...] = ()
    finalist_runs: tuple = ()
    finalist_scores: tuple[float, ...] = ()


def encode(sc: Scenario, d: ESCDesign) -> np.ndarray:
    """Design → decision vector (approximate inverse of :func:`decode`, for warm starts).

    Shared entries (k, amplitude fraction, phase offset) are taken from channel 1.
    """
    lim = sc.limits
    w = d.omega[0]
    amax = min(lim.accel_max[0] / w**2, A_MAX)
    ua = (d.a[0] - lim.amplitude_min) / max(amax - lim.amplitude_min, 1e-30)
    dphi = math.remainder(
        d.demod_phase[0] - compensating_phase(sc.plant, w, d.washout, d.highpass), 2 * math.pi
    )
    x = [
        math.log10(d.k[0]),
        ua,
        d.omega[0],
        d.omega[1],
        dphi,
        math.log10(d.washout),
        math.log10(d.lowpass),
    ]
    b = _bounds(sc)
    if len(b) > 7:
        # a design without a high-pass starts at the weakest one of the range
        x.append(math.log10(d.highpass) if d.highpass > 0.0 else b[7][0])
    return np.clip(x, [v[0] for v in b], [v[1] for v in b])


def default_start(sc: Scenario) -> np.ndarray:
    """The thesis gains (4.15) with a 1″ dither and compensated phase, as a decision vector."""
    from qftsynth.gbt.esc.design import thesis_design

    return encode(sc, thesis_design(sc, sc.thesis.amplitude_text, "compensated"))


def _key(d: ESCDesign) -> tuple:
    return (d.k, d.a, d.omega, d.demod_phase, d.washout, d.lowpass, d.highpass)


class _Scorer:
    """The screening objective of one tuning stage: every candidate is decoded and checked
    once, and every feasible distinct design simulated once (the cache is shared by the
    global and a local stage of the same run).

    Several modes score the mean of the per-mode robust scores, so each mode has its own
    CVaR tail and the weaker mode's runs (ESC alone) do not fill the other one's.
    """

    def __init__(self, sc: Scenario, mode, screen: Fidelity, n_jobs: int):
        self.sc, self.mode, self.screen, self.n_jobs = sc, mode, screen, n_jobs
        self.n_cases = [len(cases_for(sc, m)) for m in modes_of(mode)]
        self.cache: dict[tuple, float] = {}  # design key -> screening cost
        self.designs: dict[tuple, ESCDesign] = {}
        self.xs: dict[tuple, np.ndarray] = {}  # design key -> a decision vector giving it
        self.history: list[float] = []
        self.worker_cpu: list[float] = []

    def score(self, m: list[np.ndarray]) -> float:
        t = self.sc.tuner
        parts, i = [], 0
        for n in self.n_cases:
            parts.append(robust_score(m[i : i + n], t.cvar_alpha, t.cvar_weight))
            i += n
        return float(np.mean(parts))

    def add_finalists(
        self, extra: list[ESCDesign], full: Fidelity, pool: list, full_scores: list, rs: list
    ) -> None:
        """Score ``extra`` at the finalists' fidelity and append them, their runs and their
        robust scores to ``pool``, ``full_scores`` and ``rs``."""
        if extra:
            more = score_designs(self.sc, extra, self.mode, full, self.n_jobs, self.worker_cpu)
            pool += extra
            full_scores += more
            rs += [self.score(m) for m in more]

    def _penalty(self, c: Constraints, margins: dict[str, float]) -> float:
        # infeasible: 1 + a measure of the violation, always worse than any signal (≤ 0)
        worst = max(margins.values()) + self.sc.limits.stability_margin
        return 1.0 + len(c.violations) + max(0.0, worst)

    def costs(self, X: np.ndarray) -> np.ndarray:
        """Vectorised DE objective: X has one candidate per column."""
        sc = self.sc
        X = np.atleast_2d(X.T if X.ndim == 2 else X[None, :])
        todo: dict[tuple, ESCDesign] = {}  # new feasible designs of this batch, by key
        keys = []
        for x in X:
            d = decode(sc, x)
            kd = _key(d)
            keys.append(kd)
            if kd in self.cache or kd in todo:
                continue
            c, margins = feasibility(sc, d, self.mode)
            if not _is_feasible(sc, c, margins):
                self.cache[kd] = self._penalty(c, margins)
                continue
            todo[kd] = d
            self.xs[kd] = np.array(x, float)
        if todo:
            scores = score_designs(
                sc, list(todo.values()), self.mode, self.screen, self.n_jobs, self.worker_cpu
            )
            for (kd, d), m in zip(todo.items(), scores, strict=True):
                s = self.score(m)
                self.cache[kd] = -s
                self.designs[kd] = d
                self.history.append(s)
        return np.array([self.cache[kd] for kd in keys])


#: Options of scipy's differential evolution shared by the global and the local stages.
_DE = {
    "polish": False,
    "tol": 1e-6,
    "mutation": (0.5, 1.0),
    "recombination": 0.7,
    "vectorized": True,
    "updating": "deferred",
}


def _local_stage(
    sc: Scenario,
    sco: _Scorer,
    xb: np.ndarray,
    maxiter: int,
    width: float,
    seed: int,
    de: dict,
    finalists: int,
) -> list[ESCDesign]:
    """Local DE on ``sco``'s screening score in a box of ± ``width`` of the ranges around the
    decision vector ``xb``; returns its best new designs (half as many as ``finalists``, at
    least one), best first.

    The global population spreads a few hundred evaluations over the whole box; near its
    winner the score still improves along directions it missed.  The dither frequencies stay
    the winner's: on their grid a small step is a new common period, and near equal
    frequencies almost every step breaks the separation limit.
    """
    lo, hi = (np.array(v) for v in zip(*_bounds(sc), strict=True))
    seen = set(sco.designs)
    free = np.array([i for i in range(len(lo)) if i not in (2, 3)])
    half = width * (hi - lo)[free]
    rlo, rhi = np.maximum(lo[free], xb[free] - half), np.minimum(hi[free], xb[free] + half)

    def local_costs(Xf: np.ndarray) -> np.ndarray:
        Xf = np.atleast_2d(Xf.T if Xf.ndim == 2 else Xf[None, :])
        X = np.tile(xb, (len(Xf), 1))
        X[:, free] = Xf
        return sco.costs(X.T)

    rng = np.random.default_rng(seed)
    n_loc = max(5, 2 * len(free))
    init_loc = np.vstack(
        [np.clip(xb[free], rlo, rhi), rlo + rng.random((n_loc - 1, len(free))) * (rhi - rlo)]
    )
    differential_evolution(
        local_costs,
        list(zip(rlo, rhi, strict=True)),
        maxiter=maxiter,
        seed=seed,
        init=init_loc,
        **de,
    )
    new = sorted((kd for kd in sco.designs if kd not in seen), key=lambda kd: sco.cache[kd])
    return [sco.designs[kd] for kd in new[: max(1, finalists // 2)]]


def refine(
    sc: Scenario,
    start,
    mode: str,
    *,
    maxiter: int | None = None,
    width: float | None = None,
    seed: int | None = None,
    n_jobs: int | None = None,
    screen: Fidelity | None = None,
    full: Fidelity | None = None,
    finalists: int | None = None,
) -> TuneResult:
    """Local stage for one mode: a design of ``mode``'s own, on ``mode``'s scenarios alone.

    A local differential evolution on ``mode``'s screening score in a box of ± ``width`` of
    each decision variable's range around the start's design (its dither frequencies fixed);
    its best new designs are scored like the finalists, and the result is the best in
    ``mode`` of them and of the start's finalists, so it never scores below any of those.

    The local DE is centred on the shared design, not on the finalist that scores best in
    ``mode``: the shared design won the global search on both modes' scenarios, and around it
    the search for one mode improved more (GBT file: ESC-alone robust score 0.857 → 0.895,
    against 0.859 → 0.866 around the best ESC-alone finalist); the finalists stay candidates,
    so a warm-started re-run keeps each mode's last design if nothing beats it there.

    Parameters
    ----------
    sc : Scenario
    start : TuneResult or ESCDesign
        :func:`tune`'s result (its design is the centre; its finalists, with their runs of
        ``mode`` sliced by :func:`mode_runs`, are candidates, except those that break a
        constraint of ``mode``), or a design alone.
    mode : {"esc+qd", "esc"}
    maxiter, width, seed, n_jobs, finalists : optional
        Default to ``sc.tuner`` (``refine_maxiter``, ``refine_width``, ``seed`` + 1, ...).
    screen, full : Fidelity, optional
        As for :func:`tune`; ``full`` must be the fidelity ``start``'s finalists were scored at.
    """
    t = sc.tuner
    maxiter = t.refine_maxiter if maxiter is None else maxiter
    width = t.refine_width if width is None else width
    seed = t.seed + 1 if seed is None else seed
    n_jobs = t.n_jobs if n_jobs is None else n_jobs
    finalists = t.finalists if finalists is None else finalists
    screen = screen_fidelity(sc) if screen is None else screen
    full = final_fidelity(sc) if full is None else full
    t0, c0 = time.perf_counter(), time.process_time()
    sco = _Scorer(sc, mode, screen, n_jobs)
    if isinstance(start, ESCDesign):
        starts, runs, centre = [start], None, start
    else:
        starts, runs, centre = list(start.finalists), mode_runs(sc, start, mode), start.design
    ok = [_is_feasible(sc, *feasibility(sc, d, mode)) for d in starts]
    pool = [d for d, f in zip(starts, ok, strict=True) if f]
    if not pool:
        from qftsynth.errors import SolverError

        raise SolverError(
            f"every design to refine breaks the constraints of mode {mode!r}",
            tried=["local differential evolution (not started)"],
        )
    if runs is None:
        full_scores = score_designs(sc, pool, mode, full, n_jobs, sco.worker_cpu)
    else:
        full_scores = [list(r) for r, f in zip(runs, ok, strict=True) if f]
    rs = [sco.score(m) for m in full_scores]
    if not any(_key(d) == _key(centre) for d in pool):
        centre = pool[int(np.argmax(rs))]  # the shared design breaks this mode's limits
    if maxiter > 0:
        bar = iter(progress(range(maxiter), total=maxiter, desc=f"refine {mode}"))

        def _cb(*_args, **_kw):
            next(bar, None)
            return False

        known = {_key(d) for d in pool}
        extra = [
            d
            for d in _local_stage(
                sc,
                sco,
                encode(sc, centre),
                maxiter,
                width,
                seed,
                {**_DE, "callback": _cb},
                finalists,
            )
            if _key(d) not in known
        ]
        sco.add_finalists(extra, full, pool, full_scores, rs)
    best = int(np.argmax(rs))
    d = pool[best]
    c, margins = feasibility(sc, d, mode)
    return TuneResult(
        design=d,
        mode=mode,
        score=rs[best],
        train_mean=float(np.mean(np.concatenate(full_scores[best]))),
        train_per_case={
            cs.name: tuple(float(v) for v in row)
            for cs, row in zip(cases_for(sc, mode), full_scores[best], strict=True)
        },
        constraints=c,
        margins=margins,
        evaluations={"screen": len(sco.designs), "full": len(pool)},
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - c0 + sum(sco.worker_cpu),
        worker_cpu_seconds=sum(sco.worker_cpu),
        history=tuple(sco.history),
        warm_start_scores=(),
        finalists=tuple(pool),
        finalist_runs=tuple(tuple(m) for m in full_scores),
        finalist_scores=tuple(rs),
    )


def mode_runs(sc: Scenario, result: TuneResult, mode: str) -> list[list[np.ndarray]]:
    """Per finalist of ``result``, its per-scenario runs of ``mode`` (a slice of
    ``finalist_runs``, whose scenarios are those of each of ``result.mode``'s modes in turn)."""
    ms = modes_of(result.mode)
    if mode not in ms:
        raise ValueError(f"{result.mode!r} did not score mode {mode!r}")
    i = sum(len(cases_for(sc, m)) for m in ms[: ms.index(mode)])
    n = len(cases_for(sc, mode))
    return [list(r[i : i + n]) for r in result.finalist_runs]


def tune(
    sc: Scenario,
    mode: str | tuple[str, ...] = "esc+qd",
    *,
    maxiter: int | None = None,
    popsize: int | None = None,
    seed: int | None = None,
    n_jobs: int | None = None,
    warm_starts=(),
    screen: Fidelity | None = None,
    full: Fidelity | None = None,
    finalists: int | None = None,
) -> TuneResult:
    """Robust tuning over the scenario family (module doc): screen, then score finalists.

    With ``tuner.refine_maxiter`` > 0 and no ``tuner.refine_modes`` a local stage on this
    score follows; with ``refine_modes`` the local stage is :func:`refine`, one per listed
    mode, run by the caller on this function's design (as ``qftsynth esc tune`` does).

    Parameters
    ----------
    sc : Scenario
    mode : {"esc+qd", "esc"} or a tuple of them
        The modes whose scenarios score the design (see Modes in the module doc).
    maxiter, popsize, seed, n_jobs, finalists : int, optional
        Default to ``sc.tuner``.
    warm_starts : iterable of ESCDesign
        Designs put in the initial population and always re-scored at full fidelity (the
        thesis gains are always added), e.g. the last tuned design.
    screen, full : Fidelity, optional
        Screening and finalist scoring settings (defaults :func:`screen_fidelity`,
        :func:`final_fidelity`); tests pass short ones.

    Returns
    -------
    TuneResult
        The best design found, its score and its constraints, and the search's record.
    """
    t = sc.tuner
    maxiter = t.maxiter if maxiter is None else maxiter
    popsize = t.popsize if popsize is None else popsize
    seed = t.seed if seed is None else seed
    n_jobs = t.n_jobs if n_jobs is None else n_jobs
    finalists = t.finalists if finalists is None else finalists
    screen = screen_fidelity(sc) if screen is None else screen
    full = final_fidelity(sc) if full is None else full
    bounds = _bounds(sc)
    lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    t0, c0 = time.perf_counter(), time.process_time()
    sco = _Scorer(sc, mode, screen, n_jobs)
    cache, designs = sco.cache, sco.designs

    from qftsynth.gbt.esc.design import thesis_design

    starts = [thesis_design(sc, sc.thesis.amplitude_text, "compensated"), *warm_starts]
    x_starts = np.array([encode(sc, d) for d in starts])
    rng = np.random.default_rng(seed)
    n_pop = max(5, popsize * len(bounds))
    # The rest of the population: a Latin hypercube (stratified cover of the box) of
    # PREFILTER × n_pop points filtered by the cheap checks (limits and every averaged-stability
    # margin, ~ms each), so that the simulations are spent on designs that can win.  Half of
    # it is the feasible points whose slowest actuator model adapts fastest (the most negative
    # worst-case averaged pole: the zero-cost level of the multi-fidelity scheme), the other
    # half feasible points in hypercube order, to keep the cover.
    n_lhs = PREFILTER * n_pop
    u = (
        rng.permuted(np.tile(np.arange(n_lhs), (len(bounds), 1)), axis=1).T
        + rng.random((n_lhs, len(bounds)))
    ) / n_lhs
    cand = lo + u * (hi - lo)
    checks = [feasibility(sc, decode(sc, x), mode) for x in cand]
    ok = np.array([_is_feasible(sc, *c) for c in checks])
    worst = np.array([max(m.values()) for _, m in checks])
    feas = np.flatnonzero(ok)
    fast = feas[np.argsort(worst[feas], kind="stable")][: n_pop // 2]
    in_fast = set(fast.tolist())
    rest = [i for i in feas if i not in in_fast]
    chosen = np.r_[fast, rest, np.flatnonzero(~ok)][:n_pop].astype(int)
    init = np.vstack([x_starts, cand[np.sort(chosen)]])
    n_gen = max(maxiter, 1) + (t.refine_maxiter if maxiter > 0 and not t.refine_modes else 0)
    bar = iter(progress(range(n_gen), total=n_gen, desc=f"tune {' + '.join(modes_of(mode))}"))

    def _cb(*_args, **_kw):
        next(bar, None)
        return False

    de = {**_DE, "callback": _cb}
    if maxiter > 0:
        differential_evolution(sco.costs, bounds, maxiter=maxiter, seed=seed, init=init, **de)
    else:
        sco.costs(init.T)
    # finalists: best screened designs plus every feasible warm start, at full fidelity
    ranked = sorted(designs, key=lambda kd: cache[kd])[:finalists]
    pool = [designs[kd] for kd in ranked]
    ws_feasible = []
    for d in starts:
        c, margins = feasibility(sc, d, mode)
        ws_feasible.append(_is_feasible(sc, c, margins))
        if ws_feasible[-1] and all(_key(d) != _key(p) for p in pool):
            pool.append(d)
    if not pool:
        from qftsynth.errors import SolverError

        raise SolverError(
            f"no design met the constraints and every averaged-stability margin "
            f"({len(designs)} screened)",
            tried=["differential evolution (screening)"],
        )
    full_scores = score_designs(sc, pool, mode, full, n_jobs, sco.worker_cpu)
    rs = [sco.score(m) for m in full_scores]
    best = int(np.argmax(rs))
    if t.refine_maxiter > 0 and maxiter > 0 and not t.refine_modes:
        # the local stage on the score of every tuned mode (see refine() for one mode)
        extra = _local_stage(
            sc,
            sco,
            sco.xs.get(_key(pool[best]), encode(sc, pool[best])),
            t.refine_maxiter,
            t.refine_width,
            seed + 1,
            de,
            finalists,
        )
        sco.add_finalists(extra, full, pool, full_scores, rs)
        best = int(np.argmax(rs))
    n_screen = len(designs)
    d = pool[best]
    single = len(modes_of(mode)) == 1
    cases = [(m, cs) for m in modes_of(mode) for cs in cases_for(sc, m)]
    ws_scores = []
    for d0, feasible in zip(starts, ws_feasible, strict=True):
        idx = [i for i, p in enumerate(pool) if _key(p) == _key(d0)]
        ws_scores.append(rs[idx[0]] if feasible and idx else float("nan"))
    c, margins = feasibility(sc, d, mode)
    return TuneResult(
        design=d,
        mode=mode,
        score=rs[best],
        train_mean=float(np.mean(np.concatenate(full_scores[best]))),
        train_per_case={
            (cs.name if single else f"{m}: {cs.name}"): tuple(float(v) for v in row)
            for (m, cs), row in zip(cases, full_scores[best], strict=True)
        },
        constraints=c,
        margins=margins,
        evaluations={"screen": n_screen, "full": len(pool)},
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.process_time() - c0 + sum(sco.worker_cpu),
        worker_cpu_seconds=sum(sco.worker_cpu),
        history=tuple(sco.history),
        warm_start_scores=tuple(ws_scores),
        finalists=tuple(pool),
        finalist_runs=tuple(tuple(m) for m in full_scores),
        finalist_scores=tuple(rs),
    )
