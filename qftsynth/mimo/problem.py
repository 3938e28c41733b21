"""MIMO problem files (``qftsynth-mimo/1``, TOML): an n×n uncertain plant, per-element specs.

The loop is unity negative feedback around a square plant ``P`` (n outputs, n inputs) with a
diagonal controller ``C = diag(c_1, …, c_n)``::

    r ─▶(+)─ C ─▶(+)─ P ──┬──▶ y         S  = (I + P·C)⁻¹        output sensitivity
        ▲−       ▲ d_i    │              T  = P·C·(I + P·C)⁻¹     complementary sensitivity
        └─────────────────┘              SP = (I + P·C)⁻¹·P       input disturbance → y
                                         CS = C·(I + P·C)⁻¹       reference / noise → u
                                         FT = T·F                 reference → y (tracking)

A spec bounds the magnitude of chosen elements ``m_ij(jω)`` of one of these maps over a band;
a tracking spec (``map = "FT"``, ``F = diag(f_1, …, f_n)`` the optional prefilter of
``[prefilter]``, ``F = I`` without one) bounds it from above (``upper``) and, on diagonal
elements, from below (``lower``).
Loading validates everything first; any failure is an :class:`~qftsynth.errors.InputError`
``FILE: key: reason`` (exit code 2).  See docs/mimo.md for the format.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._validate import did_you_mean, finite_number, reject_huge_integers, unknown_key
from ..errors import InputError
from ..expr import Expression, parse_expression
from ..problem import read_toml
from ..weights import Weight

if TYPE_CHECKING:  # parsed by ._measured, which imports this module's errors only
    from ._measured import MeasuredMimo

__all__ = [
    "MIMO_FORMAT",
    "MAPS",
    "MimoPlant",
    "MimoSpec",
    "MimoCheckOptions",
    "MimoController",
    "MimoPrefilter",
    "MimoProblem",
    "load_mimo",
    "mimo_from_dict",
    "is_mimo_file",
    "MAX_SIZE",
]

MIMO_FORMAT = "qftsynth-mimo/1"
MAPS = ("S", "T", "SP", "CS", "FT")
"""The closed-loop maps a spec can bound (module docstring)."""
LOOP_MAPS = ("S", "T", "SP", "CS")
"""The maps of the feedback loop alone (FT also depends on the prefilter)."""
MAX_SIZE = 8
"""Largest plant dimension accepted: the checker inverts an n×n matrix per plant and
frequency and realises n² elements in state space."""
ELEMENT_SETS = ("all", "diagonal", "off-diagonal")

_NAME = re.compile(r"^[a-z0-9_-]+$")
_TOP_KEYS = (
    "format",
    "name",
    "description",
    "plant",
    "frequencies",
    "check",
    "spec",
    "controller",
    "prefilter",
)
_PLANT_FAMILY_KEYS = ("matrix", "params", "nominal")
_PLANT_LIST_KEYS = ("models", "names", "nominal")
_PLANT_SS_KEYS = ("A", "B", "C", "D", "state_space", "names", "nominal")
_PLANT_FRD_KEYS = ("frd", "names", "nominal")
_SPEC_KEYS = ("map", "elements", "bound", "band", "name")
_TRACKING_KEYS = ("map", "elements", "upper", "lower", "band", "name")
_PREFILTER_KEYS = ("structure", "params")
_CHECK_KEYS = ("min", "max", "points", "samples", "random", "seed")
_CONTROLLER_KEYS = ("structure", "params", "order")


@dataclass(frozen=True)
class MimoPlant:
    """An n×n plant: a matrix of expressions over shared parameters, or a list of matrices.

    Attributes
    ----------
    size : int
        n.
    family : tuple of tuple of Expression, or None
        The parametric matrix (``[plant] matrix``); None for a model list.
    fixed : dict
        Parameters with one value.
    intervals : dict
        Interval parameters, ``name -> (lo, hi)``.
    nominal : dict
        Nominal values of the interval parameters (family), default the lower corner.
    models : tuple of matrices of Expression
        The members of a model list (``[plant] models``); empty for a family.
    names : tuple of str
        Labels of the models.
    nominal_index : int
        Nominal member of a model list.
    """

    size: int
    family: tuple[tuple[Expression, ...], ...] | None = None
    fixed: Mapping[str, float] = field(default_factory=dict)
    intervals: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    nominal: Mapping[str, float] = field(default_factory=dict)
    models: tuple[tuple[tuple[Expression, ...], ...], ...] = ()
    names: tuple[str, ...] = ()
    nominal_index: int = 0
    realisations: tuple = ()
    """``(A, B, C, D)`` of each member of a state-space plant (``[plant] A, B, C, D`` or
    ``state_space``); ``models`` then holds their elements as expressions (for synthesis)."""
    measured: MeasuredMimo | None = None
    """The members of a measured plant (:class:`~qftsynth.mimo._measured.MeasuredMimo`,
    ``[plant] frd``); ``models`` is then empty."""

    @property
    def is_family(self) -> bool:
        return self.family is not None

    @property
    def is_state_space(self) -> bool:
        return bool(self.realisations)

    @property
    def is_measured(self) -> bool:
        return self.measured is not None

    @property
    def member_count(self) -> int:
        """Members of a model list (state-space, measured or expressions); 0 for a family."""
        if self.measured is not None:
            return int(self.measured.responses.shape[0])
        return len(self.models)

    @property
    def has_delay(self) -> bool:
        """Whether an element has a delay factor ``exp(-T*s)`` (stability by generalised
        Nyquist instead of state space)."""
        mats = (self.family,) if self.family is not None else self.models
        return any(e.has_delay for m in mats for row in m for e in row)


@dataclass(frozen=True)
class MimoSpec:
    """A bound on the magnitude of elements of one closed-loop map.

    Attributes
    ----------
    map : {"S", "T", "SP", "CS", "FT"}
    elements : tuple of (int, int)
        0-based (row, column) pairs the bound applies to, each reported on its own.
    bound : Weight
        ``|m_ij(jω)| <= |W(jω)|`` (a constant, an expression in s, or a table); the
        ``upper`` bound of a tracking spec.
    band : (float, float)
        rad/s; ``hi`` may be ``inf`` (the checker extends its grid past the loop's dynamics).
    name : str
    lower : Weight or None
        Tracking (``map = "FT"``) only: ``|m_ii(jω)| >= |L(jω)|`` as well, on diagonal
        elements; the excess is then ``max(20·log10(|m|/|W|), 20·log10(|L|/|m|))``.
    """

    map: str
    elements: tuple[tuple[int, int], ...]
    bound: Weight
    band: tuple[float, float]
    name: str
    lower: Weight | None = None

    def element_label(self, ij: tuple[int, int]) -> str:
        """``s12``-style label of an element (1-based, as written in the file).

        Parameters
        ----------
        ij : tuple of int
            The element (row, column), 0-based.

        Returns
        -------
        str
            E.g. ``t12`` for T's element (0, 1).
        """
        return f"{self.map.lower()}{ij[0] + 1}{ij[1] + 1}"


@dataclass(frozen=True)
class MimoCheckOptions:
    """``[check]``: the dense grid and the plant sample of the MIMO checker.

    The sample is the grid of ``samples`` points per interval parameter (every vertex of the
    box included), the nominal, and ``random`` seeded uniform members (``seed``); a model list
    is checked member by member.
    """

    omega_min: float
    omega_max: float
    points: int = 4000
    samples: int = 5
    random: int = 200
    seed: int = 1


@dataclass(frozen=True)
class MimoController:
    """``[controller]``: one structure per channel (for synthesis; the checker reads a design).

    Attributes
    ----------
    structures : tuple of Expression
        ``c_i(s)`` with free parameters, one per channel (diagonal controller).
    params : dict
        Each free parameter's interval ``(lo, hi)``.
    order : tuple of int, or None
        ``order = [2, 1, 3]``: the channels in the order the sequential synthesis designs
        their loops (1-based in the file, 0-based here); None lets it choose (by bandwidth).
    """

    structures: tuple[Expression, ...]
    params: Mapping[str, tuple[float, float]]
    order: tuple[int, ...] | None = None


@dataclass(frozen=True)
class MimoPrefilter:
    """``[prefilter]``: one structure per channel of the diagonal prefilter (for synthesis,
    designed per channel after the loops; the checker reads a design's prefilter).

    Attributes
    ----------
    structures : tuple of Expression
        ``f_i(s)`` with free parameters.
    params : dict
        Each free parameter's interval ``(lo, hi)``.
    """

    structures: tuple[Expression, ...]
    params: Mapping[str, tuple[float, float]]


@dataclass(frozen=True)
class MimoProblem:
    """An immutable, validated MIMO problem (``qftsynth-mimo/1``).

    Attributes
    ----------
    name, description : str
    plant : MimoPlant
    specs : tuple of MimoSpec
    check : MimoCheckOptions
    design_frequencies : tuple of float
        ``[frequencies] design`` (for synthesis; empty if not given).
    controller : MimoController or None
    prefilter : MimoPrefilter or None
    path : Path or None
    """

    name: str
    plant: MimoPlant
    specs: tuple[MimoSpec, ...]
    check: MimoCheckOptions
    description: str = ""
    design_frequencies: tuple[float, ...] = ()
    controller: MimoController | None = None
    prefilter: MimoPrefilter | None = None
    path: Path | None = None
    raw: Mapping = field(default_factory=dict, repr=False, compare=False)

    @property
    def size(self) -> int:
        return self.plant.size

    @property
    def tracking_specs(self) -> tuple[MimoSpec, ...]:
        """The specs on ``F·T`` (tracking)."""
        return tuple(s for s in self.specs if s.map == "FT")


def is_mimo_file(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file declaring a MIMO format (``qftsynth-mimo/…``).

    Parameters
    ----------
    path : str or Path
        A problem file.

    Returns
    -------
    bool
        True when its ``format`` key starts with ``qftsynth-mimo/``.
    """
    try:
        fmt = read_toml(path).get("format")
    except InputError:
        return False
    return isinstance(fmt, str) and fmt.startswith("qftsynth-mimo/")


def load_mimo(path: str | Path) -> MimoProblem:
    """Read and validate a MIMO problem file.

    Parameters
    ----------
    path : str or Path
        A MIMO problem file (``qftsynth-mimo/1``).

    Returns
    -------
    MimoProblem
        The validated n×n problem: plant matrix family, channel specs and controller structures.

    Raises
    ------
    InputError
        ``FILE: key.path: reason`` for anything that is wrong; nothing is computed first.
    """
    path = Path(path)
    data = read_toml(path)
    try:
        return mimo_from_dict(data, base=path.parent, path=path)
    except InputError as err:
        raise err.located(file=str(path)) from None


def mimo_from_dict(
    data: Mapping, *, base: Path | None = None, path: Path | None = None
) -> MimoProblem:
    """Validate a MIMO problem given as a mapping (the parsed TOML) and build it.

    Parameters
    ----------
    data : mapping
        The parsed file.
    base : Path, optional
        Folder that relative table paths of bounds are read from.
    path : Path, optional
        Where the file came from (kept on the problem).
    """
    base = base or Path(".")
    if not isinstance(data, Mapping):
        raise InputError("a MIMO problem file must be a TOML document")
    reject_huge_integers(dict(data))
    if data.get("format") != MIMO_FORMAT:
        raise InputError(
            f"unsupported format {data.get('format')!r}; expected {MIMO_FORMAT!r}", key="format"
        )
    _known_keys(data, _TOP_KEYS, "")
    for k in ("name", "plant", "spec"):
        if k not in data:
            raise InputError("missing required key", key=k)
    name = data["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(f"name {name!r} must be a string matching [a-z0-9_-]+", key="name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError("must be a string", key="description")
    plant = _plant(_table(data["plant"], "plant"), base)
    design = _design_frequencies(data.get("frequencies"))
    data_range = None
    if plant.measured is not None:  # default check range: the measured band
        data_range = (float(plant.measured.omega[0]), float(plant.measured.omega[-1]))
    check = _check(_table(data.get("check", {}), "check"), design, data_range)
    specs_raw = data["spec"]
    if not isinstance(specs_raw, list) or not specs_raw:
        raise InputError("must be a non-empty array of tables ([[spec]])", key="spec")
    specs = tuple(
        _spec(_table(s, f"spec[{i}]"), i, plant.size, base) for i, s in enumerate(specs_raw)
    )
    controller = None
    if "controller" in data:
        controller = _controller(_table(data["controller"], "controller"), plant.size)
    prefilter = None
    if "prefilter" in data:
        prefilter = _prefilter(_table(data["prefilter"], "prefilter"), plant.size)
    return MimoProblem(
        name=name,
        description=description,
        plant=plant,
        specs=specs,
        check=check,
        design_frequencies=design,
        controller=controller,
        prefilter=prefilter,
        path=path,
        raw=data,
    )


# -- helpers -----------------------------------------------------------------------------


def _table(v: object, key: str) -> Mapping:
    if not isinstance(v, Mapping):
        raise InputError(f"must be a table, got {_tname(v)}", key=key)
    return v


def _tname(v: object) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, Mapping):
        return "a table"
    return type(v).__name__


def _known_keys(table: Mapping, allowed: tuple[str, ...], prefix: str) -> None:
    for k in table:
        if k not in allowed:
            where = f"{prefix}.{k}" if prefix else str(k)
            raise InputError(unknown_key(str(k), allowed), key=where)


def _number(v: object, key: str, *, positive: bool = False, allow_inf: bool = False) -> float:
    if allow_inf and isinstance(v, float) and v == math.inf:
        return v
    f = finite_number(v)
    if f is None:
        raise InputError(
            f"must be a finite number, got {_tname(v)}"
            + (f" {v!r}" if isinstance(v, (int, float)) else ""),
            key=key,
        )
    if positive and f <= 0:
        raise InputError(f"must be positive, got {v}", key=key)
    return f


def _integer(v: object, key: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InputError(f"must be an integer between {lo} and {hi}, got {v!r}", key=key)
    return int(v)


def _matrix(raw: object, key: str, allowed: frozenset[str] | None) -> tuple:
    """A square matrix of expressions (array of rows of strings), parsed."""
    if not isinstance(raw, list) or not raw:
        raise InputError(
            "must be a square matrix: an array of rows, each an array of expression strings",
            key=key,
        )
    n = len(raw)
    if n > MAX_SIZE:
        raise InputError(f"{n}×{n} is larger than the {MAX_SIZE}×{MAX_SIZE} accepted", key=key)
    widths = [len(row) if isinstance(row, list) else None for row in raw]
    if widths[0] is not None and widths[0] != n and all(w == widths[0] for w in widths):
        # every row alike: the shape is what is wrong, not one row
        raise InputError(
            f"is {n}×{widths[0]} ({n} rows of {widths[0]}); the plant must be square", key=key
        )
    rows = []
    for i, row in enumerate(raw):
        if not isinstance(row, list) or len(row) != n:
            raise InputError(
                f"must be an array of {n} expression strings, one per column (the plant has "
                f"{n} rows, so it is {n}×{n})",
                key=f"{key}[{i}]",
            )
        out = []
        for j, text in enumerate(row):
            k = f"{key}[{i}][{j}]"
            if isinstance(text, (int, float)) and not isinstance(text, bool):
                text = repr(float(text))  # a constant element, e.g. 0 for no coupling
            if not isinstance(text, str):
                raise InputError(f"must be an expression string, got {_tname(text)}", key=k)
            try:
                e = parse_expression(text, allowed=allowed)
            except InputError as err:
                raise err.located(key_prefix=k) from None
            out.append(e)  # a delay factor is checked by generalised Nyquist (check.py)
        rows.append(tuple(out))
    return tuple(rows)


def _proper(matrix: tuple, env: Mapping[str, float], key: str) -> None:
    for i, row in enumerate(matrix):
        for j, e in enumerate(row):
            try:
                num, den, _ = e.rational(env)
            except InputError as err:
                raise err.located(key_prefix=f"{key}[{i}][{j}]") from None
            nd = 0 if not np.any(num) else np.trim_zeros(num, "f").size - 1
            if nd > den.size - 1:
                raise InputError(
                    "improper element (numerator degree above denominator)", key=f"{key}[{i}][{j}]"
                )


def _plant(raw: Mapping, base: Path = Path(".")) -> MimoPlant:
    sources = [k for k in ("matrix", "models", "A", "state_space", "frd") if k in raw]
    if len(sources) != 1:
        raise InputError(
            "needs exactly one of matrix, models, A (with B, C, D), state_space, frd"
            + (f" (found {', '.join(sources)})" if sources else ""),
            key="plant",
        )
    if sources[0] in ("A", "state_space", "frd"):
        return _plant_list_of(raw, sources[0], base)
    if sources[0] == "matrix":
        _known_keys(raw, _PLANT_FAMILY_KEYS, "plant")
        params = _table(raw.get("params", {}), "plant.params")
        fixed: dict[str, float] = {}
        intervals: dict[str, tuple[float, float]] = {}
        for k, v in params.items():
            key = f"plant.params.{k}"
            if isinstance(v, list):
                if len(v) != 2:
                    raise InputError("an interval must be [lo, hi]", key=key)
                lo, hi = (_number(x, key) for x in v)
                if lo > hi:
                    raise InputError(f"lower end {lo:g} above upper end {hi:g}", key=key)
                if lo == hi:
                    fixed[k] = lo
                else:
                    intervals[k] = (lo, hi)
            else:
                fixed[k] = _number(v, key)
        matrix = _matrix(raw["matrix"], "plant.matrix", frozenset(params))
        used = {p for row in matrix for e in row for p in e.parameters}
        for k in params:
            if k not in used:
                raise InputError(
                    "parameter not used by any element of plant.matrix", key=f"plant.params.{k}"
                )
        nominal_raw = _table(raw.get("nominal", {}), "plant.nominal")
        nominal = {k: lo for k, (lo, _) in intervals.items()}
        for k, v in nominal_raw.items():
            key = f"plant.nominal.{k}"
            if k not in intervals:
                raise InputError("not an interval parameter of plant.params", key=key)
            x = _number(v, key)
            lo, hi = intervals[k]
            if not lo <= x <= hi:
                raise InputError(f"{x:g} outside the interval [{lo:g}, {hi:g}]", key=key)
            nominal[k] = x
        # properness at the nominal and at the corners (degrees do not vary inside a box
        # except where a leading coefficient vanishes, which the checker then reports)
        _proper(matrix, {**fixed, **nominal}, "plant.matrix")
        return MimoPlant(
            size=len(matrix), family=matrix, fixed=fixed, intervals=intervals, nominal=nominal
        )
    _known_keys(raw, _PLANT_LIST_KEYS, "plant")
    models_raw = raw["models"]
    if not isinstance(models_raw, list) or not models_raw:
        raise InputError("must be a non-empty array of matrices", key="plant.models")
    models = tuple(_matrix(m, f"plant.models[{k}]", frozenset()) for k, m in enumerate(models_raw))
    n = len(models[0])
    for k, m in enumerate(models):
        if len(m) != n:
            raise InputError(f"is {len(m)}×{len(m)}; model 0 is {n}×{n}", key=f"plant.models[{k}]")
        _proper(m, {}, f"plant.models[{k}]")
    names_raw = raw.get("names")
    if names_raw is None:
        names = tuple(f"model {k}" for k in range(len(models)))
    else:
        if (
            not isinstance(names_raw, list)
            or len(names_raw) != len(models)
            or not all(isinstance(x, str) for x in names_raw)
        ):
            raise InputError(f"must be {len(models)} strings, one per model", key="plant.names")
        names = tuple(names_raw)
    nominal_index = _integer(raw.get("nominal", 0), "plant.nominal", 0, len(models) - 1)
    return MimoPlant(size=n, models=models, names=names, nominal_index=nominal_index)


def _plant_list_of(raw: Mapping, source: str, base: Path) -> MimoPlant:
    """A state-space plant or a measured model list (``_statespace``, ``_measured``)."""
    from ._measured import parse_frd_list
    from ._statespace import parse_state_space, ss_elements

    models: tuple[tuple[tuple[Expression, ...], ...], ...]
    reals: tuple
    measured: MeasuredMimo | None
    if source == "frd":
        _known_keys(raw, _PLANT_FRD_KEYS, "plant")
        measured, n = parse_frd_list(raw["frd"], "plant.frd", base, MAX_SIZE)
        count, models, reals = int(measured.responses.shape[0]), (), ()
    else:
        _known_keys(raw, _PLANT_SS_KEYS, "plant")
        if source == "A" and "state_space" in raw:
            raise InputError("give either A, B, C, D or state_space, not both", key="plant")
        if source == "state_space":
            stray = [k for k in ("A", "B", "C", "D") if k in raw]
            if stray:
                raise InputError("belongs inside state_space entries", key=f"plant.{stray[0]}")
        elif "names" in raw or "nominal" in raw:
            bad = "names" if "names" in raw else "nominal"
            raise InputError("only for a model list (state_space = [...])", key=f"plant.{bad}")
        reals, n = parse_state_space(raw, "plant", MAX_SIZE)
        models, measured, count = tuple(ss_elements(r) for r in reals), None, len(reals)
    names_raw = raw.get("names")
    if names_raw is None:
        names = tuple(f"model {k}" for k in range(count))
    elif (
        not isinstance(names_raw, list)
        or len(names_raw) != count
        or not all(isinstance(x, str) for x in names_raw)
    ):
        raise InputError(f"must be {count} strings, one per model", key="plant.names")
    else:
        names = tuple(names_raw)
    nominal_index = _integer(raw.get("nominal", 0), "plant.nominal", 0, count - 1)
    return MimoPlant(
        size=n,
        models=models,
        names=names,
        nominal_index=nominal_index,
        realisations=reals,
        measured=measured,
    )


def _design_frequencies(raw: object) -> tuple[float, ...]:
    if raw is None:
        return ()
    raw = _table(raw, "frequencies")
    _known_keys(raw, ("design",), "frequencies")
    values = raw.get("design", [])
    if not isinstance(values, list):
        raise InputError("must be an array of frequencies in rad/s", key="frequencies.design")
    out = [_number(v, f"frequencies.design[{i}]", positive=True) for i, v in enumerate(values)]
    if len(set(out)) != len(out):
        raise InputError("repeated frequency", key="frequencies.design")
    return tuple(sorted(out))


def _check(
    raw: Mapping, design: tuple[float, ...], data_range: tuple[float, float] | None = None
) -> MimoCheckOptions:
    _known_keys(raw, _CHECK_KEYS, "check")
    if data_range is not None:  # measured: the data's band unless narrowed
        design = data_range
        lo_default, hi_default = data_range
    elif design:
        lo_default, hi_default = design[0] / 10, design[-1] * 10
    elif "min" not in raw or "max" not in raw:
        raise InputError(
            "without [frequencies] design, check.min and check.max are required", key="check"
        )
    lo = _number(raw.get("min", lo_default if design else 0), "check.min", positive=True)
    hi = _number(raw.get("max", hi_default if design else 0), "check.max", positive=True)
    if lo >= hi:
        raise InputError(f"min {lo:g} must be below max {hi:g}", key="check")
    return MimoCheckOptions(
        omega_min=lo,
        omega_max=hi,
        points=_integer(raw.get("points", 4000), "check.points", 10, 200_000),
        samples=_integer(raw.get("samples", 5), "check.samples", 2, 101),
        random=_integer(raw.get("random", 200), "check.random", 0, 100_000),
        seed=_integer(raw.get("seed", 1), "check.seed", 0, 2**32 - 1),
    )


def _elements(raw: object, n: int, key: str) -> tuple[tuple[int, int], ...]:
    if isinstance(raw, str):
        if raw not in ELEMENT_SETS:
            raise InputError(
                f"unknown element set {raw!r}; expected one of "
                f"{', '.join(ELEMENT_SETS)} or a list of [row, column] pairs "
                f"(1-based){did_you_mean(raw, ELEMENT_SETS)}",
                key=key,
            )
        pairs = [
            (i, j)
            for i in range(n)
            for j in range(n)
            if raw == "all" or (raw == "diagonal") == (i == j)
        ]
        if not pairs:
            raise InputError(f"a {n}×{n} plant has no off-diagonal elements", key=key)
        return tuple(pairs)
    if not isinstance(raw, list) or not raw:
        raise InputError(
            "must be all, diagonal, off-diagonal or a non-empty list of "
            "[row, column] pairs (1-based)",
            key=key,
        )
    out = []
    for k, p in enumerate(raw):
        if (
            not isinstance(p, list)
            or len(p) != 2
            or any(isinstance(x, bool) or not isinstance(x, int) for x in p)
        ):
            raise InputError(
                "must be a [row, column] pair of integers (1-based)", key=f"{key}[{k}]"
            )
        i, j = p
        if not (1 <= i <= n and 1 <= j <= n):
            raise InputError(
                f"[{i}, {j}] is outside the {n}×{n} plant (1-based indices)", key=f"{key}[{k}]"
            )
        if (i - 1, j - 1) in out:
            raise InputError(f"[{i}, {j}] is listed twice", key=f"{key}[{k}]")
        out.append((i - 1, j - 1))
    return tuple(out)


def _spec(raw: Mapping, index: int, n: int, base: Path) -> MimoSpec:
    prefix = f"spec[{index}]"
    if "map" not in raw:
        raise InputError("missing required key", key=f"{prefix}.map")
    m = raw["map"]
    if m not in MAPS:
        raise InputError(
            f"unknown map {m!r}; expected one of {', '.join(MAPS)}{did_you_mean(str(m), MAPS)}",
            key=f"{prefix}.map",
        )
    tracking = m == "FT"
    if tracking and "bound" in raw:
        raise InputError(
            "a tracking spec (map FT) has upper and lower bounds, not bound", key=f"{prefix}.bound"
        )
    _known_keys(raw, _TRACKING_KEYS if tracking else _SPEC_KEYS, prefix)
    for k in ("elements", "upper" if tracking else "bound"):
        if k not in raw:
            raise InputError("missing required key", key=f"{prefix}.{k}")
    elements = _elements(raw["elements"], n, f"{prefix}.elements")
    if tracking:
        bound = Weight.parse(raw["upper"], key=f"{prefix}.upper", base=base)
        lower = None
        if "lower" in raw:
            off = [(i, j) for i, j in elements if i != j]
            if off:
                i, j = off[0]
                raise InputError(
                    f"a lower bound applies to diagonal elements (tracking); element "
                    f"[{i + 1}, {j + 1}] of F·T takes an upper bound only (write it as its "
                    "own spec)",
                    key=f"{prefix}.lower",
                )
            lower = Weight.parse(raw["lower"], key=f"{prefix}.lower", base=base)
    else:
        bound = Weight.parse(raw["bound"], key=f"{prefix}.bound", base=base)
        lower = None
    band_raw = raw.get("band", [0.0, math.inf])
    if not isinstance(band_raw, list) or len(band_raw) != 2:
        raise InputError("must be [lo, hi] in rad/s (hi may be inf)", key=f"{prefix}.band")
    lo = _number(band_raw[0], f"{prefix}.band[0]")
    hi = _number(band_raw[1], f"{prefix}.band[1]", allow_inf=True)
    if lo < 0 or hi <= lo:
        raise InputError(f"[{lo:g}, {hi:g}] must satisfy 0 <= lo < hi", key=f"{prefix}.band")
    if lower is not None and lo == 0.0 and not math.isfinite(hi):
        # a lower bound at every frequency cannot hold for a strictly proper loop
        raise InputError(
            "a tracking spec with a lower bound needs a finite band (|t_ii| -> 0 as ω -> ∞)",
            key=f"{prefix}.band",
        )
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise InputError("must be a string", key=f"{prefix}.name")
    if not name:
        band = "ω >= 0" if (lo, hi) == (0.0, math.inf) else f"ω in [{lo:g}, {hi:g}]"
        if tracking:
            low = f"{lower.describe()} <= " if lower is not None else ""
            name = f"{low}|FT_ij| <= {bound.describe()}, {band}"
        else:
            name = f"|{m}_ij| <= {bound.describe()}, {band}"
    return MimoSpec(map=m, elements=elements, bound=bound, band=(lo, hi), name=name, lower=lower)


def _diagonal(raw: Mapping, n: int, table: str) -> tuple[tuple, dict]:
    """The ``structure`` list (one expression per channel) and ``params`` intervals of a
    diagonal ``[controller]`` or ``[prefilter]`` table."""
    if "structure" not in raw:
        raise InputError("missing required key", key=f"{table}.structure")
    params_raw = _table(raw.get("params", {}), f"{table}.params")
    params: dict[str, tuple[float, float]] = {}
    for k, v in params_raw.items():
        key = f"{table}.params.{k}"
        if not isinstance(v, list) or len(v) != 2:
            raise InputError("must be an interval [lo, hi]", key=key)
        lo, hi = (_number(x, key) for x in v)
        if lo > hi:
            raise InputError(f"lower end {lo:g} above upper end {hi:g}", key=key)
        params[k] = (lo, hi)
    structs = raw["structure"]
    if not isinstance(structs, list) or len(structs) != n:
        raise InputError(
            f"must be {n} expression strings, one per channel (diagonal {table})",
            key=f"{table}.structure",
        )
    out = []
    for i, text in enumerate(structs):
        key = f"{table}.structure[{i}]"
        if not isinstance(text, str):
            raise InputError(f"must be an expression string, got {_tname(text)}", key=key)
        try:
            out.append(parse_expression(text, allowed=frozenset(params)))
        except InputError as err:
            raise err.located(key_prefix=key) from None
    return tuple(out), params


def _controller(raw: Mapping, n: int) -> MimoController:
    _known_keys(raw, _CONTROLLER_KEYS, "controller")
    structures, params = _diagonal(raw, n, "controller")
    order = None
    if "order" in raw:
        o = raw["order"]
        if (
            not isinstance(o, list)
            or any(isinstance(x, bool) or not isinstance(x, int) for x in o)
            or sorted(o) != list(range(1, n + 1))
        ):
            raise InputError(
                f"must be a permutation of the channels 1..{n} (the order the "
                f"loops are designed in), got {o!r}",
                key="controller.order",
            )
        order = tuple(x - 1 for x in o)
    return MimoController(structures=structures, params=params, order=order)


def _prefilter(raw: Mapping, n: int) -> MimoPrefilter:
    _known_keys(raw, _PREFILTER_KEYS, "prefilter")
    structures, params = _diagonal(raw, n, "prefilter")
    for i, e in enumerate(structures):
        if e.has_delay:
            raise InputError(
                "a prefilter channel cannot contain a delay", key=f"prefilter.structure[{i}]"
            )
    used = {p for e in structures for p in e.parameters}
    for k in params:
        if k not in used:
            raise InputError(
                "parameter not used by any prefilter channel", key=f"prefilter.params.{k}"
            )
    return MimoPrefilter(structures=structures, params=params)
