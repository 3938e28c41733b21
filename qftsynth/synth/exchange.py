"""The exchange loop: solve on a finite constraint set, check densely, add the worst, repeat.

Both backends solve a *sampled* semi-infinite program: the rows (S1) at the constraint
frequencies × the design plants.  After each solve the independent checker
(:func:`qftsynth.check.check_design`) evaluates the design on its dense grid and plant sample;
its worst-violating frequencies (local maxima of each spec's excess curve) and plants join the
constraint set, and the solve repeats from the previous solution until the check passes
(docs/synthesis.md, §4).  Only a passing certificate makes a design ``feasible``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..check import Certificate
from ..design import Design, RationalFunction
from ..problem import Problem
from ..structures import Structure, gain_group, gain_parameter
from .companion import monic_relative_abscissa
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
    "DesignSet",
    "StabilityOracle",
    "MeasuredStability",
    "initial_frequencies",
    "make_row_builder",
    "RowBuilder",
    "violations",
    "assemble_design",
    "ExchangeState",
]


class StabilityOracle:
    """Closed-loop stability of a fixed list of rational plants for any controller (batched).

    The characteristic polynomials ``den_P·den_C + num_P·num_C`` of all plants are formed at
    once and their roots computed as eigenvalues of stacked companion matrices.
    """

    def __init__(self, models: Sequence):
        models = [_rational_for_poles(m) for m in models]
        self.n = len(models)
        # plants found worst by earlier gain scans (least_worst): its first lower bounds
        self._hot: list[int] = []
        if not self.n:
            return
        dn = max(len(m.num) for m in models)
        dd = max(len(m.den) for m in models)
        size = max(dn, dd)
        self.num = np.zeros((self.n, size))
        self.den = np.zeros((self.n, size))
        for i, m in enumerate(models):
            self.num[i, size - len(m.num) :] = m.num
            self.den[i, size - len(m.den) :] = m.den

    def add(self, models: Sequence) -> StabilityOracle:
        """A new oracle with ``models`` appended."""
        from ..plants import RationalModel

        old = (
            [
                RationalModel(
                    np.trim_zeros(self.num[i], "f") if self.num[i].any() else np.zeros(1),
                    np.trim_zeros(self.den[i], "f"),
                )
                for i in range(self.n)
            ]
            if self.n
            else []
        )
        return StabilityOracle(old + list(models))

    def unstable(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Indices of the plants whose closed loop is not strictly stable."""
        if not self.n:
            return np.zeros(0, dtype=int)
        return np.flatnonzero(self.abscissa(cnum, cden) >= -1e-9)

    def abscissa(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Relative spectral abscissa of every plant's closed loop: ``max Re λ / max |λ|``.

        Negative (down to −1) exactly when the closed loop is strictly stable; scale-free, so
        plants and controllers of very different bandwidths compare on one footing (the
        stabilisation stage minimises the largest one, :mod:`.stabilize`).  A characteristic
        polynomial of degree 0 (no closed-loop poles) scores −1; an identically zero one
        (ill-posed loop) +1.
        """
        if not self.n:
            return np.full(0, -1.0)
        return _relative_abscissa(self._characteristic(cnum, cden))

    def abscissa_many(self, cnums: Sequence[np.ndarray], cdens: Sequence[np.ndarray]) -> np.ndarray:
        """:meth:`abscissa` of several controllers of one structure (equal coefficient
        lengths) at once, shape ``(controllers, plants)``: one stacked eigenvalue problem for
        a whole gain scan, with the values :meth:`abscissa` gives for each."""
        if not self.n:
            return np.full((len(cnums), 0), -1.0)
        char = np.vstack([self._characteristic(n, d) for n, d in zip(cnums, cdens, strict=True)])
        return _relative_abscissa(char).reshape(len(cnums), self.n)

    def least_worst(
        self, cnums: Sequence[np.ndarray], cdens: Sequence[np.ndarray], n_probe: int = 16
    ) -> tuple[int, float]:
        """``(k, a)``: the first controller of least worst-plant abscissa and that value —
        ``argmin`` and ``min`` of ``abscissa_many(...).max(axis=1)``, exactly.

        The max over plants is first taken over a few plants only (the ones that were worst
        before, else evenly spaced): a lower bound for each controller.  Controllers are then
        completed over the remaining plants in order of that bound, until no bound is below the
        best complete value.  A gain scan thereby solves a few hundred closed loops where the
        full table has thousands, and every value it returns is a complete one.
        """
        m = len(cnums)
        if not m:
            raise ValueError("least_worst needs at least one controller")
        if not self.n:
            return 0, -1.0
        n_probe = max(1, int(n_probe))
        hot = self._hot or list(
            np.unique(np.linspace(0, self.n - 1, min(n_probe, self.n)).round().astype(int))
        )
        hot = np.array(hot[:n_probe], dtype=int)
        rest = np.setdiff1d(np.arange(self.n), hot)
        chars = [self._characteristic(n, d) for n, d in zip(cnums, cdens, strict=True)]
        low = (
            _relative_abscissa(np.vstack([c[hot] for c in chars])).reshape(m, hot.size).max(axis=1)
        )
        best_k, best_a = -1, math.inf
        worst_plants = []
        for k in sorted(range(m), key=lambda i: (low[i], i)):
            if low[k] > best_a or (low[k] == best_a and k > best_k):
                break
            full = low[k]
            if rest.size:
                r = _relative_abscissa(chars[k][rest])
                j = int(np.argmax(r))
                if r[j] > full:
                    full = float(r[j])
                    worst_plants.append(int(rest[j]))
            if full < best_a or (full == best_a and k < best_k):
                best_k, best_a = k, float(full)
        # the plants found worst lead the next scan's bounds
        self._hot = list(dict.fromkeys(worst_plants + hot.tolist()))
        return best_k, best_a

    def _characteristic(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        return _batch_polyadd(_batch_polymul(self.den, cden), _batch_polymul(self.num, cnum))

    def __call__(self, cnum: np.ndarray, cden: np.ndarray) -> bool:
        return self.unstable(cnum, cden).size == 0


class MeasuredStability:
    """The stability oracle of a design set of measured (FRD) plants.

    Measured plants have no polynomials, so whatever needs them — the relative abscissa, the
    NLP's Routh conditions — sees the (empty) rational oracle ``rational``.  The verdict
    ``oracle(num, den)`` is the checker's own test of a measured loop: the Nyquist winding of
    every measured design plant's loop on the checked grid
    (:func:`~qftsynth.check.measured_loop_verdicts`), so that starts are taken, and the
    cone steps (which keep a stable loop stable) stay, inside the set the checker certifies;
    :func:`~qftsynth.synth.dsplit.measured_gain_intervals` finds that set along a gain.
    """

    def __init__(
        self,
        rational: StabilityOracle,
        P: np.ndarray,
        omega: np.ndarray,
        sensor: np.ndarray | None = None,
        measured: np.ndarray | None = None,
    ):
        self.rational = rational
        self.P_plant = P
        self.L_plant = P if sensor is None else P * sensor[None, :]
        self.omega = omega
        self.measured = measured

    def measured_unstable(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Indices of the measured design plants whose loop is not proved stable."""
        from ..check import measured_loop_verdicts

        s = 1j * self.omega
        with np.errstate(all="ignore"):
            C = np.polyval(cnum, s) / np.polyval(cden, s)
        if not np.all(np.isfinite(C)):
            return np.arange(self.P_plant.shape[0])
        bad, _ = measured_loop_verdicts(
            self.L_plant * C[None, :], self.P_plant, self.omega, cnum, cden, self.measured
        )
        return np.flatnonzero(bad)

    def __call__(self, cnum: np.ndarray, cden: np.ndarray) -> bool:
        return bool(self.rational(cnum, cden)) and not self.measured_unstable(cnum, cden).size

    def __getattr__(self, name: str):
        # everything polynomial is the rational oracle's (guarded: unpickling asks for
        # attributes before ``rational`` exists)
        if name.startswith("__") or "rational" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["rational"], name)


