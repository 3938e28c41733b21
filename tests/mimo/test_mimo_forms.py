"""MIMO plant forms beyond rational expressions: state space, delays, measured data.

- state space (``[plant] A, B, C, D``): every map against python-control's ``feedback``
  interconnections and the closed-loop poles against ``feedback(ss·C, I).poles()``;
- delays (generalised Nyquist, :mod:`qftsynth.mimo._nyquist`): a diagonal delayed plant
  agrees with the SISO Nyquist counts of its two loops and with the analytic limit of an
  integrator with delay; random coupled plants (some open-loop unstable) with a zero delay,
  which forces the Nyquist path, agree with the state-space count of closed-loop RHP poles;
- measured plants: a model list sampled from a rational 2×2 family gets the rational
  version's verdicts;
- malformed keys exit 2 as ``FILE: key: reason``; the synthesis says "unsupported" (exit 3)
  for forms its methods cannot take.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from qftsynth.check import nyquist_unstable_count
from qftsynth.cli import main
from qftsynth.mimo import check_mimo, load_mimo
from qftsynth.mimo._nyquist import delayed_plant_count
from qftsynth.mimo.check import closed_loop_maps, closed_loop_poles, plant_response, plant_sample
from qftsynth.mimo.design import mimo_design_from_dict
from qftsynth.mimo.problem import mimo_from_dict


def _design(chans) -> object:
    return mimo_design_from_dict(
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


def _channels(rng, n):
    out = []
    for _ in range(n):
        z, p = rng.uniform(0.2, 5.0, 2)
        k = rng.uniform(0.2, 3.0) * (1 if rng.random() < 0.8 else -1)
        out.append(control.tf([k / z, k], [1 / p, 1.0]))
    return out


def _specs():
    return [{"map": m, "elements": "all", "bound": 1.0} for m in ("S", "T", "SP", "CS")]


# -- state space ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed,n", [(s, 2) for s in range(5)] + [(s, 3) for s in range(5, 8)])
def test_state_space_plant_agrees_with_python_control(seed, n):
    rng = np.random.default_rng(100 + seed)
    np.random.seed(100 + seed)  # noqa: NPY002 - control.rss draws from numpy's global generator
    plant = control.rss(int(rng.integers(2, 6)), n, n)
    if seed % 2 == 0:  # open-loop unstable: rightmost pole moved to +0.4
        shift = 0.4 - float(plant.poles().real.max())
        plant = control.ss(plant.A + shift * np.eye(plant.nstates), plant.B, plant.C, plant.D)
    chans = _channels(rng, n)
    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": f"ss-{seed}",
            "plant": {k: np.asarray(getattr(plant, k)).tolist() for k in ("A", "B", "C", "D")},
            "check": {"min": 0.01, "max": 100.0, "points": 50},
            "spec": _specs(),
        }
    )
    design = _design(chans)
    ctrl = control.append(*[control.ss(c) for c in chans])
    loop = plant * ctrl
    eye = control.ss([], [], [], np.eye(n))
    reference = {
        "S": control.feedback(eye, loop),
        "T": control.feedback(loop, eye),
        "SP": control.feedback(plant, ctrl),
        "CS": control.feedback(ctrl, plant),
    }
    omega = np.geomspace(0.01, 100, 41)
    _, envs = plant_sample(problem)
    maps = closed_loop_maps(
        plant_response(problem, envs, omega),
        np.array([ch.frequency_response(omega) for ch in design.channels]),
    )
    for name, sys in reference.items():
        ref = np.moveaxis(np.asarray(sys(1j * omega)).reshape(n, n, omega.size), -1, 0)
        assert np.allclose(maps[name][0], ref, rtol=1e-7, atol=1e-10 * np.abs(ref).max()), name
    # every element converted for the synthesis methods has the matrices' response
    P = plant_response(problem, envs, omega)[0]
    for i in range(n):
        for j in range(n):
            e = problem.plant.models[0][i][j].frequency_response(omega)
            assert np.allclose(e, P[:, i, j], rtol=1e-6, atol=1e-9 * np.abs(P).max())
    poles, _ = closed_loop_poles(problem, design, envs[0])
    ref_poles = control.feedback(loop, np.eye(n)).poles()
    assert poles.size == ref_poles.size == plant.nstates + n
    assert np.allclose(np.sort_complex(poles), np.sort_complex(ref_poles), rtol=1e-6, atol=1e-9)
    cert = check_mimo(problem, design)
    assert cert.stability.stable == bool(np.all(ref_poles.real < 0))
    assert math.isclose(
        cert.stability.worst_real_part, float(ref_poles.real.max()), rel_tol=1e-6, abs_tol=1e-8
    )


def test_state_space_model_list_and_its_hidden_modes():
    """A realisation's uncontrollable unstable mode is a mode of the plant: the loop fails
    whatever the controller, though the transfer matrix does not show it."""
    base = {"A": [[-1.0, 0.0], [0.0, -2.0]], "B": [[1.0, 0.0], [0.0, 1.0]]}
    base |= {"C": [[1.0, 0.2], [0.1, 1.0]], "D": [[0.0, 0.0], [0.0, 0.0]]}
    hidden = {
        "A": [[-1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 0.5]],
        "B": [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]],
        "C": [[1.0, 0.2, 1.0], [0.1, 1.0, 0.0]],
        "D": [[0.0, 0.0], [0.0, 0.0]],
    }
    raw = {
        "format": "qftsynth-mimo/1",
        "name": "ss-list",
        "plant": {"state_space": [base, hidden], "names": ["clean", "hidden"]},
        "check": {"min": 0.01, "max": 100.0, "points": 60},
        "spec": [{"map": "S", "elements": "diagonal", "bound": 3.0}],
    }
    design = _design([control.tf([2.0, 2.0], [1.0, 0.0]), control.tf([3.0, 6.0], [1.0, 0.0])])
    cert = check_mimo(mimo_from_dict(raw), design)
    assert not cert.stability.stable
    assert cert.stability.unstable_plants == 1
    assert cert.stability.unstable_examples[0].startswith("hidden")
    raw["plant"]["state_space"] = [base]
    raw["plant"]["names"] = ["clean"]
    assert check_mimo(mimo_from_dict(raw), design).passed


# -- delays: generalised Nyquist ------------------------------------------------------------


def _delayed_problem(k1: float, tau1: float, k2: float, tau2: float) -> object:
    return mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "delayed",
            "plant": {
                "matrix": [
                    [f"exp(-{tau1}*s)*{k1}/(s*(0.1*s + 1))", "0"],
                    ["0", f"exp(-{tau2}*s)*{k2}/(s + 1)"],
                ]
            },
            "check": {"min": 0.01, "max": 100.0, "points": 200},
            "spec": [{"map": "S", "elements": "diagonal", "bound": 100.0}],
        }
    )


@pytest.mark.parametrize(
    "k1,k2,stable",
    [(1.0, 1.0, True), (10.0, 1.0, False), (1.0, 40.0, False), (12.0, 60.0, False)],
)
def test_diagonal_delayed_plant_agrees_with_the_siso_nyquist_counts(k1, k2, stable):
    """det(I + P·C) = (1 + l1)(1 + l2): the MIMO count is the sum of the two SISO counts of
    the SISO checker (another code path), and the verdict the analytic one."""
    tau1, tau2 = 0.2, 0.1
    problem = _delayed_problem(k1, tau1, k2, tau2)
    chans = [control.tf([1.0], [1.0]), control.tf([1.0, 1.0], [1.0, 0.0])]
    design = _design(chans)
    z, why, _ = delayed_plant_count(problem.plant.family, {}, design)
    assert why == ""
    w = np.geomspace(1e-5, 1e6, 400_001)
    s = 1j * w
    l1 = k1 * np.exp(-tau1 * s) / (s * (0.1 * s + 1))
    l2 = k2 * np.exp(-tau2 * s) / (s + 1) * (s + 1) / s
    z1 = nyquist_unstable_count(l1, w, open_rhp=0, integrators=1)
    z2 = nyquist_unstable_count(l2, w, open_rhp=0, integrators=1)
    # the truncated contour leaves a residue of the asymptotes, far below the 0.25 rounding
    assert round(z) == round(z1) + round(z2) and abs(z - round(z)) < 1e-3
    assert (round(z) == 0) == stable
    cert = check_mimo(problem, design)
    assert cert.stability.stable == stable
    assert "Nyquist" in cert.stability.method


def test_integrator_with_delay_at_its_analytic_limit():
    """k·exp(−τs)/s is stable iff k·τ < π/2: either side of it by 2 %."""
    tau = 0.5
    design = _design([control.tf([1.0], [1.0]), control.tf([1.0], [1.0])])
    for factor, stable in ((0.98, True), (1.02, False)):
        k = factor * math.pi / 2 / tau
        problem = mimo_from_dict(
            {
                "format": "qftsynth-mimo/1",
                "name": "limit",
                "plant": {"matrix": [[f"exp(-{tau}*s)*{k!r}/s", "0"], ["0", "1/(s + 1)"]]},
                "check": {"min": 0.01, "max": 100.0, "points": 100},
                "spec": [{"map": "S", "elements": "diagonal", "bound": 1000.0}],
            }
        )
        assert check_mimo(problem, design).stability.stable == stable, factor


@pytest.mark.parametrize("seed", range(8))
def test_nyquist_count_agrees_with_state_space_on_coupled_plants(seed):
    """A zero delay sends a rational coupled plant down the Nyquist path: its count Z must
    be the number of right-half-plane poles of python-control's feedback interconnection
    (elements with distinct poles, so the element stack is minimal; some unstable)."""
    rng = np.random.default_rng(seed)
    n = 2 if seed < 5 else 3
    texts, tfs = [], []
    for i in range(n):
        row_t, row_f = [], []
        for j in range(n):
            a = rng.uniform(0.3, 4.0) * (-1 if rng.random() < 0.2 else 1)
            g = rng.uniform(0.5, 3.0) * (1 if i == j else rng.uniform(-0.4, 0.4))
            row_t.append(f"exp(-0*s)*{g!r}/(s + {a!r})")
            row_f.append(control.tf([g], [1.0, a]))
        texts.append(row_t)
        tfs.append(row_f)
    chans = _channels(rng, n)
    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "coupled",
            "plant": {"models": [texts]},
            "check": {"min": 0.01, "max": 100.0, "points": 50},
            "spec": [{"map": "S", "elements": "all", "bound": 1.0}],
        }
    )
    assert problem.plant.has_delay
    design = _design(chans)
    z, why, _ = delayed_plant_count(problem.plant.models[0], {}, design)
    # the reference: the element stack in state space (each element one state), closed
    plant = control.ss(
        np.diag([-float(tfs[i][j].den[0][0][1]) for i in range(n) for j in range(n)]),
        np.array([[1.0 if j == c else 0.0 for c in range(n)] for i in range(n) for j in range(n)]),
        np.array(
            [
                [
                    float(tfs[i][j].num[0][0][0]) if i == r else 0.0
                    for i in range(n)
                    for j in range(n)
                ]
                for r in range(n)
            ]
        ),
        np.zeros((n, n)),
    )
    ctrl = control.append(*[control.ss(c) for c in chans])
    poles = control.feedback(plant * ctrl, np.eye(n)).poles()
    rhp = int(np.sum(poles.real > 0))
    if np.min(np.abs(poles.real)) < 1e-3:
        pytest.skip("a closed-loop pole too near the axis for either count")
    assert why == "", why
    assert abs(z - rhp) < 1e-2, (z, rhp, poles)
    assert check_mimo(problem, design).stability.stable == (rhp == 0)


def test_undecided_count_is_never_stable():
    """A delayed loop that is not small at high frequency (a biproper controller on a
    biproper delayed element) spins round 1 for ever: undecided, so not stable."""
    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "spinning",
            "plant": {"matrix": [["exp(-0.1*s)*0.9*(s + 2)/(s + 1)", "0"], ["0", "1/(s + 1)"]]},
            "check": {"min": 0.01, "max": 100.0, "points": 100},
            "spec": [{"map": "S", "elements": "diagonal", "bound": 100.0}],
        }
    )
    design = _design([control.tf([1.0], [1.0]), control.tf([1.0], [1.0])])
    cert = check_mimo(problem, design)
    assert not cert.stability.stable and not cert.passed
    assert "undecided" in cert.stability.unstable_examples[0]


# -- measured plants ---------------------------------------------------------------------


def _sampled_family(a: float, s: np.ndarray) -> list[list[np.ndarray]]:
    return [
        [a / (s + 1) / (0.05 * s + 1), 0.3 / (s + 2)],
        [0.2 * a / (s + 1), 2 / ((s + 2) * (0.02 * s + 1))],
    ]


FAMILY = [
    ["a/((s + 1)*(0.05*s + 1))", "0.3/(s + 2)"],
    ["0.2*a/(s + 1)", "2/((s + 2)*(0.02*s + 1))"],
]


def _write_members(tmp_path, values, w, named):
    files = []
    for k, a in enumerate(values):
        P = _sampled_family(a, 1j * w)
        if named:  # the named layout, elements in another order and a column to ignore
            order = [(1, 0), (0, 0), (1, 1), (0, 1)]
            head = ["w", "f_Hz"] + [f"p{i + 1}{j + 1}_{p}" for i, j in order for p in ("re", "im")]
        else:
            order = [(0, 0), (0, 1), (1, 0), (1, 1)]
            head = ["omega"] + [f"e{i}{j}_{p}" for i, j in order for p in ("re", "im")]
        lines = [",".join(head)]
        for q in range(w.size):
            row = [repr(float(w[q]))] + ([repr(float(w[q] / 2 / math.pi))] if named else [])
            for i, j in order:
                row += [repr(float(P[i][j][q].real)), repr(float(P[i][j][q].imag))]
            lines.append(",".join(row))
        f = tmp_path / f"m{k}.csv"
        f.write_text("\n".join(lines) + "\n")
        files.append({"file": f.name, "omega": "w", "ignore": ["f_Hz"]} if named else f.name)
    return files


@pytest.mark.parametrize("named", [False, True])
@pytest.mark.parametrize("gain,stable", [(1.0, True), (-1.0, False)])
def test_measured_model_list_agrees_with_its_rational_family(tmp_path, named, gain, stable):
    values = [1.0, 1.5, 2.0]
    w = np.geomspace(0.01, 1000.0, 700)
    files = _write_members(tmp_path, values, w, named)
    spec = [{"map": "S", "elements": "all", "bound": 2.0}]
    measured = load_mimo(
        _toml(tmp_path / "m.toml", {"frd": files, "names": [f"a={v}" for v in values]}, spec)
    )
    rational = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "r",
            "plant": {
                "models": [[[t.replace("a", repr(v)) for t in r] for r in FAMILY] for v in values]
            },
            "check": {"min": 0.01, "max": 1000.0, "points": 700},
            "spec": spec,
        }
    )
    chans = [control.tf([gain * 2.0, gain * 2.0], [1.0, 0.0]), control.tf([3.0, 6.0], [1.0, 0.0])]
    design = _design(chans)
    cm, cr = check_mimo(measured, design), check_mimo(rational, design)
    assert cm.stability.stable == cr.stability.stable == stable
    assert "measured grid only" in " ".join(cm.notes)
    for a, b in zip(cm.specs, cr.specs, strict=True):
        # the data are the family at the measured points: never above the rational peak,
        # and within the grid's resolution of it
        assert a.worst_excess_db <= b.worst_excess_db + 1e-9
        assert a.worst_excess_db >= b.worst_excess_db - 0.05
    assert cm.passed == cr.passed


def _val(v) -> str:
    """A value as TOML (strings, numbers, arrays, inline tables)."""
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_val(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return repr(v)


def _toml(path, plant: dict, specs: list) -> object:
    val = _val
    lines = ['format = "qftsynth-mimo/1"', 'name = "m"', "[plant]"]
    lines += [f"{k} = {val(v)}" for k, v in plant.items()]
    for s in specs:
        lines += ["[[spec]]"] + [f"{k} = {val(v)}" for k, v in s.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_measured_loop_not_small_at_the_top_is_undecided(tmp_path):
    w = np.geomspace(0.01, 10.0, 300)  # the data stop before the loop rolls off
    files = _write_members(tmp_path, [1.0], w, named=False)
    problem = load_mimo(
        _toml(tmp_path / "m.toml", {"frd": files}, [{"map": "S", "elements": "all", "bound": 2.0}])
    )
    design = _design([control.tf([20.0, 20.0], [1.0, 0.0]), control.tf([30.0, 60.0], [1.0, 0.0])])
    cert = check_mimo(problem, design)
    assert not cert.stability.stable
    assert "undecided" in cert.stability.unstable_examples[0]


# -- bad input, and what the synthesis cannot take ---------------------------------------

SS = """format = "qftsynth-mimo/1"
name = "ss"
[plant]
A = [[-1.0, 0.0], [0.0, -2.0]]
B = [[1.0, 0.0], [0.0, 1.0]]
C = [[1.0, 0.2], [0.1, 1.0]]
D = [[0.0, 0.0], [0.0, 0.0]]
[check]
min = 0.01
max = 100.0
points = 50
[[spec]]
map = "S"
elements = "all"
bound = 2.0
"""

DESIGN = {
    "format": "qftsynth-mimo-design/1",
    "controller": {"diagonal": [{"expr": "2*(s + 1)/s"}, {"expr": "3*(s + 2)/s"}]},
}


@pytest.mark.parametrize(
    "edit,key",
    [
        (lambda t: t.replace("A = [[-1.0, 0.0], [0.0, -2.0]]", "A = [[-1.0, 0.0]]"), "plant.A"),
        (lambda t: t.replace("B = [[1.0, 0.0], [0.0, 1.0]]", "B = [[1.0, 0.0]]"), "plant.B"),
        (lambda t: t.replace("C = [[1.0, 0.2], [0.1, 1.0]]", "C = [[1.0, 0.2]]"), "plant.C"),
        (lambda t: t.replace("D = [[0.0, 0.0], [0.0, 0.0]]\n", ""), "plant.D"),
        (lambda t: t.replace("[0.1, 1.0]]", '[0.1, "x"]]'), "plant.C[1][1]"),
        (lambda t: t.replace("[0.0, -2.0]]", "[0.0, -2.0, 3.0]]"), "plant.A[1]"),
        (lambda t: t.replace("[plant]", "[plant]\nnames = ['one']"), "plant.names"),
        (lambda t: t.replace("[plant]", "[plant]\nfrd = ['x.csv']"), "plant"),
        (lambda t: t.replace("[plant]", "[plant]\nE = 1"), "plant.E"),
        (
            lambda t: t.replace("[plant]", "[plant]\nstate_space = [{A = [[1.0]], Q = 1}]"),
            "plant",
        ),
    ],
)
def test_malformed_state_space_exits_2(tmp_path, capsys, edit, key):
    prob, des = tmp_path / "p.toml", tmp_path / "d.json"
    prob.write_text(edit(SS))
    des.write_text(json.dumps(DESIGN))
    code = main(["mimo", "check", str(prob), str(des)])
    out = capsys.readouterr()
    assert code == 2, out.err
    assert out.out == ""
    assert "Traceback" not in out.err and len(out.err.strip().splitlines()) == 1, out.err
    assert f"{prob}: {key}: " in out.err, out.err


def _frd_toml(tmp_path, entries, extra=""):
    p = tmp_path / "p.toml"
    p.write_text(
        'format = "qftsynth-mimo/1"\nname = "m"\n[plant]\nfrd = '
        + _val(entries)
        + "\n"
        + extra
        + '[[spec]]\nmap = "S"\nelements = "all"\nbound = 2.0\n'
    )
    return p


@pytest.mark.parametrize(
    "case,key",
    [
        ("missing", "plant.frd[0]: nope.csv: file not found"),
        ("three-pairs", "plant.frd[0]"),
        ("named-wrong", "plant.frd[0]"),
        ("other-grid", "plant.frd[1]"),
        ("names", "plant.names"),
        ("entry-key", "plant.frd[0].colour"),
        ("empty", "plant.frd"),
    ],
)
def test_malformed_measured_plant_exits_2(tmp_path, capsys, case, key):
    w = np.geomspace(0.1, 100.0, 20)
    files = _write_members(tmp_path, [1.0, 2.0], w, named=False)
    extra = ""
    if case == "missing":
        entries = ["nope.csv"]
    elif case == "three-pairs":
        text = (tmp_path / "m0.csv").read_text().splitlines()
        (tmp_path / "m0.csv").write_text("\n".join(",".join(r.split(",")[:7]) for r in text) + "\n")
        entries = files
    elif case == "named-wrong":
        sub = tmp_path / "named"
        sub.mkdir()
        _write_members(sub, [1.0], w, named=True)
        text = (sub / "m0.csv").read_text().replace("p22_re,p22_im", "p23_re,p23_im", 1)
        (tmp_path / "m0.csv").write_text(text)
        entries = [{"file": "m0.csv", "omega": "w", "ignore": ["f_Hz"]}]
    elif case == "other-grid":
        sub = tmp_path / "other"
        sub.mkdir()
        _write_members(sub, [2.0], w * 1.01, named=False)
        (tmp_path / "m1.csv").write_text((sub / "m0.csv").read_text())
        entries = files
    elif case == "names":
        entries, extra = files, 'names = ["only one"]\n'
    elif case == "entry-key":
        entries = [{"file": "m0.csv", "colour": "red"}]
    else:
        entries = []
    prob = _frd_toml(tmp_path, entries, extra)
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN))
    code = main(["mimo", "check", str(prob), str(des)])
    out = capsys.readouterr()
    assert code == 2, out.err
    assert out.out == ""
    assert "Traceback" not in out.err and len(out.err.strip().splitlines()) == 1, out.err
    assert f"{prob}: {key}" in out.err, out.err


def test_a_prediction_is_refused(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    prob.write_text(
        'format = "qftsynth-mimo/1"\nname = "m"\n[plant]\n'
        'matrix = [["exp(0.1*s)/(s + 1)", "0"], ["0", "1/(s + 1)"]]\n'
        '[check]\nmin = 0.1\nmax = 10.0\n[[spec]]\nmap = "S"\nelements = "all"\nbound = 2.0\n'
    )
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN))
    assert main(["mimo", "check", str(prob), str(des)]) == 2
    err = capsys.readouterr().err
    assert f"{prob}: plant.matrix[0][0]: " in err and "Traceback" not in err


def test_synthesis_says_unsupported_with_exit_3(tmp_path, capsys):
    w = np.geomspace(0.1, 100.0, 20)
    files = _write_members(tmp_path, [1.0], w, named=False)
    ctl = (
        '[controller]\nstructure = ["k1*(s + 1)/s", "k2*(s + 2)/s"]\n'
        "params = { k1 = [0.1, 10], k2 = [0.1, 10] }\n[frequencies]\ndesign = [0.1, 1, 10]\n"
    )
    prob = _frd_toml(tmp_path, files)
    prob.write_text(prob.read_text().replace("[[spec]]", ctl + "[[spec]]"))
    assert main(["mimo", "synth", str(prob), "--time-limit", "20"]) == 3
    out = capsys.readouterr()
    assert "unsupported" in out.out + out.err and "Traceback" not in out.err
    delayed = tmp_path / "q.toml"
    delayed.write_text(
        'format = "qftsynth-mimo/1"\nname = "q"\n[plant]\n'
        'matrix = [["exp(-0.1*s)/(s + 1)", "0"], ["0", "1/(s + 1)"]]\n'
        + ctl
        + '[[spec]]\nmap = "S"\nelements = "diagonal"\nbound = 2.0\n'
    )
    assert (
        main(["mimo", "synth", str(delayed), "--method", "sequential", "--time-limit", "20"]) == 3
    )
    out = capsys.readouterr()
    assert "unsupported" in out.out + out.err and "--method joint" in out.out + out.err


def test_a_stray_key_in_a_state_space_entry_exits_2(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    head, rest = SS.split("[plant]\n")
    rest = rest.split("[check]")[1]
    prob.write_text(
        head + "[plant]\nstate_space = [{A = [[-1.0]], B = [[1.0]], C = [[1.0]], D = [[0.0]], "
        "Q = 1}]\n[check]" + rest
    )
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN | {"controller": {"diagonal": [{"expr": "1/s"}]}}))
    assert main(["mimo", "check", str(prob), str(des)]) == 2
    err = capsys.readouterr().err
    assert f"{prob}: plant.state_space[0].Q: " in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "problem,design,method",
    [
        ("wood-berry-delay", "wood-berry-delay_blt", "Nyquist"),
        ("statespace-2x2", "statespace-2x2_pi", "state space"),
        ("statespace-2x2", "statespace-2x2_synth", "state space"),
        ("measured-2x2", "measured-2x2_pi", "Nyquist"),
    ],
)
def test_bundled_problems_of_the_new_forms_pass(root, capsys, problem, design, method):
    folder = root / "problems" / "mimo"
    code = main(
        [
            "mimo",
            "check",
            str(folder / f"{problem}.toml"),
            str(folder / "designs" / f"{design}.json"),
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "pass", out
    assert method.split()[0] in out["stability"]["method"]


def test_joint_synthesis_certifies_a_delayed_plant():
    """The joint method on a delayed coupled 2×2: SISO starts on the delayed diagonal
    elements, the polish on the exact delayed responses, the Nyquist-checked result."""
    from qftsynth.mimo import synthesize_joint

    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "delayed-joint",
            "plant": {
                "matrix": [
                    ["k*exp(-0.1*s)/(s + 1)", "0.2*exp(-0.3*s)/(s + 2)"],
                    ["0.1/(s + 1)", "2*exp(-0.2*s)/(s + 2)"],
                ],
                "params": {"k": [1.0, 2.0]},
            },
            "frequencies": {"design": [0.1, 1.0, 5.0, 10.0]},
            "check": {"min": 0.01, "max": 1000.0, "points": 500, "samples": 3, "random": 5},
            "spec": [{"map": "S", "elements": "diagonal", "bound": 2.0}],
            "controller": {
                "structure": ["k1*(s + z1)/s", "k2*(s + z2)/s"],
                "params": {
                    "k1": [0.1, 100.0],
                    "z1": [0.1, 10.0],
                    "k2": [0.1, 100.0],
                    "z2": [0.1, 10.0],
                },
            },
        }
    )
    res = synthesize_joint(problem, time_limit=120.0)
    assert res.certificate.passed and "Nyquist" in res.certificate.stability.method
    # and an independent re-check with another sample agrees
    again = check_mimo(problem, res.design, random=20, seed=7)
    assert again.passed


def test_not_found_leaves_its_verdict_in_the_output_folder(tmp_path):
    """``mimo synth --out`` on a problem it cannot certify writes ``not_found.json`` (reason,
    what was tried) and removes an earlier run's design, as a SISO synthesis does."""
    from qftsynth.cli import main

    prob = tmp_path / "tight.toml"
    prob.write_text(
        'format = "qftsynth-mimo/1"\nname = "tight"\n[plant]\n'
        'matrix = [["k/(s + 1)", "0.3*k/(s + 2)"], ["0.2/(s + 1)", "2/(s + 3)"]]\n'
        "params = { k = [1, 3] }\n[frequencies]\ndesign = [0.1, 1, 10]\n"
        '[[spec]]\nmap = "S"\nelements = "off-diagonal"\nbound = 0.01\n'
        '[controller]\nstructure = ["k1*(s + z1)/s", "k2*(s + z2)/s"]\n'
        "params = { k1 = [0.1, 100], z1 = [0.05, 10], k2 = [0.1, 100], z2 = [0.05, 10] }\n"
    )
    out = tmp_path / "out"
    out.mkdir()
    (out / "design.json").write_text("{}")  # an earlier run's
    code = main(["mimo", "synth", str(prob), "--out", str(out), "--time-limit", "4"])
    assert code == 3
    report = json.loads((out / "not_found.json").read_text())
    assert report["status"] == "not_found" and report["reason"] and report["tried"]
    assert not (out / "design.json").exists()


