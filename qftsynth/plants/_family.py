"""Parametric families: the box of interval parameters, its sample (the grid with every
vertex, the nominal, a seeded random fill), the test that a family is defined over its box,
and the members' models, responses and parameter records."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .._validate import finite_number, unused_name_hint
from ..errors import InputError
from ..expr import Expression
from ._model import (
    RationalModel,
    born_sampled,
    discrete_sample_time,
    expression_model,
    member_model,
    plant_expression,
)

# the public limits (documented where qftsynth.plants binds them again)
MAX_MEMBERS = 200_000  # largest parameter grid accepted (members)
DEFAULT_SAMPLES = 10  # per-axis count an expression family is checked with
DESIGN_BUDGET = 300  # most members of the default design grid (beyond the vertices)

FAMILY_SAMPLES = 5
"""Per-axis count of a callable family without ``samples`` (:meth:`PlantSet.from_family`): the
top of its default design grid and what its checker sample derives from."""

Interval = tuple[float, float]

#: up to this many interval parameters every vertex of the box is tested by
#: :func:`check_box_defined` (2**8 = 256 expressions), beyond it each end alone
VERTEX_TEST_PARAMETERS = 8

#: points of the s-plane (off the imaginary axis, no round values) where
#: :func:`check_box_defined` evaluates the expression
_DEFINED_TEST_POINTS = np.array([0.3177 + 0.7411j, -0.0519 + 2.913j, 1.709 + 0.0533j])


# -- the two kinds of family -----------------------------------------------------------------


def expression_source(
    expr: str | Expression,
    params: Mapping[str, Any],
    nominal: Mapping[str, float] | None,
    *,
    samples: int | None,
    random: int,
    seed: int,
    dt: float | None,
) -> tuple[list[str], dict]:
    """Labels and source of an expression family
    (:meth:`~qftsynth.plants.PlantSet.from_expression`): its parameters split and validated,
    the family checked to be defined over its box, and the box sampled."""
    dt = discrete_sample_time(dt)
    e = plant_expression(expr, dt, "expr") if dt is not None or isinstance(expr, str) else expr
    if isinstance(e, Expression) and e.variable == "z" and dt is None:
        raise InputError(
            "is an expression in z: a plant given in z needs its sample time dt", key="expr"
        )
    fixed, intervals = split_params(e, params)
    if samples is not None and samples < 2 and intervals:
        raise InputError("samples must be >= 2 so that every vertex is included", key="samples")
    nom = nominal_point(fixed, intervals, nominal)
    check_box_defined(e, fixed, intervals, nom)
    per, basis = design_samples(intervals, samples, DEFAULT_SAMPLES)
    names, pts = box_points(intervals, nom, per, random, seed)
    # ``samples`` of the source is the per-axis count the checker's resample derives from,
    # which is not the design grid's when the default chose a coarser one
    source = {
        "expr": e,
        "fixed": fixed,
        "intervals": intervals,
        "names": names,
        "points": pts,
        "nominal": nom,
        "samples": basis,
        # kept so that the w-plane family of a sampled-data problem has the same members
        "random": int(random),
        "seed": int(seed),
    }
    if dt is not None:
        source.update(born_sampled(dt))
    return [point_label(names, row) for row in pts], source


def function_source(
    family: Callable[..., object],
    params: Mapping[str, Any],
    nominal: Mapping[str, float] | None,
    *,
    samples: int | None,
    random: int,
    seed: int,
) -> tuple[list[str], dict]:
    """Labels and source of a family given as a function
    (:meth:`~qftsynth.plants.PlantSet.from_family`): the box sampled as an expression's is,
    the function called at every point.  The source keeps the function and its box, for the
    checker's sample."""
    if not callable(family):
        raise InputError(f"must be callable, got {type(family).__name__}", key="family")
    if not params:
        raise InputError("a family needs at least one parameter", key="params")
    # names sorted as an expression's parameters are: the same family written either way
    # gets the same members in the same order
    fixed, intervals = split_named(sorted(params), params)
    if samples is not None and samples < 2 and intervals:
        raise InputError("samples must be >= 2 so that every vertex is included", key="samples")
    nom = nominal_point(fixed, intervals, nominal)
    per, basis = design_samples(intervals, samples, FAMILY_SAMPLES)
    names, pts = box_points(intervals, nom, per, random, seed)
    rationals, labels = call_family(family, fixed, names, pts)
    return labels, {
        "rationals": rationals,
        "exprs": [None] * len(rationals),
        "family": (family, fixed, intervals, nom, basis),
    }


