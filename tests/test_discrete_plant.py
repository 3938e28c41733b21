"""Plants given directly in z (``[plant] dt``): parsing, equivalence with the ZOH path, the
discrete closed-loop poles, validation, the published QFT toolbox example 13 and synthesis.

The defining properties are checked against python-control directly: a z-plant that *is*
the ZOH discretisation of a continuous plant gives the continuous-plant + ``[controller] dt``
problem's figures, and the checker's stability verdict is that of ``control.feedback`` on
``control.tf(..., dt)`` models.
"""

import copy
import math
import re
from pathlib import Path

import control
import numpy as np
import pytest

from qftsynth.check import check_design, closed_loop_poles
from qftsynth.design import Design, RationalFunction, load_design
from qftsynth.errors import InputError
from qftsynth.expr import parse_expression
from qftsynth.plants import PlantSet
from qftsynth.problem import load_problem, problem_from_dict

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
CONTINUOUS = ["1/(s*(s + 1))", "3/(s*(s + 2))", "2*(s + 4)/(s*(s + 1)*(s + 3))"]

SPECS = [
    {"kind": "stability", "bound": 1.3},
    {"kind": "output_disturbance", "bound": "s/(s + 0.5)", "band": [0, 1]},
    {"kind": "tracking", "upper": "1.2/(s/3 + 1)", "lower": "0.8/(s/0.5 + 1)^2", "band": [0, 2]},
]


def _continuous_problem(compute_delay=1):
    return {
        "format": "qftsynth-problem/1",
        "name": "cont",
        "plant": {"models": list(CONTINUOUS)},
        "frequencies": {"design": [0.1, 1, 10], "check": {"points": 600}},
        "spec": copy.deepcopy(SPECS),
        "controller": {
            "structure": "k*(s/z+1)/(s/p+1)",
            "params": {"k": [0.1, 1e3], "z": [0.1, 100], "p": [1, 1e3]},
            "dt": DT,
            "compute_delay": compute_delay,
        },
    }


def _z_text(num, den) -> str:
    """A z-expression with exactly these coefficients (repr round-trips every float)."""

    def poly(c):
        n = len(c) - 1
        return " + ".join(f"({float(x)!r})*z^{n - i}" for i, x in enumerate(c))

    return f"({poly(num)})/({poly(den)})"


def _zoh_z_problem(compute_delay=1, controller_dt=True):
    """The same problem with the plant given in z: the ZOH members of the continuous one."""
    cont = problem_from_dict(_continuous_problem(0))
    texts = [_z_text(*data) for form, data, k in cont.plant.zoh_models()]
    d = _continuous_problem(compute_delay)
    d["name"] = "zplant"
    d["plant"] = {"models": texts, "dt": DT}
    if not controller_dt:
        d["controller"].pop("dt")
    return d


def _design(prefilter=True) -> Design:
    c = RationalFunction.from_arrays(
        *control_tf_arrays(
            control.sample_system(control.tf([2.0, 2.0], [1 / 20, 1.0]), DT, "tustin")
        ),
        DT,
    )
    f = (
        RationalFunction.from_arrays(
            *control_tf_arrays(
                control.sample_system(control.tf([1.0], [1 / 1.5, 1.0]), DT, "tustin")
            ),
            DT,
        )
        if prefilter
        else None
    )
    return Design(problem="p", controller=c, prefilter=f)


def control_tf_arrays(sys):
    return (
        np.atleast_1d(np.asarray(sys.num[0][0], float)),
        np.atleast_1d(np.asarray(sys.den[0][0], float)),
    )


# -- parsing ------------------------------------------------------------------------------


def test_z_expression_parses_to_powers_of_z_and_refuses_s_and_delays():
    e = parse_expression("k*(0.5*z + 0.3)*z^-2/((z - 1)*(z - 0.9))", variable="z")
    assert e.parameters == ("k",) and e.variable == "z"
    num, den, delay = e.rational({"k": 2.0})
    assert np.allclose(num, [1.0, 0.6]) and np.allclose(den, [1, -1.9, 0.9, 0, 0])
    assert delay == 0.0
    for text, reason in (
        ("z/(s + 1)", "'s' in a discrete-time expression"),
        ("exp(-0.001*z)*z/(z - 1)", "exp(...) is not allowed"),
        ("lead(1, 2)*z/(z - 1)", "'s' in a discrete-time expression"),
    ):
        with pytest.raises(InputError, match=re.escape(reason)):
            parse_expression(text, variable="z")
    with pytest.raises(InputError, match="evaluated at z = exp"):
        e.frequency_response(np.array([1.0]), {"k": 1.0})


