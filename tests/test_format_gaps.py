"""Problem-format extensions: open bands, tabulated weights, per-member bounds, disks around
model lists and families, reference effort, sensor dynamics and general closed-loop maps.

Each test checks a defining property against a direct evaluation, on small problems (seconds).
"""

import copy

import numpy as np
import pytest

from qftsynth.check import check_design, loop_response
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.problem import problem_from_dict

BASE = {
    "format": "qftsynth-problem/1",
    "name": "fg",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.2}],
    "check": {"plants": 20},
}

LEAD = Design(
    problem="fg", controller=RationalFunction.from_arrays([10.0 / 2, 10.0], [1.0 / 50, 1.0])
)


def _problem(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        d[k] = v
    return problem_from_dict(d)


# -- open bands ------------------------------------------------------------------------------


@pytest.mark.parametrize("end", [float("inf"), "inf"])
def test_open_band_is_checked_to_the_grid_end_and_says_so(end):
    p = _problem(
        spec=[
            {"kind": "stability", "bound": 1.2},
            {"kind": "stability", "bound": 0.5, "band": [20, end], "name": "hf"},
        ]
    )
    assert p.specs[1].open_band and p.specs[1].band == (20.0, np.inf)
    cert = check_design(p, LEAD)
    r = cert.specs[1]
    assert np.isfinite(r.worst_excess_db) and r.at_omega >= 20
    assert "checked up to the grid end" in r.note
    assert any("open band" in n for n in cert.notes)
    # the worst excess is the maximum of |T|/0.5 over ω >= 20 on the checker's grid
    w = np.logspace(np.log10(20), np.log10(cert.omega_range[1]), 4000)
    sample = p.plant.resample(random=20, seed=1)
    L = sample.response(w) * LEAD.controller.frequency_response(w)[None, :]
    direct = 20 * np.log10(np.max(np.abs(L / (1 + L))) / 0.5)
    assert r.worst_excess_db == pytest.approx(direct, abs=0.01)
    assert p.specs[1].to_json()["band"] == [20.0, "inf"]
    assert "ω ≥ 20" in p.specs[1].formula()


def test_open_band_above_the_default_grid_still_gets_a_decade():
    p = _problem(spec=[{"kind": "stability", "bound": 1.2, "band": [500, "inf"]}])
    cert = check_design(p, LEAD)
    assert cert.omega_range[1] >= 5000 * (1 - 1e-9)
    assert cert.specs[0].at_omega >= 500


@pytest.mark.parametrize(
    "band",
    [
        [10, "infinity"],
        ["inf", "inf"],
        [10, float("nan")],
        [float("inf"), 20],
        [10, -np.inf],
        [5, True],
    ],
)
def test_malformed_open_bands_name_the_key(band):
    with pytest.raises(InputError) as err:
        _problem(spec=[{"kind": "stability", "bound": 1.2, "band": band}])
    assert err.value.key == "spec[0].band"


# -- tabulated weights -----------------------------------------------------------------------


def _table(tmp_path, name, rows, header="omega,magnitude"):
    f = tmp_path / name
    f.write_text(header + "\n" + "\n".join(f"{w!r},{m!r}" for w, m in rows) + "\n")
    return f


def _from_dict(d, tmp_path):
    return problem_from_dict(d, base=tmp_path)


def test_tabulated_weight_interpolates_log_log(tmp_path):
    w = np.logspace(-2, 3, 11)
    mag = 0.5 * w**0.7  # a power law is a straight line in log-log: exact between points
    _table(tmp_path, "w.csv", zip(w.tolist(), mag.tolist(), strict=True))
    d = copy.deepcopy(BASE)
    d["spec"] = [{"kind": "output_disturbance", "bound": {"table": "w.csv"}}]
    p = _from_dict(d, tmp_path)
    spec = p.specs[0]
    assert spec.band == (0.01, 1000.0)  # the table's range
    q = np.logspace(-2, 3, 137)
    np.testing.assert_allclose(spec.bound.magnitude(q), 0.5 * q**0.7, rtol=1e-12)
    # a kink between two points: the log-log chord, not a linear one
    _table(tmp_path, "k.csv", [(1.0, 1.0), (100.0, 100.0**2)])
    d["spec"] = [{"kind": "output_disturbance", "bound": {"table": "k.csv"}, "band": [1, 100]}]
    d["frequencies"] = {"design": [1, 10, 100], "check": {"min": 1, "max": 100}}
    k = _from_dict(d, tmp_path).specs[0].bound
    assert k.magnitude(np.array([10.0]))[0] == pytest.approx(100.0)
    with pytest.raises(InputError, match="covers 1..100 rad/s"):
        k.magnitude(np.array([200.0]))


def test_tabulated_weight_in_db_is_checked_like_its_expression(tmp_path):
    # the same bound as an expression and as a dense dB table: the same certificate
    expr = "2*s/(s + 2)"
    w = np.logspace(-3, 3, 600)
    from qftsynth.expr import parse_expression

    db = 20 * np.log10(np.abs(parse_expression(expr).frequency_response(w)))
    _table(tmp_path, "ws.csv", zip(w.tolist(), db.tolist(), strict=True), header="omega,dB")
    d = copy.deepcopy(BASE)
    d["spec"] = [{"kind": "output_disturbance", "bound": expr, "band": [0.01, 10]}]
    a = check_design(_from_dict(d, tmp_path), LEAD).specs[0]
    d["spec"][0]["bound"] = {"table": "ws.csv", "unit": "db"}
    b = check_design(_from_dict(d, tmp_path), LEAD).specs[0]
    assert b.worst_excess_db == pytest.approx(a.worst_excess_db, abs=0.01)


@pytest.mark.parametrize(
    "bound, band, reason",
    [
        ({"table": "w.csv"}, [0, 10], "leaves the table's range"),
        ({"table": "w.csv"}, [1, "inf"], "leaves the table's range"),
        ({"table": "short.csv"}, None, "checked and design range"),
        ({"table": "nowhere.csv"}, None, "not found"),
        ({"table": "w.csv", "unit": "percent"}, None, "abs"),
        ({"table": "w.csv", "units": "db"}, None, "unknown key"),
        ({"table": 3}, None, "path of a CSV"),
        ({"file": "w.csv"}, None, "unknown key"),
        ({"table": "bad_order.csv"}, None, "strictly increasing"),
        ({"table": "bad_mag.csv"}, None, "positive"),
        ({"table": "bad_cols.csv"}, None, "2 columns"),
        ({"table": "bad_num.csv"}, None, "non-numeric"),
        ({"table": "one_row.csv"}, None, "at least two"),
    ],
)
def test_malformed_tabulated_weights_name_the_key(tmp_path, bound, band, reason):
    _table(tmp_path, "w.csv", [(1e-3, 1.0), (1e3, 2.0)])
    _table(tmp_path, "short.csv", [(0.1, 1.0), (10.0, 2.0)])
    _table(tmp_path, "bad_order.csv", [(1e-3, 1.0), (1e-4, 2.0)])
    _table(tmp_path, "bad_mag.csv", [(1e-3, 1.0), (1e3, -2.0)])
    (tmp_path / "bad_cols.csv").write_text("w,m\n0.001,1,3\n1000,2,3\n")
    (tmp_path / "bad_num.csv").write_text("w,m\n0.001,one\n1000,2\n")
    (tmp_path / "one_row.csv").write_text("w,m\n0.001,1\n")
    d = copy.deepcopy(BASE)
    d["spec"] = [{"kind": "stability", "bound": bound}]
    if band is not None:
        d["spec"][0]["band"] = band
    with pytest.raises(InputError, match=reason) as err:
        _from_dict(d, tmp_path)
    assert err.value.key.startswith("spec[0].bound"), err.value.key


# -- per-member bounds -----------------------------------------------------------------------

MODELS = {"models": ["1/((s + 1)*(s + 25))", "10/((s + 1)*(s + 25))", "10/((s + 5)*(s + 25))"]}


def _models_problem(spec_bound, **extra):
    d = copy.deepcopy(BASE)
    d["plant"] = dict(MODELS)
    d["spec"] = [{"kind": "stability", "bound": spec_bound, **extra}]
    return problem_from_dict(d)


def _T(p, design, w):
    L = p.plant.response(w) * design.controller.frequency_response(w)[None, :]
    return L / (1 + L)


def test_per_member_bounds_are_checked_member_by_member():
    bounds = [1.1, 1.6, 1.3]
    p = _models_problem(bounds)
    d = Design(
        problem="fg", controller=RationalFunction.from_arrays([300 / 40, 300.0], [1 / 150, 1.0])
    )
    cert = check_design(p, d)
    w = np.logspace(-3, 4, 40000)
    excess = 20 * np.log10(np.abs(_T(p, d, w)).max(axis=1) / np.array(bounds))
    r = cert.specs[0]
    assert r.worst_excess_db == pytest.approx(excess.max(), abs=0.01)
    assert r.at_plant == p.plant.labels[int(np.argmax(excess))]
    # one common bound (the strictest) gives a different, larger excess
    strict = check_design(_models_problem(1.1), d).specs[0]
    assert strict.worst_excess_db > r.worst_excess_db + 0.5


def test_synthesis_meets_each_members_own_bound():
    from qftsynth.synth import synthesize

    d = copy.deepcopy(BASE)
    d["plant"] = dict(MODELS)
    d["frequencies"] = {"design": [0.1, 5, 10, 100]}
    d["spec"] = [
        {"kind": "stability", "bound": [1.2, 1.5, 1.4]},
        {
            "kind": "output_disturbance",
            "band": [0, 10],
            "bound": [
                "0.04*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
                "0.02*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
                "0.02*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
            ],
        },
    ]
    d["controller"] = {
        "structure": "k*(s/z + 1)/(s/p + 1)",
        "params": {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]},
    }
    p = problem_from_dict(d)
    design = synthesize(p, backend="convex", seed=0)
    assert design.status == "feasible"
    assert check_design(p, design, seed=7, points=4000).passed
    w = np.logspace(-3, 4, 20000)
    T = np.abs(_T(p, design, w))
    assert np.all(T.max(axis=1) <= np.array([1.2, 1.5, 1.4]) * (1 + 1e-6))
    # the per-member relaxation is used: the high-gain member exceeds the strictest bound
    assert T[1].max() > 1.2 or T[2].max() > 1.2


