"""``qftsynth compare`` on MIMO problems, tracking per diagonal element and the diagonal prefilter.

- the compare output's numbers are the MIMO checker's, design by design;
- SISO designs joined by commas are closed together as the diagonal design of their
  channels (and an ESO design's whole feedback controller is its channel);
- the RGA is the plant's own (modeling.rga on the checker's plant evaluation);
- the tracking spec (map FT) on the certified design of ``two-loop-tracking`` holds on a
  dense grid and plant sample, and by an evaluation that shares nothing with the checker;
- malformed keys of the new parts of the formats exit 2 naming the key.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from qftsynth.cli import main
from qftsynth.design import load_design
from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design
from qftsynth.mimo.compare import (
    diagonal_from_siso,
    load_compare_design,
    plant_rga,
    run_mimo_compare,
)
from qftsynth.mimo.problem import mimo_from_dict
from qftsynth.mimo.tracking import loop_problem, spread_bounds

TRACK = Path("problems/mimo/two-loop-tracking.toml")
TRACK_DESIGN = Path("problems/mimo/designs/two-loop-tracking_synth.json")
EX15 = Path("problems/literature/mimo/tbx-ex15-mimo-2x2.toml")


@pytest.fixture
def root() -> Path:
    return Path(__file__).resolve().parents[2]


def _siso_files(tmp_path: Path, design) -> list[Path]:
    """Each channel (and prefilter channel) of a MIMO design as a SISO design file."""
    paths = []
    for i, ch in enumerate(design.channels):
        d = {
            "format": "qftsynth-design/1",
            "problem": f"ch{i + 1}",
            "name": f"ch{i + 1}",
            "controller": {"num": list(ch.num), "den": list(ch.den)},
        }
        if design.prefilter is not None:
            f = design.prefilter[i]
            d["prefilter"] = {"num": list(f.num), "den": list(f.den)}
        p = tmp_path / f"ch{i + 1}.json"
        p.write_text(json.dumps(d))
        paths.append(p)
    return paths


def test_compare_numbers_are_the_checkers_and_siso_pair_is_diagonal(tmp_path, capsys, root):
    problem_path = root / TRACK
    design_path = root / TRACK_DESIGN
    problem = load_mimo(problem_path)
    design = load_mimo_design(design_path)
    pair = ",".join(str(p) for p in _siso_files(tmp_path, design))
    code = main(["compare", str(problem_path), str(design_path), pair, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["kind"] == "mimo" and len(out["designs"]) == 2
    cert = check_mimo(problem, design).to_json()
    for d in out["designs"]:
        assert d["check_status"] == cert["status"] == "pass"
        assert d["prefilter"] is True
        assert [s["label"] for s in d["specs"]] == [s["label"] for s in cert["specs"]]
        for got, ref in zip(d["specs"], cert["specs"], strict=True):
            # the MIMO design file and its channels as SISO designs: the same loop
            assert got["worst_excess_db"] == pytest.approx(ref["worst_excess_db"], abs=1e-6)
            assert got["at_plant"] == ref["at_plant"]
        assert d["stable"] and d["worst_real_part"] == pytest.approx(
            cert["stability"]["worst_real_part"], rel=1e-6
        )
    # the first design's entry is the checker's certificate itself
    assert out["designs"][0]["specs"] == cert["specs"]
    # HF gain: leading coefficient ratio per channel
    for i, ch in enumerate(design.channels):
        hf = 20 * math.log10(abs(ch.num[0] / ch.den[0]))
        assert out["designs"][0]["hf_gain_db"][i] == pytest.approx(hf)


def test_compare_text_and_report(tmp_path, capsys, root):
    out = tmp_path / "cmp"
    code = main(["compare", str(root / TRACK), str(root / TRACK_DESIGN), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "ft11" in text and "HF gain, channel 2 (dB)" in text and "relative gain" in text
    for name in ("compare.json", "report.md", "report.html", "compare_S.png", "compare_FT.png"):
        assert (out / name).is_file(), name


def test_rga_is_the_plants(root):
    problem = load_mimo(root / EX15)
    pts = plant_rga(problem)
    assert {p.omega for p in pts} == set(problem.design_frequencies)
    for p in pts:
        a = 6.0 if "a=6" in p.member else 8.0
        # P = (1/d)[[a, 3 + 0.5a], [1, 8]]: the common denominator cancels in the RGA
        r11 = 8 * a / (8 * a - (3 + 0.5 * a))
        np.testing.assert_allclose(p.matrix, [[r11, 1 - r11], [1 - r11, r11]], rtol=1e-9)


def test_eso_siso_pair_channels_are_c_total(root):
    """An ESO design's channel is its whole feedback controller: the bundled GBT SISO pair
    gives the channels of the MIMO design file written from the GBT model's own closed form."""
    pair = [load_design(root / f"problems/designs/gbt_{ax}_b0_synth.json") for ax in ("az", "el")]
    diag = diagonal_from_siso(pair)
    ref = load_mimo_design(root / "problems/mimo/designs/gbt-azel_b0_synth.json")
    w = np.logspace(-3, 3, 400)
    for got, want in zip(diag.channels, ref.channels, strict=True):
        np.testing.assert_allclose(got.frequency_response(w), want.frequency_response(w), rtol=1e-7)


