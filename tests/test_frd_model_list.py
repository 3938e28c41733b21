"""Measured model lists from one named-column CSV, a bound read from a column of the same
file, and the stability statement a measured plant needs (issue 25, tbx-ex14).

The data are the collection's CD-mechanism file (125 measured members on 241 points, with the
tabulated sensitivity bound W2 in a column), read independently here with numpy: the loaded
plant set, the bound and the checker's worst excess must be exactly what the file says, and
the certificate must state what it cannot prove about stability.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.cli import main
from qftsynth.design import load_design
from qftsynth.errors import InputError
from qftsynth.plants import PlantSet
from qftsynth.problem import load_problem, problem_from_dict

ROOT = Path(__file__).resolve().parents[1]
LIT = ROOT / "problems" / "literature"
CSV = LIT / "data" / "tbx-ex14-cd-frd.csv"
PROBLEM = LIT / "tbx-ex14-cd-mechanism.toml"
DESIGN = LIT / "designs" / "tbx-ex14-cd-mechanism_published.json"


def _data():
    """(omega, W2, responses members x frequencies) read straight from the CSV."""
    d = np.loadtxt(CSV, delimiter=",", comments="#", skiprows=2)
    return d[:, 0], d[:, 2], (d[:, 3::2] + 1j * d[:, 4::2]).T


def _published_response(w):
    """The published controller, evaluated from the transcription's Bode form (not from the
    design file), so the comparison below does not go through qftsynth's controller code."""
    s = 1j * np.asarray(w)
    g = -25.3 * np.ones_like(s)
    for z in (4804.908065208654, 247.5420497637207):
        g *= 1 + s / z
    g /= 1 + s / 13570.47693408269
    for zeta, wn in (
        (0.17566886794504927, 9790.517546064946),
        (0.087236103370857, 5328.7022857692855),
        (0.4944452442544797, 2216.030865580121),
    ):
        g *= 1 + 2 * zeta * s / wn + s**2 / wn**2
    for zeta, wn in (
        (0.7832753489053527, 16751.48098649022),
        (0.3380080343035628, 9542.383289999616),
        (0.9930446126799882, 39.62616027391743),
        (0.11393836280517987, 5344.718795239596),
    ):
        g /= 1 + 2 * zeta * s / wn + s**2 / wn**2
    return g


def test_the_source_csv_is_copied_unchanged():
    src = Path("/work/shared/literature/data/tbx-ex14-cd-frd.csv")
    if not src.exists():
        pytest.skip("collection not mounted")
    assert CSV.read_bytes() == src.read_bytes()


def test_model_list_loads_with_every_member_equal_to_the_csv():
    w, _, R = _data()
    problem = load_problem(PROBLEM)
    ps = problem.plant
    assert ps.kind == "frd" and ps.size == 125 == R.shape[0]
    assert ps.labels[0] == "m1" and ps.labels[-1] == "m125"
    # the collection's member 63 (1-based) is the nominal: index 62
    assert ps.nominal_index == 62 and ps.labels[62] == "m63"
    np.testing.assert_array_equal(ps.measured_frequencies, w)
    assert ps.frequency_range == (w[0], w[-1])
    np.testing.assert_allclose(ps.response(w), R, rtol=1e-12, atol=0)
    np.testing.assert_allclose(ps.nominal_response(w), R[62], rtol=1e-12, atol=0)


def test_tabulated_bound_is_the_w2_column():
    w, W2, _ = _data()
    spec = load_problem(PROBLEM).specs[1]
    weight = next(iter(spec.weights.values()))
    np.testing.assert_allclose(weight.magnitude(w), W2, rtol=1e-12)
    # without a band, the spec's band is the table's range: the measured band
    assert spec.band == (w[0], w[-1])
    assert weight.to_json() == {
        "table": "data/tbx-ex14-cd-frd.csv",
        "column": "W2_abs",
        "omega": "w_rad_s",
    }


def test_checker_worst_excess_is_the_direct_evaluation_on_the_data():
    w, W2, R = _data()
    L = R * _published_response(w)[None, :]
    S, T = 1 / (1 + L), L / (1 + L)
    ex_t = 20 * np.log10(np.abs(T) / 3)
    ex_s = 20 * np.log10(np.abs(S) / W2[None, :])
    cert = check_design(load_problem(PROBLEM), load_design(DESIGN))
    t, s = cert.specs
    # every measured frequency is on the checker's grid, and between them the interpolated
    # data do not exceed the measured points here: the worst cases are the data's own
    assert t.worst_excess_db == pytest.approx(ex_t.max(), abs=1e-9)
    assert s.worst_excess_db == pytest.approx(ex_s.max(), abs=1e-9)
    i, k = np.unravel_index(np.argmax(ex_s), ex_s.shape)
    assert s.at_omega == pytest.approx(w[k], rel=1e-12)
    assert s.at_plant == f"m{i + 1}"
    # the collection's evaluation: -0.55 dB and +3.02 dB at 23.1 Hz
    assert t.worst_excess_db == pytest.approx(-0.55, abs=0.05) and t.met
    assert s.worst_excess_db == pytest.approx(3.02, abs=0.05) and not s.met
    assert s.at_omega / (2 * math.pi) == pytest.approx(23.1, abs=0.05)


