"""The loop around the plant: the design frequencies, the ``[controller]`` and ``[prefilter]``
structures, the controller's sampling (``dt``, ``compute_delay``) and the ``[sensor]``."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..errors import InputError
from ..expr import Expression, parse_expression
from ..sampling import Sampling
from ..structures import Structure
from ._values import checked_number

__all__ = [
    "design_frequencies",
    "parse_structure",
    "parse_sampling",
    "parse_sensor",
]


def design_frequencies(raw: list) -> tuple[float, ...]:
    """``[frequencies] design``: positive, finite, no repeats, sorted.

    Parameters
    ----------
    raw : list
        The values as given.

    Returns
    -------
    tuple of float
        Increasing, rad/s.

    Raises
    ------
    InputError
        Empty, a bad value or a repeated one (key ``frequencies.design``).
    """
    if not raw:
        raise InputError("needs at least one frequency", key="frequencies.design")
    values = [
        checked_number(v, f"frequencies.design[{i}]", positive=True) for i, v in enumerate(raw)
    ]
    if len(set(values)) != len(values):
        raise InputError("repeated frequency", key="frequencies.design")
    return tuple(sorted(values))


def parse_structure(raw: Mapping | None) -> Structure | None:
    """A ``[controller]`` or ``[prefilter]`` table as a structure.

    Parameters
    ----------
    raw : mapping or None
        The table (without ``dt`` and ``compute_delay``); None when the file has none.

    Returns
    -------
    Structure or None

    Raises
    ------
    InputError
        ``"auto"`` or ``max_order`` here (order search is the controller's, read by
        :meth:`~qftsynth.structures.OrderSearch.from_mapping`), or what
        :meth:`~qftsynth.structures.Structure.parse` raises.
    """
    if raw is None:
        return None
    if raw.get("structure") == "auto":
        raise InputError('"auto" (order search) is for the controller only', key="structure")
    if "max_order" in raw:
        raise InputError('max_order applies only to structure = "auto"', key="max_order")
    return Structure.parse(raw["structure"], raw["params"], raw.get("initial"))


def parse_sampling(raw: Mapping, plant_dt: float | None = None) -> Sampling:
    """``[controller] dt`` and ``compute_delay``.

    Parameters
    ----------
    raw : mapping
        The ``[controller]`` table.
    plant_dt : float, optional
        With a plant given in z, its sample time: ``dt`` is then the plant's, and a
        ``[controller] dt`` must equal it.

    Returns
    -------
    Sampling

    Raises
    ------
    InputError
        ``compute_delay`` without ``dt``, an implausible ``dt`` or one that differs from the
        plant's, a delay that is not 0 to 100 samples.
    """
    if "dt" not in raw and plant_dt is None:
        raise InputError("compute_delay needs the sample time dt", key="compute_delay")
    dt = raw.get("dt", plant_dt)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
        raise InputError(f"must be a positive sample time in seconds, got {dt!r}", key="dt")
    if dt > 1e4 or dt < 1e-9:
        raise InputError(f"dt = {dt:g} s is not a plausible sample time (1e-9 to 1e4 s)", key="dt")
    if plant_dt is not None and abs(dt - plant_dt) > 1e-9 * plant_dt:
        raise InputError(
            f"dt = {dt:g} s differs from the plant's sample time (plant.dt = "
            f"{plant_dt:g} s): a plant given in z fixes the controller's dt "
            "(omit it here or repeat the same value)",
            key="dt",
        )
    k = raw.get("compute_delay", 0)
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 100:
        raise InputError(
            f"must be an integer number of samples from 0 to 100, got {k!r}", key="compute_delay"
        )
    return Sampling(float(dt), int(k))


def parse_sensor(raw: Mapping | None) -> Expression | None:
    """The ``[sensor]``: the feedback-path transfer function H.

    Parameters
    ----------
    raw : mapping or None
        The table; None when the file has none.

    Returns
    -------
    Expression or None

    Raises
    ------
    InputError
        At ``expr``: free parameters, an improper or identically zero H, a bad expression.
    """
    if raw is None:
        return None
    try:
        e = parse_expression(raw["expr"])
        if e.parameters:
            raise InputError(f"has free parameters {', '.join(e.parameters)}")
        num, den, _ = e.rational()
        num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
        if num.size == 0:
            raise InputError("the sensor is identically zero")
        if num.size > den.size:
            raise InputError("improper sensor (numerator degree above denominator)")
    except InputError as err:
        raise err.located(key_prefix="expr") from None
    return e
