"""The MIMO checker: every element of every bounded map, and the full MIMO loop's stability.

For each plant of a dense sample (every vertex and a grid of the parameter box, the nominal,
seeded random members; every member of a model list) the checker

- evaluates the plant matrix ``P(jω)`` element by element from the written expressions on a
  dense log-spaced grid (extended past the loop's dynamics for specs that hold at every
  frequency, and refined around each spec's worst point), forms ``S = (I + P·C)⁻¹`` by a
  batched n×n solve, and from it ``T = P·C·S``, ``SP = S·P``, ``CS = C·S`` and, with the
  design's diagonal prefilter ``F`` (``I`` without one), ``FT = T·F``; each bounded element's
  worst excess ``20·log10(|m_ij| / |W|)`` over the band (for a tracking spec also
  ``20·log10(|L| / |m_ii|)`` of its lower bound) is kept with its ω and plant;
- checks that every prefilter channel is stable (its poles; it acts outside the loop);
- realises ``P`` as one MIMO state-space system and tests the closed loop
  ``feedback(P·C, I)`` of python-control: every eigenvalue must have a negative real part
  (a state-space plant, ``[plant] A, B, C, D``, is its own realisation); a plant with delays
  or measured data has no finite state space, and its loop is counted by generalised Nyquist
  instead (:mod:`qftsynth.mimo._nyquist`).

It shares nothing with a synthesis: only the expression parser and python-control.

**The realisation.**  python-control converts a MIMO transfer matrix to state space only with
slycot, which the project does not depend on.  So each element is realised on its own (factor
by factor, :meth:`qftsynth.expr.Expression.state_space`), the n² realisations are stacked (the
states of element (i, j) driven by input j and read by output i), and the stack is reduced to
its controllable and observable part by orthogonal Krylov (staircase) projections.  The
stacked realisation is not minimal — elements sharing a denominator repeat its poles — and its
hidden modes would stay closed-loop eigenvalues whatever the controller (an element's stable
pole would then set the "largest real part", an element's unstable pole that the transfer
matrix cancels would fail a stable loop).  The reduced realisation is confirmed against the
element-wise frequency response; if the reduction changed the response, the unreduced stack is
used and a note says so (its hidden modes can only add eigenvalues, so a stable verdict stays
a proof).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .design import MimoDesign
from .problem import MimoProblem, MimoSpec

__all__ = [
    "MimoSpecResult",
    "MimoStability",
    "MimoCertificate",
    "check_mimo",
    "plant_sample",
    "plant_response",
    "closed_loop_maps",
    "plant_state_space",
    "closed_loop_poles",
    "prefilter_stability",
    "check_grid",
    "MET_TOL_DB",
]

MET_TOL_DB = 1e-6
"""An excess below this counts as met (float round-off), as in the SISO checker."""
CHUNK = 64
"""Plants per evaluation block (memory: CHUNK·n_freq·n² complex per map)."""
EXTEND = 30.0
"""Open-ended specs are checked to EXTEND× beyond the fastest (and below the slowest) root of
the loop, where nothing happens any more."""
ZOOM_POINTS = 101
ZOOM_ROUNDS = 2
REDUCE_TOL = 1e-10
"""Relative rank tolerance of the staircase reduction (against ‖A‖ and ‖B‖, ‖C‖)."""
EQUIVALENCE_TOL = 1e-6
STABLE_TOL = 1e-9
"""A pole with real part above ``-STABLE_TOL·max(1, |p|)`` counts as unstable (marginal)."""


@dataclass(frozen=True)
class MimoSpecResult:
    """Worst case of one element of one spec over the checked plants and frequencies.

    Parameters
    ----------
    name : str
        The spec's label.
    map : {"S", "T", "SP", "CS"}
        The closed-loop matrix bounded.
    element : tuple of int
        The element (row, column), 0-based (1-based in the JSON).
    label : str
        The element's label, e.g. ``t12`` (1-based).
    worst_excess_db : float
        The largest excess over the bound in dB (``<= 0`` met).
    at_omega : float
        Where it is reached, rad/s.
    at_plant : str
        The plant member reaching it.
    at_plant_index : int
        Its index into the checked sample.
    band : tuple of float
        The spec's band, rad/s.
    """

    name: str
    map: str
    element: tuple[int, int]
    label: str
    worst_excess_db: float
    at_omega: float
    at_plant: str
    at_plant_index: int
    band: tuple[float, float]

    @property
    def met(self) -> bool:
        return self.worst_excess_db <= MET_TOL_DB

    def to_json(self) -> dict:
        """The spec element's entry of the certificate (elements 1-based).

        Returns
        -------
        dict
            JSON-ready.
        """
        return {
            "name": self.name,
            "map": self.map,
            "element": [e + 1 for e in self.element],
            "label": self.label,
            "worst_excess_db": float(self.worst_excess_db),
            "at_omega": float(self.at_omega),
            "at_plant": self.at_plant,
            "at_plant_index": self.at_plant_index,
            "band": [
                float(self.band[0]),
                float(self.band[1]) if math.isfinite(self.band[1]) else "inf",
            ],
            "met": self.met,
        }


@dataclass(frozen=True)
class MimoStability:
    """Closed-loop stability of the full MIMO interconnection over the plant sample.

    Attributes
    ----------
    plants_checked, unstable_plants : int
    worst_real_part : float
        Largest real part of a closed-loop pole over the sample.
    at_plant : str
        Where it occurs.
    unstable_examples : tuple of str
    method : str
    notes : tuple of str
    """

    plants_checked: int
    unstable_plants: int
    worst_real_part: float
    at_plant: str
    unstable_examples: tuple[str, ...] = ()
    method: str = "state space: eig of feedback(P·C, I), python-control"
    notes: tuple[str, ...] = ()
    plants_sampled: int | None = None
    """Plants of the sample (None: as many as were checked); fewer checked — a check stopped
    at its deadline — is not a proof of stability."""
    stability_caveat: str = ""
    """What the verdict does not prove, '' when it is a proof: measured plants always carry
    one (no model below, between or above the data; no right-half-plane plant poles assumed),
    as the SISO checker's measured plants do."""

    @property
    def stable(self) -> bool:
        complete = self.plants_sampled is None or self.plants_checked == self.plants_sampled
        return complete and self.plants_checked > 0 and self.unstable_plants == 0

    def to_json(self) -> dict:
        """The certificate's ``stability`` entry.

        Returns
        -------
        dict
            JSON-ready.
        """
        return {
            "plants_checked": self.plants_checked,
            "unstable_plants": self.unstable_plants,
            # None for a Nyquist count, which has no poles to report
            "worst_real_part": (
                float(self.worst_real_part) if math.isfinite(self.worst_real_part) else None
            ),
            "at_plant": self.at_plant,
            "unstable_examples": list(self.unstable_examples),
            "method": self.method,
            "notes": list(self.notes),
            "stable": self.stable,
            **(
                {"stability_proved": False, "stability_caveat": self.stability_caveat}
                if self.stability_caveat
                else {}
            ),
        }


