"""The robust-performance sum ``|W1·S| + |W2·T|`` and its exact worst case over a disk of plants.

With the loop ``L = P·g`` (``g = C·H``: controller times sensor), ``S = 1/(1 + L)`` and
``T = L/(1 + L)``, the sum at a plant ``P = c + r·u`` of the disk ``|P − c| <= r``
(``|u| <= 1``; the multiplicative disk ``P0·(1 + W·Δ)`` is ``c = P0``, ``r = |P0·W|``, the
additive one ``P0 + W·Δ`` is ``r = |W|``) is::

    f(u) = (A + |B0 + B1·u|) / |E0 + E1·u|,   A = |W1|,  B0 = |W2|·g·c,  B1 = |W2|·g·r,
                                              E0 = 1 + g·c,  E1 = g·r.

:func:`mixed_disk_max` returns ``max_{|u| <= 1} f(u)`` exactly (to rounding):

- if ``|E1| >= |E0|`` the disk contains a plant with ``1 + L = 0`` and the maximum is
  infinite;
- otherwise the maximum lies on the circle ``|u| = 1``: ``log(A + |B(u)|)`` is the supremum
  over θ of ``log|A + e^{jθ}·B(u)|`` (``A >= 0``), a continuous supremum of log-moduli of
  affine maps, hence subharmonic, and ``−log|E(u)|`` is harmonic on the disk, so ``log f`` is
  subharmonic and obeys the maximum principle;
- on the circle ``u = z = e^{jφ}``, ``g1 = |B0 + B1 z|²`` and ``g2 = |E0 + E1 z|²`` are
  trigonometric polynomials of degree 1 and ``f = (A + √g1)/√g2``; ``f' = 0`` gives
  ``g1'·g2 − g1·g2' = A·√g1·g2'``, squared ``(g1'·g2 − g1·g2')² − A²·g1·g2'² = 0``, a
  trigonometric polynomial of degree 4, i.e. ``z⁴`` times it is a polynomial of degree 8 in
  ``z``.  The maximum is a stationary point, so its ``z`` is one of the (at most 8) roots.

``f`` is evaluated at the angle of every root (projected onto the circle: squaring adds
spurious roots, which only add candidates), at the stationary points of ``|B0 + B1·u|`` and
``|E0 + E1·u|`` alone (where one term is constant, e.g. ``B ≡ 0``, the polynomial vanishes
identically and these are the stationary points of ``f``) and at 32 fixed angles.  The value
returned is therefore ``f`` at an actual plant of the disk — never above the true maximum — and
equals it to rounding: ``f`` is stationary at its maximum, so an angle error ``δ`` in a
computed root costs ``O(δ²)``.

The classical special case: with ``W2 = 0`` the maximum of ``|W1·S|`` over the multiplicative
disk is ``|W1·S0|/(1 − |W·T0|)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mixed_disk_max", "mixed_value"]

_GRID = np.exp(2j * np.pi * (np.arange(32) + 0.5) / 32)
_LEAD_TOL = 1e-10


def mixed_value(A, B0, B1, E0, E1, u) -> np.ndarray:
    """``(A + |B0 + B1·u|)/|E0 + E1·u|`` (broadcasting), ``inf`` where it is not finite."""
    with np.errstate(all="ignore"):
        v = (A + np.abs(B0 + B1 * u)) / np.abs(E0 + E1 * u)
    return np.where(np.isnan(v), np.inf, v)


def _lmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Product of Laurent polynomials stored as coefficient rows (n, a), (n, b) → (n, a+b−1)."""
    out = np.zeros((p.shape[0], p.shape[1] + q.shape[1] - 1), dtype=complex)
    for i in range(p.shape[1]):
        out[:, i : i + q.shape[1]] += p[:, i : i + 1] * q
    return out


def _stationary_polynomial(a, b0, b1, e0, e1) -> np.ndarray:
    """Coefficients (n, 9), highest power first, of ``z⁴·[(g1'g2 − g1g2')² − a²·g1·g2'²]``."""

    def trig(x0, x1):
        c = np.conj(x0) * x1  # |x0 + x1 z|² = p + c z + c̄/z on |z| = 1
        p = np.abs(x0) ** 2 + np.abs(x1) ** 2
        g = np.stack([np.conj(c), p + 0j, c], axis=1)
        dg = np.stack([-1j * np.conj(c), np.zeros_like(c), 1j * c], axis=1)  # d/dφ
        return g, dg

    g1, d1 = trig(b0, b1)
    g2, d2 = trig(e0, e1)
    q = _lmul(d1, g2) - _lmul(g1, d2)  # z^-2 .. z^2
    lhs = _lmul(q, q)  # z^-4 .. z^4
    rhs = (a**2)[:, None] * _lmul(g1, _lmul(d2, d2))  # z^-3 .. z^3
    lhs[:, 1:-1] -= rhs
    return lhs[:, ::-1]  # z^8 .. z^0 after the factor z^4


