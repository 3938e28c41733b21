"""Sequential (Horowitz method 2 / Yaniv) synthesis of a diagonal controller for an n×n plant.

The loops are closed one at a time in a chosen order; loop k is designed by the SISO engine
(:func:`qftsynth.synth.run_synthesis`) on the equivalent plants of loop k with loops 1..k−1
closed by their designed controllers, and the coupling of the channels not closed yet is
turned into disturbance-type bounds.  The full diagonal controller is certified by the MIMO
checker (:func:`qftsynth.mimo.check.check_mimo`), which shares nothing with the synthesis;
only a design it passes is returned.  docs/mimo.md has the theory; in short (loops numbered
in design order, ``R = {k..n}`` the loops not closed before loop k):

**Equivalent plants.**  With loops ``< k`` closed, ``A = I + P·C_<k`` and ``G = A⁻¹P`` (the
plant seen from the inputs with those loops closed).  Loop k sees

- ``G_kk`` when the later loops are open — the factor ``1 + c_k·G_kk`` of
  ``det(I + P·C) = Π_k (1 + c_k·G^(k)_kk)``, so the stability of these SISO loops is the
  stability of the MIMO loop (sequential return differences);
- ``Q_k = 1/[(G_RR)⁻¹]_kk`` when the later loops are ideally closed (Horowitz's ``q_kk``).

**Disturbance-type coupling bounds.**  Row k of ``(G_RR⁻¹ + C_R)·S_R·A⁻¹ = G_RR⁻¹·A⁻¹`` is,
with ``Π' = G_RR⁻¹`` and ``φ = Π'·(A⁻¹)_R``, the exact identity (any controllers)::

    s_kj = Q_k/(1 + Q_k·c_k) · (φ_kj − Σ_{l∈R, l≠k} π'_kl · s_lj)

so ``|S_k^q|·(|Q_k·φ_kj| + Σ_l |Q_k·π'_kl|·b_lj) <= b_kj`` (with ``b_lj`` the bounds the specs
put on the later rows) is sufficient for ``|s_kj| <= b_kj`` whenever the later rows meet
theirs.  The last loop sees every other controller: each element of each map is exactly
``α + β·S_n`` of its sensitivity, and row n (and, in T form, column n) is stated exactly.
By backward induction every S element whose chain of bounds is complete is then implied by
the SISO specs.  Elements and frequencies where it is not (an unbounded element in the
chain, maps other than S and T's off-diagonal, frequencies where the later loops are not
taken as ideally closed — :data:`CLOSED_BELOW`) are stated at the last loop by the
sufficient ``|α| + |β|·|S_n| <= W`` (or its T form); where loop k has no bound of its own
there, loop k is guided by the scenario of the later loops open.  Where even the last
loop's sufficient form cannot hold, the element is left to the MIMO checker (the result's
``notes`` say which), and the retries of :func:`synthesize_sequential` (a loop without its
coupling or restated bounds, the worst channel designed again, the worst plant added, the
next order) are reported in ``attempts`` and ``notes``.

Per member and frequency the bounds are tables (the sums of magnitudes are not rational),
written as wide CSVs and read back by the SISO problem parser (``bound = [{table, column}]``,
one column per member).  The SISO engine's infeasibility proof of such a conservative loop
problem is not one for the MIMO problem: it is reported as *not found* with the loop and the
engine's reason.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, NotFoundError, NotFoundReport
from .check import MimoCertificate, check_mimo, plant_sample
from .design import MimoDesign, mimo_design_from_dict
from .members import (
    _bound_on,
    _grid,
    _response,
    _tf_matrix,
    design_members,
    unsupported_plant,
)
from .polish import polish_design
from .problem import MimoProblem

__all__ = [
    "SequentialResult",
    "synthesize_sequential",
    "design_members",
    "loop_order",
    "bandwidths",
    "scenario_maps",
]

SISO_CHECK_POINTS = 2000
TABLE_POINTS = 1200
"""Frequencies of the bound tables over the SISO check range (log-spaced, the design
frequencies added): interpolated log-log by the SISO engine between them."""
SHRINK_DB = 0.05
"""Bound tables are lowered by this much: the interpolation between table points must not
let the SISO check pass what the MIMO checker then fails by a hair."""
FREE = 1e6
"""Table value where a spec asks nothing of a member (outside its band, or where the other
form of the bound applies): far above any sensitivity of a stable loop."""
EXCHANGE_ROUNDS = 2
"""Times the MIMO checker's worst plant is added to the design members after a failed MIMO
check, before the order is given up."""
REFINE_ROUNDS = 2
"""Times the channel of the MIMO checker's worst element is designed again (as the last
loop, the others fixed) after a failed MIMO check."""
MAX_ORDERS = 3
"""Loop orders tried at most when the order is not given (the bandwidth order first)."""
MIN_LOOP_BUDGET = 15.0
"""Seconds a loop is given at least (a retry is not started with less), within the time
left."""
MIN_LOOP_SECONDS = 3.0
"""A loop is not started with less time left than this: the run ends not found instead of
overrunning the time limit."""
HEURISTIC_RELAX_DB = 1.0
CLOSED_BELOW = 0.05
"""Loop k's bounds take the later loops as ideally closed where each of them must keep its
sensitivity below this (−26 dB), as open elsewhere.  Near a later loop's crossover neither
is a model of it (its |t_ll| and |s_ll| are both near 1 and the specs bound only the
latter), so the rows there are stated again at the last loop, where they are exact."""


@dataclass(frozen=True)
class SequentialResult:
    """A sequential design certified on the full MIMO loop.

    Attributes
    ----------
    design : MimoDesign
        Channels in plant order.
    certificate : MimoCertificate
        The MIMO checker's, passed.
    loops : tuple of SynthesisResult
        The SISO engine's result of each loop, in design order.
    order : tuple of int
        The channels (0-based) in the order designed.
    elapsed : float
        Seconds.
    order_source : str
        ``"file"``, ``"argument"`` or ``"bandwidth"`` (chosen: highest bandwidth first).
    attempts : tuple of dict
        Every order tried before this one and why it ended (``order`` 1-based).
    notes : tuple of str
        Spec elements and bands the sequential bounds could not state (left to the MIMO
        checker, which passed them).
    method : str
        ``"sequential"`` (the loops' design as it is), ``"sequential + joint polish"`` (the
        loops' best design polished jointly, :mod:`qftsynth.mimo.polish`) or ``"joint"``
        (decentralised loops polished jointly; ``loops`` and ``order`` then describe the
        decentralised start).
    polish : tuple of dict
        The joint polish's rounds when it ran (:class:`qftsynth.mimo.polish.PolishResult`).
    loop_problems : tuple of Problem
        The SISO problem (equivalent plants and bounds) each of ``loops`` was designed on,
        in design order; empty when ``loops`` is.  Kept for the loops' Nichols charts
        (:func:`qftsynth.mimo.figures.sequential_nichols`).
    """

    design: MimoDesign
    certificate: MimoCertificate
    loops: tuple
    order: tuple[int, ...]
    elapsed: float
    order_source: str = "bandwidth"
    attempts: tuple[dict, ...] = ()
    notes: tuple[str, ...] = ()
    method: str = "sequential"
    polish: tuple[dict, ...] = ()
    loop_problems: tuple = ()

    @property
    def hf_gains_db(self) -> tuple[float, ...]:
        """High-frequency gain of each channel in plant order (dB): the ratio of the
        leading coefficients of the returned design's channels (what the SISO engine
        reports for a loop)."""
        return tuple(
            20.0
            * math.log10(
                abs(
                    np.trim_zeros(np.asarray(ch.num, float), "f")[0]
                    / np.trim_zeros(np.asarray(ch.den, float), "f")[0]
                )
            )
            for ch in self.design.channels
        )


# -- members and equivalent plants ---------------------------------------------------------


def _label(problem: MimoProblem, env: dict) -> str:
    if "_model" in env:
        return problem.plant.names[env["_model"]]
    return ", ".join(f"{k}={env[k]:.6g}" for k in sorted(problem.plant.intervals)) or "nominal"


def _is_zero(sys) -> bool:
    return not np.any(np.asarray(sys.num[0][0], dtype=float))


def _poly(c) -> str:
    c = [float(x) for x in np.atleast_1d(np.asarray(c, dtype=float))]
    n = len(c) - 1
    return " + ".join(f"({x!r})*s^{n - i}" if n - i else f"({x!r})" for i, x in enumerate(c))


def _text(sys, w_top: float = 1e5) -> str:
    """A SISO transfer function as an expression with exact coefficients.  Leading
    numerator coefficients that are round-off of a cancelled term are dropped: those whose
    term is negligible against the numerator even at ``w_top`` rad/s (a legitimately small
    leading coefficient of a high-degree polynomial is not round-off)."""
    num = np.atleast_1d(np.asarray(sys.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(sys.den[0][0], dtype=float))
    while num.size > 1:
        deg = num.size - 1
        if num[0] != 0 and (
            w_top <= 0 or abs(num[0]) * w_top**deg > 1e-12 * abs(np.polyval(num, 1j * w_top))
        ):
            break
        num = num[1:]
    if num.size > den.size:  # cannot happen for the proper plants accepted; be explicit
        raise InputError("an equivalent plant came out improper", key="plant")
    return f"({_poly(num)})/({_poly(den)})"


def _reduced(sys):
    """``minreal`` of ``sys``.  It cancels the pairs the products of elements and controllers
    repeat (the integrators of the controllers closed before, the shared poles): left in,
    a near-cancelled pair is a hidden mode no controller can move.  Its accuracy is checked
    against the frequency-domain plant where the plant is used (:func:`_stage`)."""
    return sys.minreal()


def _matched_text(sys, omega: np.ndarray, target: np.ndarray) -> str:
    """:func:`_text` with as many leading numerator coefficients dropped as still match the
    frequency-domain equivalent plant ``target`` on ``omega`` (to 1e-7 relative): the
    round-off left where a product of elements cancels a term is not always small against
    the polynomial's other coefficients, and kept it would be a spurious high-frequency
    gain beyond the grid."""
    import control

    num = np.atleast_1d(np.asarray(sys.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(sys.den[0][0], dtype=float))
    s = 1j * omega
    scale = np.maximum(np.abs(target), 1e-300)

    def err(c: np.ndarray) -> float:
        return float(np.max(np.abs(np.polyval(c, s) / np.polyval(den, s) - target) / scale))

    tol = max(1e-7, 10 * err(num))  # as good as the full numerator (round-off included)
    best = num
    for drop in range(1, num.size):
        if not err(num[drop:]) <= tol:
            break
        best = num[drop:]
    return (
        _text(control.tf(list(best), list(den)), 0.0) if best.size < num.size else _text(sys, 0.0)
    )


def _closed(G: list, k: int, through) -> list:
    """The plant of the channels other than ``k`` once loop ``k`` is closed:
    ``G_ab − G_ak·through·G_kb``, ``through`` the loop's map from its input disturbance back
    to its command (SISO transfer-function arithmetic, minreal)."""
    keep = [a for a in range(len(G)) if a != k]
    return [
        [
            G[a][b]
            if _is_zero(G[a][k]) or _is_zero(G[k][b])
            else _reduced(G[a][b] - G[a][k] * through * G[k][b])
            for b in keep
        ]
        for a in keep
    ]


def _close_loop(G: list, k: int, c) -> list:
    """The plant of the channels other than ``k`` after closing loop ``k`` with ``c``:
    ``G_ab − G_ak·c·G_kb/(1 + c·G_kk)``."""
    return _closed(G, k, c / (1 + c * G[k][k]))


def _close_ideally(G: list, k: int) -> list | None:
    """The same with loop ``k`` at infinite gain (``y_k = 0``): ``G_ab − G_ak·G_kb/G_kk``;
    None when ``G_kk`` is zero (the loop cannot be closed)."""
    if _is_zero(G[k][k]):
        return None
    return _closed(G, k, 1 / G[k][k])


def _tf_response(sys, omega: np.ndarray) -> np.ndarray:
    s = 1j * omega
    return np.polyval(np.asarray(sys.num[0][0], float), s) / np.polyval(
        np.asarray(sys.den[0][0], float), s
    )


# -- frequency-domain maps of partly closed loops ------------------------------------------


def scenario_maps(P: np.ndarray, gains: np.ndarray, ideal: np.ndarray) -> dict[str, np.ndarray]:
    """The four closed-loop maps with some loops at finite gain and some ideally closed.

    Solves, per frequency, ``y = P·u + d`` with ``u_i = v_i − g_i·y_i`` for a finite-gain
    loop (``g_i = 0``: open) and ``y_i = 0`` for an ideally closed one (the limit
    ``c_i → ∞``).

    Parameters
    ----------
    P : ndarray, shape (..., n, n)
    gains : ndarray, shape (..., n)
        ``c_i(jω)`` (ignored where ``ideal``).
    ideal : ndarray of bool, shape (n,)

    Returns
    -------
    dict
        ``S = ∂y/∂d``, ``T = I − S``, ``SP = ∂y/∂v``, ``CS = −∂u/∂d``, each (..., n, n).
    """
    n = P.shape[-1]
    shape = P.shape[:-2]
    eye = np.eye(n)
    M = np.zeros(shape + (2 * n, 2 * n), dtype=complex)
    M[..., :n, :n] = eye
    M[..., :n, n:] = -P
    g = np.where(ideal, 0.0, gains)
    for i in range(n):
        if ideal[i]:
            M[..., n + i, i] = 1.0
        else:
            M[..., n + i, i] = g[..., i]
            M[..., n + i, n + i] = 1.0
    rhs = np.zeros(shape + (2 * n, 2 * n), dtype=complex)
    rhs[..., :n, :n] = eye
    rhs[..., n:, n:] = np.diag((~ideal).astype(float))
    X = np.linalg.solve(M, rhs)
    S = X[..., :n, :n]
    return {"S": S, "T": eye - S, "SP": X[..., :n, n:], "CS": -X[..., n:, :n]}


# -- loop order ----------------------------------------------------------------------------


def bandwidths(problem: MimoProblem) -> list[float]:
    """Each channel's bandwidth as its diagonal sensitivity specs demand it (rad/s; 0 when no
    spec on ``s_ii`` asks for sensitivity reduction).

    At the highest frequency ω* where the tightest bound on ``|s_ii|`` is below −3 dB, the
    estimate is ``ω*·(1/√2)/|W(ω*)|``: the −3 dB crossing itself when the bound crosses it,
    and its extrapolation with the 20 dB/decade slope of a type-1 loop when the bound's band
    ends first (``|s_ii| <= 0.3ω`` on [0, 1] gives 2.36 rad/s)."""
    omega = _grid(problem, 800)
    out = []
    for i in range(problem.size):
        b = np.full(omega.shape, np.inf)
        for s in problem.specs:
            if s.map == "S" and (i, i) in s.elements:
                b = np.minimum(b, _bound_on(s, omega))
        low = np.flatnonzero(b < 1 / math.sqrt(2))
        if not low.size:
            out.append(0.0)
            continue
        f = low[-1]
        out.append(float(omega[f] / math.sqrt(2) / b[f]))
    return out


def loop_order(problem: MimoProblem) -> tuple[tuple[int, ...], str]:
    """The order of the loops: ``[controller] order`` when given, else the highest
    bandwidth first (:func:`bandwidths`; ties in channel order), as Horowitz recommends: the
    fastest loop is then designed with the others open where they have no gain yet."""
    ctrl = problem.controller
    if ctrl is not None and ctrl.order is not None:
        return ctrl.order, "file"
    bw = bandwidths(problem)
    return tuple(sorted(range(problem.size), key=lambda i: (-bw[i], i))), "bandwidth"


def _candidate_orders(first: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The bandwidth order, then the orders closest to it (fewest positions changed): the
    single transpositions of it, in lexicographic order.  Only those are generated (not the
    n! permutations), as :data:`MAX_ORDERS` never reaches past them."""
    n = len(first)
    rest = set()
    for a in range(n):
        for b in range(a + 1, n):
            p = list(first)
            p[a], p[b] = p[b], p[a]
            rest.add(tuple(p))
    return [first] + sorted(rest)[: MAX_ORDERS - 1]


