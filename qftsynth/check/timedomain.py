"""The checker's time-domain specs: the response to a unit step in a disturbance, simulated.

A ``disturbance_step`` spec (:class:`qftsynth.timespecs.DisturbanceStep`) limits ``|u(t)|`` or
``|y(t)|`` after a unit step in ``d``, with ``y = P·u + G_d·d`` and ``u = −C·H·y`` (r = 0).
For every sampled member the checker forms the closed-loop map from the polynomials,

    u/d = −C·H·G_d/(1 + P·C·H) = −(n_C·n_H·n_Gd·d_P) / (d_Gd·χ),
    y/d =  G_d/(1 + P·C·H)     =  (n_Gd·d_P·d_C·d_H) / (d_Gd·χ),
    χ = d_P·d_C·d_H + n_P·n_C·n_H,

cancels the factors that ``G_d`` and ``P`` share exactly (a disturbance entering through the
plant's own poles, ``G_d = P`` at the input, is the common case: those poles are not modes of
the closed loop), and then:

* **stability** — any remaining pole with ``Re λ >= 0`` fails the spec (the response grows
  without bound; the excess is ``+inf``), as does an improper map (an impulse in the response);
* **simulation** — python-control's ``forced_response`` of the map's state-space realisation for
  ``d = 1``: the input is constant, so the values at the grid points are those of the exact
  discretisation (matrix exponential), not of an integrator's approximation.  The grid runs to
  ``HORIZON_TIME_CONSTANTS`` time constants of the slowest closed-loop pole (``10/min|Re λ|``:
  the transient left there is ``e^−10 ≈ 4.5·10⁻⁵`` of its size), or to the spec's ``horizon``
  when it gives one, with a step of ``1/(STEPS_PER_FASTEST·max|λ|)`` (at most ``MAX_POINTS``
  points; a coarser step is stated in the result).  Around the largest grid value the response
  is simulated again from the state there on a grid ``REFINE_POINTS`` times finer, so a peak
  between two grid points is found; without a horizon the final value ``|map(0)|`` is
  included exactly;
* **result** — the worst member's peak against the limit: excess ``20·log10(peak/limit)`` dB,
  the time of the peak in ``at_time`` (``at_omega`` is NaN: a time response has no frequency),
  peak, limit and the simulated window in the note.

What cannot be simulated is *not verified* (and so fails), with the reason: members without a
rational model (measured FRD data), a delay in the plant or sensor (python-control has no pure
delay; an approximation would be a different loop — write a Padé factor into the model if that
is acceptable), a discrete controller or sampled-data problem, disk uncertainty (a continuum of
plants with no model each), an ESO design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..timespecs import STEP_SIGNALS

__all__ = [
    "StepEvaluation",
    "disturbance_step_evaluation",
    "disturbance_step_map",
    "simulate_step",
    "HORIZON_TIME_CONSTANTS",
    "STEPS_PER_FASTEST",
    "MAX_POINTS",
    "REFINE_POINTS",
]

HORIZON_TIME_CONSTANTS = 10.0
"""The simulation runs to this many time constants of the slowest closed-loop pole."""
STEPS_PER_FASTEST = 20.0
"""Grid points per time constant (or radian of oscillation) of the fastest closed-loop pole."""
MAX_POINTS = 200_001
"""Largest grid of one simulation (a stiffer loop gets a coarser step, which is stated)."""
REFINE_POINTS = 400
"""Points of the second simulation across the two grid steps around the grid's peak."""
_SAME_ROOT = 1e-8


