"""Cascade problem files (``qftsynth-cascade/1``): an inner and an outer loop, designed in turn.

The two-loop system (inner plant ``P2``, inner controller ``C2``, outer plant ``P1`` from the
inner loop's output to the measured output, outer controller ``C1``)::

    r ─ F ─▶(+)─ C1 ─▶(+)─ C2 ─▶ P2 ──┬──▶ P1 ──┬──▶ y
            ▲−         ▲−              │ y2       │
            │          └──── H2 ◀──────┘          │
            └───────────── H1 ◀───────────────────┘

The inner loop is an ordinary problem on ``P2``.  Once ``C2`` is designed, the outer loop is an
ordinary problem on the equivalent plant

    P_eq = P1 · P2·C2 / (1 + P2·C2·H2),

written as the expression ``P1 * 1/(1/(P2*C2) + H2)``.  That form has no common factor to
cancel: with ``P2·C2 = N/D`` and ``H2 = h/g`` its rational part is ``P1 · N·g / (D·g + N·h)``,
so the outer loop's characteristic polynomial is the two-loop system's own and the outer
certificate's closed-loop poles are the poles of the complete system (see
:mod:`qftsynth.cascade.check`, which confirms them on a state-space interconnection).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..expr import parse_expression
from ..problem import FORMAT as PROBLEM_FORMAT
from ..problem import Problem, problem_from_dict, read_toml

__all__ = [
    "CASCADE_FORMAT",
    "CascadeProblem",
    "load_cascade",
    "cascade_from_dict",
    "is_cascade_file",
    "controller_expression",
    "paired_members",
]

CASCADE_FORMAT = "qftsynth-cascade/1"
_TOP_KEYS = {"format", "name", "description", "inner", "outer"}
# what a loop of a cascade cannot have: the inner loop's reference is the outer controller's
# output (no prefilter); ESO pipelines, sampled-data loops, measured data and disks are not
# composed into an equivalent plant
_NOT_IN_LOOP = {
    "format": "set once at the top of the cascade file",
    "name": "set once at the top of the cascade file (loops are NAME-inner and NAME-outer)",
    "eso": "an [eso] pipeline cannot be a loop of a cascade",
}
_NOT_IN_INNER = {
    "prefilter": "the inner loop's reference is the outer controller's output; "
    "a prefilter belongs in [outer]"
}


@dataclass(frozen=True)
class CascadeProblem:
    """An immutable, validated cascade: the inner problem and the outer loop's table.

    Attributes
    ----------
    name, description : str
    inner : Problem
        The inner loop on ``P2`` (``NAME-inner``).
    outer_preview : Problem
        The outer loop validated on its own plant ``P1`` (``NAME-outer``); synthesis designs
        the outer loop on :meth:`outer_problem` instead, the equivalent plant of a given ``C2``.
    path : Path or None
    """

    name: str
    description: str
    inner: Problem
    outer_preview: Problem
    path: Path | None = None
    raw: Mapping = field(default_factory=dict, repr=False, compare=False)
    base: Path = field(default=Path("."), repr=False, compare=False)

    def outer_problem(self, inner_num, inner_den) -> Problem:
        """The outer loop on the equivalent plant of the inner controller ``num/den``.

        Parameters
        ----------
        inner_num, inner_den : sequence of float
            The inner controller ``C2``, descending powers of ``s``.

        Returns
        -------
        Problem
            The validated outer problem.
        """
        c2 = controller_expression(inner_num, inner_den)
        data = _outer_dict(self.name, self.raw, c2)
        try:
            return problem_from_dict(data, base=self.base, path=self.path)
        except InputError as err:
            raise err.located(key_prefix="outer") from None

    def ideal_outer_problem(self) -> Problem:
        """The outer loop on the equivalent plant of an *ideal* inner loop (``C2 → ∞``):
        ``P_eq = P1/H2`` (``P1`` without an inner sensor).

        It is what the outer loop would see if the inner loop followed its reference
        exactly; cascade synthesis designs it first to learn what the outer loop needs from
        the inner one (its crossover and its HF gain).  The family is the outer loop's joint
        family, so outer bounds that use inner parameters stay meaningful; a parameter of the
        inner plant that ``P1/H2`` does not contain enters as the exact factor ``(1 + 0*k)``.

        Returns
        -------
        Problem
            The validated outer problem on ``P1/H2``.
        """
        data = _outer_dict(self.name, self.raw, None)
        try:
            return problem_from_dict(data, base=self.base, path=self.path)
        except InputError as err:
            raise err.located(key_prefix="outer") from None

    def inner_problem_with(self, extra_specs: list[dict]) -> Problem:
        """The inner problem with ``extra_specs`` (spec tables, as in a file) added: how
        cascade synthesis asks the inner loop for more room for the outer loop.

        Parameters
        ----------
        extra_specs : list of dict
            ``[[spec]]`` tables.

        Returns
        -------
        Problem
            The validated inner problem.
        """
        table = dict(self.raw["inner"])
        table["spec"] = [*table.get("spec", []), *extra_specs]
        return _loop_problem(self.name, "inner", table, self.base, self.path)


def controller_expression(num, den) -> str:
    """A rational function as an expression string with every coefficient exact (``repr``)."""

    def poly(c) -> str:
        c = [float(x) for x in c]
        n = len(c) - 1
        return " + ".join(f"({x!r})*s^{n - i}" if n - i else f"({x!r})" for i, x in enumerate(c))

    return f"({poly(num)})/({poly(den)})"


def is_cascade_file(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file declaring a cascade format (``qftsynth-cascade/…``);
    an unreadable file is not: :func:`qftsynth.problem.load_problem` then says why.

    Parameters
    ----------
    path : str or Path
        A problem file.

    Returns
    -------
    bool
        True when its ``format`` key starts with ``qftsynth-cascade/``.
    """
    try:
        fmt = read_toml(path).get("format")
    except InputError:
        return False
    # another version of the cascade format is a cascade file too: its loader names the format
    return isinstance(fmt, str) and fmt.startswith("qftsynth-cascade/")


