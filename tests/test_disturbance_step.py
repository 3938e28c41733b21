"""The time-domain disturbance-step limit (``kind = "disturbance_step"``): the checker's simulated
peak against an independent scipy simulation of the state space, unstable and unverifiable
loops failing with their reason, the exchange's surrogate tuning, malformed forms (exit 2
naming the key, no traceback), the published S&P Ex. 5.13 against the collection's own
evaluation, and a planted problem synthesised and certified.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from qftsynth.check import check_design
from qftsynth.check.timedomain import disturbance_step_map
from qftsynth.cli import main
from qftsynth.design import Design, RationalFunction, load_design
from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.specs import Spec
from qftsynth.synth.timedomain import OVERSHOOT_DB, RESOLUTION_DB, Surrogates

LITERATURE = Path(__file__).resolve().parents[1] / "problems" / "literature"
EX513 = "sp-ex5-13-unstable-input-constraint"
GD = "0.5/((s + 1)*(0.2*s + 1))"


def _problem(plant: str, spec: dict, **extra) -> object:
    src = {"frd": plant} if plant.endswith(".csv") else {"expr": plant}
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "dstep",
            "plant": src,
            "frequencies": {
                "design": [0.01, 0.1, 1, 10],
                "check": {"min": 1e-3, "max": 1e3, "points": 800},
            },
            "spec": [{"kind": "disturbance_step", **spec}],
            **extra,
        },
        base=Path(plant).parent if plant.endswith(".csv") else None,
    )


def _design(num, den) -> Design:
    return Design(
        problem="dstep",
        controller=RationalFunction.from_arrays(np.asarray(num, float), np.asarray(den, float)),
    )


def _scipy_peak(num, den, t_end: float, n: int = 400_001) -> tuple[float, float]:
    """Independent reference: scipy's own state-space realisation and lsim on a fine grid."""
    A, B, C, D = signal.tf2ss(num, den)
    t = np.linspace(0.0, t_end, n)
    _, y, _ = signal.lsim((A, B, C, D), np.ones(n), t)
    k = int(np.argmax(np.abs(y)))
    return float(abs(y[k])), float(t[k])


# -- the checker's simulation against an independent one ---------------------------------------

EX513_K = (
    np.polymul([10.0, 1.0], [10.0, 1.0]) * 0.04,
    np.polymul([1.0, 0.0], np.polymul([0.1, 1.0], [0.1, 1.0])),
)

LOOPS = [
    # (plant, G_d, signal, controller num, den, sensor): S&P Ex. 5.13; its output; an input
    # disturbance through the unstable plant itself (G_d = P: the shared pole cancels); a
    # lightly damped loop with a sensor in the feedback path
    ("5/((10*s + 1)*(s - 1))", GD, "input", *EX513_K, None),
    ("5/((10*s + 1)*(s - 1))", GD, "output", *EX513_K, None),
    ("5/((10*s + 1)*(s - 1))", "5/((10*s + 1)*(s - 1))", "input", *EX513_K, None),
    ("4/(s^2 + 2*s + 4)", "1/(s + 2)", "input", [0.3, 1.0], [1.0, 0.0], "1/(s/20 + 1)"),
]


@pytest.mark.parametrize("plant, gd, sig, num, den, sensor", LOOPS)
def test_peak_agrees_with_an_independent_state_space_simulation(plant, gd, sig, num, den, sensor):
    extra = {"sensor": {"expr": sensor}} if sensor else {}
    problem = _problem(plant, {"disturbance": gd, "signal": sig, "limit": 1.0}, **extra)
    cert = check_design(problem, _design(num, den))
    assert cert.stable
    r = cert.specs[0]
    # the independent map: the interconnection written out with python-control's algebra on
    # transfer functions (y = P u + G_d d, u = -C H y), reduced, then simulated by scipy
    import control

    def tf(text: str):  # the test's own expressions, in python-control's algebra
        return eval(text.replace("^", "**"), {"s": control.tf("s")})

    P, Gd = tf(plant), tf(gd)
    H = tf(sensor) if sensor else 1
    C = control.tf(num, den)
    g = -C * H * Gd / (1 + P * C * H) if sig == "input" else Gd / (1 + P * C * H)
    g = control.minreal(g, tol=1e-7, verbose=False)
    assert np.all(g.poles().real < 0)
    t_end = 12.0 / float(np.min(-g.poles().real))
    peak, at = _scipy_peak(g.num[0][0], g.den[0][0], t_end)
    assert 20 * math.log10(peak) == pytest.approx(r.worst_excess_db, abs=2e-3)
    assert r.at_time == pytest.approx(at, abs=0.01 * max(at, 1.0))
    assert math.isnan(r.at_omega)
    assert "peak" in r.note and ("> limit" in r.note) == (peak > 1)