def test_poles_on_the_imaginary_axis_away_from_0_are_never_counted_stable():
    """The contour is indented at the origin only: a shared undamped mode of two coupled
    elements makes a double pole of det(I + P·C) on the axis, which shows no phase step,
    so the count would miss two indentations.  Any open-loop pole at ±jω0 is undecided."""
    problem = mimo_from_dict(
        {
            "format": "qftsynth-mimo/1",
            "name": "undamped",
            "plant": {
                "matrix": [
                    ["exp(-0.05*s)/(s^2 + 4)", "0.5/(s^2 + 4)"],
                    ["0.2/(s^2 + 4)", "exp(-0.05*s)/(s + 1)"],
                ]
            },
            "check": {"min": 0.01, "max": 100.0, "points": 100},
            "spec": [{"map": "S", "elements": "diagonal", "bound": 100.0}],
        }
    )
    design = _design([control.tf([0.1, 0.1], [1.0, 0.0]), control.tf([0.1, 0.1], [1.0, 0.0])])
    cert = check_mimo(problem, design)
    assert not cert.stability.stable and not cert.passed
    assert "imaginary axis at ±j2" in cert.stability.unstable_examples[0]


def test_a_measured_pass_carries_its_stability_caveat(root):
    problem = load_mimo(root / "problems" / "mimo" / "measured-2x2.toml")
    designs = sorted((root / "problems" / "mimo" / "designs").glob("measured-2x2*.json"))
    assert designs
    from qftsynth.mimo import load_mimo_design

    cert = check_mimo(problem, load_mimo_design(designs[0]))
    assert cert.passed
    assert cert.verdict.startswith("PASS (stability not proved: measured plants")
    js = cert.stability.to_json()
    assert js["stability_proved"] is False and js["stability_caveat"]