def _relative_abscissa(char: np.ndarray) -> np.ndarray:
    """``max Re λ / max |λ|`` of the roots of every row of ``char`` (see
    :meth:`StabilityOracle.abscissa`)."""
    out = np.full(char.shape[0], -1.0)
    big = np.abs(char).max(axis=1, keepdims=True)
    out[big[:, 0] == 0] = 1.0
    # leading coefficient: the first one that is not negligible against the largest
    lead = np.argmax(np.abs(char) > 1e-14 * big, axis=1)
    # ... once s is rescaled so that the coefficients are balanced: against the raw largest
    # one, a high-gain controller (constant term ~1e17) makes an exact leading 1 look
    # negligible and drops real poles (those far out in the right half-plane among them)
    lead = np.minimum(lead, _balanced_lead(char))
    for k in np.unique(lead):
        rows = np.flatnonzero((lead == k) & (big[:, 0] > 0))
        c = char[rows, k:]
        deg = c.shape[1] - 1
        if deg <= 0 or not rows.size:
            continue
        scale = np.abs(c[:, -1] / c[:, 0]) ** (1.0 / deg)
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
        cs = c * scale[:, None] ** np.arange(deg + 1)[None, :]
        out[rows] = monic_relative_abscissa(cs / cs[:, :1])
    return out


