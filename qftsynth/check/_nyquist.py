"""Closed-loop stability by the Nyquist winding count: delayed members on a grid of their own,
measured (FRD) members on the measured grid, and what that count cannot prove.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import Design
from ..plants import PlantSet, RationalModel
from ..problem import Problem
from ._poles import scaled_roots, scaled_roots_many, to_s_plane
from ._response import loop_response, sensor_at


def nyquist_unstable_count(
    L: np.ndarray, omega: np.ndarray, *, open_rhp: int, integrators: int
) -> float:
    """Closed-loop RHP poles from the Nyquist winding of ``1 + L`` (Z = P − N).

    ``L`` is sampled on ``omega`` (0 < ω_min … ω_max), where it must already be in its
    low-frequency asymptote ``K/s^k`` (``k = integrators``) at ω_min and small at ω_max.  The
    contour is closed by conjugate symmetry and an indentation to the right of ``s = 0``,
    whose contribution to the winding is ``-k/2`` turns.

    Parameters
    ----------
    L : ndarray
        Complex loop response on ``omega``.
    omega : ndarray
        Increasing frequencies in rad/s, from ω_min > 0.
    open_rhp : int
        Open-loop poles in the open right half-plane (P).
    integrators : int
        Open-loop poles at the origin (k).

    Returns
    -------
    float
        The count ``Z``; a non-integer result means the grid was too coarse to decide.
    """
    return _count_of_return_difference(1.0 + np.asarray(L), open_rhp, integrators)


def _count_of_return_difference(g: np.ndarray, open_rhp: int, integrators: int) -> float:
    """:func:`nyquist_unstable_count` from ``g = 1 + L``.

    The phase steps between grid points are the principal arguments of ``g[k+1]·conj(g[k])``
    — the differences of ``np.unwrap(np.angle(g))``, for one argument per point instead of
    an argument and an unwrap; their sum is the phase travelled.  A step above π/2 means the
    grid is too coarse to follow the phase (NaN)."""
    steps = np.angle(g[1:] * np.conj(g[:-1]))
    delta = float(np.sum(steps))
    winding = (2 * delta - integrators * np.pi) / (2 * np.pi)
    jump = float(np.max(np.abs(steps))) if steps.size else 0.0
    if jump > np.pi / 2:
        return float("nan")
    return open_rhp - winding


def _rhp_and_origin(
    num: np.ndarray, den: np.ndarray, poles: np.ndarray | None = None
) -> tuple[int, int]:
    """(right-half-plane poles, poles at the origin) of ``num/den`` (``poles``: the roots of
    ``den``, when known)."""
    poles = scaled_roots(den) if poles is None else poles
    scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
    origin = int(np.sum(np.abs(poles) <= 1e-9 * scale))
    rhp = int(np.sum((poles.real > 1e-9 * scale) & (np.abs(poles) > 1e-9 * scale)))
    return rhp, origin


def measured_loop_verdicts(
    L: np.ndarray,
    P: np.ndarray,
    omega: np.ndarray,
    cnum: np.ndarray,
    cden: np.ndarray,
    measured: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Closed-loop stability of measured plants by the Nyquist winding on their grid.

    Parameters
    ----------
    L : ndarray of complex, shape (members, n_freq)
        The loops ``P_i·C·H`` on ``omega``.
    P : ndarray of complex, shape (members, n_freq)
        The plants' responses (their integrators are read from the low-frequency slope).
    omega : ndarray
    cnum, cden : ndarray
        The controller (its right-half-plane poles and integrators enter the count).
    measured : ndarray, optional
        The measured frequencies (those of ``omega`` where the data are known).  Between two
        of them a member is interpolated along the shorter arc of its phase, so its winding
        there is fixed by the data only when its phase moves by less than π/2 from one
        measured point to the next or the loop is small there (the rule
        :func:`nyquist_unstable_count` applies to its own grid); otherwise the count is
        undecided (:func:`_measured_phase_step`).

    Returns
    -------
    unstable : ndarray of bool
        Members not proved stable: an unstable count, or a count the data cannot decide
        (measured plants are assumed to have no right-half-plane poles).
    undecided : list of str
        Why the count could not be made, per member ('' where it was).
    """
    c_rhp, c_origin = _rhp_and_origin(cnum, cden)
    bad = np.zeros(L.shape[0], dtype=bool)
    undecided = []
    at = (
        np.flatnonzero(np.isin(omega, measured)) if measured is not None else np.zeros(0, dtype=int)
    )
    for i in range(L.shape[0]):
        k_p = _low_frequency_integrators(P[i], omega)
        why = _nyquist_undecidable(L[i], k_p + c_origin)
        if not why and at.size > 1:
            why = _measured_phase_step(L[i], P[i], omega, at)
        undecided.append(why)
        if why:
            bad[i] = True
            continue
        z = nyquist_unstable_count(L[i], omega, open_rhp=c_rhp, integrators=c_origin + k_p)
        bad[i] = not (np.isfinite(z) and abs(z) < 0.25)
    return bad, undecided


