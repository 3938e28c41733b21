"""Specs × templates × structure → constraints at (plant, frequency) pairs.

See docs/architecture.md#from-specifications-to-constraints.

Every constraint of both backends is one *row* of a :class:`Rows` table::

    |N| <= w·|D|   (upper)        or        |N| >= w·|D|   (lower)
    N = n_x·X + n_y·Y,   D = d_x·X + d_y·Y                                   (S1)

with ``X = num_C(jω)``, ``Y = den_C(jω)`` (monic denominator) and complex per-row coefficients.
For the loop L = P·C·H (H the sensor in the feedback path, 1 without one; D = Y + P·H·X):

=========================  ==============  =========
spec                       N               w
=========================  ==============  =========
|T| <= μ                   P·H·X           μ
|S| <= W                   Y               W
|P·S| <= W                 P·Y             W
|C·S| <= W                 X               W
|F·C·S| <= W               F·X             W         (reference_effort; F fixed or 1)
|(a + b·C)/(c + d·C)| <= W b·X + a·Y       W         (general; D = d·X + c·Y)
T_L <= |F·P·C·S| <= T_U    F·P·X           T_U, T_L  (F fixed; upper and lower rows)
spread |T_i|/|T_j|         D_j (N of j)    R·|P_j|/|P_i| with D = D_i   (pairs, F free)
|L − c| >= r               Y               1/r       (D = P·H·X − c·Y; gain and phase margin)
|L| >= 1 (ω <= ω_min)      P·H·X           1         (lower row, D = Y; crossover min)
|L| <= 1 (ω >= ω_max)      P·H·X           1         (D = Y; crossover max)
|C·H·G_d·S| <= limit/κ     H·G_d·X         limit/κ   (disturbance_step, input: a surrogate)
|G_d·S| <= limit/κ         G_d·Y           limit/κ   (disturbance_step, output: a surrogate)
|W1·S| + |W2·T| <= 1       Y  and  P·H·X   α/|W1|, (1 − α)/|W2|   (robust_performance;
                                                     two rows, share α from the iterate)
=========================  ==============  =========

The robust-performance sum is not one row: :func:`robust_performance_rows` splits it with a
per-(plant, frequency) share α, ``|W1·S| <= α`` and ``|W2·T| <= 1 − α``, which together imply
the sum's bound for any α in [0, 1] (a sufficient condition; only the checker certifies).
α is the iterate's own split, so at the iterate both rows have the sum's excess.

Gain and phase margins exclude a region of the Nichols chart, the cross through the critical
point that the two margins define: the segment ``∠L = −180°``, ``1/g <= |L| <= g`` and the arc
``|L| = 1``, ``|∠L + 180°| <= φ``.  A loop that avoids it at every frequency has the margins
(given closed-loop stability).  It has no interior, so the rows exclude a chain of small disks
covering it (:func:`margin_disks`): each disk ``|L − c| < r`` is one row, and the disks at
the ends pass through the margins' end points, so a crossing exactly at the required margin
meets the rows.

The same table represents the ESO outer loop (:func:`eso_loop_rows`): with ``C_o = X/Y``,
``C_total = H1'·(F_o·C_o + H2)`` and ``L = P·C_total``, every closed-loop function is
``(n_x·X + n_y·Y)/(d_x·X + d_y·Y)`` with ``d_x = P·H1'·F_o``, ``d_y = 1 + P·H1'·H2`` and

=========================  ====================================
spec                       N
=========================  ====================================
|T| <= μ                   P·H1'·F_o·X + P·H1'·H2·Y
|S| <= W                   Y
|P·S| <= W                 P·Y
|C_total·S| <= W           H1'·F_o·X + H1'·H2·Y   (noise → command)
|F·H1'·F_o·C_o·S| <= W     F·H1'·F_o·X           (reference → command)
T_L <= |r → y| <= T_U      F·P·H1'·F_o·X
=========================  ====================================

so stage (iii) of the ESO synthesis evaluates the same rows (eq. 3.18/3.19).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..specs import KINDS, LoopMap, Spec

__all__ = [
    "Rows",
    "loop_rows",
    "eso_loop_rows",
    "spec_rows",
    "tracking_rows",
    "spread_rows",
    "concat_rows",
    "margin_rows",
    "margin_disks",
    "MARGIN_TUBE",
    "member_disk_rows",
    "worst_disk_direction",
    "robust_performance_rows",
    "disturbance_step_rows",
    "evaluate_rows",
    "excess_db",
    "relative_margin_db",
    "LOOP_KINDS",
]

_LOOP_MAPS = (LoopMap.T, LoopMap.S, LoopMap.PS, LoopMap.CS, LoopMap.FCS, LoopMap.GENERAL)
LOOP_KINDS = tuple(
    k.value
    for k, info in KINDS.items()
    if info.family == "loop" and info.side == "upper" and info.map in _LOOP_MAPS
)
"""Upper-bound kinds built by :func:`loop_rows`: those bounding one map of the loop's table
above (``reference_effort`` needs the prefilter)."""


@dataclass(frozen=True)
class Rows:
    """A table of constraints (S1); all arrays have one entry per row.

    Attributes
    ----------
    freq : ndarray of int
        Index of the row's frequency in the frequency vector it was built on.
    nx, ny, dx, dy : ndarray of complex
        Coefficients of N and D.
    bound : ndarray of float
        ``w`` (already tightened by the design margin).
    lower : ndarray of bool
        True for ``|N| >= w·|D|``.
    spec : ndarray of int
        Index of the spec in the problem's list.
    plant : ndarray of int
        Plant index (for spread pairs: the plant in D).
    """

    freq: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    bound: np.ndarray
    lower: np.ndarray
    spec: np.ndarray
    plant: np.ndarray

    @property
    def size(self) -> int:
        return int(self.freq.size)

    def select(self, mask: np.ndarray) -> Rows:
        return Rows(*(getattr(self, f)[mask] for f in _FIELDS))


_FIELDS = ("freq", "nx", "ny", "dx", "dy", "bound", "lower", "spec", "plant")


def _empty() -> Rows:
    z = np.zeros(0)
    return Rows(
        z.astype(int),
        z.astype(complex),
        z.astype(complex),
        z.astype(complex),
        z.astype(complex),
        z,
        z.astype(bool),
        z.astype(int),
        z.astype(int),
    )


def concat_rows(parts: Sequence[Rows]) -> Rows:
    """Stack several row tables (built on the same frequency vector)."""
    parts = [p for p in parts if p.size]
    if not parts:
        return _empty()
    return Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))


def loop_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    *,
    margin_db: float = 0.0,
    members: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
    prefilter: np.ndarray | None = None,
) -> Rows:
    """Rows of an upper-bound loop spec (table above) on templates ``P`` (n_plants, n_freq).

    ``members`` gives the model of every template row; it is needed (only) for per-member
    bounds, where row ``i`` is bounded by its own model's weight.  ``sensor`` is H(jω) on
    ``omega`` (None: H = 1); ``prefilter`` is F(jω), needed by ``reference_effort``.
    """
    mask = spec.in_band(omega)
    if not mask.any():
        return _empty()
    n_p = P.shape[0]
    k = np.flatnonzero(mask)
    Pk = P[:, k]
    ones = np.ones_like(Pk)
    zeros = np.zeros_like(Pk)
    PH = Pk if sensor is None else Pk * np.asarray(sensor)[None, k]
    dx, dy = PH, ones
    loop_map = spec.info.map
    if loop_map is LoopMap.GENERAL:
        a, b, c, d = spec.general_coefficients(
            Pk, None if sensor is None else np.asarray(sensor)[k], omega[k]
        )
        nx, ny, dx, dy = b, a, d, c
    elif loop_map is LoopMap.FCS:
        if prefilter is None:
            raise ValueError("reference_effort rows need the prefilter response")
        nx, ny = np.broadcast_to(np.asarray(prefilter)[None, k], Pk.shape), zeros
    else:
        assert loop_map is not None  # the callers pass specs of a single closed-loop map
        nx, ny = {
            LoopMap.T: (PH, zeros),
            LoopMap.S: (zeros, ones),
            LoopMap.PS: (zeros, Pk),
            LoopMap.CS: (ones, zeros),
        }[loop_map]
    assert spec.bound is not None  # these kinds have a bound (the loader's check)
    w = np.broadcast_to(spec.bound.magnitude_for(omega[k], members), Pk.shape)
    w = w * 10 ** (-margin_db / 20)
    plant = np.broadcast_to(np.arange(n_p)[:, None], Pk.shape)
    freq = np.broadcast_to(k[None, :], Pk.shape)
    return Rows(
        freq.ravel().copy(),
        np.asarray(nx, complex).ravel().copy(),
        np.asarray(ny, complex).ravel().copy(),
        np.asarray(dx, complex).ravel().copy(),
        np.asarray(dy, complex).ravel().copy(),
        w.ravel().copy(),
        np.zeros(Pk.size, dtype=bool),
        np.full(Pk.size, spec_index),
        plant.ravel().copy(),
    )


def _table(k: np.ndarray, nx, ny, dx, dy, w, lower: bool, spec_index: int) -> Rows:
    """Rows on plants × the frequency indices ``k`` from (n_plants, k.size) coefficients."""
    shape = np.broadcast_shapes(*(np.shape(a) for a in (nx, ny, dx, dy, w)))
    fx, fy, gx, gy = (
        np.broadcast_to(np.asarray(a, complex), shape).ravel().copy() for a in (nx, ny, dx, dy)
    )
    return Rows(
        np.broadcast_to(k[None, :], shape).ravel().copy(),
        fx,
        fy,
        gx,
        gy,
        np.broadcast_to(np.asarray(w, float), shape).ravel().copy(),
        np.full(fx.size, lower),
        np.full(fx.size, spec_index),
        np.broadcast_to(np.arange(shape[0])[:, None], shape).ravel().copy(),
    )


def eso_loop_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    h1p: np.ndarray,
    h1ph2: np.ndarray,
    fo: np.ndarray,
    prefilter: np.ndarray | None = None,
    *,
    margin_db: float = 0.0,
    members: np.ndarray | None = None,
) -> Rows | None:
    """Rows of one outer-loop spec of an ESO design (table of the module docstring).

    ``h1p``, ``h1ph2`` and ``fo`` are H1'(jω), H1'H2(jω) and F_o(jω) on ``omega`` (eq. 3.9),
    ``prefilter`` F(jω) (None: F = 1).  Tracking rows get the band-relative margin
    (:func:`relative_margin_db`); ``disturbance_rms`` and ``general`` have no rows (None).
    """
    mask = spec.in_band(omega)
    if not mask.any():
        return _empty()
    k = np.flatnonzero(mask)
    Pk = np.asarray(P)[:, k]
    g = h1p[k] * fo[k]  # H1'·F_o: C_o's path to the command
    F = np.ones(k.size, complex) if prefilter is None else np.asarray(prefilter)[k]
    dx, dy = Pk * g[None, :], 1.0 + Pk * h1ph2[None, k]
    zero = np.zeros_like(Pk)
    loop_map = spec.info.map
    if loop_map is LoopMap.FPCS and spec.form == "bounds":
        parts = []
        rel = (
            relative_margin_db(
                spec.upper.magnitude(omega[k]) / spec.lower.magnitude(omega[k]), margin_db
            )
            if spec.lower is not None and spec.upper is not None
            else np.full(k.size, margin_db)
        )
        for weight, low in ((spec.upper, False), (spec.lower, True)):
            if weight is not None:
                w = weight.magnitude(omega[k]) * 10 ** ((rel if low else -rel) / 20)
                parts.append(_table(k, F[None, :] * dx, zero, dx, dy, w[None, :], low, spec_index))
        return concat_rows(parts)
    table = {
        LoopMap.T: (dx, Pk * h1ph2[None, k]),
        LoopMap.S: (zero, 1.0 + zero),
        LoopMap.PS: (zero, Pk),
        LoopMap.CS: (g[None, :] + zero, h1ph2[None, k] + zero),
        LoopMap.FCS: ((F * g)[None, :] + zero, zero),
    }
    if loop_map not in table:
        return None
    nx, ny = table[loop_map]
    assert spec.bound is not None  # these kinds have a bound (the loader's check)
    w = spec.bound.magnitude_for(omega[k], members) * 10 ** (-margin_db / 20)
    return _table(k, nx, ny, dx, dy, np.broadcast_to(w, Pk.shape), False, spec_index)


MARGIN_TUBE = 0.05
"""Radius of the disks covering a margin's segment and arc, relative to ``|L|`` (0.43 dB,
2.9° on the Nichols chart): the rows keep the loop that far from the cross, except at its end
points, which the end disks pass through."""


def margin_disks(spec: Spec, tube: float = MARGIN_TUBE) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii of disks whose union covers the part of the Nichols cross that a
    ``gain_margin`` or ``phase_margin`` spec excludes.

    ``gain_margin`` (factor ``g``): the segment ``[−g, −1/g]`` of the negative real axis, by
    disks centred on it with radius ``tube·|c|`` (log-spaced, equal on the Nichols chart).
    ``phase_margin`` (``φ``): the arc ``e^{jθ}``, ``|θ − π| <= φ``, by disks of radius
    ``tube`` centred on it.  Consecutive disks overlap (their centres are at most ``tube``
    apart in ``ln|L|`` or angle), so every point of the segment or arc but its two end points
    lies inside some disk, and the outermost disks pass through the end points: ``L`` outside
    every disk at a frequency is not on the segment (arc) there.

    Returns
    -------
    centers : ndarray of complex
    radii : ndarray of float
    """
    if spec.kind == "gain_margin":
        assert spec.value is not None  # a margin spec has its value (the loader's check)
        g = float(spec.value)
        a, b = math.log(1.0 / (g * (1.0 - tube))), math.log(g / (1.0 + tube))
        if b <= a:
            # the segment is shorter than two disks: one disk with both ends on its boundary
            return np.array([-(g + 1.0 / g) / 2 + 0j]), np.array([(g - 1.0 / g) / 2])
        x = np.linspace(a, b, int(math.ceil((b - a) / tube)) + 1)
        return -np.exp(x) + 0j, tube * np.exp(x)
    if spec.kind == "phase_margin":
        assert spec.value is not None  # a margin spec has its value (the loader's check)
        phi = math.radians(float(spec.value))
        delta = 2.0 * math.asin(tube / 2.0)  # the angle whose chord is the radius
        if phi <= delta:
            return np.array([-1.0 + 0j]), np.array([2.0 * math.sin(phi / 2.0)])
        n = int(math.ceil(2.0 * (phi - delta) / delta)) + 1
        theta = np.linspace(math.pi - phi + delta, math.pi + phi - delta, n)
        return np.exp(1j * theta), np.full(n, tube)
    raise ValueError(f"{spec.kind} excludes no region of the Nichols chart")


