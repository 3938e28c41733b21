"""The plant members and spec bounds the MIMO synthesis methods share.

Used by :mod:`qftsynth.mimo.sequential` and :mod:`qftsynth.mimo.polish` alike (each imports
it, neither the other's internals); not by the MIMO checker (:mod:`qftsynth.mimo.check`),
which keeps its own evaluation.
"""

from __future__ import annotations

import numpy as np

from .problem import MimoProblem

__all__ = ["DESIGN_AXIS_SAMPLES", "design_members", "unsupported_plant"]

DESIGN_AXIS_SAMPLES = 3
"""Design members per interval parameter (the ends and the middle) for up to two interval
parameters; 2 (the vertices) beyond, so that a 3×3 problem's SISO loops stay small.  The
MIMO checker's sample stays dense, and its worst plant is added when it fails a design."""


def design_members(problem: MimoProblem) -> list[dict]:
    """Parameter values of the design members: the nominal and a grid of the parameter box
    (every vertex; :data:`DESIGN_AXIS_SAMPLES`); every member of a model list."""
    plant = problem.plant
    if not plant.is_family:
        return [{"_model": k} for k in range(len(plant.models))]
    names = sorted(plant.intervals)
    rows = [[plant.nominal[k] for k in names]]
    if names:
        per_axis = DESIGN_AXIS_SAMPLES if len(names) <= 2 else 2
        axes = [np.linspace(*plant.intervals[k], per_axis) for k in names]
        rows += np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(names), -1).T.tolist()
    out: list[dict] = []
    for r in rows:
        env = dict(plant.fixed) | dict(zip(names, map(float, r), strict=True))
        if env not in out:
            out.append(env)
    return out


def unsupported_plant(problem: MimoProblem, method: str) -> str:
    """Why ``method`` ("joint" or "sequential") cannot design for this plant, or ''.

    Measured plants have no elements to evaluate between their measured frequencies, which
    both methods' grids need; the sequential method forms its equivalent plants by rational
    algebra of the elements (``minreal``), which has no delay.  The joint method takes
    delays: its program and exchange evaluate the exact delayed responses on grids, and
    its decentralised start gives the SISO engine each delayed diagonal element."""
    plant = problem.plant
    if plant.is_measured:
        return (
            f"unsupported: the {method} synthesis needs a plant model (a measured MIMO plant "
            "is known at its measured frequencies only); check a design with qftsynth mimo "
            "check instead"
        )
    if method == "sequential" and plant.has_delay:
        return (
            "unsupported: the sequential synthesis forms its equivalent plants by rational "
            "algebra, which has no delay; use --method joint for a plant with delays"
        )
    return ""


def _elements_of(problem: MimoProblem, env: dict) -> tuple:
    plant = problem.plant
    if "_model" in env:
        return plant.models[env["_model"]]
    assert plant.family is not None
    return plant.family


def _tf_matrix(problem: MimoProblem, env: dict, *, delays: bool = False) -> list:
    """The plant of one design member as python-control SISO transfer functions.

    With ``delays``, ``(tf of the rational part, delay)`` pairs instead (an element with a
    delay otherwise raises: its rational part alone is a different plant)."""
    import control

    if not delays:
        return [
            [e.transfer_function({k: env[k] for k in e.parameters}) for e in row]
            for row in _elements_of(problem, env)
        ]
    out = []
    for row in _elements_of(problem, env):
        cells = []
        for e in row:
            num, den, tau = e.rational({k: env[k] for k in e.parameters})
            cells.append((control.tf(list(num), list(den)), float(tau)))
        out.append(cells)
    return out


def _response(problem: MimoProblem, env: dict, omega: np.ndarray) -> np.ndarray:
    """``P(jω)`` of one member from the written expressions, shape (n_freq, n, n)."""
    rows = _elements_of(problem, env)
    n = len(rows)
    out = np.empty((omega.size, n, n), dtype=complex)
    for i, row in enumerate(rows):
        for j, e in enumerate(row):
            out[:, i, j] = e.frequency_response(omega, {k: env[k] for k in e.parameters})
    return out


def _grid(problem: MimoProblem, points: int) -> np.ndarray:
    opts = problem.check
    w = np.geomspace(opts.omega_min, opts.omega_max, points)
    return np.unique(
        np.concatenate(
            [w, [x for x in problem.design_frequencies if opts.omega_min <= x <= opts.omega_max]]
        )
    )


def _bound_on(spec, omega: np.ndarray) -> np.ndarray:
    lo, hi = spec.band
    tr = spec.bound.table_range
    if tr is not None:  # a table is not extrapolated: nothing is bounded outside it
        lo, hi = max(lo, tr[0]), min(hi, tr[1])
    inside = (omega >= lo) & (omega <= hi)
    b = np.full(omega.shape, np.inf)
    if inside.any():
        b[inside] = spec.bound.magnitude(omega[inside])
    return b
