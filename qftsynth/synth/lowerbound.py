"""Branch-and-bound lower bounds on the high-frequency gain of a controller structure.

A certified design shows what a structure *can* do; a lower bound says what it *cannot*: no
controller of the structure, with its parameters in their ranges, meets the specs with a
high-frequency gain below the bound.  The bound is a proof by exclusion (docs/synthesis.md,
"Lower bounds by branch and bound"):

* At one frequency every spec row of one plant is a circle condition on the single complex
  number ``c = C(jω)`` (S12, :func:`~qftsynth.synth.proof.quadratics`).
* Over a box of parameters, interval arithmetic on the structure's coefficient map gives a
  rectangle that contains ``C(jω)`` for every controller in the box.
* If some row's quadratic is positive on the whole rectangle, no controller of the box meets
  that row: the box is excluded.  Rows of any subset of plants and frequencies are necessary
  conditions, so exclusion never removes a feasible controller.
* The boxes that are left are split (the widest scaled side) in order of their own lower
  bound on the high-frequency gain ``|b_m / a_n|`` (interval arithmetic again); the smallest
  bound over the boxes left when the budget ends is the bound of the structure.

Every interval operation rounds outward and the exclusion test has a relative tolerance, so
round-off can weaken a bound but not fake one.  Closed-loop stability is not used: dropping a
condition can only lower the bound.  Structures with at most :data:`MAX_PARAMETERS` free
parameters are bounded; the objective must be ``min_hf_gain``.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from ..problem import Problem
from .proof import quadratics, template_rows

__all__ = ["LowerBound", "hf_gain_lower_bound", "MAX_PARAMETERS"]

#: structures with more free parameters are not bounded (the boxes grow as 2^n per level)
MAX_PARAMETERS = 4
#: relative tolerance of the exclusion test: a row excludes a box only when its quadratic is
#: positive by more than this fraction of the size of its terms
_TOL = 1e-9
#: a search aimed at a target gives up after this many boxes when its bound is still more than
#: GIVE_UP_DB below the target (a count, like the budget, so that runs repeat exactly)
GIVE_UP_BOXES = 1000
GIVE_UP_DB = 10.0
#: rows tested first on every batch: those that excluded the most boxes so far
HOT_ROWS = 256


@dataclass(frozen=True)
class LowerBound:
    """No controller of the structure within its ranges meets the specs below ``value_db``.

    Attributes
    ----------
    value_db : float
        The bound on 20·log10 |b_m/a_n| (``inf`` when every box was excluded: no controller of
        the structure in its ranges meets the magnitude specs at all).
    boxes : int
        Boxes examined.
    excluded : int
        Boxes excluded by some row.
    open_boxes : int
        Boxes left when the search ended (the bound is the least of theirs).
    closed : bool
        Whether the bound reached the target (the incumbent less the tolerance) it was given.
    frequencies, rows : int
        The frequencies and rows of the exclusion test.
    """

    value_db: float
    boxes: int
    excluded: int
    open_boxes: int
    closed: bool
    frequencies: int
    rows: int

    @property
    def excludes_structure(self) -> bool:
        """Every box excluded: the structure cannot meet the specs within its ranges."""
        return self.open_boxes == 0

    def statement(self) -> str:
        if self.excludes_structure:
            return (
                "no controller of this structure within its parameter ranges meets the "
                f"magnitude specs ({self.boxes} boxes examined; the {self.excluded} that "
                "cover the parameter box are each excluded at some frequency)"
            )
        if not math.isfinite(self.value_db):
            return (
                f"no lower bound on the HF gain: the open boxes reach a zero HF gain within "
                f"the parameter ranges ({self.open_boxes} of the {self.boxes} boxes examined "
                "are still open, so the structure is not excluded)"
            )
        return (
            f"no design of this structure below {self.value_db:.4g} dB HF gain (from the "
            "magnitude specs alone: closed-loop stability, which can rule out more, is not "
            f"used); {self.open_boxes} of the {self.boxes} boxes examined are still open, "
            "so the structure is not excluded"
        )

    def to_json(self) -> dict:
        return {
            "value_db": None if not math.isfinite(self.value_db) else self.value_db,
            "excludes_structure": self.excludes_structure,
            "boxes": self.boxes,
            "excluded": self.excluded,
            "open_boxes": self.open_boxes,
            "closed": self.closed,
            "frequencies": self.frequencies,
            "rows": self.rows,
        }


# -- intervals over a batch of boxes ---------------------------------------------------------


class _Iv:
    """Real intervals ``[lo, hi]`` over a batch of boxes (arrays), rounded outward.

    Only what the structure's coefficient map uses: ``+ - *`` and negation with intervals and
    floats (:meth:`~qftsynth.structures.Structure.symbolic_coefficients` divides no values).
    """

    __slots__ = ("lo", "hi")

    def __init__(self, lo, hi):
        self.lo = np.nextafter(np.asarray(lo, dtype=float), -np.inf)
        self.hi = np.nextafter(np.asarray(hi, dtype=float), np.inf)

    @staticmethod
    def _of(x) -> _Iv:
        return x if isinstance(x, _Iv) else _Iv(float(x), float(x))

    def __add__(self, other):
        o = self._of(other)
        return _Iv(self.lo + o.lo, self.hi + o.hi)

    __radd__ = __add__

    def __neg__(self):
        return _Iv(-self.hi, -self.lo)

    def __sub__(self, other):
        return self + (-self._of(other))

    def __rsub__(self, other):
        return self._of(other) + (-self)

    def __mul__(self, other):
        o = self._of(other)
        p = np.stack([self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi])
        return _Iv(p.min(axis=0), p.max(axis=0))

    __rmul__ = __mul__


def _scale_mul(k: float, a: _Iv) -> tuple[np.ndarray, np.ndarray]:
    """``k·a`` for a real number ``k`` (the ends swap when k < 0)."""
    x, y = k * a.lo, k * a.hi
    return np.minimum(x, y), np.maximum(x, y)


_TWO_PI = 2 * math.pi
_EPS = 1e-12


def _widen(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward rounding: a relative 1e-12 (and a tiny absolute amount) on both ends."""
    pad = _EPS * (np.abs(lo) + np.abs(hi)) + 1e-300
    return lo - pad, hi + pad


