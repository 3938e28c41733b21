"""Proofs of infeasibility that hold for every controller: empty QFT bound sets.

At a fixed frequency ω every constraint row (S1) is a condition on one complex number, the
controller's value ``c = C(jω) = X/Y``::

    |n_x c + n_y|  <=  w·|d_x c + d_y|          (or >= for lower rows)

Squared, this is ``q(c) = α|c|² + 2·Re(β c) + γ <= 0`` with real ``α, γ`` — the inside of a
circle (α > 0), the outside of one (α < 0) or a half-plane (α = 0): the classic QFT bound at ω
seen in the controller's plane instead of the Nichols chart.  If the intersection over all
rows of all specs and plants is empty, *no controller of any structure* meets the specs at ω:
that is a proof of infeasibility, and the synthesis reports it as such (exit 1).

Emptiness is decided exactly: a non-empty feasible set that is not the whole plane has a
boundary point, and every boundary point lies on one of the circles; so the set is empty
exactly when, on every circle, the arcs excluded by the other rows cover the whole circle
(each excluded arc has a closed form).  Arcs are shrunk by a relative tolerance before the
covering test, so round-off can only cost a proof, never fake one.  The value ``c = ∞`` (a
controller pole on the imaginary axis at ω) is tested separately.

Rows of any subset of the family prove the whole family infeasible, so the proof uses a few
dozen plants of the template: its extremes of magnitude and phase and an even spread.  For
tracking specs with a free prefilter the spread pairs ``|T_i| <= R·|T_j|`` are used (F
cancels); without a prefilter structure the prefilter is 1.  :func:`verify_proof` re-checks a
proof by direct evaluation of the closed-loop maps on a dense Nichols grid — an evaluation
that shares nothing with the rows.

References
----------
- Chait, Y. and Yaniv, O. (1993). Multi-input/single-output computer-aided control design
  using the quantitative feedback theory. *Int. J. Robust Nonlinear Control* 3(1), 47-54
  (the bounds as quadratic inequalities).
- Horowitz, I. M. (1993). *Quantitative Feedback Design Theory (QFT)*, vol. 1. QFT
  Publications, Boulder, Colorado.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..problem import Problem
from ..specs import LoopMap
from .formulation import LOOP_KINDS, Rows, concat_rows, loop_rows, tracking_rows

__all__ = [
    "InfeasibilityProof",
    "prove_infeasible",
    "verify_proof",
    "empty_bound_set",
    "template_rows",
    "quadratics",
]

_TOL = 1e-7


@dataclass(frozen=True)
class InfeasibilityProof:
    """An empty bound set: no value ``C(jω)`` meets every spec for the listed plants at ω.

    Attributes
    ----------
    omega : float
        The frequency (rad/s).
    specs : tuple of str
        Names of the specs whose rows were intersected.
    plants : tuple of int
        Indices of the plants used, into the problem's plant set (its design sample).
    plant_labels : tuple of str
        Their labels.
    rows : int
        Number of rows (circles) intersected.
    least_excess_db : float
        Smallest worst excess found over controller values at ω (a dense grid polished by
        Nelder–Mead): relaxing the specs at ω by this much makes that value meet them; the
        least relaxation may be a little smaller (the emptiness itself is exact).
    best_value : complex
        The value of ``C(jω)`` reaching it.
    """

    omega: float
    specs: tuple
    plants: tuple
    plant_labels: tuple
    rows: int
    least_excess_db: float
    best_value: complex

    @classmethod
    def from_json(cls, data: dict) -> InfeasibilityProof:
        """The proof from its JSON form (``proof.json``), e.g. to re-check it."""
        re_, im = data["best_value"]
        return cls(
            float(data["omega"]),
            tuple(data["specs"]),
            tuple(int(i) for i in data["plants"]),
            tuple(data["plant_labels"]),
            int(data["rows"]),
            float(data["least_excess_db"]),
            complex(re_, im),
        )

    def to_json(self) -> dict:
        return {
            "kind": "empty_bound_set",
            "omega": self.omega,
            "specs": list(self.specs),
            "plants": list(self.plants),
            "plant_labels": list(self.plant_labels),
            "rows": self.rows,
            "least_excess_db": self.least_excess_db,
            "best_value": [self.best_value.real, self.best_value.imag],
            "statement": self.statement(),
        }

    def statement(self) -> str:
        return (
            f"at ω = {self.omega:.6g} rad/s no controller value C(jω) meets "
            f"{', '.join(self.specs)} for the {len(self.plants)} plants listed (the bound "
            f"set is empty), so no controller of any structure meets the specs; the best "
            f"value found misses by {self.least_excess_db:.3g} dB"
        )


# -- rows → quadratics in c ---------------------------------------------------------------


def quadratics(rows: Rows, Xs: complex = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(α, β, γ) of every row: ``q(c) = α|c|² + 2 Re(β c) + γ <= 0`` ⇔ the row holds."""
    a, b, d, e = rows.nx, rows.ny, rows.dx, rows.dy
    w2 = rows.bound**2
    alpha = np.abs(a) ** 2 - w2 * np.abs(d) ** 2
    beta = a * np.conj(b) - w2 * d * np.conj(e)
    gamma = np.abs(b) ** 2 - w2 * np.abs(e) ** 2
    sign = np.where(rows.lower, -1.0, 1.0)
    scale = np.maximum.reduce([np.abs(alpha), np.abs(beta), np.abs(gamma)])
    scale = np.where(scale > 0, scale, 1.0)
    return sign * alpha / scale, sign * beta / scale, sign * gamma / scale


