"""The option tables ``[solver]``, ``[frequencies.check]`` with ``[check]``, and ``[eso]``, and
the records they build (:class:`SolverOptions`, :class:`CheckOptions`, :class:`EsoSetup`): a
record checks its own fields too, so that one built in Python meets the file's rules."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from .._validate import did_you_mean
from ..errors import InputError
from ..plants import PlantSet
from ..specs import ESO_KINDS, Spec
from ..structures import Structure
from ._loop import parse_structure
from ._values import checked_number, is_integer, keyed

__all__ = [
    "BACKENDS",
    "DEFAULT_NOTCH",
    "SolverOptions",
    "CheckOptions",
    "EsoSetup",
    "conic_solver",
    "parse_solver",
    "parse_check",
    "parse_eso",
    "parse_range",
]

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
    from ..conic_solvers import check_conic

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
