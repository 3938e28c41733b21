"""The results evaluated apart from the main scan: the exact steady-state limit of a
``steady_state_error`` spec, ``disturbance_rms`` (a quadrature over the grid) and the prefilter
realisability of tracking bounds (the spread condition of 2-DOF QFT).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..design import Design
from ..errors import InputError
from ..parallel import Executor
from ..plants import PlantSet
from ..specs import Spec
from ._grid import unverified_band
from ._response import loop_response, sensor_at
from ._result import RealisabilityResult, SpecResult
from ._scan import worst_excess, zoom_worst


def steady_state_excess(
    spec: Spec, sample: PlantSet, models, cnum, cden, dt, sensor
) -> tuple[float, int, str]:
    """Worst exact steady-state error of a ``steady_state_error`` spec over the members:
    (excess dB, member, note); see :func:`qftsynth.timespecs.steady_state_error`."""
    from ..timespecs import steady_state_error

    assert spec.steady_state is not None
    order, eps = spec.steady_state
    if not sample.has_rational_members:
        return -math.inf, -1, "exact e_ss not computed (no rational members)"
    errs = []
    zoh = sample
    if dt is not None and sample.sampling is None:
        # a discrete controller on a continuous problem: the limit of the sampled loop
        from ..sampling import Sampling

        try:
            zoh = sample.sampled(Sampling(float(dt)))
        except InputError as err:
            return -math.inf, -1, f"exact e_ss not computed ({err.reason})"
    if zoh.sampling is not None:
        import control

        for form, sysd, k in zoh.zoh_models():
            if form == "ss":
                tf = control.tf(sysd)
                nd, dd = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
            else:
                nd, dd = sysd
            dd = np.concatenate([dd, np.zeros(k)]) if k else dd
            errs.append(steady_state_error(np.polymul(nd, cnum), np.polymul(dd, cden), order, dt))
    else:
        for m in models:
            errs.append(
                steady_state_error(np.polymul(m.num, cnum), np.polymul(m.den, cden), order, dt)
            )
    e = np.array(errs)
    i = int(np.argmax(e))
    worst = float(e[i])
    with np.errstate(divide="ignore"):
        ex = float(20 * np.log10(worst / eps)) if worst > 0 else -math.inf
    return ex, i, f"exact e_ss ≤ {worst:.4g} over the members (bound {eps:g})"


def rms_result(
    spec: Spec, label: str, design: Design, sample: PlantSet, omega: np.ndarray, sensor
) -> SpecResult:
    """``disturbance_rms`` on the checker's own dense, refined grid (trapezoid quadrature of
    ``∫|D·S|² dω`` for the design and for the reference controller, :meth:`Spec.rms_ratio`);
    the excess is ``20·log10(ratio/bound)``."""
    if sample.kind == "disk" or sample.member_disk is not None:
        return SpecResult(
            spec.kind,
            label,
            float("nan"),
            float("nan"),
            "",
            -1,
            note="not verified: disturbance_rms is evaluated on sampled plants, not on disks",
        )
    P = sample.response(omega)
    lr = loop_response(design, P, omega, sensor_at(sensor, omega))
    ratio, at = spec.rms_ratio(P, lr.S, omega, sample.member_keys)
    assert spec.bound is not None  # disturbance_rms has a bound (the loader's check)
    bound = float(spec.bound.magnitude(np.array([1.0]))[0])
    with np.errstate(divide="ignore"):
        ex = 20 * np.log10(ratio / bound)
    ex = np.where(np.isnan(ex), np.inf, ex)
    k = int(np.argmax(ex))
    return SpecResult(
        spec.kind,
        label,
        float(ex[k]),
        float(at[k]),
        sample.labels[k],
        k,
        note=f"RMS ratio {ratio[k]:.4g} (bound {bound:g}); at_omega is where |D·S|² peaks",
    )


def prefilter_realisability(
    specs: Sequence[Spec],
    design: Design,
    sample: PlantSet,
    omega: np.ndarray,
    limit: tuple[float, float],
    executor: Executor,
) -> tuple[RealisabilityResult, ...]:
    """The spread condition of every tracking-bounds spec, for a design without a prefilter.

    Evaluated on the checker's own plant sample and grid (with the same zoom into the worst
    frequency) as the spread form of the same spec; see :class:`RealisabilityResult`.
    """
    if design.prefilter is not None:
        return ()
    out = []
    for j, spec in enumerate(specs):
        if spec.kind != "tracking" or spec.form != "bounds":
            continue
        label = spec.name or f"{spec.kind}[{j}]"
        if spec.lower is None or spec.upper is None:
            out.append(
                RealisabilityResult(
                    label,
                    -math.inf,
                    math.nan,
                    math.inf,
                    note="one-sided bound: a prefilter gain meets it",
                )
            )
            continue
        unverified = unverified_band(spec, omega, limit)
        if unverified:
            out.append(RealisabilityResult(label, math.nan, math.nan, math.nan, note=unverified))
            continue
        spread = Spec(
            "tracking",
            lower=spec.lower,
            upper=spec.upper,
            form="spread",
            band=spec.band,
            name=label,
        )
        worst, arg = worst_excess([spread], design, sample, omega, executor)
        w, worst, arg = zoom_worst(0, spread, design, sample, omega, worst, arg, executor)
        if np.all(np.isneginf(worst[0])):
            out.append(
                RealisabilityResult(
                    label, math.nan, math.nan, math.nan, note="no checked frequency in its band"
                )
            )
            continue
        k = int(np.argmax(worst[0]))
        ex = float(worst[0, k])
        out.append(RealisabilityResult(label, ex, float(w[k]), -ex / 2))
    return tuple(out)
