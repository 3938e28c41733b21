"""The independent checker: spec excess, closed-loop stability of every member, certificates."""

import json
import math

import control
import numpy as np
import pytest

from qftsynth.check import (
    check_design,
    closed_loop_stable,
    controller_polynomials,
    nyquist_unstable_count,
)
from qftsynth.cli import main
from qftsynth.design import Design, EsoDesign, RationalFunction, load_design
from qftsynth.plants import RationalModel
from qftsynth.problem import load_problem, problem_from_dict


def _problem(plant: dict, specs: list, design=(0.1, 1, 10), **extra):
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "t",
            "plant": plant,
            "frequencies": {"design": list(design)},
            "spec": specs,
            **extra,
        }
    )


def _design(num, den, **kw):
    return Design(problem="t", controller=RationalFunction.from_arrays(num, den), **kw)


@pytest.mark.slow
def test_partly_unstable_family_is_counted():
    # k(s+a)/(s^2-2.5) with C = 5.18 is unstable exactly where k*5.18*a <= 2.5
    p = _problem(
        {"expr": "k*(s+a)/(s^2 - 2.5)", "params": {"k": [1, 10], "a": [0.1, 1]}},
        [{"kind": "stability", "bound": 10}],
    )
    cert = check_design(p, _design([5.18], [1]))
    names, vals = p.plant.resample(random=p.check.plants, seed=p.check.seed).parameter_values()
    a, k = vals[:, names.index("a")], vals[:, names.index("k")]
    expected = int(np.sum(k * 5.18 * a <= 2.5))
    assert expected > 50
    assert not cert.stable and cert.unstable_plants == expected
    assert cert.status == "fail"


def test_manual_ex1_violation_matches_python_control(problems):
    p = load_problem(problems / "toolbox_ex1.toml")
    d = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    cert = check_design(p, d)
    stab = next(r for r in cert.specs if r.kind == "stability")
    s = control.tf("s")
    L = 10 / ((s + 1) * (s + 20)) * 379 * (s / 42 + 1) / (s / 165 + 1)
    w = np.logspace(1, 3, 40001)
    tmax = np.max(np.abs(control.feedback(L, 1)(1j * w)))
    assert stab.worst_excess_db == pytest.approx(20 * math.log10(tmax / 1.2), abs=2e-4)
    assert "k=10" in stab.at_plant and "a=1," in stab.at_plant
    assert cert.stable and not cert.passed


def test_lightly_damped_mode_between_grid_points_is_found():
    # a resonance at 3.3 rad/s with zeta = 0.001 lies between the points of a coarse grid
    p = _problem(
        {"models": ["1/(s^2 + 0.0066*s + 10.89)"]},
        [{"kind": "output_disturbance", "bound": 3.0}],
        frequencies={"design": [1.0], "check": {"points": 30}},
    )
    d = _design([0.5], [1])
    refined = check_design(p, d)
    coarse = check_design(p, d, refine=False)
    worst = refined.specs[0].worst_excess_db
    S = control.feedback(1, control.tf([0.5], [1, 0.0066, 10.89]))
    w = np.linspace(3.3, 3.45, 300001)
    exact = 20 * math.log10(np.max(np.abs(S(1j * w))) / 3.0)
    assert exact > 15
    assert worst == pytest.approx(exact, abs=0.01)
    assert refined.specs[0].at_omega == pytest.approx(math.sqrt(10.89 + 0.5), rel=2e-3)
    assert not refined.passed
    grid = p.check_grid()  # the plain 30-point grid misses the peak by far
    on_grid = 20 * math.log10(np.max(np.abs(S(1j * grid))) / 3.0)
    assert on_grid < exact - 10
    assert coarse.specs[0].worst_excess_db == pytest.approx(exact, abs=0.01)  # zoom finds it


def test_stability_by_poles_agrees_with_python_control():
    rng = np.random.default_rng(0)
    for _ in range(30):
        den = np.poly(rng.normal(-1, 2, 3))
        num = rng.normal(0, 3, 2)
        cn, cd = rng.normal(1, 2, 2), np.array([1.0, abs(rng.normal(3, 1))])
        ours = closed_loop_stable(RationalModel(num, den), cn, cd)
        cl = control.feedback(control.tf(num, den) * control.tf(cn, cd), 1)
        ref = bool(np.all(np.real(cl.poles()) < 0))
        assert ours == ref


