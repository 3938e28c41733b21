"""Issue 13: the ESO outer loop on the shared rows, the wind-RMS spec, min_peak_effort, the
compare winner column and the sweep's input handling."""

from __future__ import annotations

import math
import tomllib

import control
import numpy as np
import pytest
import scipy.linalg

from qftsynth.check import check_design, loop_response
from qftsynth.compare import noise_to_command_peak, run_compare
from qftsynth.design import Design, RationalFunction, load_design
from qftsynth.errors import InputError
from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.specs import Spec, Weight
from qftsynth.synth.eso.stage_iii import _Joint
from qftsynth.synth.formulation import eso_loop_rows, excess_db
from qftsynth.synth.sweep import parse_sweep

SMALL = """
format = "qftsynth-problem/1"
name = "rms_small"
[plant]
models = ["1/(s*(s + 1))", "2/(s*(s + 1.5))"]
[frequencies]
design = [0.1, 1, 10]
[frequencies.check]
min = 1e-3
max = 1e3
points = 3000
[[spec]]
kind = "stability"
bound = 2.0
[[spec]]
kind = "disturbance_rms"
bound = 0.8
disturbance = ["1/((s + 1)*(s + 2))", "1/((s + 1.5)*(s + 2))"]
reference = "1"
name = "rms"
[controller]
structure = "k"
params = { k = [0.1, 100] }
"""


def _h2(sys) -> float:
    """||sys||_2 of a stable, strictly proper continuous system (Lyapunov equation)."""
    s = control.ss(sys)
    A, B, C = (np.asarray(x) for x in (s.A, s.B, s.C))
    X = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.sqrt(np.trace(C @ X @ C.T)))


def test_rms_ratio_equals_the_h2_norm_ratio():
    """The checker's quadrature of rms(D·S)/rms(D·S_ref) against the closed form: the output
    under white noise through D is y = D·S·w; with D = 1/((s+a)(s+2)) cancelling P's pole,
    D·S = s/((s+2)(s(s+a) + g·C)) is stable — its H2 norm comes from a Lyapunov equation."""
    p = problem_from_dict(tomllib.loads(SMALL))
    k = 3.0
    d = Design(problem=p.name, controller=RationalFunction.from_arrays([k], [1.0]))
    cert = check_design(p, d)
    r = next(x for x in cert.specs if x.kind == "disturbance_rms")
    s = control.tf("s")
    ratios = []
    for g, a in ((1.0, 1.0), (2.0, 1.5)):
        ds = s / ((s + 2) * (s * (s + a) + g * k))
        ds_ref = s / ((s + 2) * (s * (s + a) + g * 1.0))
        ratios.append(_h2(ds) / _h2(ds_ref))
    worst = max(ratios)
    assert 0.5 < worst < 0.95
    assert r.worst_excess_db == pytest.approx(20 * math.log10(worst / 0.8), abs=0.02)
    assert r.met == (worst <= 0.8)


def test_disturbance_rms_input_errors():
    raw = tomllib.loads(SMALL)
    bad = dict(
        raw, spec=[raw["spec"][0], {k: v for k, v in raw["spec"][1].items() if k != "reference"}]
    )
    with pytest.raises(InputError) as e:
        problem_from_dict(bad)
    assert "reference" in str(e.value)
    bad = dict(raw, spec=[raw["spec"][0], dict(raw["spec"][1], bound="1/(s+1)")])
    with pytest.raises(InputError, match="constant ratio"):
        problem_from_dict(bad)
    bad = dict(raw, spec=[raw["spec"][0], dict(raw["spec"][1], disturbance=["1/(s+1)"])])
    with pytest.raises(InputError, match="1 disturbances for 2 models"):
        problem_from_dict(bad)
    with pytest.raises(InputError, match="apply only to kind disturbance_rms"):
        Spec.from_mapping({"kind": "stability", "bound": 1.2, "reference": "1"})
    with pytest.raises(InputError, match="min_peak_effort"):
        problem_from_dict(dict(raw, objective={"kind": "min_peak_effort"}))


@pytest.fixture(scope="module")
def az(problems):
    return load_problem(problems / "gbt_az.toml")