def empty_bound_set(alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray) -> bool:
    """Whether ``{c : q_i(c) <= 0 for all i}`` is empty (exact up to the tolerance, which
    only ever answers False).  Rows must be of one frequency."""
    tiny = 1e-12
    const = (np.abs(alpha) <= tiny) & (np.abs(beta) <= tiny)
    if np.any(const & (gamma > _TOL)):
        return True  # a row no controller can change is violated
    keep = ~const
    alpha, beta, gamma = alpha[keep], beta[keep], gamma[keep]
    if not alpha.size:
        return False
    if np.all(alpha < -tiny):
        return False  # only circle exteriors: large |c| meets them all
    if np.any(np.abs(alpha) <= tiny):
        return False  # half-planes: not handled, no claim
    if np.all(alpha <= 0):
        return False  # c = ∞ meets every row
    center = -np.conj(beta) / alpha
    r2 = (np.abs(beta) ** 2 - alpha * gamma) / alpha**2
    disk = alpha > 0
    if np.any(disk & (r2 < -_TOL * (1 + np.abs(center) ** 2))):
        return True  # an empty disk
    circle = r2 > 0
    for k in np.flatnonzero(circle).tolist():
        if not _circle_excluded(k, alpha, beta, gamma, center[k], math.sqrt(r2[k])):
            return False
    # no circle carries a feasible point; a feasible set would then be the whole plane,
    # which a disk row (present, non-degenerate) rules out
    return bool(np.any(disk & circle))


def _circle_excluded(k: int, alpha, beta, gamma, c0: complex, r: float) -> bool:
    """Whether the rows other than ``k`` exclude every point of circle ``k``."""
    m = np.ones(alpha.size, dtype=bool)
    m[k] = False
    al, be, ga = alpha[m], beta[m], gamma[m]
    # q_i(c0 + r e^{jθ}) = A + Re(Z e^{jθ})
    A = al * (abs(c0) ** 2 + r * r) + 2 * np.real(be * c0) + ga
    Z = 2 * r * (al * np.conj(c0) + be)
    mag = np.abs(Z)
    # the tolerance scales with the terms A and Z are sums of, not with A and Z: a row whose
    # circle is circle k (a repeated member, e.g. the nominal that is also a vertex, or every
    # member of a fixed plant) has A ≈ Z ≈ 0 up to round-off, and a tolerance relative to
    # that round-off let it 'exclude' the whole circle, faking a proof
    size = (
        np.abs(al) * (abs(c0) ** 2 + r * r)
        + 2 * np.abs(be) * abs(c0)
        + np.abs(ga)
        + 2 * r * (np.abs(al) * abs(c0) + np.abs(be))
    )
    tau = _TOL * (size + 1e-300)
    if np.any(A - mag > tau):
        return True  # one row excludes the whole circle
    # row i excludes the open arc where A + |Z| cos(θ + φ) > τ
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (tau - A) / mag
    active = mag > 0
    x, phi = x[active], np.angle(Z[active])
    excl = x < 1.0
    if not excl.any():
        return False
    half = np.arccos(np.clip(x[excl], -1.0, 1.0))
    mid = -phi[excl]
    if np.any(half >= math.pi):
        return True
    return _arcs_cover_circle(mid, half)


