"""MIMO problems (``qftsynth-mimo/1``) and the MIMO checker.

- the checker's element-wise maps and its closed-loop poles agree with python-control's MIMO
  state-space objects (``feedback`` of ``P·C``) on random 2×2 and 3×3 plants, stable and not;
- the QFT toolbox's ex. 15 with its published controllers gives the collection's per-spec
  worst excess within 0.05 dB and its verdict;
- malformed problem and design files exit 2 with ``FILE: key: reason`` naming the key.
"""

from __future__ import annotations

import copy
import json
import math

import control
import numpy as np
import pytest

from qftsynth.cli import main
from qftsynth.errors import InputError
from qftsynth.expr import parse_expression
from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design
from qftsynth.mimo.check import (
    closed_loop_maps,
    closed_loop_poles,
    plant_response,
    plant_sample,
    plant_state_space,
)
from qftsynth.mimo.design import mimo_design_from_dict
from qftsynth.mimo.problem import mimo_from_dict

EX15 = "problems/literature/mimo/tbx-ex15-mimo-2x2.toml"
EX15_DESIGN = "problems/literature/mimo/designs/tbx-ex15-mimo-2x2_published.json"

# The collection's independent evaluation (/work/shared/literature/tbx-ex15-mimo-2x2.md,
# "Independent evaluation"), per spec element: worst excess in dB.
EX15_COLLECTION = {
    ("|s_ii| <= 1.8 (channel margins)", "s11"): -1.04,
    ("|s_ii| <= 1.8 (channel margins)", "s22"): -0.05,
    ("|s_ii| <= 0.01 w", "s11"): -4.11,
    ("|s_ii| <= 0.01 w", "s22"): -1.24,
    ("|s_ij| <= 0.005 w (coupling)", "s12"): -0.58,
    ("|s_ij| <= 0.005 w (coupling)", "s21"): -10.78,
}
EX15_WORST_REAL_PART = -0.99  # "all 205 stable (largest real part -0.99)"


def _poly(c) -> str:
    c = [float(x) for x in np.atleast_1d(c)]
    n = len(c) - 1
    return " + ".join(f"({x!r})*s^{n - i}" if n - i else f"({x!r})" for i, x in enumerate(c))


def _text(sys) -> str:
    """A SISO python-control system as an expression string (exact coefficients); the
    round-off left in the leading numerator coefficients of a strictly proper element
    (D = 0 computed as 1e-17) is dropped, as it is not part of the plant."""
    tf = control.tf(sys)
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    small = np.abs(num) <= 1e-12 * np.abs(num).max()
    lead = int(np.argmin(small)) if not small.all() else num.size - 1
    return f"({_poly(num[lead:])})/({_poly(tf.den[0][0])})"


def _random_case(seed: int, n: int):
    """A random n×n plant (python-control MIMO state space; some open-loop unstable), a
    random stable diagonal controller, and the MIMO problem and design of both."""
    rng = np.random.default_rng(seed)
    np.random.seed(seed)  # noqa: NPY002 - control.rss draws from numpy's global generator
    plant = control.rss(int(rng.integers(2, 5)), n, n)
    if seed % 3 == 0:  # an open-loop unstable plant: its rightmost pole moved to +0.3
        shift = 0.3 - float(plant.poles().real.max())
        plant = control.ss(plant.A + shift * np.eye(plant.nstates), plant.B, plant.C, plant.D)
    chans = []
    for _ in range(n):
        z, p = rng.uniform(0.2, 5.0, 2)
        k = rng.uniform(0.2, 3.0) * (1 if rng.random() < 0.8 else -1)
        chans.append(control.tf([k / z, k], [1 / p, 1.0]))
    matrix = [[_text(plant[i, j]) for j in range(n)] for i in range(n)]
    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": f"random-{seed}",
            "plant": {"models": [matrix]},
            "check": {"min": 0.01, "max": 100.0, "points": 50},
            "spec": [{"map": m, "elements": "all", "bound": 1.0} for m in ("S", "T", "SP", "CS")],
        }
    )
    design = mimo_design_from_dict(
        {
            "format": "qftsynth-mimo-design/1",
            "controller": {
                "diagonal": [
                    {"num": list(map(float, c.num[0][0])), "den": list(map(float, c.den[0][0]))}
                    for c in chans
                ]
            },
        }
    )
    return plant, chans, problem, design


