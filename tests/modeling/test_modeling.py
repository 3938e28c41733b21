"""Modelling toolkit: modal models and HSVs, RGA, interval models, FRF estimation, ERA."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qftsynth.errors import InputError
from qftsynth.modeling import frf, interval, modal, okid, rga


# -- modal ----------------------------------------------------------------------------
def test_modal_state_space_residues_and_acceleration():
    f, z = [0.5, 1.3], 0.01
    sys = modal.modal_state_space(f, z, [1.0, 2.0], c_pos=[[3.0, 0.5]], c_acc=None)
    w = 2 * np.pi * np.asarray(f)
    s = 0.7j
    expect = 3.0 / (s**2 + 2 * z * w[0] * s + w[0] ** 2) + 1.0 / (
        s**2 + 2 * z * w[1] * s + w[1] ** 2
    )
    assert complex(sys(s)) == pytest.approx(expect, rel=1e-12)
    acc = modal.modal_state_space(f, z, [1.0, 2.0], c_acc=[[3.0, 0.5]])
    assert complex(acc(s)) == pytest.approx(s**2 * expect, rel=1e-10)


def test_approximate_hsv_matches_exact_for_separated_modes():
    # well separated, lightly damped modes: (2.9) is accurate (Gawronski)
    sys = modal.modal_state_space([0.5, 2.0, 7.0], 0.005, [1.0, 0.8, 0.5], c_pos=[[1.0, 0.6, 0.9]])
    g = np.sort(modal.approximate_hsv(sys))[::-1]
    h = modal.exact_hsv(sys)
    np.testing.assert_allclose(h[::2], g, rtol=0.02)  # exact HSVs come in near-equal pairs


def test_gbt_tach_channel_hsv_is_scaled_table():
    from qftsynth import gbt

    st = gbt.structure("el", 60.0, "reduced")
    tach = control.ss(st.A[2:, 2:], st.B[2:], st.C[:1, 2:], 0.0)
    cal = gbt.load_data()["calibration"]["el"]
    table = [r["hsv"] for r in gbt.mode_table("el", "reduced")]
    np.testing.assert_allclose(
        modal.approximate_hsv(tach), cal["hsv_scale"] * np.asarray(table), rtol=1e-9
    )


def test_exact_hsv_skips_rigid_body():
    sys = modal.modal_state_space([0.0, 1.0], 0.01, [1.0, 1.0], c_pos=[[1.0, 1.0]])
    assert np.isinf(modal.approximate_hsv(sys)[0])
    h = modal.exact_hsv(sys)
    assert h.size == 2 and np.all(np.isfinite(h))


def test_select_modes_reproduces_table_2_1():
    from qftsynth import gbt

    for axis in ("az", "el"):
        m = gbt.load_data()["modes"][axis]
        idx = modal.select_modes(m["freq_hz"], m["hsv"], threshold=0.1, fmax=2.0)
        chosen = sorted(m["freq_hz"][i] for i in idx)
        structural = sorted(f for f in m["selected"] if f <= 2.0)
        assert chosen == structural


def test_modal_from_nodal_projection():
    rng = np.random.default_rng(1)
    Phi = rng.standard_normal((6, 2))
    Aq = np.array([[0.0, 1.0], [-4.0, -0.1]])
    A = Phi @ Aq @ np.linalg.pinv(Phi)
    sysq = modal.modal_from_nodal(A, Phi @ np.array([[0.0], [1.0]]), np.ones((1, 6)), 0.0, Phi)
    np.testing.assert_allclose(sysq.A, Aq, atol=1e-10)


# -- RGA ------------------------------------------------------------------------------
def test_rga_diagonal_is_identity():
    r = rga.rga(np.diag([2.0, -5.0]))
    np.testing.assert_allclose(r.matrix, np.eye(2))
    assert r.diagonal_dominant and r.decoupled() and r.max_offdiagonal == 0.0


def test_rga_2x2_closed_form_and_dominance():
    lam = np.array([[1.0, 0.01], [-0.0116, 1.0]])
    r = rga.rga(lam)
    l11 = 1.0 / (1.0 - lam[0, 1] * lam[1, 0] / (lam[0, 0] * lam[1, 1]))
    np.testing.assert_allclose(r.matrix, [[l11, 1 - l11], [1 - l11, l11]], rtol=1e-12)
    np.testing.assert_allclose(r.matrix.sum(0), 1.0)  # rows and columns sum to one
    assert r.diagonal_dominant and r.max_offdiagonal < 2e-4  # the (2.7) kind of result
    strong = rga.rga(np.array([[1.0, 2.0], [2.0, 1.0]]))
    assert not strong.diagonal_dominant


def test_rga_of_system_at_s_equals_one():
    s = control.tf("s")
    G = control.tf(
        [[[1.0], [0.01]], [[0.01], [2.0]]],
        [[[1, 1, 0, 0], [1, 1, 0, 0]], [[1, 1, 0, 0], [1, 2, 0, 0]]],
    )
    del s
    r = rga.rga_of_system(G, 1.0)
    assert r.s == 1.0 and r.diagonal_dominant and r.decoupled(tol=1e-3)
    with pytest.raises(InputError):
        rga.rga(np.ones((2, 3)))


# -- interval model -------------------------------------------------------------------
def _family():
    # shared poles, varying zeros, like the GBT over elevation (§2.1.5)
    den = np.polymul([1, 0.02, 4.0], [1, 0.05, 25.0])
    nums = [[0.0, 1.0 + a, 0.3 * a, 25.0 + 5 * a] for a in (-0.4, -0.1, 0.0, 0.3)]
    return [control.tf(n, den) for n in nums]


@pytest.mark.parametrize("variant", ["numerator", "full"])
def test_interval_model_contains_sources(variant):
    fam = _family()
    if variant == "full":
        fam = fam + [control.tf([1.0, 0.1, 25.0], np.polymul([1, 0.03, 4.2], [1, 0.05, 25.0]))]
    iv = interval.interval_model(fam, nominal=2, variant=variant)
    assert all(iv.contains(g) for g in fam)
    for g in fam:  # coefficients inside the intervals, explicitly
        a = iv.parameters_of(g)
        assert np.all(a >= np.asarray(iv.alpha_lo) - 1e-9) and np.all(
            a <= np.asarray(iv.alpha_hi) + 1e-9
        )
    outside = control.tf([0.0, 3.0, 0.0, 60.0], fam[0].den[0][0])
    assert not iv.contains(outside)


def test_interval_envelope_covers_sources_dense_grid():
    fam = _family()
    iv = interval.interval_model(fam, nominal=2)
    w = np.logspace(-1, 1.5, 4000)
    env = iv.envelope(w)
    for g in fam:
        m = np.abs(g(1j * w))
        assert np.all(m <= env["mag_hi"] * (1 + 1e-9)) and np.all(m >= env["mag_lo"] * (1 - 1e-9))
    # and the envelope is tight at a vertex: some member reaches the upper bound
    gv = iv.response(w, iv.vertices())
    np.testing.assert_allclose(np.abs(gv).max(0), env["mag_hi"], rtol=1e-9)


def test_interval_expression_round_trips():
    fam = _family()
    iv = interval.interval_model(fam, nominal=2)
    expr = iv.expression()
    assert set(expr) <= set("0123456789.e-+*/^() s_alph")
    names = iv.intervals()
    assert list(names) == [f"alpha_{j + 1}" for j in range(len(names))]
    a = iv.parameters_of(fam[0])
    env = {k: v for k, v in zip(names, a, strict=True)}
    s = 0.3 + 1.7j
    val = eval(expr.replace("^", "**"), {"s": s, **env})  # plain arithmetic only
    assert val == pytest.approx(complex(fam[0](s)), rel=1e-9)
    assert complex(iv.response([1.7], a)[0]) == pytest.approx(complex(fam[0](1.7j)), rel=1e-9)


def test_interval_numerator_variant_rejects_moving_poles():
    with pytest.raises(InputError):
        interval.interval_model(
            [control.tf([1], [1, 1]), control.tf([1], [1, 2])], variant="numerator"
        )


def test_poly_text_exact():
    c = [1.0 / 3.0, -2.5e-17, 0.0, -7.0]
    txt = interval.poly_text(c)
    assert eval(txt.replace("^", "**"), {"s": 2.0}) == np.polyval(c, 2.0)


# -- FRF ------------------------------------------------------------------------------
def test_frf_estimate_matches_known_system():
    dt = 0.05
    sysd = control.c2d(control.tf([4.0], [1.0, 0.4, 4.0]), dt, "zoh")
    rng = np.random.default_rng(0)
    n_sw, n = 10, 2048
    u = rng.standard_normal(n_sw * n)
    y = np.squeeze(control.forced_response(sysd, U=u).outputs) + 0.01 * rng.standard_normal(u.size)
    est = frf.estimate_frf(u, y, 1 / dt, n_sweeps=n_sw, nperseg=512, window="hann")
    true = np.squeeze(sysd(np.exp(1j * 2 * np.pi * est.freq_hz * dt)))
    good = est.coherence[0] > 0.95
    assert good.sum() >= 30  # the band around and below the resonance
    np.testing.assert_allclose(est.frf[0][good], true[good], rtol=0.05, atol=0.01)
    assert est.n_averages == 40


def test_frf_bad_input():
    with pytest.raises(InputError):
        frf.estimate_frf(np.ones(10), np.ones(9), 1.0)
    with pytest.raises(InputError):
        frf.estimate_frf(np.ones(10), np.ones(10), -1.0)


# -- ERA / OKID -----------------------------------------------------------------------
def test_era_recovers_three_modes_noise_free():
    f, zeta = np.array([0.4, 1.1, 2.3]), np.array([0.01, 0.02, 0.005])
    sys = modal.modal_state_space(f, zeta, [1.0, 0.6, 0.4], c_pos=[[1.0, -0.7, 0.5]])
    dt = 0.05
    sd = control.c2d(sys, dt, "zoh")
    A, B, C, D = (np.asarray(m) for m in (sd.A, sd.B, sd.C, sd.D))
    Y = np.zeros((121, 1, 1))
    Y[0] = D
    x = B.copy()
    for k in range(1, 121):
        Y[k] = C @ x
        x = A @ x
    res = okid.era(Y, 6, dt)
    m = res.modes()
    np.testing.assert_allclose(m["freq_hz"], f, rtol=0.005)
    np.testing.assert_allclose(m["zeta"], zeta, rtol=0.005)
    assert res.singular_values[6] < 1e-8 * res.singular_values[0]


def test_okid_markov_exact_on_noise_free_random_data():
    sys = modal.modal_state_space(
        [0.5, 1.5], [0.02, 0.01], [1.0, 0.5], c_pos=[[1.0, 0.3], [0.2, -1.0]]
    )
    sd = control.c2d(sys, 0.05, "zoh")
    rng = np.random.default_rng(2)
    u = rng.standard_normal(2000)
    y = np.atleast_2d(control.forced_response(sd, U=u).outputs).T
    Y = okid.okid_markov(u, y, 10, 40)
    A, B, C = (np.asarray(m) for m in (sd.A, sd.B, sd.C))
    true = [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 41)]
    np.testing.assert_allclose(Y[1:], np.array(true), atol=1e-9)


def test_fit_error_formula():
    ym = np.array([[1.0, 2.0], [3.0, 4.0]])
    ys = ym * np.array([1.1, 1.0])
    e = okid.fit_error(ym, ys)
    assert e[0] == pytest.approx(10.0) and e[1] == 0.0


def test_interval_expression_through_plant_set():
    import qftsynth.plants as plants
    from qftsynth import gbt

    iv = gbt.position_loop_family("az").interval
    ps = plants.PlantSet.from_expression(
        iv.expression(), {k: list(v) for k, v in iv.intervals().items()}, samples=2
    )
    w = np.logspace(-1, 1, 40)
    members = np.asarray(ps.response(w))
    for g in iv.response(w, iv.vertices()):
        best = np.min(np.max(np.abs(members - g) / np.abs(g), axis=1))
        assert best < 1e-9