def _has_angle(t1: np.ndarray, t2: np.ndarray, a: float) -> np.ndarray:
    """Whether ``[t1, t2]`` contains ``a + 2πk`` for some integer k."""
    k = np.ceil((t1 - a) / _TWO_PI)
    return a + _TWO_PI * k <= t2


class _Cx:
    """A set of complex numbers enclosed twice: a rectangle and an annular sector.

    Sums are exact on rectangles, products and quotients on sectors (magnitudes multiply,
    phases add); each operation computes the form it is exact in and derives the other (a
    product's derived rectangle is also intersected with the interval product of the two
    rectangles).  Arrays broadcast (boxes
    × frequencies).  A phase interval of width ``>= 2π`` means "any phase".
    """

    __slots__ = ("rl", "rh", "il", "ih", "ml", "mh", "pl", "ph")
    __array_ufunc__ = None  # numpy operands defer to the reflected operators below

    def __init__(self, rl, rh, il, ih, ml, mh, pl, ph):
        self.rl, self.rh = _widen(np.asarray(rl, float), np.asarray(rh, float))
        self.il, self.ih = _widen(np.asarray(il, float), np.asarray(ih, float))
        ml, mh = _widen(np.asarray(ml, float), np.asarray(mh, float))
        self.ml, self.mh = np.maximum(ml, 0.0), mh
        self.pl, self.ph = np.asarray(pl, float) - _EPS, np.asarray(ph, float) + _EPS

    # -- constructors

    @classmethod
    def real(cls, lo, hi) -> _Cx:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        zero = np.zeros_like(lo)
        pos, neg = lo > 0, hi < 0
        ml = np.where(pos, lo, np.where(neg, -hi, 0.0))
        mh = np.maximum(np.abs(lo), np.abs(hi))
        pl = np.where(pos, 0.0, np.where(neg, math.pi, -math.pi))
        ph = np.where(pos, 0.0, np.where(neg, math.pi, math.pi + _TWO_PI))
        return cls(lo, hi, zero, zero, ml, mh, pl, ph)

    @classmethod
    def const(cls, z) -> _Cx:
        if isinstance(z, _Cx):
            return z
        z = np.asarray(z, dtype=complex)
        m, a = np.abs(z), np.angle(z)
        return cls(z.real, z.real, z.imag, z.imag, m, m, a, a)

    @classmethod
    def _from_rect(cls, rl, rh, il, ih) -> _Cx:
        """The sector derived from a rectangle."""
        dx = np.where((rl <= 0) & (rh >= 0), 0.0, np.minimum(np.abs(rl), np.abs(rh)))
        dy = np.where((il <= 0) & (ih >= 0), 0.0, np.minimum(np.abs(il), np.abs(ih)))
        ml = np.hypot(dx, dy)
        mh = np.hypot(np.maximum(np.abs(rl), np.abs(rh)), np.maximum(np.abs(il), np.abs(ih)))
        # a rectangle away from 0 sees its extreme angles at its corners; across the
        # negative real axis they are read in [0, 2π)
        corners = np.stack(
            [np.arctan2(il, rl), np.arctan2(il, rh), np.arctan2(ih, rl), np.arctan2(ih, rh)]
        )
        across = (rh < 0) & (il <= 0) & (ih >= 0)
        corners = np.where(across[None], np.mod(corners, _TWO_PI), corners)
        origin = ml <= 0
        pl = np.where(origin, -math.pi, corners.min(axis=0))
        ph = np.where(origin, math.pi + _TWO_PI, corners.max(axis=0))
        return cls(rl, rh, il, ih, ml, mh, pl, ph)

    @classmethod
    def _from_polar(cls, ml, mh, pl, ph, rect=None) -> _Cx:
        """The rectangle derived from a sector (intersected with ``rect`` when given)."""
        mh = np.where(np.isnan(mh), np.inf, mh)
        full = (ph - pl) >= _TWO_PI
        c1, c2, s1, s2 = np.cos(pl), np.cos(ph), np.sin(pl), np.sin(ph)
        cmax = np.where(_has_angle(pl, ph, 0.0), 1.0, np.maximum(c1, c2))
        cmin = np.where(_has_angle(pl, ph, math.pi), -1.0, np.minimum(c1, c2))
        smax = np.where(_has_angle(pl, ph, math.pi / 2), 1.0, np.maximum(s1, s2))
        smin = np.where(_has_angle(pl, ph, -math.pi / 2), -1.0, np.minimum(s1, s2))
        with np.errstate(invalid="ignore"):
            rl = np.where(full, -mh, np.minimum(ml * cmin, mh * cmin))
            rh = np.where(full, mh, np.maximum(ml * cmax, mh * cmax))
            il = np.where(full, -mh, np.minimum(ml * smin, mh * smin))
            ih = np.where(full, mh, np.maximum(ml * smax, mh * smax))
        rl, rh = np.nan_to_num(rl, nan=-np.inf), np.nan_to_num(rh, nan=np.inf)
        il, ih = np.nan_to_num(il, nan=-np.inf), np.nan_to_num(ih, nan=np.inf)
        if rect is not None:
            rl, rh = np.maximum(rl, rect[0]), np.minimum(rh, rect[1])
            il, ih = np.maximum(il, rect[2]), np.minimum(ih, rect[3])
        pl = np.where(full, -math.pi, pl)
        ph = np.where(full, math.pi + _TWO_PI, ph)
        return cls(rl, rh, il, ih, ml, mh, pl, ph)

    # -- arithmetic

    def __add__(self, other):
        o = _Cx.const(other)
        return _Cx._from_rect(self.rl + o.rl, self.rh + o.rh, self.il + o.il, self.ih + o.ih)

    __radd__ = __add__

    def __neg__(self):
        return _Cx(
            -self.rh,
            -self.rl,
            -self.ih,
            -self.il,
            self.ml,
            self.mh,
            self.pl + math.pi,
            self.ph + math.pi,
        )

    def __sub__(self, other):
        return self + (-_Cx.const(other))

    def __rsub__(self, other):
        return _Cx.const(other) + (-self)

    def __mul__(self, other):
        o = _Cx.const(other)
        rect = _rect_mul((self.rl, self.rh, self.il, self.ih), (o.rl, o.rh, o.il, o.ih))
        return _Cx._from_polar(self.ml * o.ml, self.mh * o.mh, self.pl + o.pl, self.ph + o.ph, rect)

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self * _Cx.const(other).reciprocal()

    def __rtruediv__(self, other):
        return _Cx.const(other) * self.reciprocal()

    def reciprocal(self) -> _Cx:
        with np.errstate(divide="ignore"):
            ml = np.where(np.isfinite(self.mh), 1.0 / self.mh, 0.0)
            mh = np.where(self.ml > 0, 1.0 / np.where(self.ml > 0, self.ml, 1.0), np.inf)
        return _Cx._from_polar(ml, mh, -self.ph, -self.pl)


