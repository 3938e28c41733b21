"""The ``[plant]`` table: an expression family, a model list or measured (FRD) data, in s or
given in z (``dt``), with disks around the members under ``[plant.uncertainty]``; every member
proper (:func:`proper_set`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import cast

import numpy as np

from .._validate import unknown_key
from ..errors import InputError
from ..expr import parse_expression
from ..plants import PlantSet, RationalModel
from ._values import checked_number, parsed, type_name

__all__ = [
    "parse_plant",
    "frd_source",
    "plant_sample_time",
    "family_sampling",
    "discrete_plant",
    "model_list",
    "member_disks",
    "proper_set",
]


def parse_plant(raw: Mapping, base: Path) -> PlantSet:
    """The ``[plant]`` table as a plant set: an expression family, a model list or FRD data.

    Parameters
    ----------
    raw : mapping
        The table (after :func:`check_schema`).
    base : Path
        The problem file's folder, against which a relative ``frd`` path is read.

    Returns
    -------
    PlantSet
        Proper members (:func:`proper_set`), with disks around them under
        ``[plant.uncertainty]``; a plant given in z (``dt``) as in :func:`discrete_plant`.

    Raises
    ------
    InputError
        Keys relative to ``[plant]`` (``expr``, ``frd.omega``, ...); an FRD file's own error names
        the file and the line after the key.
    """
    sources = [k for k in ("expr", "models", "frd") if k in raw]
    if len(sources) != 1:
        raise InputError(
            "needs exactly one of expr, models, frd"
            + (f" (found {', '.join(sources)})" if sources else "")
        )
    src = sources[0]
    allowed = {
        "expr": {"expr", "params", "nominal", "samples", "random", "seed", "uncertainty", "dt"},
        "models": {"models", "names", "nominal", "uncertainty", "dt"},
        "frd": {"frd", "nominal"},
    }[src]
    for k in raw:
        if k not in allowed:
            raise InputError(
                f"not allowed with {src} (allowed: {', '.join(sorted(allowed))})", key=k
            )
    unc = raw.get("uncertainty")
    dt = plant_sample_time(raw, src)
    if dt is not None:
        return discrete_plant(raw, src, dt)
    if src == "expr":
        if unc is not None and not raw.get("params"):
            # a fixed expression: the classic single disk (its boundary is the template)
            for k in ("nominal", "samples", "random", "seed"):
                if k in raw:
                    raise InputError("not used with disk uncertainty", key=k)
            kind = unc["kind"]
            points = unc.get("points", 24)
            weight = unc["weight"]
            if not isinstance(weight, str):
                weight = str(checked_number(weight, "uncertainty.weight", positive=True))
            try:
                parse_expression(weight).rational()
            except InputError as err:
                raise err.located(key_prefix="uncertainty.weight") from None
            return parsed(
                "expr",
                lambda: proper_set(PlantSet.from_disk(raw["expr"], weight, kind, points=points)),
            )
        # no samples: the grid is chosen from the number of interval parameters
        # (qftsynth.plants.default_axis_samples), the checker's sample stays that of 10
        nominal, samples, random, seed = family_sampling(raw)
        family = parsed(
            "expr",
            lambda: proper_set(
                PlantSet.from_expression(
                    raw["expr"],
                    raw.get("params", {}),
                    nominal,
                    samples=samples,
                    random=random,
                    seed=seed,
                )
            ),
        )
        return member_disks(family, unc)
    nominal = raw.get("nominal", 0)
    if not isinstance(nominal, int) or isinstance(nominal, bool):
        raise InputError(
            f"must be the integer index of the nominal {src[:-1] if src == 'models' else 'member'}",
            key="nominal",
        )
    if src == "models":
        models, names = model_list(raw)
        return member_disks(
            proper_set(PlantSet.from_models(models, names=names, nominal=nominal)), unc
        )
    frd, columns = frd_source(raw["frd"])
    path = (base / frd) if not Path(frd).is_absolute() else Path(frd)
    try:
        return PlantSet.from_csv(path, nominal=nominal, **columns)
    except InputError as err:
        # the problem file's key first (plant.frd, plant.nominal), then the data file and
        # the line or header inside it: "FILE: key: reason" of the CSV
        key, where = "frd", err.key
        if err.key == "nominal" or err.key == "omega" or (err.key or "").startswith("ignore["):
            # a problem-file key (plant.nominal, plant.frd.omega, ...): named once, in front
            key, where = ("nominal" if err.key == "nominal" else f"frd.{err.key}"), None
        raise InputError(
            err.reason
            if err.file is None
            else f"{err.file}: {where + ': ' if where else ''}{err.reason}",
            key=key,
        ) from None


def frd_source(raw: object) -> tuple[str, dict]:
    """``(file, column description)`` of ``[plant] frd``.

    Parameters
    ----------
    raw : object
        A path (the omega, re, im, ... layout), or a table ``{ file, omega, ignore }`` (the
        named-column layout, see :meth:`~qftsynth.plants.PlantSet.from_csv`).

    Returns
    -------
    file : str
    columns : dict
        Keyword arguments of :meth:`~qftsynth.plants.PlantSet.from_csv` (empty for a path).

    Raises
    ------
    InputError
        An empty path, an unknown key, a bad header name or a repeated ``ignore`` entry (said
        before the data file is read).
    """
    if isinstance(raw, str):
        if not raw.strip():
            raise InputError("must be the path of a CSV file", key="frd")
        return raw, {}
    if not isinstance(raw, dict):
        raise InputError(
            f'must be a path or a table {{ file = "data.csv", omega = ..., '
            f"ignore = [...] }}, got {type_name(raw)}",
            key="frd",
        )
    for k in raw:
        if k not in ("file", "omega", "ignore"):
            raise InputError(unknown_key(k, ("file", "omega", "ignore")), key=f"frd.{k}")
    file = raw.get("file")
    if not isinstance(file, str) or not file.strip():
        raise InputError(
            "must be the path of a CSV file, relative to the problem file", key="frd.file"
        )
    omega = raw.get("omega")
    if omega is not None and (not isinstance(omega, str) or not omega.strip()):
        raise InputError("must be the header of the frequency column (rad/s)", key="frd.omega")
    ignore = raw.get("ignore", [])
    if not isinstance(ignore, list) or not all(isinstance(x, str) for x in ignore):
        raise InputError("must be an array of column headers", key="frd.ignore")
    for k, name in enumerate(ignore):
        # a slip in this file, not in the data: said before the data file is read
        if name in ignore[:k]:
            raise InputError(
                f"duplicate entry {name!r} (already at index {ignore.index(name)})",
                key=f"frd.ignore[{k}]",
            )
    return file, {"omega": omega, "ignore": ignore}


def plant_sample_time(raw: Mapping, src: str) -> float | None:
    """``[plant] dt`` (a plant given in z), validated.

    Without ``dt``, an expression that uses ``z`` as a free name is refused as a z-plant missing
    its sample time.

    Parameters
    ----------
    raw : mapping
        The ``[plant]`` table.
    src : str
        Its source key: ``"expr"``, ``"models"`` or ``"frd"``.

    Returns
    -------
    float or None
        The sample time in seconds, or None for a plant in s.

    Raises
    ------
    InputError
        ``dt`` not a plausible positive time, or ``z`` used without ``dt``.
    """
    if "dt" in raw:
        dt = raw["dt"]
        if (
            isinstance(dt, bool)
            or not isinstance(dt, (int, float))
            or not math.isfinite(dt)
            or dt <= 0
        ):
            raise InputError(f"must be a positive sample time in seconds, got {dt!r}", key="dt")
        if dt > 1e4 or dt < 1e-9:
            raise InputError(
                f"dt = {dt:g} s is not a plausible sample time (1e-9 to 1e4 s)", key="dt"
            )
        return float(dt)
    texts = (
        [("expr", raw["expr"])]
        if src == "expr"
        else [(f"models[{i}]", m) for i, m in enumerate(raw["models"])]
        if src == "models"
        else []
    )
    params = raw.get("params") or {}
    for key, text in texts:
        if not isinstance(text, str) or "z" in params:
            continue
        try:
            names = parse_expression(text).parameters
        except InputError:
            continue  # the ordinary parse reports it
        if "z" in names:
            raise InputError(
                "uses z, the discrete-time variable, as a free name: a plant "
                "given in z needs its sample time (dt = Ts in [plant]); a "
                "continuous plant is written in s",
                key=key,
            )
    return None


def family_sampling(raw: Mapping) -> tuple:
    """``(nominal, samples, random, seed)`` of an expression family's ``[plant]`` table.

    The same keys whether the family is written in s or in z.

    Parameters
    ----------
    raw : mapping
        The ``[plant]`` table.

    Returns
    -------
    tuple
        ``nominal`` (mapping or None), ``samples`` (int or None), ``random`` and ``seed`` (int).

    Raises
    ------
    InputError
        A value out of its range.
    """
    nominal = raw.get("nominal")
    if nominal is not None and not isinstance(nominal, dict):
        raise InputError("must be a table of parameter values with expr", key="nominal")
    samples = raw.get("samples")
    random = raw.get("random", 0)
    seed = raw.get("seed", 0)
    if samples is not None and (samples < 2 or samples > 1000):
        raise InputError("must be between 2 and 1000", key="samples")
    if random < 0 or random > 100_000:
        raise InputError("must be between 0 and 100000", key="random")
    if seed < 0:
        raise InputError("must be >= 0", key="seed")
    return nominal, samples, random, seed


def discrete_plant(raw: Mapping, src: str, dt: float) -> PlantSet:
    """A plant given directly in z (``[plant] dt``): an expression family or a model list.

    Parameters
    ----------
    raw : mapping
        The ``[plant]`` table.
    src : str
        ``"expr"`` or ``"models"``.
    dt : float
        The sample time (s), from :func:`plant_sample_time`.

    Returns
    -------
    PlantSet
        Causal members (:func:`proper_set`).

    Raises
    ------
    InputError
        Disk uncertainty (not supported in z), a bad nominal index, a bad model.
    """
    if "uncertainty" in raw:
        raise InputError(
            "disk uncertainty is not supported with a plant given in z (dt)", key="uncertainty"
        )
    if src == "expr":
        nominal, samples, random, seed = family_sampling(raw)
        return parsed(
            "expr",
            lambda: proper_set(
                PlantSet.from_expression(
                    raw["expr"],
                    raw.get("params", {}),
                    nominal,
                    samples=samples,
                    random=random,
                    seed=seed,
                    dt=dt,
                )
            ),
        )
    nominal = raw.get("nominal", 0)
    if not isinstance(nominal, int) or isinstance(nominal, bool):
        raise InputError("must be the integer index of the nominal model", key="nominal")
    models, names = model_list(raw)
    return proper_set(PlantSet.from_models(models, names=names, nominal=nominal, dt=dt))


def model_list(raw: Mapping) -> tuple:
    """``(models, names)`` of a model-list ``[plant]`` table, validated (in s and in z).

    Parameters
    ----------
    raw : mapping
        The ``[plant]`` table.

    Returns
    -------
    models : list of str
    names : list of str or None

    Raises
    ------
    InputError
        A model that is not a string, or names that are not one string per model.
    """
    models = raw["models"]
    if not all(isinstance(m, str) for m in models):
        raise InputError("every model must be an expression string", key="models")
    names = raw.get("names")
    if names is not None and (
        not all(isinstance(n, str) for n in names) or len(names) != len(models)
    ):
        raise InputError("must be one string per model", key="names")
    return models, names


def member_disks(ps: PlantSet, unc: Mapping | None) -> PlantSet:
    """A disk around every member of a family or model list (``[plant.uncertainty]``).

    Parameters
    ----------
    ps : PlantSet
        The members.
    unc : mapping or None
        The ``[plant.uncertainty]`` table; None leaves ``ps`` as it is.

    Returns
    -------
    PlantSet

    Raises
    ------
    InputError
        ``points`` given (disks around members are exact), or a weight that is not a proper,
        parameter-free, delay-free expression (key ``uncertainty.weight``).
    """
    if unc is None:
        return ps
    if "points" in unc:
        # the worst case over each disk is exact, not taken on boundary points
        raise InputError(
            "points applies to the disk around a fixed expr only; disks around "
            "members are evaluated exactly",
            key="uncertainty.points",
        )
    weight = unc["weight"]
    if not isinstance(weight, str):
        weight = str(checked_number(weight, "uncertainty.weight", positive=True))
    try:
        e = parse_expression(weight)
        if e.parameters:
            raise InputError(f"has free parameters {', '.join(e.parameters)}")
        if e.has_delay:
            raise InputError("a disk weight cannot contain a delay")
        num, den, _ = e.rational()
        if np.trim_zeros(num, "f").size > np.trim_zeros(den, "f").size:
            raise InputError("improper uncertainty weight")
    except InputError as err:
        raise err.located(key_prefix="uncertainty.weight") from None
    return ps.with_member_disks(weight, unc["kind"])


def proper_set(ps: PlantSet) -> PlantSet:
    """``ps`` itself, after refusing improper plants.

    An improper plant's response grows without bound at high frequency (in z: it is not causal).

    Parameters
    ----------
    ps : PlantSet

    Returns
    -------
    PlantSet
        ``ps``.

    Raises
    ------
    InputError
        An improper nominal plant or uncertainty weight, an improper or identically zero member
        (keys ``expr``, ``models[i]`` or ``uncertainty.weight``).
    """
    if ps.kind == "disk":
        p0, w, _ = ps.disk()
        if p0.num.size > p0.den.size:
            raise InputError(
                "improper nominal plant (numerator degree above denominator)", key="expr"
            )
        if w.num.size > w.den.size:
            raise InputError("improper uncertainty weight", key="uncertainty.weight")
        return ps
    if ps.kind in ("parametric", "models"):
        # a parametric family's members are rational (PlantSet.has_rational_members)
        models = (
            ps.rational_models()
            if ps.kind == "models"
            else [cast(RationalModel, ps.nominal_model())]
        )
        for i, m in enumerate(models):
            nz = np.flatnonzero(m.num)
            deg_num = m.num.size - 1 - (nz[0] if nz.size else m.num.size - 1)
            if deg_num > m.den.size - 1:
                key = "expr" if ps.kind == "parametric" else f"models[{i}]"
                what = (
                    "improper (non-causal) plant in z"
                    if ps.discrete_dt is not None
                    else "improper plant"
                )
                raise InputError(
                    f"{what} (numerator degree {deg_num} > denominator degree {m.den.size - 1})",
                    key=key,
                )
            if np.all(m.num == 0):
                key = "expr" if ps.kind == "parametric" else f"models[{i}]"
                raise InputError("plant is identically zero", key=key)
    return ps