def test_compare_via_siso_pair_argument_loads_diagonal(tmp_path, root):
    problem = load_mimo(root / TRACK)
    design = load_mimo_design(root / TRACK_DESIGN)
    files = _siso_files(tmp_path, design)
    d = load_compare_design(",".join(map(str, files)), problem)
    assert d.size == 2 and d.prefilter is not None
    w = np.logspace(-2, 2, 50)
    np.testing.assert_allclose(d.prefilter_response(w), design.prefilter_response(w), rtol=1e-12)
    res = run_mimo_compare(problem, [design, d], addons=(), points=500, random=5)
    a, b = res.certificates
    assert [r.worst_excess_db for r in a.specs] == pytest.approx(
        [r.worst_excess_db for r in b.specs], abs=1e-9
    )


def test_compare_discrete_siso_design_exits_2(tmp_path, capsys, root):
    _siso_files(tmp_path, load_mimo_design(root / TRACK_DESIGN))
    d = json.loads((tmp_path / "ch2.json").read_text())
    d["controller"]["dt"] = 0.01
    (tmp_path / "ch2.json").write_text(json.dumps(d))
    code = main(["compare", str(root / TRACK), f"{tmp_path / 'ch1.json'},{tmp_path / 'ch2.json'}"])
    cap = capsys.readouterr()
    assert code == 2 and cap.out == ""
    assert f"{tmp_path / 'ch2.json'}: controller.dt" in cap.err, cap.err


@pytest.mark.parametrize(
    "args, key",
    [
        (lambda t, r: [str(r / TRACK), str(t / "ch1.json")], "format"),
        (
            lambda t, r: [str(r / TRACK), f"{t / 'ch1.json'},{t / 'ch1.json'},{t / 'ch1.json'}"],
            "design",
        ),
        (lambda t, r: [str(r / TRACK), f"{t / 'ch1.json'},"], "design"),
        (lambda t, r: [str(r / TRACK), f"{t / 'ch1.json'},{t / 'missing.json'}"], "missing.json"),
    ],
)
def test_compare_bad_design_arguments_exit_2(tmp_path, capsys, root, args, key):
    _siso_files(tmp_path, load_mimo_design(root / TRACK_DESIGN))
    code = main(["compare", *args(tmp_path, root)])
    cap = capsys.readouterr()
    assert code == 2
    assert key in cap.err and cap.out == ""


# -- tracking ---------------------------------------------------------------------------


def test_certified_tracking_design_meets_its_bounds_densely(root):
    problem = load_mimo(root / TRACK)
    design = load_mimo_design(root / TRACK_DESIGN)
    cert = check_mimo(problem, design, points=8000, random=300, seed=17)
    assert cert.passed, [(r.label, r.worst_excess_db) for r in cert.specs]
    assert cert.prefilter_stable and len(cert.prefilter) == 2
    ft = [r for r in cert.specs if r.map == "FT"]
    assert {r.label for r in ft} == {"ft11", "ft22", "ft12", "ft21"}


