"""The excess in dB of a spec on a sampled map, per (plant, frequency): ``<= 0`` is met.

:func:`spec_excess` compares a closed-loop map with its spec's bound (upper, lower or both);
:func:`rp_excess` is the ``robust_performance`` sum ``|W1·S| + |W2·T|`` against 1, and
:func:`spread_excess` the spread of ``|T|`` over the set (the 2-DOF tracking condition)
against the ratio of its two bounds.
"""

from __future__ import annotations

import numpy as np

from ..specs import Spec, excess_lower_db, excess_upper_db


def spec_excess(
    spec: Spec, q: np.ndarray, omega: np.ndarray, members: np.ndarray | None = None
) -> np.ndarray:
    """Excess in dB per (plant, frequency); −inf outside the band.

    ``members`` maps each row of ``q`` to its model, for per-member bounds.
    """
    mask = spec.in_band(omega)
    out = np.full(q.shape, -np.inf)
    if not mask.any():
        return out
    w = omega[mask]
    qm = q[:, mask]
    if spec.info.two_sided:
        parts = []
        if spec.upper is not None:
            parts.append(excess_upper_db(qm, spec.upper.magnitude(w)[None, :]))
        if spec.lower is not None:
            parts.append(excess_lower_db(qm, spec.lower.magnitude(w)[None, :]))
        out[:, mask] = np.maximum.reduce(parts) if len(parts) > 1 else parts[0]
        return out
    assert (
        spec.bound is not None
    )  # every other frequency-domain kind has a bound (the loader's check)
    out[:, mask] = excess_upper_db(qm, spec.bound.magnitude_for(w, members))
    return out


def rp_excess(
    spec: Spec, S: np.ndarray, T: np.ndarray, omega: np.ndarray, members: np.ndarray | None
) -> np.ndarray:
    """``robust_performance``: ``20·log10(|W1·S| + |W2·T|)`` per (plant, frequency) in its band,
    −inf outside (the sum's bound is 1)."""
    mask = spec.in_band(omega)
    out = np.full(S.shape, -np.inf)
    if mask.any():
        v = spec.robust_performance_value(S[:, mask], T[:, mask], omega[mask], members)
        # excess_upper_db broadcasts a scalar bound; its annotation (specs.py, being split) says
        # ndarray only
        out[:, mask] = excess_upper_db(v, 1.0)
    return out


def spread_excess(spec: Spec, hi: np.ndarray, lo: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Spread excess in dB from the largest and smallest magnitude over the set, per ω."""
    assert spec.upper is not None and spec.lower is not None  # a spread spec has both bounds
    mask = spec.in_band(omega)
    ex = np.full(omega.size, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        ex[mask] = 20 * (np.log10(hi[mask]) - np.log10(lo[mask])) - 20 * (
            np.log10(spec.upper.magnitude(omega[mask]))
            - np.log10(spec.lower.magnitude(omega[mask]))
        )
    return np.where(np.isnan(ex), np.inf, ex)
