"""Two-degree-of-freedom synthesis: C and a prefilter of stated structure found together."""

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.errors import NotFoundError
from qftsynth.problem import problem_from_dict
from qftsynth.synth.driver import STALL_ATTEMPTS, run_synthesis

LOWER = "0.9/((s/1.5 + 1)*(s/6 + 1))"
UPPER = "1.1*(s/3 + 1)/((s/2)^2 + 0.6*s + 1)"


def _lead_problem(prefilter: dict, **solver) -> dict:
    """k/(s(s/a+1)), k in [2, 6], a in [3, 8]; |T| <= 1.3; T_L <= |F·T| <= T_U on [0.1, 10];
    a lead and the given prefilter table."""
    return {
        "format": "qftsynth-problem/1",
        "name": "two_dof_lead",
        "plant": {"expr": "k/(s*(s/a + 1))", "params": {"k": [2, 6], "a": [3, 8]}},
        "frequencies": {"design": [0.1, 0.5, 1, 2, 5, 10, 50], "check": {"points": 800}},
        "check": {"plants": 300},
        "spec": [
            {"kind": "stability", "bound": 1.3},
            {"kind": "tracking", "band": [0.1, 10], "lower": LOWER, "upper": UPPER},
        ],
        "controller": {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-3, 1e4], "z": [1e-2, 1e4], "p": [1e-2, 1e4]},
        },
        "prefilter": prefilter,
        "objective": {"kind": "min_hf_gain"},
        "solver": {"seed": 0, **solver},
    }


def _tracking_excess_db(problem, design) -> float:
    """Worst excess of T_L <= |F·T| <= T_U over the family, evaluated here directly."""
    w = np.logspace(-1, 1, 400)
    P = problem.plant.resample(random=200, seed=5).response(w)
    C = design.controller.frequency_response(w)
    F = design.prefilter.frequency_response(w)
    FT = np.abs(F[None, :] * P * C[None, :] / (1 + P * C[None, :]))
    spec = problem.specs[1]
    lo, hi = spec.lower.magnitude(w), spec.upper.magnitude(w)
    return float(max(np.max(20 * np.log10(FT / hi)), np.max(20 * np.log10(lo / FT))))


def test_lead_and_first_order_prefilter_found_together():
    problem = problem_from_dict(
        _lead_problem({"structure": "1/(s/pf + 1)", "params": {"pf": [1e-2, 1e3]}})
    )
    res = run_synthesis(problem)
    assert res.design.status == "feasible" and res.certificate.passed
    assert check_design(problem, res.design, seed=4242, plants=500).passed
    assert _tracking_excess_db(problem, res.design) <= 1e-6
    # the multi-start ends on a rule it names, well before its 64 attempts
    assert res.starts.stop in ("quota", "stalled")
    assert res.starts.attempts <= problem.solver.starts + STALL_ATTEMPTS + 1


def test_prefilter_of_too_weak_a_structure_gets_its_own_reason():
    # a first-order prefilter confined to poles far below the band cannot reach T_L anywhere
    # near 1 rad/s, whatever the controller: the reason must say that, not blame C
    problem = problem_from_dict(
        _lead_problem({"structure": "1/(s/pf + 1)", "params": {"pf": [1e-3, 2e-3]}}, time_limit=15)
    )
    with pytest.raises(NotFoundError) as info:
        run_synthesis(problem)
    text = str(info.value) + " " + " ".join(map(str, info.value.report.exchange.reasons))
    assert "no prefilter of structure 1/(s/pf + 1) fits" in text
    assert "spread condition" in text


def test_prefilter_driven_to_unity_is_called_unnecessary():
    # a first-order prefilter whose pole sits on the top of its range is |F| ≈ 1 over the
    # checked band: the warning says the loop does not need it, and names the limit
    from qftsynth.synth.driver import _prefilter_warnings

    problem = problem_from_dict(
        _lead_problem({"structure": "1/(s/pf + 1)", "params": {"pf": [1e-2, 1e5]}})
    )
    (text,) = _prefilter_warnings(problem, {"pf": 1e5}, ("prefilter.pf",))
    assert "prefilter is not needed" in text and "prefilter.pf" in text
    # on a limit but far from unity (the bottom of the range) it is a real prefilter
    assert _prefilter_warnings(problem, {"pf": 1e-2}, ("prefilter.pf",)) == ()
    # near unity but not on a limit: nothing to say either
    assert _prefilter_warnings(problem, {"pf": 1e5}, ()) == ()