# -- the SISO problem of one loop ----------------------------------------------------------


@dataclass
class _Loop:
    """What the stage of loop k builds: models, their labels and the SISO specs' tables."""

    models: list[str] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    member_of: list[int] = field(default_factory=list)  # design member of each model
    kind_of: list[str] = field(default_factory=list)  # "open", "closed" or "exact"
    p_eq: list[np.ndarray] = field(default_factory=list)  # numeric equivalent plant
    specs: list[tuple] = field(default_factory=list)
    """(kind, name, table (n_models, n_freq), restated, element key, off-diagonal) of each
    SISO spec; ``restated`` marks the last loop's sufficient bounds on earlier rows'
    elements, the key ``(spec index, label)`` names the MIMO element."""


def _s_bounds(problem: MimoProblem, omega: np.ndarray, perm: tuple[int, ...]) -> np.ndarray:
    """``b_lj``: the bound the specs put on ``|s_lj|`` (design order), inf where none:
    from S specs, T's off-diagonal (``t_lj = −s_lj``) and T's diagonal (``|s_jj| <= 1 + b``)."""
    n = problem.size
    inv = {c: k for k, c in enumerate(perm)}
    b = np.full((n, n, omega.size), np.inf)
    for s in problem.specs:
        if s.map not in ("S", "T"):
            continue
        w = _bound_on(s, omega)
        for i, j in s.elements:
            a, c = inv[i], inv[j]
            v = w if (s.map == "S" or a != c) else 1.0 + w
            b[a, c] = np.minimum(b[a, c], v)
    return b