def _matched(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative distance of a greedy one-to-one matching of two pole sets."""
    b = list(b)
    worst = 0.0
    for p in sorted(a, key=lambda x: (x.real, x.imag)):
        k = int(np.argmin([abs(p - q) for q in b]))
        worst = max(worst, abs(p - b[k]) / max(1.0, abs(p)))
        b.pop(k)
    return worst


@pytest.mark.parametrize("seed,n", [(s, 2) for s in range(6)] + [(s, 3) for s in range(6, 10)])
def test_checker_agrees_with_python_control_mimo(seed, n):
    plant, chans, problem, design = _random_case(seed, n)
    ctrl = control.append(*[control.ss(c) for c in chans])
    loop = plant * ctrl
    eye = control.ss([], [], [], np.eye(n))
    reference = {
        "S": control.feedback(eye, loop),
        "T": control.feedback(loop, eye),
        "SP": control.feedback(plant, ctrl),
        "CS": control.feedback(ctrl, plant),
    }
    omega = np.geomspace(0.01, 100, 37)
    labels, envs = plant_sample(problem)
    P = plant_response(problem, envs, omega)
    c = np.array([ch.frequency_response(omega) for ch in design.channels])
    maps = closed_loop_maps(P, c)
    for name, sys in reference.items():
        ref = np.moveaxis(np.asarray(sys(1j * omega)).reshape(n, n, omega.size), -1, 0)
        got = maps[name][0]
        assert np.allclose(got, ref, rtol=1e-7, atol=1e-10 * np.abs(ref).max()), name
    # the closed-loop poles: the checker's realisation (element stack, reduced) against the
    # plant's own minimal realisation in python-control's feedback
    poles, note = closed_loop_poles(problem, design, envs[0])
    ref_poles = control.feedback(loop, np.eye(n)).poles()
    assert note == ""
    assert poles.size == ref_poles.size
    assert _matched(poles, ref_poles) < 1e-6
    cert = check_mimo(problem, design)
    assert cert.stability.stable == bool(np.all(ref_poles.real < 0))
    assert math.isclose(
        cert.stability.worst_real_part, float(ref_poles.real.max()), rel_tol=1e-6, abs_tol=1e-8
    )
    # and the worst excess of each element is the element's peak on the checked grid
    for r in cert.specs:
        i, j = r.element
        m = maps[r.map][0][:, i, j]
        assert r.worst_excess_db >= 20 * np.log10(np.abs(m).max()) - 1e-6


def test_realisation_drops_hidden_modes():
    """Elements sharing a pole: the stack repeats it, the reduced realisation keeps the
    transfer matrix's McMillan degree (1 here) — also for an unstable shared pole."""
    for pole in ("(s + 1)", "(s - 1)"):
        e = parse_expression(f"1/{pole}")
        ss = plant_state_space([[e, e], [e, e]], {})
        assert ss.nstates == 1
        assert plant_state_space([[e, e], [e, e]], {}, reduce=False).nstates == 4
    a, b = parse_expression("1/(s + 1)"), parse_expression("2/(s + 3)")
    assert plant_state_space([[a, b], [b, a]], {}).nstates == 4


@pytest.fixture(scope="module")
def ex15_cert():
    return check_mimo(load_mimo(EX15), load_mimo_design(EX15_DESIGN))


def test_tbx_ex15_published_verdict_and_worst_excess(ex15_cert):
    cert = ex15_cert
    assert cert.passed
    got = {(r.name, r.label): r.worst_excess_db for r in cert.specs}
    assert set(got) == set(EX15_COLLECTION)
    for k, v in EX15_COLLECTION.items():
        assert abs(got[k] - v) <= 0.05, (k, got[k], v)
    # the binding element is the collection's: |s22| <= 1.8 at -0.05 dB
    assert (cert.worst.name, cert.worst.label) == ("|s_ii| <= 1.8 (channel margins)", "s22")
    assert cert.stability.stable and cert.stability.plants_checked >= 205
    assert abs(cert.stability.worst_real_part - EX15_WORST_REAL_PART) <= 0.005
    # 14 closed-loop poles (degree of d^2·d1·d2·det(I + P·G)), as the collection's polynomial
    poles, _ = closed_loop_poles(load_mimo(EX15), load_mimo_design(EX15_DESIGN), {"a": 7.0})
    assert poles.size == 14


def test_tbx_ex15_cli(capsys, root):
    code = main(
        ["mimo", "check", str(root / EX15), str(root / EX15_DESIGN), "--json", "--plants", "20"]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["status"] == "pass" and out["stable"]
    assert len(out["specs"]) == 6
    assert max(s["worst_excess_db"] for s in out["specs"]) < 0


def test_failing_design_exits_1(tmp_path, capsys, root):
    design = json.loads((root / EX15_DESIGN).read_text())
    design["controller"]["diagonal"][1] = {"expr": "1/s"}  # loop 2 far too slow
    path = tmp_path / "d.json"
    path.write_text(json.dumps(design))
    code = main(["mimo", "check", str(root / EX15), str(path), "--plants", "5"])
    out = capsys.readouterr().out
    assert code == 1
    assert "VIOLATED" in out and "status: FAIL" in out


SMALL = """
format = "qftsynth-mimo/1"
name = "small"

[plant]
matrix = [["k/(s + 1)", "0.2/(s + 2)"], ["0.1/(s + 3)", "k/(s + 4)"]]
params = { k = [1, 2] }

[frequencies]
design = [0.1, 1, 10]

[check]
points = 100
random = 5

[[spec]]
map = "S"
elements = "diagonal"
bound = 2

[[spec]]
map = "T"
elements = [[1, 2], [2, 1]]
bound = "0.5*s/(s + 1)"
band = [0, 10]
"""
SMALL_DESIGN = {
    "format": "qftsynth-mimo-design/1",
    "problem": "small",
    "controller": {"diagonal": [{"expr": "5*(s + 1)/s"}, {"num": [5, 20], "den": [1, 0]}]},
}


def test_small_problem_passes(tmp_path, capsys):
    prob, des = tmp_path / "p.toml", tmp_path / "d.json"
    prob.write_text(SMALL)
    des.write_text(json.dumps(SMALL_DESIGN))
    assert main(["mimo", "check", str(prob), str(des)]) == 0, capsys.readouterr()


def _toml_value(v) -> str:
    return (
        json.dumps(v)
        if not isinstance(v, dict)
        else "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    )


@pytest.mark.parametrize(
    "edit,key",
    [
        (lambda t: t.replace('name = "small"', 'name = "small"\ncolour = "red"'), "colour"),
        (lambda t: t.replace('format = "qftsynth-mimo/1"', 'format = "qftsynth-mimo/9"'), "format"),
        (lambda t: t.replace('name = "small"', 'name = "Small One"'), "name"),
        (lambda t: t.replace('"0.1/(s + 3)", ', ""), "plant.matrix[1]"),
        (lambda t: t.replace('"k/(s + 4)"', '"k/(s + "'), "plant.matrix[1][1]"),
        (lambda t: t.replace('"k/(s + 4)"', '"q/(s + 4)"'), "plant.matrix[1][1]"),
        (lambda t: t.replace('"k/(s + 4)"', '"exp(0.1*s)*k/(s + 4)"'), "plant.matrix[1][1]"),
        (lambda t: t.replace('"k/(s + 4)"', '"k*s^2/(s + 4)"'), "plant.matrix[1][1]"),
        (
            lambda t: t.replace("params = { k = [1, 2] }", "params = { k = [2, 1] }"),
            "plant.params.k",
        ),
        (
            lambda t: t.replace("params = { k = [1, 2] }", "params = { k = [1, 2], m = 3 }"),
            "plant.params.m",
        ),
        (lambda t: t.replace("[plant]", "[plant]\nmodels = []"), "plant"),
        (
            lambda t: t.replace(
                "params = { k = [1, 2] }", "params = { k = [1, 2] }\nnominal = { k = 5 }"
            ),
            "plant.nominal.k",
        ),
        (lambda t: t.replace("points = 100", "points = 3"), "check.points"),
        (lambda t: t.replace("random = 5", "random = 5\nspeed = 2"), "check.speed"),
        (lambda t: t.replace('map = "T"', 'map = "Q"'), "spec[1].map"),
        (lambda t: t.replace("[[1, 2], [2, 1]]", "[[1, 3]]"), "spec[1].elements[0]"),
        (lambda t: t.replace('elements = "diagonal"', 'elements = "upper"'), "spec[0].elements"),
        (lambda t: t.replace("bound = 2", "bound = -2"), "spec[0].bound"),
        (
            lambda t: t.replace('bound = "0.5*s/(s + 1)"', 'bound = "0.5*s/(s + w)"'),
            "spec[1].bound",
        ),
        (lambda t: t.replace("band = [0, 10]", "band = [10, 1]"), "spec[1].band"),
        (lambda t: t.replace("bound = 2\n", "bound = 2\nweight = 1\n"), "spec[0].weight"),
        (lambda t: t.replace('map = "S"\n', ""), "spec[0].map"),
        (
            lambda t: t + '\n[controller]\nstructure = ["k1/s"]\nparams = { k1 = [1, 10] }\n',
            "controller.structure",
        ),
        (
            lambda t: (
                t + '\n[controller]\nstructure = ["k1/s", "k3/s"]\nparams = { k1 = [1, 10] }\n'
            ),
            "controller.structure[1]",
        ),
    ],
)
def test_malformed_problem_exits_2_naming_the_key(tmp_path, capsys, edit, key):
    prob, des = tmp_path / "p.toml", tmp_path / "d.json"
    prob.write_text(edit(SMALL))
    des.write_text(json.dumps(SMALL_DESIGN))
    code = main(["mimo", "check", str(prob), str(des)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"{prob}: {key}: " in err, err


@pytest.mark.parametrize(
    "edit,key",
    [
        (lambda d: d.update(format="qftsynth-design/1"), "format"),
        (lambda d: d.update(extra=1), "extra"),
        (lambda d: d["controller"].update(matrix=[]), "controller.matrix"),
        (lambda d: d["controller"]["diagonal"].pop(), "controller.diagonal"),
        (
            lambda d: d["controller"]["diagonal"].__setitem__(0, {"expr": "k/s"}),
            "controller.diagonal[0].expr",
        ),
        (
            lambda d: d["controller"]["diagonal"].__setitem__(0, {"expr": "s^2/(s + 1)"}),
            "controller.diagonal[0]",
        ),
        (
            lambda d: d["controller"]["diagonal"].__setitem__(1, {"num": [1, "x"], "den": [1, 0]}),
            "controller.diagonal[1].num[1]",
        ),
        (
            lambda d: d["controller"]["diagonal"].__setitem__(1, {"num": [1]}),
            "controller.diagonal[1]",
        ),
    ],
)
def test_malformed_design_exits_2_naming_the_key(tmp_path, capsys, edit, key):
    prob, des = tmp_path / "p.toml", tmp_path / "d.json"
    prob.write_text(SMALL)
    design = copy.deepcopy(SMALL_DESIGN)
    edit(design)
    des.write_text(json.dumps(design))
    code = main(["mimo", "check", str(prob), str(des)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    # the design file is named, also where it is wrong only for this problem (a channel
    # count that is not the plant's)
    assert f"{des}: {key}: " in err, err


def test_model_list_and_python_errors():
    raw = {
        "format": "qftsynth-mimo/1",
        "name": "models",
        "check": {"min": 0.1, "max": 10},
        "plant": {
            "models": [
                [["1/(s + 1)", "0"], ["0", "1/(s + 2)"]],
                [["2/(s + 1)", "0"], ["0", "2/(s + 2)"]],
            ],
            "names": ["low", "high"],
            "nominal": 1,
        },
        "spec": [{"map": "S", "elements": "all", "bound": 3}],
    }
    problem = mimo_from_dict(raw)
    labels, _ = plant_sample(problem)
    assert labels == ["high", "low"]
    bad = copy.deepcopy(raw)
    bad["plant"]["models"][1] = [["1/(s + 1)"]]
    with pytest.raises(InputError) as err:
        mimo_from_dict(bad)
    assert err.value.key == "plant.models[1]"
    bad = copy.deepcopy(raw)
    bad["plant"]["nominal"] = 2
    with pytest.raises(InputError) as err:
        mimo_from_dict(bad)
    assert err.value.key == "plant.nominal"


# -- sequential synthesis -----------------------------------------------------------------

SEQ = """
format = "qftsynth-mimo/1"
name = "small-seq"

[plant]
matrix = [["k/(s + 1)", "0.3*k/(s + 2)"], ["0.2/(s + 3)", "2/(s + 4)"]]
params = { k = [1, 2] }

[frequencies]
design = [0.1, 1, 10, 100]

[check]
min = 0.01
max = 1000
points = 1000
random = 50

[[spec]]
map = "S"
elements = "diagonal"
bound = 1.6

[[spec]]
map = "S"
elements = "diagonal"
bound = "0.5*s"
band = [0, 1]

[[spec]]
map = "S"
elements = "off-diagonal"
bound = "0.2*s"
band = [0, 1]

[controller]
structure = ["k1*(s/z1 + 1)/s", "k2*(s/z2 + 1)/s"]
params = { k1 = [0.01, 1000], z1 = [0.01, 100], k2 = [0.01, 1000], z2 = [0.01, 100] }
"""


def test_sequential_synthesis_is_certified_on_the_mimo_loop(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    prob.write_text(SEQ)
    out = tmp_path / "out"
    assert main(["mimo", "synth", str(prob), "--out", str(out), "--time-limit", "120"]) == 0
    capsys.readouterr()
    # the written design passes the MIMO checker on its own, from the files
    assert main(["mimo", "check", str(prob), str(out / "design.json"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["status"] == "pass" and res["stable"]
    assert all(s["worst_excess_db"] <= 0 for s in res["specs"])


def test_sequential_synthesis_returns_only_what_the_mimo_checker_passes(tmp_path, monkeypatch):
    import dataclasses

    from qftsynth.errors import NotFoundError
    from qftsynth.mimo import check as mimo_check
    from qftsynth.mimo import sequential

    def failing(problem, design, **kw):
        cert = mimo_check.check_mimo(problem, design, **kw)
        worse = dataclasses.replace(cert.specs[0], worst_excess_db=1.0)
        return dataclasses.replace(cert, specs=(worse, *cert.specs[1:]))

    monkeypatch.setattr(sequential, "check_mimo", failing)
    # one pass: no refinement of the worst loop, no exchange of the worst plant
    monkeypatch.setattr(sequential, "REFINE_ROUNDS", 0)
    monkeypatch.setattr(sequential, "EXCHANGE_ROUNDS", 0)
    prob = tmp_path / "p.toml"
    prob.write_text(SEQ)
    with pytest.raises(NotFoundError, match="MIMO check failed") as err:
        sequential.synthesize_sequential(
            load_mimo(prob), time_limit=120, order=(0, 1), polish=False
        )
    assert [a["outcome"] for a in err.value.report.extra["attempts"]] == ["mimo_check_failed"]
    assert err.value.report.extra["attempts"][0]["order"] == [1, 2]


@pytest.mark.parametrize(
    "edit,key",
    [
        (lambda t: t[: t.index("[controller]")], "controller"),
        (lambda t: t[: t.index("[frequencies]")] + t[t.index("[check]") :], "frequencies"),
    ],
)
def test_sequential_synthesis_refuses_what_it_cannot_take(tmp_path, capsys, edit, key):
    prob = tmp_path / "p.toml"
    prob.write_text(edit(SEQ))
    code = main(["mimo", "synth", str(prob)])
    err = capsys.readouterr().err
    assert code == 2 and f"{prob}: {key}: " in err, err


@pytest.mark.parametrize("order", ["[1, 1]", "[1, 3]", "[2]", '["a", "b"]'])
def test_malformed_loop_order_exits_2(tmp_path, capsys, order):
    prob = tmp_path / "p.toml"
    prob.write_text(SEQ.replace("[controller]\n", f"[controller]\norder = {order}\n"))
    code = main(["mimo", "synth", str(prob)])
    err = capsys.readouterr().err
    assert code == 2 and f"{prob}: controller.order: " in err, err
    prob.write_text(SEQ)
    assert main(["mimo", "synth", str(prob), "--order", "1,1"]) == 2
    assert "--order: " in capsys.readouterr().err


def test_scenario_maps_agree_with_the_checker_and_the_high_gain_limit():
    """The synthesis' partly-closed-loop maps: with finite gains they are the checker's maps
    (an independent formula), and an ideally closed loop is the limit of a large gain."""
    from qftsynth.mimo.sequential import scenario_maps

    rng = np.random.default_rng(3)
    for n in (2, 3):
        P = rng.normal(size=(5, n, n)) + 1j * rng.normal(size=(5, n, n))
        c = rng.normal(size=(5, n)) + 1j * rng.normal(size=(5, n))
        got = scenario_maps(P, c, np.zeros(n, dtype=bool))
        ref = closed_loop_maps(P, c.T)
        for m in ("S", "T", "SP", "CS"):
            assert np.allclose(got[m], ref[m], rtol=1e-10, atol=1e-12), m
        ideal = np.zeros(n, dtype=bool)
        ideal[-1] = True
        lim = scenario_maps(P, c, ideal)
        big = c.copy()
        big[:, -1] = 1e8
        near = closed_loop_maps(P, big.T)
        for m in ("S", "T", "SP", "CS"):
            assert np.allclose(lim[m], near[m], rtol=1e-6, atol=1e-6), m


THREE = "problems/mimo/three-loop-pi.toml"


def test_loop_order_by_bandwidth_or_from_the_file(root):
    from qftsynth.mimo.sequential import bandwidths, loop_order

    problem = load_mimo(root / THREE)
    # |s_33| <= 0.3w, |s_22| <= 0.7w, |s_11| <= w on [0.01, 1]: -3 dB at 2.36, 1.01, 0.707
    assert np.allclose(
        bandwidths(problem), [1 / math.sqrt(2), 1 / 0.7 / math.sqrt(2), 1 / 0.3 / math.sqrt(2)]
    )
    assert loop_order(problem) == ((2, 1, 0), "bandwidth")
    raw = problem.raw | {"controller": dict(problem.raw["controller"]) | {"order": [1, 3, 2]}}
    assert loop_order(mimo_from_dict(raw, base=root / "problems/mimo")) == ((0, 2, 1), "file")


@pytest.mark.slow
def test_three_by_three_sequential_synthesis_certified(tmp_path, capsys, root):
    """A 3×3 plant with moderate coupling: three loops by the SISO engine, highest bandwidth
    first, certified by the MIMO checker; the written design passes it on its own."""
    out = tmp_path / "out"
    code = main(
        [
            "mimo",
            "synth",
            str(root / THREE),
            "--out",
            str(out),
            "--time-limit",
            "300",
            "--method",
            "sequential",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "loop order 3-2-1 (chosen: highest bandwidth first)" in text
    assert "loop 1 = channel 3" in text and "loop 3 = channel 1" in text
    design = json.loads((out / "design.json").read_text())
    assert design["parameters"]["order"] == [3, 2, 1]
    assert len(design["controller"]["diagonal"]) == 3
    assert (
        main(
            [
                "mimo",
                "check",
                str(root / THREE),
                str(out / "design.json"),
                "--json",
                "--plants",
                "80",
                "--seed",
                "5",
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res["status"] == "pass" and res["stable"] and len(res["specs"]) == 12


EX15_LOW_ORDER = {
    "structure": [
        "k1*cpair(wz1, zz1)*pole(p1a)*pole(p1b)/s",
        "k2*cpair(wz2, zz2)*pole(p2a)*pole(p2b)/s",
    ],
    "params": {
        f"{k}{i}": v
        for i in (1, 2)
        for k, v in (("k", [1, 1e7]), ("wz", [0.1, 100]), ("zz", [0.05, 2]))
    }
    | {f"p{i}{x}": [1, 1e4] for i in (1, 2) for x in "ab"},
}


@pytest.mark.slow
def test_tbx_ex15_sequential_synthesis(root):
    """Ex. 15 by the sequential synthesis, with channels of lower order than the file's
    published-order structures (2 zeros, 3 poles: about 80 s instead of about 300 s);
    docs/mimo.md gives both."""
    from qftsynth.mimo.sequential import synthesize_sequential
    from qftsynth.problem import read_toml

    raw = read_toml(root / EX15) | {"controller": EX15_LOW_ORDER}
    problem = mimo_from_dict(raw, base=root / "problems/literature")
    res = synthesize_sequential(problem, time_limit=400)
    assert res.certificate.passed and res.certificate.stability.stable
    # re-checked from scratch, denser and with another seed of the checker's random members
    again = check_mimo(load_mimo(root / EX15), res.design, points=8000, random=400, seed=7)
    assert again.passed
    assert len(res.hf_gains_db) == 2 and all(math.isfinite(g) for g in res.hf_gains_db)


def _planted():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "planted_mimo.py"
    spec = importlib.util.spec_from_file_location("planted_mimo", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_planted_problem_is_feasible_by_construction(tmp_path):
    """The benchmark's generator: a 3×3 problem whose planted diagonal controller stabilises
    every sampled member and meets every element bound (its own envelope + 0.5 dB)."""
    pm = _planted()
    problem, planted, info = pm.planted_mimo_problem(1, tmp_path)
    assert problem.size == 3 and info["size"] == 3
    assert len(problem.specs) == 9 and len(problem.controller.structures) == 3
    cert = check_mimo(problem, planted)
    assert cert.passed and cert.stability.stable
    assert -pm.MARGIN_DB - 0.05 <= cert.worst.worst_excess_db < 0


@pytest.mark.slow
def test_planted_problem_certified(tmp_path):
    """Planted problem 6 (2×2, one the benchmark certifies) by the sequential synthesis,
    certified and re-checked with another seed and more plants."""
    row = _planted().run_one(6, time_limit=240)
    assert row["status"] == "certified", row
    assert row["recheck"] == "pass"
    assert sorted(row["order"]) == [1, 2]


def test_joint_method_refuses_a_loop_order():
    # a loop order means sequential loop closing; the joint method would ignore it silently
    from qftsynth.errors import InputError
    from qftsynth.mimo.synthesis import synthesize_mimo

    with pytest.raises(InputError, match="sequential"):
        synthesize_mimo(load_mimo(EX15), method="joint", order=(1, 0), time_limit=1.0)
