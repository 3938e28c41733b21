"""Joint MIMO polish: every channel's controller parameters in one nonlinear program.

The sequential synthesis (:mod:`qftsynth.mimo.sequential`) designs one loop at a time on
sufficient bounds; the triangle inequalities of those bounds can cost more than a tight
spec leaves.  The polish works on the full MIMO closed-loop maps instead: with
``C = diag(x_i/y_i)`` (``x_i``, ``y_i`` a channel's numerator and denominator at ``s = jω``),
``M = Y + P·X`` and ``I + P·C = M·Y⁻¹``, so

    S = Y·adj(M)/det(M),  T = I − S,  SP = Y·adj(M)·P/det(M),  CS = X·adj(M)/det(M)

— closed forms (cofactor expansion) in the controller coefficients, exact at each frequency
and plant, with no matrix inverse in the program.  The nonlinear program (casadi + IPOPT, as
the SISO engine's :mod:`qftsynth.synth.nlp`) has the channels' scaled parameters as
variables (log of a positive parameter) and one smooth row per design point (plant,
frequency) and bounded element::

    ln|num_ij|² − ln|det M|² − ln W² <= t      (phase 1: minimise t, the worst excess)
    ln|num_ij|² − ln|det M|² − ln W² <= −m     (phase 2: minimise Σ ln(HF gain of c_i))

Phase 1 finds the design with the most room on the design set from any start (the
sequential design, or the decentralised loops); phase 2 is the SISO engine's objective
(least high-frequency gain) with a margin ``m``.  After each solve an **exchange**: the
candidate is evaluated on a dense grid over the MIMO checker's plant sample (the same closed
forms, in numpy), the worst violating points of every element join the design set, and the
program is solved again; when the dense evaluation passes, the MIMO checker
(:func:`qftsynth.mimo.check.check_mimo`, unchanged and independent) decides.  Magnitude rows
do not imply closed-loop stability: a candidate the checker finds unstable is rejected and
the program is solved again in a smaller box around the last stable design (a trust region).
Only a design the checker passes is returned as passed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .check import MimoCertificate, check_mimo, plant_sample
from .design import MimoDesign, mimo_design_from_dict
from .members import _bound_on, _response, design_members
from .problem import MimoProblem

__all__ = [
    "PolishResult",
    "polish_design",
    "channel_structures",
    "closed_form_maps",
    "ComplexPair",
    "design_from_values",
]

DESIGN_POINTS = 40
"""Log-spaced frequencies of the initial design set over the check range (the problem's
design frequencies added)."""
SCREEN_POINTS = 1500
"""Log-spaced frequencies of the dense evaluation between solves."""
SCREEN_SAMPLES = 5
"""Grid points per interval parameter of the dense evaluation's extra plants (the checker's
``[check] samples`` when larger)."""
SCREEN_RANDOM = 60
"""Random members of the dense evaluation's extra plants, drawn with another seed than the
checker's
(:data:`SCREEN_SEED_OFFSET`): the polish screens the checker's plants and these."""
SCREEN_SEED_OFFSET = 1_000_003
ADD_PER_ELEMENT = 4
"""Worst violating frequencies (local maxima over frequency, each at its worst plant) of each
element added to the design set per exchange round."""
CLUSTER = 0.1
"""Half-width (decades) of the dense points added around a violating point."""
MARGIN_DB = 0.03
"""Phase 2's margin below every bound on the design set: the dense grid and the checker
then rarely find a peak between design points."""
FLOOR_DB = -0.3
"""Phase 1 stops pushing the worst excess below this (room enough; phase 2 then spends it)."""
TRUST = 3.0
"""Initial half-width of the box around the start (scaled parameters: ln of a positive
parameter), halved each time the checker finds a candidate unstable."""
MIN_TRUST = 0.02
MAX_TRUST = 12.0
TRUST_GROWTHS = 2
"""A phase-1 solve that ends above 0 dB with a parameter on the trust box (inside its
range) is solved again from there in a box twice as wide, up to :data:`MAX_TRUST` and
:data:`TRUST_GROWTHS` times."""
HESSIANS = ("limited-memory", "exact")
"""IPOPT's Hessian in phase 1, the next one tried when a solve ends at a local minimum of the
worst excess above 0 dB (the minimax program is not convex; the two take different paths)."""
MAX_ROUNDS = 40
PHASE2_SOLVES = 4
"""Solves phase 2 may take; after them the certified phase-1 design is returned."""
SOLVE_SECONDS = 60.0
TINY = 1e-300


