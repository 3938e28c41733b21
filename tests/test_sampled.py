"""Sampled-data problems (``[controller] dt``): ZOH plant, w-plane equivalence, the sampled-loop
check, validation, and synthesis of a discrete controller.

The defining properties are checked against python-control directly: the ZOH discretisation
(``sample_system``), the discrete loop's frequency response and its closed-loop poles.
"""

import copy
import math
from pathlib import Path

import control
import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.compare import discretised
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.plants import RationalModel
from qftsynth.problem import problem_from_dict
from qftsynth.sampling import (
    delay_samples,
    discrete_to_w,
    tustin,
    unwarp,
    w_from_discrete,
    warp,
    zoh_batch,
    zoh_sampled,
)
from qftsynth.synth.sampled import to_discrete, w_plane_problem

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01

BASE = {
    "format": "qftsynth-problem/1",
    "name": "sd",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 4], "a": [1, 3]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10], "check": {"points": 400}},
    "spec": [
        {"kind": "stability", "bound": 1.3},
        {"kind": "output_disturbance", "bound": "s/(s+0.5)", "band": [0, 1]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [0.1, 1e3], "z": [0.1, 100], "p": [1, 1e3]},
        "dt": DT,
        "compute_delay": 1,
    },
    "check": {"plants": 30},
}

LEAD_C = ([2.0 / 1.0, 2.0], [1.0 / 20, 1.0])  # 2(s+1)/(s/20+1), continuous


