"""Nichols-chart QFT bounds from exact quadratic inequalities (Chait–Yaniv).

Write every plant's loop as ``L_i = p_i·L0`` with ``p_i = P_i/P0`` and the nominal loop
``L0 = m·e^{jφ}``.  At one frequency and one phase, each spec is, per plant, a quadratic
inequality ``a·m² + b·m + c ≤ 0`` in the magnitude ``m``; its solution set is an interval or the
complement of one.  Intersecting over plants gives the allowed magnitudes at that phase, which can
be several intervals (multi-valued bounds).  A bound is stored as the *forbidden* magnitude
intervals (dB) per phase.

The tracking spread (``max|T|/min|T| ≤ δ``) is a pairwise condition; it is computed over the pairs
of points on the template's boundary in the Nichols plane (its hull and envelopes), where the
extremes of ``|T|`` lie, as in hand QFT practice.

References
----------
- Chait, Y. and Yaniv, O. (1993). Multi-input/single-output computer-aided control design
  using the quantitative feedback theory. *Int. J. Robust Nonlinear Control* 3(1), 47-54.
- Borghesani, C., Chait, Y. and Yaniv, O. (2003). *The QFT Frequency Domain Control Design
  Toolbox for use with MATLAB, User's Guide*. Terasoft.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 3 (Nichols-chart design of the ESO loop).
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Horowitz, I. M. (1993). *Quantitative Feedback Design Theory (QFT)*, vol. 1. QFT
  Publications, Boulder, Colorado.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .specs import LoopMap, Spec

__all__ = [
    "NicholsBound",
    "spec_bounds",
    "quadratic_forbidden",
    "merge_forbidden",
    "DEFAULT_PHASES",
    "NICHOLS_MAPS",
]

DEFAULT_PHASES = np.arange(0.0, -361.0, -1.0)
MAX_INTERVALS = 8
_BIG = 400.0  # dB standing for ±infinity in the interval arithmetic


@dataclass(frozen=True)
class NicholsBound:
    """Bound of one spec at one frequency on the nominal open loop ``L0``.

    Attributes
    ----------
    label : str
        Spec label.
    omega : float
        rad/s.
    phase_deg : ndarray, shape (n_phase,)
    forbidden : ndarray, shape (n_phase, K, 2)
        Forbidden ``|L0|`` intervals in dB per phase (open intervals; NaN rows are padding;
        ±400 dB stands for ±∞).
    """

    label: str
    omega: float
    phase_deg: np.ndarray
    forbidden: np.ndarray

    def allows(self, phase_deg: np.ndarray, mag_db: np.ndarray) -> np.ndarray:
        """Whether ``L0 = mag_db ∠ phase_deg`` lies in the allowed region (nearest phase).

        Parameters
        ----------
        phase_deg : array_like
            Phases of ``L0`` in degrees (any turn; wrapped onto the bound's grid).
        mag_db : array_like
            Magnitudes of ``L0`` in dB, broadcastable with ``phase_deg``.

        Returns
        -------
        ndarray of bool
            True where the point is outside every forbidden interval.
        """
        ph = np.asarray(phase_deg, dtype=float)
        m = np.asarray(mag_db, dtype=float)
        grid = self.phase_deg
        wrapped = -np.mod(-ph, 360.0)
        idx = np.abs(wrapped[..., None] - grid).argmin(axis=-1)
        f = self.forbidden[idx]
        inside = (m[..., None] > f[..., 0]) & (m[..., None] < f[..., 1])
        return ~np.any(inside, axis=-1)


def quadratic_forbidden(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Forbidden ``m > 0`` of ``a·m² + b·m + c ≤ 0``, as two dB intervals per element.

    Parameters
    ----------
    a, b, c : ndarray
        The coefficients of the quadratic in the linear magnitude ``m`` (same shape).

    Returns
    -------
    ndarray, shape a.shape + (2, 2)
        ``[..., k, 0:2]`` = (lo_dB, hi_dB) of forbidden interval k, NaN when absent.
    """
    a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, b, c)))
    out = np.full(a.shape + (2, 2), np.nan)
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.abs(c))
    scale = np.where(scale > 0, scale, 1.0)
    a_, b_, c_ = a / scale, b / scale, c / scale
    disc = b_ * b_ - 4 * a_ * c_
    sq = np.sqrt(np.maximum(disc, 0.0))
    # stable roots: q = -(b + sign(b)·sqrt(disc))/2; r1 = q/a, r2 = c/q
    sgn = np.where(b_ >= 0, 1.0, -1.0)
    q = -0.5 * (b_ + sgn * sq)
    with np.errstate(divide="ignore", invalid="ignore"):
        ra = np.where(a_ != 0, q / a_, np.nan)
        rb = np.where(q != 0, c_ / q, np.nan)
    r_lo = np.fmin(ra, rb)
    r_hi = np.fmax(ra, rb)

    def db(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(x > 0, 20 * np.log10(np.abs(x)), -_BIG)

    tiny = 1e-12
    pos_a = a_ > tiny
    neg_a = a_ < -tiny
    lin = ~(pos_a | neg_a)
    real = disc > 0
    lo_db, hi_db = db(r_lo), db(r_hi)
    # a > 0: forbidden outside the roots (all of m > 0 if no real roots)
    all_forb = pos_a & (~real | (r_hi <= 0))
    out[all_forb, 0] = (-_BIG, _BIG)
    two = pos_a & real & (r_hi > 0)
    lo_part = two & (r_lo > 0)
    out[lo_part, 0, 0] = -_BIG
    out[lo_part, 0, 1] = lo_db[lo_part]
    out[two, 1, 0] = hi_db[two]
    out[two, 1, 1] = _BIG
    # a < 0: forbidden between the roots
    mid = neg_a & real & (r_hi > 0)
    out[mid, 0, 0] = np.where(r_lo > 0, lo_db, -_BIG)[mid]
    out[mid, 0, 1] = hi_db[mid]
    # a ≈ 0: b·m + c > 0 forbidden
    if lin.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -c_ / b_
        root_db = db(root)
        up = lin & (b_ > 0)
        out[up, 0, 0] = np.where(root > 0, root_db, -_BIG)[up]
        out[up, 0, 1] = _BIG
        down = lin & (b_ < 0) & (root > 0)
        out[down, 0, 0] = -_BIG
        out[down, 0, 1] = root_db[down]
    const = lin & (b_ == 0) & (c_ > 0)
    out[const, 0] = (-_BIG, _BIG)
    return out


def merge_forbidden(iv: np.ndarray, max_intervals: int = MAX_INTERVALS) -> np.ndarray:
    """Union of forbidden intervals along axis -2 (``iv[..., n, 2]``) → ``[..., K, 2]``.

    Where more than ``K`` disjoint intervals result, the narrowest allowed gaps are closed
    (conservative: the bound only grows).

    Parameters
    ----------
    iv : ndarray, shape (..., n, 2)
        Forbidden intervals (lo, hi) in dB; NaN rows are absent intervals.
    max_intervals : int
        ``K``, the most disjoint intervals kept.

    Returns
    -------
    ndarray, shape (..., K, 2)
        The disjoint forbidden intervals, increasing, NaN-padded.
    """
    lo = np.where(np.isnan(iv[..., 0]), np.inf, iv[..., 0])
    hi = np.where(np.isnan(iv[..., 1]), -np.inf, iv[..., 1])
    order = np.argsort(lo, axis=-1)
    lo = np.take_along_axis(lo, order, axis=-1)
    hi = np.take_along_axis(hi, order, axis=-1)
    run = np.maximum.accumulate(hi, axis=-1)
    prev = np.concatenate([np.full(run.shape[:-1] + (1,), -np.inf), run[..., :-1]], axis=-1)
    valid = np.isfinite(lo)
    start = (lo > prev) & valid
    shape = lo.shape[:-1]
    n = lo.shape[-1]
    flo, fhi, fstart, fvalid = (x.reshape(-1, n) for x in (lo, hi, start, valid))
    ids = np.cumsum(fstart, axis=-1) - 1  # interval number of every sorted entry
    counts = fstart.sum(axis=-1)
    width = max(int(counts.max()) if counts.size else 0, 1)
    frun = run.reshape(-1, n)
    nxt_valid = np.concatenate([fvalid[:, 1:], np.zeros((flo.shape[0], 1), bool)], axis=1)
    nxt_start = np.concatenate([fstart[:, 1:], np.zeros((flo.shape[0], 1), bool)], axis=1)
    fend = fvalid & (nxt_start | ~nxt_valid)  # last sorted entry of each interval
    out_lo = np.full((flo.shape[0], width), np.inf)
    out_hi = np.full((flo.shape[0], width), -np.inf)
    r0, c0 = np.nonzero(fstart)
    out_lo[r0, ids[r0, c0]] = flo[r0, c0]
    r1, c1 = np.nonzero(fend)
    out_hi[r1, ids[r1, c1]] = frun[r1, c1]
    out = np.full((flo.shape[0], max_intervals, 2), np.nan)
    for r in np.flatnonzero(counts > max_intervals):
        los, his = out_lo[r, : counts[r]], out_hi[r, : counts[r]]
        while los.size > max_intervals:
            g = int(np.argmin(los[1:] - his[:-1]))
            his = np.delete(his, g)
            los = np.delete(los, g + 1)
        out_lo[r, :max_intervals], out_hi[r, :max_intervals] = los, his
        out_lo[r, max_intervals:], out_hi[r, max_intervals:] = np.inf, -np.inf
    k = min(width, max_intervals)
    keep = np.isfinite(out_lo[:, :k])
    out[:, :k, 0] = np.where(keep, out_lo[:, :k], np.nan)
    out[:, :k, 1] = np.where(keep, out_hi[:, :k], np.nan)
    return out.reshape(shape + (max_intervals, 2))


def _coeffs_upper(
    kind: str,
    g: np.ndarray,
    cpsi: np.ndarray,
    W: float | np.ndarray,
    pmag: np.ndarray | None,
    p0mag: float,
):
    """(a, b, c) of a per-plant upper-bound spec; ``g = |P_i/P0|``, ``cpsi = cos(∠p_i + φ)``."""
    if kind == "T_upper":  # |L/(1+L)| ≤ W
        W2 = W * W
        return g * g * (1 - W2), -2 * W2 * g * cpsi, -W2 * np.ones_like(g)
    if kind in ("S_upper", "PS_upper"):  # |N/(1+L)| ≤ W, N = 1 or P_i
        W2 = W * W
        if kind == "S_upper":
            n2: float | np.ndarray = 1.0
        else:
            assert pmag is not None  # N = P_i needs the plants' magnitudes
            n2 = pmag * pmag
        return -W2 * g * g, -2 * W2 * g * cpsi, n2 - W2
    if kind == "CS_upper":  # |L0/P0| ≤ W·|1+L|
        W2 = W * W
        return 1.0 / p0mag**2 - W2 * g * g, -2 * W2 * g * cpsi, -W2 * np.ones_like(g)
    if kind == "T_lower":  # |L/(1+L)| ≥ W  ⇔  W²|1+L|² − |L|² ≤ 0
        W2 = W * W
        return g * g * (W2 - 1), 2 * W2 * g * cpsi, W2 * np.ones_like(g)
    raise ValueError(kind)


def _boundary_indices(points: np.ndarray, limit: int = 100, bins: int = 24) -> np.ndarray:
    """Template points on its boundary in the Nichols plane (phase°, dB).

    The extremes of ``|T|`` over a template lie on its boundary (maximum modulus), so pairwise
    specs need only boundary points: the hull vertices plus the envelopes of the template
    across ``bins`` phase bins and across ``bins`` magnitude bins.  Small templates are used
    whole.
    """
    from scipy.spatial import ConvexHull, QhullError

    n = points.shape[0]
    if n <= limit:
        return np.arange(n)
    try:
        hull = ConvexHull(points).vertices
    except (QhullError, ValueError):
        hull = np.zeros(0, dtype=int)
    env: list[int] = []
    for axis in (0, 1):  # envelopes across phase bins and across magnitude bins
        x, y = points[:, axis], points[:, 1 - axis]
        edges = np.linspace(x.min(), x.max() + 1e-9, bins + 1)
        which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
        for b in range(bins):
            members = np.flatnonzero(which == b)
            if members.size:
                env += [int(members[np.argmax(y[members])]), int(members[np.argmin(y[members])])]
    idx = np.unique(np.concatenate([hull, np.array(env, dtype=int)]))
    if idx.size > limit:
        idx = idx[np.linspace(0, idx.size - 1, limit).astype(int)]
    return idx


_UPPER_QUADRATIC = {
    LoopMap.T: "T_upper",
    LoopMap.S: "S_upper",
    LoopMap.ESO_S: "S_upper",
    LoopMap.PS: "PS_upper",
    LoopMap.CS: "CS_upper",
    LoopMap.FCS: "CS_upper",
}
"""The quadratic (:func:`_coeffs_upper`) of an upper bound on each map with a Nichols bound."""
NICHOLS_MAPS = frozenset(_UPPER_QUADRATIC) | {LoopMap.FPCS, LoopMap.ESO_MM}
"""The closed-loop maps (:attr:`qftsynth.specs.KindInfo.map`) that :func:`spec_bounds` draws:
the upper bounds above and the two-sided tracking and model matching."""


def spec_bounds(
    spec: Spec,
    templates: np.ndarray,
    nominal: np.ndarray,
    omega: np.ndarray,
    *,
    phases_deg: np.ndarray = DEFAULT_PHASES,
    gain: np.ndarray | None = None,
    members: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
) -> list[NicholsBound]:
    """Nichols bounds of one spec at each frequency.

    Parameters
    ----------
    spec : Spec
        ``stability``, ``output_disturbance``, ``input_disturbance``, ``control_effort`` or
        ``tracking`` (both forms), or the ESO kinds on the ESO loop (``eso_sensitivity`` as a
        sensitivity; ``model_matching`` as tracking of ``T`` scaled by ``gain``).
    templates : ndarray, shape (n_plants, n_freq)
        Plant responses at ``omega``.
    nominal : ndarray, shape (n_freq,)
        Nominal plant ``P0``.
    omega : ndarray, shape (n_freq,)
    phases_deg : ndarray
        Phase grid of ``L0`` in degrees (default 0 to −360 in 1° steps).
    gain : ndarray, shape (n_freq,), optional
        Known factor multiplying ``T`` in the spec: the prefilter ``F`` for tracking bounds
        (default 1), ``F_o/H2`` for model matching.
    members : ndarray of int, optional
        The model of every template row, for per-member bounds (default: row ``i`` is
        model ``i``).
    sensor : ndarray, shape (n_freq,), optional
        H(jω) of a feedback-path sensor; ``templates`` and ``nominal`` are then of the loop
        plant ``P·H`` (the plant alone is recovered for ``|P·S|``).  ``reference_effort``
        takes the prefilter F as ``gain`` (drawn as ``|C·S| <= W/|F|``).

    Returns
    -------
    list of NicholsBound
        One per frequency inside the spec's band.
    """
    phases = np.asarray(phases_deg, dtype=float)
    phi = np.radians(phases)
    out: list[NicholsBound] = []
    label = spec.label
    in_band = spec.in_band(omega)
    for k, w in enumerate(np.asarray(omega, dtype=float)):
        if not in_band[k]:
            continue
        P = templates[:, k]
        p = P / nominal[k]
        g = np.abs(p)[:, None]
        cpsi = np.cos(np.angle(p)[:, None] + phi[None, :])
        gk = 1.0 if gain is None else abs(gain[k])
        wv = np.array([w])
        parts = []
        info = spec.info
        if info.two_sided and spec.form == "spread":
            assert spec.upper is not None and spec.lower is not None  # the spread form has both
            parts.append(
                _pair_forbidden(
                    P, nominal[k], phi, spec.upper.magnitude(wv)[0] / spec.lower.magnitude(wv)[0]
                )
            )
        elif info.two_sided:
            if spec.upper is not None:
                parts.append(
                    quadratic_forbidden(
                        *_coeffs_upper(
                            "T_upper", g, cpsi, spec.upper.magnitude(wv)[0] / gk, None, 0
                        )
                    )
                )
            if spec.lower is not None:
                parts.append(
                    quadratic_forbidden(
                        *_coeffs_upper(
                            "T_lower", g, cpsi, spec.lower.magnitude(wv)[0] / gk, None, 0
                        )
                    )
                )
        else:
            rows = np.arange(P.size) if members is None else members
            assert spec.bound is not None  # every other kind here has a bound
            W = spec.bound.magnitude_for(wv, rows)[:, :1]  # one bound per template point
            if W.shape[0] == 1:
                W = W[0, 0]
            assert info.map is not None  # the kinds drawn here bound one closed-loop map
            qkind = _UPPER_QUADRATIC[info.map]
            if info.prefilter:
                W = W / gk  # |F·C·S| <= W drawn as |C·S| <= W/|F|
            pmag = np.abs(P)[:, None] / (1.0 if sensor is None else abs(sensor[k]))
            parts.append(
                quadratic_forbidden(*_coeffs_upper(qkind, g, cpsi, W, pmag, abs(nominal[k])))
            )
        # (n_plants, n_phase, 2, 2) → (n_phase, n_plants*2, 2)
        iv = np.concatenate(
            [x.transpose(1, 0, 2, 3).reshape(phases.size, -1, 2) for x in parts], axis=1
        )
        out.append(
            NicholsBound(
                label=label, omega=float(w), phase_deg=phases, forbidden=merge_forbidden(iv)
            )
        )
    return out


def _pair_forbidden(P: np.ndarray, p0: complex, phi: np.ndarray, delta: float) -> np.ndarray:
    """Forbidden |L0| for ``|T_i|/|T_k| ≤ δ`` over hull pairs (i, k): quadratic per pair."""
    pts = np.column_stack([np.degrees(np.angle(P)), 20 * np.log10(np.abs(P))])
    idx = _boundary_indices(pts)
    p = P[idx] / p0
    g = np.abs(p)
    th = np.angle(p)
    i, k = np.meshgrid(np.arange(idx.size), np.arange(idx.size), indexing="ij")
    sel = i != k
    i, k = i[sel], k[sel]
    gi, gk = g[i][:, None], g[k][:, None]
    ci = np.cos(th[i][:, None] + phi[None, :])
    ck = np.cos(th[k][:, None] + phi[None, :])
    d2 = delta * delta
    # g_i²·|1+L_k|² − δ²·g_k²·|1+L_i|² ≤ 0
    a = gi * gi * gk * gk * (1 - d2)
    b = 2 * gi * gi * gk * ck - 2 * d2 * gk * gk * gi * ci
    c = gi * gi - d2 * gk * gk
    return quadratic_forbidden(a, b, np.broadcast_to(c, a.shape))