def _arcs_cover_circle(mid: np.ndarray, half: np.ndarray) -> bool:
    """Whether the open arcs ``(mid − half, mid + half)`` cover the whole circle."""
    two_pi = 2 * math.pi
    s = np.mod(mid - half, two_pi)
    e = s + 2 * half
    s = np.concatenate([s - two_pi, s, s + two_pi])
    e = np.concatenate([e - two_pi, e, e + two_pi])
    order = np.argsort(s, kind="stable")
    s, e = s[order], e[order]
    reach = np.maximum.accumulate(e)
    # a new component starts where an arc begins at or after everything before it ends
    gap = np.r_[True, s[1:] >= reach[:-1]]
    comp = np.cumsum(gap) - 1
    start = s[gap]
    end = np.zeros(start.size)
    np.maximum.at(end, comp, e)
    return bool(np.any((start < 0) & (end > two_pi)))


# -- the proof search ------------------------------------------------------------------------


def _select_plants(P: np.ndarray, limit: int) -> np.ndarray:
    """Extremes of |P| and arg P at one frequency plus an even spread (template outline)."""
    n = P.size
    if n <= limit:
        return np.arange(n)
    mag, ph = np.log(np.abs(P) + 1e-300), np.unwrap(np.angle(P))
    pick = {int(np.argmin(mag)), int(np.argmax(mag)), int(np.argmin(ph)), int(np.argmax(ph))}
    # extremes along a few directions of the (log-magnitude, phase) template
    z = (mag - mag.mean()) / (mag.std() + 1e-12) + 1j * (ph - ph.mean()) / (ph.std() + 1e-12)
    for t in np.linspace(0, 2 * math.pi, 12, endpoint=False):
        proj = np.real(z * np.exp(-1j * t))
        pick.add(int(np.argmax(proj)))
    rest = np.linspace(0, n - 1, max(0, limit - len(pick))).round().astype(int)
    pick.update(rest.tolist())
    return np.array(sorted(pick))[: max(limit, len(pick))]


def _members(problem: Problem, idx: np.ndarray | Sequence[int]) -> np.ndarray | None:
    """What the per-member bounds read of plants ``idx`` (:attr:`PlantSet.member_keys`), or
    None when no spec has a per-member bound."""
    if not any(getattr(s.bound, "per_member", False) for s in problem.specs):
        return None
    return problem.plant.member_keys[np.asarray(idx, dtype=int)]


def _rows_at(
    problem: Problem,
    P: np.ndarray,
    omega: float,
    spread_limit: int,
    members: np.ndarray | None = None,
) -> Rows:
    """Every spec's rows at one frequency for plants ``P`` (n,), prefilter free or 1.

    The loop is ``L = P·C·H`` with the ``[sensor]`` H, as in the synthesis rows; ``members``
    are the plants' :attr:`~qftsynth.plants.PlantSet.member_keys` (for per-member bounds).
    Rows of a spec that constrains the free prefilter rather than C are left out: a subset of
    the rows proves no less (dropping constraints only enlarges the bound set).
    """
    w = np.array([omega])
    Pm = P[:, None]
    H = problem.sensor_response(w)
    parts = []
    F1 = np.ones(1, complex)
    for j, spec in enumerate(problem.specs):
        if spec.info.map is LoopMap.FCS:
            # |F·C·S| is a condition on C only with F known: F = 1 without a prefilter
            # structure; a free F meets it by its own gain (the prefilter stage's ceiling)
            if problem.prefilter is None:
                parts.append(loop_rows(spec, j, Pm, w, members=members, sensor=H, prefilter=F1))
        elif spec.kind in LOOP_KINDS:
            parts.append(loop_rows(spec, j, Pm, w, members=members, sensor=H))
        elif spec.info.map is LoopMap.FPCS:
            if spec.form == "bounds" and problem.prefilter is None:
                parts.append(tracking_rows(spec, j, Pm, w, F1, sensor=H))
            elif spec.in_band(w)[0] and spec.lower is not None and spec.upper is not None:
                parts.append(
                    _all_pairs(spec, j, P, omega, spread_limit, 1.0 if H is None else complex(H[0]))
                )
    return concat_rows(parts)


