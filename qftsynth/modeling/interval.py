"""Interval models of a set of transfer functions, (2.10)–(2.18) of Ranka (2016).

Given p plants g_i = n_i/d_i and a nominal g_0 = n_0/d_0, the perturbations Δn_i = n_i − n_0
(and Δd_i for the monic denominators) are factored by an SVD, ΔN = U S Vᵀ (2.16); the
parameters α = Uᵀ Δn range over the box spanned by the plants (2.17) and the basis
polynomials r_j(s) are the columns of U (2.18):

    G(s) = (n_0(s) + Σ α_j r_j(s)) / (d_0(s) + Σ β_j q_j(s)).

The *numerator-only* variant of §2.1.5 keeps the denominator at d_0 (poles fixed), which is
how the dissertation models the elevation dependence of the GBT.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from qftsynth.errors import InputError

__all__ = ["IntervalModel", "interval_model", "poly_text"]


def _num_text(x: float) -> str:
    return repr(float(x))


def poly_text(coeffs: Sequence[float], var: str = "s") -> str:
    """Polynomial in descending powers as text with ``+ - * ^`` only; exact float round-trip."""
    c = [float(v) for v in coeffs]
    deg = len(c) - 1
    parts: list[str] = []
    for k, v in enumerate(c):
        if v == 0.0:
            continue
        p = deg - k
        mono = "" if p == 0 else (f"*{var}" if p == 1 else f"*{var}^{p}")
        mag = _num_text(abs(v)) + mono
        if not parts:
            parts.append(f"(-{_num_text(abs(v))}){mono}" if v < 0 else mag)
        else:
            parts.append(("- " if v < 0 else "+ ") + mag)
    return " ".join(parts) if parts else "0.0"


def _pad(rows: list[np.ndarray]) -> np.ndarray:
    n = max(r.size for r in rows)
    return np.array([np.concatenate([np.zeros(n - r.size), r]) for r in rows])


def _tf_coeffs(g) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(g, control.StateSpace):
        g = control.tf(g)
    if not isinstance(g, control.TransferFunction) or g.ninputs != 1 or g.noutputs != 1:
        raise InputError("interval models need SISO transfer functions", key="plants")
    num = np.atleast_1d(np.asarray(g.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(g.den[0][0], dtype=float))
    lead = den[0]
    if lead == 0:
        raise InputError("denominator has a zero leading coefficient", key="plants")
    return num / lead, den / lead


@dataclass(frozen=True)
class IntervalModel:
    """Interval plant model G = (n_0 + Σ α_j r_j)/(d_0 + Σ β_j q_j) with α, β in boxes.

    Attributes
    ----------
    num0, den0 : tuple of float
        Nominal numerator and monic denominator, descending powers of s.
    num_basis : tuple of tuple of float
        Basis polynomials r_j (2.18), same length as ``num0``.
    alpha_lo, alpha_hi : tuple of float
        Parameter intervals (2.17).
    den_basis, beta_lo, beta_hi :
        Same for the denominator (empty for the numerator-only variant); q_j has the length
        of ``den0`` with a zero leading coefficient, so the model stays monic.
    variant : str
        ``"numerator"`` or ``"full"``.
    singular_values : tuple of float
        The S of (2.16) (numerator first, then denominator).
    """

    num0: tuple[float, ...]
    den0: tuple[float, ...]
    num_basis: tuple[tuple[float, ...], ...]
    alpha_lo: tuple[float, ...]
    alpha_hi: tuple[float, ...]
    den_basis: tuple[tuple[float, ...], ...] = ()
    beta_lo: tuple[float, ...] = ()
    beta_hi: tuple[float, ...] = ()
    variant: str = "numerator"
    singular_values: tuple[float, ...] = ()

    # -- parameters ---------------------------------------------------------------
    def intervals(self) -> dict[str, tuple[float, float]]:
        """Parameter intervals ``{"alpha_1": (lo, hi), ..., "beta_1": ...}``."""
        d = {
            f"alpha_{j + 1}": (lo, hi)
            for j, (lo, hi) in enumerate(zip(self.alpha_lo, self.alpha_hi, strict=True))
        }
        d.update(
            {
                f"beta_{j + 1}": (lo, hi)
                for j, (lo, hi) in enumerate(zip(self.beta_lo, self.beta_hi, strict=True))
            }
        )
        return d

    def expression(self) -> str:
        """The model as a rational expression of ``s`` with parameters ``alpha_j``/``beta_j``.

        Only numbers (``repr(float)``, exact round-trip), ``s``, the parameter names,
        ``+ - * / ^`` and parentheses are used, so ``PlantSet.from_expression`` can read it.
        """
        num = [f"({poly_text(self.num0)})"]
        num += [f"alpha_{j + 1}*({poly_text(r)})" for j, r in enumerate(self.num_basis)]
        den = [f"({poly_text(self.den0)})"]
        den += [f"beta_{j + 1}*({poly_text(q)})" for j, q in enumerate(self.den_basis)]
        return f"({' + '.join(num)})/({' + '.join(den)})"

    def to_plant_set(self):
        """A ``qftsynth.plants.PlantSet`` built from :meth:`expression` (needs that module)."""
        from qftsynth.plants import PlantSet  # the lead's module; optional at import time

        return PlantSet.from_expression(self.expression(), self.intervals())

    # -- evaluation ---------------------------------------------------------------
    def _num_den(self, alphas, betas=None):
        a = np.atleast_2d(np.asarray(alphas, dtype=float))
        num = np.asarray(self.num0) + a @ np.asarray(self.num_basis).reshape(
            len(self.num_basis), -1
        )
        if self.den_basis:
            b = np.atleast_2d(
                np.asarray(betas if betas is not None else self.beta_mid, dtype=float)
            )
            den = np.asarray(self.den0) + b @ np.asarray(self.den_basis)
        else:
            den = np.broadcast_to(np.asarray(self.den0), (num.shape[0], len(self.den0)))
        return num, den

    @property
    def alpha_mid(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.alpha_lo) + np.asarray(self.alpha_hi))

    @property
    def beta_mid(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.beta_lo) + np.asarray(self.beta_hi))

    def response(self, omega, alphas, betas=None) -> np.ndarray:
        """Frequency response G(jω) for parameter vectors (vectorised).

        Parameters
        ----------
        omega : array_like, shape (n_w,)
        alphas : array_like, shape (k,) or (n_par, k)
        betas : array_like, optional
            Denominator parameters (full variant; default: mid-interval).

        Returns
        -------
        ndarray, shape (n_w,) or (n_par, n_w)
        """
        s = 1j * np.asarray(omega, dtype=float)
        single = np.ndim(alphas) <= 1
        num, den = self._num_den(alphas, betas)
        vander_n = s[None, :] ** np.arange(num.shape[1] - 1, -1, -1)[:, None]
        vander_d = s[None, :] ** np.arange(den.shape[1] - 1, -1, -1)[:, None]
        g = (num @ vander_n) / (den @ vander_d)
        return g[0] if single else g

    def transfer_function(self, alphas, betas=None) -> control.TransferFunction:
        """The member of the set at the given parameters."""
        num, den = self._num_den(alphas, betas)
        return control.tf(num[0], den[0])

    def vertices(self) -> np.ndarray:
        """All 2^k corners of the α box (numerator parameters)."""
        lo, hi = np.asarray(self.alpha_lo), np.asarray(self.alpha_hi)
        k = lo.size
        bits = (np.arange(2**k)[:, None] >> np.arange(k)[None, :]) & 1
        return lo + bits * (hi - lo)

    def envelope(self, omega, n_samples: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
        """Magnitude and phase bounds of the set on a frequency grid.

        For the numerator-only variant the bounds are exact: N(jω) ranges over a zonotope
        (a Minkowski sum of segments α_j r_j(jω)), whose largest modulus is at a vertex and
        whose smallest is the distance from 0 to its convex hull.  For the full variant the
        bounds are taken over the box vertices (and ``n_samples`` random points), i.e. they
        are inner approximations.

        Returns
        -------
        dict
            ``mag_lo, mag_hi`` (absolute), ``phase_lo, phase_hi`` (radians, about the phase
            of the nominal) arrays of shape (n_w,).
        """
        omega = np.asarray(omega, dtype=float)
        s = 1j * omega
        if self.den_basis:
            pts = self.vertices()
            if n_samples:
                rng = np.random.default_rng(seed)
                lo, hi = np.asarray(self.alpha_lo), np.asarray(self.alpha_hi)
                pts = np.vstack([pts, lo + rng.random((n_samples, lo.size)) * (hi - lo)])
            bl, bh = np.asarray(self.beta_lo), np.asarray(self.beta_hi)
            kb = bl.size
            bits = (np.arange(2**kb)[:, None] >> np.arange(kb)[None, :]) & 1
            bv = bl + bits * (bh - bl)
            g = np.vstack([self.response(omega, pts, b) for b in bv])
            g0 = self.response(omega, self.alpha_mid, self.beta_mid)
            ph = np.angle(g / g0) + np.unwrap(np.angle(g0))
            return dict(
                mag_lo=np.abs(g).min(0),
                mag_hi=np.abs(g).max(0),
                phase_lo=ph.min(0),
                phase_hi=ph.max(0),
            )
        d0 = np.polyval(self.den0, s)
        centre = np.polyval(self.num0, s) + sum(
            m * np.polyval(r, s) for m, r in zip(self.alpha_mid, self.num_basis, strict=True)
        )
        corners = np.array(
            [
                np.polyval(self.num0, s)
                + sum(a * np.polyval(r, s) for a, r in zip(v, self.num_basis, strict=True))
                for v in self.vertices()
            ]
        )
        mag_hi = np.abs(corners).max(0)
        mag_lo = np.array([_dist_origin_hull(corners[:, i]) for i in range(omega.size)])
        rel = np.angle(corners / centre)
        ph_c = np.unwrap(np.angle(centre / d0))
        ph_lo, ph_hi = ph_c + rel.min(0), ph_c + rel.max(0)
        inside = mag_lo == 0.0
        ph_lo[inside], ph_hi[inside] = -np.inf, np.inf  # origin in the set: any phase
        ad = np.abs(d0)
        return dict(mag_lo=mag_lo / ad, mag_hi=mag_hi / ad, phase_lo=ph_lo, phase_hi=ph_hi)

    def contains(self, g, *, rtol: float = 1e-6) -> bool:
        """Whether transfer function ``g`` is a member: its coefficients are representable
        with parameters inside the intervals (to relative tolerance ``rtol``)."""
        num, den = _tf_coeffs(g)
        n0, d0 = np.asarray(self.num0), np.asarray(self.den0)
        if num.size > n0.size or den.size != d0.size:
            return False
        num = np.concatenate([np.zeros(n0.size - num.size), num])
        ok_n, a = _fit_params(num - n0, np.asarray(self.num_basis).reshape(-1, n0.size), n0, rtol)
        if self.den_basis:
            ok_d, b = _fit_params(den - d0, np.asarray(self.den_basis), d0, rtol)
        else:
            ok_d, b = (
                bool(np.allclose(den, d0, rtol=rtol, atol=rtol * np.abs(d0).max())),
                np.zeros(0),
            )
        return (
            ok_n
            and ok_d
            and _in_box(a, self.alpha_lo, self.alpha_hi, rtol)
            and _in_box(b, self.beta_lo, self.beta_hi, rtol)
        )

    def parameters_of(self, g) -> np.ndarray:
        """Least-squares α of ``g`` in this model's numerator basis."""
        num, _ = _tf_coeffs(g)
        n0 = np.asarray(self.num0)
        num = np.concatenate([np.zeros(n0.size - num.size), num])
        basis = np.asarray(self.num_basis).reshape(-1, n0.size)
        return np.linalg.lstsq(basis.T, num - n0, rcond=None)[0]