# -- complex arithmetic on (re, im) pairs of casadi expressions ----------------------------


class ComplexPair:
    """A vector of complex numbers as a pair of real casadi expressions (``re``, ``im``).

    Supports ``+``, ``−`` and ``*`` with other pairs and with numeric complex arrays (the
    plant's response), which is all a cofactor expansion needs; numpy defers to these
    methods (``__array_ufunc__ = None``), so ``P_ab * pair`` stays a pair.
    """

    __array_ufunc__ = None

    def __init__(self, re, im):
        self.re, self.im = re, im

    @staticmethod
    def _of(x):
        import casadi as ca

        if isinstance(x, ComplexPair):
            return x
        a = np.asarray(x, dtype=complex)
        if a.ndim == 0:
            return ComplexPair(float(a.real), float(a.imag))
        return ComplexPair(ca.DM(a.real), ca.DM(a.imag))

    def __add__(self, o):
        o = self._of(o)
        return ComplexPair(self.re + o.re, self.im + o.im)

    __radd__ = __add__

    def __sub__(self, o):
        o = self._of(o)
        return ComplexPair(self.re - o.re, self.im - o.im)

    def __rsub__(self, o):
        return self._of(o) - self

    def __neg__(self):
        return ComplexPair(-self.re, -self.im)

    def __mul__(self, o):
        o = self._of(o)
        return ComplexPair(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    __rmul__ = __mul__

    def abs2(self):
        return self.re**2 + self.im**2


def _det_adj(M: Sequence[Sequence]) -> tuple[Any, list[list[Any]]]:
    """``det(M)`` and ``adj(M)`` by cofactor expansion (memoised minors), for entries that
    support ``+ − *`` only (numpy complex arrays or :class:`ComplexPair`)."""
    n = len(M)
    memo: dict = {}

    def minor(rows: tuple[int, ...], cols: tuple[int, ...]):
        if not rows:
            return 1.0
        key = (rows, cols)
        if key not in memo:
            r, rest = rows[0], rows[1:]
            acc = None
            for q, c in enumerate(cols):
                term = M[r][c] * minor(rest, cols[:q] + cols[q + 1 :])
                acc = term if acc is None else (acc + term if q % 2 == 0 else acc - term)
            memo[key] = acc
        return memo[key]

    full = tuple(range(n))
    det = minor(full, full)
    adj = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            # adj_ij = (−1)^(i+j) · det of M without row j and column i
            m = minor(full[:j] + full[j + 1 :], full[:i] + full[i + 1 :])
            adj[i][j] = m if (i + j) % 2 == 0 else -1.0 * m
    return det, adj


def closed_form_maps(
    P: Sequence[Sequence], x: Sequence, y: Sequence, wanted: set[tuple[str, int, int]]
) -> tuple[Any, dict[Any, Any]]:
    """Numerators of the wanted closed-loop elements and their common denominator.

    Parameters
    ----------
    P : n×n nested sequence
        Plant elements (numeric complex arrays over the points).
    x, y : sequences of n
        Each channel's numerator and denominator at the points (numeric or
        :class:`ComplexPair`).
    wanted : set of (map, i, j)
        0-based elements of ``"S"``, ``"T"``, ``"SP"``, ``"CS"``.

    Returns
    -------
    det, dict
        ``det(Y + P·X)`` and ``{(map, i, j): numerator}``; each element is ``numerator/det``.
    """
    n = len(P)
    M = [[P[a][b] * x[b] + y[a] if a == b else P[a][b] * x[b] for b in range(n)] for a in range(n)]
    det, adj = _det_adj(M)
    out = {}
    for m, i, j in wanted:
        if m == "S":
            out[(m, i, j)] = y[i] * adj[i][j]
        elif m == "T":
            s = y[i] * adj[i][j]
            out[(m, i, j)] = det - s if i == j else -1.0 * s
        elif m == "CS":
            out[(m, i, j)] = x[i] * adj[i][j]
        elif m == "SP":
            acc = None
            for a in range(n):
                term = adj[i][a] * P[a][j]
                acc = term if acc is None else acc + term
            out[(m, i, j)] = y[i] * acc
        else:
            raise ValueError(f"unknown map {m!r}")
    return det, out


# -- channels --------------------------------------------------------------------------------


def channel_structures(problem: MimoProblem) -> list:
    """Each channel's :class:`~qftsynth.structures.Structure` (its parameters' ranges from
    ``[controller] params``)."""
    from ..structures import Structure

    ctrl = problem.controller
    assert ctrl is not None
    return [
        Structure.parse(e.text, {p: list(ctrl.params[p]) for p in e.parameters})
        for e in ctrl.structures
    ]


def _free_names(structures: Sequence) -> list[str]:
    """Free parameters over all channels, each once (channels may share a name)."""
    out: list[str] = []
    for st in structures:
        out += [p for p in st.free_parameters if p not in out]
    return out


def _ranges(structures: Sequence, names: Sequence[str]) -> dict[str, tuple[float, float]]:
    r: dict = {}
    for st in structures:
        r |= {p: st.ranges[p] for p in st.ranges}
    return {p: r[p] for p in names}


def _to_z(values: Mapping[str, float], names: Sequence[str], ranges: Mapping) -> np.ndarray:
    return np.array([math.log(values[p]) if ranges[p][0] > 0 else float(values[p]) for p in names])


def _from_z(z: np.ndarray, names: Sequence[str], ranges: Mapping) -> dict[str, float]:
    return {
        p: float(np.exp(v)) if ranges[p][0] > 0 else float(v) for p, v in zip(names, z, strict=True)
    }


def _poly_at(coeffs: list, omega: np.ndarray):
    """A polynomial (descending, symbolic coefficients) at ``s = jω`` as a pair."""
    from ..synth.nlp import symbolic_polynomial_at_jw

    return ComplexPair(*symbolic_polynomial_at_jw(coeffs, omega))


def design_from_values(
    problem: MimoProblem,
    structures: Sequence,
    values: Mapping[str, float],
    name: str,
    description: str,
) -> MimoDesign:
    """The diagonal design of the channels at ``values`` (every channel's parameters)."""
    chans = []
    params = {}
    for i, st in enumerate(structures):
        v = {p: float(values[p]) if p in values else st.ranges[p][0] for p in st.ranges}
        num, den = st.rational(v)
        lead = float(den[0])
        chans.append({"num": [float(c) / lead for c in num], "den": [float(c) / lead for c in den]})
        params[f"channel{i + 1}"] = v
    return mimo_design_from_dict(
        {
            "format": "qftsynth-mimo-design/1",
            "problem": problem.name,
            "name": name,
            "description": description,
            "controller": {"diagonal": chans},
            "parameters": params,
        }
    )


# -- the program -----------------------------------------------------------------------------


@dataclass
class _Points:
    """The design set: (plant index into ``envs``, frequency) pairs, grouped per plant."""

    envs: list[dict]
    omega: list[list[float]] = field(default_factory=list)

    def __post_init__(self):
        if not self.omega:
            self.omega = [[] for _ in self.envs]

    def add(self, env_index: int, w: float) -> bool:
        ws = self.omega[env_index]
        if any(abs(math.log(w / x)) < 1e-6 for x in ws):
            return False
        ws.append(float(w))
        return True

    @property
    def size(self) -> int:
        return sum(len(w) for w in self.omega)


def _bound_of(spec, omega: np.ndarray) -> np.ndarray:
    return _bound_on(spec, omega)


def _wanted(problem: MimoProblem) -> set:
    return {(s.map, i, j) for s in problem.specs for (i, j) in s.elements}


def _responses(problem: MimoProblem, env: dict, omega: np.ndarray) -> np.ndarray:
    return _response(problem, env, omega)


class _Program:
    """The casadi program on one design set (rebuilt when the set grows)."""

    def __init__(
        self,
        problem: MimoProblem,
        structures: Sequence,
        names: list[str],
        ranges: Mapping,
        points: _Points,
    ):
        import casadi as ca

        self.names = names
        n = problem.size
        z = ca.SX.sym("z", len(names))
        env = {p: (ca.exp(z[k]) if ranges[p][0] > 0 else z[k]) for k, p in enumerate(names)}
        coeffs = []
        for st in structures:
            e = {p: env.get(p, st.ranges[p][0]) for p in st.ranges}
            coeffs.append(st.symbolic_coefficients(e))
        w_all, P_all = [], []
        for m, ws in enumerate(points.omega):
            if ws:
                w = np.array(sorted(ws))
                w_all.append(w)
                P_all.append(_responses(problem, points.envs[m], w))
        omega = np.concatenate(w_all)
        P = np.concatenate(P_all, axis=0)
        x = [_poly_at(num, omega) for num, _ in coeffs]
        y = [_poly_at(den, omega) for _, den in coeffs]
        Pm = [[P[:, a, b] for b in range(n)] for a in range(n)]
        det, nums = closed_form_maps(Pm, x, y, _wanted(problem))
        ldet = ca.log(det.abs2() + TINY)
        rows = []
        for s in problem.specs:
            W = _bound_of(s, omega)
            idx = np.flatnonzero(np.isfinite(W) & (W > 0))
            if not idx.size:
                continue
            lw = ca.DM(2.0 * np.log(W[idx]))
            for i, j in s.elements:
                num = nums[(s.map, i, j)]
                g = ca.log(num.abs2() + TINY) - ldet
                rows.append(g[idx.tolist()] - lw)
        self.g = ca.vertcat(*rows) if rows else ca.SX.zeros(0)
        hf = 0
        for num, den in coeffs:
            hf = hf + 0.5 * (ca.log(num[0] ** 2) - ca.log(den[0] ** 2))
        self.hf = hf
        self.z = z
        self.rows = int(self.g.numel())
        self.points = int(omega.size)

    def solve(
        self,
        z0: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        phase: int,
        time_limit: float,
        hessian: str = "exact",
    ) -> tuple[np.ndarray, float, str]:
        """One IPOPT solve; returns (z, worst row in dB, status)."""
        import casadi as ca

        nz = len(self.names)
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 200,
            "ipopt.tol": 1e-6,
            "ipopt.constr_viol_tol": 1e-8,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5,
            "ipopt.max_cpu_time": max(1.0, float(time_limit)),
            "ipopt.max_wall_time": max(1.0, float(time_limit)),
            "ipopt.hessian_approximation": hessian,
            "ipopt.mu_init": 1e-2,
        }
        db = math.log(10.0) / 10.0  # 1 dB in ln|.|²
        g0 = ca.Function("g", [self.z], [self.g])
        if phase == 1:
            t = ca.SX.sym("t")
            w0 = float(np.max(np.array(g0(z0)).ravel())) if self.rows else 0.0
            solver = ca.nlpsol(
                "mimo_polish1", "ipopt", {"x": ca.vertcat(self.z, t), "f": t, "g": self.g - t}, opts
            )
            sol = solver(
                x0=np.concatenate([np.clip(z0, lo, hi), [max(w0, FLOOR_DB * db)]]),
                lbx=np.concatenate([lo, [FLOOR_DB * db]]),
                ubx=np.concatenate([hi, [np.inf]]),
                lbg=-np.inf,
                ubg=0.0,
            )
            zs = np.array(sol["x"]).ravel()[:nz]
        else:
            solver = ca.nlpsol(
                "mimo_polish2", "ipopt", {"x": self.z, "f": self.hf, "g": self.g}, opts
            )
            sol = solver(x0=np.clip(z0, lo, hi), lbx=lo, ubx=hi, lbg=-np.inf, ubg=-MARGIN_DB * db)
            zs = np.array(sol["x"]).ravel()
        worst = float(np.max(np.array(g0(zs)).ravel())) / db if self.rows else -math.inf
        return zs, worst, str(solver.stats().get("return_status", ""))


