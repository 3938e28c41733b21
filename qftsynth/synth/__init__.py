"""Automatic QFT synthesis: specifications become cone programs and NLPs, certified by the checker.

Public API: :func:`synthesize`.  See docs/synthesis.md for the theory (equation tags (S1)–(S10)).
"""

from .driver import synthesize

__all__ = ["synthesize"]