def _problem(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return problem_from_dict(d)


def _controller(**kv):
    c = dict(BASE["controller"])
    c.update(kv)
    return {k: v for k, v in c.items() if v is not None}


# -- the ZOH plant and the w-plane --------------------------------------------------------


def test_batched_zoh_equals_python_control():
    nums = [np.array([3.0]), np.array([2.0, 1.0]), np.array([1.0, 0.5, 4.0])]
    dens = [np.array([1.0, 3.0, 0.0]), np.array([0.5, 2.0, 7.0]), np.array([1.0, 0.2, 25.0])]
    w = np.logspace(-2, math.log10(0.99 * math.pi / DT), 50)
    for (nd, dd), n, d in zip(zoh_batch(nums, dens, DT), nums, dens, strict=True):
        ref = control.sample_system(control.tf(n, d), DT, method="zoh")
        want = np.asarray(control.frequency_response(ref, w).complex).ravel()
        got = np.polyval(nd, np.exp(1j * w * DT)) / np.polyval(dd, np.exp(1j * w * DT))
        assert np.max(np.abs(got - want) / np.abs(want)) < 1e-9


@pytest.mark.parametrize("k", [0, 2])
def test_w_plane_plant_is_the_sampled_plant_at_warped_frequencies(k):
    m = RationalModel(np.array([5.0]), np.polymul([1, 1], [1, 8]))
    Pd = zoh_sampled(m, DT, k)
    w = np.logspace(-2, math.log10(0.999 * math.pi / DT), 60)
    nu = warp(w, DT)
    want = np.asarray(control.frequency_response(Pd, w).complex).ravel()
    # state-space route and coefficient route agree with each other and with P_d(e^{jωTs})
    via_ss = np.asarray(control.frequency_response(discrete_to_w(Pd), nu).complex).ravel()
    ((nd, dd),) = zoh_batch([m.num], [m.den], DT)
    nw, dw = w_from_discrete(nd, dd, k, DT)
    via_tf = np.polyval(nw, 1j * nu) / np.polyval(dw, 1j * nu)
    for got in (via_ss, via_tf):
        assert np.max(np.abs(got - want) / np.abs(want)) < 1e-8
    assert np.allclose(unwarp(nu, DT), w)


def test_w_plane_stability_is_unit_circle_stability():
    # C_w stabilises P_w exactly when Tustin(C_w) stabilises P_d (poles map by the bilinear map)
    m = RationalModel(np.array([4.0]), np.array([1.0, 2.0, 0.0]))
    Pd = zoh_sampled(m, DT, 1)
    Pw = discrete_to_w(Pd)
    for gain in (0.5, 5.0, 40.0, 200.0, 2000.0):
        cw = control.tf([gain / 2, gain], [1 / 50, 1])
        n, d = tustin(cw.num[0][0], cw.den[0][0], DT)
        zp = np.linalg.eigvals(control.feedback(Pd * control.ss(control.tf(n, d, DT)), 1).A)
        sp = np.linalg.eigvals(control.feedback(Pw * control.ss(cw), 1).A)
        assert bool(np.all(np.abs(zp) < 1)) == bool(np.all(sp.real < 0)), gain


def test_sampled_plant_set_responses_and_models():
    p = _problem()
    sample = p.plant.resample(random=10, seed=3)
    assert sample.sampling == p.sampling and sample.sampling.compute_delay == 1
    w = np.logspace(-1, math.log10(math.pi / DT), 30)
    R = sample.response(w)
    for i, m in enumerate(sample.rational_models()):
        assert m.delay == pytest.approx(DT)  # the computational delay, one sample
        ref = control.sample_system(control.tf(m.num, m.den), DT, method="zoh")
        ref = ref * control.tf([1], [1, 0], DT)
        want = np.asarray(control.frequency_response(ref, w).complex).ravel()
        assert np.max(np.abs(R[i] - want) / np.abs(want)) < 1e-9


# -- the sampled problem and its checker ----------------------------------------------------


def test_problem_lives_below_nyquist():
    p = _problem()
    assert p.sampling.dt == DT and p.sampling.nyquist == pytest.approx(math.pi / DT)
    assert p.check.omega_max == pytest.approx(math.pi / DT)  # default grid end clipped
    wp = w_plane_problem(p)
    assert wp.sampling is None
    assert wp.design_frequencies == pytest.approx(tuple(warp([0.1, 1, 10], DT)))
    # bounds are read at the physical frequency: |W(ω(ν))|
    nu = warp(np.array([0.05, 0.5]), DT)
    assert wp.specs[1].bound.magnitude(nu) == pytest.approx(
        p.specs[1].bound.magnitude(np.array([0.05, 0.5]))
    )
    assert wp.specs[1].band == pytest.approx((0.0, float(warp(1.0, DT))))
    # a spec without band, and an open band, end at the Nyquist frequency = ν = ∞
    q = _problem(spec=[{"kind": "stability", "bound": 1.3, "band": [50, "inf"]}])
    assert w_plane_problem(q).specs[0].band[1] == math.inf


def _tustin_design(p):
    d = Design(problem="sd", controller=RationalFunction.from_arrays(*LEAD_C), name="lead")
    return discretised(p, d)


def test_check_on_the_sampled_loop_matches_python_control():
    p = _problem(check={"plants": 4, "refine": False})
    d = _tustin_design(p)
    assert d.controller.dt == DT and d.name == "lead (Tustin)"
    cert = check_design(p, d)
    assert any("sampled loop" in n for n in cert.notes)
    assert cert.omega_range[1] == pytest.approx(math.pi / DT)
    sample = p.plant.resample(random=4, seed=p.check.seed)
    C = d.controller.to_control()
    w = np.logspace(math.log10(cert.omega_range[0]), math.log10(math.pi / DT), 3000)
    worst_t, worst_s, stable = -np.inf, -np.inf, True
    for m in sample.rational_models():
        Pd = control.sample_system(control.tf(m.num, m.den), DT, method="zoh")
        L = Pd * control.tf([1], [1, 0], DT) * C
        T = np.asarray(control.frequency_response(control.feedback(L, 1), w).complex).ravel()
        S = 1 - T
        worst_t = max(worst_t, 20 * np.log10(np.max(np.abs(T)) / 1.3))
        band = w <= 1
        wb = np.abs(w[band] / np.sqrt(w[band] ** 2 + 0.25))
        worst_s = max(worst_s, np.max(20 * np.log10(np.abs(S[band]) / wb)))
        stable &= bool(np.all(np.abs(control.poles(control.feedback(L, 1))) < 1))
    assert cert.specs[0].worst_excess_db == pytest.approx(worst_t, abs=0.02)
    assert cert.specs[1].worst_excess_db == pytest.approx(worst_s, abs=0.02)
    assert cert.stable == stable
    assert "discrete closed-loop poles" in cert.stability_method


def test_continuous_design_on_a_sampled_problem_is_refused_with_the_key():
    p = _problem()
    d = Design(problem="sd", controller=RationalFunction.from_arrays(*LEAD_C))
    with pytest.raises(InputError) as e:
        check_design(p, d)
    assert e.value.key == "controller.dt" and "sampled-data" in e.value.reason
    wrong = Design(problem="sd", controller=RationalFunction.from_arrays([1.0], [1.0], 0.02))
    with pytest.raises(InputError, match="dt = 0.02"):
        check_design(p, wrong)


def test_w_plane_design_maps_to_the_same_loop():
    cw = Design(problem="sd", controller=RationalFunction.from_arrays(*LEAD_C))
    cz = to_discrete(cw, DT)
    assert cz.controller.dt == DT and cz.parameters["w_plane_dt"] == DT
    w = np.logspace(-1, 2.4, 40)
    assert np.allclose(
        cz.controller.frequency_response(w),
        cw.controller.frequency_response(warp(w, DT)),
        rtol=1e-9,
    )


# -- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, key, reason",
    [
        ({"controller": _controller(dt=-0.01)}, "controller.dt", "positive"),
        ({"controller": _controller(dt=True)}, "controller.dt", "number"),
        ({"controller": _controller(dt="0.01")}, "controller.dt", "number"),
        ({"controller": _controller(dt=1e-12)}, "controller.dt", "plausible"),
        ({"controller": _controller(dt=None)}, "controller.compute_delay", "needs the sample time"),
        ({"controller": _controller(compute_delay=-1)}, "controller.compute_delay", "0 to 100"),
        ({"controller": _controller(compute_delay=1.5)}, "controller.compute_delay", "integer"),
        ({"frequencies": {"design": [0.1, 1, 400]}}, "frequencies.design", "Nyquist"),
        (
            {"spec": [{"kind": "stability", "bound": 1.3, "band": [0, 500]}]},
            "spec[0].band",
            "Nyquist",
        ),
        (
            {"spec": [{"kind": "stability", "bound": 1.3, "band": [400, "inf"]}]},
            "spec[0].band",
            "Nyquist",
        ),
        ({"sensor": {"expr": "1/(s/100+1)"}}, "controller.dt", "sensor"),
        (
            {"spec": [{"kind": "general", "bound": 2, "a": "0", "b": "P", "c": "1", "d": "P"}]},
            "spec[0].kind",
            "general",
        ),
        ({"plant": {"expr": "exp(-0.015*s)/(s+1)"}}, "plant.expr", "0.015 s is not a multiple"),
        (
            {"plant": {"expr": "1/(s+1)", "uncertainty": {"kind": "additive", "weight": 0.1}}},
            "plant.uncertainty",
            "rational plant members",
        ),
        (
            {
                "eso": {
                    "order": 2,
                    "b0": 1.0,
                    "omega0": 5.0,
                    "spec": [{"kind": "eso_sensitivity", "bound": 2, "band": [0, 1000]}],
                }
            },
            "eso.spec[0].band",
            "Nyquist",
        ),
    ],
)
def test_malformed_sampled_keys_name_the_key(changes, key, reason):
    with pytest.raises(InputError) as e:
        _problem(**changes)
    assert e.value.key == key, str(e.value)
    assert reason in str(e.value)


