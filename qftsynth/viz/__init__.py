"""Figures and reports: Nichols charts, Bode and time plots (:mod:`qftsynth.viz.plot`) and the
Markdown/HTML reports of ``check`` and ``synth`` (:mod:`qftsynth.viz.report`).

Figures are built on :class:`matplotlib.figure.Figure` directly, never through a pyplot
window, so nothing here needs or switches a display backend.
"""
