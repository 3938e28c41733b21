"""Closed-loop stability of the MIMO loop by the generalised Nyquist criterion.

For plants with delays (``exp(-T*s)`` factors in elements) and measured plants there is no
finite state-space interconnection, so the checker counts the closed-loop right-half-plane
zeros of the return difference ``g(s) = det(I + P(s)·C(s))`` instead (MacFarlane and
Postlethwaite's generalised Nyquist criterion):

    Z = P_ol − N,

with ``N`` the counter-clockwise windings of ``g(jω)`` round 0 over the Nyquist contour
(indented to the right of the loop's poles at the origin) and ``P_ol`` the open-loop
right-half-plane poles.  The loop is stable when ``Z = 0``.

- ``P_ol`` is counted from the rational parts: every element's denominator roots (the
  element-wise realisation, the one :mod:`qftsynth.mimo.check` stacks) plus every controller
  channel's.  An unstable pole shared by several elements is then counted once per element;
  a minimal realisation has fewer, so the count can only report a stable loop unstable,
  never the reverse (Z of the minimal plant is at most Z of the stack, and neither is < 0).
- ``N`` is read on the positive imaginary axis and doubled (conjugate symmetry); the
  indentation round the origin adds ``−k/2`` turns, ``k`` the order of ``g``'s pole at 0
  (read from its low-frequency slope; more integrators in the elements and channels than
  that — integrators the transfer matrix shares — leave modes at 0 in the element-wise
  loop, and the count is *undecided*).
- **The grid.**  Four decades below the slowest nonzero root of the elements and channels
  (where ``g`` is in its ``K/s^k`` asymptote) to four above the fastest root or 1/delay,
  :data:`PER_DECADE` points per decade, points round every lightly damped root, then
  refined by bisection wherever the phase of ``g`` moves by more than :data:`REFINE_STEP`
  between neighbours (:data:`REFINE_ROUNDS` rounds).  A step still above π/2, ``g`` not
  near 1 at the top of the grid (a delay spinning a loop that is not small), or ``|g|``
  vanishing on the axis (a closed-loop pole on it) make the count **undecided**, and an
  undecided plant is never counted stable.
- **Measured plants** are known at their measured frequencies only: ``g`` is evaluated
  there and nowhere else, ``P_ol`` counts the controller's poles and assumes none in the
  plant, and the winding outside the measured band is assumed to be zero.  So the verdict
  is a count under premises, stated in the certificate's notes (as the SISO checker's
  caveat for measured plants, :func:`qftsynth.check.measured_stability_caveat`, words it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["winding_count", "nyquist_stability", "PER_DECADE", "REFINE_STEP", "REFINE_ROUNDS"]

PER_DECADE = 2000
"""Initial grid density of a delayed plant's count (points per decade)."""
REFINE_STEP = math.pi / 8
"""Phase step of ``g`` between neighbours above which the interval is bisected."""
REFINE_ROUNDS = 12
REFINE_MAX = 200_000
"""Most points a plant's grid may grow to by refinement."""
SPAN = 1e4
"""The grid reaches SPAN× below the slowest and above the fastest root (or 1/delay)."""
RESONANCE_DAMPING = 0.05
RESONANCE_POINTS = 201
TOP_TOL = 0.5
"""``|g − 1|`` at the top of the grid must be below this (no winding beyond it)."""
ZERO_TOL = 1e-9
"""``|g| / max(1, median |g|)`` below this on the axis: a closed-loop pole on it (marginal)."""


def winding_count(g: np.ndarray, open_rhp: int, integrators: int) -> float:
    """Closed-loop RHP zeros ``Z = P_ol − N`` from ``g = det(I + L)`` on ``0 < ω_lo … ω_hi``.

    ``g`` must be in its low-frequency asymptote ``K/s^k`` (``k = integrators``) at the first
    point and near its high-frequency value at the last.  Returns NaN when a phase step
    between neighbours exceeds π/2 (the grid does not follow the phase).
    """
    steps = np.angle(g[1:] * np.conj(g[:-1]))
    if steps.size and float(np.max(np.abs(steps))) > np.pi / 2:
        return math.nan
    delta = float(np.sum(steps))
    winding = (2.0 * delta - integrators * np.pi) / (2.0 * np.pi)
    return open_rhp - winding