# -- dense evaluation ------------------------------------------------------------------------


def _screen_grid(problem: MimoProblem) -> np.ndarray:
    opts = problem.check
    lo, hi = opts.omega_min, opts.omega_max
    if any(not math.isfinite(s.band[1]) for s in problem.specs):
        hi *= 30.0
    if any(s.band[0] == 0.0 for s in problem.specs):
        lo /= 30.0
    ends = [e for s in problem.specs for e in s.band if 0 < e < math.inf]
    return np.unique(
        np.concatenate(
            [np.geomspace(lo, hi, SCREEN_POINTS), ends, list(problem.design_frequencies)]
        )
    )


def _excess(
    problem: MimoProblem,
    structures: Sequence,
    values: Mapping,
    envs: list[dict],
    omega: np.ndarray,
    P_cache: dict,
) -> list[tuple[Any, np.ndarray]]:
    """Per spec element: ``(key, excess dB array (n_plants, n_freq))`` of the closed forms."""
    n = problem.size
    x, y = [], []
    for st in structures:
        v = {p: values.get(p, st.ranges[p][0]) for p in st.ranges}
        num, den = st.rational(v)
        s = 1j * omega
        x.append(np.polyval(num, s))
        y.append(np.polyval(den, s))
    if "P" not in P_cache:
        P_cache["P"] = np.stack([_responses(problem, e, omega) for e in envs])
    P = P_cache["P"]  # (plants, freq, n, n)
    Pm = [[P[:, :, a, b] for b in range(n)] for a in range(n)]
    det, nums = closed_form_maps(
        Pm, [xi[None, :] for xi in x], [yi[None, :] for yi in y], _wanted(problem)
    )
    out = []
    for si, s in enumerate(problem.specs):
        W = _bound_of(s, omega)
        for i, j in s.elements:
            with np.errstate(divide="ignore", invalid="ignore"):
                mag = np.abs(nums[(s.map, i, j)]) / np.abs(det)
                ex = 20.0 * (np.log10(np.maximum(mag, 1e-300)) - np.log10(W))[...]
            ex = np.where(np.isfinite(W)[None, :], ex, -np.inf)
            ex = np.where(np.isnan(ex), np.inf, ex)
            out.append(((si, (i, j)), ex))
    return out