def test_stability_caveat_is_in_the_certificate_and_the_verdict():
    cert = check_design(load_problem(PROBLEM), load_design(DESIGN))
    # |L| = 0.52 at 20 kHz: the data cannot make the Nyquist count, for any member
    assert not cert.stable and cert.status == "fail"
    assert (
        "closed-loop stability not certified: 125 of the 125 members' Nyquist counts are "
        "undecided" in cert.stability_caveat
    )
    assert cert.stability_caveat.startswith("magnitude specs checked on the measured grid")
    # the controller's pole pair at 39.6 rad/s lies below the data (125.7 rad/s)
    assert "below the data (slowest 39.63 rad/s)" in cert.stability_caveat
    out = cert.to_json()
    assert out["stability_proved"] is False and out["stability_caveat"] == cert.stability_caveat
    assert cert.verdict == f"FAIL ({cert.stability_caveat})"


def test_cli_check_prints_the_caveat_in_the_verdict(capsys):
    assert main(["check", str(PROBLEM), str(DESIGN)]) == 1
    out = capsys.readouterr().out
    status = [ln for ln in out.splitlines() if ln.startswith("status: ")]
    assert len(status) == 1
    assert status[0].startswith("status: FAIL (magnitude specs checked on the measured grid")
    assert "stability not certified" in status[0]
    assert main(["check", str(PROBLEM), str(DESIGN), "--json"]) == 1
    js = json.loads(capsys.readouterr().out)
    assert js["stability_proved"] is False and "not certified" in js["stability_caveat"]


def _small_frd(tmp_path: Path, gains=(1.0, 2.0)) -> Path:
    """Two stable measured members 1/(s+1)^2 scaled, named columns, a bound column."""
    w = np.logspace(-2, 3, 200)
    cols = ["w_rad_s", "f_Hz", "W2"] + [
        f"p{i}_{p}" for i in range(len(gains)) for p in ("re", "im")
    ]
    rows = [",".join(cols)]
    for om in w:
        vals = [om, om / (2 * math.pi), 2.0]
        for g in gains:
            r = g / (1j * om + 1) ** 2
            vals += [r.real, r.imag]
        rows.append(",".join(repr(float(v)) for v in vals))
    f = tmp_path / "m.csv"
    f.write_text("# two measured plants\n" + "\n".join(rows) + "\n")
    return f


def _small_problem(tmp_path: Path) -> dict:
    _small_frd(tmp_path)
    return {
        "format": "qftsynth-problem/1",
        "name": "frd-list",
        "plant": {
            "frd": {"file": "m.csv", "omega": "w_rad_s", "ignore": ["f_Hz", "W2"]},
            "nominal": 1,
        },
        "frequencies": {"design": [0.1, 1, 10], "check": {"min": 0.01, "max": 1000}},
        "spec": [
            {"kind": "stability", "bound": 1.5},
            {
                "kind": "output_disturbance",
                "bound": {"table": "m.csv", "omega": "w_rad_s", "column": "W2"},
            },
        ],
        "controller": {"structure": "k", "params": {"k": [0.01, 10]}},
    }


def test_a_passing_measured_design_is_never_reported_without_the_caveat(tmp_path):
    from qftsynth.design import Design, RationalFunction

    p = problem_from_dict(_small_problem(tmp_path), base=tmp_path)
    assert p.plant.labels == ("p0", "p1") and p.plant.nominal_index == 1
    d = Design(problem="t", controller=RationalFunction.from_arrays([0.5], [1.0]))
    cert = check_design(p, d)
    assert cert.passed and cert.stable
    # the counts are made, yet they rest on assumptions about what the data do not show
    assert "closed-loop stability not proved" in cert.stability_caveat
    assert "no right-half-plane plant poles" in cert.stability_caveat
    assert cert.verdict.startswith("PASS (") and cert.verdict != "PASS"
    assert cert.to_json()["stability_proved"] is False