PADE_ORDER = 6
"""Order of the Padé approximant that stands for a delay in closed-loop pole computations."""


def _rational_for_poles(model):
    """The model with a delay ``exp(-T s)`` replaced by its Padé approximant.

    Closed-loop poles of a delayed loop are not the roots of a polynomial; the approximant's
    are the ones the optimiser can steer.  It is a design-set device only: the checker decides
    stability of delayed loops by the Nyquist criterion on the exact delay.
    """
    delay = float(getattr(model, "delay", 0.0) or 0.0)
    if delay <= 0:
        return model
    import control

    from ..plants import RationalModel

    pn, pd = control.pade(delay, PADE_ORDER)
    return RationalModel(np.polymul(model.num, pn), np.polymul(model.den, pd))


def _balanced_lead(char: np.ndarray) -> np.ndarray:
    """Index of the leading coefficient of each row after the scaling ``s -> σ·s`` that makes
    its first and last non-zero coefficients equal (negligible: below 1e-14 of the largest)."""
    n = char.shape[1] - 1
    nz = np.abs(char) > 0
    first = np.argmax(nz, axis=1)
    last = n - np.argmax(nz[:, ::-1], axis=1)
    rows = np.arange(char.shape[0])
    deg = np.maximum(last - first, 1)
    with np.errstate(all="ignore"):
        log_sigma = (
            np.log(np.abs(char[rows, last]) + 1e-300) - np.log(np.abs(char[rows, first]) + 1e-300)
        ) / deg
        # coefficient k multiplies s^(n-k): after scaling it is c_k·σ^(n-k)
        logc = np.log(np.abs(char) + 1e-300) + log_sigma[:, None] * (n - np.arange(n + 1))[None, :]
    logc = np.where(nz, logc, -np.inf)
    big = logc.max(axis=1, keepdims=True)
    return np.argmax(logc > big + np.log(1e-14), axis=1)


