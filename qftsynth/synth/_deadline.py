"""The wall-clock deadline of a search, and the exception that cuts a solver run short.

scipy's SLSQP, Nelder–Mead and differential evolution have no time limit of their own, and a
single run can take thousands of evaluations (tens of seconds with finite-difference
gradients of a few thousand constraints).  A search that has a budget therefore checks it
inside the function it hands to the solver: :meth:`Deadline.check` raises
:class:`OutOfTime`, the caller catches it around the solver call and keeps the last iterate.
The stabilisation search (:mod:`.stabilize`) and the ESO pipeline (:mod:`.eso`) share this
one type.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["Deadline", "OutOfTime"]

R = TypeVar("R")


class OutOfTime(Exception):
    """The deadline passed (raised from inside a solver's objective or constraint)."""


@dataclass(frozen=True)
class Deadline:
    """A point of :func:`time.monotonic` after which a search stops.

    Parameters
    ----------
    at : float
        The :func:`time.monotonic` value of the deadline; ``math.inf`` for none.
    """

    at: float = math.inf

    @classmethod
    def after(cls, seconds: float) -> Deadline:
        """The deadline ``seconds`` from now."""
        return cls(time.monotonic() + float(seconds))

    @classmethod
    def of(cls, value: Deadline | float | None) -> Deadline:
        """``value`` as a deadline: a :func:`time.monotonic` value, or None for none.

        The engine's stages take their deadline as a plain monotonic value (or None); this
        is the one place that reads either form.
        """
        if isinstance(value, Deadline):
            return value
        return cls(math.inf if value is None else float(value))

    def passed(self) -> bool:
        """Whether the deadline has passed (strictly: a search may still start at it)."""
        return time.monotonic() > self.at

    def remaining(self) -> float:
        """Seconds left (≤ 0 once the deadline is reached; ``inf`` without one)."""
        return self.at - time.monotonic()

    def check(self) -> None:
        """Raise :class:`OutOfTime` if the deadline has passed.

        Raises
        ------
        OutOfTime
            When :meth:`passed`.
        """
        if self.passed():
            raise OutOfTime

    def guard(self, fun: Callable[..., R]) -> Callable[..., R]:
        """``fun`` checking the deadline before every call: the function to give a solver
        that has no time limit of its own."""

        def guarded(*args: object, **kwargs: object) -> R:
            self.check()
            return fun(*args, **kwargs)

        return guarded
