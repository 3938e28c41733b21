"""Modal state-space models, approximate modal Hankel singular values and mode selection.

Implements the modal form (2.3)/(2.8) of Ranka (2016), chapter 2, and the approximate
HSV formula (2.9) used there for model reduction.  Exact HSVs are computed from the
controllability and observability Gramians of the stable (flexible) part, because slycot
(python-control's balanced-truncation backend) is not a dependency of qftsynth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg as sla

from qftsynth.errors import InputError

__all__ = [
    "ModalData",
    "modal_state_space",
    "modal_from_nodal",
    "modal_blocks",
    "approximate_hsv",
    "exact_hsv",
    "select_modes",
]


@dataclass(frozen=True)
class ModalData:
    """Modal parameters of a linear structure.

    Parameters
    ----------
    freq_hz : tuple of float
        Natural frequencies f_i in Hz (0 for a rigid-body mode).
    zeta : tuple of float
        Damping ratios ζ_i.
    b : ndarray, shape (n_modes, n_inputs)
        Modal input participation (rows of B_mi in (2.8)).
    c_pos, c_vel, c_acc : ndarray, shape (n_outputs, n_modes)
        Output mode shapes for displacement, velocity and acceleration outputs.  An output
        row may mix them; acceleration outputs produce a feed-through term (the matrix D
        of (2.1)).
    """

    freq_hz: tuple[float, ...]
    zeta: tuple[float, ...]
    b: np.ndarray
    c_pos: np.ndarray
    c_vel: np.ndarray
    c_acc: np.ndarray


def _as_matrix(x, rows: int, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(x, dtype=float))
    if arr.ndim == 1:
        arr = arr.reshape(rows, -1) if arr.size % rows == 0 and rows > 1 else arr.reshape(-1, 1)
    if arr.shape[0] != rows:
        raise InputError(f"expected {rows} rows, got shape {arr.shape}", key=name)
    return arr


def modal_state_space(
    freq_hz: Sequence[float],
    zeta: float | Sequence[float],
    b,
    c_pos=None,
    c_vel=None,
    c_acc=None,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> control.StateSpace:
    """Build the block-diagonal modal state-space model (2.8).

    Each mode contributes the block ``A_mi = [[0, 1], [-ω_i², -2ζ_iω_i]]`` with modal
    state ``(q_i, q̇_i)``, ``B_mi = [0; b_i]`` and ``C_mi = [c_pos,i, c_vel,i]``.  For a
    SISO displacement output the residue of mode i is ``r_i = b_i·c_pos,i``, so the
    transfer function is ``Σ r_i/(s² + 2ζ_iω_i s + ω_i²)``.

    Parameters
    ----------
    freq_hz : sequence of float
        Natural frequencies in Hz; 0 gives a rigid-body mode (double integrator).
    zeta : float or sequence of float
        Modal damping ratios.
    b : array_like, shape (n_modes,) or (n_modes, n_inputs)
        Modal input participation factors.
    c_pos, c_vel, c_acc : array_like, shape (n_outputs, n_modes), optional
        Output mode shapes for displacement, velocity and acceleration.  At least one.
    inputs, outputs : sequence of str, optional
        Signal names.

    Returns
    -------
    control.StateSpace
    """
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    n = w.size
    z = np.broadcast_to(np.asarray(zeta, dtype=float), (n,)).copy()
    if np.any(w < 0) or np.any(z < 0):
        raise InputError("frequencies and damping ratios must be non-negative", key="freq_hz")
    B = np.asarray(b, dtype=float).reshape(n, -1)
    mats = [m for m in (c_pos, c_vel, c_acc) if m is not None]
    if not mats:
        raise InputError("give at least one of c_pos, c_vel, c_acc", key="c_pos")
    n_out = np.atleast_2d(np.asarray(mats[0], dtype=float)).shape[0]

    def _c(m):
        return (
            np.zeros((n_out, n))
            if m is None
            else np.atleast_2d(np.asarray(m, float)).reshape(n_out, n)
        )

    cp, cv, ca = _c(c_pos), _c(c_vel), _c(c_acc)
    A = np.zeros((2 * n, 2 * n))
    Bm = np.zeros((2 * n, B.shape[1]))
    C = np.zeros((n_out, 2 * n))
    # q̈ = -ω²q - 2ζωq̇ + b u, so an acceleration output adds columns and feed-through.
    D = ca @ B
    for i in range(n):
        k = 2 * i
        A[k, k + 1] = 1.0
        A[k + 1, k] = -(w[i] ** 2)
        A[k + 1, k + 1] = -2.0 * z[i] * w[i]
        Bm[k + 1] = B[i]
        C[:, k] = cp[:, i] - ca[:, i] * w[i] ** 2
        C[:, k + 1] = cv[:, i] - ca[:, i] * 2.0 * z[i] * w[i]
    kw = {}
    if inputs is not None:
        kw["inputs"] = list(inputs)
    if outputs is not None:
        kw["outputs"] = list(outputs)
    return control.ss(A, Bm, C, D, **kw)


def modal_from_nodal(A, B, C, D, Phi) -> control.StateSpace:
    """Project a nodal model onto mode shapes, x_n = Φ x_q (2.2)–(2.3).

    Uses the pseudo-inverse Φ† = (ΦᵀΦ)⁻¹Φᵀ, so Φ must have full column rank.
    """
    Phi = np.asarray(Phi, dtype=float)
    if np.linalg.matrix_rank(Phi) < Phi.shape[1]:
        raise InputError("mode-shape matrix Φ must have full column rank", key="Phi")
    Pinv = np.linalg.pinv(Phi)
    return control.ss(Pinv @ A @ Phi, Pinv @ B, np.asarray(C) @ Phi, D)


def modal_blocks(sys: control.StateSpace) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """Split a modal-form model (2.8) into per-mode data ``(ω_i, ζ_i, B_mi, C_mi)``.

    Assumes the 2×2 block-diagonal layout produced by :func:`modal_state_space`.
    """
    A, B, C = np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    if A.shape[0] % 2:
        raise InputError("modal model must have an even number of states", key="A")
    out = []
    for k in range(0, A.shape[0], 2):
        w2 = -A[k + 1, k]
        w = float(np.sqrt(max(w2, 0.0)))
        z = float(-A[k + 1, k + 1] / (2 * w)) if w > 0 else 0.0
        out.append((w, z, B[k : k + 2], C[:, k : k + 2]))
    return out


def approximate_hsv(sys: control.StateSpace) -> np.ndarray:
    """Approximate modal Hankel singular values γ_i = ‖B_mi‖₂‖C_mi‖₂/(4ζ_iω_i) (2.9).

    (2.9) holds in Gawronski's modal coordinates (ω_i q_i, q̇_i); the blocks of
    :func:`modal_state_space` use (q_i, q̇_i), so they are rescaled first: B_mi keeps its
    velocity row and C_mi becomes [c_pos/ω_i, c_vel].  For a displacement output this gives
    |b c|/(4ζω²), for a velocity output |b c|/(4ζω).  Rigid-body modes (ω_i = 0) get
    γ_i = ∞, as in Table 2.1.
    """
    g = []
    for w, z, Bm, Cm in modal_blocks(sys):
        if w == 0 or z == 0:
            g.append(np.inf)
            continue
        Bs = np.vstack([Bm[0] * w, Bm[1]])
        Cs = np.column_stack([Cm[:, 0] / w, Cm[:, 1]])
        g.append(np.linalg.norm(Bs, 2) * np.linalg.norm(Cs, 2) / (4 * z * w))
    return np.asarray(g)


def exact_hsv(sys: control.StateSpace) -> np.ndarray:
    """Exact Hankel singular values of the stable part, from the Gramians.

    Modes on the imaginary axis (rigid body) are removed first by a Schur-based
    stable/unstable split, since the Gramians only exist for the stable part.

    Returns
    -------
    ndarray
        HSVs sorted in decreasing order.
    """
    A, B, C = np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    T, Z, sdim = sla.schur(A, output="real", sort=lambda x: x.real < -1e-9)
    As = T[:sdim, :sdim]
    # Decouple the stable block exactly: solve the Sylvester equation of the block triangle.
    X = sla.solve_sylvester(As, -T[sdim:, sdim:], -T[:sdim, sdim:]) if sdim < A.shape[0] else None
    Bz = Z.T @ B
    Cz = C @ Z
    Bs = Bz[:sdim] - (X @ Bz[sdim:] if X is not None else 0)
    Cs = Cz[:, :sdim]
    Wc = sla.solve_continuous_lyapunov(As, -Bs @ Bs.T)
    Wo = sla.solve_continuous_lyapunov(As.T, -Cs.T @ Cs)
    ev = np.linalg.eigvals(Wc @ Wo)
    return np.sort(np.sqrt(np.abs(ev.real)))[::-1]


def select_modes(
    freq_hz: Sequence[float],
    hsv: Sequence[float],
    *,
    threshold: float = 0.1,
    fmax: float | None = 2.0,
    fmin: float = 0.0,
    keep_rigid: bool = False,
) -> np.ndarray:
    """Indices of the modes kept by the HSV-threshold rule of §2.1.4.

    A mode is kept when fmin < f ≤ fmax (fmax=None: no upper limit) and γ > threshold.
    Rigid-body modes (γ = ∞) are excluded unless ``keep_rigid``, because the surrogate adds
    its rigid-body integrator separately.
    """
    f = np.asarray(freq_hz, dtype=float)
    g = np.asarray(hsv, dtype=float)
    if f.shape != g.shape:
        raise InputError("freq_hz and hsv must have the same length", key="hsv")
    rigid = ~np.isfinite(g)
    band = (f > fmin) & (f <= (np.inf if fmax is None else fmax))
    keep = band & (g > threshold) & ~rigid
    if keep_rigid:
        keep |= rigid
    return np.flatnonzero(keep)