def _rect_mul(a, b):
    """Rectangle enclosing the products of two rectangles (interval arithmetic)."""

    def imul(x0, x1, y0, y1):
        p = np.stack(np.broadcast_arrays(x0 * y0, x0 * y1, x1 * y0, x1 * y1))
        p = np.nan_to_num(p, nan=0.0)  # 0·inf: the product of a zero width end
        return p.min(axis=0), p.max(axis=0)

    rr = imul(a[0], a[1], b[0], b[1])
    ii = imul(a[2], a[3], b[2], b[3])
    ri = imul(a[0], a[1], b[2], b[3])
    ir = imul(a[2], a[3], b[0], b[1])
    return rr[0] - ii[1], rr[1] - ii[0], ri[0] + ir[0], ri[1] + ir[1]


def _sector_lower_bound(alpha, beta, gamma, ml, mh, pl, ph) -> np.ndarray:
    """Exact minimum of ``q(r e^{jθ}) = α r² + 2 r |β| cos(θ + arg β) + γ`` over the sector
    ``r ∈ [ml, mh]``, ``θ ∈ [pl, ph]`` (−inf where it is unbounded)."""
    phi = np.angle(beta)
    t1, t2 = pl + phi, ph + phi
    full = (ph - pl) >= _TWO_PI
    cmin = np.where(full | _has_angle(t1, t2, math.pi), -1.0, np.minimum(np.cos(t1), np.cos(t2)))
    b = 2 * np.abs(beta) * cmin  # the cosine's least value holds for every r
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        g1 = alpha * ml * ml + b * ml + gamma
        g2 = alpha * mh * mh + b * mh + gamma
        rv = -b / (2 * alpha)
        inside = (alpha > 0) & (rv > ml) & (rv < mh)
        gv = gamma - b * b / (4 * alpha)
        out = np.minimum(g1, g2)
        out = np.where(inside, np.minimum(out, gv), out)
    return np.where(np.isfinite(mh), np.nan_to_num(out, nan=-np.inf), -np.inf)


