"""Problem files (``qftsynth-problem/1``, TOML): loading and validation.

Validation runs in two passes: the generic pass checks every key against
:data:`qftsynth.schema.PROBLEM_SCHEMA` (unknown keys, missing keys, TOML types), the semantic pass
builds the immutable :class:`Problem` (expressions, intervals, bounds, files).  Any failure
raises :class:`~qftsynth.errors.InputError` naming the file, the dotted key and the reason,
before any work is done.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ._validate import did_you_mean, read_input_text, reject_huge_integers, unknown_key
from .errors import InputError
from .expr import Expression, parse_expression
from .plants import PlantSet
from .sampling import Sampling
from .schema import PROBLEM_SCHEMA, Field, Table
from .specs import ESO_KINDS, QFT_KINDS, ParameterWeight, Spec, spec_kind_keys
from .structures import OrderSearch, Structure

__all__ = [
    "Problem",
    "EsoSetup",
    "CheckOptions",
    "SolverOptions",
    "load_problem",
    "problem_from_dict",
    "read_toml",
    "FORMAT",
    "MAX_FILE_BYTES",
]

FORMAT = "qftsynth-problem/1"
MAX_FILE_BYTES = 2_000_000
"""Problem files larger than this are refused (a problem is a page of text, not a data file)."""

_NAME = re.compile(r"^[a-z0-9_-]+$")
OBJECTIVES = ("min_hf_gain", "max_lf_gain", "min_crossover", "min_peak_effort")
"""``min_peak_effort`` (ESO problems): minimise ``max |C_total·S|`` over plants and
frequencies, the peak gain from sensor noise to the command."""
BACKENDS = ("auto", "convex", "nlp", "cvxpy")
DEFAULT_NOTCH = (
    "(s^2 + 2*a*wn*s + wn^2)/(s^2 + 2*b*wn*s + wn^2)",
    {"wn": [0.5, 50.0], "a": [0.005, 1.0], "b": [0.2, 3.0]},
)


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
        if not _is_int(self.seed) or self.seed < 0:
            raise InputError(f"must be an integer >= 0, got {self.seed!r}", key="solver.seed")
        _number(self.time_limit, "solver.time_limit", positive=True)
        if self.backend == "cvxpy" or self.conic != "CLARABEL":
            object.__setattr__(self, "conic", _conic(self.conic, "solver.conic"))


def _conic(name: object, key: str) -> str:
    """The cvxpy solver ``name`` checked (known, installed, second-order cones), upper case;
    cvxpy is imported only when a problem asks for it."""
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
        lo = _number(self.omega_min, "check.omega_min", positive=True)
        hi = _number(self.omega_max, "check.omega_max", positive=True)
        if lo >= hi:
            raise InputError(f"omega_min {lo:g} must be below omega_max {hi:g}", key="check")
        for name, value, low, high in (
            ("points", self.points, 10, 200_000),
            ("plants", self.plants, 0, 1_000_000),
        ):
            if not _is_int(value) or not low <= value <= high:
                raise InputError(
                    f"must be an integer between {low} and {high}, got {value!r}",
                    key=f"check.{name}",
                )
        if not _is_int(self.seed) or self.seed < 0:
            raise InputError(f"must be an integer >= 0, got {self.seed!r}", key="check.seed")


@dataclass(frozen=True)
class EsoSetup:
    """The ``[eso]`` table: ESO model order, b0 and ω0 (numbers or ranges), F_o, ESO specs."""

    order: int
    b0: tuple[float, float]
    omega0: tuple[float, float]
    feedforward: Structure
    specs: tuple[Spec, ...]


@dataclass(frozen=True)
class Problem:
    """An immutable, validated design problem.

    Attributes
    ----------
    name, description : str
    plant : PlantSet
        The uncertain plant set as sampled for design.
    design_frequencies : tuple of float
        rad/s, increasing.
    specs : tuple of Spec
        Loop specifications (the outer loop when ``eso`` is set).
    controller, prefilter : Structure or None
        ``controller`` is None when ``order_search`` is set.
    objective : str
    solver : SolverOptions
    check : CheckOptions
    eso : EsoSetup or None
    sensor : Expression or None
        Feedback-path transfer function H (``[sensor]``): the loop is ``L = P·C·H``.
    sampling : Sampling or None
        ``[controller] dt`` (and ``compute_delay``): a sampled-data problem.  ``plant`` is then
        the ZOH-sampled set (:meth:`~qftsynth.plants.PlantSet.sampled`), specs hold on the
        sampled loop up to the Nyquist frequency, and designs have a discrete controller.
    phase_step : float
        Degrees, for Nichols bounds.
    path : Path or None
        Where the problem was read from.
    """

    name: str
    plant: PlantSet
    design_frequencies: tuple[float, ...]
    specs: tuple[Spec, ...]
    check: CheckOptions
    description: str = ""
    controller: Structure | None = None
    prefilter: Structure | None = None
    objective: str = "min_hf_gain"
    solver: SolverOptions = field(default_factory=SolverOptions)
    eso: EsoSetup | None = None
    sensor: Expression | None = None
    phase_step: float = 1.0
    path: Path | None = None
    raw: Mapping = field(default_factory=dict, repr=False, compare=False)
    order_search: OrderSearch | None = None
    sampling: Sampling | None = None

    def __post_init__(self) -> None:
        # load_problem validates the file first; this makes a Problem built in Python (see
        # qftsynth.interop.make_problem) just as trustworthy, naming the field at fault
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise InputError(f"name {self.name!r} must match [a-z0-9_-]+", key="name")
        if not isinstance(self.plant, PlantSet):
            raise InputError(f"must be a PlantSet, got {type(self.plant).__name__}", key="plant")
        freqs = self.design_frequencies
        if isinstance(freqs, (str, bytes)) or not isinstance(freqs, (tuple, list, np.ndarray)):
            raise InputError("must be a sequence of frequencies in rad/s", key="design_frequencies")
        values = [
            _number(v, f"design_frequencies[{i}]", positive=True) for i, v in enumerate(freqs)
        ]
        if not values:
            raise InputError("needs at least one frequency", key="design_frequencies")
        if any(b <= a for a, b in zip(values, values[1:], strict=False)):
            raise InputError("must be strictly increasing (no repeats)", key="design_frequencies")
        object.__setattr__(self, "design_frequencies", tuple(values))
        if isinstance(self.specs, Spec) or not isinstance(self.specs, (tuple, list)):
            raise InputError("must be a sequence of Spec", key="specs")
        if not self.specs:
            raise InputError("at least one spec is needed", key="specs")
        for i, s in enumerate(self.specs):
            if not isinstance(s, Spec):
                raise InputError(f"must be a Spec, got {type(s).__name__}", key=f"specs[{i}]")
            if s.kind not in QFT_KINDS:
                raise InputError(
                    f"{s.kind} is an ESO spec; it belongs in eso.specs", key=f"specs[{i}].kind"
                )
        object.__setattr__(self, "specs", tuple(self.specs))
        for key, value, kind in (
            ("check", self.check, CheckOptions),
            ("solver", self.solver, SolverOptions),
            ("controller", self.controller, (Structure, type(None))),
            ("prefilter", self.prefilter, (Structure, type(None))),
            ("eso", self.eso, (EsoSetup, type(None))),
        ):
            if not isinstance(value, kind):
                raise InputError(f"wrong type {type(value).__name__}", key=key)
        if self.objective not in OBJECTIVES:
            raise InputError(
                f"unknown objective {self.objective!r}; expected one of "
                f"{', '.join(OBJECTIVES)}{did_you_mean(self.objective, OBJECTIVES)}",
                key="objective",
            )
        if self.objective == "min_peak_effort" and self.eso is None:
            raise InputError(
                "min_peak_effort is available for [eso] problems (the three-stage "
                "pipeline); use min_hf_gain for a plain loop",
                key="objective",
            )
        step = _number(self.phase_step, "phase_step", positive=True)
        if step > 45:
            raise InputError("phase_step must be in (0, 45] degrees", key="phase_step")
        if self.plant.discrete_dt is not None and self.sampling is None:
            raise InputError(
                "the plant is given in z (dt): the problem is sampled-data, with "
                "sampling = Sampling(dt) and the plant PlantSet.sampled(sampling)",
                key="sampling",
            )
        if self.sampling is not None:
            if not isinstance(self.sampling, Sampling):
                raise InputError(f"wrong type {type(self.sampling).__name__}", key="sampling")
            if self.plant.sampling != self.sampling:
                raise InputError(
                    "a sampled-data problem needs its plant sampled with the same "
                    "Ts (PlantSet.sampled)",
                    key="plant",
                )

    @property
    def all_specs(self) -> tuple[Spec, ...]:
        """Loop specs followed by the ESO specs."""
        return self.specs + (self.eso.specs if self.eso else ())

    def sensor_response(self, omega: np.ndarray) -> np.ndarray | None:
        """``H(jω)`` of the ``[sensor]``, or None without one (H = 1)."""
        if self.sensor is None:
            return None
        return self.sensor.frequency_response(np.asarray(omega, dtype=float))

    def check_grid(self) -> np.ndarray:
        """The checker's log-spaced frequency grid (before refinement)."""
        c = self.check
        return np.logspace(math.log10(c.omega_min), math.log10(c.omega_max), c.points)


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file.

    Raises
    ------
    InputError
        ``FILE: key.path: reason`` for anything that is wrong; nothing is computed first.
    """
    path = Path(path)
    data = read_toml(path)
    try:
        return problem_from_dict(data, base=path.parent, path=path)
    except InputError as err:
        raise err.located(file=str(path)) from None


def read_toml(path: str | Path) -> dict:
    """The parsed TOML of a problem-like file (problem, cascade), size-limited.

    Raises
    ------
    InputError
        ``FILE: reason``: missing, unreadable, a directory, too large, not UTF-8, invalid TOML.
    """
    text = read_input_text(path, max_bytes=MAX_FILE_BYTES, what="a problem file")
    name = str(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"invalid TOML: {err}", file=name) from None
    except RecursionError:
        raise InputError("invalid TOML: nested too deeply", file=name) from None


def problem_from_dict(
    data: Mapping, *, base: Path | None = None, path: Path | None = None
) -> Problem:
    """Validate a problem given as a mapping (the parsed TOML) and build it."""
    reject_huge_integers(data)
    _validate(data, PROBLEM_SCHEMA, "")
    if data["format"] != FORMAT:
        raise InputError(
            f"unsupported format {data['format']!r}; expected {FORMAT!r}", key="format"
        )
    name = data["name"]
    if not _NAME.match(name):
        raise InputError(f"name {name!r} must match [a-z0-9_-]+", key="name")
    plant = _keyed("plant", _plant, data["plant"], base or Path("."))
    freqs = data["frequencies"]
    design = _design_frequencies(freqs["design"])
    specs = tuple(
        _keyed(f"spec[{i}]", Spec.from_mapping, s, allowed_kinds=QFT_KINDS, base=base)
        for i, s in enumerate(data["spec"])
    )
    if not specs:
        raise InputError("at least one [[spec]] is needed", key="spec")
    # a steady-state error spec is synthesised below the lowest design frequency
    specs = tuple(
        replace(s, band=(0.0, design[0])) if s.steady_state and s.band is None else s for s in specs
    )
    order_search = None
    ctrl_raw = data.get("controller")
    sampling = None
    if plant.discrete_dt is not None:
        # a plant given in z: the problem is sampled-data at the plant's dt, which a
        # [controller] dt may repeat but not change
        sampling = _keyed("controller", _sampling, ctrl_raw or {}, plant.discrete_dt)
    if isinstance(ctrl_raw, Mapping) and ("dt" in ctrl_raw or "compute_delay" in ctrl_raw):
        if sampling is None:
            sampling = _keyed("controller", _sampling, ctrl_raw)
        ctrl_raw = {k: v for k, v in ctrl_raw.items() if k not in ("dt", "compute_delay")}
    if isinstance(ctrl_raw, Mapping) and ctrl_raw.get("structure") == "auto":
        order_search = _keyed("controller", OrderSearch.from_mapping, ctrl_raw)
        controller = None
    else:
        controller = _keyed("controller", _structure, ctrl_raw)
    prefilter = _keyed("prefilter", _structure, data.get("prefilter"))
    objective = data.get("objective", {}).get("kind", "min_hf_gain")
    if objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {objective!r}; expected one of "
            f"{', '.join(OBJECTIVES)}{did_you_mean(objective, OBJECTIVES)}",
            key="objective.kind",
        )
    solver = _keyed("solver", _solver, data.get("solver", {}))
    check = _keyed(
        "frequencies", _check_options, freqs.get("check", {}), data.get("check", {}), design, plant
    )
    phase_step = float(freqs.get("phase_step", 1.0))
    if not (0 < phase_step <= 45) or not math.isfinite(phase_step):
        raise InputError("phase_step must be in (0, 45] degrees", key="frequencies.phase_step")
    eso = _keyed("eso", _eso, data.get("eso"), base)
    if eso is not None and plant.discrete_dt is not None:
        raise InputError(
            "an [eso] problem needs the plant in s ([controller] dt samples it "
            "by ZOH); a plant given in z (plant.dt) is not supported with [eso]",
            key="eso",
        )
    sensor = _keyed("sensor", _sensor, data.get("sensor"))
    if sampling is not None:
        plant, check = _sampled_setup(
            sampling,
            plant,
            design,
            specs,
            check,
            eso,
            sensor,
            explicit_max="max" in freqs.get("check", {}),
        )
    for i, spec in enumerate(specs):
        if eso is not None and spec.info.not_with_eso:
            raise InputError(
                f"{spec.kind} is not available with [eso] ({spec.info.not_with_eso})",
                key=f"spec[{i}].kind",
            )
        if spec.is_margin:
            _keyed(f"spec[{i}]", _margin_fits, spec, plant, eso, sampling)
        if spec.is_time_domain:
            _keyed(f"spec[{i}]", _time_domain_fits, spec, plant, eso, sampling, sensor)
    if sensor is not None and eso is not None:
        raise InputError(
            "a [sensor] in the feedback path is not supported with [eso]", key="sensor"
        )
    specs = tuple(_keyed(f"spec[{i}]", _table_band, s, check, design) for i, s in enumerate(specs))
    for i, s in enumerate(specs):
        _keyed(f"spec[{i}]", _per_member_fits, s, plant, design, sampling is not None)
    if eso is not None:
        eso = replace(
            eso,
            specs=tuple(
                _keyed(f"eso.spec[{i}]", _table_band, s, check, design)
                for i, s in enumerate(eso.specs)
            ),
        )
    return Problem(
        name=name,
        description=data.get("description", ""),
        plant=plant,
        design_frequencies=design,
        specs=specs,
        controller=controller,
        prefilter=prefilter,
        objective=objective,
        solver=solver,
        check=check,
        eso=eso,
        sensor=sensor,
        phase_step=phase_step,
        path=path,
        raw=data,
        order_search=order_search,
        sampling=sampling,
    )


# -- generic pass -------------------------------------------------------------------------


def _type_ok(value: object, types: tuple[str, ...]) -> bool:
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


def _validate(data: object, table: Table, prefix: str) -> None:
    def key(k: str) -> str:
        return f"{prefix}.{k}" if prefix else k

    if not isinstance(data, dict):
        raise InputError(f"must be a table, got {_tname(data)}", key=prefix or None)
    if table.open_keys:
        for k, v in data.items():
            if not _type_ok(v, table.value_types):
                raise InputError(
                    f"must be {' or '.join(table.value_types)}, got {_tname(v)}", key=key(k)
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
                        f"must be an array of tables ([[{key(k)}]]), got {_tname(v)}", key=key(k)
                    )
                for i, sub in enumerate(v):
                    _validate(sub, item, f"{key(k)}[{i}]")
            else:
                _validate(v, item, key(k))
        elif not _type_ok(v, item.types):
            raise InputError(f"must be {' or '.join(item.types)}, got {_tname(v)}", key=key(k))
    for k, item in table.fields.items():
        if item.required and k not in data:
            raise InputError("missing required key", key=key(k))


def _tname(v: object) -> str:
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


def _keyed(prefix: str, fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except InputError as err:
        raise err.located(key_prefix=prefix) from None


# -- semantic pass ------------------------------------------------------------------------


def _number(v: object, key: str, *, positive: bool = False) -> float:
    if isinstance(v, (np.integer, np.floating)):
        v = float(v)  # numpy scalars come with problems built in Python
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"must be a number, got {_tname(v)}", key=key)
    f = float(v)
    if not math.isfinite(f):
        raise InputError(f"{v} is not finite", key=key)
    if positive and f <= 0:
        raise InputError(f"must be positive, got {v}", key=key)
    return f


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _design_frequencies(raw: list) -> tuple[float, ...]:
    if not raw:
        raise InputError("needs at least one frequency", key="frequencies.design")
    values = [_number(v, f"frequencies.design[{i}]", positive=True) for i, v in enumerate(raw)]
    if len(set(values)) != len(values):
        raise InputError("repeated frequency", key="frequencies.design")
    return tuple(sorted(values))


def _plant(raw: Mapping, base: Path) -> PlantSet:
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
    dt = _plant_dt(raw, src)
    if dt is not None:
        return _discrete_plant(raw, src, dt)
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
                weight = str(_number(weight, "uncertainty.weight", positive=True))
            try:
                from .expr import parse_expression

                parse_expression(weight).rational()
            except InputError as err:
                raise err.located(key_prefix="uncertainty.weight") from None
            return _parsed(
                "expr",
                lambda: _proper_set(PlantSet.from_disk(raw["expr"], weight, kind, points=points)),
            )
        # no samples: the grid is chosen from the number of interval parameters
        # (qftsynth.plants.default_axis_samples), the checker's sample stays that of 10
        nominal, samples, random, seed = _family_sampling(raw)
        family = _parsed(
            "expr",
            lambda: _proper_set(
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
        return _member_disks(family, unc)
    nominal = raw.get("nominal", 0)
    if not isinstance(nominal, int) or isinstance(nominal, bool):
        raise InputError(
            f"must be the integer index of the nominal {src[:-1] if src == 'models' else 'member'}",
            key="nominal",
        )
    if src == "models":
        models, names = _model_list(raw)
        return _member_disks(
            _proper_set(PlantSet.from_models(models, names=names, nominal=nominal)), unc
        )
    frd, columns = _frd_source(raw["frd"])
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


def _frd_source(raw: object) -> tuple[str, dict]:
    """``(file, column description)`` of ``[plant] frd``: a path (the omega, re, im, ...
    layout), or a table ``{ file, omega, ignore }`` (the named-column layout, see
    :meth:`~qftsynth.plants.PlantSet.from_csv`)."""
    if isinstance(raw, str):
        if not raw.strip():
            raise InputError("must be the path of a CSV file", key="frd")
        return raw, {}
    if not isinstance(raw, dict):
        raise InputError(
            f'must be a path or a table {{ file = "data.csv", omega = ..., '
            f"ignore = [...] }}, got {_tname(raw)}",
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


def _plant_dt(raw: Mapping, src: str) -> float | None:
    """``[plant] dt`` (a plant given in z), validated; without it, an expression that uses
    ``z`` as a free name is refused as a z-plant missing its sample time."""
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


def _family_sampling(raw: Mapping) -> tuple:
    """``(nominal, samples, random, seed)`` of an expression family's ``[plant]`` table,
    validated (the same keys whether the family is written in s or in z)."""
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


def _discrete_plant(raw: Mapping, src: str, dt: float) -> PlantSet:
    """A plant given directly in z (``[plant] dt``): an expression family or a model list."""
    if "uncertainty" in raw:
        raise InputError(
            "disk uncertainty is not supported with a plant given in z (dt)", key="uncertainty"
        )
    if src == "expr":
        nominal, samples, random, seed = _family_sampling(raw)
        return _parsed(
            "expr",
            lambda: _proper_set(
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
    models, names = _model_list(raw)
    return _proper_set(PlantSet.from_models(models, names=names, nominal=nominal, dt=dt))


def _model_list(raw: Mapping) -> tuple:
    """``(models, names)`` of a model-list ``[plant]`` table, validated (in s and in z)."""
    models = raw["models"]
    if not all(isinstance(m, str) for m in models):
        raise InputError("every model must be an expression string", key="models")
    names = raw.get("names")
    if names is not None and (
        not all(isinstance(n, str) for n in names) or len(names) != len(models)
    ):
        raise InputError("must be one string per model", key="names")
    return models, names


def _member_disks(ps: PlantSet, unc: Mapping | None) -> PlantSet:
    """A disk around every member of a family or model list (``[plant.uncertainty]``)."""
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
        weight = str(_number(weight, "uncertainty.weight", positive=True))
    try:
        from .expr import parse_expression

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


def _parsed(key: str, build):
    try:
        return build()
    except InputError as err:
        if err.key is None:
            raise err.located(key_prefix=key) from None
        raise


def _proper_set(ps: PlantSet) -> PlantSet:
    """Refuse improper plants: their responses grow without bound at high frequency."""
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
        models = ps.rational_models() if ps.kind == "models" else [ps.nominal_model()]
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


def _structure(raw: Mapping | None) -> Structure | None:
    if raw is None:
        return None
    if raw.get("structure") == "auto":
        raise InputError('"auto" (order search) is for the controller only', key="structure")
    if "max_order" in raw:
        raise InputError('max_order applies only to structure = "auto"', key="max_order")
    return Structure.parse(raw["structure"], raw["params"], raw.get("initial"))


def _solver(raw: Mapping) -> SolverOptions:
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
    tl = _number(raw.get("time_limit", 120), "time_limit", positive=True)
    starts = raw.get("starts", 2)
    if not 1 <= starts <= 64:
        raise InputError(f"must be between 1 and 64, got {starts}", key="starts")
    conic = raw.get("conic", "CLARABEL")
    if backend == "cvxpy" or "conic" in raw:
        conic = _conic(conic, "conic")
    return SolverOptions(
        backend=backend, seed=int(seed), time_limit=tl, starts=int(starts), conic=conic
    )


def _check_options(
    grid: Mapping, opts: Mapping, design: tuple[float, ...], plant: PlantSet
) -> CheckOptions:
    lo = _number(grid.get("min", design[0] / 10), "check.min", positive=True)
    hi = _number(grid.get("max", design[-1] * 10), "check.max", positive=True)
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


def _sampling(raw: Mapping, plant_dt: float | None = None) -> Sampling:
    """``[controller] dt`` and ``compute_delay``; with a plant given in z, ``dt`` is the
    plant's (``plant_dt``) and a ``[controller] dt`` must equal it."""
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