def test_nyquist_count_agrees_with_poles():
    w = np.logspace(-4, 4, 20000)
    for k in (0.5, 2.0, 20.0):
        # open-loop unstable plant k/(s-1): stable in closed loop for k > 1
        L = k / (1j * w - 1)
        z = nyquist_unstable_count(L, w, open_rhp=1, integrators=0)
        assert round(z) == (0 if k > 1 else 1)
        # integrating plant with lag: k/(s(s+1)(s+2)) unstable for k > 6
        L = k / (1j * w * (1j * w + 1) * (1j * w + 2))
        z = nyquist_unstable_count(L, w, open_rhp=0, integrators=1)
        assert round(z) == (0 if k < 6 else 2)


def test_measured_plants_use_the_nyquist_test(tmp_path):
    w = np.logspace(-3, 3, 600)
    rows = ["omega," + ",".join(f"p{i}_re,p{i}_im" for i in range(3))]
    gains = [1.0, 3.0, 9.0]  # 9/(s(s+1)(s+2))·... unstable with the controller below
    resp = [g / (1j * w * (1j * w + 1) * (1j * w + 2)) for g in gains]
    for i, om in enumerate(w):
        rows.append(f"{om}," + ",".join(f"{r[i].real},{r[i].imag}" for r in resp))
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    p = problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "frd",
            "plant": {"frd": "m.csv"},
            "frequencies": {"design": [0.1, 1]},
            "spec": [{"kind": "stability", "bound": 100}],
        },
        base=tmp_path,
    )
    cert = check_design(p, _design([1.0], [1.0]))
    assert cert.unstable_plants == 1 and "p2" in cert.unstable_examples[0]


def test_delayed_members_checked_by_nyquist():
    # e^{-Ts}·k/(s+1) with C = 1: unstable when k > 1 and the delay is large enough
    p = _problem(
        {"models": ["exp(-0.1*s)*2/(s+1)", "exp(-2*s)*4/(s+1)"]},
        [{"kind": "stability", "bound": 100}],
    )
    cert = check_design(p, _design([1.0], [1.0]))
    assert cert.unstable_plants == 1 and cert.unstable_examples == ("model 1",)


def test_disk_family_robust_stability():
    p = _problem(
        {"expr": "1/(s+1)", "uncertainty": {"kind": "multiplicative", "weight": 0.5}},
        [{"kind": "stability", "bound": 5}],
    )
    assert check_design(p, _design([1.0], [1.0])).stable  # |W T0| = 0.5|1/(s+2)|
    assert check_design(p, _design([30.0], [1.0])).stable  # max |W T0| = 0.5·30/31
    big = _problem(
        {"expr": "1/(s+1)", "uncertainty": {"kind": "multiplicative", "weight": 1.5}},
        [{"kind": "stability", "bound": 5}],
    )
    assert not check_design(big, _design([30.0], [1.0])).stable  # 1.5·30/31 > 1


def test_discrete_controller_poles_of_zoh_loop():
    p = _problem({"models": ["1/(s*(s+1))"]}, [{"kind": "stability", "bound": 3}])
    Ts = 0.5
    for kp, ok in ((0.5, True), (8.0, False)):
        d = Design(problem="t", controller=RationalFunction((kp,), (1.0,), Ts))
        cert = check_design(p, d)
        Pd = control.sample_system(control.tf([1], [1, 1, 0]), Ts, "zoh")
        ref = bool(np.all(np.abs(control.feedback(Pd * kp, 1).poles()) < 1))
        assert cert.stable == ref == ok


def test_eso_controller_polynomials_match_closed_form():
    e = EsoDesign(
        order=2,
        b0=0.02,
        omega0=4.0,
        feedforward=RationalFunction.from_arrays(
            [1, 2 * 0.01 * 3.84, 3.84**2], [1, 2 * 3.84, 3.84**2]
        ),
    )
    d = _design([10 / 0.3, 10], [1 / 4.3, 1], eso=e)
    num, den = controller_polynomials(d)
    w = np.logspace(-2, 2, 50)
    s = 1j * w
    D = (s + 4) ** 3
    h1p = D / (D - 64)
    h2 = 64 * s**2 / (0.02 * D)
    fo = (s**2 + 2 * 0.01 * 3.84 * s + 3.84**2) / (s**2 + 2 * 3.84 * s + 3.84**2)
    co = 10 * (s / 0.3 + 1) / (s / 4.3 + 1)
    np.testing.assert_allclose(
        np.polyval(num, s) / np.polyval(den, s), h1p * (fo * co + h2), rtol=1e-9
    )


