"""Seeded loop-shaping starts of a controller stage (:func:`heuristic_starts`).

Random shapes of the structure, each with its best gain from a scan of the gain line
(:func:`~.rows.gain_scan`), ranked by excess over the design set's rows and stability.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..structures import Structure, gain_group, gain_parameter
from .oracle import MeasuredStability, StabilityOracle
from .rows import gain_scan

__all__ = ["heuristic_starts"]


#: decades below a [0, hi] range's upper end over which every other random start is drawn
LOG_DECADES = 6.0


def _group_factors(
    structure: Structure, inner: list, group: list, z: np.ndarray, base: dict, n: int
) -> np.ndarray:
    """ln λ of ``n`` log-spaced gain factors λ that keep every parameter of the gain group
    inside its range (a range from 0 gets LOG_DECADES decades below its end); [0] when the
    group is all zero."""
    vals = structure.from_scaled(z, base)
    lo_f, hi_f = -np.inf, np.inf
    for j in group:
        name = inner[j]
        v = vals[name]
        a, b = structure.ranges[name]
        if v == 0:
            continue
        lo_j, hi_j = sorted((a / v, b / v))
        if lo_j <= 0:
            lo_j = hi_j * 10.0**-LOG_DECADES
        lo_f, hi_f = max(lo_f, math.log(lo_j)), min(hi_f, math.log(hi_j))
    if not np.isfinite(lo_f) or not np.isfinite(hi_f) or lo_f > hi_f:
        return np.zeros(1)
    return np.linspace(lo_f, hi_f, n)


def _scaled_group(vals: dict, names: list, lam: float, structure: Structure) -> dict:
    """``vals`` with the gain group's parameters multiplied by ``lam`` (clipped to their
    ranges against rounding)."""
    out = dict(vals)
    for n in names:
        a, b = structure.ranges[n]
        out[n] = float(min(max(vals[n] * lam, a), b))
    return out


def heuristic_starts(
    structure: Structure,
    inner: Sequence[str],
    base: dict,
    omega: np.ndarray,
    build_rows,
    oracle: StabilityOracle | MeasuredStability,
    *,
    seed: int,
    n_random: int = 40,
    keep: int = 3,
    merit: Callable | None = None,
    deadline: float | None = None,
    thorough: bool = True,
) -> list[dict]:
    """Seeded loop-shaping starts: random shapes, each with its best gain, ranked.

    Every candidate's gain parameter (if the structure has one) is scanned over a log grid so
    that the shape, not the gain, is what is sampled: as in hand loop shaping, the gain chosen
    is the *lowest-cost* one meeting every row, or else the one with the least excess.
    Candidates are ranked by (excess clipped at 0, objective) and the best ``keep``
    closed-loop-stable ones returned; when fewer are stable, the stabilisation search
    (:func:`qftsynth.synth.stabilize.stabilising_points`, quick unless ``thorough``)
    supplies the rest.  The list is empty only when no stabilising point was found.
    """
    inner = list(inner)
    lo_all, hi_all = structure.scaled_bounds()
    idx = [structure.free_parameters.index(n) for n in inner]
    lo, hi = lo_all[idx], hi_all[idx]
    z_base = structure.to_scaled(base)
    rng = np.random.default_rng(seed)
    # screening budget: about 5e7 row evaluations whatever the template size
    n_rows = max(1, build_rows(np.ones(omega.size, complex), np.ones(omega.size, complex)).size)
    n_gain = 33 if n_rows * 33 * n_random <= 5e7 else 17
    n_random = int(min(n_random, max(8, 5e7 // (n_rows * n_gain))))
    pts = [z_base[idx]] + list(lo + (hi - lo) * rng.random((n_random, len(idx))))
    # a range [0, hi] is searched on a linear scale, where uniform draws are all of hi's order
    # (a PI gain ki = [0, 100] drawn near 50): every other draw spreads such parameters over
    # LOG_DECADES decades below hi instead, as a positive range's log scale would
    from_zero = [
        j for j, n in enumerate(inner) if structure.ranges[n][0] == 0 < structure.ranges[n][1]
    ]
    for k in range(2, len(pts), 2) if from_zero else ():
        for j in from_zero:
            pts[k][j] = hi[j] * 10.0 ** (-LOG_DECADES * rng.random())
    g = gain_parameter(structure, inner)
    gi = inner.index(g) if g is not None else None
    # without a single gain parameter, a group of parameters that scale the numerator together
    # (kp, ki, kd) is the gain: scanned by multiplying all of them by one factor, where one of
    # them ranges from 0 (no log scale then tells the search which size to try; structures
    # with positive ranges keep their searches as they were)
    group = (
        [inner.index(n) for n in gain_group(structure, inner)] if gi is None and from_zero else []
    )
    if not any(j in from_zero for j in group):
        group = []
    s = 1j * omega
    merit = merit or (lambda num, den: 0.0)
    scored = []
    for zi in pts:
        z = z_base.copy()
        z[idx] = zi
        num, den, _, _ = structure.coefficients_scaled(z)
        X, Y = np.polyval(num, s), np.polyval(den, s)
        if gi is not None:
            factors = np.linspace(lo[gi] - zi[gi], hi[gi] - zi[gi], n_gain)
        elif group:
            factors = _group_factors(structure, inner, group, z, base, n_gain)
        else:
            factors = np.zeros(1)
        cands = [
            (max(float(m), 0.0), merit(num * math.exp(f), den), f)
            for f, m in zip(factors, gain_scan(build_rows, X, Y, factors), strict=True)
        ]
        best = min(cands, key=lambda c: (c[0], c[1]))
        if gi is not None:
            z[idx[gi]] += best[2]
        vals = structure.from_scaled(z, base)
        if group and best[2] != 0.0:
            vals = _scaled_group(vals, [inner[j] for j in group], math.exp(best[2]), structure)
        scored.append((best[0], best[1], vals))
    scored.sort(key=lambda t: (t[0], t[1]))
    out: list[dict] = []
    for _, _, vals in scored:
        num, den, _, _ = structure.coefficients_scaled(structure.to_scaled(vals))
        if oracle(num, den):
            out.append(vals)
        if len(out) >= keep:
            break
    measured = hasattr(oracle, "measured_unstable")
    if len(out) < keep and (getattr(oracle, "n", 0) > 0 or measured):
        # shaping must start inside the stabilising set: an unstable start can meet every
        # row and still prove nothing (open-loop unstable, NMP and delayed families)
        from .stabilize import stabilising_points

        stab = stabilising_points(
            structure,
            inner,
            base,
            oracle,
            seed=seed,
            want=keep - len(out),
            deadline=deadline,
            thorough=thorough,
        )
        out.extend(stab.points if stab.best_abscissa < 0 else ())
    if not out and measured:
        # no start passes the measured plants' Nyquist test: the best shapes all the same
        # (the exchange and the checker see to stability from there)
        out = [vals for _, _, vals in scored[:keep]]
    return out