@dataclass(frozen=True)
class MimoCertificate:
    """What the MIMO checker found: per spec and element the worst excess, and stability.

    Parameters
    ----------
    problem, design : str
        The names of the problem and of the design.
    specs : tuple of MimoSpecResult
        One result per spec and element.
    stability : MimoStability
        The stability verdict of the n×n loop over the sample.
    plants_checked : int
        Members of the checker's sample.
    frequencies_checked : int
        Points of the frequency grid.
    omega_range : tuple of float
        The lowest and highest frequency checked, rad/s.
    seed : int
        Seed of the checker's random members.
    notes : tuple of str
        Remarks on the check.
    curves : dict
        Worst excess over the grid per spec element (for figures); not compared.
    complete : bool
        See below.
    """

    problem: str
    design: str
    specs: tuple[MimoSpecResult, ...]
    stability: MimoStability
    plants_checked: int
    frequencies_checked: int
    omega_range: tuple[float, float]
    seed: int
    notes: tuple[str, ...] = ()
    curves: dict = field(default_factory=dict, repr=False, compare=False)
    complete: bool = True
    """False when the check stopped at its deadline before every plant was checked: such a
    certificate never passes."""
    prefilter: tuple[str, ...] = ()
    """One line per prefilter channel (its largest pole real part, or "1"); empty without a
    prefilter."""
    prefilter_stable: bool = True
    """Every prefilter channel stable (it acts outside the loop: an unstable one makes the
    reference → output map unstable whatever the loop)."""

    @property
    def passed(self) -> bool:
        return (
            self.complete
            and self.stability.stable
            and self.prefilter_stable
            and all(r.met for r in self.specs)
        )

    @property
    def status(self) -> str:
        return "pass" if self.passed else "fail"

    @property
    def verdict(self) -> str:
        """``PASS`` / ``FAIL``, followed by the stability caveat where there is one: a design on
        measured plants is never reported passing without it."""
        v = self.status.upper()
        caveat = self.stability.stability_caveat
        return f"{v} (stability not proved: {caveat})" if caveat else v

    @property
    def worst(self) -> MimoSpecResult | None:
        """The spec element with the largest excess."""
        return max(self.specs, key=lambda r: r.worst_excess_db) if self.specs else None

    def to_json(self) -> dict:
        """The JSON object of ``qftsynth mimo check --json``.

        Returns
        -------
        dict
            JSON-ready.
        """
        return {
            "kind": "mimo",
            "problem": self.problem,
            "design": self.design,
            "status": self.status,
            "stable": self.stability.stable,
            "plants_checked": self.plants_checked,
            "frequencies_checked": self.frequencies_checked,
            "omega_range": list(self.omega_range),
            "seed": self.seed,
            "specs": [r.to_json() for r in self.specs],
            "stability": self.stability.to_json(),
            "notes": list(self.notes),
            "complete": self.complete,
            **(
                {"prefilter": list(self.prefilter), "prefilter_stable": self.prefilter_stable}
                if self.prefilter
                else {}
            ),
        }


