"""Units of the synthesis engine: rows, cone steps, stability oracle, objectives, prefilter."""

import numpy as np
import pytest

from qftsynth.check import closed_loop_stable
from qftsynth.plants import RationalModel
from qftsynth.specs import Spec, Weight
from qftsynth.structures import Structure
from qftsynth.synth.convex import solve_cone_step
from qftsynth.synth.formulation import excess_db, loop_rows, spread_rows, tracking_rows
from qftsynth.synth.objectives import crossover_frequency
from qftsynth.synth.oracle import StabilityOracle
from qftsynth.synth.prefilter import TrackingBand, _allpole_kind, fit_prefilter


def _templates(rng, n=7, m=9):
    w = np.logspace(-1, 2, m)
    k = rng.uniform(1, 10, (n, 1))
    a = rng.uniform(1, 10, (n, 1))
    s = 1j * w[None, :]
    return w, k * a / (s * (s + a))


def test_loop_rows_equal_closed_loop_functions():
    rng = np.random.default_rng(0)
    w, P = _templates(rng)
    C = 30 * (1j * w / 2 + 1) / (1j * w / 50 + 1)
    X, Y = C, np.ones_like(C)
    S = 1 / (1 + P * C)
    expect = {
        "stability": P * C * S,
        "output_disturbance": S,
        "input_disturbance": P * S,
        "control_effort": C * S,
    }
    for kind, q in expect.items():
        spec = Spec(kind=kind, bound=Weight(0.5))
        rows = loop_rows(spec, 0, P, w)
        ex = excess_db(rows, X, Y).reshape(P.shape)
        np.testing.assert_allclose(ex, 20 * np.log10(np.abs(q) / 0.5), atol=1e-9)


def test_spread_and_tracking_rows():
    rng = np.random.default_rng(1)
    w, P = _templates(rng)
    C = 30 * (1j * w / 2 + 1) / (1j * w / 50 + 1)
    T = P * C / (1 + P * C)
    spec = Spec.from_mapping({"kind": "tracking", "lower": 0.5, "upper": 2.0})
    rows = spread_rows(spec, 0, P, w, T, extremes=P.shape[0])
    ex = excess_db(rows, C, np.ones_like(C))
    mag = np.abs(T)
    spread = 20 * np.log10(mag.max(0) / mag.min(0)) - 20 * np.log10(4.0)
    worst = np.full(w.size, -np.inf)
    np.maximum.at(worst, rows.freq, ex)
    np.testing.assert_allclose(worst, spread, atol=1e-9)
    F = np.full(w.size, 0.9 + 0j)
    tr = tracking_rows(spec, 0, P, w, F)
    ex = excess_db(tr, C, np.ones_like(C))
    up = 20 * np.log10(np.abs(F * T) / 2.0).ravel()
    lo = 20 * np.log10(0.5 / np.abs(F * T)).ravel()
    np.testing.assert_allclose(np.sort(ex), np.sort(np.concatenate([up, lo])), atol=1e-9)


def test_coefficient_jacobian_matches_finite_differences():
    import casadi as ca

    st = Structure.parse("k*(s/z+1)/(s*(s/p+1))", {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e4]})
    z0 = st.to_scaled({"k": 200.0, "z": 3.0, "p": 300.0})
    num, den, jn, jd = st.coefficients_scaled(z0)
    # the stacked output is, number for number, the four separate outputs of the same map
    z = ca.SX.sym("z", 3)
    sym_n, sym_d = st.symbolic_coefficients(
        {n: ca.exp(z[i]) for i, n in enumerate(st.free_parameters)}
    )
    nv = ca.vertcat(*[ca.SX(x) / sym_d[0] for x in sym_n])
    dv = ca.vertcat(*[ca.SX(x) / sym_d[0] for x in sym_d])
    ref = ca.Function("ref", [z], [nv, dv, ca.jacobian(nv, z), ca.jacobian(dv, z)])(z0)
    for got, want in zip((num, den, jn, jd), ref, strict=True):
        assert np.array_equal(got, np.array(want).reshape(got.shape))
    assert jn.shape == (num.size, 3) and jd.shape == (den.size, 3)
    h = 1e-6
    for i in range(3):
        dz = np.zeros(3)
        dz[i] = h
        n1, d1, _, _ = st.coefficients_scaled(z0 + dz)
        n0, d0, _, _ = st.coefficients_scaled(z0 - dz)
        # central differences of coefficients up to ~1e4: round-off ~1e-12·1e4/h
        np.testing.assert_allclose(jn[:, i], (n1 - n0) / (2 * h), rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(jd[:, i], (d1 - d0) / (2 * h), rtol=1e-6, atol=1e-4)


def test_cone_step_is_an_inner_approximation():
    """Any step the cone program accepts (t <= 0) satisfies the original rows (S4)."""
    rng = np.random.default_rng(2)
    w, P = _templates(rng)
    st = Structure.parse("k*(s/z+1)/(s/p+1)", {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e4]})
    v = {"k": 200.0, "z": 3.0, "p": 300.0}
    spec = Spec(kind="stability", bound=Weight(1.3))
    rows = loop_rows(spec, 0, P, w)
    num, den, dnum, dden = st.coefficient_jacobian(v)
    s = 1j * w
    X, Y = np.polyval(num, s), np.polyval(den, s)
    dX = np.array([np.polyval(r, s) for r in dnum])
    dY = np.array([np.polyval(r, s) for r in dden])
    assert excess_db(rows, X, Y).max() < 0
    delta, t = solve_cone_step(
        rows,
        X,
        Y,
        dX,
        dY,
        -np.full(3, 0.5),
        np.full(3, 0.5),
        phase=2,
        gradient=np.array([1.0, -1.0, 1.0]),
    )
    assert t <= 0
    # affine structure: the stepped coefficients are an exact member; rows hold there
    Xn = np.polyval(num + delta @ dnum, s)
    Yn = np.polyval(den + delta @ dden, s)
    assert excess_db(rows, Xn, Yn).max() <= 1e-6