@pytest.mark.parametrize(
    "bound, plant, key, reason",
    [
        ([1.2, 1.3], MODELS, "spec[0].bound", "2 bounds for 3 models"),
        ([1.2, 1.3, 1.4], None, "spec[0].bound", "model-list plant"),
        ([1.2, -1, 1.4], MODELS, "spec[0].bound[1]", "positive"),
        ([1.2, "1/(s", 1.4], MODELS, "spec[0].bound[1]", None),
        ([], MODELS, "spec[0].bound", "one bound per model"),
        ([1.2, [1.3], 1.4], MODELS, "spec[0].bound[1]", None),
    ],
)
def test_malformed_per_member_bounds_name_the_key(bound, plant, key, reason):
    d = copy.deepcopy(BASE)
    if plant is not None:
        d["plant"] = dict(plant)
    d["spec"] = [{"kind": "stability", "bound": bound}]
    with pytest.raises(InputError, match=reason) as err:
        problem_from_dict(d)
    assert err.value.key == key


def test_per_member_lower_upper_are_refused():
    d = copy.deepcopy(BASE)
    d["plant"] = dict(MODELS)
    d["spec"] = [{"kind": "tracking", "lower": [0.5, 0.5, 0.5], "upper": 2}]
    with pytest.raises(InputError, match="got an array") as err:
        problem_from_dict(d)
    assert err.value.key == "spec[0].lower"