# -- the sample of a box ------------------------------------------------------------------


def default_axis_samples(
    n_free: int, *, top: int = DEFAULT_SAMPLES, budget: int = DESIGN_BUDGET
) -> int:
    """Per-axis grid points of the default design sample over ``n_free`` interval parameters.

    The largest count ``p <= top`` whose full grid ``p**n_free`` has at most ``budget``
    members, but never below 2: every vertex of the box is always a design plant, even when
    the vertices alone exceed the budget (``2**n_free``).

    Parameters
    ----------
    n_free : int
        Interval parameters with ``lo < hi`` (fixed or degenerate ones add no axis).
    top : int
        The count used while the budget allows it (the default of one or two parameters).
    budget : int
        Most grid members wanted.

    Returns
    -------
    int
        E.g. with the defaults: 10 for one or two parameters, 6 for three, 4 for four, 3 for
        five and 2 (the vertices) from six on.

    Examples
    --------
    >>> [default_axis_samples(n) for n in range(1, 9)]
    [10, 10, 6, 4, 3, 2, 2, 2]
    """
    per = max(2, int(top))
    # a grid of p points per axis has p**n members: step down until it fits, vertices last
    while per > 2 and per**n_free > budget:
        per -= 1
    return per


def free_axes(intervals: Mapping[str, Interval]) -> int:
    """Number of interval parameters with ``lo < hi`` (the axes of the box)."""
    return sum(1 for lo, hi in intervals.values() if lo < hi)


def design_samples(
    intervals: Mapping[str, Interval], samples: int | None, top: int
) -> tuple[int, int]:
    """``(design, basis)`` per-axis counts: the design grid's and the one the checker's
    resample derives from.  An explicit ``samples`` is both; without one the design grid is
    :func:`default_axis_samples` and the checker keeps ``top``, today's default."""
    if samples is not None:
        return int(samples), int(samples)
    n_free = free_axes(intervals)
    if 2**n_free > MAX_MEMBERS:
        raise InputError(
            f"{n_free} interval parameters have {2**n_free} vertices "
            f"(limit {MAX_MEMBERS}); fix some parameters",
            key="params",
        )
    return default_axis_samples(n_free, top=top), int(top)


def checker_axis_samples(n_free: int, samples: int | None, basis: int, limit: int) -> int:
    """Per-axis count of the checker's sample: ``samples`` if given, else at least 5 and the
    design's ``basis``, lowered (not below 2) until the grid has at most ``limit`` members."""
    per = samples or max(5, basis)
    while per > 2 and per**n_free > limit:
        per -= 1
    return per


