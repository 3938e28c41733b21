"""The robust-performance kind ``|W1·S| + |W2·T| <= 1``: the checker against a direct numpy
evaluation (one plant, a family, a sensor), its exact worst case over disks against dense
sampling of Δ on the circle, the synthesis rows' defining properties, a planted synthesis
certified and re-checked, and malformed forms (exit 2 naming the key).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from qftsynth.check import check_design, checker_sample
from qftsynth.cli import main
from qftsynth.design import Design, RationalFunction
from qftsynth.problem import problem_from_dict
from qftsynth.robust_performance import mixed_disk_max, mixed_value
from qftsynth.specs import Spec
from qftsynth.synth.formulation import excess_db, robust_performance_rows

W1 = "0.5/(s + 0.05)"
W2 = "0.4*(s + 1)/(s + 20)"
CTRL = ([4.0, 4.0], [0.25, 1.0, 0.0])  # 4(s + 1)/(s(0.25 s + 1)): integral action


def _problem(plant: dict, specs: list[dict], **extra):
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "rp",
            "plant": plant,
            "frequencies": {
                "design": [0.01, 0.1, 1, 10],
                "check": {"min": 1e-3, "max": 1e3, "points": 3000},
            },
            "spec": specs,
            **extra,
        }
    )


def _design(num=CTRL[0], den=CTRL[1]) -> Design:
    return Design(
        problem="rp",
        controller=RationalFunction.from_arrays(np.asarray(num, float), np.asarray(den, float)),
    )


def _rp(**kw) -> dict:
    return {"kind": "robust_performance", "w1": W1, "w2": W2, **kw}


def _resp(num, den, w):
    s = 1j * w
    return np.polyval(num, s) / np.polyval(den, s)


def _db(x):
    return 20 * np.log10(x)


# a dense grid of its own: 200 000 points, not the checker's
DENSE = np.logspace(-3, 3, 200_000)


def _direct(P: np.ndarray, w: np.ndarray, H: np.ndarray | None = None) -> np.ndarray:
    """|W1·S| + |W2·T| from first principles for plant responses P (n, len(w))."""
    C = _resp(*CTRL, w)
    L = P * C * (1 if H is None else H)
    S, T = 1 / (1 + L), L / (1 + L)
    return np.abs(0.5 / (1j * w + 0.05)) * np.abs(S) + np.abs(
        0.4 * (1j * w + 1) / (1j * w + 20)
    ) * np.abs(T)


# -- the checker's value -----------------------------------------------------------------------


def test_checker_value_is_the_direct_sum_on_a_fixed_plant():
    problem = _problem({"expr": "2/((s + 1)*(s + 3))"}, [_rp()])
    cert = check_design(problem, _design())
    r = cert.specs[0]
    v = _direct(_resp([2.0], [1, 4, 3], DENSE)[None, :], DENSE)[0]
    assert r.worst_excess_db == pytest.approx(_db(v.max()), abs=0.01)
    assert r.at_omega == pytest.approx(DENSE[v.argmax()], rel=0.02)
    assert r.met == (v.max() <= 1)


def test_checker_value_with_a_sensor_uses_the_loop_pch():
    problem = _problem({"expr": "2/((s + 1)*(s + 3))"}, [_rp()], sensor={"expr": "5/(s + 5)"})
    cert = check_design(problem, _design())
    H = 5 / (1j * DENSE + 5)
    v = _direct(_resp([2.0], [1, 4, 3], DENSE)[None, :], DENSE, H)[0]
    assert cert.specs[0].worst_excess_db == pytest.approx(_db(v.max()), abs=0.01)


def test_checker_value_is_the_direct_sum_over_a_family_and_in_a_band():
    problem = _problem(
        {"expr": "k/((s + a)*(s + 3))", "params": {"k": [1, 2], "a": [0.5, 2]}, "samples": 4},
        [_rp(), _rp(band=[0.5, 5])],
    )
    cert = check_design(problem, _design())
    sample = checker_sample(problem)
    keys = sample.member_keys
    k, a = np.asarray(keys["k"], float), np.asarray(keys["a"], float)
    w = np.logspace(-3, 3, 20_000)
    s = 1j * w[None, :]
    band = (w >= 0.5) & (w <= 5)
    top, top_band = 0.0, 0.0
    for i in range(0, k.size, 100):  # blocks of members: bounded memory
        v = _direct(k[i : i + 100, None] / ((s + a[i : i + 100, None]) * (s + 3)), w)
        top, top_band = max(top, v.max()), max(top_band, v[:, band].max())
    assert cert.specs[0].worst_excess_db == pytest.approx(_db(top), abs=0.01)
    assert cert.specs[1].worst_excess_db == pytest.approx(_db(top_band), abs=0.01)
    # the family is worse than its nominal member alone
    assert cert.specs[0].worst_excess_db > _db(_direct(1.5 / ((s + 1.25) * (s + 3)), w).max()) + 0.1


def test_per_model_weights_apply_to_their_own_model():
    models = ["2/((s + 1)*(s + 3))", "1.5/((s + 1)*(s + 2))"]
    problem = _problem({"models": models}, [_rp(w1=[W1, "0.05/(s + 0.05)"])])
    cert = check_design(problem, _design())
    P = np.array([_resp([2.0], [1, 4, 3], DENSE), _resp([1.5], [1, 3, 2], DENSE)])
    C = _resp(*CTRL, DENSE)
    S, T = 1 / (1 + P * C), P * C / (1 + P * C)
    w1 = np.array([np.abs(0.5 / (1j * DENSE + 0.05)), np.abs(0.05 / (1j * DENSE + 0.05))])
    v = w1 * np.abs(S) + np.abs(0.4 * (1j * DENSE + 1) / (1j * DENSE + 20)) * np.abs(T)
    assert cert.specs[0].worst_excess_db == pytest.approx(_db(v.max()), abs=0.01)


# -- disks: exact worst case --------------------------------------------------------------------

CIRCLE = np.exp(2j * np.pi * np.arange(4000) / 4000)


def _disk_sampled(P0, R, w, H=None) -> np.ndarray:
    """max over 4000 plants on the boundary of |P − P0| <= R, per frequency."""
    return np.max([_direct((P0 + R * u)[None, :], w, H)[0] for u in CIRCLE[::8]], axis=0)


@pytest.mark.parametrize("mode", ["multiplicative", "additive"])
def test_disk_worst_case_is_exact_against_dense_sampling_of_delta(mode):
    weight = "0.3*(s + 2)/(s + 10)"
    problem = _problem(
        {"expr": "2/((s + 1)*(s + 3))", "uncertainty": {"kind": mode, "weight": weight}}, [_rp()]
    )
    cert = check_design(problem, _design())
    w = np.logspace(-3, 3, 3000)
    P0 = _resp([2.0], [1, 4, 3], w)
    Wd = np.abs(0.3 * (1j * w + 2) / (1j * w + 10))
    R = np.abs(P0) * Wd if mode == "multiplicative" else Wd
    # Δ on the circle (4000 angles: the maximum is on the boundary), at every frequency
    C = _resp(*CTRL, w)
    best = np.zeros(w.size)
    for u in CIRCLE:
        best = np.maximum(best, _direct((P0 + R * u)[None, :], w)[0])
    r = cert.specs[0]
    assert r.worst_excess_db == pytest.approx(_db(best.max()), abs=0.01)
    assert r.at_plant == "whole disk (exact)"
    # and the exact value per frequency bounds every sampled plant, also inside the disk
    g = C
    a = np.abs(0.5 / (1j * w + 0.05))
    b = np.abs(0.4 * (1j * w + 1) / (1j * w + 20))
    exact = mixed_disk_max(a, b * g * P0, b * g * R, 1 + g * P0, g * R)
    assert np.all(exact >= best * (1 - 1e-12))
    assert np.max(_db(exact) - _db(best)) < 0.01
    inner = 0.7 * np.exp(1j * 0.3)
    assert np.all(exact >= _direct((P0 + R * inner)[None, :], w)[0] * (1 - 1e-12))


def test_disks_around_members_are_exact_and_name_the_member():
    problem = _problem(
        {
            "models": ["2/((s + 1)*(s + 3))", "1/((s + 0.5)*(s + 3))"],
            "names": ["fast", "slow"],
            "uncertainty": {"kind": "multiplicative", "weight": "0.2"},
        },
        [_rp()],
    )
    cert = check_design(problem, _design())
    w = np.logspace(-3, 3, 3000)
    worst = []
    for num, den in (([2.0], [1, 4, 3]), ([1.0], [1, 3.5, 1.5])):
        P0 = _resp(num, den, w)
        best = np.zeros(w.size)
        for u in CIRCLE[::2]:
            best = np.maximum(best, _direct((P0 * (1 + 0.2 * u))[None, :], w)[0])
        worst.append(best.max())
    r = cert.specs[0]
    assert r.worst_excess_db == pytest.approx(_db(max(worst)), abs=0.01)
    assert r.at_plant == f"disk around {['fast', 'slow'][int(np.argmax(worst))]} (exact)"


def test_nominal_evaluation_is_the_sum_at_the_centre():
    problem = _problem(
        {"expr": "2/((s + 1)*(s + 3))", "uncertainty": {"kind": "multiplicative", "weight": "0.3"}},
        [_rp(evaluate="nominal"), _rp()],
    )
    cert = check_design(problem, _design())
    v = _direct(_resp([2.0], [1, 4, 3], DENSE)[None, :], DENSE)[0]
    assert cert.specs[0].worst_excess_db == pytest.approx(_db(v.max()), abs=0.01)
    assert cert.specs[0].at_plant == "nominal (centre of the disk)"
    # the worst case over the disk is more demanding than the centre
    assert cert.specs[1].worst_excess_db > cert.specs[0].worst_excess_db + 0.1


def test_the_classical_multiplicative_formula():
    """W2 = 0: the maximum of |W1·S~| over P0(1 + Wm·Δ) is |W1·S0|/(1 − |Wm·T0|)."""
    rng = np.random.default_rng(3)
    n = 500
    L0 = rng.normal(size=n) * 3 + 1j * rng.normal(size=n) * 3
    T0 = L0 / (1 + L0)
    Wm = rng.uniform(0, 0.95, n) / np.maximum(np.abs(T0), 1e-9)
    W1 = rng.uniform(0.1, 2, n)
    g = rng.normal(size=n) + 1j * rng.normal(size=n)  # the controller: L0 = P0·g
    P0 = L0 / g
    exact = mixed_disk_max(W1, 0 * g, 0 * g, 1 + g * P0, g * P0 * Wm)
    classical = W1 * np.abs(1 / (1 + L0)) / (1 - np.abs(Wm * T0))
    assert np.allclose(exact, classical, rtol=1e-9)


def test_mixed_disk_max_is_the_maximum_over_the_disk():
    rng = np.random.default_rng(5)
    n = 400
    c = lambda: rng.normal(size=n) + 1j * rng.normal(size=n)  # noqa: E731
    A, B0, B1, E0 = rng.uniform(0, 2, n) * (rng.random(n) < 0.8), c(), c(), c()
    E1 = E0 * rng.uniform(0, 0.97, n) * np.exp(2j * np.pi * rng.random(n))
    exact = mixed_disk_max(A, B0, B1, E0, E1)
    boundary = np.array(
        [mixed_value(A[i], B0[i], B1[i], E0[i], E1[i], CIRCLE).max() for i in range(n)]
    )
    disk = np.sqrt(rng.random(3000)) * np.exp(2j * np.pi * rng.random(3000))
    inside = np.array([mixed_value(A[i], B0[i], B1[i], E0[i], E1[i], disk).max() for i in range(n)])
    assert np.all(exact >= boundary * (1 - 1e-12))
    assert np.max(_db(exact) - _db(boundary)) < 0.01  # the sampling is the coarse side
    assert np.all(exact >= inside * (1 - 1e-12))
    # a pole in the disk: unbounded
    assert np.isinf(mixed_disk_max(1.0, 1.0, 0.5, 1.0, 1.2))


# -- synthesis rows ------------------------------------------------------------------------------


def _rows_case(radius: bool):
    rng = np.random.default_rng(11)
    w = np.logspace(-2, 2, 40)
    P = np.array([_resp([2.0], [1, 4, 3], w), _resp([1.5], [1, 3, 2], w)])
    spec = Spec.from_mapping(_rp())
    R = 0.3 * np.abs(P) if radius else None
    X = _resp(*CTRL, w) * (1 + 0.3 * rng.normal(size=w.size))
    Y = np.ones(w.size, complex)
    return spec, P, w, R, X, Y


@pytest.mark.parametrize("radius", [False, True])
def test_rows_at_the_iterate_carry_the_sum_of_the_terms(radius):
    spec, P, w, R, X, Y = _rows_case(radius)
    rows = robust_performance_rows(spec, 0, P, w, X, Y, radius=R)
    ex = excess_db(rows, X, Y)
    a = np.abs(0.5 / (1j * w + 0.05))
    b = np.abs(0.4 * (1j * w + 1) / (1j * w + 20))
    g = X / Y
    if R is None:
        s_max = a * np.abs(1 / (1 + P * g))
        t_max = b * np.abs(P * g / (1 + P * g))
    else:
        s_max = mixed_disk_max(a, 0 * P, 0 * P, 1 + g * P, g * R)
        t_max = mixed_disk_max(0 * a, b * g * P, b * g * R, 1 + g * P, g * R)
    n = P.size
    # each row's excess is that of the sum of the terms' maxima (the share is the iterate's),
    # except where a share is clipped, where the row is more demanding
    total = _db(s_max + t_max).ravel()
    assert np.all(ex[:n] >= total - 1e-9) and np.all(ex[n:] >= total - 1e-9)
    assert np.median(np.abs(np.maximum(ex[:n], ex[n:]) - total)) < 1e-9


@pytest.mark.parametrize("radius", [False, True])
def test_rows_met_imply_the_spec_for_any_controller(radius):
    """Sufficiency: a controller meeting the rows (built at any iterate) meets the sum, on
    the plants, or on every plant of their disks."""
    spec, P, w, R, X0, Y0 = _rows_case(radius)
    rows = robust_performance_rows(spec, 0, P, w, X0, Y0, radius=R)
    rng = np.random.default_rng(2)
    a = np.abs(0.5 / (1j * w + 0.05))
    b = np.abs(0.4 * (1j * w + 1) / (1j * w + 20))
    checked = 0
    for _ in range(300):
        X = X0 * np.exp(0.4 * rng.normal(size=w.size) + 0.4j * rng.normal(size=w.size))
        ok_rows = (excess_db(rows, X, Y0) <= 0).reshape(2, *P.shape).all(axis=0)
        g = X / Y0
        if R is None:
            v = a * np.abs(1 / (1 + P * g)) + b * np.abs(P * g / (1 + P * g))
        else:
            # the rows are written at the iterate's worst plants: they imply the sum there
            rows_now = robust_performance_rows(spec, 0, P, w, X, Y0, radius=R)
            ok_rows = (excess_db(rows_now, X, Y0) <= 0).reshape(2, *P.shape).all(axis=0)
            v = mixed_disk_max(a, b * g * P, b * g * R, 1 + g * P, g * R)
        assert np.all(v[ok_rows] <= 1 + 1e-9)
        checked += int(ok_rows.sum())
    assert checked > 100


# -- synthesis ------------------------------------------------------------------------------------


def _planted(plant: dict):
    """A problem the controller CTRL meets with 1.5 dB to spare: the weights are scaled to it."""
    base = _problem(plant, [_rp()])
    ex = check_design(base, _design()).specs[0].worst_excess_db
    k = 10 ** (-(ex + 1.5) / 20)
    spec = _rp(w1=f"{0.5 * k!r}/(s + 0.05)", w2=f"{0.4 * k!r}*(s + 1)/(s + 20)")
    return _problem(
        plant,
        [spec],
        controller={
            "structure": "k*(s + z)/(s*(s/p + 1))",
            "params": {"k": [0.1, 100], "z": [0.05, 20], "p": [0.5, 200]},
        },
    )


@pytest.mark.parametrize(
    "plant",
    [
        {"expr": "k/((s + a)*(s + 3))", "params": {"k": [1, 2], "a": [0.5, 2]}, "samples": 3},
        {
            "expr": "2/((s + 1)*(s + 3))",
            "uncertainty": {"kind": "multiplicative", "weight": "0.2*(s + 2)/(s + 10)"},
        },
    ],
    ids=["family", "disk"],
)
def test_planted_problem_is_synthesised_certified_and_rechecked(plant):
    from qftsynth.synth.driver import run_synthesis

    problem = _planted(plant)
    assert check_design(problem, _design()).passed  # the plant is in the problem
    result = run_synthesis(problem, time_limit=90)
    assert result.design.status == "feasible"
    assert result.certificate.passed and result.certificate.stable
    again = check_design(problem, result.design, seed=11, points=6000)
    assert again.passed
    # met, and active: the rows guide the objective (least HF gain) up to the sum's bound
    assert -1.5 < again.specs[0].worst_excess_db <= 0


def test_no_false_infeasibility_proof_with_the_kind():
    """The proof leaves the kind out (its rows are no single (S1) row): a feasible problem has
    no proof, and an empty bound set of the other specs is still proved and names them only."""
    from qftsynth.synth.proof import prove_infeasible

    plant = {"expr": "k/((s + a)*(s + 3))", "params": {"k": [1, 2], "a": [0.5, 2]}}
    problem = _planted(plant)
    assert prove_infeasible(problem) is None
    # |S| <= 0.4 and |T| <= 0.4 at once: |S| + |T| >= |S + T| = 1 has no solution
    rp = problem.specs[0].to_json()
    bad = _problem(
        plant,
        [
            rp,
            {"kind": "output_disturbance", "bound": 0.4, "band": [1, 2]},
            {"kind": "stability", "bound": 0.4, "band": [1, 2]},
        ],
        controller={
            "structure": "k*(s + z)/(s*(s/p + 1))",
            "params": {"k": [0.1, 100], "z": [0.05, 20], "p": [0.5, 200]},
        },
    )
    proof = prove_infeasible(bad)
    assert proof is not None
    assert rp.get("name", "robust_performance") not in " ".join(proof.specs)


# -- malformed forms ------------------------------------------------------------------------------

GOOD = """\
format = "qftsynth-problem/1"
name = "rp"