def test_the_map_cancels_only_what_the_disturbance_path_shares_with_the_plant():
    step = Spec.from_mapping(
        {"kind": "disturbance_step", "disturbance": "1/(s - 1)", "signal": "input", "limit": 1}
    ).disturbance_step
    # G_d = 1/(s - 1) shares the plant's unstable pole: it is not a pole of u/d
    num, den = disturbance_step_map(step, [1.0], [1.0, -1.0], [3.0], [1.0])
    assert np.all(np.roots(den).real < 0)
    # ... but it stays when the plant does not have it (d grows without bound in y)
    num, den = disturbance_step_map(step, [1.0], [1.0, 2.0], [3.0], [1.0])
    assert np.max(np.roots(den).real) == pytest.approx(1.0)


def test_horizon_limits_the_window_and_the_final_value_counts_without_one():
    spec = {"disturbance": GD, "signal": "input", "limit": 1.0}
    problem = _problem("5/((10*s + 1)*(s - 1))", spec)
    full = check_design(problem, _design(*EX513_K)).specs[0]
    early = check_design(
        _problem("5/((10*s + 1)*(s - 1))", spec | {"horizon": 1.0}), _design(*EX513_K)
    ).specs[0]
    assert full.at_time == pytest.approx(1.86, abs=0.01)
    # within the first second |u| has not reached its peak: the limit there is met
    assert early.worst_excess_db < 0 < full.worst_excess_db
    assert early.at_time <= 1.0 + 1e-12
    # an overdamped loop, u/d = −0.1/(s² + s + 0.2): u(t) falls monotonically to its final
    # value u(∞) = −G_d(0)/P(0) = −0.5, which is then the supremum of |u|
    mono = check_design(
        _problem("2/(s + 1)", {"disturbance": "1/(s + 1)", "signal": "input", "limit": 0.25}),
        _design([0.1], [1.0, 0.0]),
    )
    r = mono.specs[0]
    assert 20 * math.log10(0.5 / 0.25) == pytest.approx(r.worst_excess_db, abs=1e-6)
    assert r.at_time == math.inf and "final value" in r.note


# -- what fails, and why ------------------------------------------------------------------------


def test_an_unstable_loop_fails_the_spec_with_the_reason():
    problem = _problem(
        "5/((10*s + 1)*(s - 1))", {"disturbance": GD, "signal": "input", "limit": 100.0}
    )
    # a gain of 0.1 cannot stabilise the pole at +1 (the loop needs 5k > 1)
    cert = check_design(problem, _design([0.1], [1.0]))
    r = cert.specs[0]
    assert not cert.stable and not cert.passed
    assert r.worst_excess_db == math.inf and not r.met
    assert "unstable" in r.note and "grows without bound" in r.note


def test_measured_members_are_not_verified_not_passed(tmp_path):
    w = np.logspace(-2, 2, 60)
    p = 1 / (1j * w + 1)
    (tmp_path / "frd.csv").write_text(
        "omega,a_re,a_im\n"
        + "".join(
            f"{float(x)!r},{float(z.real)!r},{float(z.imag)!r}\n" for x, z in zip(w, p, strict=True)
        )
    )
    problem = _problem(
        str(tmp_path / "frd.csv"), {"disturbance": "1/(s + 1)", "signal": "input", "limit": 10.0}
    )
    r = check_design(problem, _design([1.0], [1.0])).specs[0]
    assert not r.met and math.isnan(r.worst_excess_db)
    assert r.note.startswith("not verified") and "rational model" in r.note