# -- the search ---------------------------------------------------------------------------------


def _test_frequencies(problem: Problem) -> np.ndarray:
    """Design frequencies, band edges and 10 per decade over the checked range."""
    lo, hi = problem.check.omega_min, problem.check.omega_max
    n = max(8, int(10 * math.log10(hi / lo)) + 1)
    edges = [
        e
        for s in problem.specs
        if s.band is not None
        for e in s.band
        if e is not None and lo <= e <= hi and e > 0
    ]
    w = np.concatenate(
        [
            [x for x in problem.design_frequencies if lo <= x <= hi],
            edges,
            np.logspace(math.log10(lo), math.log10(hi), n),
        ]
    )
    return np.unique(w)


def _exclusion_rows(problem: Problem, omegas: np.ndarray, max_plants: int):
    """(frequency index, α, β, γ) of every row of the exclusion test."""
    P_all = problem.plant.response(omegas)
    fi, al, be, ga = [], [], [], []
    for f, w in enumerate(omegas):
        _, rows = template_rows(problem, P_all[:, f], float(w), max_plants=max_plants)
        if not rows.size:
            continue
        a, b, g = quadratics(rows)
        fi.append(np.full(a.size, f))
        al.append(a)
        be.append(b)
        ga.append(g)
    if not fi:
        return None
    return (np.concatenate(fi), np.concatenate(al), np.concatenate(be), np.concatenate(ga))