def _fit_params(delta, basis, ref, rtol):
    if basis.size == 0:
        return bool(np.linalg.norm(delta) <= rtol * np.linalg.norm(ref)), np.zeros(0)
    a = np.linalg.lstsq(basis.T, delta, rcond=None)[0]
    resid = np.linalg.norm(basis.T @ a - delta)
    return bool(resid <= rtol * max(np.linalg.norm(ref), np.linalg.norm(delta))), a


def _in_box(a, lo, hi, rtol) -> bool:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    tol = rtol * np.maximum(np.abs(lo), np.abs(hi)) + 1e-300
    return bool(np.all(a >= lo - tol) and np.all(a <= hi + tol))


def _dist_origin_hull(z: np.ndarray) -> float:
    """Distance from 0 to the convex hull of complex points ``z`` (0 if inside)."""
    pts = np.column_stack([z.real, z.imag])
    try:
        hull = ConvexHull(pts)
        if np.all(hull.equations[:, -1] <= 1e-12 * np.abs(pts).max()):
            return 0.0
        idx = hull.vertices
        segs = [(pts[idx[i]], pts[idx[(i + 1) % len(idx)]]) for i in range(len(idx))]
    except (QhullError, ValueError):
        # degenerate (collinear) hull: the set is a segment between its extreme points
        d = pts - pts.mean(0)
        u = np.linalg.svd(d, full_matrices=False)[2][0]
        proj = d @ u
        segs = [(pts[np.argmin(proj)], pts[np.argmax(proj)])]
    best = np.inf
    for a, b in segs:
        ab = b - a
        t = 0.0 if not np.any(ab) else np.clip(-(a @ ab) / (ab @ ab), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(a + t * ab)))
    return best