def _rhp_origin(den: np.ndarray) -> tuple[int, int, np.ndarray]:
    d = np.trim_zeros(np.asarray(den, dtype=float), "f")
    if d.size <= 1:
        return 0, 0, np.empty(0, dtype=complex)
    r = np.roots(d)
    scale = max(1.0, float(np.max(np.abs(r))))
    origin = np.abs(r) <= 1e-9 * scale
    rhp = (r.real > 1e-9 * scale) & ~origin
    return int(rhp.sum()), int(origin.sum()), r


def _degree(p) -> int:
    return max(0, np.trim_zeros(np.asarray(p, dtype=float), "f").size - 1)


def _axis_poles(roots: np.ndarray) -> np.ndarray:
    """The poles on the imaginary axis away from 0 (the contour is indented at 0 only)."""
    r = np.asarray(roots, dtype=complex)
    if not r.size:
        return r
    scale = max(1.0, float(np.max(np.abs(r))))
    return r[(np.abs(r.real) <= 1e-9 * scale) & (np.abs(r) > 1e-9 * scale)]


def _roots(p: np.ndarray) -> np.ndarray:
    p = np.trim_zeros(np.asarray(p, dtype=float), "f")
    return np.roots(p) if p.size > 1 else np.empty(0, dtype=complex)


