"""Cascade (two-loop) design: an inner loop, then an outer loop on its equivalent plant.

:func:`load_cascade` reads a ``qftsynth-cascade/1`` file, :func:`synthesize_cascade` designs the
inner loop and then the outer loop on the equivalent plant ``P1·P2·C2/(1 + P2·C2·H2)`` (and,
when the outer loop fails on that inner design, inner designs with more room for it), and
:func:`check_cascade` certifies the pair: both loops on the independent checker and every
sampled plant's complete two-loop system in state space.  See docs/howto/cascade.md.
"""

from .check import (
    CASCADE_DESIGN_FORMAT,
    CascadeCertificate,
    CascadeDesign,
    SystemCheck,
    check_cascade,
    load_cascade_design,
    save_cascade_design,
    two_loop_poles,
)
from .problem import CASCADE_FORMAT, CascadeProblem, is_cascade_file, load_cascade
from .synth import CascadeResult, synthesize_cascade

__all__ = [
    "CASCADE_FORMAT",
    "CASCADE_DESIGN_FORMAT",
    "CascadeProblem",
    "CascadeDesign",
    "CascadeCertificate",
    "CascadeResult",
    "SystemCheck",
    "load_cascade",
    "is_cascade_file",
    "synthesize_cascade",
    "check_cascade",
    "two_loop_poles",
    "save_cascade_design",
    "load_cascade_design",
]
