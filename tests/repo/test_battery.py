"""The published-problem battery (problems/battery/, issue 11): every file parses, every problem
has its published design, a cited source and a row in benchmarks/battery.py; the published
designs of the three cheapest problems are checked with a light checker.

The full battery (dense check + synthesis of every problem) is ``python benchmarks/battery.py``;
over the published collection ``problems/literature/`` it is ``python benchmarks/battery.py
--literature`` (its helpers are tested here; its record, in tests/repo/test_literature.py).
"""

import importlib.util
import math
import re
from pathlib import Path

import pytest

from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
BATTERY = ROOT / "problems" / "battery"
NAMES = sorted(p.stem for p in BATTERY.glob("*.toml"))


def _bench():
    spec = importlib.util.spec_from_file_location(
        "battery_bench", ROOT / "benchmarks" / "battery.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_battery_size():
    assert len(NAMES) >= 12, NAMES


@pytest.mark.parametrize("name", NAMES)
def test_problem_and_design_parse(name):
    problem = load_problem(BATTERY / f"{name}.toml")
    assert problem.name == name
    assert problem.controller is not None, "synthesis needs a [controller]"
    design = load_design(BATTERY / "designs" / f"{name}_published.json")
    assert design.problem == name
    # a 2-DOF problem's published design has its prefilter
    if problem.prefilter is not None:
        assert design.prefilter is not None


@pytest.mark.parametrize("name", NAMES)
def test_header_cites_a_source(name):
    text = (BATTERY / f"{name}.toml").read_text(encoding="utf-8")
    header = [ln for ln in text.splitlines() if ln.startswith("#")]
    joined = "\n".join(header[:30])
    assert len(header) >= 5, "header comment: source, specs, controller, what is reconstructed"
    assert re.search(r"\b(19|20)\d\d\b", joined), "header must cite a dated source"
    assert re.search(r"controller|PID|PI\b|lead", joined, re.I), "header must state the controller"


def test_every_problem_has_a_table_row():
    assert set(_bench().META) == set(NAMES)


def test_hf_gain_of_design_files():
    bench = _bench()
    assert bench.hf_gain_db({"num": [0, 10.0, 1.0], "den": [1.0, 2.0]}) == pytest.approx(20.0)


# the three cheapest published-design checks, on a light checker (300 frequencies, 50 random
# plants); expected status and the worst excess where known to fail (dense check: see the table
# of benchmarks/battery.py)
CHEAP = [
    ("unstable_flight_models", "pass"),
    ("zn_third_order_pid", "fail"),  # Ziegler-Nichols: |T| <= 1.5 violated by about 3.3 dB
    ("maglev_lead", "pass"),
]


@pytest.mark.parametrize("name,status", CHEAP)
def test_published_design_light_check(name, status):
    problem = load_problem(BATTERY / f"{name}.toml")
    design = load_design(BATTERY / "designs" / f"{name}_published.json")
    cert = check_design(problem, design, points=300, plants=50)
    assert cert.stable
    assert cert.status == status, [(s.name, s.worst_excess_db) for s in cert.specs]
    if status == "fail":
        assert max(s.worst_excess_db for s in cert.specs) > 2.0


# -- the published collection mode (--literature, problems/literature/) ---------------------


def test_literature_problems_are_the_folder():
    bench = _bench()
    names = bench.literature_problems()
    assert names == sorted(p.stem for p in (ROOT / "problems" / "literature").glob("*.toml"))
    for name in names:
        designs = bench.published_designs(name)
        assert designs and designs[0].name == f"{name}_published.json", name


def test_discrete_hf_gain_is_that_of_the_w_plane_controller():
    # C(z) = 1950 (z - 0.96)/(z - 0.8): C_w is biproper, its HF gain is |C(-1)|
    bench = _bench()
    c = {"num": [1950.0, -1872.0], "den": [1.0, -0.8], "dt": 0.001}
    assert bench.controller_hf_gain_db(c) == pytest.approx(20 * math.log10(1950 * 1.96 / 1.8))
    assert bench.controller_hf_gain_db({"num": [2.0], "den": [1.0, 3.0]}) == pytest.approx(
        20 * math.log10(2.0)
    )


def _row(published, **synth):
    return {"problem": "x", "published": published, "synth": synth}


def test_literature_acceptance_rule():
    rule = _bench().literature_acceptance
    ok, bad = {"status": "pass", "hf_gain_db": 40.0}, {"status": "fail", "hf_gain_db": 10.0}
    assert rule(_row([ok], verdict="feasible", hf_gain_db=40.4)) == "ok"
    assert rule(_row([ok], verdict="feasible", hf_gain_db=40.6)).startswith("FAIL")
    # the reference is the lowest HF gain among the passing published designs only
    assert rule(
        _row([ok, bad, {"status": "pass", "hf_gain_db": 30.0}], verdict="feasible", hf_gain_db=31.0)
    ).startswith("FAIL")
    assert rule(_row([ok], verdict="not_found", reason="r")).startswith("FAIL")
    assert rule(_row([bad], verdict="not_found", reason="why")) == "n/a"
    assert rule(_row([bad], verdict="not_found")).startswith("FAIL")
    assert rule(_row([bad], verdict="infeasible", proof_fraction_violating=0.99)).startswith("FAIL")
    assert rule(_row([bad], verdict="infeasible", proof_fraction_violating=1.0)) == "n/a"
    # a cascade, loop by loop
    casc = {"status": "pass", "hf_gain_db": {"inner": 50.0, "outer": 20.0}}
    assert rule(_row([casc], verdict="feasible", hf_gain_db={"inner": 40.0, "outer": 20.4})) == "ok"
    assert rule(
        _row([casc], verdict="feasible", hf_gain_db={"inner": 40.0, "outer": 21.0})
    ).startswith("FAIL")


def test_max_lf_gain_problems_are_held_to_their_own_objective():
    bench = _bench()
    rule = bench.literature_acceptance
    pub = {"status": "pass", "hf_gain_db": 40.0, "lf_gain_db": 20.0}
    row = {"problem": "x", "objective": "max_lf_gain", "published": [pub]}
    assert rule(
        {**row, "synth": {"verdict": "feasible", "hf_gain_db": 90.0, "lf_gain_db": 19.6}}
    ).startswith("ok")
    assert rule(
        {**row, "synth": {"verdict": "feasible", "hf_gain_db": 0.0, "lf_gain_db": 19.4}}
    ).startswith("FAIL")
    # |C(j w)| of 1/s at 0.1 rad/s; a discrete integrator Ts/(z - 1) at a low frequency
    assert bench.controller_lf_gain_db({"num": [1.0], "den": [1.0, 0.0]}, 0.1) == pytest.approx(
        20.0
    )
    assert bench.controller_lf_gain_db(
        {"num": [0.01], "den": [1.0, -1.0], "dt": 0.01}, 0.1
    ) == pytest.approx(20.0, abs=1e-3)
