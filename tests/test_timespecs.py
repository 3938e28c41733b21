"""Time-domain specs: step specs translated into tracking bounds, steady-state error specs with
the exact loop-type limit.  Defining properties are checked with python-control (step_info of
the models, the final value of simulated error signals)."""

import copy
import math
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.expr import parse_expression
from qftsynth.problem import problem_from_dict
from qftsynth.timespecs import steady_state_error, step_models

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "format": "qftsynth-problem/1",
    "name": "ts",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 4], "a": [1, 3]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.3}],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [0.1, 1e3], "z": [0.1, 100], "p": [1, 1e3]},
    },
    "check": {"plants": 10},
}


def _problem(*specs):
    d = copy.deepcopy(BASE)
    d["spec"] = d["spec"] + list(specs)
    return problem_from_dict(d)


def _tf(text):
    num, den, _ = parse_expression(text).rational()
    return control.tf(num, den)


@pytest.mark.slow
def test_step_models_have_the_specified_overshoot_and_settling_time():
    m = step_models(0.2, 15.0)
    up = control.step_info(_tf(m.upper), T=np.linspace(0, 150, 15001), SettlingTimeThreshold=0.02)
    lo = control.step_info(_tf(m.lower), T=np.linspace(0, 150, 15001), SettlingTimeThreshold=0.02)
    assert up["Overshoot"] == pytest.approx(20.0, abs=0.05)
    assert up["SettlingTime"] == pytest.approx(15.0, rel=0.005)
    assert lo["Overshoot"] < 0.01  # percent: ζ_L = 0.95 and a far pole
    assert lo["SettlingTime"] == pytest.approx(15.0, rel=0.005)


def test_gbt_translation_is_close_to_the_dissertations_own():
    """Ranka (2016) §3.2.2: "overshoot limit of 20 % and settling time of 15 seconds ...
    translate to" (3.19); the standard models reproduce its bounds within 0.31 dB."""
    m = step_models(0.2, 15.0)
    w = np.logspace(-3, math.log10(5), 400)
    for ours, theirs, tol in (
        (m.upper, "(0.1162*s + 0.02906)/(0.25*s^2 + 0.1176*s + 0.02906)", 0.32),
        (m.lower, "2.481/(s^3 + 20.67*s^2 + 13.46*s + 2.481)", 0.05),
    ):
        a = np.abs(parse_expression(ours).frequency_response(w))
        b = np.abs(parse_expression(theirs).frequency_response(w))
        assert np.max(np.abs(20 * np.log10(a / b))) < tol


def test_step_spec_becomes_tracking_bounds_and_says_how():
    p = _problem({"kind": "step", "overshoot": 0.1, "settling_time": 3, "band": [0, 10]})
    s = p.specs[1]
    assert s.kind == "tracking" and s.lower is not None and s.upper is not None
    assert "overshoot ≤ 10 %" in s.origin and "translated" in s.formula()


def test_steady_state_error_limits_are_exact():
    # type 1 loop K/(s(s+a)): step error 0, ramp error a/K, parabola infinite
    num, den = np.array([4.0]), np.array([1.0, 2.0, 0.0])
    assert steady_state_error(num, den, 0) == 0.0
    assert steady_state_error(num, den, 1) == pytest.approx(0.5)
    assert steady_state_error(num, den, 2) == math.inf
    # type 0: 1/(1 + K/a)
    assert steady_state_error(np.array([4.0]), np.array([1.0, 2.0]), 0) == pytest.approx(1 / 3)
    # the ramp error of the simulated loop settles at the same value
    cl = control.feedback(control.tf(num, den), 1)
    t = np.linspace(0, 40, 4001)
    y = np.asarray(control.forced_response(cl, T=t, U=t).outputs).ravel()
    assert t[-1] - y[-1] == pytest.approx(0.5, abs=1e-3)
    # discrete: Ts·lim S/(z-1) for a sampled ramp k·Ts
    dt = 0.1
    Ld = control.sample_system(control.tf(num, den), dt, method="zoh")
    e = steady_state_error(Ld.num[0][0], Ld.den[0][0], 1, dt)
    k = np.arange(400)
    yd = np.asarray(
        control.forced_response(control.feedback(Ld, 1), T=k * dt, U=k * dt).outputs
    ).ravel()
    assert e == pytest.approx(k[-1] * dt - yd[-1], rel=1e-3)


def test_checker_evaluates_the_steady_state_limit_on_every_member():
    p = _problem({"kind": "steady_state_error", "input": "ramp", "bound": 0.2})
    s = p.specs[1]
    assert s.steady_state == (1, 0.2) and s.band == (0.0, 0.1)  # below the lowest design ω
    c = Design(problem="ts", controller=RationalFunction.from_arrays([10.0], [1.0]))
    cert = check_design(p, c)
    r = cert.specs[1]
    # worst member: k = 1, a = 3 → e_ss = a/(10 k) = 0.3 > 0.2, exactly; the band part
    # |S(jω)| <= 0.2·ω (ω <= 0.1) is a little stronger than the limit, so the worst excess is
    # at least the limit's
    assert "exact e_ss ≤ 0.3 over the members" in r.note and not r.met
    limit_db = 20 * math.log10(0.3 / 0.2)
    assert limit_db - 1e-9 <= r.worst_excess_db < limit_db + 0.05
    ok = check_design(
        p, Design(problem="ts", controller=RationalFunction.from_arrays([40.0], [1.0]))
    )
    assert "exact e_ss ≤ 0.075" in ok.specs[1].note  # a/(40 k) = 3/40