# -- the plant sample -------------------------------------------------------------------


def plant_sample(
    problem: MimoProblem,
    *,
    samples: int | None = None,
    random: int | None = None,
    seed: int | None = None,
) -> tuple[list[str], list[dict]]:
    """The checker's plants: ``(labels, parameter values)``, the nominal first.

    A family gives the nominal, the grid of ``samples`` points per interval parameter (every
    vertex included) and ``random`` seeded uniform members; a model list gives its members
    (the nominal first, then the others in file order) with empty parameter values.
    """
    plant, opts = problem.plant, problem.check
    if not plant.is_family:
        order = [plant.nominal_index] + [
            k for k in range(plant.member_count) if k != plant.nominal_index
        ]
        return [plant.names[k] for k in order], [{"_model": k} for k in order]
    samples = opts.samples if samples is None else samples
    random = opts.random if random is None else random
    seed = opts.seed if seed is None else seed
    names = sorted(plant.intervals)
    rows = [[plant.nominal[k] for k in names]]
    if names:
        axes = [np.linspace(*plant.intervals[k], samples) for k in names]
        grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(names), -1).T
        rows += grid.tolist()
        rng = np.random.default_rng(seed)
        lo = np.array([plant.intervals[k][0] for k in names])
        hi = np.array([plant.intervals[k][1] for k in names])
        rows += (lo + (hi - lo) * rng.random((random, len(names)))).tolist()
    envs = [dict(plant.fixed) | dict(zip(names, map(float, r), strict=True)) for r in rows]
    labels = [", ".join(f"{k}={e[k]:.6g}" for k in names) or "nominal" for e in envs]
    labels[0] = f"nominal ({labels[0]})" if names else "nominal"
    return labels, envs


def _matrix_of(problem: MimoProblem, env: Mapping) -> tuple:
    """The matrix of expressions of one plant of the sample (a model or the family)."""
    plant = problem.plant
    if "_model" in env:
        return plant.models[env["_model"]]
    assert plant.family is not None  # a family when the plant is not a model list
    return plant.family


