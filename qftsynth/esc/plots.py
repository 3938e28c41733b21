"""Figures in the style of Figs 4.9-4.13: Θ*−Θ on the beam contour, the signal, the command."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qftsynth._io import save_figure  # noqa: E402
from qftsynth.esc.scenario import ARCSEC, Scenario  # noqa: E402
from qftsynth.esc.simulator import SimResult  # noqa: E402

__all__ = ["plot_run", "plot_command", "plot_comparison"]


def _contour(ax, sc: Scenario, lim: float) -> None:
    g = np.linspace(-lim, lim, 201)
    X, Y = np.meshgrid(g, g)
    P = np.asarray(sc.beam.P) * ARCSEC**2
    F = sc.beam.peak * np.exp(-(P[0, 0] * X**2 + 2 * P[0, 1] * X * Y + P[1, 1] * Y**2))
    cs = ax.contour(X, Y, F, levels=[0.1, 0.3, 0.5, 0.7, 0.9, 0.97], cmap="viridis")
    ax.clabel(cs, fontsize=7)


def plot_run(sc: Scenario, r: SimResult, title: str, path: str | Path, seed_index: int = 0,
             window: tuple[float, float] | None = None) -> Path:
    """(a) Θ*(t) − Θ(t) on the contour of f, (b) the normalised signal f(t) (Figs 4.9-4.11)."""
    window = window or sc.evaluation.window
    t = r.t
    sel = (t >= window[0]) & (t <= window[1])
    dev = -r.error[seed_index] / ARCSEC            # Θ* − Θ in arcsec
    lim = max(10.0, float(np.percentile(np.abs(dev[:, sel]), 99.5)) * 1.2)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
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


def plot_command(sc: Scenario, r: SimResult, title: str, path: str | Path,
                 seed_index: int = 0, zoom: tuple[float, float] = (100.0, 102.0)) -> Path:
    """The command to the subreflector servo, full and zoomed (Figs 4.12, 4.13)."""
    c = r.command[seed_index] / ARCSEC
    t = r.t
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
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


def plot_comparison(per_seed: dict[str, list[float]], seeds, title: str,
                    path: str | Path) -> Path:
    """Per-seed mean signal of several designs (held-out comparison)."""
    fig, ax = plt.subplots(figsize=(8, 3.8))
    x = np.arange(len(seeds))
    for name, vals in per_seed.items():
        ax.plot(x, vals, "o-", ms=3, label=f"{name} (mean {np.mean(vals):.4f})")
    ax.set_xticks(x, [str(s) for s in seeds], fontsize=7)
    ax.set_xlabel("held-out wind seed")
    ax.set_ylabel("mean signal 20-200 s")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_figure(fig, path)