def template_rows(
    problem: Problem, P: np.ndarray, omega: float, *, max_plants: int = 48, spread_plants: int = 16
) -> tuple[np.ndarray, Rows]:
    """The rows (S12) of one frequency on the outline of the template ``P`` (every design
    plant's response at ``omega``): the plants chosen (at most ``max_plants``: the extremes in
    magnitude and phase and an even spread) and every spec's rows for them.  Rows of a subset
    of the family are necessary conditions, which is what a proof and a lower bound need."""
    sel = _select_plants(P, max_plants)
    return sel, _rows_at(problem, P[sel], float(omega), spread_plants, _members(problem, sel))


def _all_pairs(spec, j: int, P: np.ndarray, omega: float, limit: int, h: complex = 1.0) -> Rows:
    """``|T_i| <= R·|T_j|`` for all ordered pairs of (at most ``limit``) plants: with
    ``T = P c/(1 + P h c)`` (``h`` the sensor's H(jω), 1 without one) this is
    ``|P_i|·|1 + P_j h c| <= R·|P_j|·|1 + P_i h c|``."""
    idx = _select_plants(P, limit)
    w = np.array([omega])
    R = float(spec.upper.magnitude(w)[0] / spec.lower.magnitude(w)[0])
    i, k = np.meshgrid(idx, idx, indexing="ij")
    off = i != k
    i, k = i[off], k[off]
    Pi, Pk = P[i], P[k]
    n = i.size
    return Rows(
        np.zeros(n, int),
        Pk * h,
        np.ones(n, complex),
        Pi * h,
        np.ones(n, complex),
        R * np.abs(Pk) / np.abs(Pi),
        np.zeros(n, bool),
        np.full(n, j),
        i,
    )


def prove_infeasible(
    problem: Problem,
    omegas: np.ndarray | None = None,
    *,
    max_plants: int = 48,
    spread_plants: int = 16,
) -> InfeasibilityProof | None:
    """Search the checked frequency range for an empty bound set.

    Parameters
    ----------
    problem : Problem
    omegas : ndarray, optional
        Frequencies to try (default: the design frequencies and a log grid of 10 per decade
        over the checked range).
    max_plants, spread_plants : int
        Plants of the template used for loop specs and for the all-pairs spread rows.

    Returns
    -------
    InfeasibilityProof or None
        The first frequency (in order of the least excess found) whose bound set is empty.
    """
    if problem.controller is None or problem.eso is not None:
        return None
    lo, hi = problem.check.omega_min, problem.check.omega_max
    if omegas is None:
        n = max(8, int(10 * math.log10(hi / lo)) + 1)
        omegas = np.unique(
            np.concatenate(
                [
                    [w for w in problem.design_frequencies if lo <= w <= hi],
                    np.logspace(math.log10(lo), math.log10(hi), n),
                ]
            )
        )
    P_all = problem.plant.response(omegas)
    for f, w in enumerate(omegas):
        sel, rows = template_rows(
            problem, P_all[:, f], float(w), max_plants=max_plants, spread_plants=spread_plants
        )
        if not rows.size:
            continue
        if not empty_bound_set(*quadratics(rows)):
            continue
        # members with the same response (the nominal repeated as a vertex) count once
        _, first = np.unique(np.round(P_all[sel, f], 12), return_index=True)
        used = sel[np.sort(first)]
        least, at = _least_excess(problem, P_all[used, f], float(w), _members(problem, used))
        names = tuple(
            dict.fromkeys(
                problem.specs[int(j)].name or f"{problem.specs[int(j)].kind}[{int(j)}]"
                for j in rows.spec
            )
        )
        labels = tuple(problem.plant.labels[int(i)] for i in used)
        return InfeasibilityProof(
            float(w), names, tuple(int(i) for i in used), labels, rows.size, least, at
        )
    return None


# -- independent verification -----------------------------------------------------------------


