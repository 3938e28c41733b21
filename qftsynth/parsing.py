"""Problem-file parsing: each table of a ``qftsynth-problem/1`` file checked and built.

The loader :func:`qftsynth.problem.problem_from_dict` runs these in order; they are public
because a problem built in Python (:func:`qftsynth.interop.make_problem`) goes through the same
checks, so that it meets the rules of a file and fails with the same messages.

Where this module sits among the input modules:

- :mod:`qftsynth.schema` is the schema as data (keys, TOML types, defaults, docs);
- :mod:`qftsynth._validate` holds small helpers shared by every file format (problem, design,
  MIMO, cascade, CSV): "did you mean", integer limits, reading a size-limited text file;
- this module turns the tables of a problem file into typed objects: the generic pass
  (:func:`check_schema`, every key against the schema) and the semantic pass (one parser per
  table, ``parse_*``, and the checks that a spec fits the plant and the loop, ``*_fits``).  The
  option records those parsers build (:class:`SolverOptions`, :class:`CheckOptions`,
  :class:`EsoSetup`) live here too, as their own checks use the same validators;
- :mod:`qftsynth.problem` keeps :class:`~qftsynth.problem.Problem` and its loader, and
  re-exports the option records.

Every failure raises :class:`~qftsynth.errors.InputError` with the reason and the key relative
to the table being read; :func:`keyed` prefixes the table's own key on the way out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np

from ._validate import did_you_mean, unknown_key
from .errors import InputError
from .expr import Expression, parse_expression
from .plants import PlantSet, RationalModel
from .sampling import Sampling
from .schema import Table
from .specs import ESO_KINDS, ParameterWeight, Spec, spec_kind_keys
from .structures import Structure

__all__ = [
    "BACKENDS",
    "DEFAULT_NOTCH",
    "SolverOptions",
    "CheckOptions",
    "EsoSetup",
    "conic_solver",
    "check_schema",
    "type_name",
    "keyed",
    "parsed",
    "checked_number",
    "is_integer",
    "parse_range",
    "design_frequencies",
    "parse_plant",
    "frd_source",
    "plant_sample_time",
    "family_sampling",
    "discrete_plant",
    "model_list",
    "member_disks",
    "proper_set",
    "parse_structure",
    "parse_solver",
    "parse_check",
    "parse_sampling",
    "sampled_setup",
    "parse_sensor",
    "parse_eso",
    "table_band",
    "per_member_fits",
    "time_domain_fits",
    "margin_fits",
    "parameter_weight_fits",
]

_T = TypeVar("_T")

BACKENDS = ("auto", "convex", "nlp", "cvxpy")
"""The synthesis backends of ``[solver] backend``."""
DEFAULT_NOTCH = (
    "(s^2 + 2*a*wn*s + wn^2)/(s^2 + 2*b*wn*s + wn^2)",
    {"wn": [0.5, 50.0], "a": [0.005, 1.0], "b": [0.2, 3.0]},
)
"""The ESO feed-forward ``F_o`` (structure, parameter ranges) when ``[eso]`` names none."""


@dataclass(frozen=True)
class SolverOptions:
    """The ``[solver]`` table: backend, seed and time limit (s) of the synthesis, and the
    conic solver of the ``cvxpy`` backend."""

    backend: str = "auto"
    seed: int = 0
    time_limit: float = 120.0
    starts: int = 2
    conic: str = "CLARABEL"

    def __post_init__(self) -> None:
        # the TOML path validates before building; this guards objects built in Python
        if self.backend not in BACKENDS:
            raise InputError(
                f"unknown backend {self.backend!r}; expected one of "
                f"{', '.join(BACKENDS)}{did_you_mean(self.backend, BACKENDS)}",
                key="solver.backend",
            )
        if not is_integer(self.seed) or self.seed < 0:
            raise InputError(f"must be an integer >= 0, got {self.seed!r}", key="solver.seed")
        checked_number(self.time_limit, "solver.time_limit", positive=True)
        if self.backend == "cvxpy" or self.conic != "CLARABEL":
            object.__setattr__(self, "conic", conic_solver(self.conic, "solver.conic"))


def conic_solver(name: object, key: str) -> str:
    """The cvxpy solver ``name`` checked (known, installed, second-order cones).

    cvxpy is imported only when a problem asks for it.

    Parameters
    ----------
    name : object
        The solver's name as given (``[solver] conic``).
    key : str
        The key to name in the error.

    Returns
    -------
    str
        The name in upper case.

    Raises
    ------
    InputError
        The reason of :func:`qftsynth.conic_solvers.check_conic`, at ``key``.
    """
    from .conic_solvers import check_conic

    try:
        return check_conic(name)
    except InputError as err:
        raise InputError(err.reason, key=key) from None


@dataclass(frozen=True)
class CheckOptions:
    """Checker settings: dense grid and plant sample (see :func:`qftsynth.check.check_design`)."""

    omega_min: float
    omega_max: float
    points: int = 2000
    plants: int = 2000
    seed: int = 1
    refine: bool = True

    def __post_init__(self) -> None:
        lo = checked_number(self.omega_min, "check.omega_min", positive=True)
        hi = checked_number(self.omega_max, "check.omega_max", positive=True)
        if lo >= hi:
            raise InputError(f"omega_min {lo:g} must be below omega_max {hi:g}", key="check")
        for name, value, low, high in (
            ("points", self.points, 10, 200_000),
            ("plants", self.plants, 0, 1_000_000),
        ):
            if not is_integer(value) or not low <= value <= high:
                raise InputError(
                    f"must be an integer between {low} and {high}, got {value!r}",
                    key=f"check.{name}",
                )
        if not is_integer(self.seed) or self.seed < 0:
            raise InputError(f"must be an integer >= 0, got {self.seed!r}", key="check.seed")


@dataclass(frozen=True)
class EsoSetup:
    """The ``[eso]`` table: ESO model order, b0 and ω0 (numbers or ranges), F_o, ESO specs."""

    order: int
    b0: tuple[float, float]
    omega0: tuple[float, float]
    feedforward: Structure
    specs: tuple[Spec, ...]


def _type_ok(value: object, types: tuple[str, ...]) -> bool:
    """Whether ``value`` is of one of the schema's ``types`` (their names in the schema)."""
    for t in types:
        if t == "string" and isinstance(value, str):
            return True
        if t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if t == "integer" and isinstance(value, int) and not isinstance(value, bool):
            return True
        if t == "boolean" and isinstance(value, bool):
            return True
        if t == "table" and isinstance(value, dict):
            return True
        if t == "[lo, hi]" and isinstance(value, list) and len(value) == 2:
            return True
        if t == "array of numbers" and isinstance(value, list):
            return True
        if t == "array of strings" and isinstance(value, list):
            return True
        if t == "array" and isinstance(value, list):
            return True
    return False


