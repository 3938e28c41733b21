"""Reproductions of studies of Ranka (2016) that are not part of the general library.

The ESO uncertainty-reduction study of §3.1.2 (Figs 3.1–3.2): the disk family (3.8)
``P0·(1 + W·Δ)`` with ``P0 = 200/(s(s+3))``, ``W = (1.59s + 1)/(0.32s + 1)``, with and without an
order-2 ESO.  The observer closed forms it uses are :mod:`qftsynth.eso`'s; the figure is
:func:`qftsynth.gbt.plots.uncertainty_reduction_figure`.

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §3.1.2 (eq. 3.8, Figs. 3.1-3.2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..eso.observer import (
    ExtendedStateObserver,
    _check_omega,
    _check_real,
    equivalent_plant_response,
)

__all__ = ["UncertaintyReduction", "eq38_plant_responses", "uncertainty_reduction"]


@dataclass(frozen=True, eq=False)
class UncertaintyReduction:
    """Spread of ``|P|`` and ``|P_e|`` over the disk family of (3.8) (Figs 3.1–3.2).

    Attributes
    ----------
    omega : numpy.ndarray
        Frequency grid (rad/s), shape ``(n_freq,)``.
    omega0 : tuple of float
        ESO bandwidths studied.
    b0 : float
        Model gain of the ESO (200: the high-frequency gain of P0, ``s²·P0 → 200``).
    plant_mag_db : numpy.ndarray
        ``20·log10|P|`` for every family member, shape ``(n_members, n_freq)``.
    eso_mag_db : numpy.ndarray
        ``20·log10|P_e|``, shape ``(len(omega0), n_members, n_freq)``.
    table : tuple of dict
        Per ω0 and per frequency ``ω0/10, ω0, 10·ω0``: plant spread and P_e spread in dB.
    band : tuple of dict
        Per ω0, the mean (over 41 log-spaced points) of both spreads across the decade
        ``[ω0/100, ω0/10]`` — a figure of merit that is not hostage to a single frequency.
    """

    omega: np.ndarray
    omega0: tuple[float, ...]
    b0: float
    plant_mag_db: np.ndarray
    eso_mag_db: np.ndarray
    table: tuple[dict, ...]
    band: tuple[dict, ...] = ()

    def format_table(self) -> str:
        """The table as fixed-width text."""
        lines = [
            f"{'omega0':>8} {'omega':>9} {'|P| spread dB':>14} {'|Pe| spread dB':>15} "
            f"{'reduction dB':>13}"
        ]
        for row in self.table:
            lines.append(
                f"{row['omega0']:8.3g} {row['omega']:9.3g} {row['plant_spread_db']:14.3f} "
                f"{row['eso_spread_db']:15.3f} {row['reduction_db']:13.3f}"
            )
        for row in self.band:
            lines.append(
                f"{row['omega0']:8.3g} {'decade*':>9} {row['plant_spread_db']:14.3f} "
                f"{row['eso_spread_db']:15.3f} {row['reduction_db']:13.3f}"
            )
        if self.band:
            lines.append("* mean over [omega0/100, omega0/10]")
        return "\n".join(lines)


def eq38_plant_responses(omega: Any, n_circle: int = 360) -> np.ndarray:
    """Members of the disk family (3.8) at ``jω``: ``P0·(1 + W·Δ)``, Δ = 0 and ``|Δ| = 1``.

    ``P0 = 200/(s(s+3))``, ``W = (1.59s + 1)/(0.32s + 1)``.  Shape ``(n_circle + 1, n_freq)``;
    row 0 is the nominal plant.  Only the circle and its centre are sampled: since ``|W| > 1``
    for every ω > 0 the full disk contains members with ``|P| = 0`` and its spread is unbounded.
    """
    w = _check_omega(omega)
    if isinstance(n_circle, bool) or not isinstance(n_circle, (int, np.integer)) or n_circle < 3:
        raise InputError("must be an integer >= 3", key="n_circle")
    s = 1j * w
    P0 = 200.0 / (s * (s + 3.0))
    W = (1.59 * s + 1.0) / (0.32 * s + 1.0)
    delta = np.r_[0.0, np.exp(2j * np.pi * np.arange(n_circle) / n_circle)]
    return P0[None, :] * (1.0 + W[None, :] * delta[:, None])


def _spread_db(mag: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(mag.max(axis=0) / mag.min(axis=0))


def uncertainty_reduction(
    omega0: Sequence[float] = (1.0, 10.0, 100.0),
    b0: float = 200.0,
    omega: Any = None,
    n_circle: int = 360,
) -> UncertaintyReduction:
    """ESO uncertainty reduction for (3.8) with an order-2 ESO (Figs 3.1–3.2).

    Parameters
    ----------
    omega0 : sequence of float
        ESO bandwidths.
    b0 : float
        ESO model gain; 200 = ``lim s²·P0(s)``, the gain of the double integrator ``y'' = f + b0·u``
        that P0 becomes above its pole at 3 rad/s.
    omega : array_like, optional
        Plot grid; default 400 log-spaced points over [1e-2, 1e4] rad/s.  The table frequencies
        ``ω0/10, ω0, 10·ω0`` are always evaluated exactly.
    n_circle : int
        Samples of Δ on the unit circle (the centre Δ = 0 is added).

    Returns
    -------
    UncertaintyReduction
    """
    w0s = tuple(_check_real(v, "omega0") for v in omega0)
    grid = _check_omega(np.logspace(-2, 4, 400) if omega is None else omega)
    P = eq38_plant_responses(grid, n_circle)
    eso_db, rows, band = [], [], []
    for w0 in w0s:
        eso = ExtendedStateObserver(2, b0, w0)
        eso_db.append(20 * np.log10(np.abs(equivalent_plant_response(P, grid, eso))))
        wt = np.array([w0 / 10, w0, 10 * w0])
        Pt = eq38_plant_responses(wt, n_circle)
        sp = _spread_db(np.abs(Pt))
        se = _spread_db(np.abs(equivalent_plant_response(Pt, wt, eso)))
        for k in range(3):
            rows.append(
                {
                    "omega0": w0,
                    "omega": float(wt[k]),
                    "plant_spread_db": float(sp[k]),
                    "eso_spread_db": float(se[k]),
                    "reduction_db": float(sp[k] - se[k]),
                }
            )
        wb = np.logspace(np.log10(w0 / 100), np.log10(w0 / 10), 41)
        Pb = eq38_plant_responses(wb, n_circle)
        bp = float(np.mean(_spread_db(np.abs(Pb))))
        be = float(np.mean(_spread_db(np.abs(equivalent_plant_response(Pb, wb, eso)))))
        band.append(
            {"omega0": w0, "plant_spread_db": bp, "eso_spread_db": be, "reduction_db": bp - be}
        )
    return UncertaintyReduction(
        omega=grid,
        omega0=w0s,
        b0=float(b0),
        plant_mag_db=20 * np.log10(np.abs(P)),
        eso_mag_db=np.array(eso_db),
        table=tuple(rows),
        band=tuple(band),
    )