def test_cli_exits_2_with_file_key_reason(tmp_path, capsys):
    from qftsynth.cli import main

    f = tmp_path / "bad.toml"
    f.write_text(
        (ROOT / "problems" / "toolbox_ex1_sampled.toml")
        .read_text()
        .replace("compute_delay = 1", "compute_delay = -3")
    )
    code = main(["check", str(f), str(ROOT / "problems" / "designs" / "toolbox_ex1_manual.json")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"{f}: controller.compute_delay:" in err and "Traceback" not in err


def test_bundled_problem_loads():
    from qftsynth.problem import load_problem

    p = load_problem(ROOT / "problems" / "toolbox_ex1_sampled.toml")
    assert p.sampling is not None and p.plant.sampling == p.sampling


# -- synthesis ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_synthesis_returns_a_certified_discrete_controller():
    from qftsynth.synth.driver import run_synthesis

    p = _problem(solver={"time_limit": 60, "starts": 1})
    res = run_synthesis(p)
    d = res.design
    assert d.status == "feasible" and d.controller.dt == DT
    assert (
        res.certificate.passed and "discrete closed-loop poles" in res.certificate.stability_method
    )
    # an independent re-check on a fresh plant sample and a denser grid passes too
    again = check_design(p, d, seed=7, plants=60, points=1500)
    assert again.passed
    # and its closed loops, built with python-control, are stable inside the unit circle
    for m in p.plant.resample(random=5, seed=11).rational_models():
        Pd = control.sample_system(control.tf(m.num, m.den), DT, method="zoh")
        cl = control.feedback(Pd * control.tf([1], [1, 0], DT) * d.controller.to_control(), 1)
        assert np.all(np.abs(control.poles(cl)) < 1)
    assert delay_samples(0.03, DT) == 3


def test_bundled_discrete_design_passes_where_the_tustin_hand_design_fails():
    """Toolbox example 1 at Ts = 2 ms, one sample of computational delay: the bundled discrete
    synthesis passes on the sampled loop; the manual's continuous design, discretised by
    Tustin, exceeds |T| <= 1.2 by 2.80 dB (full check: +2.797 dB at 89.4 rad/s)."""
    from qftsynth.design import load_design
    from qftsynth.problem import load_problem

    p = load_problem(ROOT / "problems" / "toolbox_ex1_sampled.toml")
    disc = load_design(ROOT / "problems" / "designs" / "toolbox_ex1_sampled_synth.json")
    manual = discretised(p, load_design(ROOT / "problems" / "designs" / "toolbox_ex1_manual.json"))
    ok = check_design(p, disc, plants=20, points=600)
    assert ok.passed, [(r.name, r.worst_excess_db) for r in ok.specs]
    bad = check_design(p, manual, plants=20, points=600)
    assert not bad.passed and bad.stable
    assert bad.specs[0].worst_excess_db == pytest.approx(2.797, abs=0.05)


@pytest.mark.slow
def test_gbt_az_at_50_hz_discrete_synthesis_and_the_legacy_pid():
    """The GBT azimuth loop at Ts = 0.02 s (no ESO): the bundled discrete synthesis passes on
    the sampled loop; the legacy PID (3.17), discrete at the same Ts, is stable but exceeds
    |T| <= 1.3 by 0.41 dB and, without a prefilter, tracking (3.19) by 0.98 dB."""
    import tomllib

    from qftsynth.design import load_design
    from qftsynth.problem import load_problem

    path = ROOT / "problems" / "gbt_az_sampled.toml"
    from test_timespecs import same_plant

    same = tomllib.loads((ROOT / "problems" / "gbt_az.toml").read_text())["plant"]
    assert same_plant(tomllib.loads(path.read_text())["plant"], same)
    p = load_problem(path)
    syn = check_design(p, load_design(ROOT / "problems" / "designs" / "gbt_az_sampled_synth.json"))
    assert syn.passed
    pid = check_design(p, load_design(ROOT / "problems" / "designs" / "gbt_az_legacy_pid.json"))
    assert pid.stable and not pid.passed
    assert pid.specs[0].worst_excess_db == pytest.approx(0.41, abs=0.02)
    assert pid.specs[1].worst_excess_db == pytest.approx(0.98, abs=0.02)
    assert pid.prefilter_realisability[0].realisable


def test_model_list_with_per_member_bounds_is_sampled_and_warped_per_member():
    d = copy.deepcopy(BASE)
    d["plant"] = {"models": ["1/(s*(s+1))", "3/(s*(s+2))"], "names": ["a", "b"]}
    d["spec"] = [{"kind": "stability", "bound": [1.3, 1.5]}]
    p = problem_from_dict(d)
    wp = w_plane_problem(p)
    assert wp.plant.labels == ("a", "b") and wp.plant.model_count == 2
    nu = warp(np.array([1.0, 50.0]), DT)
    assert np.allclose(
        wp.specs[0].bound.magnitude_for(nu, np.array([0, 1])), [[1.3, 1.3], [1.5, 1.5]]
    )
    # the w-plane members are the sampled members at the warped frequencies
    w = np.array([0.5, 20.0, 250.0])
    assert np.allclose(wp.plant.response(warp(w, DT)), p.plant.response(w), rtol=1e-9)
    cert = check_design(p, _tustin_design(p))
    assert cert.specs[0].at_plant in ("a", "b")


# -- discrete ESO designs (the GBT problems at 50 Hz) --------------------------------------


def test_gbt_eso_sampled_problems_are_the_gbt_problems_at_50_hz():
    import tomllib

    from test_timespecs import same_plant

    # the dissertation's (3.18)/(3.19) problem at 50 Hz: same surrogate plant (up to the
    # round-off of regenerating it), ESO, structures, frequencies and specs; the continuous
    # problems have since gained the wind constraint and the min_peak_effort objective
    for ax in ("az", "el"):
        a = tomllib.loads((ROOT / "problems" / f"gbt_{ax}.toml").read_text())
        b = tomllib.loads((ROOT / "problems" / f"gbt_{ax}_eso_sampled.toml").read_text())
        assert b["controller"].pop("dt") == 0.02
        assert b.pop("name") == f"gbt_{ax}_eso_sampled" and a.pop("name") == f"gbt_{ax}"
        assert same_plant(a.pop("plant"), b.pop("plant"))
        assert [s for s in a.pop("spec") if s["kind"] != "disturbance_rms"] == b.pop("spec")
        for key in ("objective", "solver", "description"):
            a.pop(key, None), b.pop(key, None)
        assert a == b


def test_discrete_eso_design_is_the_simulators_law_and_round_trips(tmp_path):
    from qftsynth.design import design_from_dict, load_design, save_design
    from qftsynth.eso import ExtendedStateObserver, discrete_eso_controller
    from qftsynth.problem import load_problem

    p = load_problem(ROOT / "problems" / "gbt_az_eso_sampled.toml")
    d = discretised(p, load_design(ROOT / "problems" / "designs" / "gbt_az_synth.json"))
    assert d.controller.dt == d.eso.feedforward.dt == d.prefilter.dt == 0.02
    e = d.eso
    law = discrete_eso_controller(
        ExtendedStateObserver(e.order, e.b0, e.omega0),
        d.controller.to_control(),
        e.feedforward.to_control(),
        d.prefilter.to_control(),
        Ts=0.02,
    )
    w = np.logspace(-2, math.log10(150), 40)
    a = np.asarray(control.frequency_response(d.c_total(), w).complex).ravel()
    b = -np.asarray(control.frequency_response(law[0, 1], w).complex).ravel()
    assert np.max(np.abs(a - b) / np.abs(a)) < 1e-5
    save_design(d, tmp_path / "d.json")
    assert load_design(tmp_path / "d.json").c_total().dt == 0.02
    bad = d.to_json()
    bad["prefilter"] = {"num": [1.0], "den": [1.0, 1.0]}  # continuous F
    with pytest.raises(InputError) as err:
        design_from_dict(bad)
    assert err.value.key == "prefilter.dt"


@pytest.mark.slow
def test_gbt_el_eso_at_50_hz_is_certified_on_the_sampled_loop():
    """The bundled discrete ESO synthesis of gbt_el_eso_sampled passes on the sampled loop
    (the continuous synthesis discretised by Tustin exceeds |T| <= 1.3 by 0.24 dB and the ESO
    sensitivity by 1.28 dB there: docs/howto/sampled-data.md)."""
    from qftsynth.design import load_design
    from qftsynth.problem import load_problem

    p = load_problem(ROOT / "problems" / "gbt_el_eso_sampled.toml")
    d = load_design(ROOT / "problems" / "designs" / "gbt_el_eso_sampled_synth.json")
    assert d.controller.dt == 0.02 and d.eso is not None
    cert = check_design(p, d)
    assert cert.passed and "discrete closed-loop poles" in cert.stability_method
    assert all(r.applicable for r in cert.specs)
