"""Problem-format extensions: open bands, tabulated weights, per-member bounds, disks around
model lists and families, reference effort, sensor dynamics and general closed-loop maps.

Each test checks a defining property against a direct evaluation, on small problems (seconds).
"""

import copy

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.problem import problem_from_dict

BASE = {
    "format": "qftsynth-problem/1", "name": "fg",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.2}],
    "check": {"plants": 20},
}

LEAD = Design(problem="fg", controller=RationalFunction.from_arrays([10.0 / 2, 10.0],
                                                                    [1.0 / 50, 1.0]))


def _problem(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        d[k] = v
    return problem_from_dict(d)


# -- open bands ------------------------------------------------------------------------------


@pytest.mark.parametrize("end", [float("inf"), "inf"])
def test_open_band_is_checked_to_the_grid_end_and_says_so(end):
    p = _problem(spec=[{"kind": "stability", "bound": 1.2},
                       {"kind": "stability", "bound": 0.5, "band": [20, end], "name": "hf"}])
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


@pytest.mark.parametrize("band", [[10, "infinity"], ["inf", "inf"], [10, float("nan")],
                                  [float("inf"), 20], [10, -np.inf], [5, True]])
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
    mag = 0.5 * w ** 0.7   # a power law is a straight line in log-log: exact between points
    _table(tmp_path, "w.csv", zip(w.tolist(), mag.tolist()))
    d = copy.deepcopy(BASE)
    d["spec"] = [{"kind": "output_disturbance", "bound": {"table": "w.csv"}}]
    p = _from_dict(d, tmp_path)
    spec = p.specs[0]
    assert spec.band == (0.01, 1000.0)     # the table's range
    q = np.logspace(-2, 3, 137)
    np.testing.assert_allclose(spec.bound.magnitude(q), 0.5 * q ** 0.7, rtol=1e-12)
    # a kink between two points: the log-log chord, not a linear one
    _table(tmp_path, "k.csv", [(1.0, 1.0), (100.0, 100.0 ** 2)])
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
    _table(tmp_path, "ws.csv", zip(w.tolist(), db.tolist()), header="omega,dB")
    d = copy.deepcopy(BASE)
    d["spec"] = [{"kind": "output_disturbance", "bound": expr, "band": [0.01, 10]}]
    a = check_design(_from_dict(d, tmp_path), LEAD).specs[0]
    d["spec"][0]["bound"] = {"table": "ws.csv", "unit": "db"}
    b = check_design(_from_dict(d, tmp_path), LEAD).specs[0]
    assert b.worst_excess_db == pytest.approx(a.worst_excess_db, abs=0.01)


@pytest.mark.parametrize("bound, band, reason", [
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
])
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
    d = Design(problem="fg", controller=RationalFunction.from_arrays([300 / 40, 300.0],
                                                                    [1 / 150, 1.0]))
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
    d["spec"] = [{"kind": "stability", "bound": [1.2, 1.5, 1.4]},
                 {"kind": "output_disturbance", "band": [0, 10],
                  "bound": ["0.04*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
                            "0.02*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)",
                            "0.02*(s^3 + 64*s^2 + 748*s + 2400)/(s^2 + 14.4*s + 169)"]}]
    d["controller"] = {"structure": "k*(s/z + 1)/(s/p + 1)",
                       "params": {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]}}
    p = problem_from_dict(d)
    design = synthesize(p, backend="convex", seed=0)
    assert design.status == "feasible"
    assert check_design(p, design, seed=7, points=4000).passed
    w = np.logspace(-3, 4, 20000)
    T = np.abs(_T(p, design, w))
    assert np.all(T.max(axis=1) <= np.array([1.2, 1.5, 1.4]) * (1 + 1e-6))
    # the per-member relaxation is used: the high-gain member exceeds the strictest bound
    assert T[1].max() > 1.2 or T[2].max() > 1.2


@pytest.mark.parametrize("bound, plant, key, reason", [
    ([1.2, 1.3], MODELS, "spec[0].bound", "2 bounds for 3 models"),
    ([1.2, 1.3, 1.4], None, "spec[0].bound", "model-list plant"),
    ([1.2, -1, 1.4], MODELS, "spec[0].bound[1]", "positive"),
    ([1.2, "1/(s", 1.4], MODELS, "spec[0].bound[1]", None),
    ([], MODELS, "spec[0].bound", "one bound per model"),
    ([1.2, [1.3], 1.4], MODELS, "spec[0].bound[1]", None),
])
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
