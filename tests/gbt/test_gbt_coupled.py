"""The GBT az/el axes together (qftsynth.gbt.coupled, problems/mimo/gbt-azel*.toml).

Defining properties: the 2×2 surrogate reduces to the SISO surrogate without coupling; its
RGA at s = 1 is the dissertation's (2.7); the ESO law's closed-form equivalent controller
equals the python-control interconnection of its blocks; the generated problem and design
files equal the surrogate and the closed forms; the MIMO checker's verdicts agree with the
state-space closed loop built here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import control
import numpy as np
import pytest

from qftsynth import gbt
from qftsynth.design import load_design
from qftsynth.eso import total_controller
from qftsynth.gbt import coupled as cp
from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design
from qftsynth.mimo.check import plant_response, plant_sample

ROOT = Path(__file__).resolve().parents[2]
MIMO = ROOT / "problems" / "mimo"
ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
SISO_DESIGNS = (
    "gbt_az_synth",
    "gbt_el_synth",
    "gbt_az_b0_synth",
    "gbt_el_b0_synth",
    "gbt_az_thesis",
    "gbt_el_thesis",
)
W = np.logspace(-2, 2.5, 120)


def _resp(sys: control.StateSpace, w: np.ndarray = W) -> np.ndarray:
    return np.array([cp._freq(sys, 1j * x) for x in w])


def _ctrl(name: str) -> control.TransferFunction:
    return cp.equivalent_controller(
        cp.eso_loop_from_design(load_design(ROOT / "problems" / "designs" / f"{name}.json"))
    )


# ---- the 2×2 surrogate ---------------------------------------------------------------


@pytest.mark.parametrize("el", [5.0, 60.0])
def test_without_coupling_the_axes_are_the_siso_surrogate(el):
    loop = cp.coupled_position_loop(el, 0.0)
    H = _resp(loop)
    for a, ax in enumerate(("az", "el")):
        ref = _resp(gbt.position_loop(ax, el))[:, 0, :]  # encoder row: [rate_cmd, torque]
        for col, k in ((a, 0), (2 + a, 1)):
            assert np.max(np.abs(H[:, a, col] - ref[:, k]) / np.abs(ref[:, k])) < 1e-10
        assert np.max(np.abs(H[:, a, 1 - a])) == 0.0
        assert np.max(np.abs(H[:, a, 3 - a])) == 0.0


def test_coupling_reproduces_the_thesis_rga():
    """(2.7): R_12 = R_21 = −115.8516e−6 and R_11 = R_22 = 1.0001 (printed) at s = 1."""
    R = cp.structure_rga(60.0).matrix
    assert R[0, 1] == pytest.approx(cp.THESIS_RGA_OFFDIAGONAL, rel=1e-9)
    assert R[1, 0] == pytest.approx(R[0, 1], rel=1e-12)
    assert np.allclose(R.sum(axis=0), 1.0) and np.allclose(R.sum(axis=1), 1.0)
    assert round(R[0, 0], 4) == 1.0001 and round(R[1, 1], 4) == 1.0001
    eps = cp.coupling_factor()
    assert 0.0 < eps < 0.02
    # the RGA depends on the cross inertia's magnitude only
    assert np.allclose(cp.structure_rga(60.0, epsilon=-eps).matrix, R, rtol=1e-9)
    # and the structure's torque → encoder block has the double integrator of §2.1.3
    g = cp.coupled_structure(60.0)
    small = _resp(g, np.array([1e-4]))[0, 2:4, :]
    assert np.allclose(np.abs(small) * 1e-8, np.abs(np.linalg.inv([[1, eps], [eps, 1]])), rtol=1e-3)


def test_torque_path_is_the_plant_divided_by_the_velocity_pi():
    """P = G_d·diag(K_j·C_v,j): the identity behind the torque specs on S·P."""
    P, Gd = _resp(cp.position_plant(30.0)), _resp(cp.disturbance_plant(30.0))
    cal = gbt.load_data()["calibration"]
    for j, ax in enumerate(("az", "el")):
        kcv = cal[ax]["rate_gain"] * gbt.velocity_controller(ax)(1j * W)
        assert np.max(np.abs(P[:, :, j] - Gd[:, :, j] * kcv[:, None]) / np.abs(P[:, :, j])) < 1e-9


# ---- the ESO law ---------------------------------------------------------------------


@pytest.mark.parametrize("name", SISO_DESIGNS)
def test_equivalent_controller_equals_the_state_space_law(name):
    loop = cp.eso_loop_from_design(load_design(ROOT / "problems" / "designs" / f"{name}.json"))
    c_eq, c_r = cp.equivalent_controller(loop), cp.reference_controller(loop)
    ss = _resp(cp.eso_law_state_space(loop))  # inputs [r, y], output u
    s = 1j * W
    assert np.max(np.abs(ss[:, 0, 1] + c_eq(s)) / np.abs(c_eq(s))) < 1e-9
    assert np.max(np.abs(ss[:, 0, 0] - c_r(s)) / np.abs(c_r(s))) < 1e-9
    # the library's C_total (its own polynomial path) is the same controller
    tot = total_controller(loop.eso, loop.controller, loop.feedforward)
    assert np.max(np.abs(tot(s) - c_eq(s)) / np.abs(c_eq(s))) < 1e-9
    # integral action: the pole of H1' at s = 0
    assert np.min(np.abs(c_eq.poles())) < 1e-9


# ---- the generated files -------------------------------------------------------------


@pytest.mark.parametrize("fname", ["gbt-azel.toml", "gbt-azel-torque.toml"])
def test_problem_elements_equal_the_surrogate(fname):
    prob = load_mimo(MIMO / fname)
    labels, envs = plant_sample(prob)
    R = plant_response(prob, envs, W)
    for k, env in enumerate(envs):
        H = _resp(cp.position_plant(ELEVATIONS[env["_model"]]))
        assert np.max(np.abs(R[k] - H) / np.abs(H)) < 1e-7, labels[k]
    m = re.search(r"epsilon = ([0-9.e-]+)", (MIMO / fname).read_text())
    assert m and float(m.group(1)) == pytest.approx(cp.coupling_factor(), rel=1e-12)


@pytest.mark.parametrize("pair", ["gbt-azel_synth", "gbt-azel_b0_synth", "gbt-azel_thesis"])
def test_design_channels_are_the_equivalent_controllers(pair):
    md = load_mimo_design(MIMO / "designs" / f"{pair}.json")
    for ch, ax in zip(md.channels, ("az", "el"), strict=True):
        ref = _ctrl(
            json.loads((MIMO / "designs" / f"{pair}.json").read_text())["parameters"][ax]["design"]
        )
        assert np.max(np.abs(ch.frequency_response(W) - ref(1j * W)) / np.abs(ref(1j * W))) < 1e-9


# ---- the coupled loop: checker vs state space ----------------------------------------


def test_coupled_loop_is_stable_and_its_wind_rms_is_the_siso_one():
    """Every pair stabilises the 2×2 loop at every elevation (state-space eigenvalues), and
    with the coupling off the wind RMS ratio to the legacy PID is the SISO certificate's."""
    pid = []
    for ax in ("az", "el"):
        g = gbt.load_data()["controllers"]["legacy_pid"][ax]
        pid.append(
            control.tf(
                [g["Kd"] * g["N"] + g["Kp"], g["Kp"] * g["N"] + g["Ki"], g["Ki"] * g["N"]],
                [1.0, g["N"], 0.0],
            )
        )
    c = [_ctrl("gbt_az_synth"), _ctrl("gbt_el_synth")]
    worst = []
    for el in ELEVATIONS:
        assert cp.closed_loop_poles(el, c).real.max() < 0
        worst.append(cp.wind_rms(el, c, 0.0) / cp.wind_rms(el, pid, 0.0))
        coupled = cp.wind_rms(el, c)
        assert np.allclose(coupled, cp.wind_rms(el, c, 0.0), rtol=1e-5)
    worst = np.max(worst, axis=0)
    cert = [
        json.loads((ROOT / "problems" / "designs" / f"gbt_{ax}_synth.json").read_text())
        for ax in ("az", "el")
    ]
    for k in range(2):
        note = [
            s["note"] for s in cert[k]["certificate"]["specs"] if s["kind"] == "disturbance_rms"
        ][0]
        ratio = float(re.search(r"RMS ratio ([0-9.]+)", note).group(1))
        assert worst[k] == pytest.approx(ratio, abs=6e-4)