def _violations(excess: list, omega: np.ndarray, threshold: float) -> list[tuple[int, float]]:
    """Points (plant index, ω) to add: per element the worst plant at each frequency, its
    local maxima over frequency above ``threshold`` (dB), the worst :data:`ADD_PER_ELEMENT`."""
    add: list[tuple[int, float]] = []
    for _, ex in excess:
        worst = ex.max(axis=0)
        if not np.any(worst > threshold):
            continue
        arg = ex.argmax(axis=0)
        peak = np.flatnonzero(
            (worst > threshold)
            & (worst >= np.concatenate([[-np.inf], worst[:-1]]))
            & (worst >= np.concatenate([worst[1:], [-np.inf]]))
        )
        peak = peak[np.argsort(-worst[peak])][:ADD_PER_ELEMENT]
        add += [(int(arg[f]), float(omega[f])) for f in peak]
    return add


# -- the polish ------------------------------------------------------------------------------


def _add_point(points: _Points, env_index: int, w: float, n_members: int, dense: np.ndarray) -> int:
    """A violating point joins the design set with the dense grid's points around it
    (:data:`CLUSTER` decades each side: a resonant peak otherwise moves into the next gap of
    the set), and its frequency for every design member (the peak is usually a whole
    family's, at a frequency the set lacks)."""
    near = dense[(dense >= w * 10**-CLUSTER) & (dense <= w * 10**CLUSTER)]
    grew = sum(points.add(env_index, float(x)) for x in np.append(near, w))
    grew += sum(points.add(m, w) for m in range(n_members))
    return grew


