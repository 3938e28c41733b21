"""CLI ``esc simulate|stability|tune``: exit codes, files, and the ``tune --json`` schema."""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

import pytest

from qftsynth.esc.cli import add_parser, main

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "subreflector_esc.toml"


def _small_problem(tmp_path: Path) -> Path:
    text = PROBLEM.read_text()
    d = tomllib.loads(text)
    repl = {"horizon = 200.0": "horizon = 30.0", "window = [20.0, 200.0]": "window = [10.0, 30.0]",
            "train_seeds = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]": "train_seeds = [0, 1]"}
    for a, b in repl.items():
        assert a in text
        text = text.replace(a, b)
    start = text.index("heldout_seeds = [")
    end = text.index("]", start) + 1
    text = text[:start] + "heldout_seeds = [100, 101]" + text[end:]
    assert d["format"] == "qftsynth-esc/1"
    p = tmp_path / "small.toml"
    p.write_text(text)
    return p


def test_add_parser_registers_actions():
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["esc", "tune", "x.toml", "--out", "o", "--json", "--seed", "3"])
    assert callable(args.func) and args.esc_action == "tune" and args.seed == 3


def test_input_error_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "qftsynth-esc/1"\n[beam]\nsigma = "x"\n')
    assert main(["esc", "simulate", str(bad), "--out", str(tmp_path)]) == 2
    assert "beam.sigma" in capsys.readouterr().err


@pytest.mark.slow
def test_tune_json_schema(tmp_path, capsys):
    prob = _small_problem(tmp_path)
    out = tmp_path / "out"
    rc = main(["esc", "tune", str(prob), "--out", str(out), "--json", "--maxiter", "1",
               "--popsize", "1"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "esc_design.json").read_text())
    assert set(printed) == {"thesis", "tuned", "stability"}
    params = printed["tuned"]["params"]
    assert set(params) == {"k", "a", "omega", "dither_phase", "demod_phase", "washout", "lowpass"}
    for key in ("k", "a", "omega", "dither_phase", "demod_phase"):
        assert len(params[key]) == 2 and all(isinstance(v, float) for v in params[key])
    assert set(printed["tuned"]["mean_signal"]) == {"train", "heldout", "heldout_esc_only"}
    st = printed["stability"]
    assert set(st) == {"averaged_poles", "floquet_multipliers"}
    assert all(len(z) == 2 for z in st["averaged_poles"] + st["floquet_multipliers"])
    assert all(z[0] < 0 for z in st["averaged_poles"])
    assert all(abs(complex(*z)) < 1 for z in st["floquet_multipliers"])
    assert params["a"][0] < 1e-3          # radians, not arcseconds
    for png in ("esc_tuned_esc_qd.png", "esc_heldout_esc_qd.png"):
        assert (out / png).stat().st_size > 1000


@pytest.mark.slow
@pytest.mark.parametrize("action", ["simulate", "stability"])
def test_simulate_and_stability_write_json(tmp_path, capsys, action):
    prob = _small_problem(tmp_path)
    rc = main(["esc", action, str(prob), "--out", str(tmp_path), "--json", "--seed", "0"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    name = {"simulate": "esc_simulate.json", "stability": "esc_stability.json"}[action]
    assert printed == json.loads((tmp_path / name).read_text())
