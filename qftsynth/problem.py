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

from ._validate import did_you_mean, read_input_text, reject_huge_integers
from .errors import InputError
from .expr import Expression
from .parsing import (
    CheckOptions,
    EsoSetup,
    SolverOptions,
    check_schema,
    checked_number,
    design_frequencies,
    keyed,
    margin_fits,
    parse_check,
    parse_eso,
    parse_plant,
    parse_sampling,
    parse_sensor,
    parse_solver,
    parse_structure,
    per_member_fits,
    sampled_setup,
    table_band,
    time_domain_fits,
)
from .plants import PlantSet
from .sampling import Sampling
from .schema import PROBLEM_SCHEMA, Field, Table
from .specs import QFT_KINDS, Spec
from .structures import OrderSearch, Structure

# SolverOptions, CheckOptions and EsoSetup are imported from qftsynth.parsing, where they are
# defined and documented, and stay importable from here; they are not listed again below
__all__ = [
    "Problem",
    "load_problem",
    "problem_from_dict",
    "read_toml",
    "FORMAT",
    "MAX_FILE_BYTES",
]

FORMAT = "qftsynth-problem/1"

#: the project's other problem formats, and what reads them (a file of one of them given where
#: a SISO problem is read gets this instead of a complaint about its first unknown key)
OTHER_FORMATS = {
    "qftsynth-mimo/1": (
        "a MIMO problem (qftsynth-mimo/1): `qftsynth mimo synth FILE` designs it, "
        "`qftsynth check` and `qftsynth compare` read it; from Python qftsynth.mimo.load_mimo"
    ),
    "qftsynth-cascade/1": (
        "a cascade problem (qftsynth-cascade/1): `qftsynth synth` and `qftsynth check` read "
        "it; from Python qftsynth.cascade.load_cascade"
    ),
}
MAX_FILE_BYTES = 2_000_000
"""Problem files larger than this are refused (a problem is a page of text, not a data file)."""

_NAME = re.compile(r"^[a-z0-9_-]+$")
OBJECTIVES = ("min_hf_gain", "max_lf_gain", "min_crossover", "min_peak_effort")
"""``min_peak_effort`` (ESO problems): minimise ``max |C_total·S|`` over plants and
frequencies, the peak gain from sensor noise to the command."""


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
            checked_number(v, f"design_frequencies[{i}]", positive=True)
            for i, v in enumerate(freqs)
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
        step = checked_number(self.phase_step, "phase_step", positive=True)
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

    Parameters
    ----------
    path : str or Path
        A ``qftsynth-problem/1`` TOML file; relative paths inside it (CSV data, tables) are
        read from its folder.

    Returns
    -------
    Problem
        The immutable problem, every table validated.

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

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    dict
        Its tables, as :mod:`tomllib` parses them.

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
    """Validate a problem given as a mapping (the parsed TOML) and build it.

    Parameters
    ----------
    data : mapping
        The problem file's tables, as :func:`read_toml` returns them (or built in Python).
    base : Path, optional
        The folder relative data paths are read from (default: ``path``'s folder, else the
        working directory).
    path : Path, optional
        The file the mapping came from: error messages start with it.

    Returns
    -------
    Problem

    Raises
    ------
    InputError
        ``FILE: key.path: reason`` for anything that is wrong."""
    reject_huge_integers(data)
    fmt = data.get("format")
    sibling = OTHER_FORMATS.get(fmt) if isinstance(fmt, str) else None
    if sibling is not None:
        # before the schema pass: its first complaint would be a key of the other format
        raise InputError(sibling, key="format")
    check_schema(data, PROBLEM_SCHEMA, "")
    if data["format"] != FORMAT:
        raise InputError(
            f"unsupported format {data['format']!r}; expected {FORMAT!r}", key="format"
        )
    name = data["name"]
    if not _NAME.match(name):
        raise InputError(f"name {name!r} must match [a-z0-9_-]+", key="name")
    plant = keyed("plant", parse_plant, data["plant"], base or Path("."))
    freqs = data["frequencies"]
    design = design_frequencies(freqs["design"])
    specs = tuple(
        keyed(f"spec[{i}]", Spec.from_mapping, s, allowed_kinds=QFT_KINDS, base=base)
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
        sampling = keyed("controller", parse_sampling, ctrl_raw or {}, plant.discrete_dt)
    if isinstance(ctrl_raw, Mapping) and ("dt" in ctrl_raw or "compute_delay" in ctrl_raw):
        if sampling is None:
            sampling = keyed("controller", parse_sampling, ctrl_raw)
        ctrl_raw = {k: v for k, v in ctrl_raw.items() if k not in ("dt", "compute_delay")}
    if isinstance(ctrl_raw, Mapping) and ctrl_raw.get("structure") == "auto":
        order_search = keyed("controller", OrderSearch.from_mapping, ctrl_raw)
        controller = None
    else:
        controller = keyed("controller", parse_structure, ctrl_raw)
    prefilter = keyed("prefilter", parse_structure, data.get("prefilter"))
    objective = data.get("objective", {}).get("kind", "min_hf_gain")
    if objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {objective!r}; expected one of "
            f"{', '.join(OBJECTIVES)}{did_you_mean(objective, OBJECTIVES)}",
            key="objective.kind",
        )
    solver = keyed("solver", parse_solver, data.get("solver", {}))
    check = keyed(
        "frequencies", parse_check, freqs.get("check", {}), data.get("check", {}), design, plant
    )
    phase_step = float(freqs.get("phase_step", 1.0))
    if not (0 < phase_step <= 45) or not math.isfinite(phase_step):
        raise InputError("phase_step must be in (0, 45] degrees", key="frequencies.phase_step")
    eso = keyed("eso", parse_eso, data.get("eso"), base)
    if eso is not None and plant.discrete_dt is not None:
        raise InputError(
            "an [eso] problem needs the plant in s ([controller] dt samples it "
            "by ZOH); a plant given in z (plant.dt) is not supported with [eso]",
            key="eso",
        )
    sensor = keyed("sensor", parse_sensor, data.get("sensor"))
    if sampling is not None:
        plant, check = sampled_setup(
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
            keyed(f"spec[{i}]", margin_fits, spec, plant, eso, sampling)
        if spec.is_time_domain:
            keyed(f"spec[{i}]", time_domain_fits, spec, plant, eso, sampling, sensor)
    if sensor is not None and eso is not None:
        raise InputError(
            "a [sensor] in the feedback path is not supported with [eso]", key="sensor"
        )
    specs = tuple(keyed(f"spec[{i}]", table_band, s, check, design) for i, s in enumerate(specs))
    for i, s in enumerate(specs):
        keyed(f"spec[{i}]", per_member_fits, s, plant, design, sampling is not None)
    if eso is not None:
        eso = replace(
            eso,
            specs=tuple(
                keyed(f"eso.spec[{i}]", table_band, s, check, design)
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


def schema_field_docs() -> list[tuple[str, Field | Table]]:
    """Every key of the schema (for the generated reference)."""
    from .schema import iter_fields

    return list(iter_fields())
