"""``qftsynth compare``: same check for every design, the GBT simulations add-on, report, JSON."""

from __future__ import annotations

import json

import pytest

from qftsynth.cli import main
from qftsynth.compare import compare_json, reference_design, run_compare, write_compare_report
from qftsynth.design import load_design
from qftsynth.errors import InputError
from qftsynth.gbt.compare import METRICS, GbtSimulations, problem_axis
from qftsynth.problem import load_problem


@pytest.fixture(scope="module")
def az(problems):
    return load_problem(problems / "gbt_az.toml")


@pytest.fixture(scope="module")
def az_designs(problems):
    return [
        load_design(problems / "designs" / f"gbt_az_{n}.json")
        for n in ("synth", "thesis", "legacy_pid")
    ]


@pytest.fixture(scope="module")
def result(az, az_designs):
    return run_compare(az, az_designs, seed=0, addons=[GbtSimulations(elevations=(5.0, 90.0))])


def test_axis_from_problem_name(az, problems):
    assert problem_axis(az) == "az"
    assert problem_axis(load_problem(problems / "gbt_el.toml")) == "el"
    with pytest.raises(InputError):
        problem_axis(load_problem(problems / "toolbox_ex2.toml"))


def test_reference_is_legacy_or_last():
    assert reference_design(["a", "gbt_az_legacy_pid", "b"]) == "gbt_az_legacy_pid"
    assert reference_design(["a", "b"]) == "b"


@pytest.mark.slow
def test_same_check_for_every_design(result):
    names = [r.name for r in result.certificates[0].specs]
    for c in result.certificates:
        assert [r.name for r in c.specs] == names
    synth, thesis, legacy = result.certificates
    assert synth.passed
    assert not thesis.passed and thesis.stable
    assert not any(r.applicable for r in legacy.specs if r.kind.startswith(("eso", "model")))


def test_table_has_the_requested_metrics(result):
    (gbt,) = result.extras
    seen = {(r.scenario, r.metric) for r in gbt.table}
    assert seen == {(s, m) for s, ms in METRICS.items() for m in ms}
    assert {r.case for r in gbt.table} == {"az 5 deg", "az 90 deg"}
    for r in gbt.table:
        assert r.change_pct[result.reference] == 0.0


def test_synthesised_design_halves_the_legacy_wind_error(result):
    table = result.extras[0].table
    rows = [r for r in table if r.scenario == "wind" and r.metric == "rms_encoder_error"]
    assert len(rows) == len({r.case for r in table})  # one row per elevation
    for r in rows:
        assert r.values["gbt_az_synth"] <= 0.5 * r.values["gbt_az_legacy_pid"]


@pytest.mark.slow
def test_report_and_json(result, tmp_path):
    out = write_compare_report(result, tmp_path / "cmp")
    for f in ("report.md", "report.html", "compare.json", "sim_az_5_deg.png"):
        assert (out / f).is_file()
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "VIOLATED" in html
    obj = compare_json(result)
    json.dumps(obj, allow_nan=False)
    assert obj["reference"] == "gbt_az_legacy_pid" and len(obj["designs"]) == 3


@pytest.mark.slow
def test_cli_json(problems, capsys):
    code = main(
        [
            "compare",
            str(problems / "gbt_el.toml"),
            str(problems / "designs" / "gbt_el_thesis.json"),
            str(problems / "designs" / "gbt_el_legacy_pid.json"),
            "--json",
        ]
    )
    assert code == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["axis"] == "el" and obj["elevations"] == [5.0, 30.0, 60.0, 90.0]
    assert obj["designs"][0]["check_status"] == "fail"


@pytest.mark.slow
def test_non_gbt_problem_gets_the_checker_comparison_only(problems, capsys):
    code = main(
        [
            "compare",
            str(problems / "toolbox_ex2.toml"),
            str(problems / "designs" / "toolbox_ex2_manual.json"),
            str(problems / "designs" / "toolbox_ex2_synth.json"),
            "--json",
        ]
    )
    assert code == 0
    obj = json.loads(capsys.readouterr().out)
    assert "simulations" not in obj and "axis" not in obj
    assert [d["name"] for d in obj["designs"]] == ["toolbox_ex2_manual", "toolbox_ex2_synth"]
    assert obj["reference"] == "toolbox_ex2_synth"


def test_gbt_simulations_apply_to_gbt_problems_only(az, problems):
    assert GbtSimulations().applies(az)
    assert not GbtSimulations().applies(load_problem(problems / "toolbox_ex2.toml"))


def test_checker_only_report(az, az_designs, tmp_path):
    res = run_compare(az, az_designs[:2], addons=())
    assert res.extras == ()
    out = write_compare_report(res, tmp_path / "cmp")
    assert (out / "report.html").is_file() and not list(out.glob("sim_*.png"))
