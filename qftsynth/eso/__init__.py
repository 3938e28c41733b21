"""The linear extended state observer (ESO) with bandwidth parameterisation.

Closed forms of the observer loop of Ranka (2016) §3.1 — H1, H2, H1', the equivalent plant
P_e, the total controller C_total, the ESO specifications and the discrete-time controller
block — live in :mod:`qftsynth.eso.observer`; the ESO synthesis stages are in
the package :mod:`qftsynth.synth.eso`.

References
----------
- Han, J. (2009). From PID to active disturbance rejection control. *IEEE Transactions on
  Industrial Electronics* 56(3), 900-906.
- Gao, Z. (2003). Scaling and bandwidth-parameterization based controller tuning.
  *Proc. American Control Conference*, 4989-4996.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §3.1 (the ESO as a QFT problem).
"""

from __future__ import annotations

from .observer import (
    ExtendedStateObserver,
    discrete_eso_controller,
    equivalent_plant,
    equivalent_plant_response,
    eso_loop,
    eso_loop_response,
    eso_sensitivity,
    model_matching,
    model_matching_error,
    model_matching_ratio,
    prefilter_path,
    prefilter_path_response,
    total_controller,
    total_controller_response,
)

__all__ = [
    "ExtendedStateObserver",
    "equivalent_plant",
    "eso_loop",
    "total_controller",
    "prefilter_path",
    "eso_loop_response",
    "equivalent_plant_response",
    "total_controller_response",
    "prefilter_path_response",
    "eso_sensitivity",
    "model_matching",
    "model_matching_ratio",
    "model_matching_error",
    "discrete_eso_controller",
]