def check_schema(data: object, table: Table, prefix: str) -> None:
    """The generic pass: ``data`` against the schema ``table``, recursively.

    Parameters
    ----------
    data : object
        The parsed TOML (or a table inside it).
    table : Table
        Its schema (:data:`qftsynth.schema.PROBLEM_SCHEMA` at the top).
    prefix : str
        The dotted key of ``data`` ('' at the top), for the messages.

    Raises
    ------
    InputError
        At the first unknown key (with a near name, and the keys of the spec's own kind inside
        a ``[[spec]]``), key of the wrong TOML type, or missing required key.
    """

    def key(k: str) -> str:
        return f"{prefix}.{k}" if prefix else k

    if not isinstance(data, dict):
        raise InputError(f"must be a table, got {type_name(data)}", key=prefix or None)
    if table.open_keys:
        for k, v in data.items():
            if not _type_ok(v, table.value_types):
                raise InputError(
                    f"must be {' or '.join(table.value_types)}, got {type_name(v)}", key=key(k)
                )
        return
    kind_keys = (
        spec_kind_keys(data["kind"])
        if prefix.startswith("spec[") and isinstance(data.get("kind"), str)
        else None
    )
    for k, v in data.items():
        if k not in table.fields:
            if kind_keys is not None:
                # a spec's own kind's keys, not the 28 of every kind
                raise InputError(
                    unknown_key(k, kind_keys, lead=f"unknown key for kind {data['kind']}"),
                    key=key(k),
                )
            raise InputError(unknown_key(k, table.fields), key=key(k))
        item = table.fields[k]
        if isinstance(item, Table):
            if item.array:
                if not isinstance(v, list):
                    raise InputError(
                        f"must be an array of tables ([[{key(k)}]]), got {type_name(v)}", key=key(k)
                    )
                for i, sub in enumerate(v):
                    check_schema(sub, item, f"{key(k)}[{i}]")
            else:
                check_schema(v, item, key(k))
        elif not _type_ok(v, item.types):
            raise InputError(f"must be {' or '.join(item.types)}, got {type_name(v)}", key=key(k))
    for k, item in table.fields.items():
        if item.required and k not in data:
            raise InputError("missing required key", key=key(k))


