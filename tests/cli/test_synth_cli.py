"""``qftsynth synth``: exit codes, design.json with certificate, JSON output."""

import json

import pytest

from qftsynth.cli import main
from qftsynth.design import load_design


def _light_copy(src, dst):
    dst.write_text(src.read_text() + "\n[check]\nplants = 300\n")
    return dst


@pytest.mark.slow
def test_synth_writes_certified_design(problems, tmp_path, capsys):
    prob = _light_copy(problems / "toolbox_ex1.toml", tmp_path / "ex1.toml")
    out = tmp_path / "out"
    rc = main(["synth", str(prob), "--out", str(out), "--json", "--seed", "0"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "feasible"
    assert set(summary["objectives"]) >= {"hf_gain_db", "lf_gain_db", "crossover_rad_s"}
    d = load_design(out / "design.json")
    assert d.status == "feasible" and d.certificate["status"] == "pass"
    assert (out / "report.md").exists()


def test_synth_infeasible_exits_1_with_proof(problems, tmp_path, capsys):
    prob = _light_copy(problems / "infeasible_bounds.toml", tmp_path / "inf.toml")
    out_dir = tmp_path / "out"
    rc = main(["synth", str(prob), "--json", "--out", str(out_dir)])
    assert rc == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "infeasible"
    assert out["proof"]["kind"] == "empty_bound_set"
    assert 0.5 <= out["proof"]["omega"] <= 2
    assert json.loads((out_dir / "proof.json").read_text())["omega"] == out["proof"]["omega"]
    assert not (out_dir / "design.json").exists()


@pytest.mark.slow
def test_synth_not_found_exits_3_and_says_what_was_tried(problems, tmp_path, capsys):
    prob = _light_copy(problems / "infeasible_example.toml", tmp_path / "nf.toml")
    out_dir = tmp_path / "out"
    rc = main(["synth", str(prob), "--json", "--time-limit", "12", "--out", str(out_dir)])
    assert rc == 3
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "not_found"
    assert out["stopped_by"] == "the time limit" and out["tried"]
    assert (out_dir / "not_found.json").exists()
    assert load_design(out_dir / "failed_candidate.json").status == "failed"
    assert not (out_dir / "design.json").exists()


def test_synth_bad_input_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "qftsynth-problem/1"\nname = "x"\n')
    assert main(["synth", str(bad)]) == 2


def test_a_reused_output_folder_keeps_one_verdict(problems, tmp_path, capsys):
    """An infeasible run into the folder of an earlier not-found or feasible run leaves only its
    proof: never a design.json (or a not-found report) of another run beside it."""
    out = tmp_path / "out"
    out.mkdir()
    for stale in (
        "design.json",
        "certificate.json",
        "not_found.json",
        "failed_candidate.json",
        "report.html",
    ):
        (out / stale).write_text("{}")
    prob = _light_copy(problems / "infeasible_bounds.toml", tmp_path / "inf.toml")
    assert main(["synth", str(prob), "--json", "--out", str(out)]) == 1
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["proof.json"]