@pytest.mark.parametrize(
    "spec, key, reason",
    [
        ({"kind": "step", "overshoot": 1.5, "settling_time": 3}, "spec[1].overshoot", "fraction"),
        ({"kind": "step", "overshoot": 0.2}, "spec[1].settling_time", "missing"),
        (
            {"kind": "step", "overshoot": 0.2, "settling_time": -1},
            "spec[1].settling_time",
            "seconds",
        ),
        ({"kind": "step", "overshoot": "x", "settling_time": 1}, "spec[1].overshoot", "number"),
        (
            {"kind": "step", "overshoot": 0.2, "settling_time": 1, "bound": 2},
            "spec[1].bound",
            "unknown key",
        ),
        ({"kind": "steady_state_error", "input": "jerk", "bound": 0.1}, "spec[1].input", "ramp"),
        ({"kind": "steady_state_error", "bound": 0}, "spec[1].bound", "positive"),
        ({"kind": "steady_state_error"}, "spec[1].bound", "missing"),
        (
            {"kind": "steady_state_error", "bound": 0.1, "overshoot": 0.1},
            "spec[1].overshoot",
            "unknown key",
        ),
    ],
)
def test_malformed_time_domain_specs_name_the_key(spec, key, reason):
    with pytest.raises(InputError) as e:
        _problem(spec)
    assert e.value.key == key, str(e.value)
    assert reason in str(e.value)


def same_plant(a: dict, b: dict, rtol: float = 1e-9) -> bool:
    """Whether two [plant] tables of model lists describe the same members: names, nominal and
    frequency responses equal to ``rtol``."""

    def members(plant):
        p = problem_from_dict(
            {
                "format": "qftsynth-problem/1",
                "name": "p",
                "plant": plant,
                "frequencies": {"design": [1.0]},
                "spec": [{"kind": "stability", "bound": 2}],
            }
        )
        return p.plant.response(np.logspace(-3, 3, 200))

    if {k: v for k, v in a.items() if k != "models"} != {
        k: v for k, v in b.items() if k != "models"
    }:
        return False
    return bool(np.allclose(members(a), members(b), rtol=rtol, atol=0))


def test_gbt_step_problem_is_gbt_az_with_the_time_domain_spec():
    a = tomllib.loads((ROOT / "problems" / "gbt_az.toml").read_text())
    b = tomllib.loads((ROOT / "problems" / "gbt_az_step.toml").read_text())
    # the same surrogate plant (up to the round-off of regenerating it), ESO and structures;
    # the objective stays the dissertation's max_lf_gain (gbt_az.toml has moved on to
    # min_peak_effort under a wind constraint)
    assert same_plant(a["plant"], b["plant"])
    for key in ("frequencies", "eso", "controller", "prefilter"):
        assert a[key] == b[key], key
    assert [s["kind"] for s in b["spec"]] == ["stability", "step", "steady_state_error"]


@pytest.mark.slow
def test_gbt_step_design_is_certified_and_its_step_responses_meet_the_time_domain_spec():
    """The bundled synthesis of gbt_az_step passes the check (including the exact parabola
    error); simulated with python-control, its reference steps on every member overshoot by
    less than 20 % and settle (2 %) within 15 s, the spec the bounds were translated from."""
    from qftsynth.design import load_design
    from qftsynth.eso import ExtendedStateObserver, prefilter_path, total_controller
    from qftsynth.problem import load_problem

    p = load_problem(ROOT / "problems" / "gbt_az_step.toml")
    d = load_design(ROOT / "problems" / "designs" / "gbt_az_step_synth.json")
    cert = check_design(p, d)
    assert cert.passed, [(r.name, r.worst_excess_db) for r in cert.specs]
    assert "exact e_ss" in cert.specs[2].note
    e = d.eso
    eso = ExtendedStateObserver(order=e.order, b0=e.b0, omega0=e.omega0)
    Ct = total_controller(eso, d.controller.to_control(), e.feedforward.to_control())
    G = prefilter_path(
        eso, d.controller.to_control(), e.feedforward.to_control(), d.prefilter.to_control()
    )
    t = np.linspace(0, 60, 6001)
    for m in p.plant.rational_models():
        y = np.asarray(
            control.step_response(
                control.feedback(m.ss, control.ss(Ct)) * control.ss(G), T=t
            ).outputs
        ).ravel()
        late = np.flatnonzero(np.abs(y - 1) > 0.02)
        assert y.max() - 1 < 0.2 and t[late[-1] + 1] < 15.0