def test_tracking_independent_of_the_checker(root):
    """(T·F)_ii of the 2×2 loop by the closed form of the 2×2 inverse, on the box's corners
    and a random sample: inside [lower, upper] on the tracking band."""
    design = load_mimo_design(root / TRACK_DESIGN)
    w = np.geomspace(0.01, 5, 3000)
    s = 1j * w
    c1, c2 = (np.polyval(ch.num, s) / np.polyval(ch.den, s) for ch in design.channels)
    f1, f2 = (np.polyval(f.num, s) / np.polyval(f.den, s) for f in design.prefilter)
    upper = 1.1 / np.abs(s / 4 + 1)
    lower = 0.9 / np.abs(s + 1) ** 2
    rng = np.random.default_rng(5)
    plants = [(k, a) for k in (1, 2) for a in (1, 3)] + [
        (1 + rng.random(), 1 + 2 * rng.random()) for _ in range(100)
    ]
    for k, a in plants:
        p11, p12, p21, p22 = k / (s + a), 0.3 / (s + 2), 0.2 * k / (s + 2), 2 / (s + a)
        # T = P·C·(I + P·C)^-1 = I − (I + P·C)^-1, the inverse by cofactors
        l11, l12, l21, l22 = p11 * c1, p12 * c2, p21 * c1, p22 * c2
        det = (1 + l11) * (1 + l22) - l12 * l21
        t11 = 1 - (1 + l22) / det
        t22 = 1 - (1 + l11) / det
        for t, f in ((t11, f1), (t22, f2)):
            m = np.abs(t * f)
            assert np.all(m <= upper * (1 + 1e-9)), (k, a)
            assert np.all(m >= lower * (1 - 1e-9)), (k, a)


def test_spread_bounds_are_sufficient():
    """|s_ii| <= b holds |t_ii| in [1 − b, 1 + b]: the spread (1 + b)/(1 − b) is √ρ."""
    problem = load_mimo(Path(__file__).resolve().parents[2] / TRACK)
    (sb,) = spread_bounds(problem)
    w = np.asarray(sb.bound.value.omega)
    b = sb.bound.magnitude(w)
    rho = (1.1 / np.abs(1j * w / 4 + 1)) / (0.9 / np.abs(1j * w + 1) ** 2)
    keep = b < 0.7
    np.testing.assert_allclose(((1 + b) / (1 - b))[keep], np.sqrt(rho[keep]), rtol=1e-9)
    lp = loop_problem(problem)
    assert all(s.map != "FT" for s in lp.specs) and lp.prefilter is None


@pytest.mark.slow
def test_tracking_synthesis_certified(tmp_path, capsys, root):
    out = tmp_path / "out"
    code = main(
        ["mimo", "synth", str(root / TRACK), "--out", str(out), "--time-limit", "150", "--json"]
    )
    res = json.loads(capsys.readouterr().out)
    assert code == 0, res
    assert res["certificate"]["status"] == "pass"
    assert "prefilter" in res["design"]
    design = load_mimo_design(out / "design.json")
    cert = check_mimo(load_mimo(root / TRACK), design, points=6000, random=200, seed=23)
    assert cert.passed


# -- malformed keys ---------------------------------------------------------------------

BASE = {
    "format": "qftsynth-mimo/1",
    "name": "t",
    "plant": {"matrix": [["1/(s + 1)", "0.1/(s + 2)"], ["0.2/(s + 2)", "2/(s + 1)"]]},
    "check": {"min": 0.01, "max": 100},
    "spec": [{"map": "S", "elements": "diagonal", "bound": 2}],
}