# -- the ZOH path and the plant given in z agree ------------------------------------------


@pytest.mark.parametrize("compute_delay", [0, 1])
def test_zoh_z_plant_gives_the_continuous_problems_figures(compute_delay):
    cont = problem_from_dict(_continuous_problem(compute_delay))
    zp = problem_from_dict(_zoh_z_problem(compute_delay))
    assert zp.sampling == cont.sampling and zp.plant.discrete_dt == DT
    w = np.logspace(-2, math.log10(math.pi / DT), 300)
    assert np.allclose(zp.plant.response(w), cont.plant.response(w), rtol=1e-12, atol=0)
    d = _design()
    cc, cz = check_design(cont, d), check_design(zp, d)
    assert cz.status == cc.status and cz.stable == cc.stable
    assert cz.plants_checked == cc.plants_checked == len(CONTINUOUS)
    for a, b in zip(cc.specs, cz.specs, strict=True):
        assert b.worst_excess_db == pytest.approx(a.worst_excess_db, rel=1e-9, abs=1e-12), a.name
        assert b.at_omega == pytest.approx(a.at_omega, rel=1e-9), a.name
        assert b.at_plant_index == a.at_plant_index
    assert "plant given in z" in cz.stability_method
    assert any("plant given in z" in n for n in cz.notes)


def test_controller_dt_is_implied_by_the_plant():
    a = problem_from_dict(_zoh_z_problem(1, controller_dt=True))
    b = problem_from_dict(_zoh_z_problem(1, controller_dt=False))
    assert a.sampling == b.sampling and b.sampling.dt == DT and b.sampling.compute_delay == 1


def test_w_plane_of_a_z_plant_is_that_of_the_zoh_members():
    from qftsynth.synth.sampled import w_plane_problem

    cont = problem_from_dict(_continuous_problem(1))
    zp = problem_from_dict(_zoh_z_problem(1))
    wc, wz = w_plane_problem(cont), w_plane_problem(zp)
    nu = np.logspace(-2, 4, 200)
    assert np.allclose(wz.plant.response(nu), wc.plant.response(nu), rtol=1e-9, atol=0)