# -- bounds that are functions of the family parameters ------------------------------------


def _param_problem(bound, *, kind="stability", plant=None, **extra):
    d = copy.deepcopy(BASE)
    if plant is not None:
        d["plant"] = plant
    d["spec"] = [{"kind": kind, "bound": bound, **extra}]
    return problem_from_dict(d)


def test_parameter_bound_equals_the_same_bounds_written_as_a_list():
    """A bound of the family parameters checks member i against W(θ_i): written as a model list
    of the checker's own members with the list of their bounds, the certificate is the same."""
    p = _param_problem(
        "1.05 + 0.05*k",
        plant={"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": 2}, "samples": 3},
        band=[0, 100],
    )
    p = problem_from_dict({**copy.deepcopy(p.raw), "check": {"plants": 0}})
    d = Design(
        problem="fg", controller=RationalFunction.from_arrays([300 / 40, 300.0], [1 / 150, 1.0])
    )
    cert = check_design(p, d)
    sample = p.plant.resample(random=0, seed=p.check.seed)
    ks = sample.member_keys["k"]
    listed = copy.deepcopy(BASE)
    listed["plant"] = {"models": [f"{float(k)!r}/(s*(s+2))" for k in ks]}
    listed["spec"] = [
        {"kind": "stability", "bound": [1.05 + 0.05 * float(k) for k in ks], "band": [0, 100]}
    ]
    ref = check_design(problem_from_dict(listed), d)
    assert cert.plants_checked == ref.plants_checked == len(ks)
    assert cert.specs[0].worst_excess_db == pytest.approx(ref.specs[0].worst_excess_db, abs=1e-9)
    # and against a direct evaluation of |T_i| / W(k_i) on a dense grid
    w = np.logspace(-3, 2, 40000)
    T = np.abs(_T(problem_from_dict(listed), d, w)).max(axis=1)
    assert cert.specs[0].worst_excess_db == pytest.approx(
        20 * np.log10(np.max(T / (1.05 + 0.05 * ks))), abs=0.01
    )


def test_synthesis_meets_a_bound_of_the_family_parameters():
    """The disturbance bound grows with the plant gain k (|P·S| <= 0.0025·k): every member
    meets its own bound on a dense grid, and the strictest constant bound is violated."""
    from qftsynth.synth import synthesize

    d = copy.deepcopy(BASE)
    d["plant"] = {
        "expr": "k/((s+a)*(s+b))",
        "params": {"k": [1, 10], "a": [1, 5], "b": [20, 30]},
        "nominal": {"k": 1, "a": 1, "b": 20},
        "samples": 3,
    }
    d["frequencies"] = {"design": [0.1, 5, 10, 100]}
    d["spec"] = [
        {"kind": "stability", "bound": 1.2},
        {"kind": "input_disturbance", "bound": "0.0025*k", "band": [0, 50]},
    ]
    d["controller"] = {
        "structure": "k*(s/z + 1)/(s/p + 1)",
        "params": {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]},
    }
    d["check"] = {"plants": 200}
    p = problem_from_dict(d)
    design = synthesize(p, seed=0)
    assert design.status == "feasible"
    sample = p.plant.resample(random=300, seed=11)
    w = np.logspace(-2, np.log10(50), 4000)
    P = sample.response(w)
    L = P * design.controller.frequency_response(w)[None, :]
    PS = np.abs(P / (1 + L)).max(axis=1)
    k = sample.member_keys["k"]
    assert np.all(PS <= 0.0025 * k * (1 + 1e-3))
    assert PS.max() > 0.0025 * k.min()  # the per-member bound is what was used