@pytest.mark.slow
def test_check_cli_json_and_report(problems, tmp_path, capsys):
    out = tmp_path / "c1"
    code = main(
        [
            "check",
            str(problems / "toolbox_ex1.toml"),
            str(problems / "designs" / "toolbox_ex1_manual.json"),
            "--out",
            str(out),
            "--json",
        ]
    )
    data = json.loads(capsys.readouterr().out)
    assert code == 1 and data["status"] == "fail"
    assert set(data) >= {
        "status",
        "stable",
        "unstable_plants",
        "plants_checked",
        "frequencies_checked",
        "specs",
    }
    assert data["plants_checked"] >= 2000 and data["frequencies_checked"] >= 2000
    for s in data["specs"]:
        assert set(s) >= {"kind", "worst_excess_db", "at_omega", "at_plant"}
    for f in ("certificate.json", "nichols.png", "bode.png", "report.md", "report.html"):
        assert (out / f).stat().st_size > 0
    assert json.loads((out / "certificate.json").read_text())["status"] == "fail"


def test_disk_extremes_are_exact_over_the_whole_disk():
    from qftsynth.check._response import disk_extremes

    rng = np.random.default_rng(0)
    th = np.linspace(0, 2 * np.pi, 400)
    rr = np.sqrt(np.linspace(0, 1, 300))
    for _ in range(150):
        a, b, c, d = rng.normal(size=4) + 1j * rng.normal(size=4)
        cen, r = rng.normal() + 1j * rng.normal(), abs(rng.normal()) * 0.5
        hi, lo = disk_extremes(
            *(np.array([x]) for x in (a, b, c, d)), np.array([cen]), np.array([r])
        )
        P = cen + r * rr[:, None] * np.exp(1j * th)[None, :]
        q = np.abs((a * P + b) / (c * P + d))
        if np.isfinite(hi[0]):
            assert q.max() == pytest.approx(hi[0], rel=2e-3)
        else:
            assert abs(-d / c - cen) <= r  # the pole lies in the disk
        assert q.min() >= lo[0] - 1e-9
        if lo[0] == 0 and np.isfinite(hi[0]):
            assert abs(-b / a - cen) <= r  # the zero lies in the disk
        elif np.isfinite(hi[0]):
            assert q.min() == pytest.approx(lo[0], rel=2e-3, abs=2e-3 * hi[0])


def test_disk_family_with_zero_inside_fails_lower_bounds():
    # |W| >= 1 puts P = 0 inside the disk: no loop keeps |T| above a lower bound there
    p = _problem(
        {"expr": "1/(s+1)", "uncertainty": {"kind": "multiplicative", "weight": 1.5}},
        [{"kind": "tracking", "lower": 0.1, "upper": 10, "band": [0, 1]}],
    )
    cert = check_design(p, _design([5.0], [1.0]))
    assert cert.specs[0].worst_excess_db == float("inf")


@pytest.mark.slow
def test_unstable_prefilter_fails():
    p = _problem({"expr": "k/(s+1)", "params": {"k": [1, 2]}}, [{"kind": "stability", "bound": 5}])
    good = check_design(
        p, _design([10.0], [1.0], prefilter=RationalFunction.from_arrays([1.0], [0.01, 1.0]))
    )
    bad = check_design(
        p, _design([10.0], [1.0], prefilter=RationalFunction.from_arrays([1.0], [-0.01, 1.0]))
    )
    assert good.passed and not bad.passed and not bad.stable


@pytest.mark.slow
def test_band_beyond_the_grid_is_checked_or_failed():
    p = _problem(
        {"expr": "k/((s+1)*(s+20))", "params": {"k": [1, 10]}},
        [{"kind": "control_effort", "bound": 1e-3, "band": [200, 1000]}],
    )
    cert = check_design(p, _design([379 / 42, 379], [1 / 165, 1]))
    r = cert.specs[0]
    assert r.applicable and not r.met and r.at_omega >= 200
    disc = Design(problem="t", controller=RationalFunction((1.0,), (1.0,), 0.02))
    cert = check_design(p, disc)  # 0.8·π/Ts = 125.7 rad/s < 200: not verifiable
    assert not cert.specs[0].met and "not verified" in cert.specs[0].note


