"""The Nichols workbench: hand loop shaping in the browser beside synthesis and the checker.

``qftsynth shape PROBLEM [DESIGN]`` (:mod:`qftsynth.shape.cli`) serves one page on 127.0.0.1:
the Nichols chart with the problem's bounds at every design frequency, the nominal loop of the
controller being edited (an element list whose poles and zeros are dragged on the chart, or the
structure's parameters within their ranges), the prefilter view for tracking specs, the
magnitude view of the specs without a Nichols bound (ESO maps, general maps), and the buttons
Check (the project's dense checker, with progress), Synthesise from here (the engine
warm-started from the current design), Compare (the ``compare`` table of the page's design and
the synthesised or opened one) and Save (a design file in the project's format).  Sampled-data
and ESO problems are shaped too; cascade and MIMO problems are refused (no single loop).
Nothing is computed twice: bounds, loops, certificates, comparisons and syntheses are the
library's own (:mod:`qftsynth.shape.session`); the server
(:mod:`qftsynth.shape.server`) is the standard library's, the page plain JavaScript and SVG
shipped with the package (works offline, no build step).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Workbench", "WorkbenchServer", "make_server"]


def __getattr__(name: str) -> Any:
    # imported on first use: registering the ``shape`` subcommand must not load numpy and the
    # problem machinery for every other command
    if name == "Workbench":
        from .session import Workbench

        return Workbench
    if name in ("WorkbenchServer", "make_server"):
        from . import server

        return getattr(server, name)
    raise AttributeError(f"module 'qftsynth.shape' has no attribute {name!r}")