@pytest.mark.parametrize(
    "bound, plant, extra, key, reason",
    [
        ("0.01*q", None, {}, "spec[0].bound", "'q' is not a parameter"),
        ("1.2*k", {"models": ["1/(s+1)", "2/(s+2)"]}, {}, "spec[0].bound", "parametric plant"),
        ("k - 1", None, {}, "spec[0].bound", "not a finite positive"),
        ("0.05*(k - 2)", None, {}, "spec[0].bound", "not a finite positive bound"),
        ("k*exp(-s)", None, {}, "spec[0].bound", "delay"),
    ],
)
def test_malformed_parameter_bounds_name_the_key(bound, plant, extra, key, reason):
    with pytest.raises(InputError, match=reason) as err:
        _param_problem(bound, plant=plant, **extra)
    assert err.value.key == key


def test_parameter_bounds_refused_where_they_cannot_apply():
    with pytest.raises(InputError, match="lower/upper") as err:
        problem_from_dict(
            {**copy.deepcopy(BASE), "spec": [{"kind": "tracking", "lower": "0.5/k", "upper": 2}]}
        )
    assert err.value.key == "spec[0].lower"
    sampled = copy.deepcopy(BASE)
    sampled["spec"] = [{"kind": "stability", "bound": "1.1 + 0.01*k"}]
    sampled["controller"] = {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
        "dt": 0.01,
    }
    with pytest.raises(InputError, match="sampled-data") as err:
        problem_from_dict(sampled)
    assert err.value.key == "spec[0].bound"


# -- disks around every member ---------------------------------------------------------------

# relative (multiplicative) and absolute (additive) disk radii, small enough that no disk
# contains a closed-loop pole of the test controller (the exact worst case is then +inf)
WEIGHTS = {
    "multiplicative": (0.1, "0.1*(s/10 + 1)/(s/200 + 1)"),
    "additive": (0.002, "0.002/(s/5 + 1)"),
}


def _weight(kind, w):
    k, text = WEIGHTS[kind]
    s = 1j * w
    return k * (s / 10 + 1) / (s / 200 + 1) if kind == "multiplicative" else k / (s / 5 + 1)


def _disk_problem(plant, kind="multiplicative", specs=None):
    d = copy.deepcopy(BASE)
    d["plant"] = {**plant, "uncertainty": {"kind": kind, "weight": WEIGHTS[kind][1]}}
    d["spec"] = specs or [
        {"kind": "stability", "bound": 1.2},
        {"kind": "output_disturbance", "bound": "0.5*s/(s + 1)", "band": [0, 10]},
        {"kind": "input_disturbance", "bound": 0.01},
        {"kind": "control_effort", "bound": 1000},
        {"kind": "tracking", "lower": "0.5/(s + 0.5)", "upper": "2/(s/5 + 1)", "band": [0, 20]},
        {
            "kind": "tracking",
            "lower": "0.5/(s + 0.5)",
            "upper": "2/(s/5 + 1)",
            "form": "spread",
            "band": [0, 20],
        },
    ]
    return problem_from_dict(d)


SOFT = Design(
    problem="fg", controller=RationalFunction.from_arrays([100 / 40, 100.0], [1 / 150, 1.0])
)


