"""``qftsynth init KIND [PATH]``: starter files that validate and solve."""

from __future__ import annotations

import json

import pytest

from qftsynth.check import check_design
from qftsynth.cli import main
from qftsynth.design import Design, EsoDesign, RationalFunction
from qftsynth.errors import InputError
from qftsynth.gbt.esc.scenario import load_scenario
from qftsynth.problem import load_problem
from qftsynth.starter import KINDS, starter_text, write_starter


def test_kinds_are_qft_eso_esc_cascade():
    assert set(KINDS) == {"qft", "eso", "esc", "cascade"}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_stdout_without_path(kind, capsys):
    assert main(["init", kind]) == 0
    out = capsys.readouterr().out
    assert out == starter_text(kind)
    # commented: a header explaining the file, and comments throughout
    assert out.startswith("#") and sum(ln.lstrip().startswith("#") for ln in out.splitlines()) >= 10


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_write_refuse_overwrite_force(kind, tmp_path, capsys):
    path = tmp_path / "sub" / "problem.toml"
    assert main(["init", kind, str(path)]) == 0
    assert path.read_text(encoding="utf-8") == starter_text(kind)
    assert "next:" in capsys.readouterr().err
    path.write_text("edited by hand", encoding="utf-8")
    assert main(["init", kind, str(path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert path.read_text(encoding="utf-8") == "edited by hand"  # untouched
    assert main(["init", kind, str(path), "--force"]) == 0
    assert path.read_text(encoding="utf-8") == starter_text(kind)
    # no temporary files left behind by the atomic write
    assert sorted(p.name for p in path.parent.iterdir()) == ["problem.toml"]


def test_bad_input(tmp_path):
    assert main(["init", "qft", str(tmp_path)]) == 2  # a directory
    with pytest.raises(SystemExit) as exc:  # argparse: unknown kind
        main(["init", "pid"])
    assert exc.value.code == 2
    with pytest.raises(InputError):
        starter_text("pid")
    write_starter("qft", tmp_path / "x.toml")
    with pytest.raises(InputError, match="--force"):
        write_starter("qft", tmp_path / "x.toml")


@pytest.mark.parametrize("kind", ["qft", "eso"])
def test_problem_starters_validate(kind, tmp_path):
    path = write_starter(kind, tmp_path / f"{kind}.toml")
    problem = load_problem(path)
    assert problem.controller is not None
    assert (problem.eso is not None) == (kind == "eso")


def test_cascade_starter_validates(tmp_path):
    from qftsynth.cascade import load_cascade

    cascade = load_cascade(write_starter("cascade", tmp_path / "cascade.toml"))
    assert cascade.inner.controller is not None and cascade.outer_preview.prefilter is not None


def test_esc_starter_validates(tmp_path):
    sc = load_scenario(write_starter("esc", tmp_path / "esc.toml"))
    assert sc.evaluation.horizon <= 60.0  # a first run takes seconds
    assert sc.evaluation.window[1] <= sc.evaluation.horizon


@pytest.mark.slow
def test_qft_starter_is_certified_by_synth(tmp_path, capsys):
    path = write_starter("qft", tmp_path / "qft.toml")
    out = tmp_path / "report"
    assert main(["synth", str(path), "--out", str(out)]) == 0
    design = json.loads((out / "design.json").read_text(encoding="utf-8"))
    assert design["status"] == "feasible"
    assert design["certificate"]["status"] == "pass"
    assert main(["check", str(path), str(out / "design.json")]) == 0


@pytest.mark.slow
def test_eso_starter_is_solvable_by_a_hand_design(tmp_path):
    # an ESO design the starter's comments describe: omega0 = 30, C_o = 0.002(s/0.3+1)/(s/10+1)
    problem = load_problem(write_starter("eso", tmp_path / "eso.toml"))
    design = Design(
        problem=problem.name,
        controller=RationalFunction.from_arrays([0.002 / 0.3, 0.002], [0.1, 1.0]),
        eso=EsoDesign(
            order=2, b0=200.0, omega0=30.0, feedforward=RationalFunction.from_arrays([1.0], [1.0])
        ),
    )
    cert = check_design(problem, design)
    assert cert.passed, [(r.name, r.worst_excess_db) for r in cert.specs]


@pytest.mark.slow
def test_eso_starter_is_synthesised(tmp_path, capsys):
    path = write_starter("eso", tmp_path / "eso.toml")
    out = tmp_path / "report"
    rc = main(["synth", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    design = json.loads((out / "design.json").read_text(encoding="utf-8"))
    assert design["status"] == "feasible" and "eso" in design


def test_esc_starter_simulates(tmp_path, capsys):
    path = write_starter("esc", tmp_path / "esc.toml")
    out = tmp_path / "esc"
    assert main(["esc", "simulate", str(path), "--out", str(out), "--json"]) == 0
    assert (out / "esc_simulate.json").is_file()
    assert any(out.glob("*.png"))
