"""The exact set of stabilising gains along a gain line, by D-decomposition.

A gain parameter scales the controller's numerator only, ``C(s) = k·C0(s)``, so the
characteristic polynomial of the loop with design plant ``i`` is affine in ``k``:

    χ_i(s; k) = D_i(s) + k·N_i(s),      D_i = den_P·den_C0,   N_i = num_P·num_C0.

Its roots depend continuously on ``k`` and can leave the open left half-plane only through the
boundary of the stability region — D-decomposition (Neimark 1948; Ackermann, *Robust Control:
The Parameter Space Approach*, 2nd ed., Springer 2002).  On the gain line the boundary
is met at finitely many gains:

* a **real root boundary**, a root at ``s = 0``: ``k = −D(0)/N(0)``;
* a **complex root boundary**, a pair at ``s = ±jω``, ``ω > 0``: ``D(jω)/N(jω)`` is real there,
  i.e. ``Im(D(jω)·conj N(jω)) = 0``, and ``k = −Re(D·conj N)/|N|²`` at ``jω``.  Writing
  ``p(jω) = p_e(−ω²) + jω·p_o(−ω²)`` for ``p(s) = p_e(s²) + s·p_o(s²)``, the imaginary part
  is ``ω·q(ω²)``, ``q(u) = D_o(−u)·N_e(−u) − D_e(−u)·N_o(−u)``: a real polynomial in ``u = ω²``
  whose positive roots are the crossing frequencies — the gain-margin computation of the
  Nyquist criterion, and the frequency splitting behind the stabilising sets of PID
  controllers (Datta, Ho & Bhattacharyya, *Structure and Synthesis of PID Controllers*,
  Springer 2000; Keel & Bhattacharyya, IEEE TAC 53(6), 2008);
* an **infinite root boundary**, a degree drop of ``χ``: ``k = −d_0/n_0`` when ``D`` and ``N``
  have the same degree (leading coefficients ``d_0``, ``n_0``).

Between two consecutive such gains the number of unstable roots is constant, so one test gain
per sub-interval decides all of it.  The sets of the plants are intersected; sub-intervals of a
plant that lie outside the intersection built so far are not tested, and the work stops as soon
as the intersection is empty (plants are processed in a caller-given order, worst first).

The models are the oracle's (:class:`qftsynth.synth.oracle.StabilityOracle`: delays as their
Padé approximant), and the tests compute closed-loop poles as the oracle does, as eigenvalues
of stacked, scaled companion matrices; the degree and the threshold differ (see
:data:`STABLE_BELOW` and :func:`_abscissa_at`).
The module only reads ``oracle.n``, ``oracle.num`` and ``oracle.den``; it imports nothing from
:mod:`.exchange` (which imports :mod:`.stabilize`, the natural user of this module).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .companion import monic_relative_abscissa

__all__ = [
    "GainSet",
    "gain_intervals",
    "line_intervals",
    "measured_gain_intervals",
    "plant_gain_sets",
    "gain_stabilises",
]

STABLE_BELOW = -1e-12
"""A closed loop counts as strictly stable when its relative spectral abscissa
``max Re λ / max |λ|`` is below this: rounding level, so that only poles that sit on the
imaginary axis in exact arithmetic (fixed poles, touching root loci) count as marginal.