@pytest.mark.parametrize(
    "plant",
    [MODELS, {"expr": "k/((s + a)*(s + 25))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3}],
    ids=["models", "family"],
)
@pytest.mark.parametrize("kind", ["multiplicative", "additive"])
def test_exact_disk_worst_case_matches_dense_boundary_sampling(plant, kind):
    """The checker's closed-form worst case over each member's disk equals the worst of 3600
    points on every disk boundary (the extremes of |Möbius(P)| over a disk lie on its
    boundary, except a zero inside, where the minimum is 0) within 0.01 dB."""
    from qftsynth.check._scan import disk_worst

    p = _disk_problem(plant, kind)
    sample = p.plant.resample(random=0, seed=1)
    w = np.logspace(-2, 2, 60)
    exact, _ = disk_worst(list(p.specs), SOFT, sample, w)
    P = sample.response(w)
    W = np.abs(_weight(kind, w))
    r = np.abs(P) * W if kind == "multiplicative" else np.broadcast_to(W, P.shape)
    theta = np.exp(2j * np.pi * np.arange(3600) / 3600)
    sampled = np.full_like(exact, -np.inf)
    hi = np.full_like(exact, -np.inf)
    lo = np.full_like(exact, np.inf)
    for i in range(P.shape[0]):
        pts = P[i][None, :] + r[i][None, :] * theta[:, None]
        lr = loop_response(SOFT, pts, w)
        for j, spec in enumerate(p.specs):
            q = np.abs(lr.quantity(spec))
            m = spec.in_band(w)
            if spec.form == "spread":
                hi[j] = np.maximum(hi[j], q.max(axis=0))
                lo[j] = np.minimum(lo[j], q.min(axis=0))
                continue
            if spec.kind == "tracking":
                ex = np.maximum(
                    20 * np.log10(q.max(axis=0) / spec.upper.magnitude(w)),
                    20 * np.log10(spec.lower.magnitude(w) / q.min(axis=0)),
                )
            else:
                ex = 20 * np.log10(q.max(axis=0) / spec.bound.magnitude(w))
            sampled[j, m] = np.maximum(sampled[j, m], ex[m])
    j = 5
    m = p.specs[j].in_band(w)
    sampled[j, m] = 20 * np.log10(hi[j, m] / lo[j, m]) - 20 * np.log10(
        p.specs[j].upper.magnitude(w[m]) / p.specs[j].lower.magnitude(w[m])
    )
    finite = np.isfinite(sampled)
    assert finite.sum() > 200
    np.testing.assert_array_equal(np.isfinite(exact), finite)
    assert np.max(np.abs(exact[finite] - sampled[finite])) < 0.01
    assert np.all(exact[finite] >= sampled[finite] - 1e-9)  # the sampled disk is inside


def test_worst_disk_point_of_a_row_is_exact():
    from qftsynth.synth.formulation import worst_disk_direction

    rng = np.random.default_rng(3)
    n = 500
    A, B, C, E = (rng.normal(size=n) + 1j * rng.normal(size=n) for _ in range(4))
    E = 3 * E
    ok = np.abs(C) < 0.9 * np.abs(E)
    theta = np.exp(2j * np.pi * np.arange(20000) / 20000)
    q = np.abs((A[:, None] * theta + B[:, None]) / (C[:, None] * theta + E[:, None]))
    for lower in (False, True):
        u = worst_disk_direction(B, A, E, C, np.full(n, lower))
        assert np.all(np.abs(u) <= 1 + 1e-12)
        got = np.abs((A * u + B) / (C * u + E))
        if lower:
            inside = np.abs(B / A) < 1  # the zero lies in the disk: the minimum is 0
            assert np.all(got[ok & inside] < 1e-9)
            ref = q.min(axis=1)
            sel = ok & ~inside
        else:
            ref, sel = q.max(axis=1), ok
        db = 20 * np.log10(got[sel] / ref[sel])
        assert np.max(np.abs(db)) < 0.01
        # sampling can only miss the extreme: it over-estimates a minimum, under-estimates a max
        assert np.all(db <= 1e-9) if lower else np.all(db >= -1e-9)


@pytest.mark.slow
def test_synthesis_with_disks_around_models_meets_every_disk():
    from qftsynth.synth import synthesize

    d = copy.deepcopy(BASE)
    d["plant"] = {
        **MODELS,
        "uncertainty": {"kind": "multiplicative", "weight": "0.05*(s/20 + 1)/(s/400 + 1)"},
    }
    d["frequencies"] = {"design": [0.1, 5, 10, 100]}
    d["spec"] = [
        {"kind": "stability", "bound": [1.2, 1.3, 1.2]},
        {
            "kind": "output_disturbance",
            "band": [0, 10],
            "bound": "0.02*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
        },
    ]
    d["controller"] = {
        "structure": "k*(s/z + 1)/(s/p + 1)",
        "params": {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]},
    }
    p = problem_from_dict(d)
    design = synthesize(p, backend="convex", seed=0)
    assert design.status == "feasible"
    # every disk, sampled densely, meets its member's bound
    w = np.logspace(-2, 3, 3000)
    P = p.plant.response(w)
    W = 0.05 * (1j * w / 20 + 1) / (1j * w / 400 + 1)
    C = design.controller.frequency_response(w)
    for i, bound in enumerate([1.2, 1.3, 1.2]):
        pts = P[i][None, :] * (1 + W[None, :] * np.exp(2j * np.pi * np.arange(90) / 90)[:, None])
        L = pts * C[None, :]
        assert np.max(np.abs(L / (1 + L))) <= bound * (1 + 1e-4)


def test_a_member_disk_that_is_not_stabilised_is_unstable():
    d = copy.deepcopy(BASE)
    d["plant"] = {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "2"}}
    cert = check_design(problem_from_dict(d), SOFT)
    assert not cert.stable and not cert.passed
    assert any("robust stability of its disk fails" in e for e in cert.unstable_examples)