def test_stability_oracle_agrees_with_checker():
    rng = np.random.default_rng(4)
    models = []
    for _ in range(20):
        k, a = rng.uniform(1, 10, 2)
        models.append(RationalModel(np.array([k * a]), np.array([1.0, a, 0.0])))
    oracle = StabilityOracle(models)
    for _ in range(10):
        kc, z, p = 10 ** rng.uniform(-1, 3), 10 ** rng.uniform(-1, 2), 10 ** rng.uniform(0, 3)
        cn, cd = np.array([kc / z, kc]), np.array([1 / p, 1.0])
        bad = set(oracle.unstable(cn, cd).tolist())
        ref = {i for i, m in enumerate(models) if not closed_loop_stable(m, cn, cd)}
        assert bad == ref


def test_crossover_frequency():
    w = np.logspace(-2, 2, 400)
    assert crossover_frequency(3.0 / (1j * w), w) == pytest.approx(3.0, rel=1e-3)


def test_prefilter_fit_lands_inside_a_band():
    st = Structure.parse("1/((s/wf)^2 + 2*zf*s/wf + 1)", {"wf": [0.1, 100], "zf": [0.3, 3]})
    w = np.logspace(-2, 1.2, 120)
    F0 = np.abs(st.frequency_response(w, {"wf": 4.0, "zf": 0.7}))
    band = TrackingBand(w, F0 * 10 ** (-0.5 / 20), F0 * 10 ** (0.5 / 20))
    fit = fit_prefilter(st, band)
    assert fit.tau > 0.3


ALL_POLE = [
    ("1/(s/p + 1)", {"p": [0.1, 100]}, {"p": 5.0}),
    ("k/(s/p + 1)", {"k": [0.5, 2], "p": [0.1, 100]}, {"k": 1.2, "p": 5.0}),
    ("wf^2/(s^2 + 2*zf*wf*s + wf^2)", {"wf": [0.1, 100], "zf": [0.1, 3]}, {"wf": 2.0, "zf": 0.4}),
    ("1/((s/wf)^2 + 2*zf*s/wf + 1)", {"wf": [0.1, 100], "zf": [0.3, 3]}, {"wf": 3.0, "zf": 0.7}),
    ("1/((s/4)^2 + z*s + 1)", {"z": [0.05, 2]}, {"z": 0.35}),
]


def _band_around(st, values, lo_db=-0.5, hi_db=0.5):
    w = np.logspace(-2, 2, 300)
    F0 = np.abs(st.frequency_response(w, values))
    return w, TrackingBand(w, F0 * 10 ** (lo_db / 20), F0 * 10 ** (hi_db / 20))


def _inside(st, fit, band):
    F = np.abs(st.frequency_response(band.omega, fit.values))
    return bool(np.all((F >= band.lo) & (F <= band.hi)))


@pytest.mark.slow
@pytest.mark.parametrize("expr,params,true", ALL_POLE, ids=[c[0] for c in ALL_POLE])
def test_prefilter_lp_recovers_a_band_built_from_a_known_f(expr, params, true):
    st = Structure.parse(expr, params)
    assert _allpole_kind(st) is not None  # detected from the rational form
    _, band = _band_around(st, true, -3.5, 2.3)
    fit = fit_prefilter(st, band, method="lp")
    assert fit is not None
    assert all(params[k][0] <= v <= params[k][1] for k, v in fit.values.items())
    assert _inside(st, fit, band) and fit.tau > 0.2
    # (S10) is the global optimum of (S9): never below the SLSQP path
    assert fit.tau >= fit_prefilter(st, band, method="nlp").tau - 1e-6
    assert fit_prefilter(st, band).values == fit.values  # auto takes the LP path


@pytest.mark.parametrize(
    "expr,params",
    [
        ("(s/z + 1)/(s/p + 1)", {"z": [0.1, 100], "p": [0.1, 100]}),  # numerator not constant
        ("1/((s/w)^2 + s/w + 1)", {"w": [0.1, 100]}),  # image is a curve in c
    ],
)
def test_prefilter_lp_not_applicable_falls_back(expr, params):
    st = Structure.parse(expr, params)
    assert _allpole_kind(st) is None
    _, band = _band_around(st, st.representative())
    assert fit_prefilter(st, band, method="lp") is None
    fit = fit_prefilter(st, band)
    assert _inside(st, fit, band)


def test_prefilter_lp_outside_the_ranges_falls_back():
    # the band of a lightly damped F (ζ = 0.15) with ζ restricted to [0.3, 3]: the LP optimum
    # maps outside the range, the SLSQP path returns the best in-range F
    st = Structure.parse("1/((s/wf)^2 + 2*zf*s/wf + 1)", {"wf": [0.1, 100], "zf": [0.3, 3]})
    free = Structure.parse("1/((s/wf)^2 + 2*zf*s/wf + 1)", {"wf": [0.1, 100], "zf": [0.01, 3]})
    _, band = _band_around(free, {"wf": 3.0, "zf": 0.15}, -0.3, 0.3)
    assert fit_prefilter(free, band, method="lp").values["zf"] < 0.3
    assert fit_prefilter(st, band, method="lp") is None
    fit = fit_prefilter(st, band)
    assert 0.3 <= fit.values["zf"] <= 3 and fit.tau < 0