def _sampled_setup(
    sampling: Sampling,
    plant: PlantSet,
    design: tuple[float, ...],
    specs: tuple[Spec, ...],
    check: CheckOptions,
    eso,
    sensor,
    *,
    explicit_max: bool = False,
) -> tuple[PlantSet, CheckOptions]:
    """The ZOH-sampled plant and the checker's grid of a sampled-data problem, validated.

    The sampled loop's response is periodic in ω and conjugate-symmetric about the Nyquist
    frequency π/Ts, so everything lives on 0 < ω ≤ π/Ts: design frequencies and bands must lie
    below it (an open band or a spec without band ends there), and the checker's grid stops
    there; without an explicit ``check.max`` the grid runs up to it.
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
    sampled = _keyed("plant", plant.sampled, sampling)
    hi = min(check.omega_max, ny) if explicit_max else ny
    if check.omega_min >= hi:
        raise InputError(
            f"check.min {check.omega_min:g} rad/s is at or above the Nyquist "
            f"frequency {ny:.6g} rad/s",
            key="frequencies.check.min",
        )
    return sampled, replace(check, omega_max=hi)


def _sensor(raw: Mapping | None) -> Expression | None:
    """The feedback-path transfer function H: no parameters, proper, not identically zero."""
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


def _table_band(spec: Spec, check: CheckOptions, design: tuple[float, ...]) -> Spec:
    """A spec with a tabulated weight applies only where its table is defined.

    Its band must lie inside the table's range; without a band, the checked range and the
    design frequencies must, and the band becomes the table's range (so grid points the checker
    adds beyond the check range, around lightly damped modes, are outside the spec, not
    extrapolated).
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


