"""Observer/Kalman filter identification (OKID) and the Eigensystem Realization Algorithm (ERA).

Equations (2.25)–(2.30) of Ranka (2016), after Juang's OKID/ERA: observer Markov parameters
are fitted to input/output data by least squares, the system Markov parameters are
recovered from them, and ERA realises a discrete state-space model from the Hankel
matrices H(0), H(1) of the Markov parameters, truncated by an SVD.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from qftsynth.errors import InputError

__all__ = [
    "EraResult",
    "observer_markov",
    "system_markov",
    "okid_markov",
    "hankel",
    "era",
    "okid_era",
    "modal_parameters",
    "fit_error",
]


def _as_2d(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise InputError(f"expected a (samples, channels) array, got shape {x.shape}", key=name)
    return x


def observer_markov(
    u: np.ndarray, y: np.ndarray, p: int, *, rcond: float | None = None
) -> np.ndarray:
    """Least-squares observer Markov parameters Ȳ = [D, CB̄, CĀB̄, ..., CĀ^{p−1}B̄] (2.27).

    Fits y(k) = D u(k) + Σ_{i=1}^{p} Ȳ_i v(k−i) with v = [u; y], for the observer (2.26).

    Parameters
    ----------
    u : ndarray, shape (N, r)
    y : ndarray, shape (N, m)
    p : int
        Number of observer Markov parameters (observer order).

    Returns
    -------
    ndarray, shape (m, r + p(r+m))
    """
    u, y = _as_2d(u, "u"), _as_2d(y, "y")
    N, r = u.shape
    m = y.shape[1]
    if y.shape[0] != N:
        raise InputError("u and y must have the same number of samples", key="y")
    if p < 1 or N <= p * (r + m) + r:
        raise InputError(f"need more than {p * (r + m) + r} samples for p = {p}", key="p")
    v = np.hstack([u, y])
    rows = N - p
    # regressor row k: [u(k), v(k-1), ..., v(k-p)]
    Phi = np.empty((rows, r + p * (r + m)))
    Phi[:, :r] = u[p:]
    for i in range(1, p + 1):
        Phi[:, r + (i - 1) * (r + m) : r + i * (r + m)] = v[p - i : N - i]
    sol, *_ = np.linalg.lstsq(Phi, y[p:], rcond=rcond)
    return sol.T


def system_markov(ybar: np.ndarray, r: int, m: int, n_markov: int) -> np.ndarray:
    """System Markov parameters Y_0..Y_{n_markov} from observer Markov parameters.

    With Ȳ_k = [Ȳ_k⁽¹⁾, M_k] (M_k the coefficient of y(k−i)), Y_0 = D and
    Y_k = Ȳ_k⁽¹⁾ + Σ_{i=1}^{k} M_i Y_{k−i}, where Ȳ_k = 0 beyond the observer order.

    Returns
    -------
    ndarray, shape (n_markov + 1, m, r)
    """
    p = (ybar.shape[1] - r) // (r + m)
    D = ybar[:, :r]
    Y = np.zeros((n_markov + 1, m, r))
    Y[0] = D
    blocks = [ybar[:, r + (i - 1) * (r + m) : r + i * (r + m)] for i in range(1, p + 1)]
    for k in range(1, n_markov + 1):
        acc = blocks[k - 1][:, :r].copy() if k <= p else np.zeros((m, r))
        for i in range(1, min(k, p) + 1):
            acc += blocks[i - 1][:, r:] @ Y[k - i]
        Y[k] = acc
    return Y


def okid_markov(u, y, p: int, n_markov: int) -> np.ndarray:
    """OKID: system Markov parameters Y_0..Y_{n_markov} from input/output data."""
    u, y = _as_2d(u, "u"), _as_2d(y, "y")
    return system_markov(observer_markov(u, y, p), u.shape[1], y.shape[1], n_markov)


def hankel(markov: np.ndarray, k: int, rows: int, cols: int) -> np.ndarray:
    """Block Hankel matrix H(k) of (2.28), blocks Y_{k+1+i+j}, i < rows, j < cols."""
    need = k + rows + cols - 1
    if markov.shape[0] <= need:
        raise InputError(f"need Markov parameters up to Y_{need}", key="markov")
    return np.block([[markov[k + 1 + i + j] for j in range(cols)] for i in range(rows)])


@dataclass(frozen=True)
class EraResult:
    """A realisation found by ERA.

    Attributes
    ----------
    sys : control.StateSpace
        Discrete model (2.25) with sample time ``dt``.
    singular_values : ndarray
        All singular values of H(0), to judge the truncation order.
    """

    sys: control.StateSpace
    singular_values: np.ndarray

    def modes(self) -> dict[str, np.ndarray]:
        """Modal frequencies (Hz), damping ratios and modal contributions; see
        :func:`modal_parameters`."""
        return modal_parameters(self.sys)


def era(
    markov: np.ndarray, order: int, dt: float, *, rows: int | None = None, cols: int | None = None
) -> EraResult:
    """Eigensystem Realization Algorithm (2.28)–(2.29).

    Parameters
    ----------
    markov : ndarray, shape (L+1, m, r)
        Y_0 = D, Y_k = C A^{k−1} B.
    order : int
        Model order n (number of singular values kept).
    dt : float
        Sample time of the Markov parameters.
    rows, cols : int, optional
        Block rows ν and columns ξ of the Hankel matrix (default: as many as the data allow,
        split evenly).
    """
    L = markov.shape[0] - 1
    m, r = markov.shape[1:]
    if rows is None or cols is None:
        avail = L - 1  # H(1) needs Y_{rows+cols}
        # balance the Hankel matrix so rows·m ≈ cols·r
        rows = rows or max(1, (avail * r) // (m + r))
        cols = cols or max(1, avail - rows)
    if order > min(rows * m, cols * r):
        raise InputError(
            f"order {order} exceeds the Hankel rank limit {min(rows * m, cols * r)}", key="order"
        )
    H0 = hankel(markov, 0, rows, cols)
    H1 = hankel(markov, 1, rows, cols)
    R, S, Vt = np.linalg.svd(H0, full_matrices=False)
    Rn, Sn, Vn = R[:, :order], S[:order], Vt[:order].T
    si = 1.0 / np.sqrt(Sn)
    sq = np.sqrt(Sn)
    A = (si[:, None] * (Rn.T @ H1 @ Vn)) * si[None, :]
    B = (sq[:, None] * Vn.T)[:, :r]
    C = (Rn * sq[None, :])[:m]
    D = markov[0]
    return EraResult(sys=control.ss(A, B, C, D, dt), singular_values=S)


def okid_era(
    u,
    y,
    dt: float,
    *,
    p: int = 60,
    order: int = 40,
    n_markov: int | None = None,
    rows: int | None = None,
    cols: int | None = None,
) -> EraResult:
    """Identify a discrete model from data: OKID Markov parameters, then ERA.

    Defaults follow §2.3.1: 60 (observer) Markov parameters and order 40.  ``n_markov``
    (default 3p) system Markov parameters are formed by the OKID recursion, so that the
    Hankel matrix spans several periods of the slowest mode.
    """
    n_markov = 3 * p if n_markov is None else n_markov
    Y = okid_markov(u, y, p, n_markov)
    return era(Y, order, dt, rows=rows, cols=cols)


def modal_parameters(sys: control.StateSpace) -> dict[str, np.ndarray]:
    """Frequencies, damping ratios and modal contributions of a (discrete or continuous) model.

    One entry per eigenvalue with non-negative imaginary part.  The contribution of mode i
    is ‖C v_i w_iᴴ B‖ divided by its distance to the stability boundary (1 − |λ| for
    discrete, −Re λ for continuous), i.e. the size of its resonance peak; spurious noise
    modes of ERA are small by this measure.
    """
    A, B, C = np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    dt = sys.dt if sys.isdtime() else None
    lc = np.log(lam.astype(complex)) / dt if dt else lam.astype(complex)
    keep = lc.imag >= -1e-12
    wn = np.abs(lc)
    zeta = np.where(wn > 0, -lc.real / np.where(wn > 0, wn, 1.0), 1.0)
    contrib = np.empty(lam.size)
    for i in range(lam.size):
        res = np.linalg.norm(np.outer(C @ V[:, i], W[i] @ B))
        dist = (1 - abs(lam[i])) if dt else -lam[i].real
        contrib[i] = res / max(dist, 1e-15)
    order = np.argsort(wn[keep])
    return dict(
        freq_hz=(wn[keep] / (2 * np.pi))[order],
        zeta=zeta[keep][order],
        contribution=contrib[keep][order],
    )


def fit_error(y_measured: np.ndarray, y_model: np.ndarray) -> np.ndarray:
    """Percentage fit error e% = ‖y_m − y_s‖₂/‖y_m‖₂ × 100 (2.30), per output column."""
    ym, ys = _as_2d(y_measured, "y_measured"), _as_2d(y_model, "y_model")
    if ym.shape != ys.shape:
        raise InputError("measured and model records differ in shape", key="y_model")
    return 100.0 * np.linalg.norm(ym - ys, axis=0) / np.linalg.norm(ym, axis=0)