def test_parametric_z_family_resampled_by_the_checker_keeps_the_delay():
    """A family in z: the checker's denser sample is still in z, with the computational delay
    (z^-1) of [controller] compute_delay on every member."""
    from qftsynth.check import checker_sample

    d = {
        "format": "qftsynth-problem/1",
        "name": "zf",
        "plant": {
            "expr": "k*(z + 0.9967)/((z - 1)*(z - a))",
            "params": {"k": [1e-5, 1e-4], "a": [0.98, 0.995]},
            "samples": 3,
            "dt": 0.001,
        },
        "frequencies": {"design": [0.1, 1, 10]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {
            "structure": "k*(s/z+1)/(s/p+1)",
            "params": {"k": [0.1, 1e3], "z": [0.1, 100], "p": [1, 1e3]},
            "compute_delay": 1,
        },
        "check": {"plants": 20},
    }
    p = problem_from_dict(d)
    sample = checker_sample(p)
    assert sample.size > p.plant.size and sample.sampling == p.sampling
    w = np.logspace(-2, math.log10(math.pi / 0.001), 50)
    z = np.exp(1j * w * 0.001)
    names, pts = sample.parameter_values()
    k, a = pts[:, names.index("k")][:, None], pts[:, names.index("a")][:, None]
    ref = k * (z + 0.9967) / ((z - 1) * (z - a)) / z
    # the members are evaluated from expanded coefficients in z: near z = 1 (ωTs = 1e-5)
    # they keep about ten digits of the factored form
    assert np.allclose(sample.response(w), ref, rtol=1e-8, atol=0)


# -- discrete closed-loop poles against python-control ------------------------------------


def test_closed_loop_poles_match_python_control():
    models = [
        "5e-3*(z + 0.95)/((z - 1)*(z - 0.9))",
        "z^-1*2e-2*(z + 0.95)/((z - 1)*(z - 0.8))",
        "0.3*z^-2/(z - 0.5)",
        "0.05*(z^2 - 0.4*z + 0.3)/((z - 1)*(z^2 - 1.6*z + 0.8))",
    ]
    ps = PlantSet.from_models(models, dt=DT)
    cnum, cden = np.array([4.0, -3.6]), np.array([1.0, -0.5])
    C = control.tf(cnum, cden, DT)
    for text, m in zip(models, ps.rational_models(), strict=True):
        num, den, _ = parse_expression(text, variable="z").rational()
        ref = control.feedback(control.tf(num, den, DT) * C, 1).poles()
        got = closed_loop_poles(m, cnum, cden, dt=DT)
        assert np.allclose(np.sort_complex(got), np.sort_complex(ref), atol=1e-9), text


@pytest.mark.parametrize("gain", [2.0, 15.0, 60.0])
def test_stability_verdict_is_python_controls(gain):
    """Model list in z with a growing loop gain: the checker's unstable members are exactly
    those with a python-control closed-loop pole on or outside the unit circle."""
    gains = [0.5, 2.0, 8.0, 30.0]
    models = [f"{g}*1e-3*(z + 0.9)/((z - 1)*(z - 0.95))" for g in gains]
    d = {
        "format": "qftsynth-problem/1",
        "name": "zs",
        "plant": {"models": models, "dt": DT},
        "frequencies": {"design": [0.1, 1, 10], "check": {"points": 300}},
        "spec": [{"kind": "stability", "bound": 100.0}],
    }
    p = problem_from_dict(d)
    cnum, cden = np.array([gain, -0.9 * gain]), np.array([1.0, -0.3])
    design = Design(problem="zs", controller=RationalFunction.from_arrays(cnum, cden, DT))
    cert = check_design(p, design)
    C = control.tf(cnum, cden, DT)
    bad = []
    for i, text in enumerate(models):
        num, den, _ = parse_expression(text, variable="z").rational()
        if np.max(np.abs(control.feedback(control.tf(num, den, DT) * C, 1).poles())) >= 1:
            bad.append(i)
    assert cert.unstable_plants == len(bad)
    assert cert.stable == (not bad)


# -- validation: FILE: key: reason, exit 2 -------------------------------------------------


def _zbase():
    return {
        "format": "qftsynth-problem/1",
        "name": "zb",
        "plant": {
            "models": [
                "5e-3*(z + 0.95)/((z - 1)*(z - 0.9))",
                "1e-2*(z + 0.95)/((z - 1)*(z - 0.9))",
            ],
            "dt": DT,
        },
        "frequencies": {"design": [0.1, 1, 10]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {
            "structure": "k*(s/z+1)/(s/p+1)",
            "params": {"k": [0.1, 1e3], "z": [0.1, 100], "p": [1, 1e3]},
        },
    }


def _set(path, value):
    def f(d):
        cur = d
        for p in path[:-1]:
            cur = cur[p]
        if value is _DELETE:
            cur.pop(path[-1])
        else:
            cur[path[-1]] = value

    return f


_DELETE = object()

BAD = [
    (_set(("plant", "dt"), _DELETE), "plant.models[0]", "needs its sample time"),
    (_set(("plant", "dt"), 0), "plant.dt", "positive sample time"),
    (_set(("plant", "dt"), -0.01), "plant.dt", "positive sample time"),
    (_set(("plant", "dt"), "0.01"), "plant.dt", "must be number"),
    (_set(("controller", "dt"), 0.02), "controller.dt", "differs from the plant's sample time"),
    (_set(("plant", "models", 1), "1/(s + 1)"), "plant.models[1]", "'s' in a discrete-time"),
    (
        _set(("plant", "models", 1), "exp(-0.01*z)/(z - 1)"),
        "plant.models[1]",
        "exp(...) is not allowed",
    ),
    (_set(("plant", "models", 1), "z^2/(z - 1)"), "plant.models[1]", "non-causal"),
    (
        _set(("plant", "uncertainty"), {"kind": "multiplicative", "weight": 0.1}),
        "plant.uncertainty",
        "not supported with a plant given in z",
    ),
    (
        _set(("plant",), {"expr": "k*(z + 1)/(z - 0.5)", "params": {"k": [1, 2]}}),
        "plant.expr",
        "needs its sample time",
    ),
    (
        _set(("plant",), {"expr": "k*(s + 1)/(z - 0.5)", "params": {"k": [1, 2]}, "dt": DT}),
        "plant.expr",
        "'s' in a discrete-time",
    ),
    (_set(("plant",), {"frd": "x.csv", "dt": DT}), "plant.dt", "not allowed with frd"),
    (_set(("sensor",), {"expr": "1/(s/100 + 1)"}), "sensor", "not supported"),
    (
        _set(("eso",), {"order": 2, "b0": 1.0, "omega0": [1, 100]}),
        "eso",
        "not supported with [eso]",
    ),
]


@pytest.mark.parametrize("mutate,key,reason", BAD)
def test_malformed_discrete_plants_name_the_key(mutate, key, reason):
    d = _zbase()
    mutate(d)
    with pytest.raises(InputError) as e:
        problem_from_dict(d)
    assert e.value.key == key, str(e.value)
    assert reason in str(e.value)


def test_models_of_different_sample_times_are_refused():
    """One dt for the whole model list: a python-control model of another dt is refused."""
    with pytest.raises(InputError, match="that sample time"):
        PlantSet.from_models(
            [control.tf([1e-3], [1, -0.9], DT), control.tf([1e-3], [1, -0.9], 2 * DT)], dt=DT
        )
    ps = PlantSet.from_models([control.tf([1e-3], [1, -0.9], DT), "2e-3/(z - 0.9)"], dt=DT)
    assert ps.discrete_dt == DT and ps.size == 2


def test_cli_exits_2_naming_the_key(tmp_path, capsys):
    from qftsynth.cli import main

    src = ROOT / "problems" / "literature" / "tbx-ex13-discrete-2dof-tracking.toml"
    design = (
        ROOT
        / "problems"
        / "literature"
        / "designs"
        / "tbx-ex13-discrete-2dof-tracking_published.json"
    )
    for old, new, key in (
        ("[controller]\nstructure", "[controller]\ndt = 0.002\nstructure", "controller.dt"),
        ("dt = 0.001\nmodels", "dt = -1\nmodels", "plant.dt"),
        ("dt = 0.001\nmodels", "models", "plant.models[0]"),
    ):
        text = src.read_text()
        if key == "controller.dt":
            text = text.replace("dt = 0.001\n\n# w-plane F_w", "\n# w-plane F_w")
        assert old in text
        f = tmp_path / "bad.toml"
        f.write_text(text.replace(old, new, 1))
        code = main(["check", str(f), str(design)])
        err = capsys.readouterr().err
        assert code == 2, err
        assert f"{f}: {key}:" in err and "Traceback" not in err


# -- the published problem: QFT toolbox example 13 -----------------------------------------


def test_tbx_ex13_published_design_recheck():
    """The collection's independent evaluation (16 listed models): |T| -0.04 dB, tracking on
    w <= 10 T_U -0.003 / T_L +0.003 dB (worst +0.003), all stable, largest |z| = 0.99831."""
    lit = ROOT / "problems" / "literature"
    p = load_problem(lit / "tbx-ex13-discrete-2dof-tracking.toml")
    d = load_design(lit / "designs" / "tbx-ex13-discrete-2dof-tracking_published.json")
    cert = check_design(p, d)
    t, trk = cert.specs
    assert t.worst_excess_db == pytest.approx(-0.04, abs=0.05) and t.met
    assert trk.worst_excess_db == pytest.approx(0.003, abs=0.05)
    # the lower bound is violated by 0.003 dB at the low-frequency end (F's DC gain 0.99961)
    assert not trk.met and trk.at_omega < 0.02
    assert cert.stable and cert.plants_checked == 16 and cert.status == "fail"
    C = d.controller.to_control()
    worst = max(
        np.max(np.abs(control.feedback(m.transfer_function() * C, 1).poles()))
        for m in p.plant.rational_models()
    )
    assert worst == pytest.approx(0.99831, abs=1e-5)


# -- synthesis on a plant given in z -------------------------------------------------------


def test_synthesis_on_a_z_plant_is_certified():
    """About 1.5 s: a two-model list in z, |T| and |S| specs, a lead in the w-plane."""
    from qftsynth.synth.driver import run_synthesis
    from qftsynth.synth.sampled import run_sampled

    d = _zbase()
    d["spec"].append({"kind": "output_disturbance", "bound": "s/(s + 0.3)", "band": [0, 1]})
    d["solver"] = {"time_limit": 60}
    p = problem_from_dict(d)
    res = run_sampled(p, run_synthesis, time_limit=60)
    assert res.certificate.passed
    assert res.design.controller.dt == DT
    assert "plant given in z" in res.certificate.stability_method