def box_points(
    intervals: Mapping[str, Interval],
    nom: Mapping[str, float],
    samples: int,
    random: int,
    seed: int,
) -> tuple[list[str], np.ndarray]:
    """Sample points of a parameter box: the nominal first, then the grid of ``samples`` points
    per interval (every vertex among them), then ``random`` seeded points."""
    names = list(intervals)
    n_grid = int(np.prod([samples if lo < hi else 1 for lo, hi in intervals.values()]))
    if n_grid > MAX_MEMBERS:
        raise InputError(
            f"samples={samples} over {len(names)} interval parameters gives "
            f"{n_grid} members (limit {MAX_MEMBERS}); lower samples",
            key="samples",
        )
    grids = [
        np.linspace(lo, hi, samples) if lo < hi else np.array([lo]) for lo, hi in intervals.values()
    ]
    pts = (
        np.array(list(itertools.product(*grids)), dtype=float).reshape(-1, len(names))
        if names
        else np.zeros((1, 0))
    )
    if random and names:
        rng = np.random.default_rng(seed)
        lo = np.array([intervals[n][0] for n in names])
        hi = np.array([intervals[n][1] for n in names])
        u = rng.random((int(random), len(names)))
        # every other member has some coordinates on the box's faces: edges and faces of
        # the template, where its boundary lies, get samples too
        # (docs/architecture.md#known-pitfalls)
        snap = (rng.random(u.shape) < 0.5) & (np.arange(int(random)) % 2 == 1)[:, None]
        u = np.where(snap, np.round(rng.random(u.shape)), u)
        pts = np.vstack([pts, lo + (hi - lo) * u])
    nom_row = np.array([[nom[n] for n in names]], dtype=float).reshape(1, len(names))
    pts = np.vstack([nom_row, pts])
    return names, pts


def first_occurrences(pts: np.ndarray) -> np.ndarray:
    """Indices, increasing, of the rows of a sample's parameter points that repeat no earlier
    row.  The nominal is prepended to a grid that holds it when it is a vertex (the default,
    the lower corner), a fixed plant's "grid" is the nominal itself, and a random point
    snapped to every face is a vertex: a count of the members checked must not count those
    twice."""
    if pts.shape[1] == 0:
        return np.arange(min(1, pts.shape[0]))
    _, first = np.unique(pts, axis=0, return_index=True)
    return np.sort(first)


def point_label(names: Sequence[str], row: np.ndarray) -> str:
    """A member's label: its interval parameters' values (``"nominal"`` when it has none)."""
    return ", ".join(f"{n}={v:.6g}" for n, v in zip(names, row, strict=True)) or "nominal"


# -- the parameters and the box -----------------------------------------------------------


def split_params(e: Expression, params: Mapping[str, object]) -> tuple[dict, dict]:
    """Fixed values and intervals of an expression's parameters, validated: every parameter
    of ``e`` has one, and ``params`` names no other."""
    unknown = set(params) - set(e.parameters)
    if unknown:
        first = sorted(unknown)[0]
        has = (
            f"its parameters: {', '.join(e.parameters)}" if e.parameters else "it has no parameters"
        )
        raise InputError(
            f"parameter {first!r} does not appear in the expression ({has})"
            f"{unused_name_hint(first, e.parameters, params)}",
            key=f"params.{first}",
        )
    return split_named(e.parameters, params)


def split_named(parameters: Sequence[str], params: Mapping[str, object]) -> tuple[dict, dict]:
    """Fixed values and intervals of the named parameters, validated."""
    fixed: dict[str, float] = {}
    intervals: dict[str, Interval] = {}
    for name in parameters:
        if name not in params:
            raise InputError(
                f"parameter {name!r} of the expression has no value or interval",
                key=f"params.{name}",
            )
        v = params[name]
        key = f"params.{name}"
        if isinstance(v, bool):
            raise InputError("must be a number or [lo, hi]", key=key)
        if isinstance(v, (int, float, np.floating, np.integer)):
            fv = finite_number(float(v) if isinstance(v, (np.floating, np.integer)) else v)
            if fv is None:
                raise InputError(f"value {fv} is not finite", key=key)
            fixed[name] = fv
            continue
        if (
            not isinstance(v, (list, tuple))
            or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        ):
            raise InputError("must be a number or an interval [lo, hi] of two numbers", key=key)
        lo, hi = finite_number(v[0]), finite_number(v[1])
        if lo is None or hi is None:
            raise InputError(f"interval [{v[0]}, {v[1]}] is not finite", key=key)
        if lo > hi:
            raise InputError(f"interval [{lo:g}, {hi:g}] has lo > hi", key=key)
        intervals[name] = (lo, hi)
    return fixed, intervals


