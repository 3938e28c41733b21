"""Tuning the ESC by a nonlinear program whose objective is the simulated mean signal.

Problem (issue 5 §5)::

    maximise   mean over training seeds of mean_{t∈window} f(t)
    over       k, a_p, ω_p, φ_p, h, p_c
    subject to a_p ω_p² ≤ accel_max[p],  a_p ≥ amplitude_min,  ω_min ≤ ω_p,
               ω_p + ω_q ≠ ω_r (with a margin), distinct ω_p separated (or equal, quadrature),
               max Re(averaged poles of (4.2)) ≤ −stability_margin.

Why derivative-free (scipy ``differential_evolution``, then Nelder–Mead polish) rather than
CasADi + IPOPT through the simulation: the objective is a 200 s simulation of a loop with a
sharp non-linearity that loses lock (f → 0) outside a basin, so its gradient is uninformative
or explosive across most of the box and the seed average is only piecewise smooth; the
stability constraint is an eigenvalue condition (non-smooth at multiple poles).  A global
population method over a 7-dimensional box copes with both, and every evaluation is one
compiled simulation (~0.1 s per seed).

Parameterisation (constraints hold by construction where possible)
    x = [log10 k, u_a, ω_1, ω_2, δφ, log10 h, log10 p_c]; both channels share k and δφ (the beam
    and sway are symmetric in el/x-el), ``a_p = a_min + u_a (min(accel_max[p]/ω_p², a_max) −
    a_min)`` so the acceleration and amplitude limits always hold, ω_p is snapped to the
    ``omega_grid`` (commensurate dithers ⇒ a common period for the Floquet test), and
    ``φ_p = −∠(G_act(jω_p)/(jω_p + h)) + δφ``.  Resonance, separation and stability are
    penalised (an infeasible point scores above every feasible one).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution, minimize

from qftsynth.esc.design import ESCDesign, compensating_phase
from qftsynth.esc.scenario import Scenario
from qftsynth.esc.simulator import simulate
from qftsynth.esc.stability import averaged_poles, same_frequency
from qftsynth.progress import progress

__all__ = ["TuneResult", "Constraints", "check_constraints", "decode", "tune", "objective"]

#: Largest commanded dither searched: a few beam widths of command would lose lock anyway.
A_MAX = 20.0 * math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Constraints:
    """Constraint values of one design (each ``ok`` when the named limit is met)."""

    accel: tuple[float, float]          # a_p ω_p² / accel_max[p]  (≤ 1)
    amplitude: tuple[float, float]      # a_p / amplitude_min      (≥ 1)
    omega_min: tuple[float, float]      # ω_p / ω_min              (≥ 1)
    resonance: float                    # min |ω_p + ω_q − ω_r|    (≥ margin)
    separation: float                   # |ω_1 − ω_2| (0 or ≥ separation_min)
    max_real_pole: float                # ≤ −stability_margin
    violations: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.violations


def check_constraints(sc: Scenario, d: ESCDesign) -> Constraints:
    """Evaluate every constraint of the tuning problem for ``d``."""
    lim = sc.limits
    tol = 1e-9
    acc = tuple(d.a[p] * d.omega[p] ** 2 / lim.accel_max[p] for p in range(2))
    amp = tuple(d.a[p] / lim.amplitude_min for p in range(2))
    omn = tuple(d.omega[p] / lim.omega_min for p in range(2))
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
    return Constraints(acc, amp, omn, res, sep, mre, tuple(v))  # type: ignore[arg-type]


def _snap(w: float, grid: float) -> float:
    return round(w / grid) * grid


def decode(sc: Scenario, x) -> ESCDesign:
    """Decision vector → design (see the module doc for the parameterisation)."""
    lk, ua, w1, w2, dphi, lh, lpc = (float(v) for v in x)
    lim = sc.limits
    g = sc.tuner.omega_grid
    wmin = math.ceil(lim.omega_min / g - 1e-9) * g
    om = tuple(min(max(wmin, _snap(w, g)), math.floor(_omega_max(sc, p) / g + 1e-9) * g)
               for p, w in enumerate((w1, w2)))
    h, pc, k = 10.0 ** lh, 10.0 ** lpc, 10.0 ** lk
    a = []
    for p in range(2):
        amax = min(lim.accel_max[p] / om[p] ** 2, A_MAX)
        a.append(lim.amplitude_min + min(max(ua, 0.0), 1.0) * max(amax - lim.amplitude_min, 0.0))
    phi = tuple(compensating_phase(sc.plant, w, h) + dphi for w in om)
    return ESCDesign(k=(k, k), a=(a[0], a[1]), omega=om,  # type: ignore[arg-type]
                     dither_phase=(0.0, math.pi / 2), demod_phase=phi,  # type: ignore[arg-type]
                     washout=h, lowpass=pc)


def _omega_max(sc: Scenario, p: int) -> float:
    """Highest dither frequency of channel p at which a_min still meets the acceleration limit."""
    lim = sc.limits
    return min(lim.omega_max, math.sqrt(lim.accel_max[p] / lim.amplitude_min))


def _bounds(sc: Scenario) -> list[tuple[float, float]]:
    t, lim = sc.tuner, sc.limits
    return [(math.log10(t.k_range[0]), math.log10(t.k_range[1])), (0.0, 1.0),
            (lim.omega_min, _omega_max(sc, 0)), (lim.omega_min, _omega_max(sc, 1)),
            t.demod_offset_range,
            (math.log10(t.washout_range[0]), math.log10(t.washout_range[1])),
            (math.log10(t.lowpass_range[0]), math.log10(t.lowpass_range[1]))]


def objective(sc: Scenario, d: ESCDesign, seeds, mode: str, *, horizon: float | None = None,
              window: tuple[float, float] | None = None) -> np.ndarray:
    """Mean signal over the evaluation window for each seed (the tuner's objective terms)."""
    window = window or sc.evaluation.window
    r = simulate(sc, d, seeds, mode, horizon=horizon, record=False)
    f = r.mean_signal(window)
    return np.where(np.isfinite(f), f, 0.0)


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`."""

    design: ESCDesign
    mode: str
    train_mean: float
    train_per_seed: tuple[float, ...]
    constraints: Constraints
    evaluations: int
    seconds: float
    history: tuple[float, ...]


def tune(sc: Scenario, mode: str = "esc+qd", *, seeds=None, maxiter: int | None = None,
         popsize: int | None = None, polish_maxfev: int = 40, horizon: float | None = None,
         window: tuple[float, float] | None = None, seed: int | None = None,
         x0=None) -> TuneResult:
    """Maximise the mean training signal of ``mode`` under the constraints (module doc).

    Parameters
    ----------
    sc : Scenario
    mode : {"esc+qd", "esc"}
    seeds : iterable of int, optional
        Training seeds (default ``sc.evaluation.train_seeds``).
    maxiter, popsize : int, optional
        Differential-evolution budget (default ``sc.tuner``); tests pass small values.
    polish_maxfev : int
        Nelder–Mead evaluations after the global stage (0 = none).
    horizon, window : optional
        Shorter runs for tests; default the scenario's evaluation settings.
    seed : int, optional
        Seed of the optimiser's own random numbers (default ``sc.tuner.seed``).
    x0 : array, optional
        Initial decision vector put in the population.
    """
    seeds = tuple(sc.evaluation.train_seeds if seeds is None else seeds)
    maxiter = sc.tuner.maxiter if maxiter is None else maxiter
    popsize = sc.tuner.popsize if popsize is None else popsize
    seed = sc.tuner.seed if seed is None else seed
    bounds = _bounds(sc)
    cache: dict[tuple, float] = {}
    history: list[float] = []
    t0 = time.perf_counter()

    def cost(x) -> float:
        d = decode(sc, x)
        key = (d.k, d.a, d.omega, d.demod_phase, d.washout, d.lowpass)
        if key in cache:
            return cache[key]
        c = check_constraints(sc, d)
        if not c.ok:
            # infeasible: 1 + a measure of the violation, always worse than any signal
            val = 1.0 + len(c.violations) + max(0.0, c.max_real_pole + sc.limits.stability_margin)
        else:
            val = -float(np.mean(objective(sc, d, seeds, mode, horizon=horizon, window=window)))
        cache[key] = val
        history.append(-val if val <= 0 else float("nan"))
        return val

    if x0 is None:
        x0 = default_start(sc)
    x0 = np.clip(np.asarray(x0, float), [b[0] for b in bounds], [b[1] for b in bounds])
    n_gen = [0]
    bar = iter(progress(range(max(maxiter, 1)), total=max(maxiter, 1), desc=f"tune {mode}"))

    def _cb(*_args, **_kw):
        n_gen[0] += 1
        next(bar, None)
        return False

    res = differential_evolution(cost, bounds, maxiter=maxiter, popsize=popsize, seed=seed,
                                 init="sobol", x0=x0, polish=False, tol=1e-6, mutation=(0.5, 1.0),
                                 recombination=0.7, callback=_cb, updating="immediate")
    best_x, best_f = res.x, res.fun
    if polish_maxfev > 0 and best_f < 0:
        nm = minimize(cost, best_x, method="Nelder-Mead",
                      options={"maxfev": polish_maxfev, "xatol": 1e-3, "fatol": 1e-5,
                               "initial_simplex": _simplex(best_x, bounds)})
        if nm.fun < best_f:
            best_x, best_f = nm.x, nm.fun
    d = decode(sc, best_x)
    per_seed = objective(sc, d, seeds, mode, horizon=horizon, window=window)
    return TuneResult(design=d, mode=mode, train_mean=float(np.mean(per_seed)),
                      train_per_seed=tuple(float(v) for v in per_seed),
                      constraints=check_constraints(sc, d), evaluations=len(cache),
                      seconds=time.perf_counter() - t0, history=tuple(history))


def _simplex(x, bounds):
    x = np.asarray(x, float)
    steps = np.array([0.05 * (b[1] - b[0]) for b in bounds])
    pts = [x]
    for i in range(len(x)):
        y = x.copy()
        y[i] = y[i] + steps[i] if y[i] + steps[i] <= bounds[i][1] else y[i] - steps[i]
        pts.append(y)
    return np.array(pts)


def default_start(sc: Scenario) -> np.ndarray:
    """The thesis gains with a 1″ dither and compensated phase, as a decision vector."""
    th = sc.thesis
    lim = sc.limits
    w = th.omega[0]
    amax = min(lim.accel_max[0] / w**2, A_MAX)
    ua = (th.amplitude_text - lim.amplitude_min) / max(amax - lim.amplitude_min, 1e-30)
    return np.array([math.log10(th.k[0]), ua, th.omega[0], th.omega[1], 0.0,
                     math.log10(th.washout), math.log10(th.lowpass)])