def test_a_rational_plant_certificate_carries_no_caveat():
    p = problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "rat",
            "plant": {"models": ["1/(s+1)^2"]},
            "frequencies": {"design": [0.1, 1]},
            "spec": [{"kind": "stability", "bound": 1.5}],
        }
    )
    from qftsynth.design import Design, RationalFunction

    d = Design(problem="t", controller=RationalFunction.from_arrays([0.5], [1.0]))
    cert = check_design(p, d)
    assert cert.stability_caveat == "" and cert.verdict == "PASS"
    assert "stability_proved" not in cert.to_json()


# -- malformed files and keys: exit 2, "FILE: key: reason", no traceback ------------------

HEADER = "w_rad_s,f_Hz,W2,a_re,a_im,b_re,b_im"
ROWS = ["1,0.16,2,1,0,2,0", "2,0.32,2,0.5,-0.5,1,-1", "4,0.64,2,0.2,-0.4,0.4,-0.8"]
GOOD_FRD = {"file": "m.csv", "omega": "w_rad_s", "ignore": ["f_Hz", "W2"]}


def _case(csv_text, frd=None, nominal=0, bound=None):
    return csv_text, frd or GOOD_FRD, nominal, bound


CASES = {
    "missing file": (_case(None), "plant.frd", "file not found"),
    "ragged row": (
        _case("\n".join([HEADER, ROWS[0], "2,0.32,2,0.5", ROWS[2]])),
        "plant.frd",
        "line 3: row has 4 columns, header has 7",
    ),
    "odd column count": (
        _case("\n".join([HEADER + ",c_re", *[r + ",1" for r in ROWS]])),
        "plant.frd",
        "header: 5 member columns, an odd number",
    ),
    "odd column count, plain layout": (
        ("omega,a_re,a_im,b_re\n1,1,0,2\n2,1,1,1\n", None, 0, None),
        "plant.frd",
        "header: 4 columns",
    ),
    "unpaired name": (
        _case("\n".join(["w_rad_s,f_Hz,W2,a_re,b_im,b_re,a_im", *ROWS])),
        "plant.frd",
        "are not a member's NAME_re, NAME_im pair",
    ),
    "non-finite value": (
        _case("\n".join([HEADER, ROWS[0], "2,0.32,2,nan,-0.5,1,-1", ROWS[2]])),
        "plant.frd",
        "line 3: non-finite value",
    ),
    "non-numeric value": (
        _case("\n".join([HEADER, ROWS[0], "2,0.32,2,x,-0.5,1,-1", ROWS[2]])),
        "plant.frd",
        "line 3: non-numeric",
    ),
    "duplicate frequency": (
        _case("\n".join([HEADER, ROWS[0], ROWS[1], ROWS[1]])),
        "plant.frd",
        "line 4: frequency 2 does not exceed the previous",
    ),
    "decreasing frequency": (
        _case("\n".join([HEADER, ROWS[1], ROWS[0], ROWS[2]])),
        "plant.frd",
        "line 3: frequency 1 does not exceed the previous",
    ),
    "nominal out of range": (
        _case("\n".join([HEADER, *ROWS]), nominal=2),
        "plant.nominal",
        "nominal index 2 outside 0..1",
    ),
    "unknown omega column": (
        _case("\n".join([HEADER, *ROWS]), frd=dict(GOOD_FRD, omega="omega")),
        "plant.frd.omega",
        "no column 'omega' in the header",
    ),
    "unknown ignored column": (
        _case("\n".join([HEADER, *ROWS]), frd=dict(GOOD_FRD, ignore=["f_Hz", "W3"])),
        "plant.frd.ignore[1]",
        "no column 'W3' in the header",
    ),
    "unknown frd key": (
        _case("\n".join([HEADER, *ROWS]), frd=dict(GOOD_FRD, members="m*")),
        "plant.frd.members",
        "unknown key",
    ),
    "bound column missing": (
        _case("\n".join([HEADER, *ROWS]), bound={"table": "m.csv", "column": "W9"}),
        "spec[1].bound.column",
        "has no column 'W9'",
    ),
    "bound omega without column": (
        _case("\n".join([HEADER, *ROWS]), bound={"table": "m.csv", "omega": "w_rad_s"}),
        "spec[1].bound.omega",
        "give column too",
    ),
}