@pytest.mark.parametrize(
    "plant, key, reason",
    [
        (
            {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "0.1", "points": 12}},
            "plant.uncertainty.points",
            "exactly",
        ),
        (
            {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "k*0.1"}},
            "plant.uncertainty.weight",
            "free parameters",
        ),
        (
            {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "s^2/(s+1)"}},
            "plant.uncertainty.weight",
            "improper",
        ),
        (
            {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "exp(-s)"}},
            "plant.uncertainty.weight",
            "delay",
        ),
        (
            {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": -1}},
            "plant.uncertainty.weight",
            "positive",
        ),
        (
            {**MODELS, "uncertainty": {"kind": "divisive", "weight": "0.1"}},
            "plant.uncertainty.kind",
            "unknown",
        ),
        (
            {
                "expr": "k/(s*(s+a))",
                "params": {"k": [1, 10], "a": [1, 5]},
                "uncertainty": {"kind": "additive"},
            },
            "plant.uncertainty.weight",
            "missing",
        ),
    ],
)
def test_malformed_member_disks_name_the_key(plant, key, reason):
    d = copy.deepcopy(BASE)
    d["plant"] = plant
    with pytest.raises(InputError, match=reason) as err:
        problem_from_dict(d)
    assert err.value.key == key


# -- new closed-loop maps: reference effort, sensor, general ---------------------------------

SENSOR = "1/(s/30 + 1)"
PRE = Design(
    problem="fg",
    controller=LEAD.controller,
    prefilter=RationalFunction.from_arrays([4.0], [1.0, 3.0, 4.0]),
)


def _maps_problem(specs, sensor=SENSOR, plant=None):
    d = copy.deepcopy(BASE)
    if sensor is not None:
        d["sensor"] = {"expr": sensor}
    if plant is not None:
        d["plant"] = plant
    d["spec"] = specs
    return problem_from_dict(d)


def _direct(p, design, w, H):
    """Closed-loop functions written out: L = P·C·H, S = 1/(1+L)."""
    P = p.plant.resample(random=20, seed=1).response(w)
    C = design.controller.frequency_response(w)[None, :]
    F = design.prefilter.frequency_response(w)[None, :] if design.prefilter else 1.0
    L = P * C * H[None, :]
    S = 1 / (1 + L)
    return {
        "T": L * S,
        "S": S,
        "PS": P * S,
        "CS": C * S,
        "FCS": F * C * S,
        "FPCS": F * P * C * S,
        "PHS": P * H[None, :] * S,
    }


@pytest.mark.parametrize("sensor", [None, SENSOR])
def test_every_map_with_a_sensor_equals_its_direct_evaluation(sensor):
    specs = [
        {"kind": "stability", "bound": 1.2},
        {"kind": "output_disturbance", "bound": 0.5},
        {"kind": "input_disturbance", "bound": 0.05},
        {"kind": "control_effort", "bound": 10},
        {"kind": "reference_effort", "bound": 10},
        {"kind": "tracking", "upper": 1.1},
        {"kind": "general", "bound": 0.05, "a": "P*H", "b": "0", "c": "1", "d": "P*H"},
    ]
    p = _maps_problem(specs, sensor)
    cert = check_design(p, PRE, points=3000)
    w = np.logspace(np.log10(cert.omega_range[0]), np.log10(cert.omega_range[1]), 20000)
    H = np.ones(w.size) if sensor is None else 1 / (1j * w / 30 + 1)
    q = _direct(p, PRE, w, H)
    for r, key, bound in zip(
        cert.specs,
        ["T", "S", "PS", "CS", "FCS", "FPCS", "PHS"],
        [1.2, 0.5, 0.05, 10, 10, 1.1, 0.05],
        strict=True,
    ):
        direct = 20 * np.log10(np.abs(q[key]).max() / bound)
        assert r.worst_excess_db == pytest.approx(direct, abs=0.01), (r.name, key)


def test_general_map_reproduces_the_classic_kinds():
    # |T| and |C·S| written as general maps give the classic kinds' certificate, disks included
    specs = [
        {"kind": "stability", "bound": 1.2},
        {"kind": "general", "bound": 1.2, "a": 0, "b": "P*H", "c": 1, "d": "P*H"},
        {"kind": "control_effort", "bound": 10},
        {"kind": "general", "bound": 10, "a": "0", "b": "1", "c": "1", "d": "H*P"},
    ]
    plant = {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "0.1"}}
    for pl in (None, plant):
        cert = check_design(_maps_problem(specs, plant=pl), LEAD)
        assert cert.specs[1].worst_excess_db == pytest.approx(
            cert.specs[0].worst_excess_db, abs=1e-6
        )
        assert cert.specs[3].worst_excess_db == pytest.approx(
            cert.specs[2].worst_excess_db, abs=1e-6
        )