[plant]
expr = "2/((s + 1)*(s + 3))"

[frequencies]
design = [0.1, 1, 10]

[[spec]]
kind = "robust_performance"
w1 = "0.5/(s + 0.05)"
w2 = "0.4*(s + 1)/(s + 20)"

[controller]
structure = "k*(s + z)/(s*(s/p + 1))"
params = { k = [0.1, 100], z = [0.05, 20], p = [0.5, 200] }
"""
DESIGN = {
    "format": "qftsynth-design/1",
    "problem": "rp",
    "controller": {"num": CTRL[0], "den": CTRL[1]},
}


def _variant(old: str, new: str, text: str = GOOD) -> str:
    assert old in text
    return text.replace(old, new, 1)


MALFORMED = [
    ("missing w1", _variant('w1 = "0.5/(s + 0.05)"\n', ""), "spec[0].w1"),
    ("missing w2", _variant('w2 = "0.4*(s + 1)/(s + 20)"\n', ""), "spec[0].w2"),
    ("a bound given", _variant('w1 = "0.5', 'bound = 1\nw1 = "0.5'), "spec[0].bound"),
    ("negative w1", _variant('w1 = "0.5/(s + 0.05)"', "w1 = -0.5"), "spec[0].w1"),
    ("zero w2", _variant('w2 = "0.4*(s + 1)/(s + 20)"', "w2 = 0"), "spec[0].w2"),
    ("w1 not parsable", _variant('w1 = "0.5/(s + 0.05)"', 'w1 = "0.5/(s +"'), "spec[0].w1"),
    ("w2 a boolean", _variant('w2 = "0.4*(s + 1)/(s + 20)"', "w2 = true"), "spec[0].w2"),
    ("bad evaluate", _variant('w1 = "0.5', 'evaluate = "centre"\nw1 = "0.5'), "spec[0].evaluate"),
    ("lower given", _variant('w1 = "0.5', 'lower = 1\nw1 = "0.5'), "spec[0].lower"),
    ("form given", _variant('w1 = "0.5', 'form = "spread"\nw1 = "0.5'), "spec[0].form"),
    (
        "w1 on another kind",
        _variant('kind = "robust_performance"\n', 'kind = "stability"\nbound = 1.2\n'),
        "spec[0].w1",
    ),
    (
        "per-model w1 on a single plant",
        _variant('w1 = "0.5/(s + 0.05)"', 'w1 = ["0.5/(s + 0.05)", 0.2]'),
        "spec[0].w1",
    ),
    (
        "per-model w2 of the wrong length",
        _variant(
            'expr = "2/((s + 1)*(s + 3))"',
            'models = ["2/((s + 1)*(s + 3))", "1.5/((s + 1)*(s + 2))"]',
            _variant('w2 = "0.4*(s + 1)/(s + 20)"', "w2 = [0.1, 0.2, 0.3]"),
        ),
        "spec[0].w2",
    ),
    ("a band upside down", _variant('w1 = "0.5', 'band = [10, 1]\nw1 = "0.5'), "spec[0].band"),
    ("with an ESO", GOOD + "\n[eso]\norder = 1\nb0 = 1\nomega0 = 4\n", "spec[0].kind"),
]


@pytest.mark.parametrize("label, text, key", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_robust_performance_spec_exits_2_naming_the_key(check_exits_2, label, text, key):
    prob, err = check_exits_2(text, DESIGN)
    assert f"{prob}: {key}:" in err, err


def test_the_good_form_loads_checks_and_round_trips(tmp_path, capsys):
    import tomllib

    data = tomllib.loads(GOOD)
    p = problem_from_dict(data)
    again = problem_from_dict({**data, "spec": [s.to_json() for s in p.specs]})
    assert again.specs == p.specs
    nominal = _variant('w1 = "0.5', 'evaluate = "nominal"\nw1 = "0.5')
    data = tomllib.loads(nominal)
    p = problem_from_dict(data)
    assert p.specs[0].evaluate == "nominal"
    assert problem_from_dict({**data, "spec": [s.to_json() for s in p.specs]}).specs == p.specs
    prob = tmp_path / "p.toml"
    prob.write_text(GOOD)
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN))
    code = main(["check", str(prob), str(des), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1)
    assert math.isfinite(out["specs"][0]["worst_excess_db"])


# -- the published problem ------------------------------------------------------------------------

LITERATURE = Path(__file__).resolve().parents[1] / "problems" / "literature"
# gamma = max |W1 S| + |W2 T| over all frequencies, the collection's own evaluation
# (/work/shared/literature/rct-hinf-unstable-multiplicative-ks.md, "Independent evaluation")
GAMMA = {"": 0.7241, "_kb": 0.7241, "_kc": 0.7250, "_kd": 0.7258, "_ke": 1.0566}


@pytest.mark.parametrize("suffix", sorted(GAMMA))
def test_published_controllers_gamma_is_the_collections(suffix):
    from qftsynth.design import load_design
    from qftsynth.problem import load_problem

    name = "rct-hinf-unstable-multiplicative-ks"
    problem = load_problem(LITERATURE / f"{name}.toml")
    design = load_design(LITERATURE / "designs" / f"{name}_published{suffix}.json")
    r = check_design(problem, design).specs[0]
    assert r.kind == "robust_performance"
    # 4 digits in the collection: ±0.00005 in gamma is ±0.0006 dB
    assert r.worst_excess_db == pytest.approx(_db(GAMMA[suffix]), abs=0.002)
    if suffix == "_kb":
        # the reported gamma 0.72224 (toolbox grid from 0.1 rad/s) is exceeded just below it
        assert r.at_omega < 0.1
        assert r.worst_excess_db - _db(0.72224) == pytest.approx(0.022, abs=0.003)
