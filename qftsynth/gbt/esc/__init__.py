"""Extremum seeking control of the GBT subreflector (dissertation chapter 4).

Simulator of the two-channel sinusoidal ESC with QD feed-forward in the signal conventions of
docs/architecture.md#extremum-seeking-signal-conventions, the averaged (4.2) and Floquet (4.11)
stability tests, the reproduction of Figs 4.9-4.11, scenario families (start-up, actuator model
error, beam, wind, QD), a robust simulation-based tuner over the family and the basin of
attraction.  See ``docs/esc.md`` and ``docs/esc-format.md``.

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 4.
- Krstić, M. and Wang, H.-H. (2000). Stability of extremum seeking feedback for general
  nonlinear dynamic systems. *Automatica* 36(4), 595-601.
- Ariyur, K. B. and Krstić, M. (2003). *Real-Time Optimization by Extremum-Seeking Control*.
  Wiley-Interscience.
"""

from qftsynth.gbt.esc.basin import BasinResult, basin
from qftsynth.gbt.esc.cases import apply_case, simulate_case
from qftsynth.gbt.esc.design import ESCDesign, compensating_phase, thesis_design
from qftsynth.gbt.esc.reproduce import calibrated_amplitude, reproduction_table
from qftsynth.gbt.esc.scenario import ARCSEC, FORMAT, Case, Scenario, load_scenario, parse_scenario
from qftsynth.gbt.esc.simulator import MODES, SimResult, simulate, wind_sway
from qftsynth.gbt.esc.stability import (
    averaged_poles,
    convergence_check,
    family_margins,
    floquet_multipliers,
    thesis_formula_poles,
)
from qftsynth.gbt.esc.tuner import TuneResult, check_constraints, tune

__all__ = [
    "ARCSEC",
    "BasinResult",
    "Case",
    "FORMAT",
    "MODES",
    "ESCDesign",
    "Scenario",
    "SimResult",
    "TuneResult",
    "apply_case",
    "averaged_poles",
    "basin",
    "calibrated_amplitude",
    "check_constraints",
    "compensating_phase",
    "convergence_check",
    "family_margins",
    "floquet_multipliers",
    "load_scenario",
    "parse_scenario",
    "reproduction_table",
    "simulate",
    "simulate_case",
    "thesis_design",
    "thesis_formula_poles",
    "tune",
    "wind_sway",
]
