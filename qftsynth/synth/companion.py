"""Closed-loop poles of many polynomials of one degree at once: stacked companion matrices.

Both the design set's stability oracle (:class:`~qftsynth.synth.oracle.StabilityOracle`) and
the exact stabilising gain set (:mod:`~qftsynth.synth.dsplit`) reduce a batch of
characteristic polynomials of one degree, each already balanced and made monic, to the one
number the search needs: the relative spectral abscissa ``max Re λ / max |λ|``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["monic_relative_abscissa"]


def monic_relative_abscissa(cs: np.ndarray) -> np.ndarray:
    """``max Re λ / max |λ|`` of the roots of every row of ``cs``.

    Parameters
    ----------
    cs : ndarray, shape (m, deg + 1)
        Monic polynomials (``cs[:, 0] == 1``), highest power first, of one degree ``deg >= 1``.

    Returns
    -------
    ndarray, shape (m,)
        The relative abscissa of each row (1 where the eigenvalues are not finite: treated as
        unstable).  The roots are the eigenvalues of the companion matrices, solved in one
        stacked LAPACK call (which balances each matrix).
    """
    m, n = cs.shape
    deg = n - 1
    comp = np.zeros((m, deg, deg))
    comp[:, 0, :] = -cs[:, 1:]
    if deg > 1:
        comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    with np.errstate(all="ignore"):
        ev = np.linalg.eigvals(comp)
        rel = ev.real.max(axis=1) / np.maximum(np.abs(ev).max(axis=1), 1e-300)
    return np.where(np.isfinite(rel), rel, 1.0)