def margin_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    *,
    margin_db: float = 0.0,
    members: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
) -> Rows:
    """Rows of a ``gain_margin``, ``phase_margin`` or ``crossover`` spec on templates ``P``.

    Margins: at every frequency and plant, ``|L − c| >= r`` for every disk of
    :func:`margin_disks` (``L = P·H·X/Y``), written ``|Y| <= (1/r)·|P·H·X − c·Y|``.
    Crossover: ``|L| >= 1`` (``|P·H·X| >= |Y|``) at the frequencies up to the member's lower
    bound and ``|L| <= 1`` from its upper bound on (``members`` maps the rows of ``P`` to the
    models of a per-model list).  A design meeting the rows at every frequency meets the spec;
    the checker verifies it exactly on its own grid.
    """
    k = np.arange(omega.size)
    PH = P if sensor is None else P * np.asarray(sensor)[None, :]
    n_p = P.shape[0]
    zeros = np.zeros_like(PH)
    if spec.kind == "crossover":
        assert spec.crossover is not None  # a crossover spec has its bounds
        lo, hi = spec.crossover.for_members(members, n_p)
        parts = []
        for low, mask, w in (
            (True, omega[None, :] <= lo[:, None], 10 ** (margin_db / 20)),
            (False, omega[None, :] >= hi[:, None], 10 ** (-margin_db / 20)),
        ):
            if not mask.any():
                continue
            t = _table(k, PH, zeros, zeros, zeros + 1.0, np.full(PH.shape, w), low, spec_index)
            parts.append(t.select(mask.ravel()))
        return concat_rows(parts)
    centers, radii = margin_disks(spec)
    scale = 10 ** (-margin_db / 20)
    parts = [
        _table(
            k, zeros, zeros + 1.0, PH, zeros - c, np.full(PH.shape, scale / r), False, spec_index
        )
        for c, r in zip(centers, radii, strict=True)
    ]
    return concat_rows(parts)


