"""The ``qftsynth`` command line.

:mod:`qftsynth.cli.main` builds the parser and maps errors to exit codes,
:mod:`qftsynth.cli.common` holds the helpers every command module uses, and
:mod:`qftsynth.cli.check` / :mod:`qftsynth.cli.compare` are the check-side commands; the other
commands live next to what they run (``qftsynth.synth.cli``, ``qftsynth.gbt.cli``,
``qftsynth.gbt.esc.cli``, ``qftsynth.starter``, ``qftsynth.batch``).
"""

from __future__ import annotations

from .main import build_parser, main

__all__ = ["main", "build_parser"]