def hf_gain_lower_bound(
    problem: Problem,
    *,
    target_db: float | None = None,
    tolerance_db: float = 0.05,
    max_boxes: int = 4000,
    deadline: float | None = None,
    max_plants: int = 24,
    batch: int = 32,
) -> LowerBound | None:
    """Branch and bound on the structure's parameter box: a lower bound on the HF gain.

    Parameters
    ----------
    problem : Problem
        A ``min_hf_gain`` problem with a controller structure of at most
        :data:`MAX_PARAMETERS` free parameters (else None is returned).
    target_db : float, optional
        The HF gain of a certified design: the search stops once its bound is within
        ``tolerance_db`` of it (``closed``), or after :data:`GIVE_UP_BOXES` boxes when it is
        still :data:`GIVE_UP_DB` below it.
    max_boxes : int
        Boxes examined at most.
    deadline : float, optional
        ``time.monotonic()`` value at which the search stops.
    max_plants : int
        Plants of the template per frequency (its outline in magnitude and phase and an even
        spread, as in :func:`~qftsynth.synth.proof.prove_infeasible`).
    batch : int
        Boxes tested together (vectorised).

    Returns
    -------
    LowerBound or None
    """
    st = problem.controller
    if (
        st is None
        or problem.objective != "min_hf_gain"
        or problem.eso is not None
        or getattr(problem, "sampling", None) is not None
    ):
        return None
    free = list(st.free_parameters)
    if not 1 <= len(free) <= MAX_PARAMETERS:
        return None
    omegas = _test_frequencies(problem)
    rows = _exclusion_rows(problem, omegas, max_plants)
    if rows is None:
        return None
    fidx, alpha, beta, gamma = rows
    zlo, zhi = st.scaled_bounds()
    width0 = np.maximum(zhi - zlo, 1e-300)
    fixed = {n: lo for n, (lo, hi) in st.ranges.items() if lo == hi}
    logs = np.array([st.is_log_scaled(n) for n in free])
    target = math.inf if target_db is None else target_db - tolerance_db
    hot = np.zeros(alpha.size)

    def evaluate(lo: np.ndarray, hi: np.ndarray):
        """(HF-gain lower bound in dB, excluded) of boxes (rows of lo/hi, scaled)."""
        plo = np.where(logs, np.exp(lo), lo)
        phi = np.where(logs, np.exp(hi), hi)
        env: dict = dict(fixed)
        for k, n in enumerate(free):
            env[n] = _Iv(plo[:, k], phi[:, k])
        num, den = st.symbolic_coefficients(env)
        n0, d0 = _Iv._of(num[0]), _Iv._of(den[0])
        mig = np.where((n0.lo <= 0) & (n0.hi >= 0), 0.0, np.minimum(np.abs(n0.lo), np.abs(n0.hi)))
        mag = np.maximum(np.abs(d0.lo), np.abs(d0.hi))
        with np.errstate(divide="ignore"):
            hf = 20 * np.log10(np.broadcast_to(mig / mag, (lo.shape[0],)))
        cenv: dict = dict(fixed)
        for k, n in enumerate(free):
            cenv[n] = _Cx.real(plo[:, k : k + 1], phi[:, k : k + 1])
        C = st.expression.evaluate_generic(1j * omegas, cenv)
        C = _Cx.const(C) if not isinstance(C, _Cx) else C
        shape = (lo.shape[0], omegas.size)
        ml, mh, pl, ph = (np.broadcast_to(getattr(C, f), shape) for f in ("ml", "mh", "pl", "ph"))
        hit = np.zeros(lo.shape[0], dtype=bool)
        # rows that excluded boxes before are tried first; the rest only on the survivors
        order = np.argsort(-hot, kind="stable")
        for part in (order[:HOT_ROWS], order[HOT_ROWS:]):
            live = np.flatnonzero(~hit)
            if not live.size or not part.size:
                break
            f = fidx[part]
            al, be, ga = alpha[part][None, :], beta[part][None, :], gamma[part][None, :]
            m1, m2 = ml[live][:, f], mh[live][:, f]
            q = _sector_lower_bound(al, be, ga, m1, m2, pl[live][:, f], ph[live][:, f])
            fin = np.where(np.isfinite(m2), m2, 0.0)
            size = np.abs(al) * fin * fin + 2 * np.abs(be) * fin + np.abs(ga)
            rows_hit = np.isfinite(q) & (q > _TOL * (size + 1.0))
            hot[part] += rows_hit.sum(axis=0)
            hit[live] = rows_hit.any(axis=1)
        return hf, hit

    hf0, _ = evaluate(zlo[None, :], zhi[None, :])
    heap: list = [(float(hf0[0]), 0, zlo.copy(), zhi.copy())]
    counter, boxes, excluded = 1, 0, 0
    closed = False
    while heap and boxes < max_boxes:
        if deadline is not None and time.monotonic() > deadline:
            break
        if heap[0][0] >= target:
            closed = True
            break
        if boxes >= GIVE_UP_BOXES and heap[0][0] < target - GIVE_UP_DB:
            break  # far from the target after that many boxes: more would not close it
        take = [heapq.heappop(heap) for _ in range(min(batch, len(heap)))]
        lo = np.array([t[2] for t in take])
        hi = np.array([t[3] for t in take])
        # split each box along its widest side (relative to the range), test both halves
        k = np.argmax((hi - lo) / width0, axis=1)
        mid = 0.5 * (lo[np.arange(lo.shape[0]), k] + hi[np.arange(lo.shape[0]), k])
        lo2, hi2 = np.vstack([lo, lo]), np.vstack([hi, hi])
        rows_i = np.arange(lo.shape[0])
        hi2[rows_i, k] = mid
        lo2[rows_i + lo.shape[0], k] = mid
        hf, hit = evaluate(lo2, hi2)
        boxes += lo2.shape[0]
        excluded += int(hit.sum())
        for j in np.flatnonzero(~hit):
            heapq.heappush(heap, (float(hf[j]), counter, lo2[j], hi2[j]))
            counter += 1
    if heap and heap[0][0] >= target:
        closed = True
    value = heap[0][0] if heap else math.inf
    return LowerBound(
        float(value),
        boxes,
        excluded,
        len(heap),
        closed or not heap,
        int(omegas.size),
        int(alpha.size),
    )