def _batch_polymul(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    b = np.asarray(b, dtype=float)
    out = np.zeros((A.shape[0], A.shape[1] + b.size - 1))
    for j, bj in enumerate(b):
        out[:, j : j + A.shape[1]] += A * bj
    return out


def _batch_polyadd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    n = max(A.shape[1], B.shape[1])
    out = np.zeros((A.shape[0], n))
    out[:, n - A.shape[1] :] += A
    out[:, n - B.shape[1] :] += B
    return out


@dataclass
class DesignSet:
    """The current finite constraint set: frequencies × plants (templates) and stability models.

    Plants are the problem's design sample plus members of the checker's sample added by the
    exchange (``extra``); frequencies are the initial grid plus added ones.
    """

    problem: Problem
    omega: np.ndarray
    sample: object = None
    extra: list = field(default_factory=list)
    P: np.ndarray = field(init=False)
    #: outline of the design sample's template per frequency (:func:`design_outline`)
    outline_cache: dict = field(default_factory=dict, repr=False)
    oracle: StabilityOracle = field(init=False)

    def __post_init__(self):
        self.oracle = StabilityOracle(
            loop_models(self.problem, stability_models(self.problem.plant))
        )
        if self.problem.plant.kind == "frd":
            c, (lo, hi) = self.problem.check, self.problem.plant.frequency_range
            w = np.logspace(
                math.log10(max(c.omega_min, lo)), math.log10(min(c.omega_max, hi)), c.points
            )
            # the measured points are on the oracle's grid, as on the checker's: the count is
            # decided there only where the data fix the winding
            # (check._nyquist._measured_phase_step)
            measured = self.problem.plant.measured_frequencies
            w = np.unique(np.concatenate([w, measured[(measured >= w[0]) & (measured <= w[-1])]]))
            self.oracle = MeasuredStability(
                self.oracle,
                self.problem.plant.response(w),
                w,
                self.problem.sensor_response(w),
                measured,
            )
        self.P = self.responses(self.omega)

    def responses(self, omega: np.ndarray) -> np.ndarray:
        """Frequency responses of every design plant on ``omega`` (rows as in ``P``)."""
        P = self.problem.plant.response(omega)
        if self.extra:
            P = np.vstack([P, self.sample.response(omega, np.array(self.extra))])
        return P

    @property
    def members(self) -> np.ndarray:
        """The model of every row of ``P`` (for per-member bounds)."""
        idx = self.problem.plant.member_keys
        if self.extra:
            idx = np.concatenate([idx, self.sample.member_keys[np.array(self.extra)]])
        return idx

    @property
    def n_plants(self) -> int:
        return int(self.P.shape[0])

    def add(self, freqs: np.ndarray, plants: Sequence[int]) -> bool:
        """Add frequencies (for all plants) and checker-sample plants; True if anything new."""
        new_w = np.unique(np.concatenate([self.omega, np.asarray(freqs, dtype=float)]))
        idx = [int(i) for i in plants if int(i) not in self.extra]
        changed = new_w.size > self.omega.size or bool(idx)
        if idx:
            self.extra.extend(idx)
            if self.sample.has_rational_members:
                self.oracle = self.oracle.add(
                    loop_models(self.problem, self.sample.member_rationals(idx))
                )
        self.omega = new_w
        self.P = self.responses(new_w)
        return changed


def stability_models(plants) -> list:
    """The rational models whose closed loops the design set keeps stable: every member of
    a parametric or model-list set; the nominal of a disk set (its robust stability is the
    magnitude condition of :func:`disk_robustness_rows`)."""
    if plants.has_rational_members:
        return plants.rational_models()
    disk = plants.disk()
    if disk is not None and hasattr(disk[0], "num"):
        return [disk[0]]
    return []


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


def loop_models(problem: Problem, models: Sequence) -> list:
    """The plants the controller sees in its loop: ``P·H`` with a ``[sensor]``, else ``P``
    (closed-loop poles of the loop P·C·H are those of P·H under unity feedback)."""
    if getattr(problem, "sensor", None) is None:
        return list(models)
    from ..plants import RationalModel

    hn, hd, hdelay = problem.sensor.rational()
    return [
        RationalModel(np.polymul(m.num, hn), np.polymul(m.den, hd), m.delay + hdelay)
        for m in models
    ]


def initial_frequencies(problem: Problem, per_decade: int = 8, above: float = 100.0) -> np.ndarray:
    """Design frequencies plus a log grid over the checked range and ``above`` times beyond.

    The |T| bound holds at every frequency: sampling past the checked range keeps a high-gain
    iterate from moving its crossover where no constraint sees it (the checker would then
    find the family unstable and cost an exchange round).  Measured plants have responses
    only where they were measured, so the grid stops at the data's edge.  The finite ends of
    every spec's band are in the grid too: a spec often peaks there, and the checker looks
    there (each found only by the checker cost an exchange round).
    """
    lo, hi = problem.check.omega_min, problem.check.omega_max * above
    measured = problem.plant.frequency_range
    if measured is not None:
        lo, hi = max(lo, measured[0]), min(hi, measured[1])
    n = max(8, int(math.ceil(per_decade * math.log10(hi / lo))) + 1)
    grid = np.logspace(math.log10(lo), math.log10(hi), n)
    ends = [
        float(w)
        for spec in problem.specs
        if getattr(spec, "band", None) is not None
        for w in spec.band
        if math.isfinite(w) and lo <= w <= hi
    ]
    return np.unique(np.concatenate([np.array(problem.design_frequencies), grid, np.array(ends)]))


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


def plant_representatives(P: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """For each row of ``P`` (plants × frequencies), the index of the first row equal to it:
    the same response and, where ``members`` is given, the same member.

    A repeated plant — the nominal, which is also a point of the parameter grid, or a checker
    member the exchange adds that is a design plant already — would give every one of its
    rows twice.  Repeated rows change nothing in the cone step's feasible set, but they make
    its interior-point solve longer and less accurate (a dual that is not unique), so only the
    representative's rows are formed.
    """
    n = P.shape[0]
    if n < 2:
        return np.arange(n)
    key = np.ascontiguousarray(np.hstack([P.real, P.imag]))
    if members is not None and len(members) == n:
        # the member decides a per-member bound: equal responses of two members stay apart
        _, mem = np.unique(np.asarray(members), return_inverse=True)
        key = np.hstack([key, mem.reshape(n, 1).astype(float)])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)]