def _per_member_fits(spec: Spec, plant: PlantSet, design: tuple[float, ...], sampled: bool) -> None:
    """A list of bounds (or of disturbance paths) must have one entry per model of a
    model-list plant; a bound of the family parameters needs a parametric family that has
    those parameters, and must be positive and finite on every design member."""
    for key in ("bound", "disturbance", "w1", "w2"):
        w = getattr(spec, key)
        if not getattr(w, "per_member", False):
            continue
        if isinstance(w, ParameterWeight):
            _parameter_weight_fits(w, plant, design, sampled, key)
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


def _time_domain_fits(spec: Spec, plant: PlantSet, eso, sampling, sensor) -> None:
    """A ``disturbance_step`` spec is simulated on every member's own continuous loop
    (:mod:`qftsynth.check.timedomain`): refused where that cannot be done — with [eso], a
    sampled-data controller, disk uncertainty, and a delay in a plant member or the sensor
    (python-control simulates rational models only; a Padé factor written into the model is
    the user's explicit approximation).  Measured (FRD) members load, and the checker states
    that the spec is not verified on them."""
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


def _margin_fits(spec: Spec, plant: PlantSet, eso, sampling) -> None:
    """Margin and crossover specs are properties of every member's own loop: they need
    members with one frequency response each (not a disk of plants per frequency), the plain
    loop (not the ESO's), a continuous one (the w-plane of a sampled-data design warps the
    crossover frequencies), and a per-model list one value per model."""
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