def _cancel_common(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a`` and ``b`` (descending coefficients) with their common roots divided out.

    Only roots that agree to ``_SAME_ROOT`` relative are common: this removes the factors a
    disturbance path shares with the plant by construction, not near-cancellations."""
    ra, rb = list(np.roots(a)), list(np.roots(b))
    common = []
    for r in list(ra):
        for j, q in enumerate(rb):
            if abs(r - q) <= _SAME_ROOT * max(1.0, abs(r)):
                common.append(r)
                rb.pop(j)
                break
    if not common:
        return a, b
    for r in common:
        ra.remove(r)
    ka, kb = a[0], b[0]
    return (
        ka * np.real(np.poly(ra)) if ra else np.array([ka]),
        kb * np.real(np.poly(rb)) if rb else np.array([kb]),
    )


def disturbance_step_map(
    step, pnum, pden, cnum, cden, hnum=(1.0,), hden=(1.0,)
) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` of ``u/d`` (``step.signal == "input"``) or ``y/d`` (``"output"``) for
    the plant ``pnum/pden``, controller ``cnum/cden`` and sensor ``hnum/hden`` (module
    docstring), with the factors G_d shares with P cancelled; ``den`` monic."""
    gn, gd, _ = step.disturbance.rational()
    pnum, pden, cnum, cden = (np.atleast_1d(np.asarray(x, float)) for x in (pnum, pden, cnum, cden))
    hnum, hden = np.atleast_1d(np.asarray(hnum, float)), np.atleast_1d(np.asarray(hden, float))
    chi = np.polyadd(
        np.polymul(np.polymul(pden, cden), hden), np.polymul(np.polymul(pnum, cnum), hnum)
    )
    gd_left, pden_left = _cancel_common(np.asarray(gd, float), pden)
    if step.signal == "input":
        num = -np.polymul(np.polymul(np.polymul(cnum, hnum), gn), pden_left)
    else:
        num = np.polymul(np.polymul(np.polymul(gn, pden_left), cden), hden)
    den = np.polymul(gd_left, chi)
    den = np.trim_zeros(den, "f")
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    return num / den[0], den / den[0]


def simulate_step(num: np.ndarray, den: np.ndarray, horizon: float | None = None) -> dict:
    """Peak of ``|g(t)|`` for the unit-step response of the stable, proper ``num/den``.

    Returns
    -------
    dict
        ``peak``, ``at_time``, ``final`` (``g(0)``), ``t_end``, ``dt``, ``slowest`` (the
        slowest pole), ``capped`` (whether ``MAX_POINTS`` set the step).
    """
    import control

    poles = np.roots(den)
    sigma = float(np.min(-poles.real)) if poles.size else math.inf
    fastest = float(np.max(np.abs(poles))) if poles.size else 1.0
    final = float(np.polyval(num, 0.0) / np.polyval(den, 0.0))
    if not poles.size:
        # a static gain: the response is the constant num/den from t = 0
        return {
            "peak": abs(final),
            "at_time": 0.0,
            "final": final,
            "t_end": 0.0,
            "dt": 0.0,
            "slowest": math.nan,
            "capped": False,
        }
    t_end = horizon if horizon is not None else HORIZON_TIME_CONSTANTS / sigma
    dt = 1.0 / (STEPS_PER_FASTEST * fastest)
    n = int(math.ceil(t_end / dt)) + 1
    capped = n > MAX_POINTS
    n = max(min(n, MAX_POINTS), 3)
    t = np.linspace(0.0, t_end, n)
    sys = control.ss(control.tf(num, den))
    res = control.forced_response(sys, T=t, U=np.ones(n), return_x=True)
    y, x = np.asarray(res.outputs).ravel(), np.atleast_2d(res.states)
    k = int(np.argmax(np.abs(y)))
    peak, at = float(abs(y[k])), float(t[k])
    if 0 < k < n - 1 or (k == 0 and n > 1):
        # a peak between grid points: simulate the two steps around it again, finer, from the
        # state at the step before (the exact discretisation again, so no accuracy is lost)
        a, b = max(k - 1, 0), min(k + 1, n - 1)
        tf_ = np.linspace(t[a], t[b], REFINE_POINTS + 1)
        fine = control.forced_response(sys, T=tf_ - t[a], U=np.ones(tf_.size), X0=x[:, a])
        yf = np.asarray(fine.outputs).ravel()
        kf = int(np.argmax(np.abs(yf)))
        if abs(yf[kf]) > peak:
            peak, at = float(abs(yf[kf])), float(tf_[kf])
    if horizon is None and abs(final) > peak:
        # the response tends to its final value: past the window it is the supremum
        peak, at = abs(final), math.inf
    slowest = poles[int(np.argmin(-poles.real))]
    return {
        "peak": peak,
        "at_time": at,
        "final": final,
        "t_end": float(t_end),
        "dt": float(t[1] - t[0]),
        "slowest": complex(slowest),
        "capped": capped,
    }


@dataclass(frozen=True)
class StepEvaluation:
    """The worst member of a ``disturbance_step`` spec: what the checker's result reports.

    ``excess_db`` is NaN when the spec could not be verified (``note`` says why), ``+inf``
    for an unstable or improper map; ``at_time`` is the time of the peak (``inf``: the final
    value), ``plant`` the member's index in the sample (−1 when none)."""

    excess_db: float
    at_time: float
    plant: int
    plant_label: str
    note: str


def _not_verified(why: str) -> StepEvaluation:
    return StepEvaluation(math.nan, math.nan, -1, "", f"not verified: {why}")


def disturbance_step_evaluation(
    spec, design, sample, problem, cnum: np.ndarray, cden: np.ndarray
) -> StepEvaluation:
    """A ``disturbance_step`` spec over the members of ``sample`` for the controller
    ``cnum/cden`` of ``design`` (module docstring)."""
    label = spec.name or spec.kind
    step = spec.disturbance_step
    what = STEP_SIGNALS[step.signal]
    if design.eso is not None:
        return _not_verified("the time response of an ESO loop is not simulated")
    if design.controller.is_discrete or problem.sampling is not None:
        return _not_verified(
            "a discrete controller (sampled-data loop) is not "
            "simulated; the disturbance-step limit is checked on continuous "
            "loops only"
        )
    if sample.kind == "disk" or sample.member_disk is not None:
        return _not_verified(
            "disk uncertainty is a continuum of plants without "
            "a model each: a time response cannot be simulated for it"
        )
    if not sample.has_rational_members:
        return _not_verified(
            "the plant members have no rational model "
            "(measured frequency responses): a time response cannot be "
            "simulated from them"
        )
    hnum, hden, hdelay = (
        problem.sensor.rational() if problem.sensor is not None else (np.ones(1), np.ones(1), 0.0)
    )
    # (ratio to the limit, member, note or simulation record, time of the peak)
    worst: tuple[float, int, Any, float] | None = None
    for i, m in enumerate(sample.rational_models()):
        where = sample.labels[i]
        if m.delay or hdelay or m.dt:
            return _not_verified(
                f"member {where} has a delay "
                f"({m.delay + hdelay:g} s) and python-control simulates "
                "rational models only (write a Padé approximation into the "
                "model if acceptable)"
                if not m.dt
                else f"member {where} is a discrete-time model"
            )
        num, den = disturbance_step_map(step, m.num, m.den, cnum, cden, hnum, hden)
        r: tuple[float, int, Any, float]
        if num.size > den.size:
            r = (
                math.inf,
                i,
                f"{label}: d → {step.signal} is improper for {where} (an "
                f"impulse in {what} at t = 0)",
                0.0,
            )
        else:
            poles = np.roots(den)
            scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
            if poles.size and np.max(poles.real) >= -1e-9 * scale:
                bad = poles[int(np.argmax(poles.real))]
                r = (
                    math.inf,
                    i,
                    f"closed loop unstable for {where} (pole at "
                    f"{bad.real:.4g}{bad.imag:+.4g}j): {what} grows without bound",
                    math.nan,
                )
            else:
                sim = simulate_step(num, den, step.horizon)
                r = (sim["peak"] / step.limit, i, sim, sim["at_time"])
        if worst is None or r[0] > worst[0]:
            worst = r
        if math.isinf(worst[0]):
            break
    assert worst is not None, "at least one member is simulated"
    ratio, i, info, at_time = worst
    with np.errstate(divide="ignore"):
        ex = 20 * math.log10(ratio) if ratio > 0 else -math.inf
    if isinstance(info, str):
        note = info
    else:
        op = ">" if ex > 0 else "≤"
        when = (
            "as t → ∞ (the final value)"
            if math.isinf(info["at_time"])
            else f"at t = {info['at_time']:.4g} s"
        )
        sl = info["slowest"]
        window = (
            f"simulated 0..{info['t_end']:.4g} s = the horizon"
            if step.horizon
            else f"simulated 0..{info['t_end']:.4g} s ({HORIZON_TIME_CONSTANTS:g} time "
            f"constants of the slowest closed-loop pole {sl.real:.4g}"
            + (f"{sl.imag:+.4g}j" if sl.imag else "")
            + ")"
        )
        note = (
            f"time-domain {step.signal} peak {what} = {info['peak']:.4g} {op} limit "
            f"{step.limit:g} {when}; {window}, step {info['dt']:.3g} s"
            + (" (coarsened to the point cap)" if info["capped"] else "")
            + f", final value {info['final']:.4g}"
        )
    return StepEvaluation(
        float(ex),
        float(at_time) if at_time is not None else math.nan,
        int(i),
        sample.labels[i],
        note,
    )
