"""Figures without pyplot: no display backend is chosen, switched or needed.

:func:`subplots` is :func:`matplotlib.pyplot.subplots` for code that only writes files: the
figure is a plain :class:`matplotlib.figure.Figure`, which ``savefig`` renders with the Agg
canvas whatever backend the process has (or would pick), and which no pyplot figure manager
keeps alive, so nothing needs to close it.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

__all__ = ["subplots"]


def subplots(
    nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs: Any
) -> tuple[Figure, Any]:
    """A new figure and its axes, as ``pyplot.subplots(nrows, ncols, figsize=..., **kwargs)``.

    Returns
    -------
    (Figure, Axes or numpy.ndarray of Axes)
    """
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)