def plant_response(problem: MimoProblem, envs: Sequence[Mapping], omega: np.ndarray) -> np.ndarray:
    """``P(jω)`` of each plant: shape ``(n_plants, n_freq, n, n)``, element by element from
    the written expressions (parameter values broadcast over the plants)."""
    n = problem.size
    w = np.asarray(omega, dtype=float)
    out = np.empty((len(envs), w.size, n, n), dtype=complex)
    if problem.plant.is_family:
        names = set(problem.plant.fixed) | set(problem.plant.intervals)
        params = {k: np.array([e[k] for e in envs], dtype=float)[:, None] for k in names}
        for i, row in enumerate(problem.plant.family or ()):
            for j, e in enumerate(row):
                out[:, :, i, j] = np.broadcast_to(
                    e.frequency_response(w, {k: params[k] for k in e.parameters}),
                    (len(envs), w.size),
                )
        return out
    if problem.plant.is_measured or problem.plant.is_state_space:
        # measured: the data at measured frequencies only; state space: from A, B, C, D
        from ._statespace import ss_response

        for p, env in enumerate(envs):
            k = env["_model"]
            measured = problem.plant.measured
            if measured is not None:
                out[p] = measured.at(k, w)
            else:
                out[p] = ss_response(problem.plant.realisations[k], w)
        return out
    for p, env in enumerate(envs):
        for i, row in enumerate(_matrix_of(problem, env)):
            for j, e in enumerate(row):
                out[p, :, i, j] = e.frequency_response(w)
    return out


def closed_loop_maps(
    P: np.ndarray, c: np.ndarray, f: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """The maps of the diagonal loop from frequency responses.

    Parameters
    ----------
    P : ndarray, shape (..., n_freq, n, n)
        Plant responses.
    c : ndarray, shape (n, n_freq)
        Controller channels ``c_i(jω)``.
    f : ndarray, shape (n, n_freq), optional
        Prefilter channels ``f_i(jω)``; default ``F = I``.

    Returns
    -------
    dict
        ``S = (I + P·C)⁻¹``, ``T = P·C·S``, ``SP = S·P``, ``CS = C·S`` and ``FT = T·F``
        (reference → output), each shaped like ``P``.
    """
    n = P.shape[-1]
    cw = np.moveaxis(np.asarray(c), 0, -1)  # (n_freq, n): channel j scales column j of P
    L = P * cw[..., None, :]
    eye = np.eye(n)
    S = np.linalg.solve(eye + L, np.broadcast_to(eye, L.shape))
    T = L @ S
    # T·diag(f): prefilter channel j scales column j of T
    FT = T if f is None else T * np.moveaxis(np.asarray(f), 0, -1)[..., None, :]
    return {"S": S, "T": T, "SP": S @ P, "CS": cw[..., :, None] * S, "FT": FT}


def _excess_db(mag: np.ndarray, log_upper: np.ndarray, log_lower: np.ndarray | None) -> np.ndarray:
    """``20·log10(|m|/|W|)``, and with a lower bound the larger of it and ``20·log10(|L|/|m|)``;
    NaN (a singular ``I + P·C`` at a point) is the worst possible value."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lm = np.log10(np.maximum(mag, 1e-300))
        ex = 20.0 * (lm - log_upper)
        if log_lower is not None:
            ex = np.maximum(ex, 20.0 * (log_lower - lm))
    return np.where(np.isnan(ex), math.inf, ex)


def _log_bounds(spec: MimoSpec, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """log10 of the upper and lower bound inside the spec's band (0 outside it, where no
    excess is read; a tabulated bound is not defined there)."""
    m = _band_mask(spec, omega)
    up = np.zeros(omega.shape)
    lo = None if spec.lower is None else np.zeros(omega.shape)
    if m.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            up[m] = np.log10(spec.bound.magnitude(omega[m]))
            if lo is not None and spec.lower is not None:
                lo[m] = np.log10(spec.lower.magnitude(omega[m]))
    return up, lo


# -- the grid ----------------------------------------------------------------------------


def _loop_roots(problem: MimoProblem, design: MimoDesign, envs: Sequence[Mapping]) -> np.ndarray:
    """Magnitudes of the nonzero poles and zeros of every plant element of ``envs`` and of
    every controller channel: where the loop's dynamics lie."""
    mags: list[float] = []
    for env in envs:
        for row in _matrix_of(problem, env):
            for e in row:
                num, den, _ = e.rational({k: env[k] for k in e.parameters})
                for p in (num, den):
                    p = np.trim_zeros(np.asarray(p, dtype=float), "f")
                    if p.size > 1:
                        mags += list(np.abs(np.roots(p)))
    for ch in (*design.channels, *(design.prefilter or ())):
        for p in (ch.num, ch.den):
            p = np.trim_zeros(np.asarray(p, dtype=float), "f")
            if p.size > 1:
                mags += list(np.abs(np.roots(p)))
    m = np.asarray([x for x in mags if x > 0 and math.isfinite(x)])
    return m