def type_name(v: object) -> str:
    """How a message names the TOML type of ``v`` ("a number", "a table", ...).

    Parameters
    ----------
    v : object

    Returns
    -------
    str
    """
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


def keyed(prefix: str, fn: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
    """``fn(*args, **kwargs)``, with ``prefix`` put before the key of an InputError it raises.

    Parameters
    ----------
    prefix : str
        The dotted key of the table that ``fn`` reads (``"plant"``, ``"spec[2]"``).
    fn : callable
        A parser or check that names keys relative to its table.
    *args, **kwargs
        Passed on to ``fn``.

    Returns
    -------
    object
        What ``fn`` returns.

    Raises
    ------
    InputError
        ``fn``'s, located at ``prefix.key``.
    """
    try:
        return fn(*args, **kwargs)
    except InputError as err:
        raise err.located(key_prefix=prefix) from None


def checked_number(v: object, key: str, *, positive: bool = False) -> float:
    """``v`` as a finite float (numpy scalars accepted, booleans not).

    Parameters
    ----------
    v : object
    key : str
        The key to name in the error.
    positive : bool, optional
        Also require ``v > 0``.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, not finite, or not positive when ``positive``.
    """
    if isinstance(v, (np.integer, np.floating)):
        v = float(v)  # numpy scalars come with problems built in Python
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"must be a number, got {type_name(v)}", key=key)
    f = float(v)
    if not math.isfinite(f):
        raise InputError(f"{v} is not finite", key=key)
    if positive and f <= 0:
        raise InputError(f"must be positive, got {v}", key=key)
    return f


def is_integer(v: object) -> bool:
    """Whether ``v`` is an integer (Python or numpy), not a bool.

    Parameters
    ----------
    v : object

    Returns
    -------
    bool
    """
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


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


def parsed(key: str, build: Callable[[], _T]) -> _T:
    """``build()``, with ``key`` given to an InputError of it that names no key.

    Unlike :func:`keyed`, an error that names its own key keeps it as it is (a builder such as
    :meth:`~qftsynth.plants.PlantSet.from_expression` already names ``params.k``, say).

    Parameters
    ----------
    key : str
        The key the built value comes from (``"expr"``).
    build : callable
        Takes no argument.

    Returns
    -------
    object
        What ``build`` returns.
    """
    try:
        return build()
    except InputError as err:
        if err.key is None:
            raise err.located(key_prefix=key) from None
        raise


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


def parse_solver(raw: Mapping) -> SolverOptions:
    """The ``[solver]`` table.

    Parameters
    ----------
    raw : mapping
        The table (empty for the defaults).

    Returns
    -------
    SolverOptions

    Raises
    ------
    InputError
        An unknown backend (with a near name), a value out of range, an unusable conic solver.
    """
    backend = raw.get("backend", "auto")
    if backend not in BACKENDS:
        raise InputError(
            f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}"
            f"{did_you_mean(backend, BACKENDS)}",
            key="backend",
        )
    seed = raw.get("seed", 0)
    if seed < 0:
        raise InputError("must be >= 0", key="seed")
    tl = checked_number(raw.get("time_limit", 120), "time_limit", positive=True)
    starts = raw.get("starts", 2)
    if not 1 <= starts <= 64:
        raise InputError(f"must be between 1 and 64, got {starts}", key="starts")
    conic = raw.get("conic", "CLARABEL")
    if backend == "cvxpy" or "conic" in raw:
        conic = conic_solver(conic, "conic")
    return SolverOptions(
        backend=backend, seed=int(seed), time_limit=tl, starts=int(starts), conic=conic
    )