@dataclass(frozen=True)
class PolishResult:
    """What the joint polish found.

    Attributes
    ----------
    design : MimoDesign or None
        The checker-passed design when ``passed``, else the last candidate (or None).
    certificate : MimoCertificate or None
        The MIMO checker's on ``design``, when it was checked.
    passed : bool
        Whether :func:`check_mimo` passed ``design``.
    phase : int
        1 (the most room on the design set) or 2 (least HF gain with a margin) for the
        returned design.
    rounds : tuple of dict
        One per solve: phase, design points, rows, IPOPT status, design-set worst (dB),
        dense worst (dB), the checker's outcome when asked.
    reason : str
        Why it stopped.
    elapsed : float
    """

    design: MimoDesign | None
    certificate: MimoCertificate | None
    passed: bool
    phase: int
    rounds: tuple[dict, ...]
    reason: str
    elapsed: float

    def tried(self) -> list[str]:
        """The rounds as one line each ("what was tried")."""
        out = []
        for r in self.rounds:
            line = (
                f"joint polish phase {r['phase']}: {r['points']} design points, IPOPT "
                f"{r['status']} in {r['solve_s']:.1f} s, design-set worst "
                f"{r['design_worst_db']:.3f} dB, dense worst {r['dense_worst_db']:.3f} dB"
            )
            if r.get("check"):
                line += f", MIMO check {r['check']}"
            out.append(line)
        return out


