"""Gain margin, phase margin and crossover specs, from the crossings of every sampled loop.

The crossings of each member's loop ``P·C·H`` are found once for all these specs
(:func:`~._crossings.loop_crossings`, on the checker's grid plus, for a delayed loop, points
that resolve its phase), and each spec's excess is taken in its own unit and in dB.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..design import Design
from ..parallel import chunks
from ..plants import PlantSet
from ..problem import Problem
from ..specs import Spec
from ._crossings import LoopCrossings, loop_crossings
from ._response import loop_response, sensor_at
from ._result import SpecResult

MARGIN_BLOCK = 16
"""Loops refined together: a round evaluates the block on the union of its brackets' points."""
DELAY_PHASE_STEP = math.pi / 18
"""Largest phase step (10°) of a delay between the points of the phase-crossover grid."""


def _loop_block(design: Design, sample: PlantSet, idx: np.ndarray, sensor):
    """``evaluate(w)``: the loops ``P_i·C·H`` of the members ``idx`` at ``w``."""

    def evaluate(w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        P = sample.response(w, idx)
        lr = loop_response(design, P, w, sensor_at(sensor, w), sampled=sample.sampling is not None)
        H = sensor_at(sensor, w)
        with np.errstate(all="ignore"):
            return lr.C_total * P * (1.0 if H is None else H[None, :])

    return evaluate


def _margin_grid(omega: np.ndarray, L: np.ndarray, delay: float, floor: float) -> np.ndarray:
    """The checker's grid plus, for a delayed loop, points at most :data:`DELAY_PHASE_STEP` of
    delay phase apart wherever some loop of the block has ``|L| >= floor``, so that every
    phase crossover that matters lies in a bracket of its own."""
    if delay <= 0 or not math.isfinite(floor):
        return omega
    with np.errstate(invalid="ignore"):
        big = np.flatnonzero(np.any(np.abs(L) >= floor, axis=0))
    if not big.size:
        return omega
    top = omega[min(int(big[-1]) + 1, omega.size - 1)]
    step = DELAY_PHASE_STEP / delay
    n = int(min(math.ceil((top - omega[0]) / step) + 1, 400_000))
    return np.unique(np.concatenate([omega, np.linspace(omega[0], top, max(n, 2))]))


def _member_delays(sample: PlantSet, sensor) -> float:
    """The largest loop delay of the sample's members (s): plant delay plus the sensor's."""
    extra = float(sensor.rational()[2]) if sensor is not None else 0.0
    if not sample.has_rational_members:
        return extra
    return max((m.delay for m in sample.rational_models()), default=0.0) + extra


def _sample_crossings(
    problem: Problem, design: Design, sample: PlantSet, omega: np.ndarray, phase_floor: float
) -> list[LoopCrossings]:
    """:func:`loop_crossings` of every member of the checker's sample."""
    delay = _member_delays(sample, problem.sensor)
    out: list[LoopCrossings] = []
    for r in chunks(sample.size, MARGIN_BLOCK):
        idx = np.arange(r.start, r.stop)
        evaluate = _loop_block(design, sample, idx, problem.sensor)
        L = evaluate(omega)
        grid = _margin_grid(omega, L, delay, phase_floor)
        if grid.size != omega.size:
            L = evaluate(grid)
        out.extend(loop_crossings(evaluate, grid, L, phase_floor=phase_floor))
    return out


def margin_results(
    problem: Problem, design: Design, sample: PlantSet, omega: np.ndarray, specs: Sequence[Spec]
) -> dict[int, tuple[SpecResult, tuple]]:
    """The result and excess curve of every margin and crossover spec (by spec index).

    The crossings of every sampled loop are found once (:func:`loop_crossings`).  Phase
    crossovers are sought only with a gain margin spec; for a loop with a delay, whose phase
    turns without end, they are resolved wherever ``|L| >= 1/(10·g)`` for the largest
    required margin ``g`` (a crossover below that has ten times the margin asked for).
    """
    margin = [(j, s) for j, s in enumerate(specs) if s.is_margin]
    if not margin:
        return {}
    gms = [float(s.value) for _, s in margin if s.kind == "gain_margin" and s.value]
    delayed = _member_delays(sample, problem.sensor) > 0
    floor = (1.0 / (10.0 * max(gms)) if delayed else 0.0) if gms else math.inf
    cross = _sample_crossings(problem, design, sample, omega, floor)
    members = sample.member_keys
    out = {}
    for j, spec in margin:
        label = spec.name or f"{spec.kind}[{j}]"
        out[j] = _margin_result(spec, label, cross, sample, members, floor)
    return out


def _margin_result(
    spec: Spec,
    label: str,
    cross: list[LoopCrossings],
    sample: PlantSet,
    members: np.ndarray,
    floor: float,
) -> tuple[SpecResult, tuple]:
    """One margin or crossover spec over the sample: per member the excess in dB (and in the
    spec's unit), the worst member and the curve of excess at each member's crossing."""
    n = len(cross)
    ex_db = np.full(n, -math.inf)
    ex_nat = np.full(n, -math.inf)
    value = np.full(n, math.nan)
    at = np.full(n, math.nan)
    detail = [""] * n
    g_db = math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        if spec.kind == "gain_margin":
            assert spec.value is not None  # a margin spec has its value (the loader's check)
            g_db = 20 * math.log10(spec.value)
            for i, c in enumerate(cross):
                gm, w = c.gain_margin_db()
                value[i], at[i] = gm, w
                ex_db[i] = ex_nat[i] = g_db - gm
            unit = "dB"
        elif spec.kind == "phase_margin":
            assert spec.value is not None  # a margin spec has its value (the loader's check)
            for i, c in enumerate(cross):
                pm, w = c.phase_margin_deg()
                value[i], at[i] = pm, w
                ex_nat[i] = spec.value - pm
                ex_db[i] = 20 * math.log10(spec.value / pm) if pm > 0 else math.inf
            unit = "deg"
        else:
            unit = "rad/s"
            assert spec.crossover is not None  # a crossover spec has its bounds
            lower, upper = spec.crossover.for_members(members, n)
            for i, c in enumerate(cross):
                wl, wh = c.lowest_crossover(), c.highest_crossover()
                e_lo = 20 * math.log10(lower[i] / wl) if lower[i] > 0 else -math.inf
                has_hi = math.isfinite(upper[i])
                e_hi = 20 * math.log10(wh / upper[i]) if has_hi and wh > 0 else -math.inf
                if lower[i] > 0 and (not has_hi or e_lo >= e_hi):
                    ex_db[i], value[i], at[i] = e_lo, wl, wl
                    ex_nat[i] = lower[i] - wl if lower[i] > 0 else -math.inf
                    detail[i] = (
                        f"lowest gain crossover ω_c = {wl:.5g} rad/s (bound ≥ "
                        f"{lower[i]:g})"
                        + (
                            "; |L| <= 1 already at the lowest checked frequency"
                            if not c.above_at_start
                            else ""
                        )
                    )
                else:
                    ex_db[i], value[i], at[i] = e_hi, wh, wh
                    ex_nat[i] = wh - upper[i]
                    detail[i] = (
                        f"highest gain crossover ω_c = {wh:.5g} rad/s (bound ≤ "
                        f"{upper[i]:g})"
                        + (
                            "; |L| > 1 still at the highest checked frequency"
                            if c.above_at_end
                            else ""
                        )
                    )
    ex_db = np.where(np.isnan(ex_db), math.inf, ex_db)
    i = int(np.argmax(ex_db))
    c = cross[i]
    if spec.kind == "gain_margin":
        if math.isfinite(value[i]):
            k = int(np.argmin(np.abs(c.phase_omega - at[i])))
            side = " (a gain-reduction margin: |L| > 1 there)" if c.phase_gain[k] > 1 else ""
            note = (
                f"gain margin {10 ** (value[i] / 20):.5g} ({value[i]:.3f} dB) at ω = "
                f"{at[i]:.5g} rad/s{side}, bound {spec.value:g} ({g_db:.3f} dB): excess "
                f"{ex_nat[i]:+.3f} dB"
            )
        else:
            note = (
                "no phase crossover"
                + (f" with |L| ≥ {floor:.3g}" if floor > 0 else "")
                + " on the checked grid: gain margin "
                + (
                    f"above {-20 * math.log10(floor):.2f} dB (phase crossovers of the "
                    "delayed loop are resolved down to that |L|)"
                    if floor > 0
                    else "unbounded"
                )
            )
    elif spec.kind == "phase_margin":
        note = (
            f"phase margin {value[i]:.3f}° at ω_c = {at[i]:.5g} rad/s, bound "
            f"{spec.value:g}°: excess {ex_nat[i]:+.3f}° (the dB column is "
            f"20·log10({spec.value:g}/{value[i]:.3f}))"
            if math.isfinite(value[i])
            else "no gain crossover on the checked grid: phase margin unbounded"
        )
    else:
        note = (
            f"{detail[i]}: excess {ex_nat[i]:+.4g} rad/s (the dB column is the "
            "frequency ratio, 20·log10(bound/ω_c) or 20·log10(ω_c/bound))"
            if detail[i]
            else "no gain crossover bound applies"
        )
    result = SpecResult(
        spec.kind,
        label,
        float(ex_db[i]),
        float(at[i]) if math.isfinite(at[i]) else math.nan,
        sample.labels[i],
        i,
        note=note,
        value=float(value[i]),
        excess=float(ex_nat[i]),
        unit=unit,
    )
    keep = np.isfinite(at) & np.isfinite(ex_db)
    order = np.argsort(at[keep], kind="stable")
    curve = (at[keep][order], ex_db[keep][order])
    return result, curve
