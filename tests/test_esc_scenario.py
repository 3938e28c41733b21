"""Scenario file qftsynth-esc/1: loads, and every validation error names its key."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from qftsynth.errors import InputError
from qftsynth.esc.scenario import ARCSEC, load_scenario, parse_scenario

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "subreflector_esc.toml"


def _data():
    return tomllib.loads(PROBLEM.read_text())


def test_problem_file_loads_with_documented_values():
    sc = load_scenario(PROBLEM)
    assert sc.wind.sway_rms / ARCSEC == pytest.approx(4.5, rel=1e-6)
    assert sc.qd.offset[0] / ARCSEC == pytest.approx(2.5, rel=1e-6)
    assert sc.limits.accel_max[1] / ARCSEC == pytest.approx(1960, rel=1e-6)
    assert sc.limits.accel_max[0] / ARCSEC == pytest.approx(1580, rel=1e-6)
    assert sc.evaluation.window == (20.0, 200.0)
    assert sc.evaluation.train_seeds == tuple(range(10))
    assert sc.evaluation.heldout_seeds == tuple(range(100, 120))
    # G_act (2.19) has unit DC gain
    assert sc.plant.num[-1] / sc.plant.den[-1] == pytest.approx(1.0)
    assert sc.beam.P[0][1] == pytest.approx(0.1 * sc.beam.P[0][0])


@pytest.mark.parametrize("mutate, key", [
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
    (lambda d: d["evaluation"].__setitem__("train_seeds", [0, 1.5]), "evaluation.train_seeds[1]"),
    (lambda d: d["evaluation"].__setitem__("heldout_seeds", [0, 100]), "evaluation.heldout_seeds"),
    (lambda d: d["thesis"].__setitem__("demod_phase", "guess"), "thesis.demod_phase"),
    (lambda d: d["tuner"].__setitem__("maxiter", -1), "tuner.maxiter"),
    (lambda d: d["tuner"].__setitem__("k_range", [2.0, 1.0]), "tuner.k_range"),
    (lambda d: d.__setitem__("format", "qftsynth-esc/2"), "format"),
    (lambda d: d.pop("wind"), "wind"),
])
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