def _write_case(tmp_path, csv_text, frd, nominal, bound):
    if csv_text is not None:
        (tmp_path / "m.csv").write_text(csv_text + "\n")
    frd_toml = (
        f'"{frd}"'
        if isinstance(frd, str)
        else "{ " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in frd.items()) + " }"
    )
    spec2 = ""
    if bound is not None:
        spec2 = (
            '\n[[spec]]\nkind = "output_disturbance"\nbound = { '
            + ", ".join(f"{k} = {json.dumps(v)}" for k, v in bound.items())
            + " }\n"
        )
    text = (
        f'format = "qftsynth-problem/1"\nname = "bad"\n[plant]\nfrd = {frd_toml}\n'
        f"nominal = {nominal}\n[frequencies]\ndesign = [2]\n"
        '[[spec]]\nkind = "stability"\nbound = 1.2\n'
        + spec2
        + '[controller]\nstructure = "k"\nparams = { k = [0.1, 10] }\n'
    )
    (tmp_path / "p.toml").write_text(text)
    (tmp_path / "d.json").write_text(
        json.dumps({"format": "qftsynth-design/1", "controller": {"num": [1.0], "den": [1.0]}})
    )
    return tmp_path / "p.toml", tmp_path / "d.json"


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_csv_or_key_exits_2_naming_file_and_key(name, tmp_path, capsys):
    (csv_text, frd, nominal, bound), key, reason = CASES[name]
    if name == "odd column count, plain layout":
        frd = "m.csv"
    prob, des = _write_case(tmp_path, csv_text, frd, nominal, bound)
    assert main(["check", str(prob), str(des)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    # PROBLEM FILE: key: [DATA FILE: place: ] reason
    assert f"{prob}: {key}: " in line, line
    assert reason in line, line
    if key.startswith("plant.frd") and "frd." not in key:
        assert "m.csv" in line, line


def test_api_reader_names_file_and_line(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("\n".join([HEADER, ROWS[0], ROWS[0], ROWS[2]]) + "\n")
    with pytest.raises(InputError) as e:
        PlantSet.from_csv(f, omega="w_rad_s", ignore=["f_Hz", "W2"])
    assert e.value.file == str(f) and e.value.key == "line 3"


def test_named_columns_and_plain_layout_agree(tmp_path):
    # the same members in both layouts give the same plant set
    (tmp_path / "m.csv").write_text("\n".join([HEADER, *ROWS]) + "\n")
    (tmp_path / "p.csv").write_text(
        "\n".join(
            ["omega,a_re,a_im,b_re,b_im"]
            + [",".join(r.split(",")[:1] + r.split(",")[3:]) for r in ROWS]
        )
        + "\n"
    )
    a = PlantSet.from_csv(tmp_path / "m.csv", omega="w_rad_s", ignore=["f_Hz", "W2"])
    b = PlantSet.from_csv(tmp_path / "p.csv")
    assert a.labels == b.labels == ("a", "b")
    w = np.array([1.0, 1.5, 4.0])
    np.testing.assert_array_equal(a.response(w), b.response(w))


def test_cli_synth_feasible_on_measured_data_carries_the_caveat(tmp_path, capsys):
    _small_frd(tmp_path)
    prob = tmp_path / "p.toml"
    prob.write_text(
        'format = "qftsynth-problem/1"\nname = "frd-synth"\n[plant]\n'
        'frd = { file = "m.csv", omega = "w_rad_s", ignore = ["f_Hz", "W2"] }\n'
        "[frequencies]\ndesign = [0.1, 1, 10]\n"
        "[frequencies.check]\nmin = 0.01\nmax = 1000\n"
        '[[spec]]\nkind = "stability"\nbound = 1.5\n'
        '[[spec]]\nkind = "output_disturbance"\n'
        'bound = { table = "m.csv", omega = "w_rad_s", column = "W2" }\n'
        '[controller]\nstructure = "k"\nparams = { k = [0.01, 10] }\n'
    )
    assert main(["synth", str(prob), "--time-limit", "60"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("problem frd-synth: FEASIBLE (") and lines[0].endswith(
        "; closed-loop stability not proved, see below)"
    )
    assert lines[1].startswith(
        "  FEASIBLE only as far as the data go: magnitude specs checked on the measured grid only"
    )
    assert main(["synth", str(prob), "--time-limit", "60", "--json"]) == 0
    cert = json.loads(capsys.readouterr().out)["certificate"]
    assert cert["status"] == "pass" and cert["stability_proved"] is False
    assert "closed-loop stability not proved" in cert["stability_caveat"]


def test_synthesis_refuses_a_time_domain_spec_on_measured_data(tmp_path):
    # the checker simulates rational members only: on data the spec could never be
    # certified, so synthesis says so at once instead of running out of time (new user's trial)
    from qftsynth.errors import InputError
    from qftsynth.synth.driver import run_synthesis

    data = _small_problem(tmp_path)
    data["spec"].append(
        {"kind": "disturbance_step", "disturbance": "1/(s + 1)", "signal": "input", "limit": 1.0}
    )
    p = problem_from_dict(data, base=tmp_path)
    with pytest.raises(InputError) as err:
        run_synthesis(p, time_limit=10)
    assert err.value.key == "spec[2].kind" and "rational members" in str(err.value)