# -- synthesis: the surrogate's tuning -----------------------------------------------------------


def _surrogates():
    problem = _problem(
        "5/((10*s + 1)*(s - 1))", {"disturbance": GD, "signal": "input", "limit": 1.0}
    )
    return problem, Surrogates(problem)


def _cert(ex: float, plant: int = 0):
    return SimpleNamespace(
        specs=[
            SimpleNamespace(met=ex <= 0, worst_excess_db=ex, at_plant_index=plant, note="peak X")
        ]
    )


def test_a_simulated_violation_raises_kappa_by_its_excess_and_adds_the_member():
    problem, sur = _surrogates()
    moved, plants = sur.after_check(_cert(2.0, plant=3))
    assert moved and plants == [3]
    assert 20 * math.log10(sur.kappa[0]) == pytest.approx(2.0 + OVERSHOOT_DB)
    # the rows are built on the problem with that κ; the checker's problem is unchanged
    assert sur.problem.specs[0].disturbance_step.surrogate == pytest.approx(1 / sur.kappa[0])
    assert problem.specs[0].disturbance_step.safety == 1.0
    # an unstable loop (infinite excess) or a met spec moves nothing
    assert sur.after_check(_cert(math.inf)) == (False, [])
    assert sur.after_check(_cert(-1.0)) == (False, [])


def test_an_infeasible_surrogate_is_loosened_and_the_bracket_bisected_to_a_reason():
    _, sur = _surrogates()
    stage = SimpleNamespace(values={"k": 1.0}, worst=(0, 0, 1.0), max_excess_db=1.5)
    assert sur.after_infeasible(stage)
    assert 20 * math.log10(sur.kappa[0]) == pytest.approx(-(1.5 + OVERSHOOT_DB))
    # the next design violates the time-domain limit: κ goes back up, into the bracket
    assert sur.after_check(_cert(3.0))[0]
    lo, hi = -(1.5 + OVERSHOOT_DB), 0.0
    assert lo < 20 * math.log10(sur.kappa[0]) < hi
    # alternate evidence until the bracket closes: then the attempt has its reason
    for _ in range(40):
        if sur.exhausted:
            break
        sur.after_check(_cert(0.5))
        if sur.exhausted:
            break
        sur.after_infeasible(stage)
    assert sur.exhausted
    tight, loose = sur.too_tight[0][0], sur.too_loose[0][0]
    assert 20 * math.log10(tight / loose) <= RESOLUTION_DB
    assert "misses the rows" in sur.note() and "the checker measured peak X" in sur.note()
    # a stage whose binding row is another spec's is not the surrogate's business
    _, fresh = _surrogates()
    assert not fresh.after_infeasible(
        SimpleNamespace(values={"k": 1.0}, worst=(1, 0, 1.0), max_excess_db=2.0)
    )


def test_loosening_after_a_certified_design_bisects_back_instead_of_overshooting():
    _, sur = _surrogates()
    trial = sur.loosened(6.0)
    assert 20 * math.log10(trial.kappa[0]) == pytest.approx(-6.0)
    assert trial.sufficient == {0: 1.0}
    # a large violation at the lowered κ would raise it past the κ that certified: it lands
    # between the two instead
    assert trial.after_check(_cert(10.0))[0]
    assert -6.0 < 20 * math.log10(trial.kappa[0]) < 0.0
    assert 20 * math.log10(trial.kappa[0]) == pytest.approx(-3.0)


# -- the published S&P Ex. 5.13 ------------------------------------------------------------------