def nominal_point(fixed: dict, intervals: dict, nominal: Mapping[str, float] | None) -> dict:
    """The nominal values of the interval parameters, validated: the given ones, the lower
    end of the interval for the others."""
    nom = {n: lo for n, (lo, _) in intervals.items()}
    if nominal:
        for n, v in nominal.items():
            if n in fixed:
                if float(v) != fixed[n]:
                    raise InputError(
                        f"nominal {n} = {v} differs from its fixed value", key=f"nominal.{n}"
                    )
                continue
            if n not in intervals:
                raise InputError(f"{n!r} is not an interval parameter", key=f"nominal.{n}")
            if finite_number(v) is None:
                raise InputError("must be a finite number", key=f"nominal.{n}")
            lo, hi = intervals[n]
            if not lo <= v <= hi:
                raise InputError(
                    f"nominal {v:g} outside the interval [{lo:g}, {hi:g}]", key=f"nominal.{n}"
                )
            nom[n] = float(v)
    return nom


def check_box_defined(
    e: Expression,
    fixed: Mapping[str, float],
    intervals: Mapping[str, Interval],
    nom: Mapping[str, float],
) -> None:
    """Refuse a family that is undefined at its nominal, at an interval's end or middle (the
    others at their nominal) or at a vertex of the box: ``s/c`` with ``c = [0, 60]`` has no
    member at ``c = 0``, and the design grid, which contains every vertex, would carry it into
    the rows.

    Raises
    ------
    InputError
        Keyed ``params.NAME`` of the first interval parameter that, moved elsewhere in its
        interval, makes the point defined (``params`` when no single one does).
    """
    base = {**fixed, **nom}
    points = [base]
    for name, (lo, hi) in intervals.items():
        points += [{**base, name: v} for v in (lo, hi, 0.5 * (lo + hi)) if lo < hi]
    free = [n for n, (lo, hi) in intervals.items() if lo < hi]
    if 1 < len(free) <= VERTEX_TEST_PARAMETERS:
        points += [
            {**base, **dict(zip(free, corner, strict=True))}
            for corner in itertools.product(*[intervals[n] for n in free])
        ]
    for env in points:
        if _defined(e, env):
            continue
        cause = next(
            (
                n
                for n in free
                if any(
                    _defined(e, {**env, n: v})
                    for v in (*intervals[n], 0.5 * sum(intervals[n]), nom[n])
                    if v != env[n]
                )
            ),
            None,
        )
        at = ", ".join(f"{n} = {env[n]:g}" for n in intervals) or ", ".join(
            f"{n} = {v:g}" for n, v in fixed.items()
        )
        where = f" at {at}" if at else ""
        hint = "; keep the intervals away from that value" if intervals else ""
        raise InputError(
            f"the plant is undefined{where} (a division by zero or a vanishing denominator){hint}",
            key=f"params.{cause}" if cause else "params" if base else "expr",
        )


def _defined(e: Expression, env: Mapping[str, float]) -> bool:
    """Whether the expression has finite coefficients, a nonzero denominator and a value at
    ``env``.  The coefficients can cancel a division by zero (``1/(s/c + 1)`` at c = 0 gives
    0/s); the expression's own value cannot: nan at every point.  A pole that happens to sit
    on one test point leaves the others finite."""
    try:
        with np.errstate(all="ignore"):
            num, den, _ = e.rational(env)
            values = e.evaluate(_DEFINED_TEST_POINTS, env)
    except InputError:
        return False
    return bool(
        np.all(np.isfinite(num))
        and np.all(np.isfinite(den))
        and np.any(den != 0)
        and np.any(np.isfinite(values))
    )


# -- the members of an expression family (its source: expr, fixed, names, points, nominal) ---