def disturbance_step_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    *,
    margin_db: float = 0.0,
    sensor: np.ndarray | None = None,
) -> Rows:
    """Surrogate rows of a ``disturbance_step`` spec: ``|C·H·G_d·S| <= limit/κ`` (input) or
    ``|G_d·S| <= limit/κ`` (output) at every frequency and plant.

    A time-domain peak is no row (S1); the H∞ norm of the map is its frequency-domain reading
    (for ``|d(jω)| <= 1``), neither necessary nor sufficient for the step peak
    (:mod:`qftsynth.timespecs`).  The rows guide the search; the checker simulates the loop,
    and the exchange raises κ when the simulated peak exceeds the limit (:mod:`.driver`).
    They are therefore not used by the proofs and lower bounds, which need necessary rows.
    """
    step = spec.disturbance_step
    assert step is not None  # a disturbance_step spec has its step
    k = np.arange(omega.size)
    gd = step.disturbance.frequency_response(omega)
    PH = P if sensor is None else P * np.asarray(sensor)[None, :]
    zeros = np.zeros_like(PH)
    h = np.ones(omega.size, complex) if sensor is None else np.asarray(sensor)
    if step.signal == "input":
        nx, ny = zeros + (h * gd)[None, :], zeros
    else:
        nx, ny = zeros, zeros + gd[None, :]
    w = np.full(PH.shape, step.surrogate * 10 ** (-margin_db / 20))
    return _table(k, nx, ny, PH, zeros + 1.0, w, False, spec_index)