def _resonances(roots: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Points round every lightly damped root (a log grid can step over a resonance)."""
    r = roots[roots.imag > 0]
    wn = np.abs(r)
    keep = (np.abs(r.real) < RESONANCE_DAMPING * wn) & (wn >= lo) & (wn <= hi)
    out = []
    for x in r[keep]:
        wd = float(x.imag)
        sigma = max(abs(float(x.real)), 1e-12 * wd)
        t = np.linspace(-1.0, 1.0, RESONANCE_POINTS) * math.asinh(0.05 * wd / sigma)
        pts = wd + sigma * np.sinh(t)
        out.append(pts[pts > 0])
    return np.concatenate(out) if out else np.empty(0)


def _slope_order(g: np.ndarray, w: np.ndarray) -> int:
    """Order of ``g``'s pole at 0 from its slope over the first points (−20 dB/dec each)."""
    m = max(2, min(20, w.size // 50))
    slope = np.polyfit(np.log10(w[:m]), np.log10(np.abs(g[:m])), 1)[0]
    return int(max(0, round(-slope)))


def _refine(ret_diff, w: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bisect (geometrically) every interval where the phase of ``g`` steps by more than
    :data:`REFINE_STEP`, up to :data:`REFINE_ROUNDS` rounds or :data:`REFINE_MAX` points."""
    for _ in range(REFINE_ROUNDS):
        steps = np.abs(np.angle(g[1:] * np.conj(g[:-1])))
        fast = np.flatnonzero(steps > REFINE_STEP)
        if not fast.size or w.size + fast.size > REFINE_MAX:
            break
        mid = np.sqrt(w[fast] * w[fast + 1])
        gm = ret_diff(mid)
        w = np.insert(w, fast + 1, mid)
        g = np.insert(g, fast + 1, gm)
    return w, g


def _controller_counts(design) -> tuple[int, int, list[np.ndarray]]:
    rhp = origin = 0
    roots = []
    for ch in design.channels:
        r, o, p = _rhp_origin(ch.den)
        rhp, origin = rhp + r, origin + o
        roots += [p, _roots(ch.num)]
    return rhp, origin, roots


def _verdict(z: float) -> bool:
    return bool(np.isfinite(z) and abs(z) < 0.25)


def delayed_plant_count(
    matrix: Sequence[Sequence], env: Mapping, design, c_counts=None
) -> tuple[float, str, int]:
    """``(Z, why-undecided or '', grid points)`` of one plant given as a matrix of
    expressions (delays allowed) under the diagonal ``design``."""
    n = len(matrix)
    c_rhp, c_origin, c_roots = c_counts or _controller_counts(design)
    p_rhp = p_origin = 0
    roots = list(c_roots)
    delays = []
    plant_poles = []
    biproper = False
    for row in matrix:
        for j, e in enumerate(row):
            num, den, tau = e.rational({k: env[k] for k in e.parameters})
            if not np.any(num):
                continue  # a zero element adds no mode
            r, o, p = _rhp_origin(den)
            p_rhp, p_origin = p_rhp + r, p_origin + o
            roots += [p, _roots(num)]
            plant_poles.append(p)
            ch = design.channels[j]
            excess = _degree(den) + _degree(ch.den) - _degree(num) - _degree(ch.num)
            biproper = biproper or excess <= 0
            if tau > 0:
                delays.append(tau)
    p_poles = np.concatenate(plant_poles) if plant_poles else np.empty(0, dtype=complex)
    c_poles = [_roots(ch.den) for ch in design.channels]
    allr = np.concatenate(roots) if roots else np.empty(0, dtype=complex)
    mag = np.abs(allr)
    nz = mag[mag > 1e-9 * max(1.0, float(mag.max(initial=0.0)))]
    lo = (float(nz.min()) if nz.size else 1.0) / SPAN
    hi_root = max(float(nz.max()) if nz.size else 1.0, 1.0 / min(delays) if delays else 1.0)
    hi = hi_root * SPAN
    count = int(math.ceil(PER_DECADE * math.log10(hi / lo))) + 1
    w = np.union1d(np.geomspace(lo, hi, count), _resonances(allr, lo, hi))

    def ret_diff(x: np.ndarray) -> np.ndarray:
        P = np.empty((x.size, n, n), dtype=complex)
        for i, row in enumerate(matrix):
            for j, e in enumerate(row):
                P[:, i, j] = e.frequency_response(x, {k: env[k] for k in e.parameters})
        c = np.array([ch.frequency_response(x) for ch in design.channels]).T  # (n_freq, n)
        return np.linalg.det(np.eye(n) + P * c[:, None, :])

    poles = np.concatenate([p_poles, *c_poles]) if (p_poles.size or c_poles) else p_poles
    on_axis = _axis_poles(poles)
    if on_axis.size:
        # a double pole of det there shows no phase step, and the count would miss two
        # indentations: never counted stable
        w0 = float(np.min(np.abs(on_axis.imag)))
        return (
            math.nan,
            (
                f"an open-loop pole on the imaginary axis at ±j{w0:.4g} (the contour is indented "
                "at the origin only)"
            ),
            0,
        )
    if delays and biproper:
        # det(I + P·C) − 1 is then a sum of terms with different delays that need not settle
        # beyond the grid
        return (
            math.nan,
            (
                "a biproper element of P·C with delays: det(I + P·C) need not settle at high "
                "frequency, the winding beyond the grid is not known"
            ),
            0,
        )
    with np.errstate(all="ignore"):
        g = ret_diff(w)
        w, g = _refine(ret_diff, w, g)
    why = _undecided(g, w, p_origin + c_origin)
    if why:
        return math.nan, why, int(w.size)
    return winding_count(g, p_rhp + c_rhp, p_origin + c_origin), "", int(w.size)


def _undecided(
    g: np.ndarray, w: np.ndarray, integrators: int | None, *, top_decade: bool = True
) -> str:
    if not np.all(np.isfinite(g)):
        return "det(I + P·C) is not finite on the axis (a pole of the loop on it)"
    scale = max(1.0, float(np.median(np.abs(g))))
    k = int(np.argmin(np.abs(g)))
    if abs(g[k]) < ZERO_TOL * scale:
        return f"det(I + P·C) vanishes at {w[k]:.4g} rad/s (a closed-loop pole on the axis)"
    # a model's grid ends four decades past its fastest root: its whole top decade must have
    # settled, not its last point alone; measured data end where they end (the caveat says so)
    top = w >= w[-1] / 10.0 if top_decade else w >= w[-1]
    gap = float(np.max(np.abs(g[top] - 1.0)))
    if gap > TOP_TOL:
        return (
            f"|det(I + P·C) − 1| reaches {gap:.3g} in the top decade of the grid "
            f"(up to {w[-1]:.4g} rad/s), not small: the winding beyond it is not known"
        )
    steps = np.abs(np.angle(g[1:] * np.conj(g[:-1])))
    if steps.size and float(steps.max()) > np.pi / 2:
        j = int(np.argmax(steps))
        return (
            f"the phase of det(I + P·C) steps by {math.degrees(steps[j]):.0f}° between "
            f"{w[j]:.4g} and {w[j + 1]:.4g} rad/s even after refinement"
        )
    if integrators is not None:
        order = _slope_order(g, w)
        if order != integrators:
            return (
                f"the elements and channels have {integrators} poles at the origin but "
                f"det(I + P·C) has a pole of order {order} there (integrators shared by "
                "elements): the element-wise loop keeps modes at 0"
            )
    return ""


def measured_plant_count(P: np.ndarray, w: np.ndarray, design, c_counts=None) -> tuple[float, str]:
    """``(Z, why-undecided or '')`` of one measured plant ``P`` (n_freq, n, n) on its own
    measured frequencies ``w``, assuming no right-half-plane plant poles."""
    n = P.shape[-1]
    c_rhp, c_origin, _ = c_counts or _controller_counts(design)
    c = np.array([ch.frequency_response(w) for ch in design.channels]).T
    with np.errstate(all="ignore"):
        g = np.linalg.det(np.eye(n) + P * c[:, None, :])
    why = _undecided(g, w, None, top_decade=False)
    if why:
        return math.nan, why.replace("even after refinement", "(the data do not fix the winding)")
    k = _slope_order(g, w)
    if k and abs(g[0]) < 2.0:
        return math.nan, (
            f"|det(I + P·C)| = {abs(g[0]):.3g} at the lowest measured frequency, not ≫ 1 "
            "(the indentation round the loop's integrators is not known)"
        )
    if k < c_origin:
        k = c_origin
    return winding_count(g, c_rhp, k), ""


def nyquist_stability(
    problem, design, labels: list[str], envs: list[dict], matrix_of, deadline=None
) -> dict:
    """The fields of a :class:`~qftsynth.mimo.check.MimoStability` of every sampled plant by
    generalised Nyquist (module docstring): plants with delays, or measured plants.

    ``matrix_of(problem, env)`` gives a sampled plant's matrix of expressions (the checker's
    own, passed in so that this module does not import the checker back)."""
    plant = problem.plant
    c_counts = _controller_counts(design)
    unstable: list[str] = []
    undecided: list[str] = []
    worst_z, at = -math.inf, ""
    checked = 0
    points = 0
    for label, env in zip(labels, envs, strict=True):
        if deadline is not None and time.monotonic() > deadline:
            break
        checked += 1
        if plant.is_measured:
            k = env["_model"]
            z, why = measured_plant_count(
                plant.measured.responses[k], plant.measured.omega, design, c_counts
            )
        else:
            z, why, npts = delayed_plant_count(matrix_of(problem, env), env, design, c_counts)
            points = max(points, npts)
        if why:
            undecided.append(f"{label}: undecided ({why})")
            continue
        if z > worst_z:
            worst_z, at = z, label
        if not _verdict(z):
            # counted element by element: with an unstable pole shared by elements, some of
            # these may be modes of the element-wise stack rather than of the plant
            unstable.append(
                f"{label}: Nyquist count Z = {z:.3g} closed-loop poles in the right half-plane "
                "(open-loop RHP poles counted per element)"
            )
    notes = []
    if plant.is_measured:
        w = plant.measured.omega
        notes.append(
            f"stability by generalised Nyquist on the measured grid only ({w[0]:.4g}.."
            f"{w[-1]:.4g} rad/s, {w.size} points): the counts assume no right-half-plane "
            "plant poles and no winding of det(I + P·C) outside the measured band (the data "
            "do not reach ω→0/∞); a model would be needed to prove more"
        )
        # the controller's own corners outside the data: its phase moves where the count
        # sees nothing (the SISO caveat names them the same way)
        roots = np.concatenate([r for r in c_counts[2] if r.size] or [np.empty(0)])
        mag = np.abs(roots)
        mag = mag[mag > 1e-12 * max(1.0, float(mag.max(initial=0.0)))]
        if np.any(mag < w[0]):
            notes.append(
                f"the controller has poles or zeros below the data (slowest {mag.min():.4g} "
                f"rad/s), so det(I + P·C) at {w[0]:.4g} rad/s is not the ω→0 asymptote the "
                "count takes it for"
            )
        if np.any(mag > w[-1]):
            notes.append(
                f"the controller has poles or zeros above the data (fastest {mag.max():.4g} "
                "rad/s), whose effect there the count does not see"
            )
    else:
        notes.append(
            "stability by generalised Nyquist: winding of det(I + P·C) on the imaginary axis "
            f"(up to {points} points per plant after refinement), open-loop RHP poles "
            "counted element by element (conservative when elements share an unstable pole)"
        )
    if undecided:
        notes.append(
            f"{len(undecided)} of {checked} plants' Nyquist counts undecided (not counted "
            f"stable), e.g. {undecided[0]}"
        )
    bad = unstable + undecided
    caveat = (
        "measured plants: the count assumes no right-half-plane plant poles and no winding "
        "outside the measured band"
        if plant.is_measured
        else ""
    )
    return dict(
        stability_caveat=caveat,
        plants_checked=checked,
        unstable_plants=len(bad),
        worst_real_part=math.nan,
        at_plant=at,
        unstable_examples=tuple(bad[:5]),
        method="generalised Nyquist: winding of det(I + P·C) around 0, Z = P_ol − N",
        notes=tuple(notes),
        plants_sampled=len(envs),
    )