:meth:`~qftsynth.synth.oracle.StabilityOracle.unstable` uses ``−1e-9``, a margin: a loop
with a pole within ``1e-9·max|λ|`` of the axis is unstable to it.  That margin cannot be
decided once per sub-interval: inside one the abscissa can cross ``−1e-9`` (a slow pole
``≈ −k·N(0)/D'(0)`` near the origin moves with ``k``), and a single test gain would then speak
wrongly for the rest.  The set is therefore the exact set of strict stability; it differs from
the oracle's verdict only at gains where some pole is within the oracle's margin of the axis
(and where the oracle drops genuine poles, see :func:`_abscissa_at`)."""

NEAR_REAL = 1e-3
"""A root ``v`` of the (scaled) crossing polynomial counts as real when
``|Im v| <= NEAR_REAL·|v|``.  Deliberately loose: a spurious crossing only splits a
sub-interval into two that test alike (they are merged again), a missed one would let a single
test speak for gains of different stability."""

NEGLIGIBLE = 1e-12
"""A coefficient of the crossing polynomial below this fraction of the sum of the magnitudes
of the products it is made of is cancellation noise and set to zero (exact cancellations, e.g.
``q ≡ 0`` when ``D/N`` is real on the whole imaginary axis)."""

AMBIGUOUS = 1e-9
"""A test gain whose relative abscissa is smaller than this in magnitude does not decide its
sub-interval alone (see :func:`_stabilise_between`)."""

_RETEST = np.array([0.02, 0.2, 0.8, 0.98])
"""Where in a sub-interval (fractions of its width in ``log k``) the further test gains are."""

_DEDUP = 1e-12
"""Crossing gains closer than this (relative) are one gain."""


@dataclass(frozen=True)
class GainSet:
    """A set of gains: a union of disjoint open intervals, sorted, inside ``k_range``.

    Attributes
    ----------
    intervals : tuple of (float, float)
        The open intervals ``(a, b)``, ``a < b``, increasing and pairwise disjoint.  Adjacent
        intervals may share an end point: that gain is excluded (a root on the imaginary axis
        there).
    k_range : (float, float)
        The open range the set was computed in.
    conflict : tuple of int
        For an empty set, oracle rows (design plants) that no gain stabilises together: one
        plant whose own set is empty, else two plants whose sets do not intersect, else a
        minimal larger group (each pair overlaps, the group does not).  Empty otherwise.
    """

    intervals: tuple[tuple[float, float], ...]
    k_range: tuple[float, float]
    conflict: tuple[int, ...] = field(default=())

    @property
    def empty(self) -> bool:
        """No gain of ``k_range`` is in the set."""
        return not self.intervals

    def contains(self, k: float) -> bool:
        """Whether gain ``k`` is in the set (end points of the open intervals are not)."""
        return any(a < k < b for a, b in self.intervals)

    def mask(self, ks: np.ndarray) -> np.ndarray:
        """:meth:`contains` of every element of ``ks`` (a boolean array of its shape)."""
        ks = np.asarray(ks, dtype=float)
        out = np.zeros(ks.shape, dtype=bool)
        for a, b in self.intervals:
            out |= (ks > a) & (ks < b)
        return out

    def points(self, n: int) -> np.ndarray:
        """Up to ``n`` representative gains: the geometric midpoints of the widest intervals
        (width in ``log k``) first, one per interval — the gains farthest, in ratio, from
        losing stability in either direction along the line."""
        if n <= 0 or not self.intervals:
            return np.zeros(0)
        order = sorted(
            range(len(self.intervals)),
            key=lambda i: (-math.log(self.intervals[i][1] / self.intervals[i][0]), i),
        )
        return np.array([math.sqrt(self.intervals[i][0] * self.intervals[i][1]) for i in order[:n]])

    @property
    def reason(self) -> str:
        """Why the set is empty, naming the plants of :attr:`conflict` ('' if not empty)."""
        if not self.empty:
            return ""
        lo, hi = self.k_range
        where = f"[{lo:.4g}, {hi:.4g}]"
        c = self.conflict
        if len(c) == 1:
            return f"no gain in {where} stabilises design plant {c[0]}"
        if len(c) == 2:
            return (
                f"the gains in {where} stabilising plant {c[0]} and those stabilising "
                f"plant {c[1]} do not overlap"
            )
        if c:
            names = ", ".join(str(i) for i in c[:-1]) + f" and {c[-1]}"
            return (
                f"no gain in {where} stabilises design plants {names} together "
                "(any two of them have common stabilising gains)"
            )
        return f"no gain in {where} stabilises the design plants"


def gain_stabilises(oracle, cnum0: np.ndarray, cden0: np.ndarray, k: float) -> bool:
    """Whether ``k·cnum0/cden0`` strictly stabilises every plant of ``oracle``, by the test
    :func:`gain_intervals` applies to its sub-intervals (so ``contains(k)`` agrees with it away
    from crossing gains).  ``oracle(k·cnum0, cden0)`` asks the same with the oracle's margin
    and degree rule (:data:`STABLE_BELOW`, :func:`_abscissa_at`)."""
    n = int(getattr(oracle, "n", 0))
    if not n:
        return True
    D, N = _loop_polynomials(oracle, cnum0, cden0)
    return bool(_stabilises(D, N, np.arange(n), np.full(n, float(k))).all())


def gain_intervals(
    oracle,
    cnum0: np.ndarray,
    cden0: np.ndarray,
    k_range: tuple[float, float],
    *,
    order: Sequence[int] | None = None,
) -> GainSet:
    """The gains ``k`` in the open ``k_range`` for which ``k·cnum0/cden0`` stabilises every
    design plant of ``oracle``, exactly, as a union of open intervals.

    Parameters
    ----------
    oracle : StabilityOracle
        The design plants (only ``n``, ``num`` and ``den`` are read; nothing is stored on it).
    cnum0, cden0 : ndarray
        The controller at unit gain, coefficients highest power first.
    k_range : (float, float)
        ``(lo, hi)`` with ``0 < lo < hi < inf``.
    order : sequence of int, optional
        Plants to process first (e.g. the worst ones of an earlier scan); the others follow.
        Only the work done depends on it, not the result (except which plants
        :attr:`GainSet.conflict` names).  Default: a few evenly spaced plants, then the rest.

    Returns
    -------
    GainSet
        The set; when empty, :attr:`GainSet.conflict` names plants that cannot be stabilised
        together.

    Notes
    -----
    Exact up to floating point: the crossing gains are the roots of polynomials computed as
    companion-matrix eigenvalues (after balancing the variable's scale) and Newton-polished, and
    one stability test per sub-interval between them, at its geometric midpoint (a few more
    where the midpoint's abscissa is too close to 0 to read its sign), decides that sub-interval
    for all its gains.  Only gains within rounding distance of a crossing can be misjudged.
    A gain at which a root touches the imaginary axis without crossing it is tested itself and
    excluded if it is marginal.  Stability is strict stability
    (:data:`STABLE_BELOW`): the oracle's ``unstable`` also rejects gains at which a pole is
    within ``1e-9·max|λ|`` of the axis — close to the interval ends, and in near-marginal loops
    also well inside an interval.

    References
    ----------
    J. Ackermann et al., *Robust Control: The Parameter Space Approach*, 2nd ed., Springer,
    2002 (D-decomposition: root boundaries at 0, on the imaginary axis and at infinity).
    L. H. Keel and S. P. Bhattacharyya, "Controller synthesis free of analytical models: three
    term controllers", IEEE Trans. Automat. Control 53(6), 1353-1369, 2008.
    """
    lo, hi = _check_range(k_range)
    n = int(getattr(oracle, "n", 0))
    if not n:
        return GainSet(((lo, hi),), (lo, hi))
    D, N = _loop_polynomials(oracle, cnum0, cden0)
    return _line_set(D, N, lo, hi, _plant_order(n, order))


def line_intervals(
    oracle,
    start: tuple[np.ndarray, np.ndarray],
    direction: tuple[np.ndarray, np.ndarray],
    t_range: tuple[float, float],
    *,
    order: Sequence[int] | None = None,
) -> GainSet:
    """The values ``t`` in the open ``t_range`` for which the controller
    ``(a_num + t·b_num)/(a_den + t·b_den)`` stabilises every design plant of ``oracle``,
    exactly, as a union of open intervals — :func:`gain_intervals` for any parameter that
    enters the controller's coefficients affinely (``k_i`` of ``k_p + k_i/s``, a gain).

    The characteristic polynomial ``den_P·(a_den + t·b_den) + num_P·(a_num + t·b_num)`` is
    ``D + t·N`` with ``D = den_P·a_den + num_P·a_num`` and ``N = den_P·b_den + num_P·b_num``:
    the same D-decomposition of one line.

    Parameters
    ----------
    oracle : StabilityOracle
    start : (ndarray, ndarray)
        ``(a_num, a_den)``: the controller's coefficients at ``t = 0``.
    direction : (ndarray, ndarray)
        ``(b_num, b_den)``: their derivative in ``t`` (the same lengths as ``start``'s).
    t_range : (float, float)
        ``0 < lo < hi < inf``.
    order : sequence of int, optional
        As in :func:`gain_intervals`.
    """
    lo, hi = _check_range(t_range)
    n = int(getattr(oracle, "n", 0))
    if not n:
        return GainSet(((lo, hi),), (lo, hi))
    D0, N0 = _loop_polynomials(oracle, start[0], start[1])
    D1, N1 = _loop_polynomials(oracle, direction[0], direction[1])
    D, N = _padded_sum(D0, N0), _padded_sum(D1, N1)
    return _line_set(D, N, lo, hi, _plant_order(n, order))


def _padded_sum(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Row-wise sum of two polynomial arrays aligned at the constant term."""
    w = max(A.shape[1], B.shape[1])
    return np.pad(A, ((0, 0), (w - A.shape[1], 0))) + np.pad(B, ((0, 0), (w - B.shape[1], 0)))


def _line_set(D: np.ndarray, N: np.ndarray, lo: float, hi: float, seq: list[int]) -> GainSet:
    """The stabilising set of ``D + k·N`` over ``(lo, hi)`` for the plants in ``seq``."""
    current: list[tuple[float, float]] = [(lo, hi)]
    done: list[_Line] = []
    start, size = 0, 1
    while start < len(seq):
        # small chunks first so that an empty intersection stops the work early, larger ones
        # later so that the eigenvalue problems stay batched
        chunk = seq[start : start + size]
        lines = _lines(D, N, chunk, lo, hi)
        _test(lines, D, N, current)
        for line in lines:
            done.append(line)
            current = _intersect(current, line.intervals())
            if not current:
                return GainSet((), (lo, hi), _conflict(done, D, N))
        start += size
        size *= 4
    return GainSet(tuple(current), (lo, hi))


def measured_gain_intervals(
    oracle, cnum0: np.ndarray, cden0: np.ndarray, k_range: tuple[float, float]
) -> GainSet:
    """The gains ``k`` in the open ``k_range`` for which ``k·cnum0/cden0`` passes the Nyquist
    test of every measured design plant of ``oracle``
    (:class:`~qftsynth.synth.oracle.MeasuredStability`), as a union of open intervals.

    The same D-decomposition on a measured Nyquist plot: the winding of ``1 + k·L1`` around 0
    is that of ``L1 = P·C0·H`` around ``−1/k``, so it changes only at the gains where ``−1/k``
    is a point of the plot — ``k = −1/Re L1(jω)`` where the plot crosses the negative real axis
    (located between grid points by linear interpolation of ``Im L1``) — and where the test
    stops being decidable (``|k·L1|`` reaching 0.5 at the highest measured frequency, or 2 at
    the lowest with integrators in the loop).  One test per sub-interval between them — the
    checker's test, at the geometric midpoint — decides the sub-interval; the sets of the
    members are intersected.  Exact up to the grid: a crossing gain is located to the
    interpolation between two grid points, so gains that close to a crossing may be misjudged
    (the checker, on its refined grid, decides them).
    """
    from ..check import measured_loop_verdicts

    lo, hi = _check_range(k_range)
    w = oracle.omega
    s = 1j * w
    with np.errstate(all="ignore"):
        C0 = np.polyval(cnum0, s) / np.polyval(cden0, s)
    if not np.all(np.isfinite(C0)):
        return GainSet((), (lo, hi))
    L1 = oracle.L_plant * C0[None, :]
    current: list[tuple[float, float]] = [(lo, hi)]
    for i in range(L1.shape[0]):
        bp = _nyquist_gains(L1[i])
        bp = np.unique(bp[(bp > lo * (1 + _DEDUP)) & (bp < hi * (1 - _DEDUP))])
        edges = np.concatenate([[lo], bp, [hi]])
        own: list[tuple[float, float]] = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if not any(c < b and a < d for c, d in current):
                continue  # outside the set so far: no need to decide it
            k = math.sqrt(a * b)
            bad, _ = measured_loop_verdicts(
                k * L1[i : i + 1],
                oracle.P_plant[i : i + 1],
                w,
                k * np.asarray(cnum0, float),
                cden0,
                getattr(oracle, "measured", None),
            )
            if not bad[0]:
                if own and own[-1][1] == a:
                    own[-1] = (own[-1][0], b)  # a crossing that does not change the count
                else:
                    own.append((a, b))
        current = _intersect(current, own)
        if not current:
            return GainSet((), (lo, hi), (i,))
    return GainSet(tuple(current), (lo, hi))


def _nyquist_gains(L: np.ndarray) -> np.ndarray:
    """Gains at which the winding count of ``1 + k·L`` can change (see
    :func:`measured_gain_intervals`): negative-real-axis crossings of the sampled plot and the
    edges of decidability."""
    im, re = L.imag, L.real
    j = np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) <= 0)
    with np.errstate(all="ignore"):
        t = np.where(im[j] != im[j + 1], im[j] / (im[j] - im[j + 1]), 0.0)
        rc = re[j] + t * (re[j + 1] - re[j])
        out = [-1.0 / rc[rc < 0]]
        # decidability: |k·L| = 0.5 at the last point, 2 at the first (with integrators)
        out.append(np.array([0.5 / abs(L[-1]), 2.0 / abs(L[0])]))
    g = np.concatenate(out)
    return g[np.isfinite(g) & (g > 0)]


def plant_gain_sets(
    oracle, cnum0: np.ndarray, cden0: np.ndarray, k_range: tuple[float, float]
) -> list[GainSet]:
    """Each design plant's own stabilising gain set in ``k_range`` (no intersection, no
    early stop): for diagnosis, e.g. which plants confine the common set."""
    lo, hi = _check_range(k_range)
    n = int(getattr(oracle, "n", 0))
    if not n:
        return []
    D, N = _loop_polynomials(oracle, cnum0, cden0)
    lines = _lines(D, N, list(range(n)), lo, hi)
    _test(lines, D, N, None)
    out = []
    for line in lines:
        iv = tuple(line.intervals())
        out.append(GainSet(iv, (lo, hi), () if iv else (line.plant,)))
    return out


# --------------------------------------------------------------------------- the plants' lines


@dataclass
class _Line:
    """One plant's gain line: break points ``lo = b_0 < … < b_m = hi`` (the crossing gains
    inside the range) and what is known of each open sub-interval and inner break point."""

    plant: int
    bp: np.ndarray
    # per sub-interval (b_j, b_j+1): 1 stabilising, 0 not, -1 not tested (outside the set)
    status: np.ndarray
    # per inner break point b_j (j = 1..m-1, stored at j-1): True if the gain b_j itself
    # stabilises (tested only between two stabilising sub-intervals)
    through: np.ndarray

    def intervals(self) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for j, s in enumerate(self.status):
            if s != 1:
                continue
            a, b = float(self.bp[j]), float(self.bp[j + 1])
            if out and out[-1][1] == a and self.through[j - 1]:
                out[-1] = (out[-1][0], b)
            else:
                out.append((a, b))
        return out


def _lines(
    D: np.ndarray, N: np.ndarray, plants: Sequence[int], lo: float, hi: float
) -> list[_Line]:
    idx = np.asarray(plants, dtype=int)
    rows, k = _crossing_gains(D[idx], N[idx])
    # crossings at rounding distance from a range end would only make a sliver
    inside = (k > lo * (1 + _DEDUP)) & (k < hi * (1 - _DEDUP))
    rows, k = rows[inside], k[inside]
    order = np.lexsort((k, rows))
    rows, k = rows[order], k[order]
    if k.size > 1:
        new = np.concatenate([[True], (np.diff(rows) != 0) | (np.diff(k) > _DEDUP * k[1:])])
        rows, k = rows[new], k[new]
    cuts = np.searchsorted(rows, np.arange(idx.size + 1))
    lines = []
    for r, p in enumerate(idx):
        kr = k[cuts[r] : cuts[r + 1]]
        lines.append(
            _Line(
                int(p),
                np.concatenate([[lo], kr, [hi]]),
                np.full(kr.size + 1, -1, dtype=int),
                np.zeros(kr.size, dtype=bool),
            )
        )
    return lines


def _test(
    lines: list[_Line], D: np.ndarray, N: np.ndarray, within: list[tuple[float, float]] | None
) -> None:
    """Decide the untested sub-intervals of ``lines`` that meet ``within`` (all if None) by
    one stability test each, then the inner break points between two stabilising ones."""
    if not lines:
        return
    a = np.concatenate([line.bp[:-1] for line in lines])
    b = np.concatenate([line.bp[1:] for line in lines])
    status = np.concatenate([line.status for line in lines])
    sizes = [line.status.size for line in lines]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    plant = np.repeat([line.plant for line in lines], sizes)
    todo = status < 0
    if within is not None:
        # (a, b) meets the union of open intervals (c_i, d_i) iff the first d_i > a has c_i < b
        c = np.array([iv[0] for iv in within])
        d = np.array([iv[1] for iv in within])
        i = np.searchsorted(d, a, side="right")
        meets = i < c.size
        meets[meets] &= c[i[meets]] < b[meets]
        todo &= meets
    idx = np.flatnonzero(todo)
    if idx.size:
        status[idx] = _stabilise_between(D, N, plant[idx], a[idx], b[idx])
    # a break point between two stabilising sub-intervals is a root touching the axis (or a
    # spurious near-real crossing, or a degree drop): the gain itself decides
    through = []
    for li, line in enumerate(lines):
        line.status[:] = status[offsets[li] : offsets[li + 1]]
        st = line.status
        for j in np.flatnonzero((st[:-1] == 1) & (st[1:] == 1) & ~line.through):
            through.append((li, j))
    if through:
        ok = _stabilises(
            D,
            N,
            np.array([lines[li].plant for li, _ in through]),
            np.array([lines[li].bp[j + 1] for li, j in through]),
        )
        for (li, j), s in zip(through, ok, strict=True):
            lines[li].through[j] = bool(s)


def _stabilises(D: np.ndarray, N: np.ndarray, plants: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Strict stability of plant ``plants[i]``'s loop at gain ``gains[i]``."""
    return _abscissa_at(D, N, plants, gains) < STABLE_BELOW


def _stabilise_between(
    D: np.ndarray, N: np.ndarray, plants: np.ndarray, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """Strict stability of plant ``plants[i]``'s loop on the crossing-free ``(a[i], b[i])``.

    The abscissa has one sign on such a sub-interval, so any gain of it decides; the
    geometric midpoint is tried first.  Where its abscissa is too close to 0 to read the sign
    (a slow pole ``≈ −k·N(0)/D'(0)`` near the origin, of a controller integrator against a
    plant zero or of a small gain) a few more gains of the sub-interval are tried and the one
    farthest from 0 decides.  Poles on the axis for every gain (fixed poles) stay marginal."""
    la, lb = np.log(a), np.log(b)
    alpha = _abscissa_at(D, N, plants, np.exp(0.5 * (la + lb)))
    amb = np.flatnonzero(np.abs(alpha) < AMBIGUOUS)
    if amb.size:
        f = _RETEST[None, :]
        ks = np.exp(la[amb, None] + f * (lb - la)[amb, None])
        more = _abscissa_at(D, N, np.repeat(plants[amb], f.size), ks.ravel()).reshape(
            amb.size, f.size
        )
        every = np.column_stack([alpha[amb], more])
        alpha[amb] = every[np.arange(amb.size), np.argmax(np.abs(every), axis=1)]
    return alpha < STABLE_BELOW


# ------------------------------------------------------------------------------ crossing gains


def _crossing_gains(D: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, gains)``: every gain (any sign, unsorted, possibly repeated) at which a root of
    ``D_r + k·N_r`` lies on the stability boundary — at ``0``, on the imaginary axis or at
    infinity."""
    rows, gains = [], []
    with np.errstate(all="ignore"):
        # (a) s = 0.  N(0) = 0 = D(0) is a fixed pole at the origin, unstable for every k:
        # nothing crosses, the tests find it
        r = np.flatnonzero(N[:, -1] != 0)
        rows.append(r)
        gains.append(-D[r, -1] / N[r, -1])
        # (c) s = ∞: the leading coefficient of D + kN vanishes (equal degrees only; exact
        # zeros are the oracle's padding, so "degree" is read exactly)
        nzd, nzn = D != 0, N != 0
        pd, pn = np.argmax(nzd, axis=1), np.argmax(nzn, axis=1)
        r = np.flatnonzero(nzd.any(axis=1) & nzn.any(axis=1) & (pd == pn))
        rows.append(r)
        gains.append(-D[r, pd[r]] / N[r, pn[r]])
    # (b) s = ±jω, ω > 0
    r, k = _axis_gains(D, N)
    rows.append(r)
    gains.append(k)
    rows_a, gains_a = np.concatenate(rows).astype(int), np.concatenate(gains)
    ok = np.isfinite(gains_a)
    return rows_a[ok], gains_a[ok]


def _axis_gains(D: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, gains)``: every gain at which ``D_r + k·N_r`` has a root ``jω``, ``ω > 0``."""
    Ds, Ns, rho, _ = _scaled(D, N)
    # ascending coefficients of t (s = σ·t), then the even/odd parts in u = ω²:
    # p(jω) = Σ a_k j^k ω^k = Σ_i a_2i (−u)^i + jω Σ_i a_2i+1 (−u)^i
    a, b = Ds[:, ::-1], Ns[:, ::-1]
    sg_e = (-1.0) ** np.arange(a[:, 0::2].shape[1])
    sg_o = (-1.0) ** np.arange(a[:, 1::2].shape[1])
    de, do = a[:, 0::2] * sg_e, a[:, 1::2] * sg_o
    ne, no = b[:, 0::2] * sg_e, b[:, 1::2] * sg_o
    if do.shape[1] == 0:
        # constant polynomials: D(jω)/N(jω) is real for every ω but nothing moves on the axis
        return np.zeros(0, dtype=int), np.zeros(0)
    # Im(D·conj N) = ω·(D_o·N_e − D_e·N_o)
    q = _conv_rows(do, ne) - _conv_rows(de, no)
    mag = _conv_rows(np.abs(do), np.abs(ne)) + _conv_rows(np.abs(de), np.abs(no))
    q[np.abs(q) <= NEGLIGIBLE * mag] = 0.0
    rows, u = _positive_real_roots(q)
    if not rows.size:
        return rows, u
    jw = 1j * np.sqrt(u)
    dv = _horner(Ds[rows], jw)
    nv = _horner(Ns[rows], jw)
    # N(jω) = 0 there too: no finite gain puts a root at jω (or, with D(jω) = 0 as well, a
    # fixed imaginary pole, unstable for every k — the tests find it)
    nmag = _horner(np.abs(Ns[rows]), np.abs(jw))
    ok = np.abs(nv) > 1e-10 * nmag
    with np.errstate(all="ignore"):
        k = -rho[rows] * (dv * np.conj(nv)).real / np.abs(nv) ** 2
    ok &= np.isfinite(k)
    return rows[ok], k[ok]


def _scaled(D: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``D(σ t)`` and ``N(σ t)`` scaled to a largest coefficient of 1, with
    ``ρ = scale_D/scale_N`` (so ``k = −ρ·D̃/Ñ``) and ``σ`` per row.

    ``σ`` balances the first and last non-zero coefficients of ``D`` (of ``N`` if ``D`` has one
    term): the roots of ``D`` then cluster around ``|t| = 1`` and the crossing polynomial's
    coefficients stay within range for plants and controllers of very different bandwidths
    (the oracle's ``_relative_abscissa`` scales the same way)."""
    m, w = D.shape
    powers = np.arange(w - 1, -1, -1, dtype=float)

    def span(P):
        nz = P != 0
        first = np.argmax(nz, axis=1)
        last = w - 1 - np.argmax(nz[:, ::-1], axis=1)
        rows = np.arange(m)
        with np.errstate(all="ignore"):
            ls = (np.log(np.abs(P[rows, last])) - np.log(np.abs(P[rows, first]))) / (last - first)
        return np.where(nz.any(axis=1) & (last > first), ls, np.nan)

    log_sigma = span(D)
    log_sigma = np.where(np.isfinite(log_sigma), log_sigma, span(N))
    log_sigma = np.where(np.isfinite(log_sigma), log_sigma, 0.0)

    def scale(P):
        with np.errstate(divide="ignore"):
            lg = np.log(np.abs(P)) + log_sigma[:, None] * powers[None, :]
        lg = np.where(P != 0, lg, -np.inf)
        top = lg.max(axis=1)
        top = np.where(np.isfinite(top), top, 0.0)
        return np.sign(P) * np.exp(lg - top[:, None]), top

    Ds, td = scale(D)
    Ns, tn = scale(N)
    return Ds, Ns, np.exp(td - tn), np.exp(log_sigma)


def _positive_real_roots(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, u)``: the positive real roots (near-real ones included, polished) of every row
    of ``Q`` (ascending coefficients), by stacked companion eigenvalues per degree."""
    m, w = Q.shape
    nz = Q != 0
    low = np.argmax(nz, axis=1)  # u^low divides: roots at 0, dropped
    high = w - 1 - np.argmax(nz[:, ::-1], axis=1)
    deg = np.where(nz.any(axis=1), high - low, 0)
    rows_out, u_out = [], []
    for d in np.unique(deg):
        if d < 1:
            continue
        rows = np.flatnonzero(deg == d)
        c = Q[rows[:, None], low[rows][:, None] + np.arange(d + 1)[None, :]]
        # u = τ·v with |c_0| = |c_d|·τ^d: roots of modulus ~1 on average
        log_tau = (np.log(np.abs(c[:, 0])) - np.log(np.abs(c[:, -1]))) / d
        lc = np.log(np.abs(np.where(c != 0, c, 1.0))) + log_tau[:, None] * np.arange(d + 1)
        # (clipped: a coefficient beyond 1e300 after balancing has no root worth finding)
        cs = np.where(
            c != 0,
            np.sign(c) * np.sign(c[:, -1:]) * np.exp(np.minimum(lc - lc[:, -1:], 690.0)),
            0.0,
        )
        h = cs[:, ::-1]  # monic, highest power first
        comp = np.zeros((rows.size, d, d))
        comp[:, 0, :] = -h[:, 1:]
        if d > 1:
            comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
        with np.errstate(all="ignore"):
            ev = np.linalg.eigvals(comp)
        keep = (ev.real > 0) & (np.abs(ev.imag) <= NEAR_REAL * np.abs(ev)) & np.isfinite(ev)
        ri, ci = np.nonzero(keep)
        if not ri.size:
            continue
        v = _polish(h[ri], ev[ri, ci].real)
        rows_out.append(rows[ri])
        u_out.append(v * np.exp(log_tau[ri]))
    if not rows_out:
        return np.zeros(0, dtype=int), np.zeros(0)
    return np.concatenate(rows_out), np.concatenate(u_out)


def _polish(h: np.ndarray, v0: np.ndarray, steps: int = 3) -> np.ndarray:
    """Real Newton steps on the polynomials ``h`` (rows, highest first) from ``v0``; a step is
    kept only while it lowers ``|h(v)|`` and stays near ``v0`` (the real part of a complex
    pair has no real root to converge to)."""
    v = v0.copy()
    fv = np.abs(_horner(h, v))
    for _ in range(steps):
        p, dp = _horner_d(h, v)
        with np.errstate(all="ignore"):
            step = np.where(dp != 0, p / dp, 0.0)
        cand = v - step
        fc = np.abs(_horner(h, cand))
        good = np.isfinite(cand) & (fc < fv) & (np.abs(cand - v0) <= NEAR_REAL * np.abs(v0))
        v = np.where(good, cand, v)
        fv = np.where(good, fc, fv)
    return v


def _horner(P: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Row ``i`` of ``P`` (highest first) at ``x[i]``."""
    out = np.zeros(x.shape, dtype=np.result_type(P, x))
    for j in range(P.shape[1]):
        out = out * x + P[:, j]
    return out


def _horner_d(P: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and derivatives of the rows of ``P`` at ``x``."""
    p = np.zeros_like(x)
    dp = np.zeros_like(x)
    for j in range(P.shape[1]):
        dp = dp * x + p
        p = p * x + P[:, j]
    return p, dp


def _conv_rows(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Row-wise products of polynomials (either coefficient order; both the same)."""
    out = np.zeros((A.shape[0], A.shape[1] + B.shape[1] - 1))
    for j in range(B.shape[1]):
        out[:, j : j + A.shape[1]] += A * B[:, j : j + 1]
    return out


# ------------------------------------------------------------------------------------ helpers


def _check_range(k_range) -> tuple[float, float]:
    lo, hi = (float(x) for x in k_range)
    if not (0 < lo < hi < math.inf):
        raise ValueError(f"k_range must satisfy 0 < lo < hi < inf, got {k_range!r}")
    return lo, hi


def _loop_polynomials(oracle, cnum0, cden0) -> tuple[np.ndarray, np.ndarray]:
    """``D = den_P·cden0`` and ``N = num_P·cnum0`` of every plant, padded to one width."""
    cnum0 = np.atleast_1d(np.asarray(cnum0, dtype=float))
    cden0 = np.atleast_1d(np.asarray(cden0, dtype=float))
    if not (np.all(np.isfinite(cnum0)) and np.all(np.isfinite(cden0))):
        raise ValueError("controller coefficients must be finite")
    D = _conv_rows(
        np.asarray(oracle.den, dtype=float), np.broadcast_to(cden0, (oracle.n, cden0.size))
    )
    N = _conv_rows(
        np.asarray(oracle.num, dtype=float), np.broadcast_to(cnum0, (oracle.n, cnum0.size))
    )
    w = max(D.shape[1], N.shape[1])
    D = np.pad(D, ((0, 0), (w - D.shape[1], 0)))
    N = np.pad(N, ((0, 0), (w - N.shape[1], 0)))
    return D, N


def _plant_order(n: int, order: Sequence[int] | None) -> list[int]:
    if order is None:
        # evenly spaced plants first (grid families put extremes at both ends), as the
        # oracle's own scans probe
        first = np.unique(np.linspace(0, n - 1, min(16, n)).round().astype(int)).tolist()
    else:
        first = [int(i) for i in order]
        bad = [i for i in first if not 0 <= i < n]
        if bad:
            raise ValueError(f"order names plants outside 0..{n - 1}: {bad}")
    return list(dict.fromkeys(first + list(range(n))))


def _intersect(
    A: list[tuple[float, float]], B: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    """Intersection of two sorted unions of disjoint open intervals."""
    out = []
    i = j = 0
    while i < len(A) and j < len(B):
        a = max(A[i][0], B[j][0])
        b = min(A[i][1], B[j][1])
        if a < b:
            out.append((a, b))
        if A[i][1] < B[j][1]:
            i += 1
        else:
            j += 1
    return out


def _conflict(done: list[_Line], D: np.ndarray, N: np.ndarray) -> tuple[int, ...]:
    """Plants among ``done`` (the last one emptied the intersection) that no gain stabilises
    together: the last plant alone, a pair with it, or a minimal group (deletion filter)."""
    last = done[-1]
    _test([last], D, N, None)  # its own full set
    if not last.intervals():
        return (last.plant,)
    _test(done[:-1], D, N, None)  # the earlier plants' full sets
    sets = [line.intervals() for line in done]
    for line, s in zip(done[:-1], sets[:-1], strict=True):
        if not _intersect(s, sets[-1]):
            return tuple(sorted((line.plant, last.plant)))
    return tuple(sorted(done[i].plant for i in _minimal_empty(sets)))


def _minimal_empty(sets: list[list[tuple[float, float]]]) -> list[int]:
    """Indices of a minimal subfamily of ``sets`` with an empty intersection (the whole family
    has one): drop members while the rest still has an empty intersection."""
    keep = list(range(len(sets)))
    for i in range(len(sets)):
        rest = [j for j in keep if j != i]
        acc: list[tuple[float, float]] | None = None
        for j in rest:
            acc = sets[j] if acc is None else _intersect(acc, sets[j])
            if not acc:
                break
        if rest and acc is not None and not acc:
            keep = rest
    return keep


# ------------------------------------------------------------------------ closed-loop poles


def _abscissa_at(D: np.ndarray, N: np.ndarray, plants: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Relative spectral abscissa ``max Re λ / max |λ|`` of plant ``plants[i]``'s loop at gain
    ``gains[i]``, all in stacked companion eigenvalue problems (one per degree).

    Unlike the oracle, the degree is read from the structure — the first coefficient that is
    not an exact zero in ``D`` or ``N`` — and lowered only where the leading coefficient of
    ``D + kN`` is a cancellation (the degree-drop gain).  The oracle instead drops leading
    coefficients below ``1e-14`` of the largest one (after balancing), which for coefficient
    ranges beyond ``1e14`` discards genuine poles.  A zero constant coefficient is a pole at
    ``s = 0`` (marginal, abscissa 0).
    """
    Dp, Np = D[plants], N[plants]
    g = gains[:, None]
    char = Dp + g * Np
    size = np.abs(Dp) + g * np.abs(Np)
    m, w = char.shape
    rows = np.arange(m)
    lead = np.argmax(size > 0, axis=1)
    # a leading coefficient that is rounding noise of its terms: the degree drops there
    while True:
        drop = (lead < w - 1) & (np.abs(char[rows, lead]) <= 1e-12 * size[rows, lead])
        if not drop.any():
            break
        lead = lead + drop
    out = np.full(m, -1.0)  # no poles at all: nothing unstable
    out[char[:, -1] == 0] = 0.0  # a pole at the origin
    out[(char[:, -1] == 0) & (lead == w - 1)] = 1.0  # χ ≡ 0: an ill-posed loop
    todo = char[:, -1] != 0
    for k in np.unique(lead[todo]):
        r = np.flatnonzero(todo & (lead == k))
        c = char[r, k:]
        deg = c.shape[1] - 1
        if deg <= 0:
            continue
        # s = σ·t with |c_0|·σ^deg = |c_deg|: the poles cluster around |t| = 1, which keeps
        # the companion matrix of wide-range polynomials well scaled (LAPACK balances too)
        nz = c != 0
        lc = np.log(np.abs(np.where(nz, c, 1.0)))
        log_sigma = (lc[:, -1] - lc[:, 0]) / deg
        ls = lc + log_sigma[:, None] * np.arange(deg + 1)[None, :]
        cs = np.where(
            nz, np.sign(c) * np.sign(c[:, :1]) * np.exp(np.minimum(ls - ls[:, :1], 690.0)), 0.0
        )
        out[r] = monic_relative_abscissa(cs)
    return out
