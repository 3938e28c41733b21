"""The checks that the specs fit the plant and the loop, once every table is parsed: the
sampled-data loop's Nyquist limit (:func:`sampled_setup`), a tabulated weight's range
(:func:`table_band`), per-member bounds, and the time-domain, margin and crossover specs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .._validate import did_you_mean
from ..errors import InputError
from ..expr import Expression
from ..plants import PlantSet
from ..sampling import Sampling
from ..specs import ParameterWeight, Spec
from ._options import CheckOptions, EsoSetup
from ._values import keyed

__all__ = [
    "sampled_setup",
    "table_band",
    "per_member_fits",
    "time_domain_fits",
    "margin_fits",
    "parameter_weight_fits",
]


def sampled_setup(
    sampling: Sampling,
    plant: PlantSet,
    design: tuple[float, ...],
    specs: tuple[Spec, ...],
    check: CheckOptions,
    eso: EsoSetup | None,
    sensor: Expression | None,
    *,
    explicit_max: bool = False,
) -> tuple[PlantSet, CheckOptions]:
    """The ZOH-sampled plant and the checker's grid of a sampled-data problem, validated.

    The sampled loop's response is periodic in ω and conjugate-symmetric about the Nyquist
    frequency π/Ts, so everything lives on 0 < ω ≤ π/Ts: design frequencies and bands must lie
    below it (an open band or a spec without band ends there), and the checker's grid stops
    there; without an explicit ``check.max`` the grid runs up to it.

    Parameters
    ----------
    sampling : Sampling
    plant : PlantSet
        The plant in s, or already in z.
    design : tuple of float
    specs : tuple of Spec
    check : CheckOptions
    eso : EsoSetup or None
    sensor : Expression or None
    explicit_max : bool, optional
        Whether the file gives ``check.max``.

    Returns
    -------
    plant : PlantSet
        Sampled (:meth:`~qftsynth.plants.PlantSet.sampled`).
    check : CheckOptions
        With the grid's upper end at the Nyquist frequency at most.

    Raises
    ------
    InputError
        A sensor, a ``general`` spec, a band or design frequency at or above Nyquist, a check
        range that starts there.
    """
    ny = sampling.nyquist
    if sensor is not None:
        raise InputError(
            "sampled-data synthesis with a [sensor] is not supported (put the "
            "sensor into the plant expression: the sampler sees P·H)",
            key="controller.dt" if plant.discrete_dt is None else "sensor",
        )
    eso_specs = [(f"eso.spec[{i}]", s) for i, s in enumerate(eso.specs)] if eso else []
    for key, spec in [(f"spec[{i}]", s) for i, s in enumerate(specs)] + eso_specs:
        if spec.kind == "general":
            raise InputError(
                "general maps are not supported in sampled-data problems", key=f"{key}.kind"
            )
        if spec.band is not None:
            lo, hi = spec.band
            if lo >= ny:
                raise InputError(
                    f"band starts at {lo:g} rad/s, at or above the Nyquist "
                    f"frequency π/dt = {ny:.6g} rad/s",
                    key=f"{key}.band",
                )
            if math.isfinite(hi) and hi > ny * (1 + 1e-9):
                raise InputError(
                    f"band ends at {hi:g} rad/s, above the Nyquist frequency "
                    f"π/dt = {ny:.6g} rad/s (the sampled loop repeats beyond it; "
                    'use "inf" for up to Nyquist)',
                    key=f"{key}.band",
                )
    if design[-1] >= ny:
        raise InputError(
            f"design frequency {design[-1]:g} rad/s is at or above the Nyquist "
            f"frequency π/dt = {ny:.6g} rad/s",
            key="frequencies.design",
        )
    sampled = keyed("plant", plant.sampled, sampling)
    hi = min(check.omega_max, ny) if explicit_max else ny
    if check.omega_min >= hi:
        raise InputError(
            f"check.min {check.omega_min:g} rad/s is at or above the Nyquist "
            f"frequency {ny:.6g} rad/s",
            key="frequencies.check.min",
        )
    return sampled, replace(check, omega_max=hi)


def table_band(spec: Spec, check: CheckOptions, design: tuple[float, ...]) -> Spec:
    """A spec with a tabulated weight applies only where its table is defined.

    Its band must lie inside the table's range; without a band, the checked range and the
    design frequencies must, and the band becomes the table's range (so grid points the checker
    adds beyond the check range, around lightly damped modes, are outside the spec, not
    extrapolated).

    Parameters
    ----------
    spec : Spec
    check : CheckOptions
    design : tuple of float

    Returns
    -------
    Spec
        ``spec``, or a copy with its band set to the table's range.

    Raises
    ------
    InputError
        Tables without a common frequency, or a band or range that leaves the table's.
    """
    rng = spec.table_range()
    if rng is None:
        return spec
    lo, hi = rng
    key = next(k for k, w in spec.weights.items() if w.table_range is not None)
    if lo >= hi:
        raise InputError(
            f"the tables of this spec share no frequency ({lo:g} > {hi:g} rad/s)", key=key
        )
    tol = 1e-9
    if spec.band is not None:
        b0, b1 = spec.band
        if b0 < lo * (1 - tol) or b1 > hi * (1 + tol):
            raise InputError(
                f"band {b0:g}..{b1:g} rad/s leaves the table's range {lo:g}.."
                f"{hi:g} rad/s (no extrapolation): narrow the band or extend the "
                "table",
                key=key,
            )
        return spec
    c0, c1 = min(check.omega_min, design[0]), max(check.omega_max, design[-1])
    if c0 < lo * (1 - tol) or c1 > hi * (1 + tol):
        raise InputError(
            f"the checked and design range {c0:g}..{c1:g} rad/s leaves the table's "
            f"range {lo:g}..{hi:g} rad/s (no extrapolation): give the spec a band "
            "inside the table or extend the table",
            key=key,
        )
    return replace(spec, band=(lo, hi))


def per_member_fits(spec: Spec, plant: PlantSet, design: tuple[float, ...], sampled: bool) -> None:
    """Check that a spec's per-member bounds fit the plant.

    A list of bounds (or of disturbance paths) must have one entry per model of a model-list
    plant; a bound of the family parameters needs a parametric family that has those
    parameters, and must be positive and finite on every design member
    (:func:`parameter_weight_fits`).

    Parameters
    ----------
    spec : Spec
    plant : PlantSet
    design : tuple of float
    sampled : bool
        Whether the problem is sampled-data.

    Raises
    ------
    InputError
        At the weight's key (``bound``, ``disturbance``, ``w1``, ``w2``).
    """
    for key in ("bound", "disturbance", "w1", "w2"):
        w = getattr(spec, key)
        if not getattr(w, "per_member", False):
            continue
        if isinstance(w, ParameterWeight):
            parameter_weight_fits(w, plant, design, sampled, key)
            continue
        n = plant.model_count
        if n is None:
            raise InputError(
                f"a list of {key}s (one per member) needs a model-list plant ([plant] models)",
                key=key,
            )
        if len(w.weights) != n:
            raise InputError(
                f"has {len(w.weights)} {key}s for {n} models (one per model, "
                "in the order of [plant] models)",
                key=key,
            )


def time_domain_fits(
    spec: Spec,
    plant: PlantSet,
    eso: EsoSetup | None,
    sampling: Sampling | None,
    sensor: Expression | None,
) -> None:
    """Check that a time-domain spec can be simulated on this problem's loops.

    A ``disturbance_step`` spec is simulated on every member's own continuous loop
    (:mod:`qftsynth.check.timedomain`): refused where that cannot be done — with [eso], a
    sampled-data controller, disk uncertainty, and a delay in a plant member or the sensor
    (python-control simulates rational models only; a Padé factor written into the model is
    the user's explicit approximation).  Measured (FRD) members load, and the checker states
    that the spec is not verified on them.

    Parameters
    ----------
    spec : Spec
    plant : PlantSet
    eso : EsoSetup or None
    sampling : Sampling or None
    sensor : Expression or None

    Raises
    ------
    InputError
        At ``kind``.
    """
    if eso is not None:
        raise InputError(
            f"{spec.kind} is not available with [eso] (its loop is the complete ESO law)",
            key="kind",
        )
    if sampling is not None:
        raise InputError(
            f"{spec.kind} is simulated on continuous loops only, not with a "
            "sampled-data controller (dt)",
            key="kind",
        )
    if plant.kind == "disk" or plant.member_disk is not None:
        raise InputError(
            f"{spec.kind} is simulated per plant member; disk uncertainty "
            "([plant.uncertainty]) is a continuum of plants without a model each",
            key="kind",
        )
    delayed = sensor is not None and sensor.has_delay
    if plant.has_rational_members and not delayed:
        delayed = any(m.delay for m in plant.rational_models())
    if delayed:
        raise InputError(
            f"{spec.kind} cannot be simulated with a delay in the loop "
            "(python-control has no pure delay): write a Padé approximation "
            "into the plant or sensor if that approximation is acceptable",
            key="kind",
        )


def margin_fits(
    spec: Spec, plant: PlantSet, eso: EsoSetup | None, sampling: Sampling | None
) -> None:
    """Check that a margin or crossover spec fits the plant and the loop.

    Margin and crossover specs are properties of every member's own loop: they need members
    with one frequency response each (not a disk of plants per frequency), the plain loop (not
    the ESO's), a continuous one (the w-plane of a sampled-data design warps the crossover
    frequencies), and a per-model list one value per model.

    Parameters
    ----------
    spec : Spec
    plant : PlantSet
    eso : EsoSetup or None
    sampling : Sampling or None

    Raises
    ------
    InputError
        At ``kind``, or at ``min``/``max`` for a per-model list of the wrong length.
    """
    if eso is not None:
        raise InputError(
            f"{spec.kind} is not available with [eso] (its loop is the complete "
            "ESO law; bound |S| or |T| instead)",
            key="kind",
        )
    if sampling is not None:
        raise InputError(
            f"{spec.kind} is not supported with a sampled-data controller (dt)", key="kind"
        )
    if plant.kind == "disk" or plant.member_disk is not None:
        raise InputError(
            f"{spec.kind} is defined per plant member; with disk uncertainty "
            "([plant.uncertainty]) bound |S| or |T| instead",
            key="kind",
        )
    cb = spec.crossover
    if cb is None or not cb.per_member:
        return
    n = plant.model_count
    if n is None:
        raise InputError(
            "a list of crossover bounds (one per model) needs a model-list plant ([plant] models)",
            key=cb.lists[0],
        )
    for key, v in (("min", cb.lower), ("max", cb.upper)):
        if key in cb.lists and v is not None and len(v) != n:
            raise InputError(
                f"has {len(v)} values for {n} models (one per model, in the "
                "order of [plant] models)",
                key=key,
            )


def parameter_weight_fits(
    w: ParameterWeight, plant: PlantSet, design: tuple[float, ...], sampled: bool, key: str
) -> None:
    """Check a bound written in the plant family's parameters.

    It needs a continuous parametric plant whose parameters it uses, and must be a finite
    positive bound for every design member at every design frequency.

    Parameters
    ----------
    w : ParameterWeight
    plant : PlantSet
    design : tuple of float
    sampled : bool
        Whether the problem is sampled-data.
    key : str
        The weight's key (``bound``, ...).

    Raises
    ------
    InputError
        At ``key``, naming the member and the frequency of a bad value.
    """
    if sampled:
        raise InputError(
            "a bound of the family parameters is not supported with a sampled-data controller (dt)",
            key=key,
        )
    keys = plant.member_keys
    names = keys.dtype.names if plant.kind == "parametric" else None
    if not names:
        raise InputError(
            f"has parameters {', '.join(w.value.parameters)}: a bound of the "
            "family parameters needs a parametric plant ([plant] expr with "
            "params); constant weights have no free parameters",
            key=key,
        )
    unknown = [p for p in w.value.parameters if p not in names]
    if unknown:
        raise InputError(
            f"parameter {unknown[0]!r} is not a parameter of the plant family "
            f"({', '.join(names)}){did_you_mean(unknown[0], names)}",
            key=key,
        )
    mag = w.magnitude_for(np.asarray(design), keys)
    if not w.value.depends_on_s:
        # a bound without s is a number per member: it must be positive, not only nonzero
        mag = np.real(
            w.value.evaluate(
                np.zeros((1, len(design))), {n: keys[n][:, None] for n in w.value.parameters}
            )
        )
    bad = ~(np.isfinite(mag) & (mag > 0))
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise InputError(
            f"is not a finite positive bound ({mag[i, k]:g}) for member "
            f"{plant.labels[i]} at {design[k]:g} rad/s",
            key=key,
        )