def test_synthesis_rows_equal_the_closed_loop_maps():
    """(S1) rows of the new kinds, |N|/(w·|D|), equal the closed-loop magnitudes over bounds."""
    from qftsynth.synth.formulation import excess_db, spec_rows, tracking_rows

    p = _maps_problem(
        [
            {"kind": "reference_effort", "bound": 10},
            {"kind": "general", "bound": 0.05, "a": "P*H", "b": "0", "c": "1", "d": "P*H"},
            {"kind": "stability", "bound": 1.2},
            {"kind": "tracking", "upper": 1.1},
        ]
    )
    w = np.logspace(-2, 3, 50)
    P = p.plant.response(w)
    H = p.sensor_response(w)
    F = PRE.prefilter.frequency_response(w)
    X = np.polyval(PRE.controller.num, 1j * w)
    Y = np.polyval(PRE.controller.den, 1j * w)
    C = X / Y
    L = P * C * H
    direct = [
        np.abs(F * C / (1 + L)) / 10,
        np.abs(P * H / (1 + L)) / 0.05,
        np.abs(L / (1 + L)) / 1.2,
        np.abs(F * P * C / (1 + L)) / 1.1,
    ]
    for j, spec in enumerate(p.specs):
        rows = (
            tracking_rows(spec, j, P, w, F, sensor=H)
            if spec.kind == "tracking"
            else spec_rows(spec, j, P, w, sensor=H, prefilter=F)
        )
        got = excess_db(rows, X, Y).reshape(P.shape)
        np.testing.assert_allclose(got, 20 * np.log10(direct[j]), atol=1e-9)
    # reference effort has no static rows while the prefilter is free
    assert spec_rows(p.specs[0], 0, P, w, sensor=H, prefilter=None) is None


def test_sensor_enters_closed_loop_stability():
    # a loop stable with H = 1 but not with a slow sensor: only the sensor's phase lag differs
    hot = Design(
        problem="fg", controller=RationalFunction.from_arrays([60.0 / 2, 60.0], [1 / 50, 1.0])
    )
    assert check_design(_maps_problem([{"kind": "stability", "bound": 100}], None), hot).stable
    cert = check_design(_maps_problem([{"kind": "stability", "bound": 100}], "1/(s/3 + 1)"), hot)
    assert not cert.stable


