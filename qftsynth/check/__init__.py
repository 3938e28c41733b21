"""The independent checker: a dense re-evaluation of a design against every spec of a problem.

The checker is the arbiter of feasibility (:mod:`qftsynth.check.checker`): its own frequency
grid and plant sample, closed-loop stability of every sampled plant, and a
:class:`Certificate` as the verdict.  It shares no code with the optimiser's constraint
assembly beyond evaluating transfer functions.
"""

from __future__ import annotations

from .checker import (
                      Certificate,
                      LoopResponse,
                      RealisabilityResult,
                      SpecResult,
                      check_design,
                      checker_sample,
                      closed_loop_poles,
                      closed_loop_stable,
                      controller_polynomials,
                      loop_response,
                      nyquist_unstable_count,
                      poles_stable,
                      refinement_frequencies,
                      scaled_roots,
)

__all__ = ["SpecResult", "RealisabilityResult", "Certificate", "check_design", "LoopResponse",
           "loop_response", "controller_polynomials", "closed_loop_poles", "closed_loop_stable",
           "poles_stable", "nyquist_unstable_count", "refinement_frequencies", "scaled_roots",
           "checker_sample"]
