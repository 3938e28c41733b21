"""Figures engineers expect: Nichols charts with bounds, Bode plots, spec curves, step responses.

Conventions: phase in degrees from −360 to 0 on Nichols charts, magnitudes in dB, log frequency
axes in rad/s, labelled units.  Every function returns a :class:`matplotlib.figure.Figure` made
without pyplot (no display backend involved, :mod:`qftsynth.viz.figure`);
:func:`qftsynth._io.save_figure` writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from ..bounds import NicholsBound
from .figure import subplots

__all__ = [
    "nichols_chart",
    "bode_family",
    "spec_curves",
    "step_family",
    "wrap_phase",
    "bound_outlines",
]

_COLORS = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]


def wrap_phase(phase_deg: np.ndarray) -> np.ndarray:
    """Unwrapped phase shifted by whole turns so that it starts inside [−360, 0)."""
    ph = np.asarray(phase_deg, dtype=float)
    if ph.size == 0:
        return ph
    return ph - 360.0 * np.floor((ph[0] + 360.0) / 360.0)


def _nichols_grid(ax) -> None:
    """Constant |T| contours (M-circles) of the Nichols chart, in light grey."""
    ph = np.linspace(-360, 0, 721)
    mag = np.linspace(-40, 40, 401)
    PH, MG = np.meshgrid(ph, mag)
    L = 10 ** (MG / 20) * np.exp(1j * np.radians(PH))
    with np.errstate(all="ignore"):
        T = 20 * np.log10(np.abs(L / (1 + L)))
    levels = [-12, -6, -3, -1, 0, 1, 2.28, 3, 6, 12]
    cs = ax.contour(PH, MG, T, levels=levels, colors="0.82", linewidths=0.6)
    ax.clabel(cs, fontsize=6, fmt="%g dB")


#: magnitudes (dB) on which a bound's outline is traced
_BOUND_MAGS = np.linspace(-120.0, 200.0, 1601)


def _forbidden_depth(bound: NicholsBound, mag_db: np.ndarray) -> np.ndarray:
    """How far (dB) each point of the phase × magnitude grid lies inside the bound's forbidden
    region, negative outside: the largest, over the forbidden intervals of its phase, of the
    distance to the nearer edge of the interval.  Its zero level is the bound's outline,
    however the number of forbidden intervals changes from one phase to the next (edges taken
    interval by interval jump between intervals there, which drew gaps and spikes)."""
    f = bound.forbidden
    m = np.asarray(mag_db, dtype=float)[None, None, :]
    with np.errstate(invalid="ignore"):
        d = np.minimum(m - f[:, :, 0, None], f[:, :, 1, None] - m)
    d = np.where(np.isnan(d), -np.inf, d)
    out = d.max(axis=1) if d.shape[1] else np.full((f.shape[0], m.size), -np.inf)
    return np.clip(out, -1e3, 1e3)


def bound_outlines(bound: NicholsBound, mag_db: np.ndarray | None = None) -> list[np.ndarray]:
    """The outline of a bound's forbidden region as polylines in the Nichols plane.

    The same zero level of :func:`_forbidden_depth` that :func:`nichols_chart` draws, traced
    by contourpy (matplotlib's contour engine) without a figure, for drawings elsewhere (the
    browser workbench, :mod:`qftsynth.shape`).

    Parameters
    ----------
    bound : NicholsBound
    mag_db : ndarray, optional
        Magnitudes (dB) on which the outline is traced (default: -120 to 200 dB, 0.2 dB apart).

    Returns
    -------
    list of ndarray, shape (n_points, 2)
        Polylines of (phase in degrees, magnitude in dB); empty when the bound forbids nothing
        (or everything) in the traced range.
    """
    import contourpy

    mags = _BOUND_MAGS if mag_db is None else np.asarray(mag_db, dtype=float)
    field = _forbidden_depth(bound, mags)
    if not (np.any(field > 0) and np.any(field < 0)):
        return []
    gen = contourpy.contour_generator(
        x=np.asarray(bound.phase_deg, dtype=float),
        y=mags,
        z=field.T,
        line_type=contourpy.LineType.Separate,
    )
    return [np.asarray(line, dtype=float) for line in gen.lines(0.0) if len(line) > 1]


def nichols_chart(
    L0: np.ndarray,
    omega: np.ndarray,
    bounds: dict[str, list[NicholsBound]],
    design_omega: Sequence[float],
    *,
    title: str = "",
    margins: tuple[float | None, float | None] = (None, None),
) -> Figure:
    """Nominal open loop ``L0(jω)`` on a Nichols chart with the bounds at the design frequencies.

    Parameters
    ----------
    L0 : ndarray of complex, shape (n_freq,)
    omega : ndarray, shape (n_freq,)
    bounds : dict of spec label -> list of NicholsBound
    design_omega : sequence of float
        Frequencies whose bounds are drawn and whose L0 points are marked.
    margins : (float or None, float or None)
        A gain margin (dB) and a phase margin (degrees) required of every loop: the cross they
        exclude around the critical point (the −180° segment within ± the gain margin, the
        0 dB segment within ± the phase margin of −180°) is drawn.
    """
    fig, ax = subplots(figsize=(8.5, 6.5))
    _nichols_grid(ax)
    ph = wrap_phase(np.degrees(np.unwrap(np.angle(L0))))
    mag = 20 * np.log10(np.maximum(np.abs(L0), 1e-300))
    ax.plot(ph, mag, color="k", lw=1.4, label="L0(jω)")
    styles = ["-", "--", ":", "-."]
    for k, w in enumerate(design_omega):
        color = _COLORS[k % len(_COLORS)]
        for j, blist in enumerate(bounds.values()):
            for b in blist:
                if not math.isclose(b.omega, w, rel_tol=1e-9):
                    continue
                field = _forbidden_depth(b, _BOUND_MAGS)
                if np.any(field > 0) and np.any(field < 0):
                    ax.contour(
                        b.phase_deg,
                        _BOUND_MAGS,
                        field.T,
                        levels=[0.0],
                        colors=[color],
                        linestyles=[styles[j % 4]],
                        linewidths=1.0,
                    )
        idx = int(np.argmin(np.abs(np.log(omega / w))))
        ax.plot(ph[idx], mag[idx], "o", color=color, ms=7, mec="k", label=f"ω = {w:g} rad/s")
    for j, label in enumerate(bounds):
        ax.plot([], [], styles[j % 4], color="0.3", label=f"bound: {label}")
    gm_db, pm_deg = margins
    if gm_db is not None:
        ax.plot(
            [-180, -180],
            [-gm_db, gm_db],
            color="crimson",
            lw=3,
            solid_capstyle="butt",
            label=f"excluded: gain margin {gm_db:.3g} dB",
        )
    if pm_deg is not None:
        ax.plot(
            [-180 - pm_deg, -180 + pm_deg],
            [0, 0],
            color="darkorange",
            lw=3,
            solid_capstyle="butt",
            label=f"excluded: phase margin {pm_deg:.3g}°",
        )
    ax.set_xlim(-360, 0)
    finite = mag[np.isfinite(mag)]
    lo = max(-60.0, float(np.percentile(finite, 2)) - 10) if finite.size else -60
    hi = min(120.0, float(np.percentile(finite, 98)) + 10) if finite.size else 60
    ax.set_ylim(min(lo, -30), max(hi, 30))
    ax.set_xticks(np.arange(-360, 1, 45))
    ax.set_xlabel("open-loop phase (deg)")
    ax.set_ylabel("open-loop magnitude (dB)")
    ax.set_title(title or "Nichols chart: nominal loop and QFT bounds")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    fig.tight_layout()
    return fig


def bode_family(
    omega: np.ndarray,
    family: np.ndarray,
    *,
    nominal: np.ndarray | None = None,
    extra: dict[str, np.ndarray] | None = None,
    title: str = "",
    ylabel: str = "magnitude (dB)",
) -> Figure:
    """Bode plot of a family of responses (grey), the nominal (black) and extra curves."""
    fig, (a1, a2) = subplots(2, 1, figsize=(8.5, 6.5), sharex=True)
    step = max(1, family.shape[0] // 200)
    fam = family[::step]
    with np.errstate(divide="ignore"):
        a1.semilogx(omega, 20 * np.log10(np.abs(fam.T)), color="0.7", lw=0.6)
        a2.semilogx(omega, np.degrees(np.unwrap(np.angle(fam), axis=1)).T, color="0.7", lw=0.6)
        if family.shape[0]:
            a1.plot([], [], color="0.7", label=f"plant set ({family.shape[0]} members)")
        if nominal is not None:
            a1.semilogx(omega, 20 * np.log10(np.abs(nominal)), "k", lw=1.3, label="nominal")
            a2.semilogx(omega, np.degrees(np.unwrap(np.angle(nominal))), "k", lw=1.3)
        for j, (label, resp) in enumerate((extra or {}).items()):
            c = _COLORS[j % len(_COLORS)]
            a1.semilogx(omega, 20 * np.log10(np.abs(resp)), color=c, lw=1.3, label=label)
            a2.semilogx(omega, np.degrees(np.unwrap(np.angle(resp))), color=c, lw=1.3)
    a1.set_ylabel(ylabel)
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel("frequency (rad/s)")
    a1.set_title(title or "Bode plot")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    fig.tight_layout()
    return fig


def spec_curves(curves: dict[str, tuple[np.ndarray, np.ndarray]], *, title: str = "") -> Figure:
    """Worst excess (dB) over the plant set against frequency, one curve per spec."""
    fig, ax = subplots(figsize=(8.5, 4.5))
    for j, (label, (w, ex)) in enumerate(curves.items()):
        y = np.where(np.isfinite(ex), ex, np.nan)
        ax.semilogx(w, y, color=_COLORS[j % len(_COLORS)], lw=1.2, label=label)
    ax.axhline(0.0, color="r", lw=1.0, ls="--", label="bound (0 dB excess)")
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("worst excess over plants (dB)")
    ax.set_title(title or "Specifications on the dense check (≤ 0 dB is met)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def step_family(
    t: np.ndarray,
    responses: np.ndarray,
    *,
    envelope: tuple | None = None,
    title: str = "",
    ylabel: str = "output",
) -> Figure:
    """Step responses of sampled closed loops with the tracking envelope (bound models)."""
    fig, ax = subplots(figsize=(8.5, 4.5))
    ax.plot(t, responses.T, color="0.55", lw=0.7)
    ax.plot([], [], color="0.55", label=f"closed loops ({responses.shape[0]} plants)")
    if envelope is not None:
        lo, hi = envelope
        ax.plot(t, lo, "b--", lw=1.3, label="lower tracking bound T_L")
        ax.plot(t, hi, "r--", lw=1.3, label="upper tracking bound T_U")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title or "Step responses of the family")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