def spec_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    *,
    margin_db: float = 0.0,
    members: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
    prefilter: np.ndarray | None = None,
) -> Rows | None:
    """The rows of one spec that do not depend on the iterate, or None where there are none.

    ``prefilter`` is F(jω) when it is known (fixed, or 1 for a problem without one) and None
    while synthesis leaves it free: tracking then takes the spread form (:func:`spread_rows`,
    built per iterate) and ``reference_effort`` bounds |F| in the prefilter stage instead.
    """
    if spec.is_margin:
        return margin_rows(
            spec, spec_index, P, omega, margin_db=margin_db, members=members, sensor=sensor
        )
    if spec.is_time_domain:
        return disturbance_step_rows(spec, spec_index, P, omega, margin_db=margin_db, sensor=sensor)
    if spec.info.prefilter and prefilter is None:
        # F free: tracking takes the spread rows, reference_effort the prefilter stage
        return None
    if spec.kind in LOOP_KINDS:
        return loop_rows(
            spec,
            spec_index,
            P,
            omega,
            margin_db=margin_db,
            members=members,
            sensor=sensor,
            prefilter=prefilter,
        )
    if spec.kind == "tracking" and spec.form == "bounds" and prefilter is not None:
        return tracking_rows(
            spec, spec_index, P, omega, prefilter, margin_db=margin_db, sensor=sensor
        )
    return None