def point_env(src: Mapping, row: np.ndarray) -> dict[str, float]:
    """Parameter values of one member of a parametric source: its fixed values and a row of
    its sampled points."""
    env = dict(src["fixed"])
    env.update(zip(src["names"], row.tolist(), strict=True))
    return env


def member_coefficients(
    src: Mapping, points: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(num, den, delay) of the members at ``points`` (rows over ``src["names"]``), computed
    together (:meth:`Expression.rational_many`: thousands of checker members in one pass)."""
    params: dict[str, object] = dict(src["fixed"])
    params.update({n: points[:, j] for j, n in enumerate(src["names"])})
    return src["expr"].rational_many(params, points.shape[0])


def family_response(src: Mapping, w: np.ndarray, sel: slice | np.ndarray) -> np.ndarray:
    """Responses ``(n_selected, n_freq)`` of the members ``sel`` at ``s = j*w``, from the
    expression evaluated on every member at once."""
    pts = src["points"][sel]
    env = dict(src["fixed"])
    for j, n in enumerate(src["names"]):
        env[n] = pts[:, j : j + 1]
    out = src["expr"].frequency_response(w, env)
    return np.broadcast_to(out, (pts.shape[0], w.size)).copy()


def family_models(src: Mapping) -> list[RationalModel]:
    """The rational model of every member (a state space for high-order ones)."""
    points = src["points"]
    return [
        expression_model(src["expr"], point_env(src, row), src.get("discrete_dt"), coefficients)
        for row, coefficients in zip(points, member_coefficients(src, points), strict=True)
    ]


def coefficient_models(src: Mapping, idx: Sequence[int]) -> list[RationalModel]:
    """Coefficient-only rational models of the members ``idx``."""
    points = src["points"][np.asarray(idx, dtype=int)]
    return [
        RationalModel(num, den, delay, dt=src.get("discrete_dt"))
        for num, den, delay in member_coefficients(src, points)
    ]


def family_nominal_model(src: Mapping) -> RationalModel:
    """Coefficient-only rational model of the nominal member."""
    env = dict(src["fixed"])
    env.update(src["nominal"])
    return RationalModel(*src["expr"].rational(env))


def parameter_records(src: Mapping) -> np.ndarray:
    """The members' parameter values as a structured array: one float field per parameter
    (interval, then fixed), one record per member."""
    names = list(src["names"])
    fixed = {k: float(v) for k, v in src["fixed"].items() if k not in names}
    pts = np.asarray(src["points"], dtype=float)
    if pts.ndim != 2:  # reshape(-1, 0) is ambiguous: a fixed plant has no columns
        pts = pts.reshape(-1, len(names))
    keys = np.zeros(pts.shape[0], dtype=[(n, "f8") for n in names + list(fixed)])
    for j, n in enumerate(names):
        keys[n] = pts[:, j]
    for n, v in fixed.items():
        keys[n] = v
    return keys


# -- a family given as a function -----------------------------------------------------------


def call_family(
    family: Callable[..., object], fixed: Mapping[str, float], names: list[str], pts: np.ndarray
) -> tuple[list[RationalModel], list[str]]:
    """The model and the label of every point of a family given as a function.

    Raises
    ------
    InputError
        Keyed ``family`` when the function raises, ``family(LABEL)`` when it returns what is
        not a model.
    """
    rationals: list[RationalModel] = []
    labels: list[str] = []
    for row in pts:
        values = {**fixed, **dict(zip(names, row.tolist(), strict=True))}
        label = point_label(names, row)
        try:
            model = family(**values)
        except Exception as exc:  # a user function: report where it failed, not a trace
            raise InputError(
                f"the family raised {type(exc).__name__}: {exc} at {label}", key="family"
            ) from exc
        try:
            rationals.append(member_model(model))
        except InputError as err:
            raise err.located(key_prefix=f"family({label})") from None
        labels.append(label)
    return rationals, labels
