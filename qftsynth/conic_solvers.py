"""The conic solvers of the cvxpy backend: a solver name checked against what cvxpy offers.

Kept apart from :mod:`qftsynth.synth.cvxpy_backend` so that problem validation
(:mod:`qftsynth.problem`, ``[solver] conic``) can check a name without importing the synthesis
engine; cvxpy itself is imported only when a name is checked.
"""

from __future__ import annotations

from .errors import InputError

__all__ = ["check_conic", "DEFAULT_CONIC"]

DEFAULT_CONIC = "CLARABEL"


def check_conic(name: object) -> str:
    """The cvxpy solver ``name`` (case-insensitive), checked: known to cvxpy, installed, and
    able to solve second-order cone programs.

    Raises
    ------
    InputError
        With key ``conic`` (``solver.conic`` from a problem file) and the solvers that would
        do.
    """
    import cvxpy as cp
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

    if not isinstance(name, str) or not name:
        raise InputError(f"must be a solver name (a string), got {name!r}", key="conic")
    up = name.upper()
    installed = set(cp.installed_solvers())
    usable = sorted(
        s for s in installed if s in SOLVER_MAP_CONIC and _supports_soc(SOLVER_MAP_CONIC[s])
    )
    if up not in set(cp.settings.SOLVERS) | set(SOLVER_MAP_CONIC):
        raise InputError(
            f"unknown cvxpy solver {name!r}; installed solvers that handle "
            f"second-order cones: {', '.join(usable)}",
            key="conic",
        )
    if up not in installed:
        raise InputError(
            f"cvxpy solver {up} is not installed; installed solvers that handle "
            f"second-order cones: {', '.join(usable)}",
            key="conic",
        )
    if up not in usable:
        raise InputError(
            f"cvxpy solver {up} cannot solve second-order cone programs; use one "
            f"of {', '.join(usable)}",
            key="conic",
        )
    return up


def _supports_soc(solver) -> bool:
    from cvxpy.constraints import SOC

    return SOC in getattr(solver, "SUPPORTED_CONSTRAINTS", ())
