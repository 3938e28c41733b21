"""Status constants: what a synthesis concluded and what a check found.

As in cvxpy (``cvxpy.OPTIMAL``, ``cvxpy.INFEASIBLE``), the statuses are named constants, and
they are strings: a :class:`~enum.StrEnum` member equals its value (``qftsynth.FEASIBLE ==
"feasible"``) and serialises to it, so design files, ``--json`` output and code that compares
with the strings are unchanged.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "Status",
    "CheckStatus",
    "FEASIBLE",
    "INFEASIBLE",
    "NOT_FOUND",
    "FAILED",
    "UNCHECKED",
    "PASS",
    "FAIL",
]


class Status(StrEnum):
    """The status of a design or of a synthesis run."""

    FEASIBLE = "feasible"
    """Certified: the independent checker passed the design."""
    INFEASIBLE = "infeasible"
    """Proved: no controller meets the specs (the proof travels with the verdict)."""
    NOT_FOUND = "not_found"
    """No certified design found and no proof of infeasibility: what was tried is reported."""
    FAILED = "failed"
    """A design the checker rejected (a not-found run's best candidate); for a batch item, a
    run that stopped on a solver failure."""
    UNCHECKED = "unchecked"
    """A design file nobody has checked (a hand design)."""


class CheckStatus(StrEnum):
    """The status of a :class:`~qftsynth.check.Certificate`."""

    PASS = "pass"
    FAIL = "fail"


FEASIBLE, INFEASIBLE, NOT_FOUND, FAILED, UNCHECKED = Status
PASS, FAIL = CheckStatus