def test_eso_rows_equal_the_checkers_closed_loop(az, problems):
    """Stage (iii)'s rows (S1) of the complete ESO loop give the checker's |T|, tracking,
    |C_total·S| and |F·H1'·F_o·C_o·S| (an independent evaluation) to round-off."""
    d = load_design(problems / "designs" / "gbt_az_thesis.json")
    w = np.logspace(-2, 2, 300)
    P = az.plant.response(w)
    lr = loop_response(d, P, w)
    from qftsynth.eso import ExtendedStateObserver

    e = ExtendedStateObserver(d.eso.order, d.eso.b0, d.eso.omega0)
    fo = d.eso.feedforward.frequency_response(w)
    F = d.prefilter.frequency_response(w)
    X = np.polyval(d.controller.num, 1j * w)
    Y = np.polyval(d.controller.den, 1j * w)
    for kind, q in (
        ("stability", lr.T),
        ("control_effort", lr.C_total * lr.S),
        ("reference_effort", lr.reference_effort),
    ):
        spec = Spec(kind=kind, bound=Weight(1.0))
        rows = eso_loop_rows(
            spec, 0, P, w, e.h1_prime_response(w), e.h1_prime_h2_response(w), fo, F
        )
        ex = excess_db(rows, X, Y).reshape(P.shape)
        np.testing.assert_allclose(ex, 20 * np.log10(np.abs(q)), atol=1e-8)
    # the whole stage-(iii) constraint vector against the checker's excess on the same grid
    J = _Joint(az, w, 0.0, d.eso.b0, d.eso.omega0)
    x = J.join(*_values(d, az))
    stability = 20 * np.log10(np.abs(lr.T)).max() - 20 * math.log10(1.3)
    assert np.max(J.parts(x)[0]) == pytest.approx(stability, abs=1e-8)
    # the objective's samples and the S of the wind quadrature: the checker's C_total·S and S
    np.testing.assert_allclose(
        J.effort_db(x), 20 * np.log10(np.abs(lr.C_total * lr.S)).ravel(), atol=1e-8
    )
    S_stage = J.loop(x).s_and_ctot(P)[0]
    np.testing.assert_allclose(S_stage, lr.S, rtol=1e-9)


def _values(d, problem):
    """Structure parameters reproducing a thesis design file (from its description values)."""
    num, den = d.controller.num, d.controller.den
    k = num[-1] / den[-1]
    z, p = num[-1] / num[0], den[-1] / den[0]
    fn, fd = d.eso.feedforward.num, d.eso.feedforward.den
    wn = math.sqrt(fn[-1])
    c = {"k": k, "z": z, "p": p}
    f = {"zf": 1000.0, "pf": 1 / d.prefilter.den[0]}
    fo = {"wn": wn, "a": fn[1] / (2 * wn), "b": fd[1] / (2 * wn)}
    return c, f, fo


def test_peak_effort_of_the_hand_design(az, problems):
    """The figure of issue 13: the hand design's max |C_total·S| is 56.0 dB."""
    d = load_design(problems / "designs" / "gbt_az_thesis.json")
    v, w = noise_to_command_peak(az, d)
    assert v == pytest.approx(56.0, abs=0.1) and 9 < w < 12


def test_compare_has_a_winner_column():
    p = problem_from_dict(tomllib.loads(SMALL))
    designs = [
        Design(problem=p.name, name=f"k{k:g}", controller=RationalFunction.from_arrays([k], [1.0]))
        for k in (3, 3, 1)
    ]
    res = run_compare(p, designs, addons=())
    from qftsynth.compare import excess_rows

    h, rows = excess_rows(res)
    assert h[-1] == "winner"
    effort = next(r for r in rows if r[0].startswith("max |C_total"))
    assert effort[-1] == "k1"  # the smallest gain amplifies noise least
    rms = next(r for r in rows if r[0] == "rms")
    assert rms[-1] == "k3 = k3#2"  # identical designs tie, k = 1 is C_ref


def test_sweep_argument(az):
    j, vals = parse_sweep(az, "disturbance_rms=0.05:0.5:3")
    assert az.specs[j].kind == "disturbance_rms"
    np.testing.assert_allclose(vals, [0.05, math.sqrt(0.025), 0.5])
    assert parse_sweep(az, f"{az.specs[j].name}=0.1,0.2")[1] == [0.1, 0.2]
    for bad in (
        "disturbance_rms",
        "nosuchspec=0.1",
        "disturbance_rms=0.5:0.1:3",
        "tracking=0.1",
        "disturbance_rms=-1",
        "disturbance_rms=0.1,,0.2",
        "disturbance_rms=",
        "disturbance_rms=0.1,",
    ):
        with pytest.raises(InputError):
            parse_sweep(az, bad)