def test_measured_data_that_cannot_decide_is_not_stable(tmp_path):
    w = np.linspace(0.01, 0.25, 80)
    P = 10 / (1j * w + 1) ** 3
    rows = ["omega,p_re,p_im"] + [f"{a},{b.real},{b.imag}" for a, b in zip(w, P, strict=True)]
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    p = problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "frd",
            "plant": {"frd": "m.csv"},
            "frequencies": {"design": [0.1]},
            "spec": [{"kind": "stability", "bound": 100}],
        },
        base=tmp_path,
    )
    cert = check_design(p, _design([1.0], [1.0]))
    assert not cert.stable and "undecided" in cert.unstable_examples[0]


def test_check_overrides_are_validated(problems):
    from qftsynth.errors import InputError

    p = load_problem(problems / "toolbox_ex1.toml")
    d = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    for kw in ({"points": 1}, {"plants": -1}, {"seed": -1}):
        with pytest.raises(InputError):
            check_design(p, d, **kw)


def test_ill_posed_loop_is_not_stable():
    # P = -(s+3)/(s+2), C = 1: 1 + L(∞) = 0, the closed loop is improper
    assert not closed_loop_stable(
        RationalModel(np.array([-1.0, -3.0]), np.array([1.0, 2.0])),
        np.array([1.0]),
        np.array([1.0]),
    )


def test_very_wide_frequency_range_and_integrators():
    # poles at 1e-3 and 1e4 rad/s, an integrator, checked from 1e-4 to 1e5 rad/s
    p = _problem(
        {"models": ["1e4*(s+1)/(s*(s+1e-3)*(s+1e4))"]},
        [{"kind": "stability", "bound": 1.5}],
        frequencies={
            "design": [1e-3, 1.0, 1e4],
            "check": {"min": 1e-4, "max": 1e5, "points": 3000},
        },
    )
    d = _design([2.0], [1.0])
    cert = check_design(p, d)
    L = control.tf([2e4, 2e4], np.polymul([1, 1e-3, 0], [1, 1e4]))
    w = np.logspace(-4, 5, 200001)
    tmax = np.max(np.abs(control.feedback(L, 1)(1j * w)))
    assert cert.specs[0].worst_excess_db == pytest.approx(20 * math.log10(tmax / 1.5), abs=1e-3)
    assert cert.stable == bool(np.all(control.feedback(L, 1).poles().real < 0))
    assert cert.omega_range[0] <= 1e-4 * 1.0001 and cert.omega_range[1] >= 1e5 * 0.9999


def test_peak_beyond_the_check_range_is_found():
    # |T| <= 1.2 holds for every ω (no band): a loop whose closed-loop resonance lies far above
    # [check] omega_max must fail there, not pass on a grid that ends below it
    p = _problem(
        {"expr": "k/(s + 1)", "params": {"k": [1, 2]}},
        [
            {"kind": "stability", "bound": 1.2},
            {"kind": "output_disturbance", "bound": 2.0, "band": [0.01, 10]},
        ],
        design=(0.1, 1, 10),
    )
    d = _design([1e5], [1e-4, 1])  # 1e5/(s/1e4 + 1): ω_n ≈ 3e4 rad/s, ζ ≈ 0.16
    s = control.tf("s")
    w = np.logspace(3, 6, 20001)
    peak = max(
        np.max(np.abs(control.feedback(k / (s + 1) * 1e5 / (s / 1e4 + 1), 1)(1j * w)))
        for k in (1, 2)
    )
    assert peak > 2.5
    cert = check_design(p, d)
    stab = next(r for r in cert.specs if r.kind == "stability")
    assert not cert.passed and stab.at_omega > 1e4
    assert stab.worst_excess_db == pytest.approx(20 * math.log10(peak / 1.2), abs=0.05)
    assert any("without a band" in n for n in cert.notes)
    # a banded spec is checked only in its band: its verdict does not depend on the tails
    dist = next(r for r in cert.specs if r.kind == "output_disturbance")
    assert dist.met and dist.at_omega <= 10


def test_stacked_roots_are_the_roots_of_each_polynomial():
    """scaled_roots_many solves equal-degree companion matrices in one call: each member's
    roots are still its own (against numpy's roots, mixed degrees, zero roots, constants)."""
    from qftsynth.check import scaled_roots, scaled_roots_many

    rng = np.random.default_rng(7)
    polys = [rng.normal(size=rng.integers(1, 8)) for _ in range(60)]
    polys += [np.array([2.0, 3.0, 0.0, 0.0]), np.array([0.0, 1.0, 5.0]), np.array([4.0])]
    many = scaled_roots_many(polys)
    for p, r in zip(polys, many, strict=True):
        assert np.array_equal(r, scaled_roots(p))
        ref = np.roots(np.trim_zeros(p, "f"))
        assert r.size == ref.size
        for x in ref:
            assert np.min(np.abs(r - x)) <= 1e-6 * max(1.0, abs(x))


