"""The rows (S1) of a problem's specs on a design set, as functions of the controller.

:func:`make_row_builder` makes the :class:`RowBuilder` every controller stage evaluates; the
design sample's template outline (:func:`design_outline`) keeps the rows of the plants that
can bind, and :func:`gain_scan` evaluates a gain line of controllers at once.  A disk set's
robust stability has rows of its own (:func:`disk_robustness_rows`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..design import Design
from ..problem import Problem
from .designset import DesignSet, plant_representatives
from .formulation import (
    Rows,
    concat_rows,
    excess_db,
    max_row_excess_db,
    member_disk_rows,
    robust_performance_rows,
    spec_rows,
    spread_ratio,
    spread_rows,
)
from .outline import MIN_MEMBERS, template_outline

__all__ = [
    "RowBuilder",
    "make_row_builder",
    "gain_scan",
    "design_outline",
    "disk_robustness_rows",
    "disk_robustness_peaks",
    "spec_label",
]


def disk_robustness_rows(problem: Problem, omega: np.ndarray, *, margin_db: float) -> Rows:
    """Robust stability of a disk set as rows on the nominal plant ``P0`` (index 0).

    A controller that stabilises ``P0`` stabilises every member of the disk
    ``P0·(1 + W·Δ)`` (``|Δ| <= 1``) exactly when ``|W·T0| < 1`` at every frequency, and of
    ``P0 + W·Δ`` when ``|W·C·S0| < 1`` — the small-gain condition the checker verifies.  As
    rows (S1): ``|P0·X| <= |Y + P0·X|/|W|`` resp. ``|X| <= |Y + P0·X|/|W|``.  The spec index
    of these rows is ``len(problem.specs)`` (see :func:`spec_label`).
    """
    disk = problem.plant.disk()
    if disk is None:
        return concat_rows([])
    p0, weight, mode = disk
    s = 1j * omega
    P0 = problem.plant.response(omega, np.array([0]))[0]
    W = np.abs(np.polyval(weight.num, s) / np.polyval(weight.den, s))
    n = omega.size
    ones, zeros = np.ones(n, complex), np.zeros(n, complex)
    nx = P0 if mode == "multiplicative" else ones
    with np.errstate(divide="ignore"):
        bound = np.where(W > 0, 1.0 / W, 1e300) * 10 ** (-margin_db / 20)
    return Rows(
        np.arange(n),
        nx.copy(),
        zeros,
        P0.copy(),
        ones,
        bound,
        np.zeros(n, bool),
        np.full(n, len(problem.specs)),
        np.zeros(n, int),
    )


def spec_label(problem: Problem, j: int) -> str:
    """Name of spec ``j`` of the synthesis rows (``len(specs)``: a disk's robust stability)."""
    if j == len(problem.specs):
        mode = problem.plant.disk()[2] if problem.plant.disk() else "multiplicative"
        return (
            "robust stability of the disk |W·T0| < 1"
            if mode == "multiplicative"
            else "robust stability of the disk |W·C·S0| < 1"
        )
    if 0 <= j < len(problem.specs):
        s = problem.specs[j]
        if s.is_time_domain:
            # its rows are not the spec but a frequency-domain surrogate (.timedomain)
            assert s.disturbance_step is not None  # a time-domain spec carries its step
            map_ = "|C·H·G_d·S|" if s.disturbance_step.signal == "input" else "|G_d·S|"
            return (
                f"the surrogate {map_} ≤ limit/κ (κ = {s.disturbance_step.safety:.4g}) "
                f"of {s.name or f'{s.kind}[{j}]'}"
            )
        return s.name or f"{s.kind}[{j}]"
    return "?"


def disk_robustness_peaks(
    problem: Problem, design: Design, omega: np.ndarray, count: int = 4
) -> np.ndarray:
    """Frequencies of the largest local maxima of ``|W·T0|`` (or ``|W·C·S0|``) on ``omega``
    where they reach 1 − 0.5 dB: where the exchange must add rows."""
    rows = disk_robustness_rows(problem, omega, margin_db=0.0)
    if not rows.size:
        return np.zeros(0)
    X = design.controller.frequency_response(omega)
    e = excess_db(rows, X, np.ones(omega.size, complex))
    peaks = np.flatnonzero(
        (e >= np.r_[-np.inf, e[:-1]]) & (e >= np.r_[e[1:], -np.inf]) & (e > -0.5)
    )
    return omega[peaks[np.argsort(-e[peaks], kind="stable")][:count]]


@dataclass(frozen=True, eq=False)
class RowBuilder:
    """The rows (S1) of a problem's specs on a design set, as a function of the controller's
    responses ``X = num(jω)``, ``Y = den(jω)`` (:func:`make_row_builder` makes it).

    Most rows do not depend on the controller (``base``); a tracking spec's spread pairs pick
    their extreme plants at the iterate (:func:`~.formulation.spread_rows`), and a disk set's
    exact worst plant (``disks``) and robust-performance rows (``robust_performance``) are
    written at it.  ``margin_db``, ``prefilter`` and ``disk_worst`` are the settings it was
    made with, which a builder on another plant set repeats (the start screening's).
    """

    base: Rows
    margin_db: float
    prefilter: np.ndarray | None
    disk_worst: bool
    omega: np.ndarray
    #: H(jω) of a sensor in the feedback path (None: H = 1)
    sensor: np.ndarray | None = None
    #: the distinct design plants, their P·H and their indices in the design set (the spread
    #: pairs are chosen among them)
    plants: np.ndarray | None = None
    plants_h: np.ndarray | None = None
    plant_index: np.ndarray | None = None
    #: ``(spec index, spec, (k, R))`` of every tracking spec given as spread pairs
    #: (:func:`~.formulation.spread_ratio`)
    spreads: tuple = ()
    disks: Callable[[np.ndarray, np.ndarray], Rows] | None = None
    robust_performance: Callable[[np.ndarray, np.ndarray], Rows] | None = None

    def __call__(self, X: np.ndarray, Y: np.ndarray) -> Rows:
        if not self.spreads and self.disks is None and self.robust_performance is None:
            return self.base
        parts = [self.base]
        if self.spreads:
            assert self.plants is not None and self.plants_h is not None
            assert self.plant_index is not None  # set with the spreads (make_row_builder)
            with np.errstate(all="ignore"):
                T = self.plants * X[None, :] / (Y[None, :] + self.plants_h * X[None, :])
            parts += [
                _renumbered(
                    spread_rows(
                        s,
                        j,
                        self.plants,
                        self.omega,
                        T,
                        margin_db=self.margin_db,
                        sensor=self.sensor,
                        ratio=r,
                    ),
                    self.plant_index,
                )
                for j, s, r in self.spreads
            ]
        if self.disks is not None:
            parts.append(self.disks(X, Y))
        if self.robust_performance is not None:
            parts.append(self.robust_performance(X, Y))
        return concat_rows(parts)

    @property
    def scannable(self) -> bool:
        """Whether :meth:`scan` applies: no rows written at the iterate's worst plant."""
        return self.disks is None and self.robust_performance is None

    def scan(self, X: np.ndarray, Y: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The largest row excess (dB) for ``(λ·X, Y)``, for every λ of ``lam`` at once (only
        when :attr:`scannable`): the same values as ``excess_db(self(λX, Y), λX, Y).max()``."""
        worst = _static_scan(self.base, X, Y, lam)
        for _, _, (k, R) in self.spreads:
            assert self.plants is not None
            worst = np.maximum(worst, _spread_scan(self.plants, self.sensor, k, R, X, Y, lam))
        return worst


def make_row_builder(
    problem: Problem,
    ds: DesignSet,
    *,
    margin_db: float,
    prefilter: np.ndarray | None = None,
    specs=None,
    disk_worst: bool = False,
) -> RowBuilder:
    """Rows (S1) of every spec on the design set; tracking as spread pairs or with F fixed.

    With ``disk_worst`` a disk set's rows include, beside its boundary points, the worst plant
    of the whole disk for each iterate (exact, but rebuilt at every iterate: the exchange asks
    for it once the checker has rejected a design of the boundary points alone).
    """
    specs = problem.specs if specs is None else specs
    P, omega = ds.P, ds.omega
    H = problem.sensor_response(omega) if getattr(problem, "sensor", None) is not None else None
    # F as far as it is known: the fixed prefilter, 1 without one, None while it is free
    F_known = (
        prefilter
        if prefilter is not None or problem.prefilter is not None
        else np.ones(omega.size, complex)
    )
    static, spread, rp = [], [], []
    keep = design_outline(problem, ds)
    members = getattr(ds, "members", None)
    rep = plant_representatives(P, members)
    distinct = rep == np.arange(P.shape[0])
    if keep is not None and not distinct.all():
        # the rows of a repeated plant are formed on its first copy: where any copy is on
        # the outline (an added checker member always is), that copy's rows are kept
        keep = keep.copy()
        np.logical_or.at(keep, rep, keep)
    for j, spec in enumerate(specs):
        rows = spec_rows(
            spec,
            j,
            P,
            omega,
            margin_db=margin_db,
            members=members,
            sensor=H,
            prefilter=prefilter if spec.kind == "tracking" else F_known,
        )
        if rows is not None:
            if keep is not None and not getattr(spec.bound, "per_member", False):
                rows = rows.select(keep[rows.plant, rows.freq])
            static.append(rows.select(distinct[rows.plant]))
        elif spec.kind == "tracking":
            spread.append((j, spec))
        elif spec.kind == "robust_performance":
            rp.append((j, spec))
    if specs is problem.specs and problem.plant.kind == "disk":
        static.append(disk_robustness_rows(problem, omega, margin_db=margin_db))
    base = concat_rows(static)
    disks = _member_disk_builder(
        problem,
        specs,
        ds,
        margin_db=margin_db,
        prefilter=prefilter,
        F_known=F_known,
        sensor=H,
        single_disk=disk_worst,
    )
    rp_rows = _robust_performance_builder(problem, rp, ds, keep, margin_db=margin_db, sensor=H)
    settings = dict(
        margin_db=margin_db,
        prefilter=prefilter,
        disk_worst=disk_worst,
        omega=omega,
        sensor=H,
        disks=disks,
        robust_performance=rp_rows,
    )
    if not spread:
        return RowBuilder(base, **settings)
    # the spread's extreme plants are chosen among distinct members: a repeated extreme
    # would repeat its pair rows
    d_idx = np.flatnonzero(distinct)
    PH = P if H is None else P * H[None, :]
    # the band and allowed spread of each tracking spec do not depend on the controller
    ratios = [(j, s, spread_ratio(s, omega, margin_db=margin_db)) for j, s in spread]
    return RowBuilder(
        base,
        plants=P[d_idx],
        plants_h=PH[d_idx],
        plant_index=d_idx,
        spreads=tuple((j, s, r) for j, s, r in ratios if r is not None),
        **settings,
    )


#: entries of the (gain factors × rows) arrays a gain scan forms at once
SCAN_CHUNK = 2_000_000


def gain_scan(build_rows, X: np.ndarray, Y: np.ndarray, factors) -> np.ndarray:
    """The largest row excess (dB) of ``build_rows`` for the controller ``(X·e^f, Y)``, for
    every ``f`` in ``factors``: how a start's gain is chosen (:func:`heuristic_starts`).

    A builder of :func:`make_row_builder` without disk or robust-performance rows evaluates
    every factor at once — its rows are affine in X, and the spread pairs' largest excess is
    that of the pair of the largest and the smallest |T| at each frequency — the same values
    as building and evaluating the rows factor by factor, which any other builder does.
    """
    factors = np.asarray(factors, float)
    if isinstance(build_rows, RowBuilder) and build_rows.scannable:
        return build_rows.scan(X, Y, np.exp(factors))
    out = np.empty(factors.size)
    for i, f in enumerate(factors):
        Xf = X * math.exp(f)
        ex = excess_db(build_rows(Xf, Y), Xf, Y)
        # no rows: nothing to exceed, as the vectorised scan says
        out[i] = float(np.max(ex)) if ex.size else -math.inf
    return out


def _static_scan(rows: Rows, X: np.ndarray, Y: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Largest excess of the fixed ``rows`` for ``(λ·X, Y)``, for every λ of ``lam``."""
    worst = np.full(lam.size, -np.inf)
    step = max(1, SCAN_CHUNK // max(1, lam.size))
    for a in range(0, rows.size, step):
        f = rows.freq[a : a + step]
        x = X[f][None, :] * lam[:, None]
        y = Y[f][None, :]
        N = rows.nx[a : a + step] * x + rows.ny[a : a + step] * y
        D = rows.dx[a : a + step] * x + rows.dy[a : a + step] * y
        worst = np.maximum(
            worst, max_row_excess_db(N, D, rows.bound[a : a + step], rows.lower[a : a + step])
        )
    return worst


def _spread_scan(
    P: np.ndarray,
    H: np.ndarray | None,
    k: np.ndarray,
    R: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    lam: np.ndarray,
) -> np.ndarray:
    """Largest excess of a tracking spec's spread pairs (:func:`~.formulation.spread_rows`)
    on the plants ``P`` for ``(λ·X, Y)``, for every λ of ``lam``: the pair row of the plant
    of largest |T| (in D) and that of smallest |T| (in N) at each frequency of ``k``."""
    Pk = P[:, k]
    PHk = Pk if H is None else Pk * np.asarray(H)[None, k]
    h = 1.0 if H is None else np.asarray(H)[None, k]
    Yk = Y[k]
    worst = np.full(lam.size, -np.inf)
    step = max(1, SCAN_CHUNK // max(1, Pk.size))
    cols = np.arange(k.size)[None, :]
    for a in range(0, lam.size, step):
        x = X[k][None, :] * lam[a : a + step, None]  # (gains, freqs)
        with np.errstate(all="ignore"):
            T = Pk[None] * x[:, None, :] / (Yk[None, None, :] + PHk[None] * x[:, None, :])
        mag = np.abs(T)
        order = np.argsort(mag, axis=1, kind="stable")
        i, j = order[:, -1, :], order[:, 0, :]  # largest, smallest |T|
        Pi, Pj = Pk[i, cols], Pk[j, cols]
        w = R[None, :] * np.abs(Pj) / np.abs(Pi)
        N = (Pj * h) * x + Yk[None, :]
        D = (Pi * h) * x + Yk[None, :]
        worst[a : a + step] = max_row_excess_db(N, D, w, False)
    return worst


def _renumbered(rows: Rows, index: np.ndarray) -> Rows:
    """``rows`` built on ``P[index]``, with their plant numbers those of ``P``."""
    return replace(rows, plant=index[rows.plant])


#: Rows on the template's outline only (:func:`design_outline`); benchmarks switch it off to
#: measure against every member in the same process.
OUTLINE_ROWS = True


def _robust_performance_builder(
    problem: Problem,
    specs,
    ds,
    keep: np.ndarray | None,
    *,
    margin_db: float,
    sensor: np.ndarray | None = None,
):
    """Rows of the ``robust_performance`` specs ``[(j, spec)]`` at each iterate, or None.

    The share of the two terms depends on the iterate
    (:func:`~qftsynth.synth.formulation.robust_performance_rows`).  A disk set's rows are on
    its nominal (the disk's centre, row 0) at the worst plant of the disk, a family with disks
    around its members on every member's disk (with ``evaluate = "nominal"``: at the centres
    themselves); other sets on the design plants (thinned to the template's outline like the
    loop rows: the sum's maximum over a template region is on its boundary, its logarithm
    being subharmonic in P).
    """
    if not specs:
        return None
    P, omega = ds.P, ds.omega
    members = getattr(ds, "members", None)
    radius = None
    if problem.plant.kind == "disk":
        _, weight, mode = problem.plant.disk()
        P, members = P[:1], None
        W = np.abs(weight.frequency_response(omega))[None, :]
        radius = np.abs(P) * W if mode == "multiplicative" else W
    elif getattr(problem.plant, "member_disk", None) is not None:
        radius = problem.plant.disk_radius(omega, P)

    def build(X: np.ndarray, Y: np.ndarray) -> Rows:
        parts = []
        for j, spec in specs:
            # evaluate = "nominal": the disks' centres only
            r = None if spec.evaluate == "nominal" else radius
            rows = robust_performance_rows(
                spec,
                j,
                P,
                omega,
                X,
                Y,
                radius=r,
                margin_db=margin_db,
                members=members,
                sensor=sensor,
            )
            if (
                keep is not None
                and radius is None
                and not (
                    getattr(spec.w1, "per_member", False) or getattr(spec.w2, "per_member", False)
                )
            ):
                rows = rows.select(keep[rows.plant, rows.freq])
            parts.append(rows)
        return concat_rows(parts)

    return build


def design_outline(problem: Problem, ds) -> np.ndarray | None:
    """Which rows of ``ds.P`` enter the rows at each frequency: the members on the outline of
    the design sample's template (:func:`~qftsynth.synth.outline.template_outline`) and every
    member the exchange added; None where every member enters.

    Only a parametric family has templates that are regions (a model list's members are
    points, each of which may be the worst), and only a design set that records what the
    exchange added (``extra``) is thinned; disks around members keep every member (the worst
    plant of each disk is a row of its own).  The outline of a frequency depends on the design
    sample only, so it is computed once per frequency and shared by copies of the design set.
    """
    cache = getattr(ds, "outline_cache", None)
    if (
        not OUTLINE_ROWS
        or cache is None
        or problem.plant.kind != "parametric"
        or getattr(problem.plant, "member_disk", None) is not None
    ):
        return None
    n_extra = len(ds.extra)
    n_design = ds.P.shape[0] - n_extra
    if n_design < MIN_MEMBERS:
        return None
    keep = np.ones(ds.P.shape, dtype=bool)
    for k, w in enumerate(ds.omega):
        key = float(w)
        if key not in cache:
            cache[key] = template_outline(ds.P[:n_design, k])
        keep[:n_design, k] = cache[key]
    return keep


def _member_disk_builder(
    problem: Problem,
    specs,
    ds,
    *,
    margin_db: float,
    prefilter: np.ndarray | None,
    F_known: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
    single_disk: bool = False,
):
    """Rows at the worst plant of each member's disk (a disk around every member) or, with
    ``single_disk``, of the disk of a disk set (around its nominal); or None.

    The rows of the loop specs and of tracking with the prefilter fixed are rebuilt on the
    templates 0 and 1 to read off their affine dependence on P (see
    :func:`~qftsynth.synth.formulation.member_disk_rows`); the spread form keeps its rows on
    the members and is left to the checker's exact disk worst case and the exchange.
    """
    P, omega = ds.P, ds.omega
    members = getattr(ds, "members", None)
    if getattr(problem.plant, "member_disk", None) is None:
        disk = problem.plant.disk() if single_disk else None
        if disk is None:
            return None
        # a single disk: its boundary points stay rows, and the worst plant of the whole
        # disk for the current controller joins them, so that the rows hold exactly when
        # the checker's exact worst case does (boundary points alone miss the disk's worst
        # point between them by a fraction of a dB, and the exchange cannot add it)
        _, weight, mode = disk
        P = problem.plant.response(omega, np.array([0]))
        s = 1j * omega
        W = np.abs(np.polyval(weight.num, s) / np.polyval(weight.den, s))[None, :]
        radius = W * np.abs(P) if mode == "multiplicative" else np.broadcast_to(W, P.shape)
        members = None
    else:
        radius = None
    zeros, ones = np.zeros_like(P), np.ones_like(P)
    pairs = []
    for j, spec in enumerate(specs):
        probe = [
            spec_rows(
                spec,
                j,
                t,
                omega,
                margin_db=margin_db,
                members=members,
                sensor=sensor,
                prefilter=prefilter if spec.kind == "tracking" else F_known,
            )
            for t in (zeros, ones)
        ]
        lo_rows, hi_rows = probe
        if lo_rows is not None:
            assert hi_rows is not None  # the same spec's rows at both probes
            pairs.append((lo_rows, hi_rows))
    if not pairs:
        return None
    return member_disk_rows(
        pairs,
        P,
        problem.plant.disk_radius(omega, P) if radius is None else np.asarray(radius, dtype=float),
    )
