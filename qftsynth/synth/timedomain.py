"""The exchange's handling of time-domain specs: their surrogate is tuned, not the rows' margin.

A ``disturbance_step`` spec is certified by simulation (:mod:`qftsynth.check.timedomain`); the
synthesis rows are its frequency-domain surrogate ``|map(jω)| <= limit/κ``
(:func:`~qftsynth.synth.formulation.disturbance_step_rows`).  The surrogate is neither
necessary nor sufficient for the time-domain peak, so κ is not a fixed translation but a
quantity the attempt searches for, between two kinds of evidence:

* the checker measured a peak above the limit for a design of the rows with κ: the surrogate
  was too loose, κ must grow.  There is no frequency of the dense grid that is "the violation"
  (rows added there would change nothing, and the exchange's other answer, doubling the margin
  of *every* row, would tighten specs that are met), so κ is raised by the measured excess
  plus :data:`OVERSHOOT_DB`, and the member whose peak was worst joins the design set;
* the controller stage found no point meeting the rows, and the surrogate is the binding
  row: the surrogate is too tight for the structure, κ must shrink — by the stage's excess
  plus :data:`OVERSHOOT_DB` (a κ below 1 allows a map whose H∞ norm exceeds the limit, which
  is common: a peak at a frequency the step hardly excites).

Once both kinds of evidence exist, the next κ is the geometric mean of the largest κ that gave
a time-domain violation and the smallest that was infeasible (a bisection in dB).  When the
two are within :data:`RESOLUTION_DB`, the attempt ends with the reason: no κ of this structure
gives a design of the surrogate whose simulated peak is within the limit.  κ of one attempt
starts from the file's ``safety`` (an attempt's result does not depend on the attempts before
it, so that a wave is the same on any number of workers).  Only the checker's simulation
certifies; the surrogate rows are not used by proofs or lower bounds.

A certified design ends the search only for a κ that is *sufficient*; the attempt then
lowers κ (:data:`LOOSEN_DB`, bisected, at most :data:`LOOSEN_TRIES` exchange runs from the
certified point) and keeps the cheapest certified design, since a surrogate tighter than
needed costs objective: on S&P Ex. 5.13 the first certified design (κ ≈ 0.80) has an HF gain
of 80.5 dB, the loosening search ends at 69.5 dB, both with simulated peaks within the limit.
A violation met while loosening bisects between the lowered κ and the one that certified.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from ..problem import Problem

if TYPE_CHECKING:
    from ..specs import Spec
    from ..timespecs import DisturbanceStep

__all__ = [
    "Surrogates",
    "OVERSHOOT_DB",
    "RESOLUTION_DB",
    "KAPPA_RANGE",
    "LOOSEN_DB",
    "LOOSEN_TRIES",
]

OVERSHOOT_DB = 0.25
"""Moved beyond the measured excess each time: the next iterate aims inside, not on, the
limit."""
RESOLUTION_DB = 0.1
"""The bisection on κ ends when its bracket is this narrow."""
KAPPA_RANGE = (1e-3, 1e3)
"""κ stays within ±60 dB of the limit: a surrogate further off guides nothing."""
LOOSEN_DB = 6.0
"""After a certified design, κ is lowered by this much (then bisected) to look for a better
objective under a less conservative surrogate (:meth:`Surrogates.loosened`)."""
LOOSEN_TRIES = 4
"""Exchange runs at most spent on loosening κ after a certified design."""


def _db(x: float) -> float:
    return 20 * math.log10(x)


def _step(spec: Spec) -> DisturbanceStep:
    """The step of a time-domain spec (the loader gives every one its step)."""
    assert spec.disturbance_step is not None, spec.label
    return spec.disturbance_step


class Surrogates:
    """The surrogate safety factors κ of one attempt's time-domain specs and their evidence.

    Parameters
    ----------
    problem : Problem
        The problem as loaded; its time-domain specs start at their ``safety``.
    """

    def __init__(self, problem: Problem):
        self.base = problem
        self.kappa = {j: _step(s).safety for j, s in enumerate(problem.specs) if s.is_time_domain}
        self.too_loose: dict[int, tuple[float, str]] = {}  # largest κ with a violation
        self.too_tight: dict[int, tuple[float, float]] = {}  # smallest infeasible κ, excess
        self.exhausted: dict[int, str] = {}
        # κ that certified a design before (a loosening search): no need to go above it
        self.sufficient: dict[int, float] = {}
        self._problem = problem

    def loosened(self, db: float) -> Surrogates:
        """A fresh search whose every κ starts ``db`` below this one's current κ.

        A certified design says the surrogate at κ was tight enough; it does not say it was
        not too tight.  The surrogate being neither necessary nor sufficient, a smaller κ may
        admit a controller of lower cost whose simulated peak still meets the limit: the
        exchange tries (:data:`LOOSEN_TRIES` runs, bisecting by :data:`LOOSEN_DB`) and keeps
        the best *certified* design (every candidate is checked as any other)."""
        out = Surrogates(self.base)
        for j, k in self.kappa.items():
            out._set(j, k / 10 ** (db / 20))
            # the search moves between the lowered κ and this one, which certified: a
            # violation at the lowered κ bisects the bracket instead of overshooting past it
            out.sufficient[j] = k
        return out

    def __bool__(self) -> bool:
        return bool(self.kappa)

    @property
    def problem(self) -> Problem:
        """The problem with the current κ in its time-domain specs (rows are built on it)."""
        return self._problem

    def _set(self, j: int, k: float) -> None:
        lo, hi = KAPPA_RANGE
        self.kappa[j] = min(max(k, lo), hi)
        specs = list(self._problem.specs)
        s = specs[j]
        specs[j] = replace(s, disturbance_step=replace(_step(s), safety=self.kappa[j]))
        self._problem = replace(self._problem, specs=tuple(specs))

    def _next(self, j: int, proposal: float) -> bool:
        """Move κ of spec j to ``proposal``, or to the bracket's midpoint when the proposal
        leaves the bracket; False (and the reason kept) when the bracket is closed."""
        loose = self.too_loose.get(j, (0.0, ""))[0]
        tight = min(self.too_tight.get(j, (math.inf, 0.0))[0], self.sufficient.get(j, math.inf))
        if loose > 0 and math.isfinite(tight):
            if _db(tight) - _db(loose) <= RESOLUTION_DB:
                self.exhausted[j] = self._bracket_text(j)
                return False
            if not loose < proposal < tight:
                proposal = math.sqrt(loose * tight)
        lo, hi = KAPPA_RANGE
        if not lo <= proposal <= hi:
            self.exhausted[j] = self._bracket_text(j) + f"; κ would leave {lo:g}..{hi:g}"
            return False
        self._set(j, proposal)
        return True

    def after_check(self, cert) -> tuple[bool, list[int]]:
        """A failed certificate: raise κ of every time-domain spec violated by a finite
        excess.  Returns whether any κ moved and the checker-sample members with the worst
        peaks (to join the design set).  An unstable loop or an unverifiable spec moves
        nothing: stability is the exchange's own business, and κ cannot make a spec
        verifiable."""
        moved, plants = False, []
        for j in self.kappa:
            if j >= len(cert.specs):
                continue
            r = cert.specs[j]
            if r.met or not math.isfinite(r.worst_excess_db):
                continue
            k = self.kappa[j]
            if k >= self.too_loose.get(j, (0.0, ""))[0]:
                self.too_loose[j] = (k, r.note)
            if r.at_plant_index >= 0:
                plants.append(int(r.at_plant_index))
            moved |= self._next(j, k * 10 ** ((r.worst_excess_db + OVERSHOOT_DB) / 20))
        return moved, plants

    def after_infeasible(self, stage) -> bool:
        """A stage without a feasible point whose binding row is a time-domain surrogate:
        lower its κ (True), unless its bracket is closed (False, the reason kept)."""
        worst = getattr(stage, "worst", None)
        if stage.values is None or not worst or worst[0] not in self.kappa:
            return False
        j = int(worst[0])
        ex = float(stage.max_excess_db)
        if not math.isfinite(ex) or ex <= 0:
            return False
        k = self.kappa[j]
        if k <= self.too_tight.get(j, (math.inf, 0.0))[0]:
            self.too_tight[j] = (k, ex)
        return self._next(j, k / 10 ** ((ex + OVERSHOOT_DB) / 20))

    def _bracket_text(self, j: int) -> str:
        s = self.base.specs[j]
        name = s.name or f"{s.kind}[{j}]"
        parts = []
        if j in self.too_tight:
            k, ex = self.too_tight[j]
            parts.append(
                f"with the surrogate |map| ≤ limit/κ at κ = {k:.4g} the structure "
                f"misses the rows by {ex:.3g} dB"
            )
        if j in self.too_loose:
            k, note = self.too_loose[j]
            parts.append(f"at κ = {k:.4g} the checker measured {note}")
        return f"{name}: " + "; ".join(parts)

    def note(self) -> str:
        """What the attempt learnt about its surrogates, for a not-found reason ('' when no κ
        moved from the file's)."""
        parts = [
            self.exhausted.get(j) or self._bracket_text(j)
            for j in sorted(self.kappa)
            if j in self.exhausted or j in self.too_loose or j in self.too_tight
        ]
        return ("; " + "; ".join(parts)) if parts else ""