def tracking_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    F: np.ndarray,
    *,
    margin_db: float = 0.0,
    sensor: np.ndarray | None = None,
) -> Rows:
    """Upper and lower tracking rows ``T_L <= |F·P·X/D| <= T_U`` with the prefilter fixed
    (``D = Y + P·H·X``, ``sensor`` = H(jω) or None).  A two-sided band gets the band-relative
    margin (:func:`relative_margin_db`), as the spread rows do."""
    mask = spec.in_band(omega)
    if not mask.any():
        return _empty()
    k = np.flatnonzero(mask)
    Pk = P[:, k]
    FP = F[None, k] * Pk
    PH = Pk if sensor is None else Pk * np.asarray(sensor)[None, k]
    # both bounds tend to 1 as ω → 0 in the usual tracking band: a fixed dB margin on each side
    # would leave no |F·T| between them there, whatever the controller
    rel = (
        relative_margin_db(
            spec.upper.magnitude(omega[k]) / spec.lower.magnitude(omega[k]), margin_db
        )
        if spec.lower is not None and spec.upper is not None
        else np.full(k.size, margin_db)
    )
    parts = []
    for weight, low in ((spec.upper, False), (spec.lower, True)):
        if weight is None:
            continue
        w = np.broadcast_to(weight.magnitude(omega[k])[None, :], Pk.shape)
        w = w * 10 ** ((rel if low else -rel)[None, :] / 20)
        parts.append(
            Rows(
                np.broadcast_to(k[None, :], Pk.shape).ravel().copy(),
                FP.ravel().copy(),
                np.zeros(Pk.size, complex),
                PH.ravel().copy(),
                np.ones(Pk.size, complex),
                w.ravel().copy(),
                np.full(Pk.size, low),
                np.full(Pk.size, spec_index),
                np.broadcast_to(np.arange(Pk.shape[0])[:, None], Pk.shape).ravel().copy(),
            )
        )
    return concat_rows(parts)


def spread_ratio(
    spec: Spec, omega: np.ndarray, *, margin_db: float = 0.0
) -> tuple[np.ndarray, np.ndarray] | None:
    """The band of a tracking spec's spread condition on ``omega``: the indices ``k`` of the
    frequencies in its band and the allowed spread ``R = |T_U|/|T_L|`` there, tightened by
    the band-relative margin (:func:`relative_margin_db`); None without a band or without
    both bounds.  It does not depend on the controller, so a row builder computes it once."""
    mask = spec.in_band(omega)
    if not mask.any() or spec.lower is None or spec.upper is None:
        return None
    k = np.flatnonzero(mask)
    R = spec.upper.magnitude(omega[k]) / spec.lower.magnitude(omega[k])
    return k, R * 10 ** (-relative_margin_db(R, margin_db) / 20)


