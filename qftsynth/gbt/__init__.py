"""The Green Bank Telescope (GBT) application of qftsynth.

Everything specific to the telescope of Ranka (2016) lives here, on top of the general QFT
library:

- :mod:`qftsynth.gbt.model` — the documented surrogate of the azimuth and elevation servo
  plants (data in ``qftsynth/gbt/data/*.toml``, package data); its names are re-exported here
  (``qftsynth.gbt.position_loop(...)``);
- :mod:`qftsynth.gbt.sim` — discrete-time step, track-joint and wind simulations (§3.2.3);
- :mod:`qftsynth.gbt.compare` — those simulations as the add-on of ``qftsynth compare``;
- :mod:`qftsynth.gbt.plots` — their figures (style of Figs 3.13–3.15) and Figs 3.1–3.2;
- :mod:`qftsynth.gbt.thesis` — reproductions of the dissertation's studies (eq. 3.8);
- :mod:`qftsynth.gbt.cli` — ``qftsynth model gbt``;
- :mod:`qftsynth.gbt.coupled` — the two axes together: a 2×2 surrogate whose cross inertia
  is calibrated to the RGA (2.7), the ESO law's equivalent controller, the coupled-loop check
  (docs/howto/gbt-coupled.md); :mod:`qftsynth.gbt.coupled_design` — a joint re-tune of both
  axes' outer loops.  Imported on their own, not re-exported here;
- :mod:`qftsynth.gbt.esc` — extremum seeking control of the subreflector (chapter 4):
  scenario files and families, simulator, stability tests, robust tuner, basin of attraction,
  ``qftsynth esc``.  It is imported on its own (``from qftsynth.gbt.esc import ...``), not
  re-exported here.

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University.
"""

from __future__ import annotations

from .model import (
    AXES,
    DATA_DIR,
    TS,
    GbtFamily,
    calibration_report,
    hand_eso_controller,
    identification_model,
    legacy_pid,
    load_data,
    mode_table,
    pid_backward_euler,
    position_loop,
    position_loop_family,
    siso_position_loop,
    structure,
    velocity_controller,
    wind_filter,
)

__all__ = [
    "DATA_DIR",
    "AXES",
    "TS",
    "GbtFamily",
    "load_data",
    "mode_table",
    "structure",
    "velocity_controller",
    "identification_model",
    "position_loop",
    "siso_position_loop",
    "position_loop_family",
    "legacy_pid",
    "pid_backward_euler",
    "wind_filter",
    "hand_eso_controller",
    "calibration_report",
]
