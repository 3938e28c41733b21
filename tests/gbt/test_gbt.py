"""The GBT surrogate: I/O, poles at Table 2.1 frequencies, legacy-PID calibration, ESO stability."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qftsynth import gbt
from qftsynth.errors import InputError

ELEVATIONS = (5.0, 30.0, 60.0, 90.0)


@pytest.mark.parametrize("axis", ["az", "el"])
def test_position_loop_io(axis):
    p = gbt.position_loop(axis, 60.0)
    assert isinstance(p, control.StateSpace)
    assert p.input_labels == ["rate_cmd", "torque"]
    assert p.output_labels == ["encoder", "tip_accel"]


@pytest.mark.parametrize("axis", ["az", "el"])
def test_poles_at_table_frequencies(axis):
    table = gbt.load_data()["modes"][axis]["selected"]
    p = gbt.siso_position_loop(axis, 60.0)
    f = np.abs(p.poles()) / (2 * np.pi)
    for ft in table:
        assert np.min(np.abs(f - ft)) / ft < 0.01, (ft, np.sort(f))
    # the open-velocity-loop structure has them exactly
    fs = np.abs(gbt.structure(axis, 60.0).poles()) / (2 * np.pi)
    for ft in table:
        assert np.min(np.abs(fs - ft)) / ft < 1e-9


@pytest.mark.parametrize("axis", ["az", "el"])
def test_poles_do_not_depend_on_elevation(axis):
    a = [gbt.siso_position_loop(axis, e).A for e in ELEVATIONS]
    for m in a[1:]:
        np.testing.assert_array_equal(m, a[0])


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["az", "el"])
def test_legacy_pid_calibration(axis):
    rep = gbt.calibration_report(axis)
    assert [r["elevation"] for r in rep["rows"]] == list(ELEVATIONS)
    for r in rep["rows"]:
        assert r["pid_stable"], r
        assert r["pid_overshoot_pct"] < 40.0, r
        assert 8.0 <= r["pid_settling_s"] <= 25.0, r
        # hand-shaped ESO design of §3.2: stable everywhere, |T| in a plausible range
        assert r["eso_stable"], r
        assert r["eso_peak_T"] < 1.6, r


def test_legacy_pid_form():
    c = gbt.legacy_pid("az")
    assert c.dt == pytest.approx(0.02)
    # integrator at z = 1 and derivative-filter pole at 1/(1 + N Ts)
    poles = np.sort(np.real(c.poles()))
    np.testing.assert_allclose(poles, [1 / (1 + 4.137 * 0.02), 1.0], rtol=1e-9)
    # low-frequency gain ~ Ki/s, high-frequency gain Kp + Kd·N/(1 + N·Ts·z/(z−1)) at z = −1
    z = -1.0
    zi = z / (z - 1)
    expected = 16.33 + 4.387 * 0.02 * zi + (-3.787) * 4.137 / (1 + 4.137 * 0.02 * zi)
    assert complex(c(z)).real == pytest.approx(expected, rel=1e-9)


def test_wind_filter():
    h = gbt.wind_filter()
    assert h.num[0][0][0] == 1.0 and h.den[0][0][0] == 80.0
    assert abs(h(0)) == pytest.approx(8.778 / 93.85)


def test_family_and_interval():
    fam = gbt.position_loop_family("az")
    assert fam.elevations == ELEVATIONS and len(fam) == 4
    assert all(isinstance(p, control.StateSpace) for p in fam)
    assert fam.interval is not None and fam.interval.variant == "numerator"
    assert all(fam.interval.contains(g) for g in fam.transfer_functions)
    assert gbt.position_loop_family("el").interval is None
    w = np.logspace(-2, 2, 200)
    for p, g in zip(fam.plants, fam.transfer_functions, strict=True):
        np.testing.assert_allclose(g(1j * w), p(1j * w), rtol=1e-6)


def test_elevation_changes_the_plant():
    fam = gbt.position_loop_family("az")
    w = 2 * np.pi * np.array([0.5983, 0.8109, 1.7921])
    r = np.array([np.abs(p(1j * w)) for p in fam])
    assert np.max(np.abs(np.log(r / r[2]))) > 0.1  # visible spread at the modes


def test_bad_input():
    with pytest.raises(InputError):
        gbt.position_loop("x")
    with pytest.raises(InputError):
        gbt.position_loop("az", 200.0)