def load_cascade(path: str | Path) -> CascadeProblem:
    """Read and validate a cascade file; errors are ``FILE: key: reason`` (exit 2).

    Parameters
    ----------
    path : str or Path
        A cascade problem file (``qftsynth-cascade/1``: an ``[inner]`` and an ``[outer]``
        table); relative data paths in it are read from its folder.

    Returns
    -------
    CascadeProblem
        The validated inner and outer problems and the connection of the two loops.

    Raises
    ------
    InputError
        ``FILE: key: reason`` for a bad file.
    """
    path = Path(path)
    data = read_toml(path)
    try:
        return cascade_from_dict(data, base=path.parent, path=path)
    except InputError as err:
        raise err.located(file=str(path)) from None


def cascade_from_dict(
    data: Mapping, *, base: Path | None = None, path: Path | None = None
) -> CascadeProblem:
    """Validate a cascade given as a mapping (the parsed TOML) and build it.

    Everything is validated before any design work: both loops as problems, and the outer
    loop once more on its equivalent plant (with a unit inner controller standing in for
    ``C2``), so that a clash between the two loops' parameters is reported up front.
    """
    base = base or Path(".")
    if not isinstance(data, Mapping):
        raise InputError("a cascade file must be a TOML document")
    if data.get("format") != CASCADE_FORMAT:
        raise InputError(
            f"unsupported format {data.get('format')!r}; expected {CASCADE_FORMAT!r}", key="format"
        )
    for k in data:
        if k not in _TOP_KEYS:
            raise InputError(f"unknown key (expected one of {', '.join(sorted(_TOP_KEYS))})", key=k)
    for k in ("name", "inner", "outer"):
        if k not in data:
            raise InputError("missing required key", key=k)
    name = data["name"]
    if not isinstance(name, str):
        raise InputError("must be a string", key="name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError("must be a string", key="description")
    for loop in ("inner", "outer"):
        if not isinstance(data[loop], Mapping):
            raise InputError(
                "must be a table (a problem's keys: plant, frequencies, spec, controller, ...)",
                key=loop,
            )
        refused = {**_NOT_IN_LOOP, **(_NOT_IN_INNER if loop == "inner" else {})}
        for k, why in refused.items():
            if k in data[loop]:
                raise InputError(f"not allowed in a cascade loop: {why}", key=f"{loop}.{k}")
        ctrl = data[loop].get("controller")
        if isinstance(ctrl, Mapping) and ("dt" in ctrl or "compute_delay" in ctrl):
            raise InputError(
                "sampled-data loops are not supported in a cascade", key=f"{loop}.controller.dt"
            )
        plant = data[loop].get("plant")
        if isinstance(plant, Mapping):
            for k in ("frd", "uncertainty"):
                if k in plant:
                    raise InputError(
                        "a cascade composes rational plants; measured data and "
                        "disks are not supported in its loops",
                        key=f"{loop}.plant.{k}",
                    )
    inner = _loop_problem(name, "inner", data["inner"], base, path)
    # the outer loop on its own plant P1; its bounds may use parameters of either loop, so
    # bounds of parameters are checked on the equivalent plant below, not here
    outer_preview = _loop_problem(
        name, "outer", _without_parameter_bounds(data["outer"]), base, path
    )
    for loop, prob in (("inner", inner), ("outer", outer_preview)):
        if prob.order_search is not None:
            raise InputError(
                'structure = "auto" is not supported in a cascade loop; state the structure',
                key=f"{loop}.controller.structure",
            )
    if _plant_has_delay(data["inner"]["plant"]):
        raise InputError(
            "the inner plant has a delay: its closed loop is not rational, so "
            "the equivalent plant cannot be formed; only the outer plant may "
            "have a delay",
            key="inner.plant",
        )
    if inner.sensor is not None and inner.sensor.has_delay:
        raise InputError(
            "the inner sensor has a delay: the inner closed loop is not "
            "rational, so the equivalent plant cannot be formed",
            key="inner.sensor.expr",
        )
    cascade = CascadeProblem(
        name=name,
        description=description,
        inner=inner,
        outer_preview=outer_preview,
        path=path,
        raw=data,
        base=base,
    )
    cascade.outer_problem([1.0], [1.0])
    return cascade


def _loop_problem(name: str, loop: str, table: Mapping, base: Path, path: Path | None) -> Problem:
    data = {"format": PROBLEM_FORMAT, "name": f"{name}-{loop}", **table}
    try:
        return problem_from_dict(data, base=base, path=path)
    except InputError as err:
        raise err.located(key_prefix=loop) from None


def _without_parameter_bounds(table: Mapping) -> dict:
    """The loop table with every bound that is an expression of parameters replaced by 1."""
    specs = table.get("spec")
    if not isinstance(specs, list):
        return dict(table)

    def plain(v: object) -> object:
        if isinstance(v, str):
            try:
                if parse_expression(v).parameters:
                    return 1.0
            except InputError:
                pass  # reported with its key on the equivalent plant
        return v

    out = []
    for sp in specs:
        if isinstance(sp, Mapping):
            sp = {k: (plain(v) if k in ("bound", "disturbance") else v) for k, v in sp.items()}
        out.append(sp)
    return {**table, "spec": out}


def _plant_has_delay(plant: Mapping) -> bool:
    texts = [plant["expr"]] if "expr" in plant else list(plant.get("models", []))
    return any(parse_expression(t).has_delay for t in texts if isinstance(t, str))


def _inner_closed_loop(p2: str, c2: str | None, h2: str | None) -> str:
    """``P2·C2/(1 + P2·C2·H2)`` written so that no common factor appears (module docstring);
    with ``c2`` None the ideal inner loop's limit ``1/H2`` (``C2 → ∞``), with every
    parameter of ``P2`` kept as the exact factor ``(1 + 0*(…))``."""
    h = f"({h2})" if h2 is not None else "1"
    if c2 is None:
        names = sorted(parse_expression(p2).parameters)
        keep = f"*(1 + 0*({' + '.join(names)}))" if names else ""
        return f"(1/{h}{keep})"
    return f"(1/(1/(({p2})*({c2})) + {h}))"


def _outer_dict(name: str, data: Mapping, c2: str | None) -> dict:
    """The outer loop's problem mapping with its plant replaced by the equivalent plant (of
    the ideal inner loop when ``c2`` is None)."""
    inner, outer = data["inner"], dict(data["outer"])
    ip, op = inner["plant"], outer["plant"]
    h2 = inner.get("sensor", {}).get("expr") if isinstance(inner.get("sensor"), Mapping) else None

    def eq(p1: str, p2: str) -> str:
        return f"({p1})*{_inner_closed_loop(p2, c2, h2)}"

    if "expr" in ip and "expr" in op:
        plant = _joined_families(ip, op, eq(op["expr"], ip["expr"]))
    else:
        plant = _paired_models(ip, op, eq)
    return {"format": PROBLEM_FORMAT, "name": f"{name}-outer", **outer, "plant": plant}


def _joined_families(ip: Mapping, op: Mapping, expr: str) -> dict:
    """Two parametric families share parameters by name: one box over their union."""
    params = dict(ip.get("params", {}))
    for k, v in op.get("params", {}).items():
        if k in params and not _same_value(params[k], v):
            raise InputError(
                f"parameter {k} is {params[k]!r} in inner.plant.params and "
                f"{v!r} here; a parameter shared by both loops must be given "
                "the same value or interval",
                key=f"outer.plant.params.{k}",
            )
        params[k] = v
    nominal = {**ip.get("nominal", {}), **op.get("nominal", {})}
    plant = {k: v for k, v in op.items() if k not in ("expr", "params", "nominal")}
    plant.update(expr=expr, params=params)
    if nominal:
        plant["nominal"] = nominal
    return plant


def _paired_models(ip: Mapping, op: Mapping, eq) -> dict:
    """Model lists pair member by member; a fixed expression pairs with every member."""

    def members(p: Mapping, loop: str) -> list[str] | None:
        if "models" in p:
            return list(p["models"])
        if p.get("params"):
            raise InputError(
                "a parametric family cannot be paired with a model list; write "
                "both loops as families or both as model lists",
                key=f"{loop}.plant.params",
            )
        return None

    mi, mo = members(ip, "inner"), members(op, "outer")
    if mi is not None and mo is not None and len(mi) != len(mo):
        raise InputError(
            f"{len(mo)} outer models against {len(mi)} inner models; model "
            "lists pair member by member",
            key="outer.plant.models",
        )
    p1, p2 = paired_members(ip, op)
    src = op if mo is not None else ip
    plant: dict = {"models": [eq(a, b) for a, b in zip(p1, p2, strict=True)]}
    for k in ("names", "nominal"):
        if k in src:
            plant[k] = src[k]
    return plant


def paired_members(ip: Mapping, op: Mapping) -> tuple[list[str], list[str]]:
    """The outer (P1) and inner (P2) expressions of the members of a model-list cascade, in
    pairs: lists member by member, a fixed expression repeated for every member."""
    mi = list(ip["models"]) if "models" in ip else None
    mo = list(op["models"]) if "models" in op else None
    n = len(mo if mo is not None else mi)  # type: ignore[arg-type]
    return (mo if mo is not None else [op["expr"]] * n, mi if mi is not None else [ip["expr"]] * n)


def _same_value(a: object, b: object) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))
    except (TypeError, ValueError):
        return False