def spread_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    T_current: np.ndarray,
    *,
    extremes: int = 3,
    margin_db: float = 0.0,
    sensor: np.ndarray | None = None,
    ratio: tuple[np.ndarray, np.ndarray] | None = None,
) -> Rows:
    """Pair rows ``|T_i| <= R·|T_j|`` for the ``extremes`` largest i and smallest j of |T|.

    ``R = |T_U|/|T_L|``; since ``T = P·X/D``, the pair reads ``|P_i|·|D_j| <= R·|P_j|·|D_i|``,
    i.e. ``N = D_j`` and ``D = D_i`` with ``w = R·|P_j|/|P_i|`` (X cancels, so the prefilter
    is free).  The extreme plants are chosen at the current iterate ``T_current``.  With a
    sensor (``sensor`` = H(jω)), ``T = P·X/(Y + P·H·X)`` and the D coefficients are ``P·H``.
    ``ratio`` is :func:`spread_ratio` of the spec when the caller has it already.
    """
    if ratio is None:
        ratio = spread_ratio(spec, omega, margin_db=margin_db)
        if ratio is None:
            return _empty()
    k, R = ratio
    mag = np.abs(T_current[:, k])
    e = min(extremes, mag.shape[0])
    order = np.argsort(mag, axis=0, kind="stable")
    lo_idx, hi_idx = order[:e], order[-e:]
    cols = np.arange(k.size)
    i = np.repeat(hi_idx[:, None, :], e, axis=1).reshape(-1, k.size)  # big |T| plant (in D)
    j = np.repeat(lo_idx[None, :, :], e, axis=0).reshape(-1, k.size)  # small |T| plant (in N)
    Pi = P[i, k[cols][None, :]]
    Pj = P[j, k[cols][None, :]]
    w = R[None, :] * np.abs(Pj) / np.abs(Pi)
    n = Pi.size
    h = 1.0 if sensor is None else np.asarray(sensor)[None, k]
    return Rows(
        np.broadcast_to(k[None, :], Pi.shape).ravel().copy(),
        (Pj * h).ravel().copy(),
        np.ones(n, complex),
        (Pi * h).ravel().copy(),
        np.ones(n, complex),
        w.ravel().copy(),
        np.zeros(n, dtype=bool),
        np.full(n, spec_index),
        i.ravel().copy(),
    )


def member_disk_rows(
    parts: Sequence[tuple[Rows, Rows]], centers: np.ndarray, radius: np.ndarray
) -> Callable[[np.ndarray, np.ndarray], Rows]:
    """Rows at the worst plant of every member's disk, for the current controller.

    Every row coefficient is affine in the plant response P, so a row table built on the
    templates ``P = 0`` and ``P = 1`` (the pairs in ``parts``, same specs, same order) gives
    ``N(P) = N0 + N1·P`` and ``D(P) = D0 + D1·P`` for each row.  The ratio ``N/D`` is a Möbius
    map of P: the disk ``|P − c| ≤ r`` of the row's member maps onto a disk, whose point of
    largest modulus (upper rows) or smallest (lower rows) is known in closed form.  Its
    preimage ``P*`` is the worst plant of the disk; the returned builder gives, for controller
    responses ``(X, Y)``, the rows written at ``P*``, which hold iff the row holds on the whole
    disk.  ``centers``/``radius`` are (n_plants, n_freq) on the frequency vector of the rows.
    """
    zero = concat_rows([a for a, _ in parts])
    one = concat_rows([b for _, b in parts])
    if not zero.size:
        return lambda X, Y: zero
    c = centers[zero.plant, zero.freq]
    r = radius[zero.plant, zero.freq]
    d_nx, d_ny = one.nx - zero.nx, one.ny - zero.ny
    d_dx, d_dy = one.dx - zero.dx, one.dy - zero.dy

    def build(X: np.ndarray, Y: np.ndarray) -> Rows:
        x, y = X[zero.freq], Y[zero.freq]
        n0, n1 = zero.nx * x + zero.ny * y, d_nx * x + d_ny * y
        d0, d1 = zero.dx * x + zero.dy * y, d_dx * x + d_dy * y
        u = worst_disk_direction(n0 + n1 * c, n1 * r, d0 + d1 * c, d1 * r, zero.lower)
        P = c + r * u
        return Rows(
            zero.freq,
            zero.nx + d_nx * P,
            zero.ny + d_ny * P,
            zero.dx + d_dx * P,
            zero.dy + d_dy * P,
            zero.bound,
            zero.lower,
            zero.spec,
            zero.plant,
        )

    return build


