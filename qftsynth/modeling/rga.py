"""Relative gain array for axis-coupling analysis, (2.5)–(2.7) of Ranka (2016)."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from qftsynth.errors import InputError

__all__ = ["RgaResult", "rga", "rga_of_system"]


@dataclass(frozen=True)
class RgaResult:
    """Relative gain array R = λ ⊗ (λ⁻¹)ᵀ (2.6) and its dominance check.

    Attributes
    ----------
    matrix : ndarray
        R (complex if the gain was evaluated at complex s).
    s : complex
        Where the gain λ = P(s) was evaluated (2.5).
    diagonal_dominant : bool
        True when every diagonal |R_ii| exceeds every off-diagonal entry of its row and
        column, i.e. the pairing input i → output i is the right one.
    max_offdiagonal : float
        Largest |R_ij|, i ≠ j: small means the axes can be designed as SISO loops.
    """

    matrix: np.ndarray
    s: complex
    diagonal_dominant: bool
    max_offdiagonal: float

    def decoupled(self, tol: float = 0.05) -> bool:
        """Whether R is within ``tol`` of the identity (weak coupling, §2.1.3)."""
        return bool(np.max(np.abs(self.matrix - np.eye(self.matrix.shape[0]))) <= tol)


def rga(gain, s: complex = 0.0) -> RgaResult:
    """RGA of a square gain matrix λ (2.6): R = λ ⊗ (λ⁻¹)ᵀ, ⊗ the element-wise product.

    Parameters
    ----------
    gain : array_like, shape (n, n)
        λ = P(s) (2.5).
    s : complex
        Recorded in the result only.
    """
    lam = np.asarray(gain)
    if lam.ndim != 2 or lam.shape[0] != lam.shape[1]:
        raise InputError(f"RGA needs a square gain matrix, got shape {lam.shape}", key="gain")
    try:
        inv = np.linalg.inv(lam)
    except np.linalg.LinAlgError as exc:
        raise InputError("gain matrix is singular: RGA undefined", key="gain") from exc
    R = lam * inv.T
    if np.allclose(np.imag(R), 0.0):
        R = np.real(R)
    a = np.abs(R)
    n = a.shape[0]
    off = a[~np.eye(n, dtype=bool)]
    dominant = all(
        a[i, i] > max(np.delete(a[i], i).max(initial=0), np.delete(a[:, i], i).max(initial=0))
        for i in range(n)
    )
    return RgaResult(
        matrix=R,
        s=complex(s),
        diagonal_dominant=bool(dominant),
        max_offdiagonal=float(off.max(initial=0.0)),
    )


def rga_of_system(sys, s: complex = 1.0) -> RgaResult:
    """RGA of an LTI system at ``s``.

    The dissertation evaluates at s = 1 rather than s = 0 (§2.1.3), because torque →
    position has two poles at the origin and P(0) is infinite.
    """
    if not isinstance(sys, control.LTI):
        raise InputError("expected a control.LTI system", key="sys")
    lam = np.asarray(sys(s))
    return rga(np.atleast_2d(lam), s)
