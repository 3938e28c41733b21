"""Figures and reports: Nichols charts, Bode and time plots (:mod:`qftsynth.viz.plot`) and the
Markdown/HTML reports of ``check`` and ``synth`` (:mod:`qftsynth.viz.report`).

Figures are built on :class:`matplotlib.figure.Figure` directly, never through a pyplot
window, so nothing here needs or switches a display backend.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.figure import Figure

    from ..design import Design
    from ..problem import Problem

__all__ = ["nichols", "loop_frequencies"]


def loop_frequencies(problem: Problem, points: int = 600) -> np.ndarray:
    """Frequencies (rad/s) on which the nominal loop is drawn: the problem's ``[check]`` range,
    log-spaced, with the design frequencies themselves included, so that a marker sits exactly
    on the loop's point at its frequency (the bounds are computed there).

    Parameters
    ----------
    problem : Problem
        Its ``[check]`` range and its design frequencies are used.
    points : int
        Log-spaced points before the design frequencies are added.

    Returns
    -------
    ndarray
        Sorted frequencies in rad/s.
    """
    import numpy as np

    lo, hi = problem.check.omega_min, problem.check.omega_max
    w = np.logspace(np.log10(lo), np.log10(hi), points)
    w = np.union1d(w, np.asarray(problem.design_frequencies, dtype=float))
    if problem.plant.frequency_range is not None:
        # measured plants are known on their data's range only
        flo, fhi = problem.plant.frequency_range
        w = w[(w >= flo) & (w <= fhi)]
    return w


def nichols(problem: Problem, design: Design, *, title: str = "") -> Figure:
    """The Nichols chart of a design on its problem: the QFT bounds at every design frequency
    and the nominal loop ``L0 = P0·C·H`` with its points at those frequencies marked.

    The bounds and the loop are the report's own (:func:`qftsynth.viz.report.design_bounds`,
    :func:`qftsynth.viz.report.nominal_loop`), drawn by :func:`qftsynth.viz.plot.nichols_chart`
    with the margin specs' excluded cross.

    Parameters
    ----------
    problem : Problem
    design : Design
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        Made without pyplot: display it in a notebook as the last expression of a cell, or
        save it with ``fig.savefig(path)``.

    Examples
    --------
    >>> from qftsynth.problem import load_problem
    >>> from qftsynth.design import load_design
    >>> fig = nichols(load_problem("problems/toolbox_ex1.toml"),
    ...               load_design("problems/designs/toolbox_ex1_manual.json"))  # doctest: +SKIP
    """
    import math

    from .plot import nichols_chart
    from .report import design_bounds, nominal_loop

    w = loop_frequencies(problem)
    L0 = nominal_loop(problem, design, w)
    # margin specs always carry their value (the schema requires it)
    gms = [20 * math.log10(float(s.value or 0.0)) for s in problem.specs if s.kind == "gain_margin"]
    pms = [float(s.value or 0.0) for s in problem.specs if s.kind == "phase_margin"]
    return nichols_chart(
        L0,
        w,
        design_bounds(problem, design),
        problem.design_frequencies,
        title=title or f"{problem.name}: nominal loop L0 and QFT bounds",
        margins=(max(gms) if gms else None, max(pms) if pms else None),
    )
