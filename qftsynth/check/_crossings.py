"""Gain and phase crossovers of a block of loops, refined on their responses.

Pure numerics on a response function: brackets of the sign changes of ``ln|L|`` and of the
phase's distance from −180° on a grid, narrowed by rounds of evaluations of the response, and
touches between grid points found by refining the grid extrema near a crossing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

REFINE_ROUNDS = 6
"""Rounds of the crossing refinement; each shrinks a bracket by ``REFINE_POINTS + 1``."""
REFINE_POINTS = 7
TOUCH = 0.05
"""A grid extremum of ``ln|L|`` (or of the phase's distance from −180°, in rad) closer to 0
than this is refined, to find a touch of ``|L| = 1`` (of −180°) between grid points."""


@dataclass(frozen=True)
class LoopCrossings:
    """The crossings of one loop ``L(jω)`` over a frequency range, refined on its response.

    Attributes
    ----------
    gain_omega, gain_phase_deg : ndarray
        Gain crossovers (``|L| = 1``), increasing, and ``∠L`` there (degrees, in (−180, 180]).
    phase_omega, phase_gain : ndarray
        Phase crossovers (``∠L = −180°`` mod 360°), increasing, and ``|L|`` there.
    omega_range : (float, float)
        The frequencies examined.
    above_at_start, above_at_end : bool
        ``|L| > 1`` at the lowest and at the highest of them.
    phase_floor : float
        Phase crossovers where ``|L|`` is below this were not resolved (0: all of them).
    """

    gain_omega: np.ndarray
    gain_phase_deg: np.ndarray
    phase_omega: np.ndarray
    phase_gain: np.ndarray
    omega_range: tuple[float, float]
    above_at_start: bool
    above_at_end: bool
    phase_floor: float = 0.0

    def gain_margin_db(self) -> tuple[float, float]:
        """``(GM, ω)``: the smallest ``|20·log10|L||`` over the phase crossovers (dB, the
        distance from ``|L| = 1`` either way, as python-control's ``stability_margins``) and
        where; ``(inf, nan)`` without a phase crossover.

        Returns
        -------
        gm : float
            The gain margin, dB (``inf`` without a phase crossover).
        omega : float
            Where, rad/s.
        """
        if not self.phase_gain.size:
            return math.inf, math.nan
        with np.errstate(divide="ignore"):
            db = np.abs(20 * np.log10(self.phase_gain))
        i = int(np.argmin(db))
        return float(db[i]), float(self.phase_omega[i])

    def phase_margin_deg(self) -> tuple[float, float]:
        """``(PM, ω)``: the smallest distance of ``∠L`` from −180° (degrees, either way) over
        the gain crossovers and where; ``(inf, nan)`` without a gain crossover.

        Returns
        -------
        pm : float
            The phase margin, degrees (``inf`` without a gain crossover).
        omega : float
            Where, rad/s.
        """
        if not self.gain_phase_deg.size:
            return math.inf, math.nan
        pm = np.abs(np.remainder(self.gain_phase_deg, 360.0) - 180.0)
        i = int(np.argmin(pm))
        return float(pm[i]), float(self.gain_omega[i])

    def lowest_crossover(self) -> float:
        """The lowest frequency where ``|L|`` comes down to 1: the start of the range when
        ``|L| <= 1`` there already, ``inf`` when ``|L| > 1`` over the whole range.

        Returns
        -------
        float
            rad/s.
        """
        if not self.above_at_start:
            return self.omega_range[0]
        return float(self.gain_omega[0]) if self.gain_omega.size else math.inf

    def highest_crossover(self) -> float:
        """The highest frequency where ``|L|`` comes down to 1 for the last time: the end of
        the range when ``|L| > 1`` there still, 0 when ``|L| <= 1`` over the whole range.

        Returns
        -------
        float
            rad/s.
        """
        if self.above_at_end:
            return self.omega_range[1]
        return float(self.gain_omega[-1]) if self.gain_omega.size else 0.0


def loop_crossings(
    evaluate, omega: np.ndarray, L: np.ndarray | None = None, *, phase_floor: float = 0.0
) -> list[LoopCrossings]:
    """Gain and phase crossovers of a block of loops, refined on their responses.

    Sign changes of ``ln|L|`` (gain) and of the phase's signed distance from −180° (phase)
    between consecutive points of ``omega`` bracket the crossings; each bracket is narrowed by
    :data:`REFINE_ROUNDS` rounds of :data:`REFINE_POINTS` evaluations of the response (the
    root then by linear interpolation in ``ln ω``), so a crossing is located to about
    ``(REFINE_POINTS + 1)^-REFINE_ROUNDS`` of a grid step, not to the grid.  A grid extremum
    within :data:`TOUCH` of a crossing is refined as well, so that a loop touching ``|L| = 1``
    (or −180°) between two points is not missed.  The phase step between consecutive points
    must be below 180° where phase crossovers matter: the caller's grid resolves them (the
    checker adds points for delays, :func:`_margin_grid`).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(w) -> ndarray (n_loops, w.size)``: the loops' responses at ``w`` (rad/s).
    omega : ndarray
        Increasing frequencies (rad/s).
    L : ndarray, optional
        ``evaluate(omega)``, when the caller holds it.
    phase_floor : float
        Phase crossovers where ``|L|`` is below it are dropped (``inf``: none are sought).

    Returns
    -------
    list of LoopCrossings
        One per loop (row of ``L``).
    """
    w = np.asarray(omega, dtype=float)
    L = np.atleast_2d(evaluate(w) if L is None else L)
    n = L.shape[0]
    with np.errstate(all="ignore"):
        # a zero of L on the grid (a notch on the axis) is ln|L| = -inf: below 1, no phase
        ok = np.isfinite(L)
        f = np.where(ok, np.log(np.abs(np.where(ok, L, 1.0))), np.nan)
        u = np.angle(-L)  # ∠L − π wrapped: 0 at −180°
        d = np.angle(L[:, 1:] / L[:, :-1])  # principal phase step
    pair = ok[:, :-1] & ok[:, 1:]
    phase_pair = pair & (L[:, :-1] != 0) & (L[:, 1:] != 0)
    # brackets: (row, ω_lo, ω_hi, f_lo, f_hi, phase?, reference response, its u)
    rows: list[int] = []
    lo: list[float] = []
    hi: list[float] = []
    flo: list[float] = []
    fhi: list[float] = []
    isph: list[bool] = []
    ref: list[complex] = []
    uref: list[float] = []

    def add(r, a, b, fa, fb, ph, lr=1.0 + 0j, ur=0.0):
        # the columns' element types differ (their join would be object, which has no append)
        columns: tuple[list, ...] = (rows, lo, hi, flo, fhi, isph, ref, uref)
        for seq, x in zip(columns, (r, a, b, fa, fb, ph, lr, ur), strict=True):
            seq.append(x)

    above = f > 0
    for r, k in zip(*np.nonzero(pair & (above[:, :-1] != above[:, 1:])), strict=True):
        add(r, w[k], w[k + 1], f[r, k], f[r, k + 1], False)
    find_phase = math.isfinite(phase_floor)
    if find_phase:
        v = u[:, :-1] + d
        big = np.maximum(np.abs(L[:, :-1]), np.abs(L[:, 1:])) >= phase_floor
        cross = phase_pair & big & (((u[:, :-1] <= 0) & (v > 0)) | ((u[:, :-1] > 0) & (v <= 0)))
        for r, k in zip(*np.nonzero(cross), strict=True):
            add(r, w[k], w[k + 1], u[r, k], v[r, k], True, L[r, k], u[r, k])
    # touches between grid points: refine the grid extrema near a crossing
    windows = []
    if w.size >= 3:
        inner = ok[:, :-2] & ok[:, 1:-1] & ok[:, 2:]
        nonzero = phase_pair[:, :-1] & phase_pair[:, 1:]
        fm, f0, fp = f[:, :-2], f[:, 1:-1], f[:, 2:]
        peak = (f0 > fm) & (f0 > fp)
        dip = (f0 < fm) & (f0 < fp)
        near = (
            inner
            & (np.abs(f0) < TOUCH)
            & (above[:, :-2] == above[:, 1:-1])
            & (above[:, 1:-1] == above[:, 2:])
            & ((peak & ~above[:, 1:-1]) | (dip & above[:, 1:-1]))
        )
        for r, k in zip(*np.nonzero(near), strict=True):
            windows.append((r, w[k], w[k + 2], bool(peak[r, k]), False, 1.0 + 0j, 0.0))
        if find_phase:
            um, u0 = u[:, 1:-1] - d[:, :-1], u[:, 1:-1]
            up = u0 + d[:, 1:]
            side = u0 > 0
            ppeak = (u0 > um) & (u0 > up)
            pdip = (u0 < um) & (u0 < up)
            near = (
                nonzero
                & (np.abs(u0) < TOUCH)
                & ((um > 0) == side)
                & ((up > 0) == side)
                & ((ppeak & ~side) | (pdip & side))
                & (np.abs(L[:, 1:-1]) >= phase_floor)
            )
            for r, k in zip(*np.nonzero(near), strict=True):
                windows.append(
                    (r, w[k], w[k + 2], bool(ppeak[r, k]), True, L[r, k + 1], u[r, k + 1])
                )
    for r, a, b, fa, fb, ph, lr, ur in _touches(evaluate, windows, f, u, w):
        add(r, a, b, fa, fb, ph, lr, ur)
    rows_a = np.asarray(rows, dtype=np.int64)
    isph_a = np.asarray(isph, dtype=np.bool_)
    roots, at = _refine_brackets(
        evaluate,
        rows_a,
        np.asarray(lo, dtype=float),
        np.asarray(hi, dtype=float),
        np.asarray(flo, dtype=float),
        np.asarray(fhi, dtype=float),
        isph_a,
        np.asarray(ref, dtype=complex),
        np.asarray(uref, dtype=float),
    )
    out = []
    first = np.array([f[r, np.flatnonzero(ok[r])[0]] if ok[r].any() else np.nan for r in range(n)])
    last = np.array([f[r, np.flatnonzero(ok[r])[-1]] if ok[r].any() else np.nan for r in range(n)])
    for r in range(n):
        g = (rows_a == r) & np.logical_not(isph_a)
        p = (rows_a == r) & isph_a
        og, ag = roots[g], at[g]
        op, ap = roots[p], at[p]
        if op.size and phase_floor > 0:
            keep = np.abs(ap) >= phase_floor
            op, ap = op[keep], ap[keep]
        gi, pi = np.argsort(og), np.argsort(op)
        out.append(
            LoopCrossings(
                gain_omega=og[gi],
                gain_phase_deg=np.degrees(np.angle(ag[gi])),
                phase_omega=op[pi],
                phase_gain=np.abs(ap[pi]),
                omega_range=(float(w[0]), float(w[-1])),
                above_at_start=bool(first[r] > 0),
                above_at_end=bool(last[r] > 0),
                phase_floor=float(phase_floor) if find_phase else math.inf,
            )
        )
    return out


def _crossing_values(
    Lw: np.ndarray, phase: np.ndarray, ref: np.ndarray, uref: np.ndarray
) -> np.ndarray:
    """The function whose sign change is a crossing: ``ln|L|`` (gain) or the continuous
    distance of the phase from −180° (phase: ``uref + ∠(L/ref)``, valid inside the bracket
    of the reference point)."""
    with np.errstate(all="ignore"):
        g = np.log(np.abs(Lw))
        ph = uref + np.angle(Lw / ref)
    return np.where(phase, ph, g)


def _block_values(evaluate, rows: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``L`` of loop ``rows[i]`` at the points ``pts[i, :]``: one evaluation of the block on
    the union of the points."""
    flat = pts.ravel()
    grid, inv = np.unique(flat, return_inverse=True)
    Lg = np.atleast_2d(evaluate(grid))
    return Lg[np.repeat(rows, pts.shape[1]), inv].reshape(pts.shape)


def _refine_brackets(evaluate, rows, lo, hi, flo, fhi, phase, ref, uref):
    """Roots of the bracketed crossings and ``L`` there (see :func:`loop_crossings`)."""
    if not rows.size:
        return np.zeros(0), np.zeros(0, dtype=complex)
    lo, hi, flo, fhi = lo.copy(), hi.copy(), flo.copy(), fhi.copy()
    t = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    for _ in range(REFINE_ROUNDS):
        pts = lo[:, None] * (hi / lo)[:, None] ** t[None, :]
        vals = _crossing_values(
            _block_values(evaluate, rows, pts), phase[:, None], ref[:, None], uref[:, None]
        )
        F = np.column_stack([flo, vals, fhi])
        X = np.column_stack([lo, pts, hi])
        up = np.where(np.isfinite(F), F > 0, F[:, :1] > 0)
        change = up[:, :-1] != up[:, 1:]
        j = np.argmax(change, axis=1)
        found = change[np.arange(j.size), j]
        j = np.where(found, j, 0)
        sel = np.arange(j.size)
        nlo, nhi = X[sel, j], X[sel, j + 1]
        nflo, nfhi = F[sel, j], F[sel, j + 1]
        good = found & np.isfinite(nflo) & np.isfinite(nfhi)
        lo, hi = np.where(good, nlo, lo), np.where(good, nhi, hi)
        flo, fhi = np.where(good, nflo, flo), np.where(good, nfhi, fhi)
    with np.errstate(all="ignore"):
        frac = np.clip(flo / (flo - fhi), 0.0, 1.0)
    frac = np.where(np.isfinite(frac), frac, 0.5)
    roots = lo * (hi / lo) ** frac
    at = _block_values(evaluate, rows, roots[:, None])[:, 0]
    return roots, at


def _touches(evaluate, windows, f, u, w):
    """Brackets of crossings hidden between grid points: each window ``[ω_{k−1}, ω_{k+1}]``
    around a grid extremum near a crossing is narrowed onto the extremum; when it passes the
    crossing, its two sides are brackets."""
    if not windows:
        return []
    rows = np.array([x[0] for x in windows], dtype=int)
    a = np.array([x[1] for x in windows])
    b = np.array([x[2] for x in windows])
    peak = np.array([x[3] for x in windows])
    phase = np.array([x[4] for x in windows])
    ref = np.array([x[5] for x in windows], dtype=complex)
    uref = np.array([x[6] for x in windows])
    a0, b0 = a.copy(), b.copy()
    sign = np.where(peak, 1.0, -1.0)
    best_w, best_f = np.sqrt(a * b), np.full(a.size, -np.inf)
    t = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    for _ in range(REFINE_ROUNDS):
        pts = a[:, None] * (b / a)[:, None] ** t[None, :]
        vals = sign[:, None] * _crossing_values(
            _block_values(evaluate, rows, pts), phase[:, None], ref[:, None], uref[:, None]
        )
        vals = np.where(np.isfinite(vals), vals, -np.inf)
        j = np.argmax(vals, axis=1)
        sel = np.arange(j.size)
        better = vals[sel, j] > best_f
        best_f = np.where(better, vals[sel, j], best_f)
        best_w = np.where(better, pts[sel, j], best_w)
        X = np.column_stack([a, pts, b])
        a, b = X[sel, j], X[sel, j + 2]
    out = []
    for i in range(rows.size):
        fk = sign[i] * best_f[i]
        if (peak[i] and fk > 0) or (not peak[i] and fk <= 0):
            r = int(rows[i])
            ka, kb = int(np.searchsorted(w, a0[i])), int(np.searchsorted(w, b0[i]))
            base = u[r] if phase[i] else f[r]
            fa = (
                base[ka]
                if not phase[i]
                else uref[i] + float(np.angle(np.exp(1j * (u[r, ka] - uref[i]))))
            )
            fb = (
                base[kb]
                if not phase[i]
                else uref[i] + float(np.angle(np.exp(1j * (u[r, kb] - uref[i]))))
            )
            out.append((r, a0[i], best_w[i], fa, fk, bool(phase[i]), ref[i], uref[i]))
            out.append((r, best_w[i], b0[i], fk, fb, bool(phase[i]), ref[i], uref[i]))
    return out
