"""The checker's frequency grid and plant sample: the pieces :func:`check_design` builds its
grid from.

The plant sample (:func:`checker_sample`); the design frequencies and band ends added to the log
grid; the asymptotic tails past every root of the loop and the refinement around lightly
damped roots (docs/architecture.md#known-pitfalls); the limits of the data and the sample time
(what a spec's band or crossover bound leaves unverified); and the validation of the grid's
overrides.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..design import Design
from ..errors import InputError
from ..plants import PlantSet
from ..problem import Problem
from ..specs import Spec

#: how far past the fastest (slowest) pole or zero of the loop a spec without a band is checked
TAIL_FACTOR = 30.0


def asymptotic_tails(
    roots: Sequence[np.ndarray],
    lo: float,
    hi: float,
    limit: tuple[float, float] = (0.0, math.inf),
    per_decade: int = 40,
) -> np.ndarray:
    """Frequencies below ``lo`` and above ``hi`` out to :data:`TAIL_FACTOR` times past the
    slowest and fastest nonzero root (controller, plant members, closed loops), within
    ``limit``.

    A spec without a band holds for every ω: a loop whose crossover or closed-loop peak lies
    outside the configured check range (a pole pushed past its top, a mode below its bottom)
    would otherwise be certified on a grid that never sees the violation.  Past every root of
    a rational loop each map is a monotone power law, so the tails end there.

    Parameters
    ----------
    roots : sequence of ndarray
        Poles and zeros (rad/s, complex) of the controller, the plant members and the closed
        loops; zero and non-finite roots are ignored.
    lo, hi : float
        The ends of the configured check range (rad/s).
    limit : tuple of float
        The frequencies (rad/s) the tails may not pass, e.g. the data's range or π/Ts.
    per_decade : int
        Points per decade of each tail.

    Returns
    -------
    ndarray
        Sorted frequencies (rad/s) below ``lo`` and above ``hi``; empty when no root lies
        outside the range (at most four decades each way).
    """
    r = (
        np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots])
        if roots
        else np.zeros(0)
    )
    wn = np.abs(r[np.isfinite(r)])
    wn = wn[wn > 1e-9]  # integrators computed as tiny roots are not corners
    if wn.size == 0:
        return np.zeros(0)
    parts = []
    # at most four decades each way: what lies further out is a modelling question
    top = min(float(wn.max()) * TAIL_FACTOR, limit[1], hi * 1e4)
    if top > hi * (1 + 1e-9):
        n = max(2, int(math.ceil(per_decade * math.log10(top / hi))) + 1)
        parts.append(np.logspace(math.log10(hi), math.log10(top), n)[1:])
    bottom = max(float(wn.min()) / TAIL_FACTOR, limit[0], lo * 1e-4)
    if 0 < bottom < lo * (1 - 1e-9):
        n = max(2, int(math.ceil(per_decade * math.log10(lo / bottom))) + 1)
        parts.append(np.logspace(math.log10(bottom), math.log10(lo), n)[:-1])
    return np.sort(np.concatenate(parts)) if parts else np.zeros(0)


def refinement_frequencies(
    roots: Sequence[np.ndarray], lo: float = 0.0, hi: float = math.inf, limit: int = 20000
) -> np.ndarray:
    """Extra frequencies around lightly damped roots (ζ < 0.3): open- and closed-loop poles
    and zeros, where magnitudes spike between the points of a log grid
    (docs/architecture.md#known-pitfalls).

    Parameters
    ----------
    roots : sequence of ndarray
        Complex roots in the s-plane (rad/s); only those with positive imaginary part and
        damping ratio ``|ζ| < 0.3`` add points.
    lo, hi : float
        Frequencies (rad/s) outside which no point is returned.
    limit : int
        Most points returned (thinned evenly beyond it).

    Returns
    -------
    ndarray
        Frequencies (rad/s), unsorted: each mode's damped peak, its ±ζ points, its natural
        frequency and ±4ζ around the peak at a relative spacing of ζ/8.
    """
    r = (
        np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots])
        if roots
        else np.zeros(0)
    )
    wn = np.abs(r)
    keep = (wn > lo) & (wn < hi) & (r.imag > 0)
    r, wn = r[keep], wn[keep]
    zeta = -r.real / wn
    keep = np.abs(zeta) < 0.3
    wn, zeta = wn[keep], np.maximum(np.abs(zeta[keep]), 1e-6)
    if wn.size == 0:
        return np.zeros(0)
    # cluster near-identical modes so a family of 2000 members does not add 2000 copies
    key = np.round(np.log(wn) / np.maximum(zeta, 1e-4) / 0.5)
    _, idx = np.unique(np.stack([key, np.round(np.log10(zeta) * 4)]), axis=1, return_index=True)
    wn, zeta = wn[idx], zeta[idx]
    peak = wn * np.sqrt(np.maximum(1 - zeta**2, 0))
    # every mode gets ±4ζ around its damped frequency at a relative spacing of ζ/8 (the
    # half-power width 2ζ holds 16 points) and its peak and ±ζ points exactly.  Modes of a
    # family overlap: their windows are merged and sampled once, at the finest spacing of the
    # modes in the window, instead of once per mode
    parts = [peak, peak * (1 - zeta), peak * (1 + zeta), wn]
    a, b = np.log(peak * np.maximum(1 - 4 * zeta, 0.1)), np.log(peak * (1 + 4 * zeta))
    order = np.argsort(a, kind="stable")
    a, b, step = a[order], b[order], np.log1p(zeta[order] / 8)
    start = 0
    while start < a.size:
        end, right, fine = start + 1, b[start], step[start]
        while end < a.size and a[end] <= right:
            right, fine = max(right, b[end]), min(fine, step[end])
            end += 1
        left = a[start]
        n = int(math.ceil((right - left) / fine)) + 1
        parts.append(np.exp(np.linspace(left, right, n)))
        start = end
    pts = np.concatenate(parts)
    pts = pts[(pts > lo) & (pts < hi)]
    if pts.size > limit:
        pts = np.sort(pts)[:: int(math.ceil(pts.size / limit))]
    return pts


def checker_sample(
    problem: Problem, *, plants: int | None = None, seed: int | None = None
) -> PlantSet:
    """The checker's plant sample of ``problem``: every vertex, a grid and ``plants`` seeded
    random members (default: the problem's ``[check]`` settings), see
    :meth:`~qftsynth.plants.PlantSet.resample`.  A certificate's plant indices refer to it.

    Parameters
    ----------
    problem : Problem
        The problem whose plant set is sampled.
    plants : int, optional
        Random members on top of the vertices and the grid (default: ``[check] plants``).
    seed : int, optional
        Seed of the random members (default: ``[check] seed``).

    Returns
    -------
    PlantSet
        The sample (vertices, grid and random members; model lists and data whole, disks
        by their boundary points).
    """
    opts = problem.check
    return problem.plant.resample(
        random=opts.plants if plants is None else plants, seed=opts.seed if seed is None else seed
    )


def require_sampled_design(problem: Problem, design: Design) -> None:
    """A sampled-data problem is checked on the sampled loop: C (and F) discrete, same Ts."""
    assert problem.sampling is not None, "called on a sampled-data problem only"
    dt = problem.sampling.dt
    for key, f in (("controller", design.controller), ("prefilter", design.prefilter)):
        if f is None:
            continue
        if f.dt is None or abs(f.dt - dt) > 1e-9 * dt:
            have = "continuous" if not f.is_discrete else f"discrete with dt = {f.dt:g} s"
            raise InputError(
                f"the problem is sampled-data (dt = {dt:g} s): the design's "
                f"{key} must be discrete with that sample time, it is {have} "
                "(qftsynth compare discretises a continuous design by Tustin)",
                key=f"{key}.dt",
            )


def with_band_ends(omega: np.ndarray, specs, design_frequencies) -> np.ndarray:
    """``omega`` plus the design frequencies and the finite ends of every spec's band that lie
    inside it.

    A spec often peaks at an end of its band (a tracking bound that stops where the loop is
    still rising), where the refinement around interior peaks does not look: a log grid alone
    steps over such an end (by 0.011 dB on a new user's two-degree-of-freedom problem, whose
    worst tracking excess sat at the band's end, 5 rad/s, between grid points)."""
    ends = [w for spec in specs if getattr(spec, "band", None) is not None for w in spec.band]
    extra = np.array(
        [
            float(w)
            for w in [*design_frequencies, *ends]
            if math.isfinite(w) and omega[0] < w < omega[-1]
        ]
    )
    return np.unique(np.concatenate([omega, extra])) if extra.size else omega


def validate_overrides(points, plants, seed, lo, hi) -> None:
    """The same limits as the problem file's ``[check]``, for API and CLI overrides."""
    for name, v, ok in (
        ("points", points, lambda v: 10 <= v <= 200_000),
        ("plants", plants, lambda v: 0 <= v <= 1_000_000),
        ("seed", seed, lambda v: v >= 0),
    ):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not ok(v):
            raise InputError(f"invalid value {v!r}", key=f"check.{name}")
    if not (0 < lo < hi and math.isfinite(hi)):
        raise InputError(f"invalid frequency range {lo!r}..{hi!r}", key="check")


def damped_frequencies(roots) -> np.ndarray:
    r = (
        np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots])
        if roots
        else np.zeros(0, dtype=complex)
    )
    r = r[np.isfinite(r) & (r.imag > 0)]
    wn = np.abs(r)
    return wn[(wn > 0) & (np.abs(r.real) / np.maximum(wn, 1e-300) < 0.3)]


def unverified_band(spec: Spec, omega: np.ndarray, limit: tuple[float, float]) -> str:
    """Why part of a spec's band could not be checked (sample time, measured range), or ''."""
    if spec.band is None:
        return ""
    lo, hi = spec.band
    if spec.open_band and lo < omega[-1]:
        # checked from lo to the grid end, which the certificate states (see check_design)
        hi = omega[-1]
    if hi > omega[-1] * (1 + 1e-9) or (lo > 0 and lo < omega[0] * (1 - 1e-9)):
        return (
            f"band {lo:g}..{hi:g} rad/s reaches beyond what can be checked "
            f"({omega[0]:.4g}..{omega[-1]:.4g} rad/s): not verified"
        )
    return ""


def unverified_crossover(spec: Spec, limit: tuple[float, float]) -> str:
    """Why a crossover bound cannot be checked (it lies outside the measured data, or above
    0.8·π/Ts of a discrete controller), or ''."""
    cb = spec.crossover
    if cb is None:
        return ""
    bad = [x for x in (cb.lower or ()) if x < limit[0] * (1 - 1e-9)] + [
        x for x in (cb.upper or ()) if x > limit[1] * (1 + 1e-9)
    ]
    if not bad:
        return ""
    return (
        f"crossover bound {bad[0]:g} rad/s lies outside what can be checked "
        f"({limit[0]:.4g}..{limit[1]:.4g} rad/s): not verified"
    )
