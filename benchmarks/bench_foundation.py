"""Foundation benchmarks: spec evaluation and Nichols bounds at scale.

Run: ``python benchmarks/bench_foundation.py``.  Figures are reported as times and as ratios
against a straightforward baseline run in the same process (python-control frequency responses
per plant for the spec evaluation; a dense magnitude-grid search for the bounds), so they
compare across machines.
"""

from __future__ import annotations

import time

import control
import numpy as np

from qftsynth.bounds import spec_bounds
from qftsynth.check import worst_excess
from qftsynth.design import Design, RationalFunction
from qftsynth.expr import parse_expression
from qftsynth.plants import PlantSet
from qftsynth.specs import Spec, Weight

EXPR = "k/((s+a)*(s+b))"
PARAMS = {"k": [1, 10], "a": [1, 5], "b": [20, 30]}
SPECS = [
    Spec("stability", bound=Weight(1.2)),
    Spec(
        "output_disturbance",
        bound=Weight(parse_expression("0.02*(s^3+64*s^2+748*s+2400)/(s^2+14.4*s+169)")),
        band=(0, 10),
    ),
    Spec("input_disturbance", bound=Weight(0.01), band=(0, 50)),
    Spec("control_effort", bound=Weight(1e3)),
    Spec(
        "tracking",
        lower=Weight(parse_expression("120/(s^3+17*s^2+82*s+120)")),
        upper=Weight(parse_expression("0.6584*(s+30)/(s^2+4*s+19.752)")),
        form="spread",
    ),
]
DESIGN = Design(
    problem="bench", controller=RationalFunction.from_arrays([379 / 42, 379], [1 / 165, 1])
)


def _timed(fn, repeat: int = 1) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_specs(n_plants: int = 10_000, n_freq: int = 2_000) -> dict:
    ps = PlantSet.from_expression(EXPR, PARAMS, samples=2, random=n_plants - 9, seed=0)
    w = np.logspace(-2, 3, n_freq)
    t_ours = _timed(lambda: worst_excess(SPECS, DESIGN, ps, w))
    # baseline: python-control per plant (closed loops built as LTI objects), on a subset
    sub = 50
    C = DESIGN.controller.to_control()
    tfs = ps.transfer_functions()[:sub]

    def baseline():
        for P in tfs:
            L = P * C
            for sys in (
                control.feedback(L, 1),
                control.feedback(1, L),
                control.feedback(P, C),
                control.feedback(C, P),
            ):
                control.frequency_response(sys, w)

    t_base = _timed(baseline) * n_plants / sub
    return {
        "plants": ps.size,
        "frequencies": n_freq,
        "specs": len(SPECS),
        "ours_s": t_ours,
        "baseline_s_extrapolated": t_base,
        "speedup": t_base / t_ours,
    }


def bench_bounds(n_plants: int = 1_000, n_freq: int = 50, n_phase: int = 361) -> dict:
    ps = PlantSet.from_expression(EXPR, PARAMS, samples=2, random=n_plants - 9, seed=0)
    w = np.logspace(-1, 2, n_freq)
    P, P0 = ps.response(w), ps.nominal_response(w)
    phases = np.linspace(0, -360, n_phase)
    out = {}
    for spec in SPECS[:2] + SPECS[-1:]:
        out[spec.kind] = _timed(lambda spec=spec: spec_bounds(spec, P, P0, w, phases_deg=phases))
    # baseline: brute force, a 0.1 dB magnitude grid per phase, one frequency, stability spec
    mags = np.arange(-60, 60, 0.1)
    p = (P[:, 0] / P0[0])[:, None, None]

    def brute():
        L0 = 10 ** (mags[None, :] / 20) * np.exp(1j * np.radians(phases))[:, None]
        L = p * L0[None]
        return (np.abs(L / (1 + L)) <= 1.2).all(axis=0)

    t_brute = _timed(brute) * n_freq
    return {
        "plants": ps.size,
        "frequencies": n_freq,
        "phases": n_phase,
        "seconds": out,
        "brute_force_stability_s_extrapolated": t_brute,
        "speedup_stability": t_brute / out["stability"],
    }


if __name__ == "__main__":
    import json

    print(
        json.dumps({"spec_evaluation": bench_specs(), "nichols_bounds": bench_bounds()}, indent=2)
    )