def worst_disk_direction(
    B: np.ndarray, A: np.ndarray, E: np.ndarray, C: np.ndarray, lower: np.ndarray
) -> np.ndarray:
    """The ``u`` (``|u| <= 1``) of largest (or, where ``lower``, smallest)
    ``|(A·u + B)/(C·u + E)|``.

    With ``|E| > |C|`` the unit disk maps onto the disk of centre
    ``(B·Ē − A·C̄)/(|E|² − |C|²)`` and radius ``|A·E − B·C|/(|E|² − |C|²)``; its extreme point
    along the centre's direction is mapped back by ``u = (B − q·E)/(q·C − A)``.  Otherwise
    the pole lies in the disk (the ratio is unbounded there): the boundary point nearest the
    pole is returned, where the row is most violated.
    """
    with np.errstate(all="ignore"):
        den = np.abs(E) ** 2 - np.abs(C) ** 2
        cen = (B * np.conj(E) - A * np.conj(C)) / den
        rad = np.abs(A * E - B * C) / den
        mod = np.abs(cen)
        unit = np.where(mod > 0, cen / np.where(mod > 0, mod, 1), 1.0)
        q = np.where(lower, np.where(mod > rad, cen - rad * unit, 0.0), cen + rad * unit)
        u = (B - q * E) / (q * C - A)
        pole = np.where(C != 0, -E / np.where(C != 0, C, 1), 1.0)
        toward = pole / np.where(np.abs(pole) > 0, np.abs(pole), 1.0)
        u = np.where(den > 0, u, toward)
        # a map constant in P (A = C = 0 up to round-off): any point will do
        u = np.where(np.isfinite(u), u, 1.0)
        mag = np.abs(u)
        return np.where(mag > 1, u / np.where(mag > 0, mag, 1), u)


RP_SHARE_MIN = 1e-3
"""Smallest share α (or 1 − α) of a robust-performance row pair: a term that vanishes at the
iterate keeps a little room, so the other row is not tightened to nothing (costs at most
0.009 dB of conservatism)."""


def robust_performance_rows(
    spec: Spec,
    spec_index: int,
    P: np.ndarray,
    omega: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    *,
    radius: np.ndarray | None = None,
    margin_db: float = 0.0,
    members: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
) -> Rows:
    """Rows of ``|W1·S| + |W2·T| <= 1`` at the iterate ``(X, Y)``: the sum split by a share α.

    For every plant ``P`` (n_plants, n_freq) and frequency of the band, two rows (S1)::

        |Y|      <= (α/|W1|)·|Y + P·H·X|        (|W1·S| <= α)
        |P·H·X|  <= ((1 − α)/|W2|)·|Y + P·H·X|  (|W2·T| <= 1 − α)

    Meeting both implies the sum's bound whatever α in [0, 1]: the rows are a sufficient,
    SOC-representable condition.  α = a/(a + b) with ``a = |W1·S|``, ``b = |W2·T|`` at the
    iterate (clipped to [:data:`RP_SHARE_MIN`, 1 − :data:`RP_SHARE_MIN`]), so both rows have
    the excess ``20·log10(a + b)`` there: the convex step sees the sum's own excess.

    With ``radius`` (n_plants, n_freq), ``P`` are the centres of disks ``|P' − P| <= radius``
    and each row is written at the worst plant of its disk for the iterate
    (:func:`worst_disk_direction`, as :func:`member_disk_rows`), ``a`` and ``b`` being each
    term's maximum over the disk; meeting both rows at every plant of the disk still implies
    the sum's bound there (the sum of the two maxima bounds the maximum of the sum).  A disk
    that holds the plant closing the loop on ``1 + L = 0`` at the iterate gets both rows at
    that plant (``D = 0``: violated there), not at a boundary point where they could hold.
    """
    mask = spec.in_band(omega)
    if not mask.any():
        return _empty()
    k = np.flatnonzero(mask)
    Pk = np.asarray(P)[:, k]
    h = np.ones(k.size, complex) if sensor is None else np.asarray(sensor)[k]
    x, y = (np.asarray(X)[k] * h)[None, :], np.asarray(Y)[k][None, :]
    shape = Pk.shape
    assert spec.w1 is not None and spec.w2 is not None  # robust_performance has both
    w1 = np.broadcast_to(spec.w1.magnitude_for(omega[k], members), shape)
    w2 = np.broadcast_to(spec.w2.magnitude_for(omega[k], members), shape)
    zero = np.zeros(shape, complex)
    y = np.broadcast_to(y, shape)
    hx = np.broadcast_to(x, shape)
    if radius is None:
        P1 = P2 = Pk
    else:
        r = np.asarray(radius)[:, k]
        no = np.zeros(shape, bool)
        # term 1: N = Y (constant in P), D = Y + H·X·P; term 2: N = H·X·P
        P1 = Pk + r * worst_disk_direction(y, zero, y + hx * Pk, hx * r, no)
        P2 = Pk + r * worst_disk_direction(hx * Pk, hx * r, y + hx * Pk, hx * r, no)
        # a disk holding the plant that closes the loop on 1 + L = 0: the rows are written
        # at that plant (D = 0, violated at the iterate), not at a boundary point where they
        # could hold
        with np.errstate(all="ignore"):
            pole = np.where(hx != 0, -y / np.where(hx != 0, hx, 1), np.inf)
        inside = np.abs(pole - Pk) <= r
        P1, P2 = np.where(inside, pole, P1), np.where(inside, pole, P2)
    with np.errstate(all="ignore"):
        a = w1 * np.abs(y) / np.abs(y + hx * P1)
        b = w2 * np.abs(hx * P2) / np.abs(y + hx * P2)
        alpha = np.clip(a / (a + b), RP_SHARE_MIN, 1.0 - RP_SHARE_MIN)
    alpha = np.where(np.isfinite(alpha), alpha, 0.5)
    scale = 10 ** (-margin_db / 20)
    hk = np.broadcast_to(h[None, :], shape)
    with np.errstate(divide="ignore"):
        b1 = np.minimum(scale * alpha / np.maximum(w1, 1e-300), 1e300)
        b2 = np.minimum(scale * (1.0 - alpha) / np.maximum(w2, 1e-300), 1e300)
    ones = np.ones(shape, complex)
    return concat_rows(
        [
            _table(k, zero, ones, hk * P1, ones, b1, False, spec_index),
            _table(k, hk * P2, zero, hk * P2, ones, b2, False, spec_index),
        ]
    )


