"""Figures in the style of Figs 4.9-4.13: Θ*−Θ on the beam contour, the signal, the command.

The figures are made without pyplot (:func:`qftsynth.viz.figure.subplots`): importing this
module neither chooses nor switches a display backend — that is the caller's (or
``MPLBACKEND``'s) choice — and only PNG files are written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qftsynth._io import save_figure
from qftsynth.gbt.esc.scenario import ARCSEC, Scenario
from qftsynth.gbt.esc.simulator import SimResult
from qftsynth.viz.figure import subplots

__all__ = [
    "plot_run",
    "plot_command",
    "plot_comparison",
    "plot_basin",
    "plot_trajectories",
    "plot_scenarios",
]


def _contour(ax, sc: Scenario, lim: float) -> None:
    g = np.linspace(-lim, lim, 201)
    X, Y = np.meshgrid(g, g)
    P = np.asarray(sc.beam.P) * ARCSEC**2
    F = sc.beam.peak * np.exp(-(P[0, 0] * X**2 + 2 * P[0, 1] * X * Y + P[1, 1] * Y**2))
    cs = ax.contour(X, Y, F, levels=[0.1, 0.3, 0.5, 0.7, 0.9, 0.97], cmap="viridis")
    ax.clabel(cs, fontsize=7)


def plot_run(
    sc: Scenario,
    r: SimResult,
    title: str,
    path: str | Path,
    seed_index: int = 0,
    window: tuple[float, float] | None = None,
) -> Path:
    """(a) Θ*(t) − Θ(t) on the contour of f, (b) the normalised signal f(t) (Figs 4.9-4.11)."""
    window = window or sc.evaluation.window
    t = r.t
    sel = (t >= window[0]) & (t <= window[1])
    dev = -r.trace("error")[seed_index] / ARCSEC  # Θ* − Θ in arcsec
    lim = max(10.0, float(np.percentile(np.abs(dev[:, sel]), 99.5)) * 1.2)
    fig, (a1, a2) = subplots(1, 2, figsize=(11, 4.2))
    _contour(a1, sc, lim)
    a1.plot(dev[0, sel][::20], dev[1, sel][::20], lw=0.5, color="k", alpha=0.7)
    a1.set_xlabel("θ* − θ (el), arcsec")
    a1.set_ylabel("φ* − φ (x-el), arcsec")
    a1.set_aspect("equal")
    a1.set_title("(a) Θ*(t) − Θ(t) on the beam contour")
    f = r.f[seed_index]
    a2.plot(t, f, lw=0.5)
    m = float(f[sel].mean())
    a2.axhline(m, color="r", ls="--", lw=1, label=f"mean {window[0]:g}-{window[1]:g} s = {m:.4f}")
    a2.set_ylim(0, 1.05)
    a2.set_xlabel("t, s")
    a2.set_ylabel("normalised signal f")
    a2.set_title("(b) received signal")
    a2.legend(loc="lower right")
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_command(
    sc: Scenario,
    r: SimResult,
    title: str,
    path: str | Path,
    seed_index: int = 0,
    zoom: tuple[float, float] | None = None,
) -> Path:
    """The command to the subreflector servo, full and zoomed (Figs 4.12, 4.13).

    ``zoom`` defaults to the 2 s from the middle of the run (100–102 s of a 200 s run, as in
    Fig. 4.13), shortened to the run's end.
    """
    c = r.trace("command")[seed_index] / ARCSEC
    t = r.t
    if zoom is None:
        mid = 0.5 * float(t[-1])
        zoom = (mid, min(mid + 2.0, float(t[-1])))
    fig, (a1, a2) = subplots(1, 2, figsize=(11, 3.8))
    for p, lab in enumerate(("θ (el)", "φ (x-el)")):
        a1.plot(t, c[p], lw=0.5, label=lab)
        z = (t >= zoom[0]) & (t <= zoom[1])
        a2.plot(t[z], c[p, z], lw=0.8, label=lab)
    a1.set_xlabel("t, s")
    a1.set_ylabel("command − Θ*, arcsec")
    a1.legend()
    a2.set_xlabel("t, s")
    a2.set_title("zoom")
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_comparison(per_seed: dict[str, list[float]], seeds, title: str, path: str | Path) -> Path:
    """Per-seed mean signal of several designs (held-out comparison)."""
    fig, ax = subplots(figsize=(8, 3.8))
    x = np.arange(len(seeds))
    for name, vals in per_seed.items():
        ax.plot(x, vals, "o-", ms=3, label=f"{name} (mean {np.mean(vals):.4f})")
    ax.set_xticks(x, [str(s) for s in seeds], fontsize=7)
    ax.set_xlabel("held-out wind seed")
    ax.set_ylabel("mean signal 20-200 s")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_figure(fig, path)


def plot_basin(results: dict, path: str | Path, title: str = "basin of attraction") -> Path:
    """Locked (●) / lost (×) initial offsets and the basin radius per design.

    ``results`` maps a design label to a :class:`qftsynth.gbt.esc.basin.BasinResult`.
    """
    n = len(results)
    fig, axes = subplots(1, n, figsize=(4.6 * n, 4.4), squeeze=False)
    for ax, (label, b) in zip(axes[0], results.items(), strict=True):
        r = b.offsets / ARCSEC
        for i, psi in enumerate(b.angles):
            x, y = r * np.cos(psi), r * np.sin(psi)
            ok, run = b.locked[i], np.isfinite(b.lock_signal[i])  # beyond a failure: not run
            ax.plot(x[ok], y[ok], "o", ms=3, color="tab:green")
            ax.plot(x[run & ~ok], y[run & ~ok], "x", ms=4, color="tab:red")
        rp = np.r_[b.radius_per_direction, b.radius_per_direction[:1]] / ARCSEC
        ap = np.r_[b.angles, b.angles[:1]]
        ax.plot(rp * np.cos(ap), rp * np.sin(ap), "-", color="tab:green", lw=1)
        circ = np.linspace(0, 2 * np.pi, 200)
        ax.plot(
            b.radius / ARCSEC * np.cos(circ),
            b.radius / ARCSEC * np.sin(circ),
            "--",
            color="k",
            lw=0.8,
        )
        ax.set_aspect("equal")
        ax.set_xlabel("initial pointing error, el, arcsec")
        ax.set_ylabel("initial pointing error, x-el, arcsec")
        ax.set_title(f"{label}: radius {b.radius / ARCSEC:.1f}″ ({b.mode})", fontsize=9)
    fig.suptitle(f"{title}: locked (o) within {b.settings.lock_time:g} s or not (x)")
    return save_figure(fig, path)


def plot_trajectories(
    sc: Scenario, runs: dict, path: str | Path, title: str, seed_index: int = 0, t_max: float = 20.0
) -> Path:
    """Θ*(t) − Θ(t) of several runs on the beam contour over the first ``t_max`` s.

    ``runs`` maps a label to a recorded :class:`SimResult` (a cold start: it enters from 1′).
    """
    fig, axes = subplots(1, len(runs), figsize=(5.2 * len(runs), 4.6), squeeze=False)
    for ax, (label, r) in zip(axes[0], runs.items(), strict=True):
        sel = r.t <= t_max
        dev = -r.trace("error")[seed_index][:, sel] / ARCSEC
        _contour(ax, sc, 15.0)
        ax.plot(dev[0][::5], dev[1][::5], lw=0.6, color="k")
        ax.plot(dev[0, -1], dev[1, -1], "o", color="tab:red", ms=4)
        ax.set_xlim(-15, 15)
        ax.set_ylim(-15, 15)
        ax.set_aspect("equal")
        ax.set_xlabel("θ* − θ (el), arcsec")
        ax.set_ylabel("φ* − φ (x-el), arcsec")
        m = float(r.f[seed_index, (r.t >= sc.evaluation.window[0])].mean())
        ax.set_title(f"{label}\nfirst {t_max:g} s; mean signal {m:.3f}", fontsize=9)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_scenarios(table: dict, path: str | Path, title: str) -> Path:
    """Per-scenario mean (bar) and worst seed (marker) of several designs.

    ``table`` maps a design label to ``{scenario: per-seed values}``.
    """
    labels = list(table)
    names = list(next(iter(table.values())))
    fig, ax = subplots(figsize=(max(8.0, 0.9 * len(names)), 4.2))
    x = np.arange(len(names))
    wdt = 0.8 / len(labels)
    for j, lab in enumerate(labels):
        mean = [float(np.mean(table[lab][n])) for n in names]
        worst = [float(np.min(table[lab][n])) for n in names]
        ax.bar(x + (j - (len(labels) - 1) / 2) * wdt, mean, wdt, label=f"{lab} mean")
        ax.plot(x + (j - (len(labels) - 1) / 2) * wdt, worst, "kv", ms=4)
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    lo = min(min(np.min(v) for v in t.values()) for t in table.values())
    ax.set_ylim(max(0.0, min(0.8, lo - 0.02)), 1.0)
    ax.set_ylabel("mean signal (▼ worst seed)")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_figure(fig, path)
