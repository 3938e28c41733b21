"""The design margin of tracking rows with a fixed prefilter is relative to the band's width.

Tracking bounds T_L ≤ |F·T| ≤ T_U usually both tend to 1 as ω → 0; a fixed margin of m dB
on each side then asks for |F·T| in an empty interval wherever the band is narrower than
2m (at 0.01 rad/s a new user's band was 10⁻⁴ dB wide), and every attempt that fixed the
prefilter ended "exceeds tracking by 0.03 dB at ω = 0.01 rad/s".  The rows now take at most
a quarter of the band on each side, as the spread rows and the ESO's rows do."""

from __future__ import annotations

import numpy as np
import pytest

from qftsynth.problem import problem_from_dict
from qftsynth.specs import Spec
from qftsynth.synth.driver import run_synthesis
from qftsynth.synth.formulation import excess_db, relative_margin_db, tracking_rows


def _spec() -> Spec:
    return Spec.from_mapping(
        {
            "kind": "tracking",
            "lower": "1/((s/2 + 1)*(s/3 + 1))",
            "upper": "(s/5 + 1)/((s/10)^2 + 1.2*s/10 + 1)",
            "band": [0, 10],
        }
    )


def test_fixed_prefilter_rows_leave_a_window_where_the_band_is_narrow() -> None:
    spec = _spec()
    w = np.logspace(-2, 1, 31)
    width = 20 * np.log10(spec.upper.magnitude(w) / spec.lower.magnitude(w))
    assert width[0] < 2 * 0.03  # the case: narrower than twice the margin
    P = (3.0 / (1j * w * (0.1j * w + 1)))[None, :]
    rows = tracking_rows(spec, 0, P, w, np.ones(w.size, complex), margin_db=0.03)
    upper = rows.bound[~rows.lower]
    lower = rows.bound[rows.lower]
    # at every frequency the upper row's bound stays above the lower row's
    assert bool(np.all(upper > lower))
    rel = relative_margin_db(spec.upper.magnitude(w) / spec.lower.magnitude(w), 0.03)
    np.testing.assert_allclose(20 * np.log10(upper / spec.upper.magnitude(w)), -rel, atol=1e-12)
    np.testing.assert_allclose(20 * np.log10(lower / spec.lower.magnitude(w)), rel, atol=1e-12)
    # where the band is wide the full margin applies
    assert rel[-1] == pytest.approx(0.03)


def test_the_margin_is_a_margin_a_point_at_the_band_centre_meets_the_rows() -> None:
    spec = _spec()
    w = np.logspace(-2, 1, 31)
    centre = np.sqrt(spec.upper.magnitude(w) * spec.lower.magnitude(w))
    # a "plant" whose closed loop with X = 1, Y = 1 - P is exactly the band's centre: T = P
    P = centre.astype(complex)[None, :]
    rows = tracking_rows(spec, 0, P, w, np.ones(w.size, complex), margin_db=0.03)
    ex = excess_db(rows, np.ones(w.size, complex), 1 - P[0])
    assert bool(np.all(ex <= 1e-12))


@pytest.mark.slow
def test_new_users_two_dof_lead_lag_with_a_first_order_prefilter_is_certified() -> None:
    # a new user's problem (k/(s(τs+1)), lead-lag C, F = 1/(s/wf+1), band [0, 10]): not found
    # after 300 s before, with a certified design known (C = 125.9(s/31.62+1)/(s/562.3+1),
    # F = 1/(s/2.512+1))
    data = {
        "format": "qftsynth-problem/1",
        "name": "servo-2dof",
        "plant": {
            "expr": "k/(s*(tau*s + 1))",
            "params": {"k": [2, 5], "tau": [0.05, 0.2]},
            "nominal": {"k": 2, "tau": 0.2},
        },
        "frequencies": {"design": [0.1, 0.5, 1, 2, 5, 10, 50]},
        "spec": [
            {"kind": "stability", "bound": 1.3},
            {
                "kind": "tracking",
                "lower": "1/((s/2 + 1)*(s/3 + 1))",
                "upper": "(s/5 + 1)/((s/10)^2 + 1.2*s/10 + 1)",
                "band": [0, 10],
            },
        ],
        "controller": {
            "structure": "k*(s/z + 1)/(s/p + 1)",
            "params": {"k": [0.01, 1e4], "z": [0.01, 1e3], "p": [0.1, 1e4]},
        },
        "prefilter": {"structure": "1/(s/wf + 1)", "params": {"wf": [0.1, 100]}},
        "check": {"plants": 600},
        "objective": {"kind": "min_hf_gain"},
    }
    res = run_synthesis(problem_from_dict(data), seed=0, time_limit=240)
    assert res.certificate.passed
    assert res.hf_gain_db < 20 * np.log10(125.9 * 562.3 / 31.62)
