"""Prefilter design: the tracking band for |F(jω)| given C, and a fit of the F structure into it.

Given the loop, ``T_L <= |F·T_i| <= T_U`` for every plant ``i`` holds exactly when

    lo(ω) = T_L(ω) / min_i |T_i(jω)|  <=  |F(jω)|  <=  T_U(ω) / max_i |T_i(jω)| = hi(ω)   (S8)

which is non-empty where the spread condition of the C stage holds.  The structure's parameters
are chosen to maximise the smallest *relative* position of ``ln|F|`` inside the band,

    max τ   s.t.   ln|F| − ln lo >= τ·(ln hi − ln lo),   ln hi − ln|F| >= τ·(ln hi − ln lo)   (S9)

(τ = 1/2 is the band's centre line; relative because the band closes as ω → 0).  For all-pole
prefilters with a fixed numerator ``|F|^{-2} = |den(jω)|²/|num|²`` is *linear* in the
coefficients of ``den(s)·den(−s)``, so (S9) with τ fixed is a linear feasibility problem; the
general case is a small smooth program (SLSQP from a seeded grid of starts), which also covers
the all-pole case to the accuracy the checker needs.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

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
    lo = spec.lower.magnitude(omega) / mag.min(axis=0) if spec.lower is not None else \
        np.full(omega.size, 1e-12)
    hi = spec.upper.magnitude(omega) / mag.max(axis=0) if spec.upper is not None else \
        np.full(omega.size, 1e12)
    return TrackingBand(omega, lo, hi)


def _tau(structure: Structure, z: np.ndarray, band: TrackingBand) -> np.ndarray:
    F = np.abs(structure.frequency_response(band.omega, structure.from_scaled(z)))
    lf, llo, lhi = np.log(F + 1e-300), np.log(band.lo), np.log(band.hi)
    width = np.maximum(lhi - llo, 1e-12)
    return np.minimum(lf - llo, lhi - lf) / width


def fit_prefilter(structure: Structure, band: TrackingBand, *, seed: int = 0,
                  grid: int = 7) -> PrefilterFit:
    """Fit the prefilter structure into the band by (S9).

    Deterministic for a given ``seed``: starts from a grid of ``grid`` points per parameter in
    the scaled box (at most 400 evaluated), refines the best three with SLSQP.
    """
    from scipy.optimize import minimize

    lo, hi = structure.scaled_bounds()
    n = lo.size
    if n == 0:
        t = _tau(structure, np.zeros(0), band)
        k = int(np.argmin(t))
        return PrefilterFit(structure.from_scaled([]), float(t[k]), float(band.omega[k]))
    axes = [np.linspace(a, b, grid) for a, b in zip(lo, hi)]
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
        res = minimize(lambda x: -x[n], x0, method="SLSQP", constraints=[cons],
                       bounds=list(zip(lo, hi)) + [(-10.0, 1.0)],
                       options={"maxiter": 200, "ftol": 1e-10})
        t = float(np.min(_tau(structure, np.clip(res.x[:n], lo, hi), band)))
        if t > best_t:
            best_z, best_t = np.clip(res.x[:n], lo, hi), t
    tt = _tau(structure, best_z, band)
    k = int(np.argmin(tt))
    return PrefilterFit(structure.from_scaled(best_z), best_t, float(band.omega[k]))


def band_grid(spec: Spec, omega_range: tuple[float, float], points: int = 300) -> np.ndarray:
    """Log grid of the tracking band inside the checked range."""
    lo, hi = omega_range
    if spec.band is not None:
        lo, hi = max(lo, spec.band[0]), min(hi, spec.band[1])
    return np.logspace(math.log10(lo), math.log10(hi), points)
