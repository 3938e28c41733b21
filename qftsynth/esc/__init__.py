"""Extremum seeking control of the GBT subreflector (dissertation chapter 4).

Simulator of the two-channel sinusoidal ESC with QD feed-forward in the signal conventions of
``docs/esc.md``, the averaged (4.2) and Floquet (4.11) stability tests, the reproduction of
Figs 4.9-4.11 and a simulation-based tuner.  See ``docs/esc.md`` and ``docs/esc-format.md``.
"""

from qftsynth.esc.design import ESCDesign, compensating_phase, thesis_design
from qftsynth.esc.reproduce import calibrated_amplitude, reproduction_table
from qftsynth.esc.scenario import ARCSEC, FORMAT, Scenario, load_scenario, parse_scenario
from qftsynth.esc.simulator import MODES, SimResult, simulate, wind_sway
from qftsynth.esc.stability import (averaged_poles, convergence_check, floquet_multipliers,
                                    thesis_formula_poles)
from qftsynth.esc.tuner import TuneResult, check_constraints, tune

__all__ = [
    "ARCSEC",
    "FORMAT",
    "MODES",
    "ESCDesign",
    "Scenario",
    "SimResult",
    "TuneResult",
    "averaged_poles",
    "calibrated_amplitude",
    "check_constraints",
    "compensating_phase",
    "convergence_check",
    "floquet_multipliers",
    "load_scenario",
    "parse_scenario",
    "reproduction_table",
    "simulate",
    "thesis_design",
    "thesis_formula_poles",
    "tune",
    "wind_sway",
]
