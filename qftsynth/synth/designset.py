"""The design set: the finite constraint set of the exchange, frequencies × design plants.

:class:`DesignSet` holds the problem's design plants plus the checker-sample members the
exchange added, their responses on the constraint frequencies, and the stability oracle of
their loops (:mod:`.oracle`); :func:`initial_frequencies` is its first grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..plants import PlantSet
from ..problem import Problem
from .oracle import MeasuredStability, StabilityOracle, loop_models, stability_models

__all__ = ["DesignSet", "initial_frequencies", "plant_representatives", "distinct_plants"]


@dataclass
class DesignSet:
    """The current finite constraint set: frequencies × plants (templates) and stability models.

    Plants are the problem's design sample plus members of the checker's sample added by the
    exchange (``extra``); frequencies are the initial grid plus added ones.
    """

    problem: Problem
    omega: np.ndarray
    #: the checker's plant sample, which the ``extra`` indices are of (None: no extra)
    sample: PlantSet | None = None
    extra: list = field(default_factory=list)
    P: np.ndarray = field(init=False)
    #: outline of the design sample's template per frequency (:func:`design_outline`)
    outline_cache: dict = field(default_factory=dict, repr=False)
    oracle: StabilityOracle | MeasuredStability = field(init=False)

    def __post_init__(self):
        self.oracle = StabilityOracle(
            loop_models(self.problem, stability_models(self.problem.plant))
        )
        if self.problem.plant.kind == "frd":
            fr = self.problem.plant.frequency_range
            measured = self.problem.plant.measured_frequencies
            assert fr is not None and measured is not None  # a measured plant has both
            c, (lo, hi) = self.problem.check, fr
            w = np.logspace(
                math.log10(max(c.omega_min, lo)), math.log10(min(c.omega_max, hi)), c.points
            )
            # the measured points are on the oracle's grid, as on the checker's: the count is
            # decided there only where the data fix the winding
            # (check._nyquist._measured_phase_step)
            w = np.unique(np.concatenate([w, measured[(measured >= w[0]) & (measured <= w[-1])]]))
            self.oracle = MeasuredStability(
                self.oracle,
                self.problem.plant.response(w),
                w,
                self.problem.sensor_response(w),
                measured,
            )
        self.P = self.responses(self.omega)

    def responses(self, omega: np.ndarray) -> np.ndarray:
        """Frequency responses of every design plant on ``omega`` (rows as in ``P``)."""
        P = self.problem.plant.response(omega)
        if self.extra:
            P = np.vstack([P, self._checker_sample().response(omega, np.array(self.extra))])
        return P

    @property
    def members(self) -> np.ndarray:
        """The model of every row of ``P`` (for per-member bounds)."""
        idx = self.problem.plant.member_keys
        if self.extra:
            idx = np.concatenate([idx, self._checker_sample().member_keys[np.array(self.extra)]])
        return idx

    def _checker_sample(self) -> PlantSet:
        # the extra plants are members of the checker's sample: a set with some has one
        assert self.sample is not None
        return self.sample

    @property
    def n_plants(self) -> int:
        return int(self.P.shape[0])

    def add(self, freqs: np.ndarray, plants: Sequence[int]) -> bool:
        """Add frequencies (for all plants) and checker-sample plants; True if anything new."""
        new_w = np.unique(np.concatenate([self.omega, np.asarray(freqs, dtype=float)]))
        idx = [int(i) for i in plants if int(i) not in self.extra]
        changed = new_w.size > self.omega.size or bool(idx)
        if idx:
            self.extra.extend(idx)
            if self._checker_sample().has_rational_members:
                self.oracle = self.oracle.add(
                    loop_models(self.problem, self._checker_sample().member_rationals(idx))
                )
        self.omega = new_w
        self.P = self.responses(new_w)
        return changed


def initial_frequencies(problem: Problem, per_decade: int = 8, above: float = 100.0) -> np.ndarray:
    """Design frequencies plus a log grid over the checked range and ``above`` times beyond.

    The |T| bound holds at every frequency: sampling past the checked range keeps a high-gain
    iterate from moving its crossover where no constraint sees it (the checker would then
    find the family unstable and cost an exchange round).  Measured plants have responses
    only where they were measured, so the grid stops at the data's edge.  The finite ends of
    every spec's band are in the grid too: a spec often peaks there, and the checker looks
    there (each found only by the checker cost an exchange round).
    """
    lo, hi = problem.check.omega_min, problem.check.omega_max * above
    measured = problem.plant.frequency_range
    if measured is not None:
        lo, hi = max(lo, measured[0]), min(hi, measured[1])
    n = max(8, int(math.ceil(per_decade * math.log10(hi / lo))) + 1)
    grid = np.logspace(math.log10(lo), math.log10(hi), n)
    bands = [b for b in (getattr(spec, "band", None) for spec in problem.specs) if b is not None]
    ends = [float(w) for band in bands for w in band if math.isfinite(w) and lo <= w <= hi]
    return np.unique(np.concatenate([np.array(problem.design_frequencies), grid, np.array(ends)]))


def plant_representatives(P: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """For each row of ``P`` (plants × frequencies), the index of the first row equal to it:
    the same response and, where ``members`` is given, the same member.

    A repeated plant — the nominal, which is also a point of the parameter grid, or a checker
    member the exchange adds that is a design plant already — would give every one of its
    rows twice.  Repeated rows change nothing in the cone step's feasible set, but they make
    its interior-point solve longer and less accurate (a dual that is not unique), so only the
    representative's rows are formed.
    """
    n = P.shape[0]
    if n < 2:
        return np.arange(n)
    key = np.ascontiguousarray(np.hstack([P.real, P.imag]))
    if members is not None and len(members) == n:
        # the member decides a per-member bound: equal responses of two members stay apart
        _, mem = np.unique(np.asarray(members), return_inverse=True)
        key = np.hstack([key, mem.reshape(n, 1).astype(float)])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)]


def distinct_plants(P: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """Which rows of ``P`` are the first of their kind (:func:`plant_representatives`): a
    plant equal to an earlier one is marked False."""
    return plant_representatives(P, members) == np.arange(P.shape[0])