def test_published_ex5_13_lands_on_the_collection_evaluation():
    problem = load_problem(LITERATURE / f"{EX513}.toml")
    design = load_design(LITERATURE / "designs" / f"{EX513}_published.json")
    cert = check_design(problem, design)
    r = cert.specs[0]
    assert cert.stable
    # "peak |u| = 1.312 at t = 1.86 s; u(∞) = 0.10": +2.36 dB
    assert r.worst_excess_db == pytest.approx(2.36, abs=0.05)
    assert r.at_time == pytest.approx(1.86, abs=0.01)
    assert "1.312" in r.note and "final value 0.1" in r.note
    # the collection's own addition 1', |K S G_d| <= 1 (not a requirement of the file): the
    # same checker on the general map a = 0, b = G_d, c = 1, d = P: +8.25 dB at 2.06 rad/s
    extra = Spec.from_mapping(
        {"kind": "general", "a": "0", "b": GD, "c": "1", "d": "P", "bound": 1}
    )
    from dataclasses import replace

    r1 = check_design(replace(problem, specs=problem.specs + (extra,)), design).specs[1]
    assert r1.worst_excess_db == pytest.approx(8.25, abs=0.05)
    assert r1.at_omega == pytest.approx(2.06, rel=0.01)
    # and its output in the same simulation: "peak |y| = 0.388, y → 0"
    out = Spec.from_mapping(
        {"kind": "disturbance_step", "disturbance": GD, "signal": "output", "limit": 1}
    )
    ry = check_design(replace(problem, specs=(out,)), design).specs[0]
    assert 10 ** (ry.worst_excess_db / 20) == pytest.approx(0.388, abs=5e-4)
    assert "final value 0" in ry.note


