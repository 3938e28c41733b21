"""CLI ``esc simulate|stability|tune``: exit codes, files, and the ``tune --json`` schema."""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

import pytest

from qftsynth.gbt.esc.cli import add_parser, main

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"


def _small_problem(tmp_path: Path) -> Path:
    """The GBT scenario on short horizons with three members of the family (test budget)."""
    text = PROBLEM.read_text()
    repl = {
        "horizon = 200.0": "horizon = 30.0",
        "window = [20.0, 200.0]": "window = [10.0, 30.0]",
        "train_seeds = [0, 1, 2, 3]": "train_seeds = [0, 1]",
        "screen_horizon = 60.0": "screen_horizon = 12.0",
        "screen_window = [20.0, 60.0]": "screen_window = [6.0, 12.0]",
        "finalists = 4": "finalists = 1",
        "refine_maxiter = 3": "refine_maxiter = 1",
        # a coarse dither grid keeps the Floquet period (2π/gcd ω) short in the test
        "omega_grid = 0.5": "omega_grid = 2.0",
        "lock_time = 20.0": "lock_time = 8.0",
        "lock_window = 5.0": "lock_window = 2.0",
        "max_offset = 6.302578e-5": "max_offset = 9.696274e-6",
        "step = 2.424068e-6": "step = 4.848137e-6",
        "directions = 8": "directions = 2",
    }
    for a, b in repl.items():
        assert a in text, a
        text = text.replace(a, b)
    start = text.index("heldout_seeds = [")
    end = text.index("]", start) + 1
    text = text[:start] + "heldout_seeds = [100, 101]" + text[end:]
    # keep the first three members of the family: pointed, cold start, offsets
    cut = [i for i in range(len(text)) if text.startswith("[[scenarios]]", i)][3]
    text = text[:cut]
    assert tomllib.loads(text)["format"] == "qftsynth-esc/1"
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
    rc = main(
        [
            "esc",
            "tune",
            str(prob),
            "--out",
            str(out),
            "--json",
            "--maxiter",
            "1",
            "--popsize",
            "1",
            "--jobs",
            "1",
        ]
    )
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "esc_design.json").read_text())
    assert set(printed) == {"thesis", "tuned", "stability", "scenarios", "basin", "seconds"}
    params = printed["tuned"]["params"]
    assert set(params) == {
        "k",
        "a",
        "omega",
        "dither_phase",
        "demod_phase",
        "washout",
        "lowpass",
        "highpass",
    }
    for key in ("k", "a", "omega", "dither_phase", "demod_phase"):
        assert len(params[key]) == 2 and all(isinstance(v, float) for v in params[key])
    assert set(printed["tuned"]["mean_signal"]) == {"train", "heldout", "heldout_esc_only"}
    st = printed["stability"]
    assert all(len(z) == 2 for z in st["averaged_poles"] + st["floquet_multipliers"])
    assert all(z[0] < 0 for z in st["averaged_poles"])
    assert all(abs(complex(*z)) < 1 for z in st["floquet_multipliers"])
    for name in ("tuned", "tuned_esc_only"):
        assert max(st["family_max_real_pole"][name].values()) <= -st["margin"]
    assert params["a"][0] < 1e-3  # radians, not arcseconds
    # one row per scenario and mode, with the tuned and thesis mean / worst held-out run
    assert set(printed["scenarios"]) == {"pointed", "cold start", 'offset 10"'}
    row = printed["scenarios"]['offset 10"']["esc+qd"]
    assert len(row["seeds"]) == 4  # every offset is run
    assert row["tuned"]["worst"] <= row["tuned"]["mean"] <= 1.0
    rep = json.loads((out / "esc_tune_report.json").read_text())
    held = rep["per_seed_heldout"]["tuned"]['offset 10"']
    assert row["tuned"]["mean"] == pytest.approx(sum(held) / len(held))
    b = printed["basin"]["tuned"]
    assert b["radius"] in (0.0, 4.848137e-6, 9.696274e-6) and len(b["radius_per_direction"]) == 2
    for png in (
        "esc_tuned_esc_qd.png",
        "esc_heldout_esc_qd.png",
        "esc_basin.png",
        "esc_cold_start.png",
        "esc_scenarios_esc_qd.png",
        "esc_scenarios_esc_only.png",
    ):
        assert (out / png).stat().st_size > 1000
    # a second run starts from the first one's designs (warm start) and reports them
    rc = main(
        [
            "esc",
            "tune",
            str(prob),
            "--out",
            str(out),
            "--json",
            "--maxiter",
            "0",
            "--popsize",
            "1",
            "--jobs",
            "1",
        ]
    )
    assert rc == 0
    capsys.readouterr()
    rep2 = json.loads((out / "esc_tune_report.json").read_text())
    # refine_modes = ["esc"]: ESC alone has a design of its own, never below the shared one
    # in ESC alone; each distinct design of the first run is a warm start once
    alone_train, shared = rep["train"]["esc"], rep["shared"]
    assert alone_train["robust_score"] == max(alone_train["finalist_scores"])
    assert shared["params"] in shared["finalists"]
    assert alone_train["finalists"][: len(shared["finalists"])] == shared["finalists"]
    assert shared["robust_score"] == max(shared["finalist_scores"])
    alone = json.loads((out / "esc_design_esc_only.json").read_text())["params"]
    want = ["esc_design.json"] + ([] if alone == params else ["esc_design_esc_only.json"])
    assert [Path(p).name for p in rep2["warm_starts"]] == want
    assert rep2["train"]["esc+qd"]["robust_score"] >= rep["train"]["esc+qd"]["robust_score"] - 1e-12


