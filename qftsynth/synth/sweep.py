"""``qftsynth synth --sweep SPEC=VALUES``: the certified trade-off front of one spec's bound.

One synthesis per bound value of the swept spec (every other spec and the objective as in the
problem); every point of the front is a design the checker certified.  For each point the
front records the *certified* value of the swept quantity and the peak noise-to-command gain
``max |C_total·S|`` (:func:`qftsynth.check.noise_to_command_peak`), so the figure shows what
each unit of the swept spec costs in noise amplification (issue 13: wind RMS ratio against
``max |C_total·S|`` on the GBT position loops).  A point where synthesis finds no design is
reported as such (not found is not infeasible: the front is the best *found*, an inner
approximation of the true one).

SPEC is a spec's name, its kind (when one spec has it) or its index in ``[[spec]]``; VALUES is
``lo:hi:n`` (n log-spaced values) or a comma-separated list.  The swept spec must have a
constant bound (``disturbance_rms``, or any upper-bound kind with a number as its bound).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..design import Design
from ..errors import InputError, NotFoundError, SolverError
from ..problem import Problem
from ..weights import Weight

__all__ = [
    "SweepPoint",
    "SweepResult",
    "parse_sweep",
    "swept_value",
    "run_sweep",
    "sweep_rows",
    "constant_bound",
]


@dataclass(frozen=True)
class SweepPoint:
    """One synthesis of the sweep: the bound, the verdict and, if certified, the design."""

    bound: float
    status: str
    design: Design | None = None
    value: float = math.nan  # certified value of the swept quantity
    peak_db: float = math.nan  # max |C_total·S| (dB)
    message: str = ""

    def to_json(self) -> dict:
        def num(x):
            return float(x) if math.isfinite(x) else None

        return {
            "bound": self.bound,
            "status": self.status,
            "value": num(self.value),
            "max_noise_to_command_db": num(self.peak_db),
            **({"message": self.message} if self.message else {}),
        }


@dataclass(frozen=True)
class SweepResult:
    """The sweep of one spec: its index and name, the points, and the marked designs."""

    problem: Problem
    spec_index: int
    points: tuple[SweepPoint, ...]
    marks: tuple[tuple[str, float, float], ...] = ()  # (name, value, peak dB)

    @property
    def spec_name(self) -> str:
        return self.problem.specs[self.spec_index].label

    def to_json(self) -> dict:
        return {
            "problem": self.problem.name,
            "spec": self.spec_name,
            "spec_index": self.spec_index,
            "points": [p.to_json() for p in self.points],
            "marks": [
                {"name": n, "value": v, "max_noise_to_command_db": d} for n, v, d in self.marks
            ],
        }


def constant_bound(problem: Problem, j: int) -> float:
    """The number bound of spec ``j`` (the swept one, which must have one)."""
    spec = problem.specs[j]
    b = spec.bound
    if (
        not isinstance(b, Weight)
        or getattr(b, "per_member", False)
        or not isinstance(b.value, float)
    ):
        raise InputError(
            f"the swept spec {spec.label!r} needs a constant (number) bound", key="sweep"
        )
    return float(b.value)


def parse_sweep(problem: Problem, text: str) -> tuple[int, list[float]]:
    """``SPEC=VALUES`` → (spec index, bound values); see the module docstring.

    Raises
    ------
    InputError
        Unknown spec, a spec without a constant bound, or malformed values.
    """
    if "=" not in text:
        raise InputError("expected SPEC=VALUES, e.g. disturbance_rms=0.05:0.5:6", key="sweep")
    name, _, values = text.rpartition("=")
    name = name.strip()
    idx = [j for j, s in enumerate(problem.specs) if s.name == name]
    if not idx:
        idx = [j for j, s in enumerate(problem.specs) if s.kind == name]
    if not idx and name.isdigit() and int(name) < len(problem.specs):
        idx = [int(name)]
    if len(idx) != 1:
        raise InputError(
            f"{name!r} names {'no' if not idx else 'more than one'} spec of "
            "[[spec]] (give its name, its kind or its index)",
            key="sweep",
        )
    j = idx[0]
    constant_bound(problem, j)
    try:
        if ":" in values:
            lo, hi, n = values.split(":")
            lo_f, hi_f, n_i = float(lo), float(hi), int(n)
            if not (0 < lo_f < hi_f and math.isfinite(hi_f) and 2 <= n_i <= 50):
                raise ValueError
            vals = list(np.geomspace(lo_f, hi_f, n_i))
        else:
            items = values.split(",")
            if any(not v.strip() for v in items):
                raise ValueError
            vals = [float(v) for v in items]
    except ValueError:
        raise InputError(
            f"values {values!r}: expected lo:hi:n (0 < lo < hi, 2 <= n <= 50) or "
            "a comma-separated list of positive numbers",
            key="sweep",
        ) from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise InputError("the bound values must be positive numbers", key="sweep")
    return j, [float(v) for v in vals]


def swept_value(problem: Problem, j: int, certificate) -> float:
    """The certified value of spec ``j``'s quantity: its bound times 10^(excess/20) (for
    ``disturbance_rms`` the largest RMS ratio over the plants)."""
    r = certificate.specs[j]
    b = constant_bound(problem, j)
    if not math.isfinite(r.worst_excess_db):
        return math.nan
    return b * 10 ** (r.worst_excess_db / 20)


def _with_bound(problem: Problem, j: int, value: float) -> Problem:
    specs = list(problem.specs)
    specs[j] = replace(specs[j], bound=Weight(float(value)))
    return replace(problem, specs=tuple(specs))


def run_sweep(
    problem: Problem,
    j: int,
    values: Sequence[float],
    *,
    seed: int | None = None,
    time_limit: float | None = None,
    marks: Sequence[Design] = (),
    executor=None,
) -> SweepResult:
    """One synthesis per bound value (ascending); the problem's own bound is always included.

    ``marks`` are designs (e.g. the hand design, a legacy controller) checked against the
    problem and placed on the same axes.
    """
    from ..check import check_design, noise_to_command_peak
    from ..progress import progress
    from .driver import run_synthesis

    own = constant_bound(problem, j)
    vals = sorted(set([float(v) for v in values] + [own]))
    points = []
    for v in progress(vals, total=len(vals), desc="sweep"):
        p = _with_bound(problem, j, v)
        try:
            res = run_synthesis(
                p,
                seed=seed,
                time_limit=time_limit,
                **({"executor": executor} if executor is not None else {}),
            )
        except (NotFoundError, SolverError) as err:
            points.append(SweepPoint(v, "not_found", message=str(err).splitlines()[0]))
            continue
        cert = res.certificate
        points.append(
            SweepPoint(
                v,
                res.design.status,
                res.design,
                swept_value(p, j, cert),
                noise_to_command_peak(p, res.design)[0],
            )
        )
    out_marks = []
    for d in marks:
        cert = check_design(problem, d)
        label = (d.name or "design") + ("" if cert.passed else " (fails the check)")
        out_marks.append(
            (label, swept_value(problem, j, cert), noise_to_command_peak(problem, d)[0])
        )
    return SweepResult(problem, j, tuple(points), tuple(out_marks))


def sweep_rows(res: SweepResult) -> tuple[list[str], list[list[str]]]:
    header = ["bound", "status", "certified value", "max |C_total·S| (dB)", "ω0", "design"]
    rows = []
    for i, p in enumerate(res.points):
        w0 = (
            f"{p.design.eso.omega0:.4g}"
            if p.design is not None and p.design.eso is not None
            else ""
        )
        rows.append(
            [
                f"{p.bound:.4g}",
                p.status.upper(),
                f"{p.value:.4g}" if math.isfinite(p.value) else "",
                f"{p.peak_db:.2f}" if math.isfinite(p.peak_db) else "",
                w0,
                f"design_{i}.json" if p.design is not None else p.message,
            ]
        )
    for name, v, d in res.marks:
        rows.append(["(mark)", name, f"{v:.4g}", f"{d:.2f}", "", ""])
    return header, rows
