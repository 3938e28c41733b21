"""Design objectives: high-frequency gain, low-frequency gain, crossover.

See docs/architecture.md#from-specifications-to-constraints.

All three are reported for every design; the problem's ``[objective]`` picks the one optimised.
Each is also given as a *minimised merit* ``f`` in natural-log units, used by both backends:

* ``min_hf_gain``: ``f = ln |b_m / a_n|`` — the ratio of leading coefficients of C, the classic
  QFT cost (sensor-noise amplification).  For products of gains, real zeros/poles and complex
  pairs, ``f`` is *linear* in the log parameters, so the linearised step of the convex backend is
  exact for it.
* ``max_lf_gain``: ``f = −ln |C(j ω_lf)|``, ``ω_lf`` the lowest design frequency (disturbance
  rejection).
* ``min_crossover``: ``f = ln ω_c``, ``ω_c`` the highest frequency where the nominal
  ``|L0(jω)|`` falls through 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["ObjectiveValues", "objective_values", "merit_function", "crossover_frequency"]


@dataclass(frozen=True)
class ObjectiveValues:
    """The three objectives of one design."""

    hf_gain_db: float
    lf_gain_db: float
    crossover: float
    lf_omega: float

    def to_json(self) -> dict:
        return {
            "hf_gain_db": _j(self.hf_gain_db),
            "lf_gain_db": _j(self.lf_gain_db),
            "crossover_rad_s": _j(self.crossover),
            "lf_omega_rad_s": self.lf_omega,
        }

    def value(self, kind: str) -> float:
        """The objective named ``kind`` in its display unit (dB or rad/s)."""
        return {
            "min_hf_gain": self.hf_gain_db,
            "max_lf_gain": self.lf_gain_db,
            "min_crossover": self.crossover,
        }[kind]


def _j(x: float):
    return float(x) if math.isfinite(x) else None


def crossover_frequency(L0: np.ndarray, omega: np.ndarray) -> float:
    """Highest ω where ``|L0|`` crosses 1 from above (log-linear interpolation); nan if none."""
    m = np.log(np.abs(L0) + 1e-300)
    idx = np.flatnonzero((m[:-1] >= 0) & (m[1:] < 0))
    if idx.size == 0:
        return float("nan")
    k = int(idx[-1])
    lw = np.log(omega)
    t = m[k] / (m[k] - m[k + 1])
    return float(np.exp(lw[k] + t * (lw[k + 1] - lw[k])))


def objective_values(
    num,
    den,
    nominal_response: Callable[[np.ndarray], np.ndarray],
    omega_lf: float,
    omega_range: tuple[float, float],
) -> ObjectiveValues:
    """All three objectives of a controller ``num/den`` (descending coefficients)."""
    num, den = np.atleast_1d(num), np.atleast_1d(den)
    hf = 20 * math.log10(abs(num[0] / den[0]))
    lf = 20 * math.log10(abs(np.polyval(num, 1j * omega_lf) / np.polyval(den, 1j * omega_lf)))
    w = np.logspace(math.log10(omega_range[0]), math.log10(omega_range[1]), 800)
    L0 = nominal_response(w) * np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    return ObjectiveValues(hf, lf, crossover_frequency(L0, w), omega_lf)


def merit_function(
    kind: str,
    nominal_response: Callable[[np.ndarray], np.ndarray],
    omega_lf: float,
    omega_range: tuple[float, float],
) -> Callable[[np.ndarray, np.ndarray], float]:
    """``f(num, den)`` minimised by the backends for objective ``kind`` (natural-log units)."""
    if kind == "min_hf_gain":
        return lambda num, den: math.log(abs(num[0] / den[0]) + 1e-300)
    if kind == "max_lf_gain":
        s = 1j * omega_lf
        return lambda num, den: -math.log(abs(np.polyval(num, s) / np.polyval(den, s)) + 1e-300)
    w = np.logspace(math.log10(omega_range[0]), math.log10(omega_range[1]), 800)
    P0 = nominal_response(w)

    def crossover(num, den):
        L0 = P0 * np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
        wc = crossover_frequency(L0, w)
        if math.isfinite(wc):
            return math.log(wc)
        # no crossing in range: |L0| > 1 at the top means the crossover lies beyond it (worst),
        # |L0| < 1 everywhere means it lies below the range (best)
        return math.log(w[-1]) + 1.0 if abs(L0[-1]) > 1 else math.log(w[0])

    return crossover