def test_simulate_takes_scenario_options(tmp_path, capsys):
    prob = _small_problem(tmp_path)
    rc = main(
        [
            "esc",
            "simulate",
            str(prob),
            "--out",
            str(tmp_path),
            "--json",
            "--seed",
            "0",
            "--scenario",
            "cold start",
            "--actuator-speed",
            "0.8",
            "--offset-arcsec",
            "5",
            "0",
        ]
    )
    assert rc == 0
    got = json.loads(capsys.readouterr().out)
    assert got["scenario"]["start"] == "cold" and got["scenario"]["actuator_speed"] == 0.8
    assert got["scenario"]["initial_offsets"] == [[pytest.approx(5 * 4.848137e-6), 0.0]]
    # the same run through the library
    from qftsynth.gbt.esc.cases import simulate_case
    from qftsynth.gbt.esc.design import thesis_design
    from qftsynth.gbt.esc.scenario import Case, load_scenario

    sc = load_scenario(prob)
    case = Case(
        name="x",
        start="cold",
        actuator_speed=0.8,
        initial_offsets=((5 * 4.84813681109536e-06, 0.0),),
    )
    r = simulate_case(
        sc, thesis_design(sc, sc.thesis.amplitude_text), case, [0], "esc+qd", record=False
    )
    want = float(r.mean_signal(sc.evaluation.window)[0])
    assert got["mean_signal"]["esc+qd"] == pytest.approx(want)


@pytest.mark.parametrize(
    "argv, key",
    [
        (["--actuator-speed", "0"], "--actuator-speed"),
        (["--scenario", "nope"], "--scenario"),
        (["--qd-gain-error", "3"], "--qd-gain-error"),
    ],
)
def test_simulate_rejects_bad_scenario_options(tmp_path, capsys, argv, key):
    prob = _small_problem(tmp_path)
    from qftsynth.cli import main as top_main

    assert top_main(["esc", "simulate", str(prob), "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("action", ["simulate", "stability"])
def test_simulate_and_stability_write_json(tmp_path, capsys, action):
    prob = _small_problem(tmp_path)
    rc = main(["esc", action, str(prob), "--out", str(tmp_path), "--json", "--seed", "0"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    name = {"simulate": "esc_simulate.json", "stability": "esc_stability.json"}[action]
    assert printed == json.loads((tmp_path / name).read_text())


def test_stability_certifies_a_design_file(tmp_path, capsys):
    """``esc stability --design`` certifies that design (not the thesis gains), for every
    actuator model of the family."""
    from dataclasses import replace

    from qftsynth.gbt.esc.design import compensating_phase, thesis_design
    from qftsynth.gbt.esc.scenario import load_scenario
    from qftsynth.gbt.esc.stability import averaged_poles, family_margins

    sc = load_scenario(PROBLEM)
    d0 = thesis_design(sc, sc.thesis.amplitude_text)
    phi = compensating_phase(sc.plant, 10.0, 100.0, 2.0)
    d = replace(d0, highpass=2.0, demod_phase=(phi, phi), k=(0.02, 0.02))
    path = tmp_path / "d.json"
    path.write_text(json.dumps({"params": d.to_json()}))
    rc = main(
        [
            "esc",
            "stability",
            str(PROBLEM),
            "--design",
            str(path),
            "--out",
            str(tmp_path / "o"),
            "--json",
        ]
    )
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["design"] == d.to_json()
    assert printed["averaged_poles"][-1][0] == pytest.approx(averaged_poles(sc, d).real.max())
    assert printed["family_max_real_pole"] == pytest.approx(family_margins(sc, d))
