"""Reproduction of Figs 4.9-4.11 under three readings of the thesis's dither amplitude.

Readings of a_1 = a_2 in (4.15):

``printed``
    1e-10 rad, as printed.
``text``
    1″ = 4.848e-6 rad, the text's "±1 arcsecond" (Fig. 4.13).
``calibrated``
    The a for which (4.2), evaluated literally as printed (:func:`thesis_formula_poles`),
    puts the slow pair at |−0.0145 ± 0.0184j| of (4.16).  It reproduces both the real and the
    imaginary part (the match is a check, only the modulus is fitted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from qftsynth.gbt.esc.design import thesis_design
from qftsynth.gbt.esc.scenario import Scenario
from qftsynth.gbt.esc.simulator import MODES, simulate
from qftsynth.gbt.esc.stability import averaged_poles, slow_pair, thesis_formula_poles

__all__ = ["ReproRow", "calibrated_amplitude", "readings", "reproduction_table", "format_table"]


@dataclass(frozen=True)
class ReproRow:
    """One (reading, demodulation phase) line of the reproduction table."""

    reading: str
    amplitude: float
    demod: str
    means: dict  # mode -> mean signal over the seeds
    per_seed: dict  # mode -> tuple of per-seed means
    averaged_slow_pole: complex
    max_real_pole: float


def calibrated_amplitude(sc: Scenario) -> float:
    """a such that the slow pair of (4.2)-as-printed has the modulus of (4.16)'s slow pair.

    Parameters
    ----------
    sc : Scenario
        The scenario with the thesis's parameters (Ranka (2016), eq. (4.15)).

    Returns
    -------
    float
        The dither amplitude in rad.
    """
    target = abs(complex(*sc.thesis.target_slow_pole))

    def gap(log_a: float) -> float:
        return abs(slow_pair(thesis_formula_poles(sc, 10.0**log_a))) - target

    return float(10.0 ** brentq(gap, -16.0, -4.0, xtol=1e-12))


def readings(sc: Scenario) -> dict[str, float]:
    """The three amplitude readings, rad."""
    return {
        "printed": sc.thesis.amplitude_printed,
        "text": sc.thesis.amplitude_text,
        "calibrated": calibrated_amplitude(sc),
    }


def reproduction_table(
    sc: Scenario, seeds=None, *, demods=("compensated", "literal"), horizon: float | None = None
) -> list[ReproRow]:
    """Mean signal of QD only / ESC only / ESC + QD for every reading and demodulation phase.

    Parameters
    ----------
    sc : Scenario
        The scenario with the thesis's parameters.
    seeds : iterable of int, optional
        Wind seeds (default: ``evaluation.train_seeds``).
    demods : sequence of {"compensated", "literal"}
        The demodulation-phase readings compared.
    horizon : float, optional
        Simulated time in seconds (default: the scenario's; the mean is then taken over the
        last 90 %).

    Returns
    -------
    list of ReproRow
        One row per (amplitude reading, demodulation phase): mean signals per mode and seed,
        the slow averaged pole and the largest real part of the averaged poles.
    """
    seeds = tuple(sc.evaluation.train_seeds if seeds is None else seeds)
    window = sc.evaluation.window if horizon is None else (0.1 * horizon, horizon)
    rows = []
    qd_cache = None
    for name, a in readings(sc).items():
        for demod in demods:
            d = thesis_design(sc, a, demod)
            means, per = {}, {}
            for mode in MODES:
                if mode == "qd" and qd_cache is not None:
                    f = qd_cache  # the ESC is off: identical for every reading
                else:
                    f = simulate(sc, d, seeds, mode, horizon=horizon, record=False).mean_signal(
                        window
                    )
                    if mode == "qd":
                        qd_cache = f
                means[mode] = float(np.mean(f))
                per[mode] = tuple(float(v) for v in f)
            lam = averaged_poles(sc, d)
            rows.append(
                ReproRow(name, a, demod, means, per, slow_pair(lam), float(np.max(lam.real)))
            )
    return rows


def format_table(sc: Scenario, rows: list[ReproRow]) -> str:
    """Markdown table of :func:`reproduction_table` against the thesis's 0.56/0.47/0.9675."""
    rep = sc.thesis.reported
    lines = [
        "| reading | a (rad) | demod phase | QD only | ESC only | ESC + QD "
        "| averaged slow pole | max Re |",
        "|---|---|---|---|---|---|---|---|",
        f"| thesis (Figs 4.9-4.11) | | | {rep[0]:.4f} | {rep[1]:.4f} | {rep[2]:.4f} "
        f"| -0.0145 ± 0.0184j | |",
    ]
    for r in rows:
        lam = r.averaged_slow_pole
        lines.append(
            f"| {r.reading} | {r.amplitude:.4g} | {r.demod} | {r.means['qd']:.4f} | "
            f"{r.means['esc']:.4f} | {r.means['esc+qd']:.4f} | "
            f"{lam.real:.4f} ± {abs(lam.imag):.4f}j | {r.max_real_pole:.4f} |"
        )
    return "\n".join(lines)