def parse_check(
    grid: Mapping, opts: Mapping, design: tuple[float, ...], plant: PlantSet
) -> CheckOptions:
    """The checker's options from ``[frequencies.check]`` and ``[check]``.

    Parameters
    ----------
    grid : mapping
        ``[frequencies.check]``: ``min``, ``max`` (default a decade beyond the design
        frequencies) and ``points``.
    opts : mapping
        ``[check]``: ``plants``, ``seed``, ``refine``.
    design : tuple of float
        The design frequencies (increasing).
    plant : PlantSet
        Its measured range, if any, clips the grid.

    Returns
    -------
    CheckOptions

    Raises
    ------
    InputError
        An empty or too wide range (more than 12 decades), a range outside the measured data, a
        count out of range.
    """
    lo = checked_number(grid.get("min", design[0] / 10), "check.min", positive=True)
    hi = checked_number(grid.get("max", design[-1] * 10), "check.max", positive=True)
    rng = plant.frequency_range
    if rng is not None:
        lo, hi = max(lo, rng[0]), min(hi, rng[1])
        if lo >= hi:
            raise InputError(
                f"the check range lies outside the measured data ({rng[0]:g}..{rng[1]:g} rad/s)",
                key="check",
            )
    if lo >= hi:
        raise InputError(f"check.min {lo:g} must be below check.max {hi:g}", key="check")
    if hi / lo > 1e12:
        raise InputError("check grid spans more than 12 decades", key="check")
    points = grid.get("points", 2000)
    if not 10 <= points <= 200_000:
        raise InputError("must be between 10 and 200000", key="check.points")
    plants = opts.get("plants", 2000)
    if not 0 <= plants <= 1_000_000:
        raise InputError("must be between 0 and 1000000", key="check.plants")
    seed = opts.get("seed", 1)
    if seed < 0:
        raise InputError("must be >= 0", key="check.seed")
    return CheckOptions(
        omega_min=lo,
        omega_max=hi,
        points=int(points),
        plants=int(plants),
        seed=int(seed),
        refine=bool(opts.get("refine", True)),
    )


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


def parse_eso(raw: Mapping | None, base: Path | None = None) -> EsoSetup | None:
    """The ``[eso]`` table.

    Parameters
    ----------
    raw : mapping or None
        The table; None when the file has none.
    base : Path, optional
        The problem file's folder (for the specs' table files).

    Returns
    -------
    EsoSetup or None
        With :data:`DEFAULT_NOTCH` as ``F_o`` when no ``feedforward`` is given.

    Raises
    ------
    InputError
        An order outside 1..6, a ``b0`` that is zero or changes sign, a bad ``omega0``, a bad
        feed-forward structure or ESO spec (keys relative to ``[eso]``).
    """
    if raw is None:
        return None
    order = raw["order"]
    if not isinstance(order, int) or isinstance(order, bool) or not 1 <= order <= 6:
        raise InputError("must be an integer from 1 to 6", key="order")
    b0 = parse_range(raw["b0"], "b0", positive=False)
    if b0[0] <= 0 < b0[1] or b0[0] == 0 or b0[1] == 0:
        raise InputError("b0 must not be zero or change sign", key="b0")
    omega0 = parse_range(raw["omega0"], "omega0", positive=True)
    ff_raw = raw.get("feedforward")
    if ff_raw is None:
        feedforward = Structure.parse(*DEFAULT_NOTCH)
    else:
        # a table given: parse_structure returns a Structure, not None
        feedforward = cast(Structure, keyed("feedforward", parse_structure, ff_raw))
    specs = tuple(
        keyed(f"spec[{i}]", Spec.from_mapping, s, allowed_kinds=ESO_KINDS, base=base)
        for i, s in enumerate(raw.get("spec", []))
    )
    return EsoSetup(order=order, b0=b0, omega0=omega0, feedforward=feedforward, specs=specs)


def parse_range(v: object, key: str, *, positive: bool) -> tuple[float, float]:
    """A number or ``[lo, hi]`` range of ``[eso]`` (``b0``, ``omega0``) as ``(lo, hi)``.

    Parameters
    ----------
    v : object
        A number (``(v, v)``) or a two-element list.
    key : str
        The key to name in the error.
    positive : bool
        Require positive values.

    Returns
    -------
    tuple of float

    Raises
    ------
    InputError
        Not a number or pair of numbers, or ``lo > hi``.
    """
    if isinstance(v, list):
        if len(v) != 2:
            raise InputError("a range must be [lo, hi]", key=key)
        lo, hi = (checked_number(x, key, positive=positive) for x in v)
        if lo > hi:
            raise InputError(f"range [{lo:g}, {hi:g}] has lo > hi", key=key)
        return lo, hi
    x = checked_number(v, key, positive=positive)
    return x, x
