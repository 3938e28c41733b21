"""The Nyquist count of a measured member is undecided where the data do not fix its winding:
a phase step of more than 90° between adjacent measured points while |L| is not small
(qftsynth.check._nyquist._measured_phase_step)."""

from __future__ import annotations

import numpy as np

from qftsynth.check import measured_loop_verdicts


def _member(level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A measured member on 1..100 rad/s, 0.1 in magnitude but ``level`` between the two
    measured points 1.9 and 2.1 rad/s, where its phase goes from 0 to −120°; the checker's
    dense grid runs the shorter arc between them in 12° steps."""
    measured = np.concatenate([np.geomspace(1, 1.9, 6), np.geomspace(2.1, 100, 30)])
    between = np.geomspace(1.9, 2.1, 12)[1:-1]
    omega = np.sort(np.concatenate([measured, between]))
    phase = np.where(omega <= 1.9, 0.0, -120.0)
    inside = (omega > 1.9) & (omega < 2.1)
    phase[inside] = -120.0 * np.arange(1, inside.sum() + 1) / (inside.sum() + 1)
    mag = np.where((omega >= 1.9) & (omega <= 2.1), level, 0.1)
    P = (mag * np.exp(1j * np.radians(phase)))[None, :]
    return P, omega, measured


def test_a_phase_step_where_the_loop_is_large_leaves_the_count_undecided():
    P, omega, measured = _member(10.0)
    one = np.array([1.0])
    bad, why = measured_loop_verdicts(P, P, omega, one, one, measured)
    assert bad[0] and "measured phase steps by 120°" in why[0]
    # without the measured points the count sees only the dense, smooth grid and decides
    bad, why = measured_loop_verdicts(P, P, omega, one, one)
    assert not why[0]


def test_the_same_step_where_the_loop_is_small_is_decided():
    P, omega, measured = _member(0.3)
    one = np.array([1.0])
    bad, why = measured_loop_verdicts(P, P, omega, one, one, measured)
    assert not why[0] and not bad[0]
