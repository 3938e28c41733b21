"""Three-stage synthesis of an ESO + feed-forward + 2-DOF QFT design (Ranka 2016, §3.1.3).

The dissertation shapes all three stages by hand on Nichols charts; here each is a small,
exactly evaluated optimisation and the result is certified by the independent checker on the
*complete* two-degree-of-freedom loop (docs/architecture.md, "The ESO problems run the same
flow in three stages"):

(i) **ESO bandwidth** (:mod:`.stage_i`): the smallest ω0 meeting the ESO sensitivity (3.13).
(ii) **Feed-forward F_o** (:mod:`.stage_ii`) against model matching (3.15).
(iii) **C_o and F** (:mod:`.stage_iii`) on the complete loop ``L = P·C_total`` against the
    top-level specs, then the joint final stage with ω0 (and b0) free.

:mod:`.pipeline` runs them in order with the exchange rounds and the checker;
:mod:`.grids` holds their design grids and :mod:`._common` what they share.
"""

from __future__ import annotations

from ._common import ESO_MARGIN_DB, EsoDiagnosis, StageOutcome
from .grids import design_grid, eso_loop_refinement
from .pipeline import (
    EsoSynthesis,
    eso_design_and_certificate,
    run_eso_synthesis,
    synthesize_eso,
)
from .stage_i import omega0_candidates
from .stage_ii import fit_feedforward
from .stage_iii import OuterDesign, design_outer

__all__ = [
    "ESO_MARGIN_DB",
    "EsoDiagnosis",
    "EsoSynthesis",
    "OuterDesign",
    "StageOutcome",
    "design_grid",
    "design_outer",
    "eso_design_and_certificate",
    "eso_loop_refinement",
    "fit_feedforward",
    "omega0_candidates",
    "run_eso_synthesis",
    "synthesize_eso",
]