def check_grid(
    problem: MimoProblem, design: MimoDesign, envs: Sequence[Mapping], *, points: int | None = None
) -> np.ndarray:
    """The dense log-spaced grid: ``[check]`` min..max, widened to cover every finite band
    end and, for specs without an upper end (or starting at 0 without one), EXTEND× past the
    fastest and slowest root of the loop; the point density of ``[check] points`` per the
    configured range is kept over the widened range."""
    opts = problem.check
    if problem.plant.measured is not None:
        # the data's frequencies in [min, max], nothing between or beyond them
        w = problem.plant.measured.omega
        return w[(w >= opts.omega_min * (1 - 1e-12)) & (w <= opts.omega_max * (1 + 1e-12))]
    npts = opts.points if points is None else points
    lo, hi = opts.omega_min, opts.omega_max
    open_hi = any(not math.isfinite(s.band[1]) for s in problem.specs)
    open_all = any(s.band == (0.0, math.inf) for s in problem.specs)
    for s in problem.specs:
        if s.band[0] > 0:
            lo = min(lo, s.band[0])
        if math.isfinite(s.band[1]):
            hi = max(hi, s.band[1])
    if open_hi or open_all:
        # a spread of the sample (nominal, grid, random) is enough to place the dynamics
        step = max(1, len(envs) // 32)
        roots = _loop_roots(problem, design, list(envs[::step]) + list(envs[-1:]))
        if roots.size:
            if open_hi:
                hi = max(hi, EXTEND * float(roots.max()))
            if open_all:
                lo = min(lo, float(roots.min()) / EXTEND)
    decades = math.log10(hi / lo)
    base = math.log10(opts.omega_max / opts.omega_min)
    n = max(npts, int(math.ceil(npts * decades / base)))
    grid = np.logspace(math.log10(lo), math.log10(hi), n)
    ends = [e for s in problem.specs for e in s.band if 0 < e < math.inf]
    return np.unique(np.concatenate([grid, ends]))


# -- the checker --------------------------------------------------------------------------


def _band_mask(spec: MimoSpec, omega: np.ndarray) -> np.ndarray:
    lo, hi = spec.band
    return (omega >= lo) & (omega <= hi)


class _Worst(list):
    """Per spec and element: (excess dB, plant index, frequency index) of the worst point;
    ``plants_done`` counts the plants evaluated (all of them unless a deadline passed)."""

    plants_done: int = 0


def _worst_block(
    problem: MimoProblem,
    design: MimoDesign,
    envs: Sequence[Mapping],
    omega: np.ndarray,
    deadline: float | None = None,
) -> _Worst:
    """Per spec and element: (excess dB, plant index, frequency index) of the worst point."""
    c = np.array([ch.frequency_response(omega) for ch in design.channels])
    fr = design.prefilter_response(omega)
    bounds = [_log_bounds(s, omega) for s in problem.specs]
    masks = [_band_mask(s, omega) for s in problem.specs]
    best = _Worst([[(-math.inf, -1, -1) for _ in s.elements] for s in problem.specs])
    for start in range(0, len(envs), CHUNK):
        if deadline is not None and time.monotonic() > deadline:
            break
        block = envs[start : start + CHUNK]
        best.plants_done = start + len(block)
        maps = closed_loop_maps(plant_response(problem, block, omega), c, fr)
        for k, s in enumerate(problem.specs):
            if not masks[k].any():
                continue
            cols = np.flatnonzero(masks[k])
            up, lo = bounds[k]
            up, lo = up[cols], None if lo is None else lo[cols]
            for e, (i, j) in enumerate(s.elements):
                ex = _excess_db(np.abs(maps[s.map][:, cols, i, j]), up, lo)
                p, f = np.unravel_index(int(np.argmax(ex)), ex.shape)
                if ex[p, f] > best[k][e][0]:
                    best[k][e] = (float(ex[p, f]), start + int(p), int(cols[f]))
    return best


def _zoom(
    problem: MimoProblem,
    design: MimoDesign,
    envs: Sequence[Mapping],
    spec: MimoSpec,
    ij: tuple[int, int],
    omega: np.ndarray,
    fi: int,
    current: tuple[float, int, float],
) -> tuple[float, int, float]:
    """Refine one element's worst point between its grid neighbours, over every plant."""
    lo_b, hi_b = spec.band
    ex0, p0, w0 = current
    left, right = omega[max(fi - 1, 0)], omega[min(fi + 1, omega.size - 1)]
    for _ in range(ZOOM_ROUNDS):
        lo, hi = max(left, lo_b), min(right, hi_b)
        if not lo < hi:
            break
        w = np.geomspace(lo, hi, ZOOM_POINTS)
        c = np.array([ch.frequency_response(w) for ch in design.channels])
        fr = design.prefilter_response(w)
        up, low = _log_bounds(spec, w)
        i, j = ij
        for start in range(0, len(envs), CHUNK):
            block = envs[start : start + CHUNK]
            m = closed_loop_maps(plant_response(problem, block, w), c, fr)[spec.map][:, :, i, j]
            ex = _excess_db(np.abs(m), up, low)
            p, f = np.unravel_index(int(np.argmax(ex)), ex.shape)
            if ex[p, f] > ex0:
                ex0, p0, w0 = float(ex[p, f]), start + int(p), float(w[f])
        k = int(np.argmin(np.abs(w - w0)))
        left, right = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    return ex0, p0, w0


def check_mimo(
    problem: MimoProblem,
    design: MimoDesign,
    *,
    points: int | None = None,
    samples: int | None = None,
    random: int | None = None,
    seed: int | None = None,
    deadline: float | None = None,
) -> MimoCertificate:
    """Check a diagonal ``design`` against every spec of ``problem`` and the stability of the
    full MIMO loop for every sampled plant.

    Parameters
    ----------
    problem : MimoProblem
    design : MimoDesign
        Must have one channel per plant input.
    points, samples, random, seed
        Override ``[check]``: grid points, grid points per interval parameter, random
        members, seed.
    deadline : float, optional
        ``time.monotonic()`` after which the check stops between plants (a synthesis's
        time limit).  What it checks is unchanged: a check stopped early is ``complete =
        False`` and fails, with a note saying how far it got.

    Returns
    -------
    MimoCertificate
        ``status`` is ``"pass"`` only if the check was complete, every element of every spec
        is met everywhere checked and every sampled closed loop is stable.
    """
    if not isinstance(problem, MimoProblem):
        raise InputError(f"must be a MimoProblem, got {type(problem).__name__}", key="problem")
    if not isinstance(design, MimoDesign):
        raise InputError(f"must be a MimoDesign, got {type(design).__name__}", key="design")
    if design.size != problem.size:
        raise InputError(
            f"{design.size} channels for a {problem.size}×{problem.size} plant; a "
            "diagonal controller has one channel per plant input",
            key="controller.diagonal",
        )
    for key, value, lo, hi in (
        ("points", points, 10, 200_000),
        ("samples", samples, 2, 101),
        ("plants", random, 0, 100_000),
        ("seed", seed, 0, 2**32 - 1),
    ):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi
        ):
            raise InputError(f"must be an integer between {lo} and {hi}, got {value!r}", key=key)
    labels, envs = plant_sample(problem, samples=samples, random=random, seed=seed)
    omega = check_grid(problem, design, envs, points=points)
    best = _worst_block(problem, design, envs, omega, deadline)
    results = []
    zoomed = True  # every worst grid point refined between its neighbours
    for k, s in enumerate(problem.specs):
        for e, ij in enumerate(s.elements):
            ex, p, fi = best[k][e]
            if p < 0:  # the band lies outside the grid: nothing was checked
                results.append(
                    MimoSpecResult(
                        s.name, s.map, ij, s.element_label(ij), math.inf, math.nan, "", -1, s.band
                    )
                )
                continue
            if problem.plant.is_measured:
                w = omega[fi]  # nothing is known between measured frequencies
            elif deadline is not None and time.monotonic() > deadline:
                # past the deadline the peak between grid points is not looked for: the
                # grid value is reported, and the check is incomplete
                zoomed = False
                w = omega[fi]
            else:
                ex, p, w = _zoom(problem, design, envs, s, ij, omega, fi, (ex, p, omega[fi]))
            results.append(
                MimoSpecResult(s.name, s.map, ij, s.element_label(ij), ex, w, labels[p], p, s.band)
            )
    stability = _stability(problem, design, labels, envs, deadline)
    pf_lines, pf_stable = prefilter_stability(design)
    done = zoomed and best.plants_done == len(envs) and stability.plants_checked == len(envs)
    notes = stability.notes
    if not done:
        notes += (
            f"the check stopped at the time limit: magnitudes on {best.plants_done} "
            f"and stability on {stability.plants_checked} of {len(envs)} plants"
            + ("" if zoomed else ", worst points not refined between grid points")
            + " (an incomplete check does not pass)",
        )
    return MimoCertificate(
        problem=problem.name,
        design=design.name,
        specs=tuple(results),
        stability=stability,
        plants_checked=len(envs),
        frequencies_checked=int(omega.size),
        omega_range=(float(omega[0]), float(omega[-1])),
        seed=problem.check.seed if seed is None else seed,
        notes=notes,
        complete=done,
        prefilter=pf_lines,
        prefilter_stable=pf_stable,
    )