def test_check_json_carries_the_time_of_the_peak(capsys):
    code = main(
        [
            "check",
            str(LITERATURE / f"{EX513}.toml"),
            str(LITERATURE / "designs" / f"{EX513}_published.json"),
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    s = out["specs"][0]
    assert s["kind"] == "disturbance_step" and s["at_omega"] is None
    assert s["at_time"] == pytest.approx(1.86, abs=0.01) and not s["met"]


# -- malformed forms ---------------------------------------------------------------------------

GOOD = """\
format = "qftsynth-problem/1"
name = "dstep"
[plant]
expr = "{plant}"
[frequencies]
design = [0.1, 1, 10]
[[spec]]
kind = "disturbance_step"
{spec}
"""
OK_SPEC = 'disturbance = "1/(s + 1)"\nsignal = "input"\nlimit = 1'


@pytest.mark.parametrize(
    "label, plant, spec, key",
    [
        ("missing disturbance", "1/(s + 1)", 'signal = "input"\nlimit = 1', "disturbance"),
        ("missing signal", "1/(s + 1)", 'disturbance = "1/(s + 1)"\nlimit = 1', "signal"),
        ("missing limit", "1/(s + 1)", 'disturbance = "1/(s + 1)"\nsignal = "input"', "limit"),
        ("zero limit", "1/(s + 1)", OK_SPEC.replace("limit = 1", "limit = 0"), "limit"),
        ("negative limit", "1/(s + 1)", OK_SPEC.replace("limit = 1", "limit = -2"), "limit"),
        ("limit as text", "1/(s + 1)", OK_SPEC.replace("limit = 1", 'limit = "1"'), "limit"),
        ("unknown signal", "1/(s + 1)", OK_SPEC.replace('"input"', '"torque"'), "signal"),
        ("signal a number", "1/(s + 1)", OK_SPEC.replace('"input"', "1"), "signal"),
        ("negative horizon", "1/(s + 1)", OK_SPEC + "\nhorizon = -1", "horizon"),
        ("zero safety", "1/(s + 1)", OK_SPEC + "\nsafety = 0", "safety"),
        ("band", "1/(s + 1)", OK_SPEC + "\nband = [0, 1]", "band"),
        ("bound", "1/(s + 1)", OK_SPEC + "\nbound = 1", "bound"),
        (
            "G_d with a parameter",
            "1/(s + 1)",
            OK_SPEC.replace("1/(s + 1)", "k/(s + 1)"),
            "disturbance",
        ),
        (
            "G_d with a delay",
            "1/(s + 1)",
            OK_SPEC.replace("1/(s + 1)", "exp(-s)/(s + 1)"),
            "disturbance",
        ),
        ("G_d does not parse", "1/(s + 1)", OK_SPEC.replace("1/(s + 1)", "1/(s +"), "disturbance"),
        ("delayed plant", "exp(-0.2*s)/(s + 1)", OK_SPEC, "kind"),
    ],
)
def test_malformed_disturbance_step_exits_2_naming_the_key(
    tmp_path, capsys, label, plant, spec, key
):
    f = tmp_path / "p.toml"
    f.write_text(GOOD.format(plant=plant, spec=spec))
    d = tmp_path / "d.json"
    d.write_text(
        json.dumps(
            {
                "format": "qftsynth-design/1",
                "problem": "dstep",
                "controller": {"num": [1.0], "den": [1.0, 0.0]},
            }
        )
    )
    code = main(["check", str(f), str(d)])
    err = capsys.readouterr().err
    assert code == 2, label
    assert f"spec[0].{key}:" in err, (label, err)
    assert "Traceback" not in err


def test_the_good_form_loads_and_round_trips(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(GOOD.format(plant="1/(s + 1)", spec=OK_SPEC + "\nhorizon = 5\nsafety = 2"))
    spec = load_problem(f).specs[0]
    assert spec.to_json() == {
        "kind": "disturbance_step",
        "disturbance": "1/(s + 1)",
        "signal": "input",
        "limit": 1.0,
        "horizon": 5.0,
        "safety": 2.0,
    }
    assert Spec.from_mapping(spec.to_json()) == spec
    assert "|u(t)| ≤ 1" in spec.formula()


def test_not_with_eso_or_sampled_data(tmp_path, capsys):
    text = GOOD.format(plant="1/(s + 1)", spec=OK_SPEC) + textwrap.dedent("""\
        [controller]
        structure = "k/s"
        params = { k = [0.1, 10] }
        dt = 0.01
        """)
    f = tmp_path / "p.toml"
    f.write_text(text)
    assert main(["synth", str(f), "--time-limit", "5"]) == 2
    assert "spec[0].kind:" in capsys.readouterr().err


# -- a planted problem, synthesised and certified -----------------------------------------------


def test_planted_problem_is_synthesised_and_certified_by_simulation(tmp_path):
    # an input disturbance on a lag, limit 1.3 on |u|: integral action must bring u to −1,
    # and a well-damped PI does so with little overshoot (k = 1, a = 1 peaks at 1.0)
    from qftsynth.synth.driver import run_synthesis

    problem = problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "planted",
            "plant": {"expr": "2/((s + 1)*(0.5*s + 1))"},
            "frequencies": {"design": [0.01, 0.1, 0.5, 1, 2, 5, 10, 50]},
            "spec": [
                {
                    "kind": "disturbance_step",
                    "disturbance": "2/((s + 1)*(0.5*s + 1))",
                    "signal": "input",
                    "limit": 1.3,
                },
                {"kind": "output_disturbance", "bound": 2.0},
            ],
            "controller": {
                "structure": "k*(s + a)/s",
                "params": {"k": [0.05, 20], "a": [0.05, 20]},
            },
            "solver": {"starts": 1},
        }
    )
    result = run_synthesis(problem, time_limit=60)
    design, cert = result.design, result.certificate
    assert design.status == "feasible" and cert.passed
    r = next(x for x in cert.specs if x.kind == "disturbance_step")
    assert r.worst_excess_db <= 0
    # and the design's peak, simulated independently, is within the limit
    import control

    s = control.tf("s")
    P = 2 / ((s + 1) * (0.5 * s + 1))
    C = control.tf(design.controller.num, design.controller.den)
    g = control.minreal(-C * P / (1 + P * C), tol=1e-7, verbose=False)
    peak, _ = _scipy_peak(g.num[0][0], g.den[0][0], 12 / float(np.min(-g.poles().real)))
    assert peak <= 1.3 * (1 + 1e-4)
    assert 20 * math.log10(peak / 1.3) == pytest.approx(r.worst_excess_db, abs=2e-3)
