"""Automatic QFT synthesis: specifications become cone programs and NLPs, certified by the checker.

Public API: :func:`synthesize` (the certified design) and :func:`run_synthesis` (the same
search, returning a :class:`SynthesisResult` with the certificate and the run statistics as
fields).  See docs/synthesis.md for the theory (equation tags (S1)–(S10)).
"""

from .driver import StartsSummary, SynthesisResult, run_synthesis, synthesize

__all__ = ["synthesize", "run_synthesis", "SynthesisResult", "StartsSummary"]