def measured_sample_verdicts(
    problem: Problem,
    design: Design,
    sample: PlantSet,
    omega: np.ndarray,
    cnum: np.ndarray,
    cden: np.ndarray,
):
    """:func:`measured_loop_verdicts` of every member of a measured sample: the loop
    ``C_total·P·H`` of the design on the checker's grid ``omega``; returns ``(bad, undecided)``
    as that function does."""
    P = sample.response(omega)
    H = sensor_at(problem.sensor, omega)
    lr = loop_response(design, P, omega, H)
    L = lr.C_total * P * (1.0 if H is None else H[None, :])
    return measured_loop_verdicts(L, P, omega, cnum, cden, problem.plant.measured_frequencies)


def measured_stability_caveat(
    problem: Problem,
    design: Design,
    sample: PlantSet,
    omega: np.ndarray,
    cnum: np.ndarray,
    cden: np.ndarray,
) -> str:
    """What the checker can and cannot certify about closed-loop stability of measured plants.

    The data of a measured (FRD) set stop at finite frequencies, so there is no pole check and
    no complete Nyquist count: the count on the measured band (:func:`measured_loop_verdicts`)
    assumes no right-half-plane plant poles and a loop that encircles nothing outside the
    band.  The text says so, counts the members whose count the data cannot even make (the
    loop is not small at the top of the band, or not large at its bottom with integrators),
    and names controller poles or zeros outside the band, whose phase the count does not see.

    Parameters
    ----------
    problem : Problem
    design : Design
    sample : PlantSet
        The checker's sample (measured members).
    omega : ndarray
        The checker's grid (inside the measured band).
    cnum, cden : ndarray
        The controller.

    Returns
    -------
    str
        The caveat, starting "magnitude specs checked on the measured grid only".
    """
    bad, undecided = measured_sample_verdicts(problem, design, sample, omega, cnum, cden)
    n = sample.size
    n_open = sum(1 for why in undecided if why)
    n_unstable = int(np.sum(bad)) - n_open
    lo, hi = float(omega[0]), float(omega[-1])
    head = f"magnitude specs checked on the measured grid only ({lo:.4g}..{hi:.4g} rad/s)"
    premise = (
        "no right-half-plane plant poles and no encirclement of -1 outside the measured "
        "band (the data do not reach ω→0/∞)"
    )
    if n_open:
        why = next(w for w in undecided if w)
        parts = [
            f"{head}; closed-loop stability not certified: {n_open} of the {n} members' "
            f"Nyquist counts are undecided (e.g. {why})"
        ]
        if n_unstable:
            parts.append(f"{n_unstable} counted unstable")
        if n_open < n:
            parts.append(f"the other {n - n_open} counts assume {premise}")
    elif n_unstable:
        parts = [
            f"{head}; closed-loop stability not certified: {n_unstable} of the {n} "
            f"members counted unstable; the counts assume {premise}"
        ]
    else:
        counts = (
            f"the Nyquist counts of all {n} members find no unstable closed-loop pole, "
            "but they assume"
            if n > 1
            else "the Nyquist count of the one member finds "
            "no unstable closed-loop pole, but it assumes"
        )
        parts = [f"{head}; closed-loop stability not proved: {counts} {premise}"]
    # the controller's own corner frequencies (s-plane, integrators left out): outside the
    # band its phase still moves where the count sees no data
    roots = to_s_plane(
        np.concatenate([scaled_roots(cnum), scaled_roots(cden)]), design.controller.dt
    )
    mag = np.abs(roots)
    mag = mag[mag > 1e-12 * max(1.0, float(np.max(mag, initial=0.0)))]
    below, above = mag[mag < lo], mag[mag > hi]
    if below.size:
        parts.append(
            f"the controller has poles or zeros below the data (slowest "
            f"{below.min():.4g} rad/s), so the loop at {lo:.4g} rad/s is not the ω→0 "
            "asymptote the count takes it for"
        )
    if above.size:
        parts.append(
            f"the controller has poles or zeros above the data (fastest "
            f"{above.max():.4g} rad/s), whose effect there the count does not see"
        )
    return "; ".join(parts)