def prefilter_stability(design: MimoDesign) -> tuple[tuple[str, ...], bool]:
    """Per prefilter channel its largest pole real part (``np.roots`` of its denominator);
    stable when every pole has a real part below ``-STABLE_TOL·max(1, |p|)``."""
    if design.prefilter is None:
        return (), True
    lines, ok = [], True
    for i, f in enumerate(design.prefilter):
        den = np.trim_zeros(np.asarray(f.den, float), "f")
        poles = np.roots(den) if den.size > 1 else np.zeros(0)
        if poles.size == 0:
            lines.append(f"f{i + 1}: constant")
            continue
        bad = poles.real >= -STABLE_TOL * np.maximum(1.0, np.abs(poles))
        ok = ok and not bool(bad.any())
        lines.append(
            f"f{i + 1}: largest pole real part {float(poles.real.max()):.4g}"
            + (" (UNSTABLE)" if bad.any() else "")
        )
    return tuple(lines), ok


# -- stability of the MIMO interconnection ----------------------------------------------


def _element_ss(e, env: Mapping) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, D)`` of one element (B a column, C a row)."""
    values = {k: env[k] for k in e.parameters}
    num, den, _ = e.rational(values)
    if den.size == 1 or not e.depends_on_s:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), float(num[-1] / den[-1])
    sys = e.state_space(values)
    return (
        np.asarray(sys.A, float),
        np.asarray(sys.B, float),
        np.asarray(sys.C, float),
        float(np.asarray(sys.D).item()),
    )


def _krylov_basis(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the controllable subspace of (A, B): block Krylov with full
    re-orthogonalisation and SVD rank decisions (the staircase of tb01pd, in numpy)."""
    n = A.shape[0]
    V = np.zeros((n, 0))
    if n == 0:
        return V
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)))
    W = B
    while V.shape[1] < n:
        for _ in range(2):  # twice is enough (Kahan–Parlett)
            W = W - V @ (V.T @ W)
        if W.size == 0:
            break
        U, sv, _ = np.linalg.svd(W, full_matrices=False)
        r = int(np.sum(sv > REDUCE_TOL * scale))
        if r == 0:
            break
        Unew = U[:, :r]
        V = np.hstack([V, Unew])
        W = A @ Unew
    return V[:, :n]


