"""Stabilisation first: controller parameters that stabilise every design plant.

Magnitude rows (S1) say nothing about closed-loop stability, and for a family with open-loop
unstable members, right-half-plane zeros or delays most of the parameter box does not
stabilise every member.  A shaping step started there can meet every row and still leave the
loop unstable — which is no evidence at all about whether the specs can be met.  So before
any shaping the controller is moved into the set of parameters that stabilise the whole
design set, by minimising the largest relative spectral abscissa

    α(θ) = max_i  max_k Re λ_ik(θ) / max_k |λ_ik(θ)|,

over the design plants ``i`` (``λ_ik`` the closed-loop poles; a delay enters through its Padé
approximant, :func:`qftsynth.synth.oracle._rational_for_poles`).  ``α`` is nonsmooth (a max
over plants and over poles), so the search is derivative-free: a seeded global sample of the
scaled box with a scan of the gain parameter, then bounded Nelder–Mead from the best points —
the same idea as HIFOO's minimisation of the spectral abscissa for fixed-order
stabilisation (Burke, Henrion, Lewis & Overton 2006), with direct search in place of
gradient sampling.

References
----------
- Burke, J. V., Henrion, D., Lewis, A. S. and Overton, M. L. (2006). HIFOO - a MATLAB
  package for fixed-order controller design and H∞ optimization. *Proc. 5th IFAC Symposium
  on Robust Control Design*, Toulouse.
- Nelder, J. A. and Mead, R. (1965). A simplex method for function minimization. *The
  Computer Journal* 7(4), 308-313.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..structures import Structure
from ._deadline import Deadline, OutOfTime
from .dsplit import GainSet, line_intervals

__all__ = [
    "Stabilisation",
    "stabilising_points",
    "worst_abscissa",
    "scan_abscissa",
    "scan_minimum",
    "line_parameter",
]

TARGET = 0.05
"""Relative abscissa at which the search stops improving a point (``α <= −TARGET``)."""

ACCEPT = -1e-6
"""A point stabilises the design set when its ``α`` is below this."""

MIN_SHAPES = 16
"""Shapes sampled before the global sample may stop on ``want`` stabilising points."""

QUICK_SHAPES = 32
"""Shapes of a quick search (``thorough=False``): a sample this size and no direct search."""


@dataclass(frozen=True)
class Stabilisation:
    """Outcome of the stabilisation search.

    Attributes
    ----------
    points : tuple of dict
        Stabilising parameter values, most stable first (empty when none was found).
    best_abscissa : float
        Smallest ``α`` reached (negative ⇔ stabilising).
    evaluations : int
        Number of ``α`` evaluations spent.
    """

    points: tuple
    best_abscissa: float
    evaluations: int
    #: why no point of the searched parameters can stabilise the design set, when that is
    #: established rather than only not found (one line parameter alone searched, and its
    #: exact stabilising set over its range empty: :func:`~qftsynth.synth.dsplit.line_intervals`)
    settled: str = ""


def worst_abscissa(structure: Structure, oracle, z: np.ndarray) -> float:
    """``α`` of the controller at scaled coordinates ``z`` (all free parameters)."""
    num, den, _, _ = structure.coefficients_scaled(z)
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        return 1.0
    a = oracle.abscissa(num, den)
    return float(np.max(a)) if a.size else -1.0


def _finite_coefficients(structure: Structure, zs: Sequence[np.ndarray]) -> tuple[list, list[int]]:
    """(num, den) of every point, and the indices of those with finite coefficients (the
    others score 1, as in :func:`worst_abscissa`)."""
    coeffs = [structure.coefficients_scaled(z)[:2] for z in zs]
    ok = [
        i
        for i, (num, den) in enumerate(coeffs)
        if np.all(np.isfinite(num)) and np.all(np.isfinite(den))
    ]
    return coeffs, ok


def scan_abscissa(structure: Structure, oracle, zs: Sequence[np.ndarray]) -> np.ndarray:
    """:func:`worst_abscissa` of several points, their closed loops solved in one stacked
    eigenvalue problem (a gain scan): the same values, point by point."""
    out = np.ones(len(zs))
    coeffs, ok = _finite_coefficients(structure, zs)
    if ok:
        a = oracle.abscissa_many([coeffs[i][0] for i in ok], [coeffs[i][1] for i in ok])
        out[ok] = a.max(axis=1) if a.shape[1] else -1.0
    return out


def scan_minimum(structure: Structure, oracle, zs: Sequence[np.ndarray]) -> tuple[int, float]:
    """``(k, α)`` of the first point of least :func:`worst_abscissa` in a gain scan — the
    ``argmin`` and ``min`` of :func:`scan_abscissa`, without solving every closed loop
    (:meth:`~qftsynth.synth.oracle.StabilityOracle.least_worst`)."""
    if not len(zs):
        raise ValueError("scan_minimum needs at least one point")
    coeffs, ok = _finite_coefficients(structure, zs)
    if not ok:
        return 0, 1.0
    if not getattr(oracle, "n", 0):
        return ok[0], -1.0
    k, a = oracle.least_worst([coeffs[i][0] for i in ok], [coeffs[i][1] for i in ok])
    if a >= 1.0 and len(ok) < len(zs):
        # a tie with the points that score 1 for non-finite coefficients: the first of them
        first_bad = min(set(range(len(zs))) - set(ok))
        return min(ok[k], first_bad), 1.0
    return ok[k], a


def _full(
    z_base: np.ndarray, idx: Sequence[int], zi: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """All scaled parameters: ``z_base`` with the searched ones (``idx``) at ``zi`` (clipped)."""
    z = z_base.copy()
    z[idx] = np.clip(zi, lo, hi)
    return z


def stabilising_points(
    structure: Structure,
    inner: Sequence[str],
    base: dict,
    oracle,
    *,
    seed: int,
    want: int = 3,
    n_random: int = 96,
    deadline: float | None = None,
    thorough: bool = True,
) -> Stabilisation:
    """Up to ``want`` distinct stabilising points of the ``inner`` parameters.

    Parameters
    ----------
    structure : Structure
    inner : sequence of str
        Free parameters searched (the others stay at ``base``).
    base : dict
        Values of the parameters not searched, and the first candidate.
    oracle : StabilityOracle
        Closed-loop poles of the design plants.
    seed : int
        Seed of the global sample; same seed, same points.
    want : int
        Number of stabilising points wanted.
    n_random : int
        Size of the seeded global sample of the box.
    deadline : float, optional
        ``time.monotonic()`` value after which the search stops.
    thorough : bool
        False for a quick search: the first :data:`QUICK_SHAPES` shapes of the same sample
        and no direct search — for callers with many searches to run and a thorough one to
        fall back on (the raced outer grid of :func:`~qftsynth.synth.stages.convex_stage`).
    """
    inner = list(inner)
    if not thorough:
        n_random = min(n_random, QUICK_SHAPES)
    if inner and not getattr(oracle, "n", 0) and hasattr(oracle, "measured_unstable"):
        return _measured_points(
            structure,
            inner,
            base,
            oracle,
            seed=seed,
            want=want,
            n_random=n_random,
            deadline=deadline,
        )
    if not getattr(oracle, "n", 0) or not inner:
        return Stabilisation((dict(base),), -1.0, 0)
    idx, lo, hi, z_base, shapes = _search_box(structure, inner, base, seed, n_random)
    evals = 0
    dl = Deadline.of(deadline)

    def alpha(zi: np.ndarray) -> float:
        nonlocal evals
        # inside a Nelder–Mead run too: one run can take thousands of evaluations
        dl.check()
        evals += 1
        return worst_abscissa(structure, oracle, _full(z_base, idx, zi, lo, hi))

    # global sample; along the gain (or another parameter the coefficients are affine in)
    # every shape gets its exact stabilising set, because stabilisability of unstable
    # families is mostly a matter of enough (or little enough) gain
    g = line_parameter(structure, inner)
    gi = inner.index(g) if g is not None else None
    settled = ""
    scored: list[tuple[float, np.ndarray]] = []
    for i, zi in enumerate(shapes):
        if dl.passed():
            break
        if i >= MIN_SHAPES and sum(a < ACCEPT for a, _ in scored) >= want:
            break
        if gi is None:
            try:
                scored.append((alpha(zi), zi))
            except OutOfTime:
                break
            continue
        gains = _stabilising_gains(
            structure, oracle, _full(z_base, idx, zi, lo, hi), idx[gi], (lo[gi], hi[gi])
        )
        if gains.empty and len(idx) == 1:
            # the line parameter is all there is to search, and no value of its range
            # stabilises the design set: settled, by the boundary crossings, not by a scan
            settled = gains.reason
        # the exact stabilising gains of this shape, or — when there are none — the scan
        # that scores the shape by its least abscissa (the direct search below needs that)
        zgs = _gain_candidates(gains) if not gains.empty else np.linspace(lo[gi], hi[gi], 25)
        scan = []
        for zg in zgs:
            zz = zi.copy()
            zz[gi] = zg
            scan.append(zz)
        evals += len(scan)
        k, value = scan_minimum(structure, oracle, [_full(z_base, idx, zz, lo, hi) for zz in scan])
        scored.append((value, scan[k]))
    scored.sort(key=lambda t: t[0])
    found: list[tuple[float, np.ndarray]] = [(a, zi) for a, zi in scored if a < ACCEPT]
    if settled:
        return Stabilisation((), min([a for a, _ in scored] + [math.inf]), evals, settled)
    if len(found) < want and thorough:
        found += _polish(alpha, scored, lo, hi, want - len(found), deadline)
    out = _ranked_values(structure, z_base, idx, base, found, lo, hi, want)
    best_a = min([a for a, _ in found] + [a for a, _ in scored[:1]] + [math.inf])
    return Stabilisation(out, float(best_a), evals)


def _search_box(
    structure: Structure, inner: Sequence[str], base: dict, seed: int, n_random: int
) -> tuple:
    """``(idx, lo, hi, z_base, shapes)`` of a stabilisation search over ``inner``: their
    indices and scaled bounds, ``base`` scaled, and the seeded global sample of the box
    (``base``'s own point first)."""
    lo_all, hi_all = structure.scaled_bounds()
    idx = [structure.free_parameters.index(n) for n in inner]
    lo, hi = lo_all[idx], hi_all[idx]
    z_base = structure.to_scaled(base)
    rng = np.random.default_rng(seed)
    shapes = [z_base[idx]] + list(lo + (hi - lo) * rng.random((n_random, len(idx))))
    return idx, lo, hi, z_base, shapes


def _ranked_values(
    structure: Structure,
    z_base: np.ndarray,
    idx: Sequence[int],
    base: dict,
    found: list,
    lo: np.ndarray,
    hi: np.ndarray,
    want: int,
) -> tuple:
    """The parameter values of the best ``want`` distinct ``(score, z_searched)`` of
    ``found`` (lowest score first), the parameters not searched at ``base``."""
    found = sorted(found, key=lambda t: t[0])
    out = []
    for zi in _distinct([zi for _, zi in found], lo, hi, want):
        z = z_base.copy()
        z[idx] = zi
        out.append(structure.from_scaled(z, base))
    return tuple(out)


def _measured_points(
    structure: Structure,
    inner: Sequence[str],
    base: dict,
    oracle,
    *,
    seed: int,
    want: int,
    n_random: int,
    deadline: float | None,
) -> Stabilisation:
    """:func:`stabilising_points` for measured plants (no polynomials, no abscissa): sampled
    shapes, each with the exact gains that pass every measured plant's Nyquist test
    (:func:`~qftsynth.synth.dsplit.measured_gain_intervals`), ranked by the width of their
    widest stabilising gain interval (a gain margin of the shape: the wider, the farther from
    instability); without a gain parameter the sampled points are tested as they are."""
    from ..structures import gain_parameter
    from .dsplit import measured_gain_intervals

    idx, lo, hi, z_base, shapes = _search_box(structure, inner, base, seed, n_random)
    g = gain_parameter(structure, inner)
    gi = inner.index(g) if g is not None else None
    found: list[tuple[float, np.ndarray]] = []
    evals = 0
    for i, zi in enumerate(shapes):
        if Deadline.of(deadline).passed():
            break
        if i >= MIN_SHAPES and len(found) >= want:
            break
        z = _full(z_base, idx, zi, lo, hi)
        evals += 1
        if gi is None:
            num, den, _, _ = structure.coefficients_scaled(z)
            if np.all(np.isfinite(num)) and np.all(np.isfinite(den)) and oracle(num, den):
                found.append((-0.0, zi))
            continue
        z1 = z.copy()
        z1[idx[gi]] = 0.0
        num, den, _, _ = structure.coefficients_scaled(z1)
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            continue
        gains = measured_gain_intervals(oracle, num, den, (math.exp(lo[gi]), math.exp(hi[gi])))
        if gains.empty:
            continue
        a, b = max(gains.intervals, key=lambda ab: math.log(ab[1] / ab[0]))
        zz = zi.copy()
        zz[gi] = 0.5 * (math.log(a) + math.log(b))
        found.append((-math.log(b / a), zz))
    out = _ranked_values(structure, z_base, idx, base, found, lo, hi, want)
    return Stabilisation(out, -1.0 if out else 1.0, evals)


def line_parameter(structure: Structure, names: Sequence[str]) -> str | None:
    """A parameter of ``names`` with a positive (log-scaled) range that the controller's
    coefficients are affine in — the gain if the structure has one (``k`` in
    ``k·(s/z+1)/(s/p+1)``), else the first such (``k_i`` in ``k_p + k_i/s``): along it the
    stabilising set is exact (:func:`~qftsynth.synth.dsplit.line_intervals`).  None when no
    parameter qualifies."""
    from ..structures import gain_parameter

    g = gain_parameter(structure, names)
    if g is not None:
        return g
    base = structure.representative()
    n0, d0 = structure.coefficients(base)
    size = (n0.size, d0.size)
    for n in names:
        if not structure.is_log_scaled(n):
            continue
        t = [base[n] * f for f in (1.0, 2.0, 5.0)]
        c = [np.concatenate(structure.coefficients({**base, n: ti}, size)) for ti in t]
        slope = (c[1] - c[0]) / (t[1] - t[0])
        scale = max(float(np.max(np.abs(np.concatenate(c)))), 1e-300)
        if np.any(np.abs(slope) > 1e-12 * scale) and np.allclose(
            c[0] + (t[2] - t[0]) * slope, c[2], rtol=1e-9, atol=1e-12 * scale
        ):
            return n
    return None


def _stabilising_gains(
    structure: Structure, oracle, z: np.ndarray, g: int, zrange: tuple[float, float]
) -> GainSet:
    """The values (in the parameter's own units) of line parameter ``g``
    (:func:`line_parameter`) over the range ``zrange`` (scaled, i.e. ``ln t``) that stabilise
    every plant of ``oracle`` with the other parameters of ``z``: the coefficients are
    ``a + t·b`` along it, and the set is the D-decomposition of that line
    (:func:`~qftsynth.synth.dsplit.line_intervals`)."""
    t_range = (math.exp(zrange[0]), math.exp(zrange[1]))
    z1, z2 = z.copy(), z.copy()
    z1[g], z2[g] = 0.0, math.log(2.0)  # t = 1 and t = 2
    n1, d1, _, _ = structure.coefficients_scaled(z1)
    n2, d2, _, _ = structure.coefficients_scaled(z2)
    if not all(np.all(np.isfinite(c)) for c in (n1, d1, n2, d2)):
        return GainSet((), t_range)
    if np.array_equal(d2, d1) and np.allclose(n2, 2.0 * n1, rtol=1e-12, atol=0.0):
        # a gain: C = t·n1/d1 exactly (the difference of the two points would leave rounding
        # residue in the numerator at t = 0)
        start, slope = (np.zeros_like(n1), d1), (n1, np.zeros_like(d1))
    else:
        slope = (n2 - n1, d2 - d1)
        start = (n1 - slope[0], d1 - slope[1])
    if not (np.any(slope[0]) or np.any(slope[1])):
        return GainSet((), t_range)
    return line_intervals(
        oracle, start, slope, t_range, order=getattr(oracle, "_hot", None) or None
    )


#: positions (fractions of log width) inside a stabilising gain interval where the relative
#: abscissa is compared; the ends themselves lose stability
_INSIDE = (0.1, 0.3, 0.5, 0.7, 0.9)


def _gain_candidates(gains: GainSet, intervals: int = 2) -> np.ndarray:
    """Scaled gains (``ln k``) inside the widest ``intervals`` stabilising intervals."""
    widest = sorted(gains.intervals, key=lambda ab: -math.log(ab[1] / ab[0]))[:intervals]
    return np.array([math.log(a) + f * math.log(b / a) for a, b in widest for f in _INSIDE])


def _polish(
    alpha, scored, lo, hi, want: int, deadline: float | None, starts: int = 6
) -> list[tuple[float, np.ndarray]]:
    """Bounded Nelder–Mead on ``max(α, −TARGET)`` from the best sampled points."""
    from scipy.optimize import minimize

    out = []
    for a0, z0 in scored[:starts]:
        if Deadline.of(deadline).passed():
            break
        if a0 < ACCEPT:
            continue
        try:
            res = minimize(
                lambda z: max(alpha(z), -TARGET),
                z0,
                method="Nelder-Mead",
                bounds=list(zip(lo, hi, strict=True)),
                options={
                    "maxfev": 400 * len(z0),
                    "xatol": 1e-6,
                    "fatol": 1e-9,
                    "initial_simplex": _simplex(z0, lo, hi),
                },
            )
            a = alpha(res.x)
        except OutOfTime:
            break
        if a < ACCEPT:
            out.append((a, np.clip(res.x, lo, hi)))
            if len(out) >= want:
                break
    return out


def _simplex(z0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A start simplex a fifth of the box wide, kept inside the box."""
    n = z0.size
    step = 0.2 * (hi - lo)
    pts = [z0]
    for i in range(n):
        p = z0.copy()
        p[i] = p[i] + step[i] if p[i] + step[i] <= hi[i] else p[i] - step[i]
        pts.append(p)
    return np.array(pts)


def _distinct(
    points: list, lo: np.ndarray, hi: np.ndarray, want: int, min_dist: float = 0.05
) -> list:
    """The first ``want`` points at least ``min_dist`` (box-relative) from each other."""
    width = np.where(hi > lo, hi - lo, 1.0)
    out: list = []
    for p in points:
        if all(np.max(np.abs((p - q) / width)) >= min_dist for q in out):
            out.append(p)
        if len(out) >= want:
            break
    return out