def _roots(coef: np.ndarray) -> np.ndarray:
    """Roots (n, 8) of every row's polynomial, NaN-padded; batched companion eigenvalues
    where the leading coefficient is significant, :func:`numpy.roots` otherwise."""
    n, m = coef.shape
    out = np.full((n, m - 1), np.nan + 0j)
    scale = np.max(np.abs(coef), axis=1)
    regular = np.abs(coef[:, 0]) > _LEAD_TOL * scale
    idx = np.flatnonzero(regular)
    if idx.size:
        c = coef[idx]
        comp = np.zeros((idx.size, m - 1, m - 1), dtype=complex)
        comp[:, 0, :] = -c[:, 1:] / c[:, :1]
        comp[:, np.arange(1, m - 1), np.arange(m - 2)] = 1.0
        out[idx] = np.linalg.eigvals(comp)
    for i in np.flatnonzero(~regular & (scale > 0)):
        row = coef[i]
        first = int(np.argmax(np.abs(row) > _LEAD_TOL * scale[i]))
        r = np.roots(row[first:])
        out[i, : r.size] = r
    return out


def _unit(x: np.ndarray) -> np.ndarray:
    """``x/|x|``, 1 where ``x`` is 0."""
    m = np.abs(x)
    return np.where(m > 0, x / np.where(m > 0, m, 1.0), 1.0)


def mixed_disk_max(A, B0, B1, E0, E1) -> np.ndarray:
    """``max_{|u| <= 1} (A + |B0 + B1·u|)/|E0 + E1·u|``, exactly (see the module docstring).

    Parameters
    ----------
    A : array_like of float
        Nonnegative (``|W1|``).
    B0, B1, E0, E1 : array_like of complex
        Broadcast with ``A``.

    Returns
    -------
    ndarray of float
        The maximum, broadcast shape; ``inf`` where the disk holds a pole (``|E1| >= |E0|``).
    """
    A, B0, B1, E0, E1 = np.broadcast_arrays(
        np.asarray(A, float), *(np.asarray(x, complex) for x in (B0, B1, E0, E1))
    )
    shape = A.shape
    A, B0, B1, E0, E1 = (x.ravel() for x in (A, B0, B1, E0, E1))
    # f is invariant to scaling (A, B) and E separately up to a factor: scaled, the
    # polynomial's coefficients are of order one whatever the loop gain
    m1 = np.maximum.reduce([A, np.abs(B0), np.abs(B1)])
    m1 = np.where((m1 > 0) & np.isfinite(m1), m1, 1.0)
    m2 = np.maximum(np.abs(E0), np.abs(E1))
    m2 = np.where((m2 > 0) & np.isfinite(m2), m2, 1.0)
    a, b0, b1, e0, e1 = A / m1, B0 / m1, B1 / m1, E0 / m2, E1 / m2
    finite = np.isfinite(a) & np.isfinite(b0) & np.isfinite(b1) & np.isfinite(e0) & np.isfinite(e1)
    a, b0, b1, e0, e1 = (np.where(finite, x, 0) for x in (a, b0, b1, e0, e1))
    coef = _stationary_polynomial(a, b0, b1, e0, e1)
    with np.errstate(all="ignore"):
        z = _roots(coef)
        z = np.where(np.isfinite(z) & (np.abs(z) > 0), z / np.abs(z), 1.0)
        # the stationary points of each modulus alone: the polynomial vanishes identically
        # where a term is constant on the circle (B ≡ 0: f = A/|E|, largest nearest the pole)
        each = [_unit(-e0 * np.conj(e1)), _unit(b0 * np.conj(b1))]
    own = np.stack([x for o in each for x in (o, -o)], axis=1)
    cand = np.concatenate([z, own, np.broadcast_to(_GRID, (z.shape[0], _GRID.size))], axis=1)
    val = mixed_value(a[:, None], b0[:, None], b1[:, None], e0[:, None], e1[:, None], cand).max(
        axis=1
    ) * (m1 / m2)
    val = np.where(np.abs(E1) >= np.abs(E0), np.inf, val)
    val = np.where(finite, val, np.inf)
    return val.reshape(shape)
