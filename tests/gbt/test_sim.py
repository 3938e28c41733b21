"""Tests of qftsynth.gbt.sim on a stand-in for the GBT position loop."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from qftsynth.errors import InputError
from qftsynth.eso import ExtendedStateObserver
from qftsynth.gbt.model import pid_backward_euler
from qftsynth.gbt.sim import (
    TS,
    EsoDesign,
    TwoDofDesign,
    closed_loop,
    comparison_table,
    controller_block,
    format_comparison_table,
    from_design,
    legacy_pid,
    simulate_all,
    simulate_step,
    simulate_track_joint,
    simulate_wind,
    step_metrics,
    track_joint_torque,
    wind_torque,
)

s = control.tf("s")
K_PLANT = 0.05


def standin_plant(K: float = K_PLANT, pole: float = 20.0, g: float = 0.2) -> control.StateSpace:
    """rate_cmd → encoder = K/(s(s/pole + 1)); torque enters the velocity state.

    States θ, θ̇: θ̈ = pole·(K·rate_cmd − θ̇) + g·torque; tip_accel = θ̈ (a direct term).
    """
    A = [[0.0, 1.0], [0.0, -pole]]
    B = [[0.0, 0.0], [pole * K, g]]
    C = [[1.0, 0.0], [0.0, -pole]]
    D = [[0.0, 0.0], [pole * K, g]]
    return control.ss(A, B, C, D, inputs=["rate_cmd", "torque"], outputs=["encoder", "tip_accel"])


def eso_case(order: int) -> tuple[control.StateSpace, EsoDesign]:
    """A plant and a stabilising ESO design whose model y⁽ⁿ⁾ = f + b0·u fits it below ω0."""
    F = 1 / (s / 0.52 + 1)
    if order == 1:
        # K/(s(s/20+1)) ≈ K/s below 20 rad/s: first-order model, b0 = K; P_e ≈ K/s
        P, b0 = standin_plant(pole=20.0), K_PLANT
        Co = 1.0 / b0 * (s / 2 + 1) / (s / 10 + 1)
    else:
        # K/(s(s/0.5+1)) ≈ 0.5K/s² above 0.5 rad/s: second-order model, b0 = 0.5K
        P, b0 = standin_plant(pole=0.5), 0.5 * K_PLANT
        Co = 0.3 / b0 * (s / 0.3 + 1) / (s / 4.3 + 1)
    return P, EsoDesign(f"eso{order}", ExtendedStateObserver(order, b0, 4.0), Co, 1.0, F)


def pi_design() -> TwoDofDesign:
    return TwoDofDesign("pi", 4.0 * (s + 0.2) / s / (s / 50 + 1), 1 / (s / 2 + 1))


def test_pid_backward_euler_matches_definition():
    Kp, Ki, Kd, N = 16.33, 4.387, -3.787, 4.137
    C = pid_backward_euler(Kp, Ki, Kd, N)
    assert C.dt == TS
    z = np.exp(1j * np.linspace(0.01, 3.0, 20))
    integ = TS * z / (z - 1)
    ref = Kp + Ki * integ + Kd * N / (1 + N * integ)
    np.testing.assert_allclose(C(z), ref, rtol=1e-10)
    el = legacy_pid("el").controller
    integ_el = TS * z / (z - 1)
    np.testing.assert_allclose(
        el(z), 35.688 + 12.3568 * integ_el - 8.2554 * 4.137 / (1 + 4.137 * integ_el), rtol=1e-10
    )
    with pytest.raises(InputError):
        legacy_pid("x")


def test_controller_block_interface_and_law():
    d = pi_design()
    K = controller_block(d)
    assert K.input_labels == ["r", "y"] and K.output_labels == ["u"] and K.dt == TS
    w = np.logspace(-2, 1, 10)
    z = np.exp(1j * w * TS)
    Cd = control.sample_system(d.controller, TS, "tustin")
    Fd = control.sample_system(d.prefilter, TS, "tustin")
    fr = K(z)
    np.testing.assert_allclose(fr[0, 0], Cd(z) * Fd(z), rtol=1e-8)
    np.testing.assert_allclose(fr[0, 1], -Cd(z), rtol=1e-8)


@pytest.mark.parametrize("case", ["pi", "eso1", "eso2", "pid"])
def test_integrating_loops_track_steps(case):
    if case == "pi":
        P, design = standin_plant(), pi_design()
    elif case == "pid":
        P, design = standin_plant(K=0.1, pole=5.0), legacy_pid("az")
    else:
        P, design = eso_case(int(case[-1]))
    cl = closed_loop(P, design)
    assert np.all(np.abs(cl.poles()) < 1)
    res = simulate_step(P, design, duration=120.0)
    assert abs(res.encoder[-1] - 1.0) < 1e-3
    # DC gain r → encoder of the discrete closed loop is 1 for an integrating loop
    assert abs(np.real(cl(1.0 + 0j)[0, 0]) - 1.0) < 1e-9


@pytest.mark.parametrize("order", [1, 2])
def test_eso_closed_loop_poles_inside_unit_circle(order):
    P, d = eso_case(order)
    cl = closed_loop(P, d)
    poles = cl.poles()
    assert cl.nstates == 2 + (order + 1) + 1 + 1  # plant + observer + C_o + F
    assert np.max(np.abs(poles)) < 1
    # the continuous loop P·C_total is stable as well
    from qftsynth.eso import total_controller

    Pry = control.tf(control.ss(P.A, P.B[:, [0]], P.C[[0], :], 0))
    ct = control.feedback(Pry * total_controller(d.eso, d.controller, d.feedforward), 1)
    assert np.max(ct.poles().real) < 0


def test_simulation_equals_feedback_reference():
    P = standin_plant()
    d = pi_design()
    res = simulate_step(P, d, duration=20.0)
    Pd = control.sample_system(control.ss(P.A, P.B[:, [0]], P.C[[0], :], [[0.0]]), TS, "zoh")
    Cd = control.sample_system(d.controller, TS, "tustin")
    Fd = control.sample_system(d.prefilter, TS, "tustin")
    ref = control.feedback(Pd * Cd, 1) * Fd
    y = control.forced_response(ref, res.t, res.r).outputs
    np.testing.assert_allclose(res.encoder, y, atol=1e-10, rtol=1e-8)
    # the torque path: encoder = P_τ/(1 + P·C) τ
    tj = simulate_track_joint(P, d, duration=20.0)
    Ptd = control.sample_system(control.ss(P.A, P.B[:, [1]], P.C[[0], :], [[0.0]]), TS, "zoh")
    yd = control.forced_response(Ptd * control.feedback(1, Pd * Cd), tj.t, tj.torque).outputs
    np.testing.assert_allclose(tj.encoder, yd, atol=1e-12, rtol=1e-7)


def test_eso_simulation_equals_references():
    P, d = eso_case(2)
    res = simulate_step(P, d, duration=30.0)
    K = controller_block(d)
    Kr = control.ss(K.A, K.B[:, [0]], K.C, K.D[:, [0]], TS)
    Ky = control.ss(K.A, K.B[:, [1]], K.C, K.D[:, [1]], TS)
    Pd = control.sample_system(control.ss(P.A, P.B[:, [0]], P.C[[0], :], [[0.0]]), TS, "zoh")
    # y = Pd·(Kr·r + Ky·y)  ⇒  y = Pd/(1 − Pd·Ky) · Kr·r  (u = Kr·r + Ky·y, Ky = −C_total)
    ref = control.feedback(Pd, Ky, sign=1) * Kr
    y = control.forced_response(ref, res.t, res.r).outputs
    np.testing.assert_allclose(res.encoder, y, atol=1e-9)
    # ... and the continuous-time ESO loop T = P·H1'F_oC_oF/(1 + P·C_total) agrees to the
    # accuracy of sampling at Ts = 0.02 s
    from qftsynth.eso import prefilter_path, total_controller

    Pc = control.tf(control.ss(P.A, P.B[:, [0]], P.C[[0], :], [[0.0]]))
    T = control.feedback(
        Pc * total_controller(d.eso, d.controller, d.feedforward), 1
    ) * control.minreal(
        prefilter_path(d.eso, d.controller, d.feedforward, d.prefilter)
        / total_controller(d.eso, d.controller, d.feedforward),
        verbose=False,
    )
    yc = control.forced_response(T, res.t, res.r).outputs
    assert np.max(np.abs(res.encoder - yc)) < 0.02


def test_step_metrics_on_synthetic_signals():
    t = np.arange(0, 10.0, 0.01)
    y = 1 - np.exp(-t)  # first order: no overshoot, 2 % settling at ln(50) = 3.912 s
    m = step_metrics(t, y)
    assert m.overshoot_pct == 0.0
    assert abs(m.settling_time_s - math.log(50)) < 0.011
    y2 = np.where(t < 1, t * 1.25, 1.0)  # rises to 1.25 then jumps to 1: 25 % overshoot
    y2[(t > 0.9) & (t < 1.0)] = 1.25
    m2 = step_metrics(t, y2)
    assert abs(m2.overshoot_pct - 25.0) < 1e-9
    assert abs(m2.settling_time_s - 1.0) < 0.011
    assert step_metrics(t, np.full_like(t, 1.5)).settling_time_s == math.inf
    assert step_metrics(t, np.ones_like(t)).settling_time_s == 0.0
    neg = step_metrics(t, -1.1 * np.ones_like(t), target=-1.0)
    assert abs(neg.overshoot_pct - 10.0) < 1e-9
    with pytest.raises(InputError):
        step_metrics(t, y, target=0.0)


def test_track_joint_shape():
    t = np.arange(0, 4.0, 0.001)
    tau = track_joint_torque(t, amplitude=2.0)
    assert tau[0] == 0 and abs(tau.max() - 2.0) < 1e-12
    assert np.all(tau[(t > 1.5) & (t < 2.0)] == 2.0)
    assert np.all(tau[t > 2.5] == 0)
    assert np.max(np.abs(np.diff(tau))) < 2.0 * np.pi / 2 / 0.5 * 0.001 * 1.01  # smooth
    with pytest.raises(InputError):
        track_joint_torque(t, rise=0.0)


def test_wind_deterministic_per_seed_and_metrics():
    a, b, c = wind_torque(500, seed=3), wind_torque(500, seed=3), wind_torque(500, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    P = standin_plant()
    d = pi_design()
    r1 = simulate_wind(P, d, seed=7, duration=60.0, warmup=20.0)
    r2 = simulate_wind(P, d, seed=7, duration=60.0, warmup=20.0)
    assert r1.metrics == r2.metrics
    np.testing.assert_array_equal(r1.encoder, r2.encoder)
    assert r1.t.size == 3001
    m = r1.metrics
    assert math.isclose(m.rms_encoder_error, float(np.sqrt(np.mean(r1.encoder**2))))
    assert math.isclose(m.peak_u, float(np.max(np.abs(r1.u))))
    assert m.rms_u <= m.peak_u


def test_comparison_table_percentages():
    P = standin_plant()
    res = simulate_all(P, [pi_design(), eso_case(1)[1]], seed=0, case="standin")
    assert len(res) == 6
    rows = comparison_table(res, "pi")
    assert {r.scenario for r in rows} == {"step", "track_joint", "wind"}
    for r in rows:
        assert r.change_pct["pi"] == 0.0 or math.isnan(r.change_pct["pi"])
        v, ref = r.values["eso1"], r.values["pi"]
        if ref and math.isfinite(ref) and math.isfinite(v):
            assert math.isclose(r.change_pct["eso1"], 100 * (v - ref) / abs(ref))
    text = format_comparison_table(rows)
    assert text.startswith("| case | scenario | metric | pi | eso1 |")
    with pytest.raises(InputError):
        comparison_table(res, "nope")


def test_plant_validation():
    d = pi_design()
    with pytest.raises(InputError):
        closed_loop(control.ss(-1, 1, 1, 0), d)
    with pytest.raises(InputError):
        closed_loop(control.sample_system(standin_plant(), TS), d)
    bad = TwoDofDesign("bad", control.tf([1], [1, 0.5], 0.01))
    with pytest.raises(InputError):
        closed_loop(standin_plant(), bad)


def test_from_design_file_objects():
    from qftsynth.design import Design, RationalFunction
    from qftsynth.design import EsoDesign as FileEso

    P, d = eso_case(2)
    rf = RationalFunction.from_control
    file_design = Design(
        problem="standin",
        controller=rf(d.controller),
        prefilter=rf(d.prefilter),
        eso=FileEso(2, d.eso.b0, d.eso.omega0, rf(control.tf([1.0], [1.0]))),
        name="eso2",
    )
    sd = from_design(file_design)
    assert isinstance(sd, EsoDesign) and sd.eso == d.eso and sd.name == "eso2"
    a, b = simulate_step(P, d, duration=10.0), simulate_step(P, sd, duration=10.0)
    np.testing.assert_allclose(a.encoder, b.encoder, atol=1e-10)
    pid = Design(problem="standin", controller=rf(legacy_pid("az").controller))
    sp = from_design(pid, name="pid")
    assert isinstance(sp, TwoDofDesign) and sp.controller.dt == TS
    with pytest.raises(InputError):
        from_design(object())