def _table_of(
    W: np.ndarray, const: np.ndarray, slope: np.ndarray, where: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(W − |const|)/|slope|`` where ``where``, FREE elsewhere, and the mask of points where
    the sufficient form cannot hold (``|const| >= W``)."""
    shrink = 10 ** (-SHRINK_DB / 20)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = W * shrink - np.abs(const)
        val = room / np.maximum(np.abs(slope), 1e-300)
    bad = where & ~(room > 1e-9 * W)
    val = np.where(where & ~bad, np.clip(val, 1e-9, FREE), FREE)
    return val, bad


def _stage(
    problem: MimoProblem,
    perm: tuple[int, ...],
    k: int,
    members: list[dict],
    Ps: list[np.ndarray],
    Gtf: list[list],
    ctrl_resp: list[np.ndarray],
    omega: np.ndarray,
    b_S: np.ndarray,
    unproved: dict,
    notes: list[str],
    closed: bool = True,
) -> _Loop:
    """The SISO problem of loop ``k`` (design order), see the module docstring; without
    ``closed`` only the later loops open are modelled (and guide every frequency)."""
    n = problem.size
    last = k == n - 1
    inv = {c: a for a, c in enumerate(perm)}
    loop = _Loop()
    scen = ["exact"] if last else (["open", "closed"] if closed else ["open"])
    # per member: the equivalent plants (rational and numeric) and the scenario's alpha/beta
    per_model: list[tuple[int, str, np.ndarray]] = []  # (member, scenario, P permuted)
    peq_tf: list = []
    for m, env in enumerate(members):
        G = Gtf[m]  # the reduced plant of loops k..n (rational), design order
        P = Ps[m]
        for sc in scen:
            if sc in ("open", "exact"):
                peq = G[0][0]
            else:
                H: list | None = G
                for _ in range(1, len(G)):
                    H = _close_ideally(H, 1) if H is not None else None
                if H is None:
                    notes.append(
                        f"loop {k + 1}: {_label(problem, env)}: a later loop cannot "
                        "be closed ideally (zero diagonal element); only the open "
                        "equivalent plant is used"
                    )
                    continue
                peq = H[0][0]
            if _is_zero(peq):
                raise NotFoundError(
                    f"loop {k + 1} (channel {perm[k] + 1}): the equivalent plant is zero at "
                    f"{_label(problem, env)}",
                    reason=f"loop {k + 1}: zero equivalent plant",
                )
            loop.models.append(_text(peq, 10 * problem.check.omega_max))
            peq_tf.append(peq)
            loop.names.append(
                f"{_label(problem, env)}; later loops {sc}"
                if sc != "exact"
                else _label(problem, env)
            )
            loop.member_of.append(m)
            loop.kind_of.append(sc)
            per_model.append((m, sc, P))
    n_models = len(loop.models)
    # gains of the scenario: earlier loops their controllers, later ones open or ideal
    tables: dict[tuple, np.ndarray] = {}
    for idx, (m, sc, P) in enumerate(per_model):
        gains = np.zeros((omega.size, n), dtype=complex)
        for a in range(k):
            gains[:, a] = ctrl_resp[a]
        ideal = np.zeros(n, dtype=bool)
        if sc == "closed":
            ideal[k + 1 :] = True
        zero = scenario_maps(P, gains, ideal)
        ideal_k = ideal.copy()
        ideal_k[k] = True
        inf = scenario_maps(P, gains, ideal_k)
        peq_num = zero["SP"][:, k, k]
        loop.p_eq.append(peq_num)
        from ..expr import parse_expression

        loop.models[idx] = _matched_text(peq_tf[idx], omega, peq_num)
        rat = parse_expression(loop.models[idx]).frequency_response(omega)
        gap = float(np.max(np.abs(rat - peq_num) / np.maximum(np.abs(peq_num), 1e-300)))
        if not gap <= 1e-5:
            # the rational arithmetic lost the plant (it is what the SISO engine designs on)
            notes.append(
                f"loop {k + 1}: the equivalent plant of {loop.names[idx]} differs "
                f"from the frequency-domain one by {gap:.2g} (relative)"
            )
        D_coef = None
        if sc == "closed":
            # Horowitz's coupling coefficients Q·π'_kl from the open-later-loops plant G
            openg = scenario_maps(P, gains, np.zeros(n, dtype=bool))
            G_RR = openg["SP"][:, k:, k:]
            Pi = np.linalg.inv(G_RR)
            D_coef = np.abs(Pi[:, 0, :] / Pi[:, 0, :1])  # |Q·π'_kl|, l in R (l = k gives 1)
        for si, s in enumerate(problem.specs):
            W_all = _bound_on(s, omega)
            for i, j in s.elements:
                a, c = inv[i], inv[j]
                label = s.element_label((i, j))
                key = (si, label)
                if not last and a != k:
                    continue  # later rows: their own loops; earlier rows: the last loop
                where = np.isfinite(W_all)
                if last and a != k:
                    where = where & unproved.get(key, np.ones(omega.size, bool))
                if not where.any():
                    continue
                W = np.where(where, W_all, 1.0)
                c_inf = inf[s.map][:, a, c]
                c_zero = zero[s.map][:, a, c]
                beta = c_zero - c_inf
                s_like = s.map == "S" or (s.map == "T" and a != c)
                if not last:
                    # the scenario of the later loops that the specs make plausible: ideally
                    # closed where every later loop must reduce its sensitivity well below 1
                    # (b_ll < CLOSED_BELOW), open elsewhere (the closed form's Q_k is no
                    # model of a loop without gain: it may even be biproper)
                    later = np.arange(k + 1, n)
                    closed_here = np.all(b_S[later, later] < CLOSED_BELOW, axis=0) & closed
                    where = where & (closed_here if sc == "closed" else ~closed_here)
                    if not where.any():
                        continue
                    W = np.where(where, W_all, 1.0)
                # where loop k is not asked for sensitivity reduction (|s_kk| may be 1)
                # a bound below 1 on its sensitivity is an artefact of the later loops
                # taken as ideally closed: those frequencies are deferred to the last loop
                own = ~(b_S[k, k] < 1.0)
                if sc == "closed" and s_like and a == k and D_coef is not None:
                    # the disturbance-type bound: the later rows' bounds b_lj
                    bl = b_S[k + 1 :, c, :].T  # (n_freq, n−k−1)
                    missing = ~np.isfinite(bl) & (D_coef[:, 1:] > 0)
                    D = np.sum(np.where(np.isfinite(bl), D_coef[:, 1:] * bl, 0.0), axis=1)
                    val, bad = _table_of(W, c_inf, np.abs(beta) + D, where)
                    defer = where & own & ((val < 1.0) | bad) & (a != c)
                    val = np.where(defer, FREE, val)
                    _add(
                        tables, (s.name, label, "S", False, key, a != c), idx, n_models, omega, val
                    )
                    gap = where & (missing.any(axis=1) | bad | defer)
                    unproved[key] = unproved.get(key, np.zeros(omega.size, bool)) | gap
                    continue
                if not last:
                    # other maps of row k, and every map in the open scenario: an idealised
                    # scenario, not a bound (the coupling is not bounded here), so the last
                    # loop states them again
                    unproved[key] = unproved.get(key, np.zeros(omega.size, bool)) | where
                # exact (last loop) or idealised (a scenario): |c_inf + beta·S_k| <= W, in
                # S form where |c_inf| is the smaller constant, else in T form
                # (m = c_zero − beta·T_k)
                use_s = np.abs(c_inf) <= np.abs(c_zero)
                # an idealised scenario only guides loop k (the last loop states these
                # elements again): its bound is relaxed by HEURISTIC_RELAX_DB, as the
                # scenario differs from the final loop by the coupling
                Wr = W
                if not last:
                    # ... where a later loop must have gain (the open scenario is then
                    # not the final loop); where none must, the scenario is close to it
                    later = np.arange(k + 1, n)
                    some_gain = np.any(b_S[later, later] < 1.0, axis=0)
                    if sc == "closed" or a != c:
                        some_gain = np.ones(omega.size, dtype=bool)
                    Wr = np.where(some_gain, W * 10 ** (HEURISTIC_RELAX_DB / 20), W)
                vs, bs = _table_of(Wr, c_inf, beta, where & use_s)
                vt, bt = _table_of(Wr, c_zero, beta, where & ~use_s)
                if not last and a != c:
                    vs = np.where(own & (vs < 1.0), FREE, vs)
                    vt = np.where(own & (vt < 1.0), FREE, vt)
                    bs, bt = bs & ~own, bt & ~own
                again = last and a != k
                if np.any(where & use_s):
                    _add(tables, (s.name, label, "S", again, key, a != c), idx, n_models, omega, vs)
                if np.any(where & ~use_s):
                    _add(tables, (s.name, label, "T", again, key, a != c), idx, n_models, omega, vt)
                bad = bs | bt
                if last and bad.any():
                    w_bad = omega[bad]
                    notes.append(
                        f"{s.name} {label} at {_label(problem, members[m])}: the "
                        f"sequential bound cannot hold on {w_bad.min():.3g}.."
                        f"{w_bad.max():.3g} rad/s (left to the MIMO checker)"
                    )
    for (name, label, form, again, key, off), table in tables.items():
        loop.specs.append(
            (
                "output_disturbance" if form == "S" else "stability",
                f"{name} ({label}, {form} form)",
                table,
                again,
                key,
                off,
            )
        )
    return loop


def _add(
    tables: dict, key: tuple, row: int, n_models: int, omega: np.ndarray, val: np.ndarray
) -> None:
    t = tables.setdefault(key, np.full((n_models, omega.size), FREE))
    t[row] = np.minimum(t[row], val)


def _siso_problem(
    problem: MimoProblem,
    perm: tuple[int, ...],
    k: int,
    loop: _Loop,
    omega: np.ndarray,
    folder: Path,
) -> object:
    """The loop's SISO problem (``qftsynth-problem/1``) with its bound tables in ``folder``."""
    from ..problem import problem_from_dict

    ctrl = problem.controller
    assert ctrl is not None
    channel = perm[k]
    structure = ctrl.structures[channel]
    params = {p: list(v) for p, v in ctrl.params.items() if p in structure.parameters}
    specs = []
    for q, (kind, name, table, *_) in enumerate(loop.specs):
        path = folder / f"loop{k + 1}-spec{q}.csv"
        header = "omega," + ",".join(f"m{r}" for r in range(table.shape[0]))
        rows = "\n".join(
            f"{float(w)!r}," + ",".join(f"{v:.17g}" for v in table[:, f])
            for f, w in enumerate(omega)
        )
        path.write_text(header + "\n" + rows + "\n")
        specs.append(
            {
                "kind": kind,
                "name": name,
                "band": [float(omega[0]), float(omega[-1])],
                "bound": [{"table": path.name, "column": f"m{r}"} for r in range(table.shape[0])],
            }
        )
    nominal = 0
    data: dict[str, object] = {
        "format": "qftsynth-problem/1",
        "name": f"{problem.name}-loop{k + 1}",
        "plant": {"models": loop.models, "names": loop.names, "nominal": nominal},
        "frequencies": {
            "design": list(problem.design_frequencies),
            "check": {"min": float(omega[0]), "max": float(omega[-1]), "points": SISO_CHECK_POINTS},
        },
        "spec": specs or [{"kind": "output_disturbance", "bound": FREE, "name": "stability only"}],
        "controller": {"structure": structure.text, "params": params},
    }
    try:
        return problem_from_dict(data, base=folder)
    except InputError as err:
        raise err.located(key_prefix=f"loop {k + 1} (channel {channel + 1})") from None


def _run_loop(siso, k: int, channel: int, seed: int, budget: float):
    """One loop by the SISO engine.  Its infeasibility proof is one for the loop's sufficient
    bounds only, so it is reported as not found, with the loop and the engine's reason."""
    from ..errors import InfeasibleError, SolverError
    from ..synth import run_synthesis

    where = f"loop {k + 1} (channel {channel + 1})"
    try:
        return run_synthesis(siso, seed=seed, time_limit=budget)
    except InfeasibleError as err:
        raise NotFoundError(
            f"{where}: its SISO problem is infeasible as translated ({err}); the sequential "
            "bounds are sufficient conditions, so this proves nothing for the MIMO problem",
            reason=f"{where}: SISO problem infeasible as translated (sufficient bounds): "
            f"{getattr(err, 'reason', err)}",
            tried=[f"{where} by the SISO engine"],
        ) from None
    except SolverError as err:
        raise NotFoundError(
            f"{where} not found: {err}",
            reason=f"{where}: {getattr(err, 'reason', err)}",
            tried=[f"{where} by the SISO engine", *err.tried],
        ) from None


def _check_supported(problem: MimoProblem) -> None:
    if problem.tracking_specs:
        # the loops are designed on the problem without them (qftsynth.mimo.tracking)
        raise InputError(
            "tracking specs (map FT) are designed by synthesize_mimo: the loops first, "
            "then the prefilter",
            key="spec",
        )
    if problem.controller is None:
        raise InputError(
            "sequential synthesis needs [controller] structure (one per channel)", key="controller"
        )
    if not problem.design_frequencies:
        raise InputError("sequential synthesis needs [frequencies] design", key="frequencies")


def _setup(problem: MimoProblem, perm: tuple[int, ...], members: list[dict]):
    """The grid, the later rows' S bounds, the members' responses and rational plants, all
    in design order ``perm``."""
    omega = _grid(problem, TABLE_POINTS)
    b_S = _s_bounds(problem, omega, perm)
    Ps = [_response(problem, env, omega)[:, list(perm)][:, :, list(perm)] for env in members]
    Gtf = []
    for env in members:
        P = _tf_matrix(problem, env)
        Gtf.append([[P[i][j] for j in perm] for i in perm])
    return omega, b_S, Ps, Gtf


def _channel_tf(result):
    import control

    return control.tf(
        list(map(float, result.design.controller.num)),
        list(map(float, result.design.controller.den)),
    )


def _design_of(problem: MimoProblem, by_channel: dict, perm: tuple[int, ...]) -> MimoDesign:
    n = problem.size
    return mimo_design_from_dict(
        {
            "format": "qftsynth-mimo-design/1",
            "problem": problem.name,
            "name": f"{problem.name}_sequential",
            "description": "sequential design, loop order "
            + "-".join(str(c + 1) for c in perm)
            + ", qftsynth.mimo.sequential",
            "controller": {
                "diagonal": [
                    {
                        "num": list(map(float, by_channel[i].design.controller.num)),
                        "den": list(map(float, by_channel[i].design.controller.den)),
                    }
                    for i in range(n)
                ]
            },
            "parameters": {
                f"channel{i + 1}": dict(by_channel[i].design.parameters.get("controller", {}))
                for i in range(n)
            }
            | {"order": [c + 1 for c in perm]},
        }
    )


def _redesign(
    problem: MimoProblem,
    by_channel: dict,
    channel: int,
    members: list[dict],
    *,
    deadline: float,
    seed: int,
    notes: list[str],
):
    """Design ``channel`` again as the last loop, every other channel fixed: its row and
    column are then exact, the other elements restated by their sufficient bounds (or, when
    those leave the loop no room, left to the MIMO checker).  Returns ``(result, SISO
    problem)`` as :func:`_design_loop`."""
    n = problem.size
    perm = tuple([c for c in range(n) if c != channel] + [channel])
    omega, b_S, Ps, Gtf = _setup(problem, perm, members)
    ctrl_resp: list[np.ndarray] = []
    for k in range(n - 1):
        ck = _channel_tf(by_channel[perm[k]])
        ctrl_resp.append(_tf_response(ck, omega))
        Gtf = [_close_loop(G, 0, ck) for G in Gtf]
    with tempfile.TemporaryDirectory(prefix="qftsynth-mimo-") as tmp:
        return _design_loop(
            problem,
            perm,
            n - 1,
            members,
            Ps,
            Gtf,
            ctrl_resp,
            omega,
            b_S,
            {},
            notes,
            Path(tmp),
            deadline=deadline,
            seed=seed,
        )


def _design_loop(
    problem: MimoProblem,
    perm: tuple[int, ...],
    k: int,
    members: list[dict],
    Ps,
    Gtf,
    ctrl_resp,
    omega,
    b_S,
    unproved: dict,
    notes: list[str],
    folder: Path,
    *,
    deadline: float,
    seed: int,
):
    """Loop ``k`` of ``perm``: its SISO problem, by the SISO engine.  Returns ``(result,
    SISO problem)``: the problem the returned result was designed on (a retry's, when the
    first problem was not found)."""
    n = problem.size
    loop = _stage(problem, perm, k, members, Ps, Gtf, ctrl_resp, omega, b_S, unproved, notes)
    siso = _siso_problem(problem, perm, k, loop, omega, folder)
    left = deadline - time.monotonic()
    if left < MIN_LOOP_SECONDS:
        raise NotFoundError(
            f"loop {k + 1} (channel {perm[k] + 1}): the time limit was reached "
            "before it could be designed",
            reason=f"loop {k + 1} (channel {perm[k] + 1}): time limit reached before the loop",
        )
    share = n - k
    if k == n - 1 and any(x[3] for x in loop.specs):
        share = 2  # room for the retry below
    coupling = [x for x in loop.specs if x[5]] if k < n - 1 else []
    if coupling:
        share = n - k + 1  # room for the retry below
    # a loop gets at least MIN_LOOP_BUDGET, but never more than the time left: the limit
    # is the user's, and the MIMO check after the loops needs its share too
    budget = min(left, max(MIN_LOOP_BUDGET, left / share))

    def _again(changed) -> tuple:
        # the loop once more, with what is left of the time shared with the later loops
        rest = deadline - time.monotonic()
        again = _siso_problem(problem, perm, k, changed, omega, folder)
        return _run_loop(
            again, k, perm[k], seed, min(rest, max(MIN_LOOP_BUDGET, rest / (n - k)))
        ), again

    try:
        return _run_loop(siso, k, perm[k], seed, budget), siso
    except NotFoundError as err:
        if k < n - 1 and deadline - time.monotonic() >= MIN_LOOP_BUDGET:
            # without the later loops ideally closed: the equivalent plants of that
            # scenario may be what no controller of the structure stabilises (they are not
            # needed for the MIMO loop's stability), and their bounds are sufficient only
            open_loop = _stage(
                problem,
                perm,
                k,
                members,
                Ps,
                Gtf,
                ctrl_resp,
                omega,
                b_S,
                unproved,
                notes,
                closed=False,
            )
            notes.append(
                f"loop {k + 1} (channel {perm[k] + 1}) was not found with the later "
                f"loops also taken as ideally closed ({err.reason}); designed on "
                "the later loops open, its rows stated again by the last loop"
            )
            try:
                return _again(open_loop)
            except NotFoundError as again:
                # not that either: the retry without the coupling bounds below is next
                err = again
        if coupling and deadline - time.monotonic() >= MIN_LOOP_BUDGET:
            # the coupling bounds of an intermediate loop depend on how the loops before
            # it were designed (and on the later ones): deferred, the last loop states
            # them exactly or by their sufficient bounds
            loop.specs = [x for x in loop.specs if not x[5]]
            for x in coupling:
                unproved[x[4]] = np.ones(omega.size, dtype=bool)
            notes.append(
                f"loop {k + 1} (channel {perm[k] + 1}) was not found with its "
                f"coupling bounds ({err.reason}); designed without them, the last "
                "loop states them"
            )
            return _again(loop)
        restated = [x for x in loop.specs if x[3]]
        if not restated or deadline - time.monotonic() < MIN_LOOP_BUDGET:
            raise
        # the restated bounds of earlier rows are sufficient, not necessary (the triangle
        # inequality): without them those elements are the MIMO checker's to decide
        loop.specs = [x for x in loop.specs if not x[3]]
        notes.append(
            f"loop {k + 1} (channel {perm[k] + 1}) was not found with the "
            f"sufficient bounds restated for {len(restated)} element(s) of other "
            f"rows ({err.reason}); designed without them, those elements left to "
            "the MIMO checker"
        )
        siso = _siso_problem(problem, perm, k, loop, omega, folder)
        return _run_loop(siso, k, perm[k], seed, deadline - time.monotonic()), siso


def _one_order(
    problem: MimoProblem,
    perm: tuple[int, ...],
    members: list[dict],
    *,
    deadline: float,
    seed: int,
    notes: list[str],
):
    """Design the loops in the order ``perm``; returns (design, loops, their SISO
    problems)."""
    n = problem.size
    omega, b_S, Ps, Gtf = _setup(problem, perm, members)
    unproved: dict = {}
    loops: list = []
    sisos: list = []
    ctrl_resp: list[np.ndarray] = []
    with tempfile.TemporaryDirectory(prefix="qftsynth-mimo-") as tmp:
        for k in range(n):
            r, siso = _design_loop(
                problem,
                perm,
                k,
                members,
                Ps,
                Gtf,
                ctrl_resp,
                omega,
                b_S,
                unproved,
                notes,
                Path(tmp),
                deadline=deadline,
                seed=seed,
            )
            loops.append(r)
            sisos.append(siso)
            ck = _channel_tf(r)
            ctrl_resp.append(_tf_response(ck, omega))
            if k < n - 1:
                Gtf = [_close_loop(G, 0, ck) for G in Gtf]
    by_channel = {perm[k]: loops[k] for k in range(n)}
    return _design_of(problem, by_channel, perm), loops, sisos


def _mimo_why(cert: MimoCertificate) -> str:
    worst = cert.worst
    if worst is not None and not worst.met:
        return (
            f"the MIMO check failed: {worst.name} ({worst.label}) exceeded by "
            f"{worst.worst_excess_db:.3f} dB at {worst.at_omega:.4g} rad/s, "
            f"{worst.at_plant}"
        )
    return f"the MIMO check failed: {cert.stability.unstable_plants} sampled plants unstable"


def synthesize_sequential(
    problem: MimoProblem,
    *,
    time_limit: float = 300.0,
    seed: int = 0,
    order: tuple[int, ...] | None = None,
    polish: bool = True,
    loops_share: float = 1.0,
) -> SequentialResult:
    """Design the loops one at a time and certify the diagonal controller on the MIMO loop.

    Parameters
    ----------
    problem : MimoProblem
        With ``[controller] structure`` and ``[frequencies] design``; specs on any map.
    time_limit : float
        Seconds for the whole design (shared by the loops, and the orders tried).
    seed : int
        Seed of the SISO engine's multi-starts.
    order : tuple of int, optional
        0-based channels in design order; default ``[controller] order``, else the
        highest bandwidth first (:func:`loop_order`), and then up to :data:`MAX_ORDERS`
        orders when one fails.
    polish : bool
        When no order gives a certified design but one gave a design the MIMO checker
        failed, polish the best of them jointly on the full MIMO maps
        (:func:`qftsynth.mimo.polish.polish_design`) with the time left.
    loops_share : float
        Fraction of ``time_limit`` the orders may use before the polish (1: all of it; the
        polish then runs only on what they leave).

    Returns
    -------
    SequentialResult
        Only when :func:`check_mimo` passes the design.

    Raises
    ------
    InputError
        A problem the sequential synthesis cannot take (no structure, no design
        frequencies), or a bad ``order``.
    NotFoundError
        No order gave a certified design: the reason names the order, the loop and why
        (the SISO engine's reason, or the MIMO checker's worst element).  Never an
        infeasibility: the sequential bounds are sufficient, not necessary.
    """
    try:
        _check_supported(problem)
        if order is not None:
            order = tuple(int(x) for x in order)
            if sorted(order) != list(range(problem.size)):
                raise InputError(
                    f"must be a permutation of the {problem.size} channels", key="order"
                )
    except InputError as err:
        raise err.located(file=str(problem.path) if problem.path else None) from None
    why = unsupported_plant(problem, "sequential")
    if why:
        raise NotFoundError(why, reason=why, tried=[why])
    t0 = time.monotonic()
    final = t0 + float(time_limit)
    deadline = t0 + float(time_limit) * min(1.0, max(0.0, float(loops_share)))
    if order is not None:
        orders, source = [order], "argument"
    else:
        first, source = loop_order(problem)
        orders = [first] if source == "file" else _candidate_orders(first)
    labels, envs = plant_sample(problem)
    attempts: list[dict] = []
    best = None
    best_worst = math.inf
    best_of: tuple = ()
    for perm in orders:
        if attempts and deadline - time.monotonic() < MIN_LOOP_BUDGET * problem.size:
            break
        members = design_members(problem)
        for rnd in range(EXCHANGE_ROUNDS + 1):
            notes: list[str] = []
            try:
                design, loops, sisos = _one_order(
                    problem, perm, members, deadline=deadline, seed=seed, notes=notes
                )
            except NotFoundError as err:
                attempts.append(
                    {
                        "order": [c + 1 for c in perm],
                        "outcome": "not_found",
                        "reason": err.reason,
                        "exchange_round": rnd,
                    }
                )
                break
            except np.linalg.LinAlgError as err:
                # an ideally closed block singular at a grid frequency (a jω-axis zero): this
                # order's equivalent plants do not exist there — a reason, not a crash
                attempts.append(
                    {
                        "order": [c + 1 for c in perm],
                        "outcome": "not_found",
                        "reason": f"equivalent plants of this order not defined on "
                        f"the grid ({err})",
                        "exchange_round": rnd,
                    }
                )
                break
            cert = check_mimo(problem, design, deadline=final)
            # refinement (none when the check passed): the loop owning the worst element
            # designed again as the last one, the others fixed (its row and column then exact)
            by_channel = {perm[k]: loops[k] for k in range(problem.size)}
            siso_of = {perm[k]: sisos[k] for k in range(problem.size)}
            for _ in range(REFINE_ROUNDS):
                worst = cert.worst
                if (
                    worst is None
                    or worst.met
                    or cert.passed
                    or deadline - time.monotonic() < MIN_LOOP_BUDGET
                ):
                    break
                channel = worst.element[0]
                attempts.append(
                    {
                        "order": [c + 1 for c in perm],
                        "outcome": "mimo_check_failed",
                        "reason": _mimo_why(cert) + f"; channel {channel + 1} "
                        "designed again with the others fixed",
                        "exchange_round": rnd,
                    }
                )
                try:
                    r, siso = _redesign(
                        problem,
                        by_channel,
                        channel,
                        members,
                        deadline=deadline,
                        seed=seed,
                        notes=notes,
                    )
                except NotFoundError as err:
                    notes.append(f"channel {channel + 1} designed again: {err.reason}")
                    break
                by_channel[channel] = r
                siso_of[channel] = siso
                loops = [by_channel[c] for c in perm]
                sisos = [siso_of[c] for c in perm]
                design = _design_of(problem, by_channel, perm)
                cert = check_mimo(problem, design, deadline=final)
            if cert.passed:
                return SequentialResult(
                    design=design,
                    certificate=cert,
                    loops=tuple(loops),
                    order=perm,
                    elapsed=time.monotonic() - t0,
                    order_source=source,
                    attempts=tuple(attempts),
                    notes=tuple(dict.fromkeys(notes)),
                    loop_problems=tuple(sisos),
                )
            worst = cert.worst
            w_db = (
                worst.worst_excess_db if worst is not None and cert.stability.stable else math.inf
            )
            if best is None or w_db < best_worst:
                best, best_worst = design, w_db
                best_of = (tuple(loops), perm, list(notes), tuple(sisos))
            why = _mimo_why(cert)
            attempts.append(
                {
                    "order": [c + 1 for c in perm],
                    "outcome": "mimo_check_failed",
                    "reason": why,
                    "exchange_round": rnd,
                }
            )
            # the exchange: the checker's worst plant joins the design members
            if worst is None or worst.met or worst.at_plant_index < 0:
                break
            env = envs[worst.at_plant_index]
            if env in members or deadline - time.monotonic() < MIN_LOOP_BUDGET * problem.size:
                break
            members = members + [env]
    tried = [
        f"order {'-'.join(map(str, a['order']))}"
        + (f" (exchange round {a['exchange_round']})" if a["exchange_round"] else "")
        + f": {a['reason']}"
        for a in attempts
    ]
    last = attempts[-1]["reason"] if attempts else "no order could be tried in the time limit"
    rounds: tuple[dict, ...] = ()
    if polish and best is not None and final - time.monotonic() >= MIN_LOOP_SECONDS:
        start = [dict(best.parameters.get(f"channel{i + 1}", {})) for i in range(problem.size)]
        pr = polish_design(problem, start, deadline=final)
        rounds = pr.rounds
        tried += pr.tried()
        if pr.passed:
            assert pr.design is not None and pr.certificate is not None
            loops_b, perm_b, notes_b, sisos_b = best_of
            return SequentialResult(
                design=pr.design,
                certificate=pr.certificate,
                loops=loops_b,
                order=perm_b,
                elapsed=time.monotonic() - t0,
                order_source=source,
                attempts=tuple(attempts),
                notes=tuple(dict.fromkeys(notes_b)),
                method="sequential + joint polish",
                polish=rounds,
                loop_problems=sisos_b,
            )
        last = f"{last}; joint polish of the best design: {pr.reason}"
        best = pr.design or best
    raise NotFoundError(
        "sequential synthesis found no certified design; " + last,
        reason=last,
        tried=tried,
        best=best,
        report=NotFoundReport(
            extra={"attempts": attempts, "order_source": source, "polish": list(rounds)}
        ),
    )