@pytest.mark.slow
def test_checker_verdicts_on_the_bundled_pairs():
    """b0-free pair: certified on the 2×2 loop; the ESO synth pair fails the coupling bound
    only; the checker's stability agrees with the state-space loop built here, and its worst
    |s_12| matches a direct evaluation on the surrogate."""
    prob = load_mimo(MIMO / "gbt-azel.toml")
    b0 = check_mimo(prob, load_mimo_design(MIMO / "designs" / "gbt-azel_b0_synth.json"))
    assert b0.passed and b0.stability.stable
    syn = check_mimo(prob, load_mimo_design(MIMO / "designs" / "gbt-azel_synth.json"))
    assert not syn.passed and syn.stability.stable
    failed = {r.label for r in syn.specs if not r.met}
    assert failed == {"s12", "s21"}
    r12 = next(r for r in syn.specs if r.label == "s12")
    c = [_ctrl("gbt_az_synth"), _ctrl("gbt_el_synth")]
    el = float(re.search(r"el(\d+)$", r12.at_plant).group(1))
    w = np.geomspace(r12.at_omega / 1.02, r12.at_omega * 1.02, 201)
    P = _resp(cp.position_plant(el), w)
    Cw = np.stack([ci(1j * w) for ci in c], axis=-1)
    S = np.linalg.inv(np.eye(2) + P * Cw[:, None, :])
    mine = 20 * np.log10(np.max(np.abs(S[:, 0, 1])) / 0.01)
    assert mine == pytest.approx(r12.worst_excess_db, abs=0.01)


