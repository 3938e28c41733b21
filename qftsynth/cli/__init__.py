"""The ``qftsynth`` command line.

:mod:`qftsynth.cli.main` builds the parser and maps errors to exit codes,
:mod:`qftsynth.cli.common` holds the helpers every command module uses, and
:mod:`qftsynth.cli.check`, :mod:`qftsynth.cli.compare`, :mod:`qftsynth.cli.synth` and
:mod:`qftsynth.cli.cascade` are the core's commands (the library they run never imports them);
the other commands live next to what they run (``qftsynth.gbt.cli``, ``qftsynth.gbt.esc.cli``,
``qftsynth.mimo.cli``, ``qftsynth.shape.cli``, ``qftsynth.starter``, ``qftsynth.batch``).
"""

from __future__ import annotations

from .main import build_parser, main

__all__ = ["main", "build_parser"]
