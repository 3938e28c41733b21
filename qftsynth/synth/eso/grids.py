"""The ESO stages' design grids: log grids refined where the plants and the loop spike.

A bound met on a log grid can be violated between its points near lightly damped modes
(ζ = 0.005 on the GBT; docs/architecture.md, "Known pitfalls"): every grid here adds points
around the plants' lightly damped roots (:func:`design_grid`), the ESO loop's closed-loop
poles (:func:`eso_loop_refinement`) or the current F_o and C_o (:func:`roots_refinement`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ...check import closed_loop_poles, refinement_frequencies, scaled_roots
from ...eso import ExtendedStateObserver
from ...problem import Problem
from ...specs import Spec

__all__ = ["N_GRID", "design_grid", "eso_loop_refinement", "roots_refinement", "spec_band_grid"]

N_GRID = 500
"""Log-spaced points of a stage's band grid (before refinement)."""


def _lightly_damped(problem: Problem, zeta_max: float = 0.3) -> np.ndarray:
    """Natural frequencies and damping of the plants' lightly damped poles and zeros."""
    out = []
    if problem.plant.has_rational_members:
        for m in problem.plant.rational_models():
            for poly in (m.den, m.num):
                r = np.roots(poly) if np.size(poly) > 1 else np.zeros(0)
                r = r[(r.imag > 0)]
                wn = np.abs(r)
                z = -r.real / np.maximum(wn, 1e-300)
                keep = np.abs(z) < zeta_max
                out += list(zip(wn[keep], np.maximum(np.abs(z[keep]), 1e-4), strict=True))
    return np.array(out).reshape(-1, 2)


def design_grid(problem: Problem, lo: float, hi: float, n: int = N_GRID) -> np.ndarray:
    """Log grid on [lo, hi] plus the design frequencies and points around lightly damped roots
    (±4 half-power bandwidths), where |P| spikes between the points of any log grid."""
    w = [np.logspace(math.log10(lo), math.log10(hi), n), np.array(problem.design_frequencies)]
    for wn, z in _lightly_damped(problem):
        w.append(wn * (1 + z * np.linspace(-4, 4, 17)))
    g = np.unique(np.concatenate(w))
    return g[(g >= lo) & (g <= hi)]


def eso_loop_refinement(problem: Problem, eso: ExtendedStateObserver) -> np.ndarray:
    """Points around the lightly damped closed-loop poles of the ESO loop ``P·H1'·H2`` (the
    poles of P_e, 3.9): near the feasibility edge of stage (i) they sit close to the jω axis,
    and model matching and |T| spike there between the points of any fixed grid."""
    if not problem.plant.has_rational_members:
        return np.zeros(0)
    k = eso.h1_prime_h2()
    num, den = (np.atleast_1d(np.asarray(x[0][0], float)) for x in (k.num, k.den))
    return refinement_frequencies(
        [closed_loop_poles(m, num, den) for m in problem.plant.rational_models()]
    )


def roots_refinement(polys: Sequence[ArrayLike]) -> np.ndarray:
    """Points around the lightly damped roots of the given polynomials (F_o's notch, C_o)."""
    return refinement_frequencies([scaled_roots(np.asarray(p, float)) for p in polys])


def spec_band_grid(problem: Problem, spec: Spec, n: int = N_GRID) -> np.ndarray:
    """:func:`design_grid` on the spec's band within the checker's frequency range."""
    lo = max(problem.check.omega_min, spec.band[0] if spec.band else 0.0) or problem.check.omega_min
    hi = min(problem.check.omega_max, spec.band[1] if spec.band else math.inf)
    return design_grid(problem, max(lo, problem.check.omega_min), hi, n)
