"""The published-problem battery (problems/battery/, issue 11): every file parses, every problem
has its published design, a cited source and a row in benchmarks/battery.py; the published
designs of the three cheapest problems are checked with a light checker.

The full battery (dense check + synthesis of every problem) is ``python benchmarks/battery.py``.
"""

import importlib.util
import re
from pathlib import Path

import pytest

from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
BATTERY = ROOT / "problems" / "battery"
NAMES = sorted(p.stem for p in BATTERY.glob("*.toml"))


def _bench():
    spec = importlib.util.spec_from_file_location("battery_bench",
                                                  ROOT / "benchmarks" / "battery.py")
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
    ("zn_third_order_pid", "fail"),   # Ziegler-Nichols: |T| <= 1.5 violated by about 3.3 dB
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