@pytest.mark.slow
def test_synthesis_with_sensor_and_reference_effort_is_certified():
    from qftsynth.synth import synthesize

    d = copy.deepcopy(BASE)
    d["plant"] = {"expr": "k*a/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 10]}, "samples": 4}
    d["frequencies"] = {"design": [0.1, 0.5, 1, 2, 15, 100]}
    d["sensor"] = {"expr": "1/(s/300 + 1)"}
    d["check"] = {"plants": 400}  # |P·H·S| peaks inside the box, not at a vertex
    d["spec"] = [
        {"kind": "stability", "bound": 1.2},
        {
            "kind": "general",
            "bound": 0.5,
            "band": [0, 5],
            "a": "P*H",
            "b": "0",
            "c": "1",
            "d": "P*H",
        },
        {"kind": "reference_effort", "bound": 70},
    ]
    d["controller"] = {
        "structure": "k*(s/z + 1)/(s/p + 1)",
        "params": {"k": [1e-2, 1e5], "z": [0.01, 1e3], "p": [1, 1e4]},
    }
    p = problem_from_dict(d)
    design = synthesize(p, backend="convex", seed=0)
    assert check_design(p, design, seed=5, points=4000).passed
    w = np.logspace(-3, 4, 20000)
    q = _direct(p, design, w, 1 / (1j * w / 300 + 1))
    assert np.abs(q["T"]).max() <= 1.2 * (1 + 1e-6)
    assert np.abs(q["FCS"]).max() <= 70 * (1 + 1e-6)
    assert np.abs(q["PHS"][:, w <= 5]).max() <= 0.5 * (1 + 1e-6)


def test_oracle_keeps_the_leading_coefficient_of_a_high_gain_loop():
    from qftsynth.plants import RationalModel
    from qftsynth.synth.oracle import StabilityOracle

    # C = 2.3e14(s + 0.012)/(s^2 + 2611 s + 3.7e6) around 2000/(s(s+1)(s+2000)): RHP poles
    # near 1.7e4 ± 1.8e4j, which a threshold against the raw largest coefficient lost
    cn = np.array([230687930540425.47, 2764540639763.3047])
    cd = np.array([1.0, 2611.4127938965003, 3682683.690667379])
    m = RationalModel(np.array([2000.0]), np.polymul([1, 1, 0], [1, 2000]))
    assert StabilityOracle([m]).unstable(cn, cd).tolist() == [0]
    assert StabilityOracle([m])(np.array([1.0]), np.array([1.0, 1.0]))


@pytest.mark.parametrize(
    "spec, key, reason",
    [
        ({"kind": "general", "bound": 1, "a": "0", "b": "P", "c": "1"}, "spec[0].d", "missing"),
        (
            {"kind": "general", "bound": 1, "a": "0", "b": "P^2", "c": "1", "d": "P"},
            "spec[0].b",
            "affine in P",
        ),
        (
            {"kind": "general", "bound": 1, "a": "0", "b": "K*P", "c": "1", "d": "P"},
            "spec[0].b",
            "unknown symbol",
        ),
        (
            {"kind": "general", "bound": 1, "a": "0", "b": "P", "c": "1", "d": "1/P"},
            "spec[0].d",
            None,
        ),
        (
            {"kind": "general", "bound": 1, "a": "0", "b": "P", "c": "0", "d": "0"},
            "spec[0].c",
            "identically zero",
        ),
        (
            {
                "kind": "general",
                "bound": 1,
                "a": "0",
                "b": "P",
                "c": "1",
                "d": "P(",
            },
            "spec[0].d",
            None,
        ),
        (
            {"kind": "general", "bound": 1, "a": True, "b": "P", "c": "1", "d": "P"},
            "spec[0].a",
            None,
        ),
        (
            {"kind": "general", "upper": 1, "a": "0", "b": "P", "c": "1", "d": "P"},
            "spec[0].upper",
            None,
        ),
        ({"kind": "stability", "bound": 1, "a": "0"}, "spec[0].a", "only to kind general"),
        ({"kind": "reference_effort"}, "spec[0].bound", "needs a bound"),
    ],
)
def test_malformed_general_maps_name_the_key(spec, key, reason):
    with pytest.raises(InputError, match=reason) as err:
        _maps_problem([spec])
    assert err.value.key == key


@pytest.mark.parametrize(
    "sensor, key, reason",
    [
        ({"expr": "k/(s+1)"}, "sensor.expr", "free parameters"),
        ({"expr": "s^2/(s+1)"}, "sensor.expr", "improper"),
        ({"expr": "0"}, "sensor.expr", "zero"),
        ({"expr": "1/(s+"}, "sensor.expr", None),
        ({"expr": 3}, "sensor.expr", "string"),
        ({"exp": "1/(s+1)"}, "sensor.exp", "unknown key"),
        ({}, "sensor.expr", "missing"),
    ],
)
def test_malformed_sensors_name_the_key(sensor, key, reason):
    d = copy.deepcopy(BASE)
    d["sensor"] = sensor
    with pytest.raises(InputError, match=reason) as err:
        problem_from_dict(d)
    assert err.value.key == key


def test_sensor_and_new_maps_are_refused_with_eso():
    d = copy.deepcopy(BASE)
    d["eso"] = {"order": 2, "b0": 1.0, "omega0": 4.0}
    d["sensor"] = {"expr": "1/(s/100 + 1)"}
    with pytest.raises(InputError) as err:
        problem_from_dict(d)
    assert err.value.key == "sensor"
    del d["sensor"]
    d["spec"] = [{"kind": "general", "bound": 10, "a": "0", "b": "P", "c": "1", "d": "P"}]
    with pytest.raises(InputError) as err:
        problem_from_dict(d)
    assert err.value.key == "spec[0].kind"
    # the ESO loop's reference -> command path |F·H1'·F_o·C_o·S| is a spec of its own (issue 13)
    d["spec"] = [{"kind": "reference_effort", "bound": 10}]
    assert problem_from_dict(d).specs[0].kind == "reference_effort"


def test_nichols_bounds_of_the_new_forms():
    """Report charts: reference effort without a prefilter is the control-effort bound; a
    general map is not drawn; per-member bounds and member disks give bounds per point."""
    from qftsynth.viz.report import design_bounds

    d = copy.deepcopy(BASE)
    d["plant"] = {**MODELS, "uncertainty": {"kind": "multiplicative", "weight": "0.1"}}
    d["sensor"] = {"expr": SENSOR}
    d["spec"] = [
        {"kind": "control_effort", "bound": 10, "name": "cs"},
        {"kind": "reference_effort", "bound": 10, "name": "fcs"},
        {"kind": "general", "bound": 1, "a": "0", "b": "P", "c": "1", "d": "P*H", "name": "g"},
        {"kind": "stability", "bound": [1.2, 1.3, 1.4], "name": "t"},
    ]
    b = design_bounds(problem_from_dict(d), LEAD)
    assert set(b) == {"cs", "fcs", "t"}
    for x, y in zip(b["cs"], b["fcs"], strict=True):
        np.testing.assert_array_equal(x.forbidden, y.forbidden)


@pytest.mark.parametrize(
    "band, want",
    [({"min": 20}, (20.0, np.inf)), ({"max": 5}, (0.0, 5.0)), ({"min": 1, "max": 5}, (1.0, 5.0))],
)
def test_band_tables_min_max(band, want):
    p = _problem(spec=[{"kind": "stability", "bound": 1.2, "band": band}])
    assert p.specs[0].band == want
    assert p.specs[0].open_band == np.isinf(want[1])


@pytest.mark.parametrize(
    "band, reason",
    [
        ({}, "min and/or max"),
        ({"lo": 1}, "min and/or max"),
        ({"min": "inf"}, "finite"),
        ({"min": 5, "max": 1}, "lo < hi"),
        ({"max": True}, "band must be"),
    ],
)
def test_malformed_band_tables_name_the_key(band, reason):
    with pytest.raises(InputError) as e:
        _problem(spec=[{"kind": "stability", "bound": 1.2, "band": band}])
    assert e.value.key == "spec[0].band" and reason in str(e.value)
