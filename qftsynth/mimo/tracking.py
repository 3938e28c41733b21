"""Tracking per diagonal element: the loops first, then the diagonal prefilter per channel.

A tracking spec bounds ``FT = T·F`` (``F = diag(f_1, …, f_n)``, the reference → output map)
between ``lower`` and ``upper`` on diagonal elements (and from above on off-diagonal ones).
As in the SISO two-degree-of-freedom design, the synthesis

1. designs the loops (:func:`qftsynth.mimo.synthesis.synthesize_mimo` on the problem
   without its tracking specs) with each diagonal tracking spec turned into a **sufficient
   sensitivity bound** on ``s_ii`` (:func:`spread_bounds`): ``t_ii = 1 − s_ii``, so
   ``|s_ii| <= b`` holds ``|t_ii|`` inside ``[1 − b, 1 + b]`` for every plant, a spread of
   ``(1 + b)/(1 − b)``; ``b = (√ρ − 1)/(√ρ + 1)`` with ``ρ = |U|/|L|`` spends half of the
   allowed spread (in dB) on the plants and leaves the other half to the prefilter fit.  It
   is stated where ``b <= SPREAD_MAX_S`` only (above the loop's bandwidth ``|t_ii| → 0`` and
   no sensitivity bound can hold the spread: there the spread is left to the fit and the
   checker);
2. fits each channel's prefilter structure ``f_i`` of ``[prefilter]`` into the band
   ``max_p |L|/|t_ii| <= |f_i| <= min_p |U|/|t_ii|`` (and ``|f_i| <= |U_ki|/max_p |t_ki|``
   for each bounded off-diagonal element ``(k, i)`` of F·T) over a plant sample of its own
   (:func:`fit_prefilters`, the SISO engine's (S8)–(S9) fit,
   :func:`qftsynth.synth.prefilter.fit_prefilter`);
3. certifies the whole design, loops and prefilter, by the MIMO checker on the original
   problem.

The derived bounds are sufficient conditions: a loop design that misses one proves nothing
about the tracking spec, and a result is returned only when the MIMO checker passes it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, NotFoundError
from ..specs import Tabulated, Weight
from .check import closed_loop_maps, plant_response, plant_sample
from .design import Channel, MimoDesign
from .problem import MimoProblem, MimoSpec

__all__ = [
    "SPREAD_MAX_S",
    "FIT_SEED_OFFSET",
    "spread_bounds",
    "loop_problem",
    "fit_prefilters",
]

SPREAD_MAX_S = 0.7
"""Largest derived sensitivity bound stated (``|t_ii|`` within ``[0.3, 1.7]``): beyond it the
loop is past its bandwidth, where no sensitivity bound holds the spread."""
FIT_POINTS = 400
"""Frequencies of a channel's prefilter band (log-spaced over the tracking band in the check
range, plus the band's ends)."""
FIT_SEED_OFFSET = 7919
"""The fit's plant sample: the checker's grid and as many random members, of another seed."""


def _band_grid(problem: MimoProblem, spec: MimoSpec, points: int = FIT_POINTS) -> np.ndarray:
    lo = max(spec.band[0], problem.check.omega_min)
    hi = min(spec.band[1], problem.check.omega_max)
    if not lo < hi:
        return np.zeros(0)
    return np.geomspace(lo, hi, points)


def spread_bounds(problem: MimoProblem) -> tuple[MimoSpec, ...]:
    """For each diagonal tracking spec with a lower bound, the sufficient bound on ``|s_ii|``
    (module docstring) as an S spec with a tabulated bound, over the frequencies where it is
    at most :data:`SPREAD_MAX_S`."""
    out = []
    for k, s in enumerate(problem.specs):
        if s.map != "FT" or s.lower is None:
            continue
        w = _band_grid(problem, s)
        if w.size == 0:
            continue
        rho = s.bound.magnitude(w) / s.lower.magnitude(w)
        if np.any(rho <= 1.0):
            bad = float(w[int(np.argmax(rho <= 1.0))])
            raise InputError(
                f"the upper bound is not above the lower bound at {bad:.4g} rad/s: no "
                "closed loop meets it",
                key=f"spec[{k}]",
            )
        r = np.sqrt(rho)
        b = (r - 1.0) / (r + 1.0)
        keep = b <= SPREAD_MAX_S
        if keep.sum() < 2:
            continue
        # the contiguous stretches are not needed: the table is read where it is defined
        # and the rows where b > SPREAD_MAX_S get the largest stated value (no constraint)
        bb = np.where(keep, b, SPREAD_MAX_S)
        lo_i, hi_i = int(np.argmax(keep)), int(len(keep) - 1 - np.argmax(keep[::-1]))
        tab = Tabulated(
            omega=tuple(float(x) for x in w[lo_i : hi_i + 1]),
            magnitude=tuple(float(x) for x in bb[lo_i : hi_i + 1]),
            source=f"derived from spec[{k}] (tracking spread)",
        )
        out.append(
            MimoSpec(
                map="S",
                elements=tuple((i, j) for i, j in s.elements if i == j),
                bound=Weight(tab),
                band=(float(w[lo_i]), float(w[hi_i])),
                name=f"tracking spread of '{s.name}' as |s_ii| <= (√ρ−1)/(√ρ+1)",
            )
        )
    return tuple(out)


