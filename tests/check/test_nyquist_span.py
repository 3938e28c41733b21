"""The Nyquist count of a delayed loop starts below every pole *and* zero of the loop.

A PID whose integral gain is near its lower limit has a zero at ki/kp far below the plant's
poles; a grid that starts four decades below the slowest pole only begins where the loop is
not yet in its K/s² asymptote, and the winding count came out half a turn off (a stable loop
reported unstable).  The reference here is python-control: the closed-loop poles of the loop
with a high-order Padé approximation of the delay.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import design_from_dict
from qftsynth.problem import problem_from_dict

PLANT = {"k": 5.0, "tau": 0.05, "b": 20.0, "c": 60.0, "td": 0.0033333}
SLOW_ZERO = "k*exp(-td*s)/(s*(tau*s + 1)*(s/b + 1)*(s/c + 1))"
RESONANT = {"k": 1.0, "wn": 100.0, "z": 0.0005, "td": 0.001}
RESONANCE = "k*exp(-td*s)/(s*(s^2/wn^2 + 2*z*s/wn + 1))"


def _problem(expr: str = SLOW_ZERO, params: dict = PLANT) -> object:
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "delayed-loop",
            "plant": {"expr": expr, "params": dict(params)},
            "frequencies": {"design": [0.1, 1, 10, 100]},
            "spec": [{"kind": "stability", "bound": 1.3}],
        }
    )


def _design(num: list[float], den: list[float]) -> object:
    return design_from_dict(
        {"format": "qftsynth-design/1", "name": "pid", "controller": {"num": num, "den": den}}
    )


def _pade_stable(
    num: list[float], den: list[float], rational=None, td: float = PLANT["td"]
) -> bool:
    """Closed-loop stability of rational(s)·e^(−td·s)·C with a tenth-order Padé delay."""
    s = control.tf("s")
    if rational is None:
        k, tau, b, c = (PLANT[x] for x in ("k", "tau", "b", "c"))
        rational = k / (s * (tau * s + 1) * (s / b + 1) * (s / c + 1))
    pn, pd = control.pade(td, 10)
    L = rational * control.tf(pn, pd) * control.tf(num, den)
    return bool(np.all(control.feedback(L, 1).poles().real < 0))


@pytest.mark.parametrize(
    "num,den",
    [
        # kd·s² + kp·s + ki over s(s + 50), ki = 0.001·50: a zero at about -0.0012 rad/s
        ([5.16, 40.501, 0.05], [1.0, 50.0, 0.0]),
        # the same with a usual integral gain (zero near -0.6 rad/s)
        ([5.16, 40.501, 25.0], [1.0, 50.0, 0.0]),
        # ten times the gain: unstable (the count must still see it)
        ([51.6, 405.01, 0.5], [1.0, 50.0, 0.0]),
    ],
)
def test_delayed_loop_verdict_agrees_with_pade_poles(num, den):
    cert = check_design(_problem(), _design(num, den))
    assert cert.stable == _pade_stable(num, den)


def test_the_slow_zero_case_is_stable():
    # the case that was reported unstable
    assert _pade_stable([5.16, 40.501, 0.05], [1.0, 50.0, 0.0])
    assert check_design(_problem(), _design([5.16, 40.501, 0.05], [1.0, 50.0, 0.0])).stable


def _resonant_pade_stable(num: list[float], den: list[float]) -> bool:
    k, wn, z = (RESONANT[x] for x in ("k", "wn", "z"))
    s = control.tf("s")
    return _pade_stable(num, den, k / (s * (s**2 / wn**2 + 2 * z * s / wn + 1)), td=RESONANT["td"])


@pytest.mark.parametrize("g", [0.0912, 0.103, 0.130, 0.146])
@pytest.mark.parametrize("ki", [1e-6, 1e-3])
def test_a_resonance_narrower_than_the_log_grid_is_not_missed(g, ki):
    # damping 0.0005: the resonance (relative width 2ζ = 0.001) is narrower than the log
    # grid's step once a slow PI zero widens the span; its circle around −1 must be seen
    num, den = [g, g * ki], [1.0, 0.0]
    cert = check_design(_problem(RESONANCE, RESONANT), _design(num, den))
    assert cert.stable == _resonant_pade_stable(num, den)