def _svd_box(
    delta: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(2.15)–(2.17): basis U_r, intervals on Uᵀ Δ, and S, from perturbation columns."""
    U, S, _ = np.linalg.svd(delta, full_matrices=False)
    r = int(np.sum(S > tol * (S[0] if S.size and S[0] > 0 else 1.0))) if S.size else 0
    Ur = U[:, :r]
    coords = Ur.T @ delta  # columns are the Δβ_i (or Δα_i) of (2.17)
    if r == 0:
        return Ur, np.zeros(0), np.zeros(0), S
    return Ur, coords.min(1), coords.max(1), S


def interval_model(
    plants: Sequence,
    *,
    nominal: int | None = 0,
    variant: str = "numerator",
    tol: float = 1e-10,
) -> IntervalModel:
    """Interval model (2.12) of a set of SISO transfer functions.

    Parameters
    ----------
    plants : sequence of control.TransferFunction or StateSpace
        The set g_1..g_p (2.13).
    nominal : int or None
        Index of the nominal plant g_0 (2.11); ``None`` takes the coefficient mean.
    variant : {"numerator", "full"}
        ``numerator``: only zeros vary; every plant must share the nominal's poles
        (§2.1.5).  ``full``: numerator and monic denominator both get intervals.
    tol : float
        Singular values below ``tol·S_max`` are dropped (directions with no spread).

    Returns
    -------
    IntervalModel
    """
    if variant not in ("numerator", "full"):
        raise InputError(f"variant must be 'numerator' or 'full', got {variant!r}", key="variant")
    if len(plants) < 1:
        raise InputError("need at least one plant", key="plants")
    coeffs = [_tf_coeffs(g) for g in plants]
    nums = _pad([c[0] for c in coeffs])
    den_rows = [c[1] for c in coeffs]
    if len({d.size for d in den_rows}) != 1:
        raise InputError("all plants must have the same denominator degree", key="plants")
    dens = np.array(den_rows)
    if nominal is None:
        n0, d0 = nums.mean(0), dens.mean(0)
    else:
        if not 0 <= nominal < len(plants):
            raise InputError(f"nominal index {nominal} out of range", key="nominal")
        n0, d0 = nums[nominal], dens[nominal]
    if variant == "numerator":
        spread = np.abs(dens - d0).max()
        if spread > 1e-8 * np.abs(d0).max():
            raise InputError(
                "numerator-only interval model needs plants with identical poles "
                f"(denominator spread {spread:.3g}); use variant='full'",
                key="plants",
            )
    Ur, lo, hi, S = _svd_box((nums - n0).T, tol)
    kw = {}
    S_all = list(S)
    if variant == "full":
        # monic: the leading coefficient never varies, so perturb d_{m-1}..d_0 only
        Vd, blo, bhi, Sd = _svd_box((dens[:, 1:] - d0[1:]).T, tol)
        qb = np.vstack([np.zeros((1, Vd.shape[1])), Vd]).T
        kw = dict(den_basis=tuple(map(tuple, qb)), beta_lo=tuple(blo), beta_hi=tuple(bhi))
        S_all += list(Sd)
    return IntervalModel(
        num0=tuple(map(float, n0)),
        den0=tuple(map(float, d0)),
        num_basis=tuple(tuple(map(float, Ur[:, j])) for j in range(Ur.shape[1])),
        alpha_lo=tuple(map(float, lo)),
        alpha_hi=tuple(map(float, hi)),
        variant=variant,
        singular_values=tuple(map(float, S_all)),
        **kw,
    )