def test_plain_loop_synthesis_refuses_disturbance_rms():
    from qftsynth.synth.driver import run_synthesis

    with pytest.raises(InputError, match="ESO pipeline only"):
        run_synthesis(problem_from_dict(tomllib.loads(SMALL)))


SWEEP = """
format = "qftsynth-problem/1"
name = "sweep_small"
[plant]
models = ["1/(s*(s + 1))", "2/(s*(s + 1.5))"]
[frequencies]
design = [0.01, 0.1, 1, 10]
[[spec]]
kind = "stability"
bound = 1.5
[[spec]]
kind = "output_disturbance"
bound = 0.3
band = [0, 0.1]
name = "S"
[controller]
structure = "k*(s/z + 1)/(s/p + 1)"
params = { k = [0.01, 100], z = [0.01, 10], p = [0.1, 100] }
"""


@pytest.mark.slow
def test_sweep_front_is_certified_and_monotone(tmp_path):
    """--sweep: one certified design per bound (plus the problem's own); a tighter |S| bound
    costs noise amplification, so the front falls as the bound rises; the report has the
    figure."""
    from qftsynth.synth.sweep import run_sweep
    from qftsynth.viz.sweep import write_sweep_report

    p = problem_from_dict(tomllib.loads(SWEEP))
    j, vals = parse_sweep(p, "S=0.05,0.1")
    res = run_sweep(p, j, vals, seed=0)
    assert [q.bound for q in res.points] == [0.05, 0.1, 0.3]
    for q in res.points:
        assert q.status == "feasible" and q.value <= q.bound * (1 + 1e-6)
    peaks = [q.peak_db for q in res.points]
    assert peaks[0] > peaks[1] > peaks[2]
    out = write_sweep_report(res, tmp_path / "front")
    for f in ("sweep.json", "front.png", "report.html", "design_0.json"):
        assert (out / f).is_file()
    assert "data:image/png;base64," in (out / "report.html").read_text()


def test_joint_stage_with_b0_free_is_the_fixed_b0_stage_at_that_b0(az, problems):
    """With a b0 range the joint final stage carries ln b0 after ln ω0; at any b0 its
    constraints and effort are those of the stage with that b0 fixed."""
    from dataclasses import replace

    d = load_design(problems / "designs" / "gbt_az_thesis.json")
    azr = replace(az, eso=replace(az.eso, b0=(0.01, 0.04)))
    w = np.logspace(-2, 2, 200)
    c, f, fo = _values(d, az)
    J3 = _Joint(azr, w, 0.0, 0.02, d.eso.omega0, free_omega0=True, free_b0=True)
    lo, hi = J3.bounds()
    assert (lo[-1], hi[-1]) == pytest.approx((math.log(0.01), math.log(0.04)))
    assert (lo[-2], hi[-2]) == pytest.approx(tuple(math.log(v) for v in az.eso.omega0))
    for b0 in (0.02, 0.03):
        x3 = np.r_[J3.join(c, f, fo)[:-1], math.log(b0)]
        assert J3.b0_of(x3) == pytest.approx(b0) and J3.omega0_of(x3) == d.eso.omega0
        J2 = _Joint(azr, w, 0.0, b0, d.eso.omega0, free_omega0=True)
        x2 = J2.join(c, f, fo)
        np.testing.assert_allclose(J3.g(x3), J2.g(x2), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(J3.effort_db(x3), J2.effort_db(x2), rtol=1e-12)
    with pytest.raises(ValueError, match="omega0"):
        _Joint(azr, w, 0.0, 0.02, d.eso.omega0, free_b0=True)


def test_joint_stage_with_a_negative_b0_range(az, problems):
    """A b0 range of negative values (a plant of negative high-frequency gain): the joint
    stage works on ln |b0| and keeps the sign."""
    from dataclasses import replace

    d = load_design(problems / "designs" / "gbt_az_thesis.json")
    azr = replace(az, eso=replace(az.eso, b0=(-0.04, -0.01)))
    w = np.logspace(-2, 2, 50)
    J3 = _Joint(azr, w, 0.0, -0.02, d.eso.omega0, free_omega0=True, free_b0=True)
    lo, hi = J3.bounds()
    assert (lo[-1], hi[-1]) == pytest.approx((math.log(0.01), math.log(0.04)))
    x = J3.join(*_values(d, az))
    assert J3.b0_of(x) == pytest.approx(-0.02)
    assert J3.eso_of(np.r_[x[:-1], math.log(0.03)]).b0 == pytest.approx(-0.03)