def _reduced(A, B, C):
    V = _krylov_basis(A, B)
    A, B, C = V.T @ A @ V, V.T @ B, C @ V
    Wo = _krylov_basis(A.T, C.T)
    return Wo.T @ A @ Wo, Wo.T @ B, C @ Wo


def plant_state_space(matrix: Sequence[Sequence], env: Mapping, *, reduce: bool = True):
    """One MIMO state-space realisation of a plant matrix of expressions.

    Parameters
    ----------
    matrix : n×n of Expression
    env : mapping
        Parameter values.
    reduce : bool
        Reduce the stacked element realisations to their controllable and observable part
        (module docstring); False gives the stack itself.

    Returns
    -------
    control.StateSpace
    """
    import control

    n = len(matrix)
    blocks = [[_element_ss(e, env) for e in row] for row in matrix]
    nx = sum(b[0].shape[0] for row in blocks for b in row)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    C = np.zeros((n, nx))
    D = np.zeros((n, n))
    at = 0
    for i, row in enumerate(blocks):
        for j, (a, b, c, d) in enumerate(row):
            k = a.shape[0]
            A[at : at + k, at : at + k] = a
            B[at : at + k, j] = b[:, 0]
            C[i, at : at + k] = c[0, :]
            D[i, j] = d
            at += k
    if reduce and nx:
        A, B, C = _reduced(A, B, C)
    return control.ss(A, B, C, D)