def _check_text(cert: MimoCertificate) -> str:
    if not cert.complete:
        return "stopped at the time limit (incomplete: not passed)"
    if cert.passed:
        return "pass"
    if not cert.stability.stable:
        return f"fail ({cert.stability.unstable_plants} sampled plants unstable)"
    w = cert.worst
    assert w is not None
    return (
        f"fail ({w.name} {w.label} by {w.worst_excess_db:.3f} dB at {w.at_omega:.4g} "
        f"rad/s, {w.at_plant})"
    )


def polish_design(
    problem: MimoProblem,
    start: Sequence[Mapping[str, float]],
    *,
    deadline: float,
    members: Sequence[dict] | None = None,
    phase2: bool = True,
) -> PolishResult:
    """Polish a diagonal design jointly on the full MIMO maps, certified by the checker.

    Parameters
    ----------
    problem : MimoProblem
        With ``[controller] structure``.
    start : sequence of n mappings
        Each channel's parameter values (e.g. the sequential loops', or decentralised
        ones); the start need not meet the specs, but a stabilising one keeps the trust
        region meaningful.
    deadline : float
        ``time.monotonic()`` by which to stop (a solve is limited to the time left; a
        check is not started with less time left than the last one took).
    members : sequence of dict, optional
        Parameter values of the initial design plants; default
        :func:`qftsynth.mimo.members.design_members`.
    phase2 : bool
        After a design passes, spend its room on the least HF gain (the SISO engine's
        objective); the phase-1 design stays the fallback.

    Returns
    -------
    PolishResult
        ``passed`` only when :func:`check_mimo` passed the returned design.
    """
    t0 = time.monotonic()
    structures = channel_structures(problem)
    names = _free_names(structures)
    ranges = _ranges(structures, names)
    values0: dict[str, float] = {}
    for st, v in zip(structures, start, strict=True):
        values0 |= {p: float(v[p]) for p in st.free_parameters if p in v}
    for st in structures:
        rep = st.representative()
        values0 |= {p: rep[p] for p in st.free_parameters if p not in values0}
    z_box_lo = np.array(
        [math.log(ranges[p][0]) if ranges[p][0] > 0 else ranges[p][0] for p in names]
    )
    z_box_hi = np.array(
        [math.log(ranges[p][1]) if ranges[p][0] > 0 else ranges[p][1] for p in names]
    )
    z_stable = np.clip(_to_z(values0, names, ranges), z_box_lo, z_box_hi)
    labels, screen_envs = plant_sample(problem)
    # the dense evaluation screens more plants than the checker samples (another seed, a
    # finer grid): a design fitted to the checker's sample alone can sit 0.03 dB inside it
    # and outside at the plants between (a re-check with other members then fails it)
    if problem.plant.is_family and problem.plant.intervals:
        xl, xe = plant_sample(
            problem,
            samples=max(problem.check.samples, SCREEN_SAMPLES),
            random=SCREEN_RANDOM,
            seed=problem.check.seed + SCREEN_SEED_OFFSET,
        )
        for lab, e in zip(xl, xe, strict=True):
            if e not in screen_envs:
                labels.append(lab)
                screen_envs.append(e)
    members = list(members) if members is not None else design_members(problem)
    envs = list(members) + [e for e in screen_envs if e not in members]
    index = {i: envs.index(e) for i, e in enumerate(screen_envs)}
    points = _Points(envs)
    w0 = _screen_grid(problem)
    # the design set spans the dense evaluation's range (open bands reach past the check
    # range), at DESIGN_POINTS per check range
    decades = math.log10(w0[-1] / w0[0])
    per = DESIGN_POINTS / max(1e-9, math.log10(problem.check.omega_max / problem.check.omega_min))
    base = np.unique(
        np.concatenate(
            [
                np.geomspace(w0[0], w0[-1], max(DESIGN_POINTS, int(per * decades))),
                [w for w in problem.design_frequencies if w0[0] <= w <= w0[-1]],
            ]
        )
    )
    for m in range(len(members)):
        for w in base:
            points.add(m, float(w))
    P_cache: dict = {}
    rounds: list[dict] = []
    trust = TRUST
    phase = 1
    hess = 0
    trust_grown = 0
    tried_h: set[int] = {hess}
    best_try: tuple | None = None
    z = z_stable.copy()
    fallback: tuple[MimoDesign, MimoCertificate] | None = None
    last: tuple[MimoDesign, MimoCertificate | None] | None = None
    check_cost = 0.0
    reason = "time limit reached"
    program = None
    dirty = True
    while len(rounds) < MAX_ROUNDS:
        left = deadline - time.monotonic()
        if left < 2.0:
            break
        if phase == 2 and sum(r["phase"] == 2 for r in rounds) >= PHASE2_SOLVES:
            reason = f"not certified in {PHASE2_SOLVES} solves"
            break
        if dirty:
            program = _Program(problem, structures, names, ranges, points)
            dirty = False
            tried_h, best_try = {hess}, None
        assert program is not None
        lo = np.maximum(z_box_lo, z_stable - trust)
        hi = np.minimum(z_box_hi, z_stable + trust)
        ts = time.monotonic()
        zs, dworst, status = program.solve(
            z, lo, hi, phase, min(SOLVE_SECONDS, left), HESSIANS[hess]
        )
        ts = time.monotonic() - ts
        values = _from_z(zs, names, ranges)
        ex = _excess(problem, structures, values, screen_envs, w0, P_cache)
        dense = max(float(e.max()) for _, e in ex) if ex else -math.inf
        row = {
            "phase": phase,
            "points": points.size,
            "rows": program.rows,
            "status": status,
            "design_worst_db": dworst,
            "dense_worst_db": dense,
            "trust": trust,
            "solve_s": round(ts, 2),
            "hessian": HESSIANS[hess],
        }
        rounds.append(row)
        if phase == 1 and dworst > 0.0:
            # a local minimum above 0 dB: the same start once more on the other path (once
            # per design set), and the better of the two kept
            if best_try is None or dworst < best_try[1]:
                best_try = (zs, dworst, status, hess)
            untried = [h for h in range(len(HESSIANS)) if h not in tried_h]
            if untried and deadline - time.monotonic() > max(2.0, ts):
                hess = untried[0]
                tried_h.add(hess)
                continue
            zs, dworst, status, hess = best_try
            values = _from_z(zs, names, ranges)
            ex = _excess(problem, structures, values, screen_envs, w0, P_cache)
            dense = max(float(e.max()) for _, e in ex) if ex else -math.inf
        z = zs
        if phase == 1 and dworst > 0.0 and trust < MAX_TRUST and trust_grown < TRUST_GROWTHS:
            # held by the trust box (not the parameter ranges): a wider box from here
            inner = (np.isclose(zs, lo, atol=1e-4) & (lo > z_box_lo + 1e-9)) | (
                np.isclose(zs, hi, atol=1e-4) & (hi < z_box_hi - 1e-9)
            )
            if inner.any() and deadline - time.monotonic() > max(2.0, ts):
                trust = min(MAX_TRUST, 2.0 * trust)
                trust_grown += 1
                row["trust_grown_to"] = trust
                continue
        if (
            phase == 1
            and dworst > 0.0
            and status != "Maximum_CpuTime_Exceeded"
            and status != "Maximum_WallTime_Exceeded"
        ):
            # the design set itself cannot be met from here: more points only make it worse
            design = design_from_values(
                problem,
                structures,
                values,
                f"{problem.name}_polish",
                "joint MIMO polish (phase 1), not certified",
            )
            last = (design, None)
            reason = (
                f"the joint program's best worst excess on its {points.size} design "
                f"points is {dworst:.3f} dB (IPOPT {status})"
            )
            break
        threshold = -MARGIN_DB / 3 if phase == 2 else 0.0
        add = _violations(ex, w0, threshold)
        row["added"] = [(labels[p], round(w, 4)) for p, w in add][:6]
        if dense > 0.0 or (phase == 2 and add):
            grew = sum(_add_point(points, index[p], w, len(members), w0) for p, w in add)
            if grew:
                dirty = True
                continue
        if dense > 0.0:
            reason = "the dense evaluation still fails where the design set has every point"
            break
        design = design_from_values(
            problem,
            structures,
            values,
            f"{problem.name}_polish",
            f"joint MIMO polish (phase {phase}) of the channels, qftsynth.mimo.polish",
        )
        if check_cost and deadline - time.monotonic() < check_cost:
            reason = "no time left for the MIMO check of the last candidate"
            last = (design, None)
            break
        tc = time.monotonic()
        cert = check_mimo(problem, design, deadline=deadline)
        check_cost = max(check_cost, time.monotonic() - tc)
        row["check"] = _check_text(cert)
        last = (design, cert)
        if not cert.complete:
            reason = "the time limit ended the MIMO check of the last candidate"
            break
        if cert.passed:
            spent = ts + (time.monotonic() - tc)
            if phase == 2 or not phase2 or deadline - time.monotonic() < 3.0 * spent:
                # phase 2 only with room for a few of its solves and checks: the certified
                # phase-1 design is not held back for it
                return PolishResult(
                    design,
                    cert,
                    True,
                    phase,
                    tuple(rounds),
                    f"certified after {len(rounds)} solve(s)",
                    time.monotonic() - t0,
                )
            fallback = (design, cert)
            z_stable = zs.copy()
            trust = TRUST
            phase = 2
            continue
        if not cert.stability.stable:
            # magnitude rows do not imply stability: back to the last stable design, a
            # smaller box
            trust /= 2.0
            z = z_stable.copy()
            if trust < MIN_TRUST:
                reason = (
                    "every candidate near the last stabilising design was unstable on "
                    "the MIMO check"
                )
                break
            continue
        # a violation the dense evaluation missed (between its points, or a plant of the
        # checker's not in the screen): the checker's worst point joins the design set
        grew = 0
        for r in cert.specs:
            if not r.met and r.at_plant_index >= 0 and math.isfinite(r.at_omega):
                grew += _add_point(
                    points, index.get(r.at_plant_index, 0), r.at_omega, len(members), w0
                )
        if not grew:
            reason = "the MIMO check failed at points already in the design set"
            break
        dirty = True
    if fallback is not None:
        return PolishResult(
            fallback[0],
            fallback[1],
            True,
            1,
            tuple(rounds),
            "certified (phase 1); phase 2 " + reason,
            time.monotonic() - t0,
        )
    d, c = last if last is not None else (None, None)
    return PolishResult(d, c, False, phase, tuple(rounds), reason, time.monotonic() - t0)