# ---- the re-tune ---------------------------------------------------------------------


def test_retune_evaluator_agrees_with_the_checker_and_the_simulation():
    """The re-tune's evaluator (coarser grid) reproduces the MIMO checker's worst excesses of
    the b0 pair to 0.05 dB, and its FFT track-joint peak the time-domain simulation to 1e-4."""
    from qftsynth.gbt import coupled_design as cd

    loops = [
        cp.eso_loop_from_design(load_design(ROOT / "problems" / "designs" / f"{n}.json"))
        for n in ("gbt_az_b0_synth", "gbt_el_b0_synth")
    ]
    ev = cd.Evaluator(loops)
    ex = ev.excesses(loops, wind=False)
    # the checker's values (gbt-azel-torque.toml, docs/howto/gbt-coupled.md)
    for key, ref in {
        "t11": -1.117,
        "t22": -0.050,
        "s12": -9.380,
        "s21": -8.772,
        "sGd11": 2.077,
        "sGd22": 2.390,
    }.items():
        assert ex[key] == pytest.approx(ref, abs=0.05), key
    tj = ev.track_joint(loops)
    c = [cp.equivalent_controller(L) for L in loops]
    direct = [max(cp.track_joint_peak(e, c, a)[a] for e in (5.0, 90.0)) for a in (0, 1)]
    assert np.allclose(tj, direct, rtol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["gbt-azel_retune", "gbt-azel_retune_tj", "gbt-azel_retune_effort"]
)
def test_retuned_designs_are_certified(name):
    """The re-tuned pairs pass the 2×2 checker on gbt-azel-torque.toml and each axis passes
    the SISO checker on its b0 problem (tracking, wind, reference effort, ESO specs)."""
    from qftsynth.check import check_design
    from qftsynth.problem import load_problem

    prob = load_mimo(MIMO / "gbt-azel-torque.toml")
    cert = check_mimo(prob, load_mimo_design(MIMO / "designs" / f"{name}.json"))
    assert cert.passed, [(r.label, r.worst_excess_db) for r in cert.specs if not r.met]
    for ax in ("az", "el"):
        siso = check_design(
            load_problem(ROOT / "problems" / f"gbt_{ax}_b0.toml"),
            load_design(MIMO / "designs" / f"{name}_{ax}.json"),
        )
        assert siso.status == "pass", ax


# ---- the compare counts (stage 4) -------------------------------------------------------


def test_counts_equal_the_compare_simulations():
    """The FFT counts of qftsynth.gbt.counts on the compare's sampled loop equal the
    compare's own time-domain simulations (qftsynth.gbt.sim) to 0.2 %, for the hand design
    and the stage-4 design, and the frequency-domain bound on the step's peak rate command is
    above the simulated peak."""
    from qftsynth.gbt import model, sim
    from qftsynth.gbt.counts import COUNTS, CountEvaluator, step_peak_bound

    ev = CountEvaluator("el", elevations=(60.0,))
    plant = model.position_loop("el", 60.0)
    for f in (
        ROOT / "problems" / "designs" / "gbt_el_thesis.json",
        MIMO / "designs" / "gbt-azel_retune_effort_el.json",
    ):
        d = load_design(f)
        mine = ev.counts(cp.eso_loop_from_design(d))
        runs = {r.scenario: r.metrics for r in sim.simulate_all(plant, [sim.from_design(d)])}
        for scenario, metric in COUNTS:
            ref = getattr(runs[scenario], metric)
            assert mine[(scenario, metric)][0] == pytest.approx(ref, rel=2e-3, abs=0.02), (
                f.name,
                scenario,
                metric,
            )
        loop = cp.eso_loop_from_design(d)
        w = np.logspace(-3, 3, 20000)
        g = (
            cp.reference_controller(loop)
            * control.feedback(
                1,
                cp.equivalent_controller(loop)
                * control.ss2tf(model.siso_position_loop("el", 60.0)),
            )
        )(1j * w)
        assert step_peak_bound(g, w) >= runs["step"].peak_u * 0.99