def _low_frequency_integrators(P: np.ndarray, omega: np.ndarray) -> int:
    """Integrators of a measured response from its low-frequency slope (−20 dB/dec each)."""
    n = max(2, omega.size // 20)
    slope = np.polyfit(np.log10(omega[:n]), 20 * np.log10(np.abs(P[:n])), 1)[0]
    return int(max(0, round(-slope / 20.0)))


def _measured_phase_step(L: np.ndarray, P: np.ndarray, omega: np.ndarray, at: np.ndarray) -> str:
    """Why the data do not fix the winding of ``1 + L`` between two measured points, or ''.

    Between two measured points the checker's grid interpolates a member along the shorter
    arc of its phase, and the count inherits that choice.  Where the member's phase steps by
    more than π/2 from one measured point to the next (low-coherence data, a mode between two
    points) the other way round is as consistent with the data; where the loop is not small
    there (|L| ≥ 0.5 at either point, the level the count needs at the top of the data), it
    moves ``1 + L`` round −1 the other way and changes the count by a turn.  The controller
    cannot settle it: its own phase is known exactly on the dense grid, the plant's is not.
    """
    step = np.abs(np.angle(P[at][1:] / P[at][:-1]))
    big = np.maximum(np.abs(L[at][1:]), np.abs(L[at][:-1])) >= 0.5
    risky = np.flatnonzero((step > np.pi / 2) & big)
    if not risky.size:
        return ""
    j = int(risky[np.argmax(step[risky])])
    return (
        f"the measured phase steps by {math.degrees(step[j]):.0f}° between "
        f"{omega[at[j]]:.4g} and {omega[at[j + 1]]:.4g} rad/s where |L| ≥ 0.5 "
        f"({risky.size} such steps): the data do not fix the winding there"
    )


def _nyquist_undecidable(L: np.ndarray, integrators: int) -> str:
    """Why the sampled Nyquist plot cannot decide stability, or '' when it can.

    The winding count needs the loop small where the data end (the rest of the plot cannot
    encircle −1) and, with integrators, large where they begin (the indentation is then a
    large arc).
    """
    if abs(L[-1]) > 0.5:
        return f"|L| = {abs(L[-1]):.3g} at the highest measured frequency, not ≪ 1"
    if integrators and abs(L[0]) < 2:
        return f"|L| = {abs(L[0]):.3g} at the lowest measured frequency, not ≫ 1"
    return ""


@dataclass(frozen=True)
class ControllerRoots:
    """The controller's poles, zeros and their RHP/origin counts (one design, many plants)."""

    poles: np.ndarray
    zeros: np.ndarray
    rhp: int
    origin: int

    @classmethod
    def of(cls, cnum: np.ndarray, cden: np.ndarray) -> ControllerRoots:
        rhp, origin = _rhp_and_origin(cnum, cden)
        return cls(scaled_roots(cden), scaled_roots(cnum), rhp, origin)


NYQUIST_POINTS = 20000
"""Points of a member's own Nyquist grid (log-spaced over its span, :func:`_nyquist_span`)."""

NYQUIST_PER_DECADE = 2000
"""The least density of a Nyquist grid (points per decade), whatever the span's width."""


def _model_roots(m: RationalModel) -> tuple[np.ndarray, np.ndarray]:
    """(poles, zeros) of a member's rational part."""
    return scaled_roots(m.den), scaled_roots(m.num)


def _models_roots(models) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`_model_roots` of every model, the polynomials solved together."""
    flat = scaled_roots_many([p for m in models for p in (m.den, m.num)])
    return [(flat[2 * k], flat[2 * k + 1]) for k in range(len(models))]


def _nyquist_span(
    m: RationalModel, ctl: ControllerRoots, roots: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[float, float, int, int]:
    """(ω_lo, ω_hi, open-loop RHP poles, integrators) of the loop of member ``m``: four
    decades below the slowest root (pole or zero, off the origin) and above the fastest root
    or 1/delay.

    The winding count needs the loop in its low-frequency asymptote ``K/s^k`` at ω_lo: below
    every pole *and* zero.  A slow zero (a PID's integral gain near zero puts one at ki/kp)
    below the slowest pole would otherwise leave the grid starting where the phase still has
    to turn by up to 90° per such zero, a count off by a half or a whole turn."""
    m_poles, m_zeros = _model_roots(m) if roots is None else roots
    p_rhp, p_origin = _rhp_and_origin(m.num, m.den, m_poles)
    poles = np.concatenate([m_poles, ctl.poles])
    zeros = np.concatenate([m_zeros, ctl.zeros])
    allr = np.abs(np.concatenate([poles, zeros]))
    nz = allr[allr > 1e-9]
    lo = (nz.min() if nz.size else 1.0) * 1e-4
    allr = allr[allr > 0]
    hi = max(allr.max() if allr.size else 1.0, 1.0 / max(m.delay, 1e-12) if m.delay else 1.0)
    return lo, hi * 1e4, p_rhp + ctl.rhp, p_origin + ctl.origin


def _nyquist_stable(
    resp_fn, m: RationalModel, design: Design, cnum, cden, ctl: ControllerRoots | None = None
) -> bool:
    ctl = ctl or ControllerRoots.of(cnum, cden)
    lo, hi, rhp, integ = _nyquist_span(m, ctl)
    n = max(NYQUIST_POINTS, int(math.ceil(NYQUIST_PER_DECADE * math.log10(hi / lo))) + 1)
    w = np.union1d(
        np.logspace(math.log10(lo), math.log10(hi), n), _resonance_points(m, ctl, lo, hi)
    )
    L = resp_fn(w) * np.polyval(cnum, 1j * w) / np.polyval(cden, 1j * w)
    # high frequency with delay: |L| must be small where the phase spins
    z = nyquist_unstable_count(L, w, open_rhp=rhp, integrators=integ)
    return bool(np.isfinite(z) and abs(z) < 0.25)


def nyquist_unstable_members(
    sample: PlantSet,
    models,
    members: list[int],
    cnum,
    cden,
    ctl: ControllerRoots,
    sensor=None,
    block: int = 128,
) -> list[int]:
    """Members (of ``members``) whose delayed loop is unstable by the Nyquist winding.

    Members are evaluated in blocks on one grid covering all their spans, at least as dense
    per decade as each member's own grid, so the whole block is one vectorised evaluation of
    the sample instead of a loop over members (same test as :func:`_nyquist_stable`).
    """
    # every member's poles and zeros, solved together, serve its span and its resonances
    roots = _models_roots([models[i] for i in members])
    spans = [_nyquist_span(models[i], ctl, r) for i, r in zip(members, roots, strict=True)]
    lo = min(s[0] for s in spans)
    hi = max(s[1] for s in spans)
    # never sparser than NYQUIST_PER_DECADE: a span widened by a slow zero keeps the density
    # that the jump test and the crossings need
    per_decade = max(
        NYQUIST_PER_DECADE, max(NYQUIST_POINTS / math.log10(s[1] / s[0]) for s in spans)
    )
    w = np.logspace(
        math.log10(lo), math.log10(hi), int(math.ceil(per_decade * math.log10(hi / lo))) + 1
    )

    def controller_and_sensor(w: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            C = np.polyval(cnum, 1j * w) / np.polyval(cden, 1j * w)
        H = sensor_at(sensor, w)
        # the loop is P·C·H; the models' spans include H's roots
        return C if H is None else C * H

    C = controller_and_sensor(w)
    bad = []
    for start in range(0, len(members), block):
        idx = members[start : start + block]
        # the block's lightly damped roots get points of their own: a log grid's relative
        # step can be wider than a resonance, whose circle around −1 it would then miss
        extra = [
            _resonance_points(models[i], ctl, *spans[start + row][:2], roots=roots[start + row])
            for row, i in enumerate(idx)
        ]
        wb = np.union1d(w, np.concatenate(extra)) if any(e.size for e in extra) else w
        Cb = C if wb is w else controller_and_sensor(wb)
        P = sample.response(wb, np.array(idx))
        g = 1.0 + P * Cb[None, :]
        for row, i in enumerate(idx):
            s_lo, s_hi, rhp, integ = spans[start + row]
            # each member's test on its own span of the common grid
            k0 = max(int(np.searchsorted(wb, s_lo, side="right")) - 1, 0)
            k1 = min(int(np.searchsorted(wb, s_hi, side="left")) + 1, wb.size)
            z = _count_of_return_difference(g[row, k0:k1], rhp, integ)
            if not (np.isfinite(z) and abs(z) < 0.25):
                bad.append(i)
    return bad


#: roots of the loop with a damping ratio below this get a local Nyquist grid
#: (:func:`_resonance_points`)
RESONANCE_DAMPING = 0.05
#: points of the local grid of one lightly damped root
RESONANCE_POINTS = 200


def _resonance_points(
    m: RationalModel,
    ctl: ControllerRoots,
    lo: float,
    hi: float,
    *,
    roots: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Frequencies around every lightly damped pole and zero of the loop of ``m`` (damping
    ratio below :data:`RESONANCE_DAMPING`, resonance inside ``[lo, hi]``).

    Near a root ``-σ + jω_d`` the loop's phase turns by about π within ``ω_d ± σ``; the
    points ``ω_d + σ·sinh(t)`` are densest there and reach ``±5 %`` of ``ω_d``, where the
    log grid's step is small against the distance to the root.  ``roots`` are the member's
    (poles, zeros) when known."""
    m_poles, m_zeros = _model_roots(m) if roots is None else roots
    loop_roots = np.concatenate([m_poles, m_zeros, ctl.poles, ctl.zeros])
    loop_roots = loop_roots[loop_roots.imag > 0]
    wn = np.abs(loop_roots)
    keep = (np.abs(loop_roots.real) < RESONANCE_DAMPING * wn) & (wn >= lo) & (wn <= hi)
    out = []
    for r in loop_roots[keep]:
        wd = float(r.imag)
        sigma = max(abs(float(r.real)), 1e-12 * wd)
        t = np.linspace(-1.0, 1.0, RESONANCE_POINTS) * math.asinh(0.05 * wd / sigma)
        pts = wd + sigma * np.sinh(t)
        out.append(pts[pts > 0])
    return np.concatenate(out) if out else np.empty(0)
