"""Scenario file qftsynth-esc/1: loads, and every validation error names its key."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from qftsynth.errors import InputError
from qftsynth.gbt.esc.scenario import ARCSEC, load_scenario, parse_scenario

PROBLEM = Path(__file__).resolve().parents[3] / "problems" / "subreflector_esc.toml"


def _data():
    return tomllib.loads(PROBLEM.read_text())


def test_problem_file_loads_with_documented_values():
    sc = load_scenario(PROBLEM)
    assert sc.wind.sway_rms / ARCSEC == pytest.approx(4.5, rel=1e-6)
    assert sc.qd.offset[0] / ARCSEC == pytest.approx(2.5, rel=1e-6)
    assert sc.limits.accel_max[1] / ARCSEC == pytest.approx(1960, rel=1e-6)
    assert sc.limits.accel_max[0] / ARCSEC == pytest.approx(1580, rel=1e-6)
    assert sc.evaluation.window == (20.0, 200.0)
    assert sc.evaluation.train_seeds == tuple(range(4))
    assert sc.evaluation.heldout_seeds == tuple(range(100, 110))
    assert sc.plant.delay == 0.0
    assert sc.basin.lock_time == 20.0 and sc.basin.max_offset / ARCSEC == pytest.approx(13.0)
    assert sc.basin.step / ARCSEC == pytest.approx(0.5, rel=1e-6)
    # G_act (2.19) has unit DC gain
    assert sc.plant.num[-1] / sc.plant.den[-1] == pytest.approx(1.0)
    assert sc.beam.P[0][1] == pytest.approx(0.1 * sc.beam.P[0][0])


@pytest.mark.parametrize(
    "mutate, key",
    [
        (lambda d: d["beam"].__setitem__("colour", 1), "beam.colour"),
        (lambda d: d.__setitem__("extra", 1), "extra"),
        (lambda d: d["beam"].__setitem__("sigma", "wide"), "beam.sigma"),
        (lambda d: d["beam"].__setitem__("sigma", math.nan), "beam.sigma"),
        (lambda d: d["beam"].__setitem__("sigma", -1.0), "beam.sigma"),
        (lambda d: d["wind"].__setitem__("sway_rms", math.inf), "wind.sway_rms"),
        (lambda d: d["wind"].__setitem__("distribution", "pink"), "wind.distribution"),
        (lambda d: d["plant"].__setitem__("den", [1.0, -1.0, 2.0]), "plant.den"),
        (lambda d: d["plant"].__setitem__("num", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), "plant.num"),
        (lambda d: d["qd"].__setitem__("offset", [1e-5]), "qd.offset"),
        (lambda d: d["limits"].__setitem__("omega_max", 1.0), "limits.omega_max"),
        (lambda d: d["limits"].__setitem__("accel_max", [1e-3, True]), "limits.accel_max[1]"),
        (lambda d: d["evaluation"].__setitem__("window", [20.0, 500.0]), "evaluation.window"),
        (
            lambda d: d["evaluation"].__setitem__("train_seeds", [0, 1.5]),
            "evaluation.train_seeds[1]",
        ),
        (
            lambda d: d["evaluation"].__setitem__("heldout_seeds", [0, 100]),
            "evaluation.heldout_seeds",
        ),
        (lambda d: d["thesis"].__setitem__("demod_phase", "guess"), "thesis.demod_phase"),
        (lambda d: d["tuner"].__setitem__("maxiter", -1), "tuner.maxiter"),
        (lambda d: d["tuner"].__setitem__("k_range", [2.0, 1.0]), "tuner.k_range"),
        (lambda d: d.__setitem__("format", "qftsynth-esc/2"), "format"),
        (lambda d: d.pop("wind"), "wind"),
        (lambda d: d["plant"].__setitem__("delay", 0.0015), "plant.delay"),
        (lambda d: d["tuner"].__setitem__("screen_window", [20.0, 90.0]), "tuner.screen_window"),
        (lambda d: d["tuner"].__setitem__("cvar_alpha", 0.0), "tuner.cvar_alpha"),
        (lambda d: d["tuner"].__setitem__("n_jobs", 0), "tuner.n_jobs"),
        (lambda d: d["basin"].__setitem__("step", 1.0), "basin.step"),
        (lambda d: d["basin"].__setitem__("lock_level", 1.5), "basin.lock_level"),
        (lambda d: d["basin"].__setitem__("radius", 1.0), "basin.radius"),
        (lambda d: d.__setitem__("scenarios", {"name": "x"}), "scenarios"),
        (lambda d: d["scenarios"][1].__setitem__("start", "warm"), "scenarios[1].start"),
        (lambda d: d["scenarios"][1].__setitem__("colour", 1), "scenarios[1].colour"),
        (lambda d: d["scenarios"][2].__setitem__("name", "pointed"), "scenarios[2].name"),
        (lambda d: d["scenarios"][0].pop("name"), "scenarios[0].name"),
        (
            lambda d: d["scenarios"][2].__setitem__("initial_offsets", [[1e-5]]),
            "scenarios[2].initial_offsets[0]",
        ),
        (
            lambda d: d["scenarios"][2].__setitem__("initial_offsets", [[1e-5, "a"]]),
            "scenarios[2].initial_offsets[0][1]",
        ),
        (
            lambda d: d["scenarios"][2].__setitem__("initial_offsets", [[1e-2, 0.0]]),
            "scenarios[2].initial_offsets[0]",
        ),
        (lambda d: d["scenarios"][3].__setitem__("window", [20.0, 90.0]), "scenarios[3].window"),
        (lambda d: d["scenarios"][3].__setitem__("window", [25.0, 20.0]), "scenarios[3].window"),
        (
            lambda d: d["scenarios"][4].__setitem__("actuator_speed", 0.0),
            "scenarios[4].actuator_speed",
        ),
        (
            lambda d: d["scenarios"][4].__setitem__("actuator_gain", math.nan),
            "scenarios[4].actuator_gain",
        ),
        (
            lambda d: d["scenarios"][7].__setitem__("actuator_delay", 0.0015),
            "scenarios[7].actuator_delay",
        ),
        (
            lambda d: d["scenarios"][8].__setitem__("beam_width_scale", -1.0),
            "scenarios[8].beam_width_scale",
        ),
        (lambda d: d["scenarios"][10].__setitem__("gust_time", 1e4), "scenarios[10].gust_time"),
        (lambda d: d["scenarios"][10].__setitem__("wind_scale", True), "scenarios[10].wind_scale"),
        (
            lambda d: d["scenarios"][11].__setitem__("qd_gain_error", 2.0),
            "scenarios[11].qd_gain_error",
        ),
        (lambda d: d["scenarios"][11].__setitem__("modes", ["qd"]), "scenarios[11].modes[0]"),
        (lambda d: d["scenarios"][11].__setitem__("modes", ["esc", "esc"]), "scenarios[11].modes"),
        (lambda d: d["tuner"].__setitem__("refine_modes", ["qd"]), "tuner.refine_modes[0]"),
        (lambda d: d["tuner"].__setitem__("refine_modes", "esc"), "tuner.refine_modes"),
        (lambda d: d["tuner"].__setitem__("refine_modes", ["esc", "esc"]), "tuner.refine_modes"),
    ],
)
def test_validation_error_names_the_key(mutate, key):
    d = _data()
    mutate(d)
    with pytest.raises(InputError) as exc:
        parse_scenario(d, file="x.toml")
    assert exc.value.key == key
    assert exc.value.file == "x.toml"
    assert key in str(exc.value)


def test_syntax_error_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("format = \n")
    with pytest.raises(InputError) as exc:
        load_scenario(bad)
    assert exc.value.file == str(bad)
    with pytest.raises(InputError):
        load_scenario(tmp_path / "missing.toml")


def test_scenario_keys_are_documented():
    """Every key the loader accepts in [[scenarios]], [basin] and [tuner] is in esc-format.md."""
    doc = (PROBLEM.parents[1] / "docs" / "esc-format.md").read_text()
    from dataclasses import fields

    from qftsynth.gbt.esc.scenario import BasinSettings, Case, TunerSettings

    for cls in (Case, BasinSettings, TunerSettings):
        for f in fields(cls):
            key = {"actuator_delay": "actuator_delay"}.get(f.name, f.name)
            assert f"`{key}`" in doc, key
    assert "`delay`" in doc


def test_cli_reports_scenario_errors_on_one_line(tmp_path):
    import subprocess
    import sys

    d = PROBLEM.read_text().replace("actuator_speed = 0.8", 'actuator_speed = "slow"')
    bad = tmp_path / "bad.toml"
    bad.write_text(d)
    code = "import sys; from qftsynth.cli import main; sys.exit(main(sys.argv[1:]))"
    env = {"PYTHONPATH": str(PROBLEM.parents[1])}
    import os

    r = subprocess.run(
        [sys.executable, "-c", code, "esc", "simulate", str(bad), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert f"{bad}: scenarios[4].actuator_speed: must be a number" in lines[0]
