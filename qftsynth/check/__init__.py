"""The independent checker: a dense re-evaluation of a design against every spec of a problem.

The checker is the arbiter of feasibility.  It evaluates every specification of a problem for a
design on a dense log-spaced grid (refined around lightly damped poles and zeros, and around the
worst point of each spec) and on a dense plant sample drawn with its own seed, and it tests
closed-loop stability of every sampled plant: closed-loop poles for rational members
(eigenvalues of the state-space loop where the model came as state space), the Nyquist winding
count for measured or delayed members, and the robust-stability condition for disk families.
Its verdict is a :class:`Certificate`.  It shares no code with the optimiser's constraint
assembly beyond evaluating transfer functions.

A design without a prefilter checked against tracking bounds also gets the spread condition
of 2-DOF QFT (:class:`RealisabilityResult`): whether any prefilter can meet them.

The names below are the interface; the modules behind them are private (``_check``:
:func:`check_design`; ``_grid``: grid and plant sample; ``_response``: the loop maps for each
plant form; ``_poles``, ``_nyquist``, ``_stability``: closed-loop stability; ``_excess``,
``_scan``: the excess of a spec and its worst case over the plants; ``_crossings``,
``_margins``: margin and crossover specs; ``_specs``: the kinds evaluated apart; ``_result``:
the certificate and its JSON).  The time-domain specs are :mod:`qftsynth.check.timedomain`.

References
----------
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 3 (the complete ESO loop, Fig. 3.4).
"""

from __future__ import annotations

from ._check import check_design
from ._crossings import LoopCrossings, loop_crossings
from ._grid import asymptotic_tails, checker_sample, refinement_frequencies
from ._nyquist import measured_loop_verdicts, measured_stability_caveat, nyquist_unstable_count
from ._poles import (
    closed_loop_poles,
    closed_loop_stable,
    poles_stable,
    scaled_roots,
    scaled_roots_many,
)
from ._response import (
    LoopResponse,
    controller_polynomials,
    loop_response,
    noise_to_command_peak,
)
from ._result import Certificate, RealisabilityResult, SpecResult
from ._scan import worst_excess

__all__ = [
    "SpecResult",
    "RealisabilityResult",
    "Certificate",
    "check_design",
    "checker_sample",
    "noise_to_command_peak",
    "worst_excess",
    "LoopResponse",
    "loop_response",
    "controller_polynomials",
    "LoopCrossings",
    "loop_crossings",
    "closed_loop_poles",
    "closed_loop_stable",
    "poles_stable",
    "nyquist_unstable_count",
    "measured_loop_verdicts",
    "measured_stability_caveat",
    "refinement_frequencies",
    "asymptotic_tails",
    "scaled_roots",
    "scaled_roots_many",
]