def test_closed_loop_poles_have_their_closed_form_magnitudes():
    """k/(s+a) under a static gain g has its pole at -(a + k·g): the value, not only its sign
    (the grid's refinement around lightly damped modes and its tails use the magnitudes)."""
    from qftsynth.check import closed_loop_poles, scaled_roots

    assert np.allclose(scaled_roots(np.array([1.0, -4.0])), [4.0])
    assert np.allclose(np.sort(scaled_roots(np.array([1.0, 3.0, 2.0])).real), [-2.0, -1.0])
    m = RationalModel(np.array([3.0]), np.array([1.0, 2.0]), 0.0, None)
    assert np.allclose(closed_loop_poles(m, np.array([5.0]), np.array([1.0])), [-17.0])
    # a lightly damped pair at 40 rad/s, ζ = 0.01, in the loop with a tiny gain
    wn, z = 40.0, 0.01
    m = RationalModel(np.array([wn**2]), np.array([1.0, 2 * z * wn, wn**2]), 0.0, None)
    poles = closed_loop_poles(m, np.array([1e-9]), np.array([1.0]))
    assert np.allclose(np.abs(poles), wn, rtol=1e-6)


def test_row_preparation_and_characteristics_match_the_single_member_path():
    """The checker scales (and forms the characteristic polynomials of) thousands of members
    together; every member's result is the single-member computation's, to the bit: leading
    and trailing zeros, constants and ill-posed loops included."""
    from qftsynth.check._poles import (
        _scaled_monic,
        _scaled_monic_rows,
        characteristic,
        characteristic_many,
        ill_posed,
    )

    rng = np.random.default_rng(3)
    for width in range(1, 9):
        P = rng.standard_normal((200, width)) * 10.0 ** rng.uniform(-6, 6, (200, width))
        P[::7, 0] = 0.0
        P[::5, -1] = 0.0
        P[::11, -2:] = 0.0
        P[::13] = 0.0
        for row, got in zip(P, _scaled_monic_rows(P), strict=True):
            want = _scaled_monic(row)
            assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]
    models = [
        RationalModel(
            rng.standard_normal(rng.integers(1, 4)),
            np.concatenate([[1.0], rng.standard_normal(rng.integers(1, 5))]),
        )
        for _ in range(300)
    ]
    models.append(RationalModel(np.array([-1.0, 0.0]), np.array([1.0, 1.0])))  # 1 + L(∞) = 0
    models.append(RationalModel(np.array([0.0, 2.0]), np.array([1.0, 3.0])))  # leading zero
    # controller polynomials of three coefficients: sums of three products, order-sensitive
    cnum, cden = np.array([1.0, 0.5, 0.07]), np.array([1.0, 2.0, 0.3])
    for m, got in zip(models, characteristic_many(models, cnum, cden), strict=True):
        if ill_posed(m, cnum, cden):
            assert got is None
        elif got is not None:
            assert np.array_equal(got, characteristic(m.num, m.den, cnum, cden))
    assert sum(c is None for c in characteristic_many(models, cnum, cden)) <= 3


def test_nyquist_count_is_the_unwrapped_phase_travel():
    """The count sums the principal phase steps of 1 + L (one argument per point); it is the
    travel of np.unwrap's phase, and a step above π/2 still makes it undecided (NaN)."""
    rng = np.random.default_rng(11)
    w = np.logspace(-3, 3, 6000)
    s = 1j * w
    for _ in range(40):
        k, a, T = rng.uniform(0.2, 8.0), rng.uniform(0.2, 5.0), rng.uniform(0.0, 0.5)
        L = k * np.exp(-T * s) / (s * (s / a + 1))
        ph = np.unwrap(np.angle(1.0 + L))
        want = -((2 * (ph[-1] - ph[0]) - np.pi) / (2 * np.pi))
        z = nyquist_unstable_count(L, w, open_rhp=0, integrators=1)
        if np.max(np.abs(np.diff(ph))) > np.pi / 2:
            assert np.isnan(z)
        else:
            assert z == pytest.approx(want, abs=1e-9)
    # too coarse a grid for the delay's spin where |L| is large: undecided, not a count
    w = np.logspace(-3, 3, 40)
    L = 5.0 * np.exp(-2.0 * 1j * w) / (1j * w)
    assert np.isnan(nyquist_unstable_count(L, w, open_rhp=0, integrators=1))