def _controller_ss(design: MimoDesign):
    import control

    parts = [ch.state_space() for ch in design.channels]
    return control.append(*parts) if len(parts) > 1 else parts[0]


def _equivalence_gap(sys, matrix, env: Mapping) -> float:
    """Largest relative difference of a realisation from the element-wise response."""
    w = np.array([0.037, 0.41, 2.3, 13.0, 170.0])
    ref = np.array(
        [
            [
                [
                    e.frequency_response(np.array([x]), {k: env[k] for k in e.parameters})[0]
                    for e in row
                ]
                for row in matrix
            ]
            for x in w
        ]
    )
    got = np.moveaxis(np.asarray(sys(1j * w)).reshape(len(matrix), len(matrix), w.size), -1, 0)
    scale = np.maximum(np.abs(ref), 1e-12 * max(1.0, float(np.abs(ref).max())))
    return float(np.max(np.abs(got - ref) / scale))


def closed_loop_poles(
    problem: MimoProblem, design: MimoDesign, env: Mapping
) -> tuple[np.ndarray, str]:
    """Poles of ``feedback(P·C, I)`` for one plant (python-control MIMO state space), and a
    note ('' normally) when the plant realisation could not be reduced."""
    import control

    note = ""
    if problem.plant.is_state_space:  # the given realisation is the plant, modes and all
        plant = control.ss(*problem.plant.realisations[env["_model"]])
        cl = control.feedback(plant * _controller_ss(design), np.eye(problem.size))
        return np.asarray(cl.poles(), dtype=complex), note
    matrix = _matrix_of(problem, env)
    plant = plant_state_space(matrix, env)
    gap = _equivalence_gap(plant, matrix, env)
    if not gap <= EQUIVALENCE_TOL:
        plant = plant_state_space(matrix, env, reduce=False)
        note = (
            f"the reduced plant realisation differed from the elements by {gap:.2g}; "
            "the unreduced element stack was used (its hidden modes are closed-loop "
            "eigenvalues too)"
        )
    loop = plant * _controller_ss(design)
    cl = control.feedback(loop, np.eye(problem.size))
    return np.asarray(cl.poles(), dtype=complex), note


def _stability(
    problem: MimoProblem,
    design: MimoDesign,
    labels: list[str],
    envs: list[dict],
    deadline: float | None = None,
) -> MimoStability:
    if problem.plant.is_measured or problem.plant.has_delay:
        # no finite state space: the winding of det(I + P·C) (_nyquist.py)
        from ._nyquist import nyquist_stability

        return MimoStability(
            **nyquist_stability(problem, design, labels, envs, _matrix_of, deadline)
        )
    worst, at = -math.inf, ""
    unstable: list[str] = []
    notes: list[str] = []
    checked = 0
    for label, env in zip(labels, envs, strict=True):
        if deadline is not None and time.monotonic() > deadline:
            break
        checked += 1
        try:
            poles, note = closed_loop_poles(problem, design, env)
        except (ValueError, np.linalg.LinAlgError) as err:
            # an ill-posed loop (I + D_P·D_C singular) has no closed-loop realisation
            unstable.append(f"{label}: ill-posed loop ({err})")
            continue
        if note and note not in notes:
            notes.append(note)
        if poles.size == 0:
            continue
        re = float(np.max(poles.real))
        if re > worst:
            worst, at = re, label
        if np.any(poles.real >= -STABLE_TOL * np.maximum(1.0, np.abs(poles))):
            unstable.append(f"{label}: pole at {poles[np.argmax(poles.real)]:.6g}")
    return MimoStability(
        plants_checked=checked,
        unstable_plants=len(unstable),
        worst_real_part=worst,
        at_plant=at,
        unstable_examples=tuple(unstable[:5]),
        notes=tuple(notes),
        plants_sampled=len(envs),
    )
