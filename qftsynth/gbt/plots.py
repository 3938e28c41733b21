"""Figures for :mod:`qftsynth.gbt.sim` (style of Figs 3.13–3.15) and the ESO study (Figs 3.1–3.2).

Every function returns a :class:`matplotlib.figure.Figure` made without pyplot (no display
backend involved, :func:`qftsynth.viz.figure.subplots`); save it with
:func:`qftsynth._io.save_figure`.  Nothing here shows a window.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..viz.figure import subplots
from .sim import SimResult
from .thesis import UncertaintyReduction

__all__ = ["comparison_figure", "uncertainty_reduction_figure"]

_PANELS = {
    # scenario: rows of (series attribute, y label)
    "step": (("encoder", "encoder"), ("tip_accel", "tip acceleration"), ("u", "controller output")),
    "track_joint": (
        ("encoder_error", "encoder error"),
        ("tip_accel", "tip acceleration"),
        ("u", "controller output"),
    ),
    "wind": (
        ("encoder_error", "encoder error"),
        ("tip_accel", "tip acceleration"),
        ("u", "controller output"),
    ),
}
_TITLES = {"step": "position step", "track_joint": "track-joint torque", "wind": "wind torque"}


def _series(res: SimResult, attr: str) -> np.ndarray:
    return res.r - res.encoder if attr == "encoder_error" else getattr(res, attr)


def comparison_figure(
    results: Sequence[SimResult], scenarios: Sequence[str] | None = None, title: str = ""
):
    """Grid of time responses: one column per scenario, rows encoder / tip accel / output.

    Parameters
    ----------
    results : sequence of qftsynth.gbt.sim.SimResult
        Results of one case (plant); every design present is overlaid.
    scenarios : sequence of str, optional
        Columns, default those present in ``results`` in the order step, track_joint, wind.
    title : str
        Figure title (e.g. ``"az axis, 5 deg elevation"``).
    """
    present = [s for s in ("step", "track_joint", "wind") if any(r.scenario == s for r in results)]
    cols = list(scenarios) if scenarios is not None else present
    fig, axes = subplots(3, len(cols), figsize=(4.2 * len(cols), 7.5), squeeze=False, sharex="col")
    for j, scen in enumerate(cols):
        runs = [r for r in results if r.scenario == scen]
        for i, (attr, label) in enumerate(_PANELS[scen]):
            ax = axes[i, j]
            for r in runs:
                ax.plot(r.t, _series(r, attr), lw=0.9, label=r.design)
            if scen == "step" and attr == "encoder" and runs:
                ax.plot(runs[0].t, runs[0].r, "k:", lw=0.8, label="reference")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            if i == 0:
                ax.set_title(_TITLES[scen])
            if i == 2:
                ax.set_xlabel("time (s)")
        if runs:
            axes[0, j].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def uncertainty_reduction_figure(res: UncertaintyReduction):
    """Magnitude of the (3.8) family without ESO (Fig. 3.1) and with it for each ω0 (Fig. 3.2).

    Each panel draws the envelope (min/max over the family) shaded and the nominal member as a
    line; the last row shows the spreads in dB against frequency.
    """
    k = len(res.omega0)
    fig, axes = subplots(2, k + 1, figsize=(3.6 * (k + 1), 6.2), squeeze=False)
    w = res.omega

    def envelope(ax, mag_db, label):
        ax.fill_between(w, mag_db.min(axis=0), mag_db.max(axis=0), alpha=0.35, label="family")
        ax.semilogx(w, mag_db[0], "k", lw=0.9, label="nominal")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("ω (rad/s)")
        ax.grid(True, which="both", alpha=0.3)

    envelope(axes[0, 0], res.plant_mag_db, "|P| (3.8), no ESO")
    axes[0, 0].set_ylabel("magnitude (dB)")
    axes[0, 0].legend(fontsize=7)
    plant_spread = res.plant_mag_db.max(axis=0) - res.plant_mag_db.min(axis=0)
    for i, w0 in enumerate(res.omega0):
        envelope(axes[0, i + 1], res.eso_mag_db[i], f"|P_e|, ω0 = {w0:g} rad/s")
        axes[0, i + 1].axvline(w0, color="r", lw=0.7, ls="--")
    ax = axes[1, 0]
    ax.semilogx(w, plant_spread, "k", label="|P|")
    for i, w0 in enumerate(res.omega0):
        ax.semilogx(
            w,
            res.eso_mag_db[i].max(axis=0) - res.eso_mag_db[i].min(axis=0),
            label=f"|P_e|, ω0 = {w0:g}",
        )
    ax.set_ylabel("spread (dB)")
    ax.set_xlabel("ω (rad/s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    for i, w0 in enumerate(res.omega0):
        ax = axes[1, i + 1]
        ax.semilogx(w, plant_spread, "k", lw=0.9, label="|P|")
        ax.semilogx(w, res.eso_mag_db[i].max(axis=0) - res.eso_mag_db[i].min(axis=0), label="|P_e|")
        ax.axvline(w0, color="r", lw=0.7, ls="--")
        ax.set_title(f"spread, ω0 = {w0:g}", fontsize=9)
        ax.set_xlabel("ω (rad/s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"ESO uncertainty reduction for (3.8): n = 2, b0 = {res.b0:g}")
    fig.tight_layout()
    return fig