def _value(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return json.dumps(v)


def _toml(data: dict) -> str:
    """The few shapes these tests write: scalars, tables of values, arrays of tables."""
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{a} = {_value(b)}" for a, b in v.items()]
        elif isinstance(v, list):
            for t in v:
                lines += [f"[[{k}]]"] + [f"{a} = {_value(b)}" for a, b in t.items()]
    return "\n".join(lines) + "\n"


def _with(**changes):
    data = json.loads(json.dumps(BASE))
    for k, v in changes.items():
        data[k] = v
    return data


@pytest.mark.parametrize(
    "data, key",
    [
        (
            _with(spec=[{"map": "FT", "elements": "diagonal", "bound": 1, "band": [0, 1]}]),
            "spec[0].bound",
        ),
        (_with(spec=[{"map": "FT", "elements": "diagonal", "band": [0, 1]}]), "spec[0].upper"),
        (
            _with(
                spec=[{"map": "FT", "elements": "all", "upper": 1.1, "lower": 0.9, "band": [0, 1]}]
            ),
            "spec[0].lower",
        ),
        (
            _with(spec=[{"map": "FT", "elements": "diagonal", "upper": 1.1, "lower": 0.9}]),
            "spec[0].band",
        ),
        (
            _with(spec=[{"map": "S", "elements": "diagonal", "bound": 1, "upper": 2}]),
            "spec[0].upper",
        ),
        (
            _with(prefilter={"structure": ["1/(s/w + 1)"], "params": {"w": [1, 10]}}),
            "prefilter.structure",
        ),
        (
            _with(
                prefilter={"structure": ["1/(s/w + 1)", "1"], "params": {"w": [1, 10], "q": [1, 2]}}
            ),
            "prefilter.params.q",
        ),
        (_with(prefilter={"structure": ["1/(s/w + 1)", "1"], "parms": {}}), "prefilter.parms"),
        (
            _with(
                prefilter={"structure": ["1/(s/w + 1)", "1/(s/v + 1)"], "params": {"w": [1, 10]}}
            ),
            "prefilter.structure[1]",
        ),
    ],
)
def test_malformed_problem_keys_exit_2(tmp_path, capsys, data, key, root):
    path = tmp_path / "p.toml"
    path.write_text(_toml(data))
    code = main(["mimo", "check", str(path), str(root / TRACK_DESIGN)])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{path}: {key}" in err, err


@pytest.mark.parametrize(
    "change, key",
    [
        ({"prefilter": {"diagonal": [{"expr": "1"}]}}, "prefilter.diagonal"),
        ({"prefilter": {"diag": []}}, "prefilter.diag"),
        (
            {"prefilter": {"diagonal": [{"expr": "1"}, {"expr": "s^2/(s + 1)"}]}},
            "prefilter.diagonal[1]",
        ),
        ({"prefilter": [1]}, "prefilter"),
    ],
)
def test_malformed_design_prefilter_exit_2(tmp_path, capsys, change, key, root):
    data = json.loads((root / TRACK_DESIGN).read_text()) | change
    path = tmp_path / "d.json"
    path.write_text(json.dumps(data))
    code = main(["mimo", "check", str(root / TRACK), str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{path}: {key}" in err, err


def test_tracking_without_prefilter_structure_refused_for_synthesis(tmp_path, capsys, root):
    text = (root / TRACK).read_text()
    cut = text[: text.index("[prefilter]")]
    path = tmp_path / "p.toml"
    path.write_text(cut)
    code = main(["mimo", "synth", str(path), "--time-limit", "5"])
    err = capsys.readouterr().err
    assert code == 2 and f"{path}: prefilter" in err, err


def test_tracking_problem_parses():
    p = mimo_from_dict(
        _with(
            spec=[
                {
                    "map": "FT",
                    "elements": "diagonal",
                    "upper": "1.1/(s/4 + 1)",
                    "lower": "0.9/(s + 1)^2",
                    "band": [0, 5],
                }
            ],
            prefilter={"structure": ["1/(s/w1 + 1)", "1"], "params": {"w1": [0.1, 10]}},
        )
    )
    (s,) = p.tracking_specs
    assert s.lower is not None and s.elements == ((0, 0), (1, 1))
    assert p.prefilter is not None and len(p.prefilter.structures) == 2