def closed_loop_excess_db(
    problem: Problem, P: np.ndarray, omega: float, c: np.ndarray, members: np.ndarray | None = None
) -> np.ndarray:
    """Worst excess (dB) over specs and plants for each controller value ``c`` at ω,
    evaluated directly from ``L = P·c·H``, ``S = 1/(1 + L)`` (not from the rows).

    ``members`` are the :attr:`~qftsynth.plants.PlantSet.member_keys` of the plants ``P``,
    needed when a spec has a per-member bound.  Specs the proof's rows leave out
    (:func:`_rows_at`) are left out here too.
    """
    w = np.array([omega])
    H = problem.sensor_response(w)
    h = 1.0 if H is None else complex(H[0])
    L = P[:, None] * h * c[None, :]
    with np.errstate(all="ignore"):
        S = 1.0 / (1.0 + L)
        T = L * S  # complementary sensitivity, P·C·H·S
        R = P[:, None] * c[None, :] * S  # reference to output, P·C·S (F = 1)
    worst = np.full(c.size, -np.inf)
    db = lambda x: 20 * np.log10(np.abs(x) + 1e-300)  # noqa: E731
    for spec in problem.specs:
        if not spec.in_band(w)[0]:
            continue
        loop_map = spec.info.map
        if loop_map is LoopMap.FPCS:
            tu, tl = (
                None if spec.upper is None else spec.upper.magnitude(w)[0],
                None if spec.lower is None else spec.lower.magnitude(w)[0],
            )
            if spec.form == "bounds" and problem.prefilter is None:
                ex = np.full(c.size, -np.inf)
                if tu is not None:
                    ex = np.maximum(ex, np.max(db(R) - db(tu), axis=0))
                if tl is not None:
                    ex = np.maximum(ex, np.max(db(tl) - db(R), axis=0))
            else:
                spread = np.max(db(R), axis=0) - np.min(db(R), axis=0)
                ex = spread - (db(tu) - db(tl))
            worst = np.maximum(worst, ex)
            continue
        if loop_map is LoopMap.GENERAL:
            a, b, cc, d = spec.general_coefficients(P[:, None], H, w)
            with np.errstate(all="ignore"):
                q = (a + b * c[None, :]) / (cc + d * c[None, :])
        elif loop_map is LoopMap.FCS and problem.prefilter is None:
            q = c[None, :] * S
        elif loop_map is None:
            q = None  # not one closed-loop map: no row of the proof
        else:
            q = {
                LoopMap.T: T,
                LoopMap.S: S,
                LoopMap.PS: P[:, None] * S,
                LoopMap.CS: c[None, :] * S,
            }.get(loop_map)
        if q is None:
            continue
        assert spec.bound is not None  # these kinds have a bound (the loader's check)
        bound = spec.bound.magnitude_for(w, members)  # (1, 1) or one row per plant
        worst = np.maximum(worst, np.max(db(q) - db(bound), axis=0))
    return np.where(np.isnan(worst), np.inf, worst)


def _nichols_grid(n_mag: int = 481, n_phase: int = 720, decades: float = 8.0) -> np.ndarray:
    mag = np.logspace(-decades, decades, n_mag)
    ph = np.linspace(-math.pi, math.pi, n_phase, endpoint=False)
    return (mag[:, None] * np.exp(1j * ph)[None, :]).ravel()


def _least_excess(
    problem: Problem, P: np.ndarray, omega: float, members: np.ndarray | None = None
) -> tuple[float, complex]:
    """The controller value of least worst excess: a grid, then Nelder–Mead in
    (ln|c|, arg c) from its best point."""
    from scipy.optimize import minimize

    c = _nichols_grid(241, 360)
    ex = closed_loop_excess_db(problem, P, omega, c, members)
    k = int(np.argmin(ex))

    def f(x):
        return float(
            closed_loop_excess_db(problem, P, omega, np.array([np.exp(x[0] + 1j * x[1])]), members)[
                0
            ]
        )

    x0 = np.array([np.log(abs(c[k])), np.angle(c[k])])
    res = minimize(
        f, x0, method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10, "maxfev": 2000}
    )
    if res.fun < ex[k]:
        return float(res.fun), complex(np.exp(res.x[0] + 1j * res.x[1]))
    return float(ex[k]), complex(c[k])


def verify_proof(
    problem: Problem, proof: InfeasibilityProof | dict, *, n_mag: int = 481, n_phase: int = 720
) -> float:
    """Fraction of a dense grid of controller values ``C(jω)`` (|C| over 16 decades around
    1, every 0.5° of phase) at which some listed plant violates some spec, by direct
    closed-loop evaluation; 1.0 confirms the proof on the grid.  ``proof`` may be the
    :class:`InfeasibilityProof` or its JSON form (the content of ``proof.json``)."""
    if isinstance(proof, dict):
        proof = InfeasibilityProof.from_json(proof)
    P = problem.plant.response(np.array([proof.omega]), np.array(proof.plants))[:, 0]
    c = _nichols_grid(n_mag, n_phase)
    ex = closed_loop_excess_db(problem, P, proof.omega, c, _members(problem, proof.plants))
    return float(np.mean(ex > 0))