def distinct_plants(P: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """Which rows of ``P`` are the first of their kind (:func:`plant_representatives`): a
    plant equal to an earlier one is marked False."""
    return plant_representatives(P, members) == np.arange(P.shape[0])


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
        if probe[0] is not None:
            pairs.append(tuple(probe))
    if not pairs:
        return None
    return member_disk_rows(
        pairs,
        P,
        problem.plant.disk_radius(omega, P) if radius is None else np.asarray(radius, dtype=float),
    )


def violations(
    cert: Certificate, *, per_spec: int = 4, threshold_db: float = -0.02
) -> tuple[np.ndarray, list[int]]:
    """Worst frequencies (local maxima of each spec's excess curve) and plants to add."""
    freqs, plants = [], []
    for r in cert.specs:
        if not r.applicable or r.name not in cert.curves:
            continue
        w, e = cert.curves[r.name]
        if r.worst_excess_db > threshold_db and r.at_plant_index >= 0:
            plants.append(int(r.at_plant_index))
        ok = np.isfinite(e)
        if not ok.any():
            continue
        peaks = np.flatnonzero(ok[1:-1] & (e[1:-1] >= e[:-2]) & (e[1:-1] >= e[2:])) + 1
        peaks = peaks[e[peaks] > threshold_db]
        if e[0] > threshold_db:
            peaks = np.append(peaks, 0)
        if e[-1] > threshold_db:
            peaks = np.append(peaks, e.size - 1)
        peaks = peaks[np.argsort(-e[peaks], kind="stable")][:per_spec]
        freqs.extend(w[peaks].tolist())
    return np.array(sorted(set(freqs))), sorted(set(plants))


def assemble_design(
    problem: Problem, c_values: dict, f_values: dict | None, metadata: dict
) -> Design:
    """A :class:`Design` from structure parameter values (monic coefficients)."""
    cn, cd = problem.controller.rational(c_values)
    pre = None
    if problem.prefilter is not None and f_values is not None:
        fn, fd = problem.prefilter.rational(f_values)
        pre = RationalFunction.from_arrays(fn, fd)
    params = {"controller": {k: float(v) for k, v in sorted(c_values.items())}}
    if f_values is not None:
        params["prefilter"] = {k: float(v) for k, v in sorted(f_values.items())}
    params.update(metadata)
    return Design(
        problem=problem.name,
        controller=RationalFunction.from_arrays(cn, cd),
        prefilter=pre,
        parameters=params,
        name=f"{problem.name}_synth",
    )


@dataclass
class ExchangeState:
    """Book-keeping of one synthesis: rounds, times, solver iterations."""

    rounds: int = 0
    iterations: int = 0
    solves: int = 0
    checks: int = 0
    started: float = field(default_factory=time.monotonic)
    log: list = field(default_factory=list)
    #: the longest checker run and exchange round so far (s): what must be left on the clock
    #: for a stage's design to be checked, and for a round to end, before the time limit
    longest_check: float = 0.0
    longest_round: float = 0.0
    #: whether the clock ended the search (a binding time limit can change the design)
    clock_stopped: bool = False
    round_started: float | None = None
    #: whether the checker has rejected a design of a disk set's boundary points: from then on
    #: the rows carry the disk's exact worst plant (``make_row_builder(disk_worst=True)``)
    disk_worst: bool = False

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def start_round(self) -> None:
        """A new exchange round begins (the previous one, if any, ends)."""
        self.end_round()
        self.round_started = time.monotonic()

    def end_round(self) -> None:
        """The current round ends, whatever way it ended: it counts towards the longest."""
        if self.round_started is not None:
            self.longest_round = max(self.longest_round, time.monotonic() - self.round_started)
            self.round_started = None


# -- the controller stage (convex backend) ---------------------------------------------------


#: decades below a [0, hi] range's upper end over which every other random start is drawn
LOG_DECADES = 6.0


def _group_factors(
    structure: Structure, inner: list, group: list, z: np.ndarray, base: dict, n: int
) -> np.ndarray:
    """ln λ of ``n`` log-spaced gain factors λ that keep every parameter of the gain group
    inside its range (a range from 0 gets LOG_DECADES decades below its end); [0] when the
    group is all zero."""
    vals = structure.from_scaled(z, base)
    lo_f, hi_f = -np.inf, np.inf
    for j in group:
        name = inner[j]
        v = vals[name]
        a, b = structure.ranges[name]
        if v == 0:
            continue
        lo_j, hi_j = sorted((a / v, b / v))
        if lo_j <= 0:
            lo_j = hi_j * 10.0**-LOG_DECADES
        lo_f, hi_f = max(lo_f, math.log(lo_j)), min(hi_f, math.log(hi_j))
    if not np.isfinite(lo_f) or not np.isfinite(hi_f) or lo_f > hi_f:
        return np.zeros(1)
    return np.linspace(lo_f, hi_f, n)


def _scaled_group(vals: dict, names: list, lam: float, structure: Structure) -> dict:
    """``vals`` with the gain group's parameters multiplied by ``lam`` (clipped to their
    ranges against rounding)."""
    out = dict(vals)
    for n in names:
        a, b = structure.ranges[n]
        out[n] = float(min(max(vals[n] * lam, a), b))
    return out


def heuristic_starts(
    structure: Structure,
    inner: Sequence[str],
    base: dict,
    omega: np.ndarray,
    build_rows,
    oracle: StabilityOracle,
    *,
    seed: int,
    n_random: int = 40,
    keep: int = 3,
    merit: Callable | None = None,
    deadline: float | None = None,
    thorough: bool = True,
) -> list[dict]:
    """Seeded loop-shaping starts: random shapes, each with its best gain, ranked.

    Every candidate's gain parameter (if the structure has one) is scanned over a log grid so
    that the shape, not the gain, is what is sampled: as in hand loop shaping, the gain chosen
    is the *lowest-cost* one meeting every row, or else the one with the least excess.
    Candidates are ranked by (excess clipped at 0, objective) and the best ``keep``
    closed-loop-stable ones returned; when fewer are stable, the stabilisation search
    (:func:`qftsynth.synth.stabilize.stabilising_points`, quick unless ``thorough``)
    supplies the rest.  The list is empty only when no stabilising point was found.
    """
    inner = list(inner)
    lo_all, hi_all = structure.scaled_bounds()
    idx = [structure.free_parameters.index(n) for n in inner]
    lo, hi = lo_all[idx], hi_all[idx]
    z_base = structure.to_scaled(base)
    rng = np.random.default_rng(seed)
    # screening budget: about 5e7 row evaluations whatever the template size
    n_rows = max(1, build_rows(np.ones(omega.size, complex), np.ones(omega.size, complex)).size)
    n_gain = 33 if n_rows * 33 * n_random <= 5e7 else 17
    n_random = int(min(n_random, max(8, 5e7 // (n_rows * n_gain))))
    pts = [z_base[idx]] + list(lo + (hi - lo) * rng.random((n_random, len(idx))))
    # a range [0, hi] is searched on a linear scale, where uniform draws are all of hi's order
    # (a PI gain ki = [0, 100] drawn near 50): every other draw spreads such parameters over
    # LOG_DECADES decades below hi instead, as a positive range's log scale would
    from_zero = [
        j for j, n in enumerate(inner) if structure.ranges[n][0] == 0 < structure.ranges[n][1]
    ]
    for k in range(2, len(pts), 2) if from_zero else ():
        for j in from_zero:
            pts[k][j] = hi[j] * 10.0 ** (-LOG_DECADES * rng.random())
    g = gain_parameter(structure, inner)
    gi = inner.index(g) if g is not None else None
    # without a single gain parameter, a group of parameters that scale the numerator together
    # (kp, ki, kd) is the gain: scanned by multiplying all of them by one factor, where one of
    # them ranges from 0 (no log scale then tells the search which size to try; structures
    # with positive ranges keep their searches as they were)
    group = (
        [inner.index(n) for n in gain_group(structure, inner)] if gi is None and from_zero else []
    )
    if not any(j in from_zero for j in group):
        group = []
    s = 1j * omega
    merit = merit or (lambda num, den: 0.0)
    scored = []
    for zi in pts:
        z = z_base.copy()
        z[idx] = zi
        num, den, _, _ = structure.coefficients_scaled(z)
        X, Y = np.polyval(num, s), np.polyval(den, s)
        if gi is not None:
            factors = np.linspace(lo[gi] - zi[gi], hi[gi] - zi[gi], n_gain)
        elif group:
            factors = _group_factors(structure, inner, group, z, base, n_gain)
        else:
            factors = [0.0]
        cands = [
            (max(float(m), 0.0), merit(num * math.exp(f), den), f)
            for f, m in zip(factors, gain_scan(build_rows, X, Y, factors), strict=True)
        ]
        best = min(cands, key=lambda c: (c[0], c[1]))
        if gi is not None:
            z[idx[gi]] += best[2]
        vals = structure.from_scaled(z, base)
        if group and best[2] != 0.0:
            vals = _scaled_group(vals, [inner[j] for j in group], math.exp(best[2]), structure)
        scored.append((best[0], best[1], vals))
    scored.sort(key=lambda t: (t[0], t[1]))
    out: list[dict] = []
    for _, _, vals in scored:
        num, den, _, _ = structure.coefficients_scaled(structure.to_scaled(vals))
        if oracle(num, den):
            out.append(vals)
        if len(out) >= keep:
            break
    measured = hasattr(oracle, "measured_unstable")
    if len(out) < keep and (getattr(oracle, "n", 0) or measured):
        # shaping must start inside the stabilising set: an unstable start can meet every
        # row and still prove nothing (open-loop unstable, NMP and delayed families)
        from .stabilize import stabilising_points

        stab = stabilising_points(
            structure,
            inner,
            base,
            oracle,
            seed=seed,
            want=keep - len(out),
            deadline=deadline,
            thorough=thorough,
        )
        out.extend(stab.points if stab.best_abscissa < 0 else ())
    if not out and measured:
        # no start passes the measured plants' Nyquist test: the best shapes all the same
        # (the exchange and the checker see to stability from there)
        out = [vals for _, _, vals in scored[:keep]]
    return out
