"""The controller and prefilter structures of a synthesis problem, as required values.

:class:`~qftsynth.problem.Problem` keeps both optional: ``controller`` is None for an
``order_search`` problem (the order search fills it in for each candidate) and ``prefilter``
for a one-degree-of-freedom problem.  The engine's steps that need one read it here, so that
the requirement is stated once, with the error a user can act on, instead of at every use.
"""

from __future__ import annotations

from ..errors import InputError
from ..problem import Problem
from ..structures import Structure

__all__ = ["controller_structure", "prefilter_structure"]


def controller_structure(problem: Problem) -> Structure:
    """The controller structure a synthesis run designs.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    Structure

    Raises
    ------
    InputError
        When the problem has no ``[controller]`` structure (an ``order_search`` problem is
        resolved into problems with one before the exchange runs).
    """
    if problem.controller is None:
        raise InputError("synthesis needs a [controller] structure", key="controller")
    return problem.controller


def prefilter_structure(problem: Problem) -> Structure:
    """The prefilter structure of a two-degree-of-freedom problem.

    The exchange asks for it only once it holds a prefilter fit, which exists only for a
    problem with a ``[prefilter]``; the error names the missing table should that ever fail.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    Structure

    Raises
    ------
    InputError
        When the problem has no ``[prefilter]`` structure.
    """
    if problem.prefilter is None:
        raise InputError("this step needs a [prefilter] structure", key="prefilter")
    return problem.prefilter