def _parameter_weight_fits(
    w: ParameterWeight, plant: PlantSet, design: tuple[float, ...], sampled: bool, key: str
) -> None:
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


def _eso(raw: Mapping | None, base: Path | None = None) -> EsoSetup | None:
    if raw is None:
        return None
    order = raw["order"]
    if not isinstance(order, int) or isinstance(order, bool) or not 1 <= order <= 6:
        raise InputError("must be an integer from 1 to 6", key="order")
    b0 = _pos_range(raw["b0"], "b0", positive=False)
    if b0[0] <= 0 < b0[1] or b0[0] == 0 or b0[1] == 0:
        raise InputError("b0 must not be zero or change sign", key="b0")
    omega0 = _pos_range(raw["omega0"], "omega0", positive=True)
    ff_raw = raw.get("feedforward")
    if ff_raw is None:
        feedforward = Structure.parse(*DEFAULT_NOTCH)
    else:
        feedforward = _keyed("feedforward", _structure, ff_raw)
    specs = tuple(
        _keyed(f"spec[{i}]", Spec.from_mapping, s, allowed_kinds=ESO_KINDS, base=base)
        for i, s in enumerate(raw.get("spec", []))
    )
    return EsoSetup(order=order, b0=b0, omega0=omega0, feedforward=feedforward, specs=specs)


def _pos_range(v: object, key: str, *, positive: bool) -> tuple[float, float]:
    if isinstance(v, list):
        if len(v) != 2:
            raise InputError("a range must be [lo, hi]", key=key)
        lo, hi = (_number(x, key, positive=positive) for x in v)
        if lo > hi:
            raise InputError(f"range [{lo:g}, {hi:g}] has lo > hi", key=key)
        return lo, hi
    x = _number(v, key, positive=positive)
    return x, x


def schema_field_docs() -> list[tuple[str, Field | Table]]:
    """Every key of the schema (for the generated reference)."""
    from .schema import iter_fields

    return list(iter_fields())