def relative_margin_db(ratio: np.ndarray, margin_db: float) -> np.ndarray:
    """Design margin for a band of width ``20·log10(ratio)`` dB: at most a quarter of it.

    Tracking bands close as ω → 0 (both bounds tend to 1); a fixed dB margin would make them
    infeasible there.
    """
    # 0/0 (both bounds zero at a frequency) leaves no band: no margin there, not NaN rows
    width = 20 * np.log10(np.maximum(np.nan_to_num(np.asarray(ratio, float), nan=1.0), 1.0))
    return np.minimum(margin_db, 0.25 * width)


def evaluate_rows(rows: Rows, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) of every row for controller responses ``X``, ``Y`` on the frequency vector."""
    x, y = X[rows.freq], Y[rows.freq]
    return rows.nx * x + rows.ny * y, rows.dx * x + rows.dy * y


def excess_db(rows: Rows, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Excess of every row in dB (<= 0 met), from (S1)."""
    N, D = evaluate_rows(rows, X, Y)
    return row_excess_db(N, D, rows.bound, rows.lower)


def row_excess_db(
    N: np.ndarray, D: np.ndarray, bound: np.ndarray, lower: np.ndarray | bool
) -> np.ndarray:
    """:func:`excess_db` of rows whose N and D are evaluated already (any broadcastable
    shapes: the gain scan evaluates many gains at once)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = 20 * (np.log10(np.abs(N) + 1e-300) - np.log10(bound * np.abs(D) + 1e-300))
    r = np.where(lower, -r, r)
    return np.where(np.isfinite(r), r, np.inf)


def max_row_excess_db(
    N: np.ndarray, D: np.ndarray, bound: np.ndarray, lower: np.ndarray | bool
) -> np.ndarray:
    """``row_excess_db(N, D, bound, lower).max(axis=1)``, to rounding: the largest ratio of
    each row of the last axis, then one logarithm per row instead of two per entry (the cost
    of the gain scan, which needs only the worst excess of each gain)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = np.abs(N) + 1e-300
        b = bound * np.abs(D) + 1e-300
        q = np.where(lower, b / a, a / b)
        # a non-finite excess counts as +inf, as in row_excess_db
        q = np.where(np.isfinite(a) & np.isfinite(b) & ~np.isnan(q), q, np.inf)
        return 20 * np.log10(q.max(axis=1))


@dataclass(frozen=True)
class Evaluation:
    """A controller on a design set: its responses, the constraint rows built for them and
    every row's excess (dB, ≤ 0 met)."""

    X: np.ndarray
    Y: np.ndarray
    rows: Rows
    excess: np.ndarray

    @property
    def worst(self) -> float:
        """The largest excess (−inf without rows)."""
        return float(np.max(self.excess)) if self.excess.size else -math.inf


def evaluate_controller(rows_fn, num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> Evaluation:
    """Coefficients → responses ``X = num(jω)``, ``Y = den(jω)`` → rows (``rows_fn``) →
    excess: the one evaluation every stage, diagnosis and pre-check shares."""
    s = 1j * np.asarray(omega)
    X, Y = np.polyval(num, s), np.polyval(den, s)
    rows = rows_fn(X, Y)
    return Evaluation(X, Y, rows, excess_db(rows, X, Y))