def loop_problem(problem: MimoProblem) -> MimoProblem:
    """The problem the loops are designed on: the tracking specs replaced by their spread
    bounds (:func:`spread_bounds`), no prefilter."""
    loops = tuple(s for s in problem.specs if s.map != "FT") + spread_bounds(problem)
    if not loops:
        raise InputError(
            "only tracking specs without lower bounds: nothing bounds the loops",
            key="spec",
        )
    return dataclasses.replace(problem, specs=loops, prefilter=None)


def _structure(problem: MimoProblem, i: int):
    from ..structures import Structure

    pf = problem.prefilter
    assert pf is not None
    e = pf.structures[i]
    try:
        return Structure.parse(e.text, {p: list(pf.params[p]) for p in e.parameters})
    except InputError as err:
        raise err.located(key_prefix=f"prefilter.structure[{i}]") from None


def fit_prefilters(
    problem: MimoProblem, design: MimoDesign, *, seed: int = 0
) -> tuple[MimoDesign, list[str]]:
    """Fit each channel's prefilter into its tracking band given the loops of ``design``.

    Returns
    -------
    design, notes
        ``design`` with its prefilter (channels without a tracking spec get ``f_i = 1``),
        and one note per channel with the fit's relative margin τ (> 0: inside the band).

    Raises
    ------
    NotFoundError
        A channel's band is empty somewhere (the loops' spread is wider than the spec
        allows) or its structure does not fit inside (τ <= 0).
    """
    from ..synth.prefilter import TrackingBand, fit_prefilter

    if problem.prefilter is None:
        raise InputError(
            "tracking specs (map FT) need [prefilter] structure for synthesis (one per "
            "channel, designed after the loops)",
            key="prefilter",
        )
    n = problem.size
    _, envs = plant_sample(problem, seed=problem.check.seed + FIT_SEED_OFFSET)
    specs = problem.tracking_specs
    grids = [_band_grid(problem, s) for s in specs]
    omega = np.unique(np.concatenate([g for g in grids if g.size] or [np.zeros(0)]))
    if omega.size == 0:
        return design, ["no tracking band inside the check range: prefilters 1"]
    c = np.array([ch.frequency_response(omega) for ch in design.channels])
    T = np.abs(closed_loop_maps(plant_response(problem, envs, omega), c)["T"])
    lo = np.zeros((n, omega.size))
    hi = np.full((n, omega.size), np.inf)
    for s in specs:
        m = (omega >= s.band[0]) & (omega <= s.band[1])
        U = s.bound.magnitude(omega[m])
        L = None if s.lower is None else s.lower.magnitude(omega[m])
        for i, j in s.elements:
            # (F·T)_ij = t_ij·f_j: the bound on element (i, j) is a bound on f_j
            t = T[:, m, i, j]
            hi[j, m] = np.minimum(hi[j, m], U / np.maximum(t.max(axis=0), 1e-300))
            if L is not None:
                lo[j, m] = np.maximum(lo[j, m], L / np.maximum(t.min(axis=0), 1e-300))
    channels: list[Channel] = []
    notes: list[str] = []
    for j in range(n):
        keep = (lo[j] > 0) | np.isfinite(hi[j])
        if not keep.any():
            channels.append(Channel(num=(1.0,), den=(1.0,)))
            notes.append(f"prefilter {j + 1}: no tracking bound, f = 1")
            continue
        lj = np.where(lo[j] > 0, lo[j], 1e-12)[keep]
        hj = np.where(np.isfinite(hi[j]), hi[j], 1e12)[keep]
        wk = omega[keep]
        if np.any(hj <= lj):
            k = int(np.argmax(lj / hj))
            raise NotFoundError(
                f"prefilter {j + 1}: the loops' spread of |t| is wider than the tracking "
                f"bounds allow at {wk[k]:.4g} rad/s (band {20 * math.log10(lj[k]):.2f} .. "
                f"{20 * math.log10(hj[k]):.2f} dB is empty)",
                reason=f"prefilter {j + 1}: empty tracking band at {wk[k]:.4g} rad/s",
                tried=[f"prefilter {j + 1} fitted after the loops"],
                best=design,
            )
        st = _structure(problem, j)
        fit = fit_prefilter(st, TrackingBand(wk, lj, hj), seed=seed)
        if not fit.tau > 0:
            raise NotFoundError(
                f"prefilter {j + 1}: its structure does not fit inside the tracking band "
                f"(relative margin {fit.tau:.3g} at {fit.worst_omega:.4g} rad/s)",
                reason=f"prefilter {j + 1}: structure outside the band (τ = {fit.tau:.3g})",
                tried=[f"prefilter {j + 1} fitted after the loops"],
                best=design,
            )
        num, den = st.rational(fit.values)
        num = np.trim_zeros(np.asarray(num, float), "f")
        den = np.trim_zeros(np.asarray(den, float), "f")
        channels.append(Channel(num=tuple(num / den[0]), den=tuple(den / den[0])))
        notes.append(
            f"prefilter {j + 1} fitted after the loops: relative margin τ = {fit.tau:.3f} "
            f"(worst at {fit.worst_omega:.4g} rad/s)"
        )
    return dataclasses.replace(design, prefilter=tuple(channels)), notes


def tracked_channels(specs: Sequence[MimoSpec]) -> set[int]:
    """Channels whose prefilter a tracking spec bounds (column of each element)."""
    return {j for s in specs if s.map == "FT" for _, j in s.elements}
