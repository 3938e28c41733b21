"""Prefilter design: the tracking band for |F(jω)| given C, and a fit of the F structure into it.

Given the loop, ``T_L <= |F·T_i| <= T_U`` for every plant ``i`` holds exactly when

    lo(ω) = T_L(ω) / min_i |T_i(jω)|  <=  |F(jω)|  <=  T_U(ω) / max_i |T_i(jω)| = hi(ω)   (S8)

which is non-empty where the spread condition of the C stage holds.  The structure's parameters
are chosen to maximise the smallest *relative* position of ``ln|F|`` inside the band,

    max τ   s.t.   ln|F| − ln lo >= τ·(ln hi − ln lo),   ln hi − ln|F| >= τ·(ln hi − ln lo)   (S9)

(τ = 1/2 is the band's centre line; relative because the band closes as ω → 0).  For all-pole
prefilters with a fixed numerator ``|F|^{-2} = |den(jω)|²/|num|²`` is *linear* in the
coefficients of ``den(s)·den(−s)``, so (S9) with τ fixed is a linear feasibility problem.
For all-pole structures of order ≤ 2 (:func:`_allpole_kind`) that is how it is solved
(:func:`_fit_allpole_lp`): with ``q(ω) = |F(jω)|^{-2} = c0 + c1·ω² + c2·ω⁴``,

    q(ω) <= lo(ω)^{-2}·exp(−2τ·W(ω)),   q(ω) >= hi(ω)^{-2}·exp(2τ·W(ω)),   W = ln(hi/lo)   (S10)

are linear in ``c`` for fixed τ, so the largest τ of (S9) over all ``c`` is found by bisection on
τ, one LP (HiGHS) per step; ``c`` is mapped back to the structure's parameters
(``den = a2·s² + a1·s + a0`` with ``a0 = √c0``, ``a2 = √c2``, ``a1 = √(c1 + 2√(c0·c2))``, real
and ≥ 0 — ζ ≥ 0) by :meth:`Structure.fit_coefficients` and accepted when it lies in the ranges
and reproduces τ.  Otherwise — other structures, or an LP optimum outside the structure's image —
the general path is a small smooth program (SLSQP from a seeded grid of starts).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from ..specs import Spec
from ..structures import Structure

__all__ = ["TrackingBand", "tracking_band", "fit_prefilter", "PrefilterFit"]


@dataclass(frozen=True)
class TrackingBand:
    """Band (S8) on a frequency grid; ``lo``/``hi`` are magnitudes."""

    omega: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def width_db(self) -> np.ndarray:
        return 20 * np.log10(self.hi / self.lo)


@dataclass(frozen=True)
class PrefilterFit:
    """Result of (S9): parameter values and the relative margin τ reached (> 0 inside)."""

    values: dict
    tau: float
    worst_omega: float


def tracking_band(spec: Spec, T: np.ndarray, omega: np.ndarray) -> TrackingBand:
    """(S8) from closed loops ``T`` (n_plants, n_freq) on ``omega`` (inside the spec's band)."""
    mag = np.abs(T)
    lo = (
        spec.lower.magnitude(omega) / mag.min(axis=0)
        if spec.lower is not None
        else np.full(omega.size, 1e-12)
    )
    hi = (
        spec.upper.magnitude(omega) / mag.max(axis=0)
        if spec.upper is not None
        else np.full(omega.size, 1e12)
    )
    return TrackingBand(omega, lo, hi)


def _tau(structure: Structure, z: np.ndarray, band: TrackingBand) -> np.ndarray:
    F = np.abs(structure.frequency_response(band.omega, structure.from_scaled(z)))
    lf, llo, lhi = np.log(F + 1e-300), np.log(band.lo), np.log(band.hi)
    width = np.maximum(lhi - llo, 1e-12)
    return np.minimum(lf - llo, lhi - lf) / width


def _q_coefficients(structure: Structure, values) -> np.ndarray | None:
    """``(c0, c1, c2)`` of ``|F(jω)|^{-2} = c0 + c1·ω² + c2·ω⁴``, or None when F is not all-pole
    of order ≤ 2 at ``values``."""
    num, den = structure.rational(values)
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    if num.size != 1 or num[0] == 0 or np.asarray(den).size > 3:
        return None
    a2, a1, a0 = np.concatenate([np.zeros(3 - np.asarray(den).size), den]) / num[0]
    return np.array([a0 * a0, a1 * a1 - 2 * a0 * a2, a2 * a2])


def _allpole_kind(structure: Structure, samples: int = 12, seed: int = 0):
    """Detect, from the rational form, an all-pole prefilter of order ≤ 2 whose ``q``
    coefficients are an invertible reparametrisation of its free parameters.

    Returns ``(free_idx, fixed)``: the indices of the coefficients ``c_k`` that vary over the
    box (as many as free parameters) and the constant values of the others; None otherwise.
    """
    lo, hi = structure.scaled_bounds()
    n = lo.size
    if n == 0 or n > 3:
        return None
    rng = np.random.default_rng(seed)
    zs = [structure.to_scaled(structure.representative())] + [
        lo + (hi - lo) * rng.random(n) for _ in range(samples)
    ]
    found = []
    for z in zs:
        try:
            with np.errstate(all="ignore"):
                c = _q_coefficients(structure, structure.from_scaled(z))
        except Exception:  # noqa: BLE001 - any evaluation failure: not this kind
            return None
        if c is None or not np.all(np.isfinite(c)):
            return None
        found.append(c)
    cs = np.array(found)
    scale = np.max(np.abs(cs), axis=0)
    const = np.max(np.abs(cs - cs[0]), axis=0) <= 1e-9 * np.maximum(scale, 1e-300)
    free_idx = np.flatnonzero(~const)
    if free_idx.size != n:
        return None
    return free_idx, {int(k): float(cs[0, k]) for k in np.flatnonzero(const)}


def _fit_allpole_lp(
    structure: Structure, band: TrackingBand, kind, *, iters: int = 24
) -> PrefilterFit | None:
    """(S10): the largest τ of (S9) over all ``q = c0 + c1·ω² + c2·ω⁴`` by bisection on τ,
    one LP per step; mapped back to the structure's parameters (None when that fails)."""
    from scipy.optimize import linprog

    free_idx, fixed = kind
    w2 = band.omega**2
    phi = np.stack([np.ones_like(w2), w2, w2 * w2], axis=1)  # q = phi @ c
    wref = float(np.exp(np.mean(np.log(band.omega))))
    colscale = wref ** (-2.0 * np.arange(3))  # c_k = v_k·colscale_k
    llo, lhi = np.log(band.lo), np.log(band.hi)
    W = np.maximum(lhi - llo, 1e-12)
    const = phi[:, list(fixed)] @ np.array(list(fixed.values())) if fixed else np.zeros(w2.size)
    A = phi[:, free_idx] * colscale[free_idx]
    # bounds on the coefficients: c0 > 0, c2 >= 0 (|F| finite), c1 of either sign
    vb = [(0.0, None) if k in (0, 2) else (None, None) for k in free_idx]

    def solve(tau: float):
        up = np.exp(-2 * llo - 2 * tau * W)  # q <= up
        dn = np.exp(-2 * lhi + 2 * tau * W)  # q >= dn
        if np.any(up < dn):
            return None
        # rows normalised by their right-hand sides
        Aub = np.vstack([A / up[:, None], -A / dn[:, None]])
        bub = np.concatenate([1 - const / up, -1 + const / dn])
        res = linprog(np.zeros(A.shape[1]), A_ub=Aub, b_ub=bub, bounds=vb, method="highs")
        return res.x * colscale[free_idx] if res.status == 0 else None

    t_lo, t_hi = -1.0, 0.5
    best = solve(t_lo)
    if best is None:
        return None
    for _ in range(iters):
        mid = 0.5 * (t_lo + t_hi)
        x = solve(mid)
        if x is None:
            t_hi = mid
        else:
            t_lo, best = mid, x
    c = np.zeros(3)
    for k, v in fixed.items():
        c[k] = v
    c[free_idx] = best
    if c[0] <= 0 or c[2] < 0:
        return None
    a0, a2 = math.sqrt(c[0]), math.sqrt(c[2])
    disc = c[1] + 2 * a0 * a2
    if disc < -1e-12 * max(abs(c[1]), 1e-300):
        return None  # complex a1: ζ not real
    a1 = math.sqrt(max(disc, 0.0))
    den = np.trim_zeros(np.array([a2, a1, a0]), "f")
    rep = structure.representative()
    num0, den0 = structure.coefficients(rep)
    if den.size != den0.size or num0.size != 1:
        return None
    sign = math.copysign(1.0, num0[0])
    target_num, target_den = np.array([sign / den[0]]), den / den[0]
    lo, hi = structure.scaled_bounds()
    starts = [rep, structure.from_scaled(0.5 * (lo + hi))]
    for x0 in starts:
        values, err = structure.fit_coefficients(target_num, target_den, x0, max_iter=60)
        if err > 1e-7:
            continue
        if not all(
            structure.ranges[k][0] <= v <= structure.ranges[k][1] for k, v in values.items()
        ):
            continue
        tt = _tau(structure, structure.to_scaled(values), band)
        if float(np.min(tt)) < t_lo - 1e-6:
            continue
        k = int(np.argmin(tt))
        return PrefilterFit(values, float(tt[k]), float(band.omega[k]))
    return None


@overload
def fit_prefilter(
    structure: Structure,
    band: TrackingBand,
    *,
    seed: int = ...,
    grid: int = ...,
    method: Literal["auto", "nlp"] = ...,
) -> PrefilterFit: ...
@overload
def fit_prefilter(
    structure: Structure, band: TrackingBand, *, seed: int = ..., grid: int = ..., method: str
) -> PrefilterFit | None: ...
def fit_prefilter(
    structure: Structure, band: TrackingBand, *, seed: int = 0, grid: int = 7, method: str = "auto"
) -> PrefilterFit | None:
    """Fit the prefilter structure into the band by (S9).

    ``method="auto"`` (default) solves all-pole structures of order ≤ 2 by the LPs (S10) and
    falls back to the general path when the structure is of another kind or the LP optimum
    maps outside its ranges; ``"nlp"`` forces the general path; ``"lp"`` returns None unless
    the LP path succeeds.

    General path, deterministic for a given ``seed``: starts from a grid of ``grid`` points per
    parameter in the scaled box (at most 400 evaluated), refines the best three with SLSQP.
    """
    from scipy.optimize import minimize

    if method not in ("auto", "lp", "nlp"):
        raise ValueError(f"unknown method {method!r}")
    lo, hi = structure.scaled_bounds()
    n = lo.size
    if n == 0:
        t = _tau(structure, np.zeros(0), band)
        k = int(np.argmin(t))
        return PrefilterFit(structure.from_scaled([]), float(t[k]), float(band.omega[k]))
    if method != "nlp":
        kind = _allpole_kind(structure, seed=seed)
        fit = _fit_allpole_lp(structure, band, kind) if kind is not None else None
        if fit is not None or method == "lp":
            return fit
    axes = [np.linspace(a, b, grid) for a, b in zip(lo, hi, strict=True)]
    pts = np.array(list(itertools.islice(itertools.product(*axes), 4000)))
    if pts.shape[0] > 400:
        rng = np.random.default_rng(seed)
        pts = pts[np.sort(rng.choice(pts.shape[0], 400, replace=False))]
    pts = np.vstack([structure.to_scaled(structure.representative()), pts])
    scores = np.array([np.min(_tau(structure, z, band)) for z in pts])
    best_z, best_t = pts[int(np.argmax(scores))], float(np.max(scores))
    for k in np.argsort(-scores, kind="stable")[:3]:
        x0 = np.concatenate([pts[k], [scores[k]]])
        cons = {"type": "ineq", "fun": lambda x: _tau(structure, x[:n], band) - x[n]}
        res = minimize(
            lambda x: -x[n],
            x0,
            method="SLSQP",
            constraints=[cons],
            bounds=list(zip(lo, hi, strict=True)) + [(-10.0, 1.0)],
            options={"maxiter": 200, "ftol": 1e-10},
        )
        t_min = float(np.min(_tau(structure, np.clip(res.x[:n], lo, hi), band)))
        if t_min > best_t:
            best_z, best_t = np.clip(res.x[:n], lo, hi), t_min
    tt = _tau(structure, best_z, band)
    k = int(np.argmin(tt))
    return PrefilterFit(structure.from_scaled(best_z), best_t, float(band.omega[k]))


def band_grid(spec: Spec, omega_range: tuple[float, float], points: int = 300) -> np.ndarray:
    """Log grid of the tracking band inside the checked range."""
    lo, hi = omega_range
    if spec.band is not None:
        lo, hi = max(lo, spec.band[0]), min(hi, spec.band[1])
    w = np.logspace(math.log10(lo), math.log10(hi), points)
    # the ends exactly: logspace's last point can round past the band's end (15 comes out as
    # 15.000000000000004), and ``Spec.in_band`` would then drop the end the checker checks
    w[0], w[-1] = lo, hi
    return w
